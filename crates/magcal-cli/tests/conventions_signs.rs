//! Handedness, hemisphere and the accelerometer's sign end to end
//! (docs/cli.md, "Conventions and checks"): every improper signed axis
//! permutation in both hemispheres, turn-only data with an axis held up,
//! swapped axes with turn labels, an accelerometer reporting gravity,
//! `--registers` on a mirrored sensor, `--location` and `magcal apply`.
//!
//! The logs are simulated (magcal_core::simulate, seeded) and written as
//! CSV with the magnetometer's axes remapped as a miswired driver would:
//! `x' = P x`. The right correction for them is `T = k · C⁻¹ Pᵀ`, so a
//! calibration is right when `T P C` is a multiple of the identity —
//! a check of all three rows, which a level-turn heading cannot give.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::Output;

use assert_cmd::cargo::cargo_bin_cmd;
use magcal_core::simulate::{Pointing, SimConfig, Simulation, simulate};
use nalgebra::Matrix3;

fn run(args: &[&str]) -> Output {
    cargo_bin_cmd!("magcal")
        .args(args)
        .output()
        .expect("magcal runs")
}

fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

/// The 24 signed permutations with det = −1 (or +1).
fn signed_permutations(det: f64) -> Vec<Matrix3<f64>> {
    let perms = [
        [0, 1, 2],
        [0, 2, 1],
        [1, 0, 2],
        [1, 2, 0],
        [2, 0, 1],
        [2, 1, 0],
    ];
    let mut out = Vec::new();
    for p in perms {
        for s in 0..8u8 {
            let mut m = Matrix3::zeros();
            for i in 0..3 {
                m[(i, p[i])] = if s & (1 << i) != 0 { -1.0 } else { 1.0 };
            }
            if m.determinant() * det > 0.0 {
                out.push(m);
            }
        }
    }
    out
}

fn sim(seed: u64, inclination_deg: f64, pointing_x: Pointing) -> Simulation {
    let mut cfg = SimConfig::paper_protocol(seed);
    cfg.field.inclination_deg = inclination_deg;
    for t in &mut cfg.turns {
        t.samples = 360;
        if t.axis == magcal_core::Axis::X {
            t.pointing = pointing_x;
        }
    }
    simulate(&cfg).expect("simulates")
}

/// Writes the simulation with the magnetometer remapped by `p`, with the
/// accelerometer (scaled by `accel_sign`: −1 reports gravity) and gyro,
/// or the turn labels only.
fn write_csv(
    dir: &Path,
    name: &str,
    s: &Simulation,
    p: &Matrix3<f64>,
    accel_sign: Option<f64>,
) -> PathBuf {
    let mut out = String::new();
    match accel_sign {
        Some(_) => out.push_str("t,mx,my,mz,ax,ay,az,gx,gy,gz\n"),
        None => out.push_str("mx,my,mz,turn\n"),
    }
    for i in 0..s.mag.len() {
        let m = p * nalgebra::Vector3::from(s.mag[i]);
        match accel_sign {
            Some(k) => {
                let a = s.accel[i];
                let g = s.gyro[i];
                let _ = writeln!(
                    out,
                    "{},{},{},{},{},{},{},{},{},{}",
                    s.time[i],
                    m.x,
                    m.y,
                    m.z,
                    k * a[0],
                    k * a[1],
                    k * a[2],
                    g[0],
                    g[1],
                    g[2]
                );
            }
            None => {
                let l = s.turns[i].map_or("", |a| a.as_str());
                let _ = writeln!(out, "{},{},{},{l}", m.x, m.y, m.z);
            }
        }
    }
    let path = dir.join(name);
    std::fs::write(&path, out).unwrap();
    path
}

/// The calibration's matrix from its JSON.
fn matrix(doc: &serde_json::Value) -> Matrix3<f64> {
    let r = &doc["matrix"];
    Matrix3::from_fn(|i, j| r[i][j].as_f64().unwrap())
}

/// How far `T P C` is from a multiple of the identity (max entry of the
/// difference after scaling to det 1); `f64::INFINITY` when its
/// determinant is not positive (a wrong handedness).
fn misfit(t: &Matrix3<f64>, p: &Matrix3<f64>, s: &Simulation) -> f64 {
    let m = t * p * s.truth.distortion;
    let det = m.determinant();
    if !(det > 0.0) {
        return f64::INFINITY;
    }
    (m / det.cbrt() - Matrix3::identity()).abs().max()
}

