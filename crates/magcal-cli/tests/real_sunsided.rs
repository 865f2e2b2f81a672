//! End to end on a real board with every quirk of issue 11 at once:
//! sunsided/sensor-fusion data set 2 (an MPU-6050 accelerometer and gyro
//! with an HMC5883L magnetometer, `tests/data/real/sunsided_set2`, EUPL-1.2,
//! see its README). The gyro reads deg/s with its x and y axes inverted
//! against the accelerometer, the accelerometer reports gravity (an axis
//! pointing up reads −1 g), and the time stamps are host arrival times
//! (bursts a few ms apart, gaps of up to a quarter second).
//!
//! magcal must find and report each quirk (or refuse naming it) and, told
//! `--accel-convention gravity`, calibrate the sphere and the turns with
//! `accel`. The three rotation captures (about x forward, y left, z up) are
//! joined into one three-turn recording here, each one second after the
//! last (two gaps over 0.5 s).
//!
//! Figures measured on these files (the tolerances are a small multiple):
//!
//! | recording | gyro scale (deg/s = 0.017453) | CV of \|x_c\| | angle(x_c, gravity) | predicted level-turn error |
//! | --- | --- | --- | --- | --- |
//! | full sphere (every 4th row) | 0.017543 ± 0.000058 | 0.0093 | 24.65° ± 2.02° | 0.23° |
//! | three turns | 0.016735 ± 0.000123 | 0.0079 | 25.40° ± 1.53° | 0.20° |
//! | roll and tilt (every 2nd row) | 0.016819 ± 0.000374 | 0.0109 | 24.89° ± 1.77° | 0.57° |
//!
//! Uncalibrated, the CV of |x| is about 0.15 (the field reads 0.4–0.7 G).

use std::path::{Path, PathBuf};
use std::process::Output;

use assert_cmd::cargo::cargo_bin_cmd;

const DEG: f64 = std::f64::consts::PI / 180.0;

fn data(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../tests/data/real/sunsided_set2")
        .join(name)
}

const SPHERE: &str = "full-sphere-every-4th.csv";
const ROLL_TILT: &str = "roll-and-tilt-at-45-90-every-2nd.csv";
const TURNS: [&str; 3] = [
    "rotate-ccw-around-x-pointing-forward.csv",
    "rotate-ccw-around-y-pointing-left.csv",
    "rotate-ccw-around-z-pointing-up.csv",
];

/// The rows of a sunsided CSV (`t,mx,my,mz,ax,ay,az,gx,gy,gz,turn`): the
/// first ten numbers of each data row.
fn rows(path: &Path) -> Vec<[f64; 10]> {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines().filter(|l| !l.starts_with('#'));
    assert!(
        lines
            .next()
            .unwrap()
            .starts_with("t,mx,my,mz,ax,ay,az,gx,gy,gz")
    );
    lines
        .map(|l| {
            let v: Vec<f64> = l.split(',').take(10).map(|c| c.parse().unwrap()).collect();
            std::array::from_fn(|i| v[i])
        })
        .collect()
}

/// The three rotation captures as one file in `dir`, each starting one
/// second after the previous one ends.
fn three_turns(dir: &Path) -> PathBuf {
    let mut out = String::from("t,mx,my,mz,ax,ay,az,gx,gy,gz,turn\n");
    let mut offset = 0.0;
    for name in TURNS {
        let r = rows(&data(name));
        for row in &r {
            out.push_str(&format!("{:.4}", row[0] + offset));
            for v in &row[1..] {
                out.push_str(&format!(",{v}"));
            }
            out.push_str(",\n");
        }
        offset += r.last().unwrap()[0] + 1.0;
    }
    let p = dir.join("three-turns.csv");
    std::fs::write(&p, out).unwrap();
    p
}

fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

/// `magcal calibrate PATH --json OUT EXTRA…`: the output and the JSON
/// document (the calibration, or the error document of a refusal).
fn calibrate(path: &Path, extra: &[&str]) -> (Output, serde_json::Value) {
    let dir = tempfile::tempdir().unwrap();
    let json = dir.path().join("out.json");
    let out = cargo_bin_cmd!("magcal")
        .arg("calibrate")
        .arg(path)
        .arg("--json")
        .arg(&json)
        .args(extra)
        .output()
        .expect("magcal runs");
    let doc = serde_json::from_str(&std::fs::read_to_string(&json).unwrap_or_else(|e| {
        panic!(
            "no JSON from {} ({e}): {}",
            path.display(),
            text(&out.stderr)
        )
    }))
    .unwrap();
    (out, doc)
}

