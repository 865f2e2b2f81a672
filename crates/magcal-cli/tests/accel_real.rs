//! `magcal calibrate --sensor accel` on real recordings: the still poses of
//! the sunsided data set 2 (tests/data/real/sunsided_set2/
//! unmoved-three-poses.csv, EUPL-1.2: three captures of one MPU6050 held
//! still with z, x and y vertical). Three orientations are all the real
//! recordings in the repository hold (no capture has the board with x
//! down; the hand-held spheres have no still pose magcal finds), so the
//! accelerometer model cannot be fitted: the refusal must name exactly the
//! three orientations missing.
//!
//! Measured on these poses (the raw readings, g): |a| = 1.0346 (z
//! vertical), 0.9968 (x vertical), 1.0150 (y vertical) — a scale error of
//! up to 3.5 % that a six-pose recording would calibrate.

use std::path::PathBuf;

use assert_cmd::cargo::cargo_bin_cmd;

fn fixture() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../tests/data/real/sunsided_set2/unmoved-three-poses.csv")
}

fn calibrate(path: &std::path::Path) -> (Option<i32>, String) {
    let out = cargo_bin_cmd!("magcal")
        .args(["calibrate", "--sensor", "accel"])
        .arg(path)
        .output()
        .expect("magcal runs");
    (out.status.code(), String::from_utf8(out.stderr).unwrap())
}

/// The accelerometer columns only (t, ax, ay, az), as a CSV next to `dir`.
fn without_gyro(dir: &std::path::Path) -> PathBuf {
    let text = std::fs::read_to_string(fixture()).unwrap();
    let mut out = String::new();
    for line in text.lines().filter(|l| !l.starts_with('#')) {
        let f: Vec<&str> = line.split(',').collect();
        out.push_str(&[f[0], f[4], f[5], f[6]].join(","));
        out.push('\n');
    }
    let p = dir.join("accel-only.csv");
    std::fs::write(&p, out).unwrap();
    p
}

#[test]
fn three_real_still_poses_are_refused_naming_the_three_missing_orientations() {
    let dir = tempfile::tempdir().unwrap();
    let (code, err) = calibrate(&without_gyro(dir.path()));
    assert_eq!(code, Some(1), "{err}");
    assert!(
        err.contains("only 3 distinct static poses") && err.contains("at least 6"),
        "{err}"
    );
    // The MPU6050 reports gravity (an axis pointing up reads −1 g): the
    // poses read az ≈ −g, ax ≈ −g and ay ≈ +g; the other three are missing.
    for missing in ["ax ≈ +g", "ay ≈ −g", "az ≈ +g"] {
        assert!(
            err.contains(&format!("no pose with {}", face(missing))),
            "{missing}: {err}"
        );
    }
    for present in ["ax ≈ −g", "ay ≈ +g", "az ≈ −g"] {
        assert!(!err.contains(&format!("({present})")), "{present}: {err}");
    }
}

/// The face name magcal prints for a reading (`magcal_core::accel_cal::FACES`).
fn face(reading: &str) -> String {
    let i = magcal_core::accel_cal::FACES
        .iter()
        .position(|f| f.contains(reading))
        .expect("a face");
    magcal_core::accel_cal::FACES[i].to_string()
}

/// With the recorded gyro (deg/s, biased by about 4.5 deg/s at rest) the
/// still record gives the same three poses as without it: the pose
/// detector measures the rate about the gyro's bias (the median window
/// mean where the accelerometer is steady), and with the unit undeclared
/// compares it with the typical window's rate; declared as deg/s, with
/// 0.1 rad/s. (Before the bias was removed, no window passed: "only 0
/// distinct static poses".)
#[test]
fn with_its_biased_gyro_the_still_record_gives_the_same_three_poses() {
    let (code, err) = calibrate(&fixture());
    assert_eq!(code, Some(1), "{err}");
    assert!(err.contains("only 3 distinct static poses"), "{err}");
    for missing in ["ax ≈ +g", "ay ≈ −g", "az ≈ +g"] {
        assert!(
            err.contains(&format!("no pose with {}", face(missing))),
            "{missing}: {err}"
        );
    }
    let out = cargo_bin_cmd!("magcal")
        .args(["calibrate", "--sensor", "accel", "--gyro-unit", "deg/s"])
        .arg(fixture())
        .output()
        .expect("magcal runs");
    let err = String::from_utf8(out.stderr).unwrap();
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(err.contains("only 3 distinct static poses"), "{err}");
}
