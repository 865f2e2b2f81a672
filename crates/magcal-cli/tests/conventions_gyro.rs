//! End to end: the gyro's unit and frame from the data, optional channels
//! with holes, turn labels given in part or not at all, and `auto`'s
//! reasons in the input's own terms (issue 11, items 1, 3 and 5).

use std::f64::consts::PI;
use std::path::{Path, PathBuf};
use std::process::Output;

use assert_cmd::cargo::cargo_bin_cmd;
use magcal_cli::logfile::{Header, LinesRecord, LogWriter, Record};
use magcal_core::simulate::{SimConfig, Simulation, simulate};
use nalgebra::Matrix3;

const DEG: f64 = PI / 180.0;

fn run(args: &[&str]) -> Output {
    cargo_bin_cmd!("magcal")
        .args(args)
        .output()
        .expect("magcal runs")
}

fn text(b: &[u8]) -> String {
    String::from_utf8(b.to_vec()).unwrap()
}

/// Options of [`write_csv`].
#[derive(Clone, Copy)]
struct Csv {
    time: bool,
    turn: Turn,
}

#[derive(Clone, Copy, PartialEq)]
enum Turn {
    None,
    Empty,
    OnlyZ,
}

/// The simulation as a CSV: `t` (optional), mx..gz, `turn` (optional).
/// Returns the path; sample i is on file line i + 3 (a comment, the
/// header).
fn write_csv(dir: &Path, name: &str, sim: &Simulation, o: Csv) -> PathBuf {
    let mut s = String::from("# simulated\n");
    if o.time {
        s.push_str("t,");
    }
    s.push_str("mx,my,mz,ax,ay,az,gx,gy,gz");
    if o.turn != Turn::None {
        s.push_str(",turn");
    }
    s.push('\n');
    for i in 0..sim.len() {
        if o.time {
            s.push_str(&format!("{},", sim.time[i]));
        }
        let (m, a, g) = (sim.mag[i], sim.accel[i], sim.gyro[i]);
        s.push_str(&format!(
            "{},{},{},{},{},{},{},{},{}",
            m[0], m[1], m[2], a[0], a[1], a[2], g[0], g[1], g[2]
        ));
        match o.turn {
            Turn::None => {}
            Turn::Empty => s.push(','),
            Turn::OnlyZ => s.push_str(if sim.turns[i] == Some(magcal_core::Axis::Z) {
                ",z"
            } else {
                ","
            }),
        }
        s.push('\n');
    }
    let p = dir.join(name);
    std::fs::write(&p, s).unwrap();
    p
}