/// The warnings of a calibration document with `code`.
fn with_code<'a>(doc: &'a serde_json::Value, code: &str) -> Vec<&'a str> {
    doc["warning_details"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|w| w["code"] == code)
        .map(|w| w["message"].as_str().unwrap())
        .collect()
}

/// Every recording of the test: (name, path).
fn recordings(dir: &Path) -> Vec<(&'static str, PathBuf)> {
    vec![
        ("sphere", data(SPHERE)),
        ("three turns", three_turns(dir)),
        ("roll and tilt", data(ROLL_TILT)),
    ]
}

#[test]
fn with_nothing_declared_magcal_refuses_naming_the_gravity_reading() {
    let dir = tempfile::tempdir().unwrap();
    for (name, path) in recordings(dir.path()) {
        for method in ["auto", "accel"] {
            let (out, doc) = calibrate(&path, &["--method", method]);
            let e = text(&out.stderr);
            assert_eq!(out.status.code(), Some(1), "{name} {method}: {e}");
            assert_eq!(
                doc["code"], "E026-signs-not-settled",
                "{name} {method}: {doc}"
            );
            assert_eq!(doc["exit_code"], 1);
            assert!(e.contains("the signs of the data are not settled"), "{e}");
            assert!(
                e.contains(
                    "an accelerometer reporting gravity rather than the specific force: `--accel-convention gravity`"
                ),
                "{name} {method}: {e}"
            );
            // The other two readings are named too (the data cannot tell
            // them apart).
            assert!(e.contains("`--hemisphere south`"), "{e}");
            assert!(e.contains("mirrored axes"), "{e}");
        }
    }
}

#[test]
fn the_gyro_reads_deg_s_with_x_and_y_inverted() {
    let dir = tempfile::tempdir().unwrap();
    for (name, path) in recordings(dir.path()) {
        let (out, doc) = calibrate(&path, &["--accel-convention", "gravity"]);
        assert!(out.status.success(), "{name}: {}", text(&out.stderr));
        let g = &doc["gyro"];
        assert_eq!(g["unit"], "deg/s", "{name}: {g}");
        assert_eq!(g["how"], "measured", "{name}: {g}");
        let scale = g["scale"].as_f64().unwrap();
        let sigma = g["scale_sigma"].as_f64().unwrap();
        // Measured 0.5 %, 4.1 % and 3.6 % from deg/s; σ 0.3–2.2 %.
        assert!((scale / DEG - 1.0).abs() < 0.1, "{name}: scale {scale}");
        assert!(sigma > 0.0 && sigma < 0.05 * scale, "{name}: σ {sigma}");
        assert_eq!(g["reference"], "accelerometer");
        assert_eq!(
            g["axes"],
            serde_json::json!(["-x", "-y", "+z"]),
            "{name}: {g}"
        );
        assert_eq!(
            g["flipped_axes"],
            serde_json::json!(["x", "y"]),
            "{name}: {g}"
        );
        assert_eq!(g["agrees"], false);
        // Within 0.6°, 1.5° and 2.7° of that permutation.
        assert!(g["axes_angle_deg"].as_f64().unwrap() < 6.0, "{name}: {g}");
        let w = with_code(&doc, "W026-gyro-axes-disagree");
        assert_eq!(w.len(), 1, "{name}: {:?}", doc["warnings"]);
        assert!(
            w[0].starts_with(
                "the gyro's x and y axes read the opposite sign of the accelerometer's (gyro x, y, z read -x, -y, +z of the accelerometer"
            ),
            "{name}: {}",
            w[0]
        );
        // The text report names the unit.
        assert!(
            text(&out.stdout).contains("gyro: deg/s (measured"),
            "{name}: {}",
            text(&out.stdout)
        );
    }
}