fn calibrate_json(csv: &Path, extra: &[&str]) -> (Output, Option<serde_json::Value>) {
    let mut args = vec!["calibrate", csv.to_str().unwrap(), "--json", "-"];
    args.extend_from_slice(extra);
    let o = run(&args);
    let doc = (o.status.code() == Some(0))
        .then(|| serde_json::from_slice(&o.stdout).expect("the JSON parses"));
    (o, doc)
}

/// The words magcal gives for the permutation `p` (body = pᵀ · sensor).
fn words(p: &Matrix3<f64>) -> String {
    magcal_core::export::mirror_fix(&p.transpose())
}

// Measured on these simulations (seed 11, 360 samples per turn): the
// worst misfit of accel 3.3e-4, of mle 2.4e-4, of full 1.2e-3, of paper
// 1.7e-3; the tolerances are about three times that.
const TOL: [(&str, f64); 4] = [
    ("accel", 1e-3),
    ("mle", 1e-3),
    ("full", 4e-3),
    ("paper", 5e-3),
];

fn tol(method: &str) -> f64 {
    TOL.iter().find(|(m, _)| *m == method).unwrap().1
}

#[test]
fn accel_every_improper_permutation_in_both_hemispheres_is_calibrated_when_stated() {
    let dir = tempfile::tempdir().unwrap();
    let mut worst = 0.0f64;
    for (h, inc) in [("north", 71.0), ("south", -71.0)] {
        let s = sim(11, inc, Pointing::Down);
        for (k, p) in signed_permutations(-1.0).iter().enumerate() {
            let csv = write_csv(dir.path(), &format!("a{h}{k}.csv"), &s, p, Some(1.0));
            let (o, doc) = calibrate_json(&csv, &["--method", "accel", "--hemisphere", h]);
            let doc = doc.unwrap_or_else(|| panic!("{h} {p}: {}", text(&o.stderr)));
            let t = matrix(&doc);
            let e = misfit(&t, p, &s);
            worst = worst.max(e);
            assert!(e < tol("accel"), "{h} {p}: misfit {e}");
            let c = &doc["conventions"];
            assert_eq!(c["mag_handedness"], "mirrored", "{h} {p}");
            assert_eq!(c["mag_handedness_from"], "derived");
            assert_eq!(c["hemisphere"], h);
            assert_eq!(c["hemisphere_from"], "stated");
            let named = c["nearest_permutation"].as_str().unwrap();
            assert!(
                named.contains(&words(p)),
                "{h} {p}: {named} vs {}",
                words(p)
            );
            let w = doc["warnings"].to_string();
            assert!(w.contains("the magnetometer is mirrored"), "{w}");
        }
    }
    eprintln!("accel worst misfit {worst:.2e}");
}

#[test]
fn accel_improper_permutations_unstated_are_named_or_read_as_the_assumption() {
    let dir = tempfile::tempdir().unwrap();
    // North: the data say "field up with a proper sensor": refused, every
    // reading named, the permutation among them.
    let s = sim(11, 71.0, Pointing::Down);
    for (k, p) in signed_permutations(-1.0).iter().enumerate() {
        let csv = write_csv(dir.path(), &format!("n{k}.csv"), &s, p, Some(1.0));
        let (o, _) = calibrate_json(&csv, &["--method", "accel"]);
        assert_eq!(o.status.code(), Some(1), "{p}");
        let err = text(&o.stderr);
        assert!(err.contains("--hemisphere south"), "{err}");
        assert!(err.contains("--accel-convention gravity"), "{err}");
        assert!(err.contains(&words(p)), "{p}: {err}\nwant {}", words(p));
        // `auto` stops here too rather than falling back.
        let (o, _) = calibrate_json(&csv, &[]);
        assert_eq!(o.status.code(), Some(1), "auto {p}: {}", text(&o.stderr));
    }
    // South: a mirrored sensor in the south is a proper one in the north to
    // the data — read so, and said to be assumed.
    let s = sim(11, -71.0, Pointing::Down);
    for (k, p) in signed_permutations(-1.0).iter().enumerate().step_by(5) {
        let csv = write_csv(dir.path(), &format!("s{k}.csv"), &s, p, Some(1.0));
        let (o, doc) = calibrate_json(&csv, &["--method", "accel"]);
        let doc = doc.unwrap_or_else(|| panic!("{p}: {}", text(&o.stderr)));
        let c = &doc["conventions"];
        assert_eq!(c["mag_handedness"], "proper");
        assert_eq!(c["mag_handedness_from"], "assumed");
        assert_eq!(c["hemisphere"], "north");
        assert_eq!(c["hemisphere_from"], "assumed");
    }
}