fn json_of(out: &Output) -> serde_json::Value {
    assert!(
        out.status.success(),
        "exit {:?}: {}",
        out.status.code(),
        text(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

fn calibrate(path: &Path, extra: &[&str]) -> Output {
    let p = path.to_str().unwrap();
    let mut args = vec!["calibrate", p, "--json", "-"];
    args.extend_from_slice(extra);
    run(&args)
}

fn warnings(doc: &serde_json::Value) -> Vec<String> {
    doc["warnings"]
        .as_array()
        .unwrap()
        .iter()
        .map(|w| w.as_str().unwrap().to_string())
        .collect()
}

const WITH_T: Csv = Csv {
    time: true,
    turn: Turn::None,
};

#[test]
fn a_deg_s_gyro_is_measured_declared_or_refused() {
    let dir = tempfile::tempdir().unwrap();
    let sim = simulate(&SimConfig::paper_protocol(31))
        .unwrap()
        .with_gyro_frame(&Matrix3::identity(), DEG);
    let p = write_csv(dir.path(), "deg.csv", &sim, WITH_T);
    let doc = json_of(&calibrate(&p, &[]));
    assert_eq!(doc["method"], "accel");
    assert_eq!(doc["gyro"]["unit"], "deg/s");
    assert_eq!(doc["gyro"]["how"], "measured");
    let s = doc["gyro"]["scale"].as_f64().unwrap() / DEG;
    assert!((s - 1.0).abs() < 0.05, "{s}");
    assert_eq!(doc["gyro"]["agrees"], true);

    let doc = json_of(&calibrate(&p, &["--gyro-unit", "deg/s"]));
    assert_eq!(doc["gyro"]["how"], "declared");
    assert_eq!(doc["gyro"]["declared"], "deg/s (--gyro-unit)");

    let out = calibrate(&p, &["--gyro-unit", "rad/s"]);
    assert_eq!(out.status.code(), Some(1), "{}", text(&out.stderr));
    let e = text(&out.stderr);
    assert!(e.contains("declared rad/s (--gyro-unit)"), "{e}");
    assert!(e.contains("the gyro reads deg/s"), "{e}");

    // The text report names the unit.
    let out = run(&["calibrate", p.to_str().unwrap()]);
    assert!(out.status.success());
    assert!(
        text(&out.stdout).contains("gyro: deg/s (measured"),
        "{}",
        text(&out.stdout)
    );
}

#[test]
fn fast_rotation_in_rad_s_and_slow_rotation_in_deg_s() {
    let dir = tempfile::tempdir().unwrap();
    // 6 rad/s: one revolution in 1.05 s at 200 Hz.
    let mut fast = SimConfig::paper_protocol(32);
    fast.rate_hz = 200.0;
    for t in &mut fast.turns {
        t.samples = 210;
    }
    let sim = simulate(&fast).unwrap();
    let doc = json_of(&calibrate(
        &write_csv(dir.path(), "fast.csv", &sim, WITH_T),
        &[],
    ));
    assert_eq!(doc["gyro"]["unit"], "rad/s");
    assert_eq!(doc["gyro"]["how"], "measured");
    // 2 deg/s: one revolution in 180 s at 20 Hz.
    let mut slow = SimConfig::paper_protocol(33);
    slow.rate_hz = 20.0;
    for t in &mut slow.turns {
        t.samples = 3600;
    }
    let sim = simulate(&slow)
        .unwrap()
        .with_gyro_frame(&Matrix3::identity(), DEG);
    let doc = json_of(&calibrate(
        &write_csv(dir.path(), "slow.csv", &sim, WITH_T),
        &[],
    ));
    assert_eq!(doc["gyro"]["unit"], "deg/s");
    assert_eq!(doc["method"], "accel");
}

#[test]
fn the_same_recording_in_rad_s_or_deg_s_calibrates_the_same() {
    let dir = tempfile::tempdir().unwrap();
    let rad = simulate(&SimConfig::paper_protocol(34)).unwrap();
    let deg = rad.clone().with_gyro_frame(&Matrix3::identity(), DEG);
    let a = json_of(&calibrate(
        &write_csv(dir.path(), "r.csv", &rad, WITH_T),
        &[],
    ));
    let b = json_of(&calibrate(
        &write_csv(dir.path(), "d.csv", &deg, WITH_T),
        &[],
    ));
    assert_eq!(a["method"], b["method"]);
    for i in 0..3 {
        let (x, y) = (
            a["offset"][i].as_f64().unwrap(),
            b["offset"][i].as_f64().unwrap(),
        );
        assert!((x - y).abs() < 1e-9, "{x} {y}");
        for j in 0..3 {
            let (x, y) = (
                a["matrix"][i][j].as_f64().unwrap(),
                b["matrix"][i][j].as_f64().unwrap(),
            );
            assert!((x - y).abs() < 1e-9, "{x} {y}");
        }
    }
}

#[test]
fn without_time_stamps_the_unit_is_undetermined() {
    let dir = tempfile::tempdir().unwrap();
    let sim = simulate(&SimConfig::paper_protocol(35))
        .unwrap()
        .with_gyro_frame(&Matrix3::identity(), DEG);
    let p = write_csv(
        dir.path(),
        "not.csv",
        &sim,
        Csv {
            time: false,
            turn: Turn::None,
        },
    );
    let doc = json_of(&calibrate(&p, &[]));
    assert_eq!(doc["gyro"]["how"], "undetermined");
    assert!(doc["gyro"]["unit"].is_null());
    assert_eq!(doc["method"], "accel");
    assert!(
        warnings(&doc)
            .iter()
            .any(|w| w.contains("unit is undetermined") && w.contains("--gyro-unit")),
        "{:?}",
        warnings(&doc)
    );
}

#[test]
fn a_gyro_mounted_90_degrees_and_a_flipped_gyro_axis_are_reported() {
    let dir = tempfile::tempdir().unwrap();
    let frame = Matrix3::new(0.0, -1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0);
    let sim = simulate(&SimConfig::paper_protocol(36))
        .unwrap()
        .with_gyro_frame(&frame, 1.0);
    let doc = json_of(&calibrate(
        &write_csv(dir.path(), "rot.csv", &sim, WITH_T),
        &[],
    ));
    assert_eq!(doc["gyro"]["reference"], "accelerometer");
    assert_eq!(doc["gyro"]["axes"], serde_json::json!(["-y", "+x", "+z"]));
    assert_eq!(doc["gyro"]["agrees"], false);

    let flip = Matrix3::from_diagonal(&nalgebra::Vector3::new(-1.0, 1.0, 1.0));
    let sim = simulate(&SimConfig::paper_protocol(37))
        .unwrap()
        .with_gyro_frame(&flip, DEG);
    let doc = json_of(&calibrate(
        &write_csv(dir.path(), "flip.csv", &sim, WITH_T),
        &[],
    ));
    assert_eq!(doc["gyro"]["unit"], "deg/s");
    assert_eq!(doc["gyro"]["flipped_axes"], serde_json::json!(["x"]));
    assert!(
        warnings(&doc)
            .iter()
            .any(|w| w.contains("gyro's x axis reads the opposite sign of the accelerometer's")),
        "{:?}",
        warnings(&doc)
    );
}

#[test]
fn a_nan_accelerometer_cell_drops_that_sample_not_the_method() {
    let dir = tempfile::tempdir().unwrap();
    let sim = simulate(&SimConfig::paper_protocol(38)).unwrap();
    let p = write_csv(dir.path(), "clean.csv", &sim, WITH_T);
    let clean = json_of(&calibrate(&p, &[]));
    // Sample 40 is on file line 43: its ay becomes nan.
    let body = std::fs::read_to_string(&p).unwrap();
    let mut lines: Vec<String> = body.lines().map(str::to_string).collect();
    let mut f: Vec<String> = lines[42].split(',').map(str::to_string).collect();
    f[5] = "nan".into();
    lines[42] = f.join(",");
    let q = dir.path().join("nan.csv");
    std::fs::write(&q, lines.join("\n") + "\n").unwrap();
    let doc = json_of(&calibrate(&q, &[]));
    assert_eq!(doc["method"], clean["method"]);
    assert_eq!(doc["method"], "accel");
    let w = warnings(&doc);
    assert!(
        w.iter()
            .any(|w| w.contains("accelerometer (columns ax, ay, az)") && w.contains("line 43")),
        "{w:?}"
    );
    // A bad number names its column and line.
    let mut lines2 = lines.clone();
    let mut f: Vec<String> = lines2[50].split(',').map(str::to_string).collect();
    f[8] = "x1".into();
    lines2[50] = f.join(",");
    let r = dir.path().join("bad.csv");
    std::fs::write(&r, lines2.join("\n") + "\n").unwrap();
    let out = calibrate(&r, &[]);
    assert_eq!(out.status.code(), Some(2));
    assert!(
        text(&out.stderr).contains("line 51, column gy: 'x1' is not a number"),
        "{}",
        text(&out.stderr)
    );
}

#[test]
fn empty_and_partial_turn_columns_detect_the_missing_turns() {
    let dir = tempfile::tempdir().unwrap();
    let sim = simulate(&SimConfig::paper_protocol(39)).unwrap();
    let p = write_csv(
        dir.path(),
        "empty.csv",
        &sim,
        Csv {
            time: true,
            turn: Turn::Empty,
        },
    );
    let doc = json_of(&calibrate(&p, &["--method", "mle"]));
    assert!(
        warnings(&doc)
            .iter()
            .any(|w| w.starts_with("the turn column is empty everywhere: detected 3 turn(s)")),
        "{:?}",
        warnings(&doc)
    );
    let p = write_csv(
        dir.path(),
        "partial.csv",
        &sim,
        Csv {
            time: true,
            turn: Turn::OnlyZ,
        },
    );
    let doc = json_of(&calibrate(&p, &["--method", "mle"]));
    assert!(
        warnings(&doc)
            .iter()
            .any(|w| w
                .starts_with("turns labelled in the input: z; detected from the accelerometer")),
        "{:?}",
        warnings(&doc)
    );
    let det = doc["quality"]["detected_turns"].as_array().unwrap();
    let axes: Vec<&str> = det.iter().map(|t| t["axis"].as_str().unwrap()).collect();
    assert_eq!(axes, ["y", "x"]);
}

/// A text-line log.bin of the simulation (its gyro printed in rad/s:
/// π/180 printed units per deg/s).
fn write_log(dir: &Path, sim: &Simulation) -> PathBuf {
    let p = dir.join("half.bin");
    let f = std::fs::File::create(&p).unwrap();
    let mut w = LogWriter::create(f, &Header::lines(DEG)).unwrap();
    for i in 0..sim.len() {
        w.append(&Record::Lines(LinesRecord {
            seq: i as u32,
            t_ns: (sim.time[i] * 1e9) as u64,
            // Accelerometer and gyro present (status bits 8 and 9).
            status: (1 << 8) | (1 << 9),
            mag: sim.mag[i],
            accel: Some(sim.accel[i]),
            gyro: Some(sim.gyro[i]),
        }))
        .unwrap();
    }
    w.finish().unwrap();
    p
}

#[test]
fn half_a_log_bin_gives_every_reason_in_its_own_terms() {
    let dir = tempfile::tempdir().unwrap();
    let mut cfg = SimConfig::paper_protocol(40);
    cfg.turns.truncate(2);
    let sim = simulate(&cfg).unwrap();
    let p = write_log(dir.path(), &sim);
    let out = calibrate(&p, &[]);
    let doc = json_of(&out);
    let w = warnings(&doc);
    let accel = w
        .iter()
        .position(|w| w.starts_with("auto: candidate 'accel' refused"))
        .unwrap_or_else(|| panic!("{w:?}"));
    let mle = w
        .iter()
        .position(|w| {
            w.starts_with("auto: candidate 'mle' refused")
                && w.contains("the log.bin holds no full turn about body x")
        })
        .unwrap_or_else(|| panic!("{w:?}"));
    assert!(accel < mle);
    assert!(!w.iter().any(|w| w.contains("column")), "{w:?}");
    let c = doc["auto"]["candidates"].as_array().unwrap();
    assert_eq!(c[0]["method"], "accel");
    assert_eq!(c[0]["outcome"], "refused");
    assert_eq!(c[1]["method"], "mle");
    assert_eq!(c[1]["outcome"], "refused");
    assert_eq!(doc["gyro"]["how"], "declared");
    assert_eq!(doc["gyro"]["declared"], "rad/s (the log.bin format)");
}