#[test]
fn bursty_time_stamps_are_reported() {
    let dir = tempfile::tempdir().unwrap();
    // One capture as recorded: 192 of 1858 steps are over 10 × the median
    // step of 3.5 ms, the longest 0.251 s; no gap over 0.5 s.
    let (out, doc) = calibrate(&data(TURNS[2]), &["--accel-convention", "gravity"]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let w = with_code(&doc, "W030-time-stamps-irregular");
    assert_eq!(
        w,
        [
            "the time stamps are irregular: 192 of 1858 steps (10 %) are longer than 10 times the median step of 3.5 ms, up to 0.251 s (samples come in bursts: host arrival times?); the gyro check integrates each step as stamped and drops the 0 gap(s) longer than 0.5 s — the gyro's scale and axes rest on these stamps: record the sensor's own time stamps if it has them"
        ]
    );
    // The three captures joined: the two one-second joins are gaps.
    let (out, doc) = calibrate(&three_turns(dir.path()), &["--accel-convention", "gravity"]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let w = with_code(&doc, "W030-time-stamps-irregular");
    assert_eq!(w.len(), 1, "{:?}", doc["warnings"]);
    assert!(
        w[0].starts_with("the time stamps are irregular: 815 of 5980 steps (14 %) are longer than 10 times the median step of 3.3 ms, up to 1.000 s"),
        "{}",
        w[0]
    );
    assert!(
        w[0].contains("drops the 2 gap(s) longer than 0.5 s"),
        "{}",
        w[0]
    );
    // Every 4th row of the sphere evens the bursts out (median step 60 ms,
    // none over 10 times that): no warning.
    let (_, doc) = calibrate(&data(SPHERE), &["--accel-convention", "gravity"]);
    assert!(with_code(&doc, "W030-time-stamps-irregular").is_empty());
}

/// CV of |x_c| and the mean and standard deviation of the angle between
/// `x_c` and the accelerometer (gravity: it points down), degrees.
fn figures(path: &Path, doc: &serde_json::Value) -> (f64, f64, f64) {
    let t = nalgebra::Matrix3::from_fn(|i, j| doc["matrix"][i][j].as_f64().unwrap());
    let o = nalgebra::Vector3::from_fn(|i, _| doc["offset"][i].as_f64().unwrap());
    let (mut n, mut ang) = (Vec::new(), Vec::new());
    for r in rows(path) {
        let x = t * (nalgebra::Vector3::new(r[1], r[2], r[3]) - o);
        let a = nalgebra::Vector3::new(r[4], r[5], r[6]);
        n.push(x.norm());
        ang.push(x.angle(&a).to_degrees());
    }
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    let sd = |v: &[f64]| {
        let m = mean(v);
        (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / v.len() as f64).sqrt()
    };
    (sd(&n) / mean(&n), mean(&ang), sd(&ang))
}

#[test]
fn told_the_accelerometer_convention_accel_calibrates_the_sphere_and_the_turns() {
    let dir = tempfile::tempdir().unwrap();
    // (CV of |x_c|, angle spread, predicted level-turn error) measured.
    let measured = [
        ("sphere", 0.0093, 2.02, 0.23),
        ("three turns", 0.0079, 1.53, 0.20),
        ("roll and tilt", 0.0109, 1.77, 0.57),
    ];
    for ((name, path), (n2, cv, spread, pred)) in recordings(dir.path()).into_iter().zip(measured) {
        assert_eq!(name, n2);
        for method in ["accel", "auto"] {
            let (out, doc) = calibrate(
                &path,
                &["--accel-convention", "gravity", "--method", method],
            );
            assert!(
                out.status.success(),
                "{name} {method}: {}",
                text(&out.stderr)
            );
            assert_eq!(doc["method"], "accel", "{name} {method}");
            assert_eq!(doc["conventions"]["accel_convention"], "gravity");
            assert_eq!(doc["conventions"]["accel_convention_from"], "stated");
            assert_eq!(
                doc["conventions"]["mag_handedness"], "proper",
                "{name}: {}",
                doc["conventions"]
            );
            assert_eq!(
                doc["conventions"]["hemisphere"], "north",
                "{name}: {}",
                doc["conventions"]
            );
            let (c, mean, sd) = figures(&path, &doc);
            assert!(c < 2.0 * cv, "{name} {method}: CV {c} (measured {cv})");
            assert!(
                sd < 1.5 * spread,
                "{name} {method}: angle sd {sd} (measured {spread})"
            );
            // A dip of about 65° puts the field about 25° from gravity.
            assert!(
                (20.0..30.0).contains(&mean),
                "{name} {method}: angle {mean}"
            );
            let h = &doc["heading_error"];
            assert_eq!(h["observable"], true);
            let p = h["level_turn_deg"].as_f64().unwrap();
            let all = h["all_attitudes_deg"].as_f64().unwrap();
            assert!(p.is_finite() && all.is_finite(), "{h}");
            assert!(
                p > pred / 3.0 && p < 3.0 * pred,
                "{name} {method}: predicted {p} (measured {pred})"
            );
            assert!(all > 0.0 && all < p * 1.5, "{h}");
        }
    }
}