#[test]
fn accel_proper_sensor_south_and_gravity_accelerometer() {
    let dir = tempfile::tempdir().unwrap();
    let id = Matrix3::identity();
    let s = sim(11, -71.0, Pointing::Down);
    let csv = write_csv(dir.path(), "south.csv", &s, &id, Some(1.0));
    let (o, _) = calibrate_json(&csv, &["--method", "accel"]);
    assert_eq!(o.status.code(), Some(1));
    let err = text(&o.stderr);
    assert!(
        err.contains("southern hemisphere: `--hemisphere south`"),
        "{err}"
    );
    let (o, doc) = calibrate_json(&csv, &["--method", "accel", "--hemisphere", "south"]);
    let doc = doc.unwrap_or_else(|| panic!("{}", text(&o.stderr)));
    assert!(misfit(&matrix(&doc), &id, &s) < tol("accel"));
    assert_eq!(doc["conventions"]["mag_handedness"], "proper");
    assert!(doc["quality"]["inclination_deg"].as_f64().unwrap() < -70.0);

    // An accelerometer reporting gravity in the north: refused by default,
    // right once told (or derived from handedness and hemisphere).
    let s = sim(11, 71.0, Pointing::Down);
    let csv = write_csv(dir.path(), "gravity.csv", &s, &id, Some(-1.0));
    let (o, _) = calibrate_json(&csv, &["--method", "accel"]);
    assert_eq!(o.status.code(), Some(1));
    assert!(text(&o.stderr).contains("an accelerometer reporting gravity"));
    for extra in [
        &["--accel-convention", "gravity"][..],
        &["--hemisphere", "north", "--mag-handedness", "proper"][..],
    ] {
        let mut args = vec!["--method", "accel"];
        args.extend_from_slice(extra);
        let (o, doc) = calibrate_json(&csv, &args);
        let doc = doc.unwrap_or_else(|| panic!("{extra:?}: {}", text(&o.stderr)));
        assert!(misfit(&matrix(&doc), &id, &s) < tol("accel"), "{extra:?}");
        assert_eq!(doc["conventions"]["accel_convention"], "gravity");
    }
    // Stated specific force contradicting stated handedness and hemisphere.
    let (o, _) = calibrate_json(
        &csv,
        &[
            "--method",
            "accel",
            "--hemisphere",
            "north",
            "--mag-handedness",
            "proper",
            "--accel-convention",
            "specific-force",
        ],
    );
    assert_eq!(o.status.code(), Some(1));
    assert!(
        text(&o.stderr).contains("contradict"),
        "{}",
        text(&o.stderr)
    );
}

/// A few improper permutations: a swap, a negation, a negated 3-cycle.
fn some_improper() -> Vec<Matrix3<f64>> {
    vec![
        Matrix3::new(0.0, 1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0),
        Matrix3::from_diagonal(&nalgebra::Vector3::new(1.0, 1.0, -1.0)),
        Matrix3::new(0.0, 0.0, -1.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0),
    ]
}

