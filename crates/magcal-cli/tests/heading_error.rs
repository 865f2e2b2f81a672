//! `magcal calibrate --turn-tilt` and the JSON's `heading_error`: the
//! allowance reaches the prediction of the turn-only methods, a measured
//! tilt replaces it where an accelerometer is present, and the ellipsoid
//! fallbacks predict nothing and say so.

use std::path::{Path, PathBuf};
use std::process::Output;

use assert_cmd::cargo::cargo_bin_cmd;
use serde_json::Value;

fn sample_path() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../data/sample_three_turns.csv")
}

fn run(args: &[&str]) -> Output {
    cargo_bin_cmd!("magcal")
        .args(args)
        .output()
        .expect("magcal runs")
}

fn json(o: &Output) -> Value {
    assert_eq!(
        o.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    serde_json::from_slice(&o.stdout).unwrap()
}

/// The shipped sample with only t, mx, my, mz and turn (no accelerometer,
/// no gyro).
fn turns_only_csv(dir: &Path) -> PathBuf {
    let text = std::fs::read_to_string(sample_path()).unwrap();
    let mut out = String::new();
    for line in text.lines().filter(|l| !l.starts_with('#')) {
        let f: Vec<&str> = line.split(',').collect();
        out.push_str(&format!("{},{},{},{},{}\n", f[0], f[1], f[2], f[3], f[10]));
    }
    let p = dir.join("turns_only.csv");
    std::fs::write(&p, out).unwrap();
    p
}

#[test]
fn turn_tilt_sets_the_allowance_of_the_turn_only_methods() {
    let dir = tempfile::tempdir().unwrap();
    let csv = turns_only_csv(dir.path());
    let csv = csv.to_str().unwrap();
    let mut level = Vec::new();
    for tilt in ["0", "0.05", "1"] {
        let doc = json(&run(&[
            "calibrate",
            csv,
            "--method",
            "mle",
            "--turn-tilt",
            tilt,
            "--json",
            "-",
        ]));
        let h = &doc["heading_error"];
        assert_eq!(h["observable"], true);
        let tilts = h["turn_tilts"].as_array().unwrap();
        assert_eq!(tilts.len(), 3, "{h}");
        for t in tilts {
            assert_eq!(t["source"], "allowance");
            assert_eq!(
                t["tilt_deg"].as_f64().unwrap(),
                tilt.parse::<f64>().unwrap()
            );
        }
        level.push(h["level_turn_deg"].as_f64().unwrap());
        assert!(h["all_attitudes_deg"].as_f64().unwrap() > 0.0);
        // the noise-only field keeps its meaning
        let noise = doc["uncertainty"]["predicted_heading_error_deg"]
            .as_f64()
            .unwrap();
        assert!(noise < 0.05, "{noise}");
    }
    // 0: the noise alone (~0.01°); 1°: about 2° of heading at I = 71°.
    assert!(level[0] < 0.05, "{level:?}");
    assert!(level[1] > level[0] && level[1] < 0.2, "{level:?}");
    assert!((1.5..3.0).contains(&level[2]), "{level:?}");
    // The default is the hand-held 1°.
    let doc = json(&run(&["calibrate", csv, "--method", "mle", "--json", "-"]));
    assert_eq!(
        doc["heading_error"]["level_turn_deg"].as_f64().unwrap(),
        level[2]
    );
    // The text report shows the parts.
    let o = run(&["calibrate", csv, "--method", "mle", "--turn-tilt", "0.05"]);
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(text.contains("turn tilt part"), "{text}");
}

#[test]
fn a_bad_turn_tilt_is_a_usage_error() {
    for bad in ["-1", "nan", "45"] {
        let o = run(&[
            "calibrate",
            sample_path().to_str().unwrap(),
            &format!("--turn-tilt={bad}"),
        ]);
        assert_eq!(o.status.code(), Some(2), "{bad}");
        assert!(
            String::from_utf8_lossy(&o.stderr).contains("turn_tilt"),
            "{bad}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
    }
}

#[test]
fn an_accelerometer_measures_the_tilt_and_fallbacks_predict_nothing() {
    let sample = sample_path();
    let sample = sample.to_str().unwrap();
    let doc = json(&run(&[
        "calibrate",
        sample,
        "--method",
        "full",
        "--json",
        "-",
    ]));
    let h = &doc["heading_error"];
    for t in h["turn_tilts"].as_array().unwrap() {
        assert_eq!(t["source"], "accelerometer");
        // the sample's turns are untilted: the accelerometer says so
        assert!(t["tilt_deg"].as_f64().unwrap() < 0.05, "{t}");
    }
    for m in ["sphere", "diag", "sym"] {
        let doc = json(&run(&["calibrate", sample, "--method", m, "--json", "-"]));
        let h = &doc["heading_error"];
        assert_eq!(h["observable"], false, "{m}");
        assert!(h["level_turn_deg"].is_null() && h["all_attitudes_deg"].is_null());
        assert!(
            doc["warnings"]
                .as_array()
                .unwrap()
                .iter()
                .any(|w| w.as_str().unwrap().contains("no heading-error prediction")),
            "{m}: {}",
            doc["warnings"]
        );
    }
}
