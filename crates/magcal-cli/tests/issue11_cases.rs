//! The cases of issue 11's first list that no other end-to-end test ran
//! through the `magcal` binary: x or y negated with turns only, and the
//! predicted heading error under tilted turns against the actual one.
//! (The others: `conventions_gyro.rs`, `conventions_signs.rs`,
//! `heading_error.rs`, `real_sunsided.rs`.)

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::Output;

use assert_cmd::cargo::cargo_bin_cmd;
use magcal_core::simulate::{SimConfig, Simulation, simulate};
use nalgebra::{Matrix3, Vector3};

fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

fn calibrate(csv: &Path, extra: &[&str]) -> (Output, Option<serde_json::Value>) {
    let o = cargo_bin_cmd!("magcal")
        .arg("calibrate")
        .arg(csv)
        .args(["--json", "-"])
        .args(extra)
        .output()
        .expect("magcal runs");
    let doc = (o.status.code() == Some(0))
        .then(|| serde_json::from_slice(&o.stdout).expect("the JSON parses"));
    (o, doc)
}

/// The simulation as a CSV, the magnetometer remapped by `p`: with the
/// accelerometer (specific force) and the turn labels, or the labels only.
fn write_csv(dir: &Path, name: &str, s: &Simulation, p: &Matrix3<f64>, accel: bool) -> PathBuf {
    let mut out = String::from(if accel {
        "mx,my,mz,ax,ay,az,turn\n"
    } else {
        "mx,my,mz,turn\n"
    });
    for i in 0..s.mag.len() {
        let m = p * Vector3::from(s.mag[i]);
        let l = s.turns[i].map_or("", |a| a.as_str());
        if accel {
            let a = s.accel[i];
            let _ = writeln!(
                out,
                "{},{},{},{},{},{},{l}",
                m.x, m.y, m.z, a[0], a[1], a[2]
            );
        } else {
            let _ = writeln!(out, "{},{},{},{l}", m.x, m.y, m.z);
        }
    }
    let path = dir.join(name);
    std::fs::write(&path, out).unwrap();
    path
}

fn matrix(doc: &serde_json::Value) -> Matrix3<f64> {
    Matrix3::from_fn(|i, j| doc["matrix"][i][j].as_f64().unwrap())
}

fn offset(doc: &serde_json::Value) -> Vector3<f64> {
    Vector3::from_fn(|i, _| doc["offset"][i].as_f64().unwrap())
}

/// How far `T P C` is from a multiple of the identity; infinite for a
/// wrong handedness (a heading 180° off somewhere).
fn misfit(t: &Matrix3<f64>, p: &Matrix3<f64>, s: &Simulation) -> f64 {
    let m = t * p * s.truth.distortion;
    let det = m.determinant();
    if !(det > 0.0) {
        return f64::INFINITY;
    }
    (m / det.cbrt() - Matrix3::identity()).abs().max()
}

#[test]
fn x_or_y_negated_with_turns_only_is_never_a_confident_wrong_heading() {
    // Issue 11 on main 119a290: paper 104° with no warning, full/mle 180°.
    let dir = tempfile::tempdir().unwrap();
    let mut cfg = SimConfig::paper_protocol(11);
    for t in &mut cfg.turns {
        t.samples = 360;
    }
    let s = simulate(&cfg).unwrap();
    for (axis, p) in [
        ("mx", Matrix3::from_diagonal(&Vector3::new(-1.0, 1.0, 1.0))),
        ("my", Matrix3::from_diagonal(&Vector3::new(1.0, -1.0, 1.0))),
    ] {
        let csv = write_csv(dir.path(), &format!("{axis}.csv"), &s, &p, false);
        for method in ["paper", "full", "mle"] {
            let (o, _) = calibrate(&csv, &["--method", method]);
            let err = text(&o.stderr);
            assert_eq!(o.status.code(), Some(1), "{method} {axis}: {err}");
            assert!(
                err.contains("the signs of the data are not settled"),
                "{err}"
            );
            assert!(
                err.contains(&format!("{axis} looks negated")),
                "{method}: {err}"
            );
            assert!(!err.contains("gap of"), "{err}");
            let (o, doc) = calibrate(&csv, &["--method", method, "--mag-handedness", "mirrored"]);
            let doc = doc.unwrap_or_else(|| panic!("{method} {axis}: {}", text(&o.stderr)));
            // Measured: below 1.7e-3 for every method (conventions_signs.rs).
            let e = misfit(&matrix(&doc), &p, &s);
            assert!(e < 5e-3, "{method} {axis}: misfit {e}");
            assert_eq!(doc["conventions"]["mag_handedness"], "mirrored");
            assert!(
                doc["warnings"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .any(|w| w.as_str().unwrap().contains("the magnetometer is mirrored")),
                "{}",
                doc["warnings"]
            );
        }
    }
}

/// Predicted and actual level-turn heading errors of `method` on turns
/// tilted by `tilt` degrees, for each seed.
fn tilted(method: &str, tilt: f64, accel: bool, seeds: std::ops::Range<u64>) -> Vec<(f64, f64)> {
    let dir = tempfile::tempdir().unwrap();
    seeds
        .map(|seed| {
            let mut cfg = SimConfig::paper_protocol(seed);
            for t in &mut cfg.turns {
                t.tilt_deg = tilt;
            }
            let s = simulate(&cfg).unwrap();
            let csv = write_csv(dir.path(), "tilted.csv", &s, &Matrix3::identity(), accel);
            let tt = tilt.to_string();
            let mut args = vec!["--method", method];
            if !accel {
                args.extend(["--turn-tilt", &tt]);
            }
            let (o, doc) = calibrate(&csv, &args);
            let doc = doc.unwrap_or_else(|| panic!("{method} seed {seed}: {}", text(&o.stderr)));
            let h = &doc["heading_error"];
            if accel {
                for t in h["turn_tilts"].as_array().unwrap() {
                    assert_eq!(t["source"], "accelerometer", "{t}");
                    let d = t["tilt_deg"].as_f64().unwrap();
                    assert!(
                        (d - tilt).abs() < 0.05 + 0.02 * tilt,
                        "{method} seed {seed}: {t}"
                    );
                }
            }
            let predicted = h["level_turn_deg"].as_f64().unwrap();
            let actual = s.truth.heading_error_deg(&offset(&doc), &matrix(&doc));
            (predicted, actual)
        })
        .collect()
}

fn rms(v: impl Iterator<Item = f64>) -> f64 {
    let v: Vec<f64> = v.collect();
    (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt()
}

#[test]
fn the_predicted_heading_error_under_tilt_covers_the_actual_one() {
    // Issue 11 on main 119a290: mle at 0.3° predicted 0.008° for 0.66°
    // actual, at 3° 0.07° for 5.9°.
    for tilt in [0.3, 3.0] {
        for method in ["mle", "full"] {
            // The accelerometer measures each turn's tilt: seed by seed.
            let r = tilted(method, tilt, true, 0..4);
            eprintln!("{method} {tilt} deg, accelerometer: (predicted, actual) {r:?}");
            for (p, a) in &r {
                assert!((0.5..=2.0).contains(&(p / a)), "{method} {tilt}: {r:?}");
            }
            // Turns only, told the tilt as an allowance: over the seeds.
            let r = tilted(method, tilt, false, 0..6);
            let ratio = rms(r.iter().map(|x| x.0)) / rms(r.iter().map(|x| x.1));
            eprintln!("{method} {tilt} deg, turns only: ratio {ratio:.2}");
            assert!(
                (0.33..=3.0).contains(&ratio),
                "{method} {tilt}: {ratio} {r:?}"
            );
        }
    }
}