#[test]
fn turn_methods_with_swapped_or_negated_axes_and_turn_labels() {
    let dir = tempfile::tempdir().unwrap();
    let mut worst = [0.0f64; 3];
    for (h, inc) in [("north", 71.0), ("south", -71.0)] {
        let s = sim(11, inc, Pointing::Down);
        for (k, p) in some_improper().iter().enumerate() {
            let csv = write_csv(dir.path(), &format!("t{h}{k}.csv"), &s, p, None);
            for (mi, method) in ["paper", "full", "mle"].iter().enumerate() {
                let (o, doc) = calibrate_json(&csv, &["--method", method, "--hemisphere", h]);
                let err = text(&o.stderr);
                assert!(!err.contains("gap of"), "{method} {h} {p}: {err}");
                let doc = doc.unwrap_or_else(|| panic!("{method} {h} {p}: {err}"));
                let e = misfit(&matrix(&doc), p, &s);
                worst[mi] = worst[mi].max(e);
                assert!(e < tol(method), "{method} {h} {p}: misfit {e}");
                let c = &doc["conventions"];
                assert_eq!(c["mag_handedness"], "mirrored");
                assert!(
                    c["nearest_permutation"]
                        .as_str()
                        .unwrap()
                        .contains(&words(p))
                );
                let held = c["held_axes"].to_string();
                assert!(
                    held.contains("\"down\"") && held.contains("assumed"),
                    "{held}"
                );
                if h == "north" {
                    // Unstated: refused, the permutation named, no 180°.
                    let (o, _) = calibrate_json(&csv, &["--method", method]);
                    assert_eq!(o.status.code(), Some(1), "{method} {p}");
                    let err = text(&o.stderr);
                    assert!(err.contains(&words(p)), "{method} {p}: {err}");
                    assert!(err.contains("--held-up"), "{err}");
                    assert!(!err.contains("gap of"), "{err}");
                }
            }
        }
    }
    eprintln!("turn methods worst misfit (paper, full, mle): {worst:?}");
}

#[test]
fn turn_only_data_with_one_axis_held_up() {
    let dir = tempfile::tempdir().unwrap();
    let id = Matrix3::identity();
    let s = sim(11, 71.0, Pointing::Up);
    let csv = write_csv(dir.path(), "up.csv", &s, &id, None);
    for method in ["paper", "full", "mle"] {
        // Assumed down: the data say otherwise — refused, readings named.
        let (o, _) = calibrate_json(&csv, &["--method", method]);
        assert_eq!(o.status.code(), Some(1), "{method}");
        let err = text(&o.stderr);
        assert!(err.contains("pointing up"), "{err}");
        // Handedness and hemisphere stated: still which axis is unknown.
        let (o, _) = calibrate_json(
            &csv,
            &[
                "--method",
                method,
                "--hemisphere",
                "north",
                "--mag-handedness",
                "proper",
            ],
        );
        assert_eq!(o.status.code(), Some(1), "{method}");
        assert!(text(&o.stderr).contains("--held-up"));
        // Told which: right.
        let (o, doc) = calibrate_json(&csv, &["--method", method, "--held-up", "x"]);
        let doc = doc.unwrap_or_else(|| panic!("{method}: {}", text(&o.stderr)));
        let e = misfit(&matrix(&doc), &id, &s);
        assert!(e < tol(method), "{method}: misfit {e}");
        let held = &doc["conventions"]["held_axes"];
        assert_eq!(held[0]["pointing"], "up");
        assert_eq!(held[0]["from"], "stated");
        assert_eq!(held[1]["pointing"], "down");
    }
}

#[test]
fn registers_refuse_a_mirrored_sensor_naming_the_fix() {
    let dir = tempfile::tempdir().unwrap();
    let p = some_improper()[0];
    let s = sim(11, 71.0, Pointing::Down);
    let csv = write_csv(dir.path(), "reg.csv", &s, &p, Some(1.0));
    let (o, _) = calibrate_json(
        &csv,
        &["--method", "accel", "--hemisphere", "north", "--registers"],
    );
    assert_eq!(o.status.code(), Some(1));
    let err = text(&o.stderr);
    assert!(err.contains("mx and my look swapped"), "{err}");
    assert!(err.contains("registers"), "{err}");
}

#[test]
fn location_settles_the_hemisphere_checks_inclination_and_gives_declination() {
    let dir = tempfile::tempdir().unwrap();
    let id = Matrix3::identity();
    // Hobart, Tasmania: the model's inclination is about -72 degrees.
    let s = sim(11, -71.0, Pointing::Down);
    let csv = write_csv(dir.path(), "hobart.csv", &s, &id, Some(1.0));
    let (o, doc) = calibrate_json(
        &csv,
        &[
            "--method",
            "accel",
            "--location",
            "-42.88,147.33,50",
            "--date",
            "2026-03-01",
        ],
    );
    let doc = doc.unwrap_or_else(|| panic!("{}", text(&o.stderr)));
    assert!(misfit(&matrix(&doc), &id, &s) < tol("accel"));
    let c = &doc["conventions"];
    assert_eq!(c["hemisphere"], "south");
    assert_eq!(c["hemisphere_from"], "location");
    let ef = &doc["earth_field"];
    let model = magcal_core::earth_model::expected_field(
        &magcal_core::earth_model::GeoLocation::new(-42.88, 147.33, 50.0).unwrap(),
        magcal_core::earth_model::CalDate::parse("2026-03-01").unwrap(),
    )
    .unwrap();
    assert_eq!(ef["expected"]["model"], "WMM2025");
    assert_eq!(ef["expected"]["date"], "2026-03-01");
    assert_eq!(ef["date_from"], "stated");
    let d = ef["expected"]["declination_deg"].as_f64().unwrap();
    assert!((d - model.declination_deg).abs() < 1e-9);
    let diff = ef["inclination_difference_deg"].as_f64().unwrap();
    let warned = doc["warnings"]
        .to_string()
        .contains("differs from the model");
    assert_eq!(warned, diff.abs() > 5.0, "{diff}");
    // Madrid: inclination about 55 deg, so the simulated 71 is off by more
    // than 5 degrees: a warning, not a refusal.
    let s = sim(11, 71.0, Pointing::Down);
    let csv = write_csv(dir.path(), "munich.csv", &s, &id, Some(1.0));
    let (o, doc) = calibrate_json(&csv, &["--method", "accel", "--location", "40.42,-3.70"]);
    let doc = doc.unwrap_or_else(|| panic!("{}", text(&o.stderr)));
    assert!(
        doc["warnings"]
            .to_string()
            .contains("differs from the model")
    );
    assert_eq!(doc["earth_field"]["date_from"], "today");
    // Outside the model's dates: said, not refused.
    let (o, doc) = calibrate_json(
        &csv,
        &[
            "--method",
            "accel",
            "--location",
            "48.14,11.58",
            "--date",
            "2035-01-01",
        ],
    );
    let doc = doc.unwrap_or_else(|| panic!("{}", text(&o.stderr)));
    assert!(
        doc["warnings"]
            .to_string()
            .contains("does not cover 2035-01-01")
    );
    // A stated hemisphere that contradicts the location: usage error.
    let o = run(&[
        "calibrate",
        csv.to_str().unwrap(),
        "--location",
        "48.14,11.58",
        "--hemisphere",
        "south",
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o.stderr));

    // apply: the true heading is the magnetic heading plus the declination,
    // from --location or from the calibration's own earth_field.
    let cal = dir.path().join("cal.json");
    let o = run(&[
        "calibrate",
        csv.to_str().unwrap(),
        "--method",
        "accel",
        "--location",
        "48.14,11.58",
        "--date",
        "2026-03-01",
        "--json",
        cal.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o.stderr));
    let munich = magcal_core::earth_model::expected_field(
        &magcal_core::earth_model::GeoLocation::new(48.14, 11.58, 0.0).unwrap(),
        magcal_core::earth_model::CalDate::parse("2026-03-01").unwrap(),
    )
    .unwrap();
    for extra in [
        &["--location", "48.14,11.58", "--date", "2026-03-01"][..],
        &[][..],
    ] {
        let mut args = vec!["apply", cal.to_str().unwrap(), csv.to_str().unwrap()];
        args.extend_from_slice(extra);
        let o = run(&args);
        assert_eq!(o.status.code(), Some(0), "{}", text(&o.stderr));
        let out = text(&o.stdout);
        let mut lines = out.lines().filter(|l| !l.starts_with('#'));
        let header: Vec<&str> = lines.next().unwrap().split(',').collect();
        let hi = header.iter().position(|c| *c == "heading_deg").unwrap();
        let ti = header
            .iter()
            .position(|c| *c == "true_heading_deg")
            .unwrap();
        let mut checked = 0;
        for l in lines.take(500) {
            let f: Vec<&str> = l.split(',').collect();
            if f[hi].is_empty() {
                continue;
            }
            let (hd, td): (f64, f64) = (f[hi].parse().unwrap(), f[ti].parse().unwrap());
            let want = (hd + munich.declination_deg).rem_euclid(360.0);
            let diff = (td - want + 180.0).rem_euclid(360.0) - 180.0;
            assert!(diff.abs() < 1e-3, "{td} vs {want}");
            checked += 1;
        }
        assert!(checked > 100);
    }
}
