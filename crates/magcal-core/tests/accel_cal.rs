//! Accelerometer calibration from static poses, against the simulator's
//! known distortion, and its firmware exports against transliterated
//! firmware corrections:
//! - ArduPilot `libraries/AP_InertialSensor/AP_InertialSensor_Backend.cpp`
//!   (`_rotate_and_correct_accel`: `accel -= offset; accel.x *= scale.x …`);
//! - PX4 `src/lib/sensor_calibration/Accelerometer.cpp` (`Correct`:
//!   `_rotation * ((sample - _thermal_offset - _offset).emult(_scale))`).

use std::collections::HashMap;

use magcal_core::Error;
use magcal_core::accel_cal::{
    AccelCalibration, AccelModel, PoseOptions, STANDARD_GRAVITY, calibrate_accel, simulate_poses,
};
use magcal_core::export::accel;
use nalgebra::{Matrix3, Vector3};

type V = Vector3<f64>;

const NOISE: f64 = 0.02; // m/s², per sample and axis
const HOLD: usize = 200;
const MOVES: usize = 100;

fn faces() -> Vec<V> {
    vec![V::x(), -V::x(), V::y(), -V::y(), V::z(), -V::z()]
}

/// Twelve well-spread directions: the six faces and six tilted poses.
fn twelve() -> Vec<V> {
    let mut d = faces();
    d.extend([
        V::new(1.0, 1.0, 1.0),
        V::new(-1.0, 1.0, -1.0),
        V::new(1.0, -1.0, -1.0),
        V::new(-1.0, -1.0, 1.0),
        V::new(1.0, 0.0, -1.0),
        V::new(0.0, -1.0, 1.0),
    ]);
    d
}

fn true_offset() -> V {
    V::new(0.31, -0.22, 0.45)
}

/// A symmetric C (scale and cross-axis terms, no rotation).
fn true_symmetric() -> Matrix3<f64> {
    Matrix3::new(
        1.02, 0.008, -0.005, //
        0.008, 0.985, 0.012, //
        -0.005, 0.012, 1.01,
    )
}

fn opts(model: AccelModel) -> PoseOptions {
    PoseOptions {
        model,
        ..PoseOptions::default()
    }
}

fn run(dirs: &[V], c: Matrix3<f64>, model: AccelModel, seed: u64) -> AccelCalibration {
    let sim = simulate_poses(
        dirs,
        true_offset(),
        c,
        STANDARD_GRAVITY,
        NOISE,
        HOLD,
        MOVES,
        seed,
    )
    .unwrap();
    calibrate_accel(&sim.accel, None, &opts(model)).unwrap()
}

#[test]
fn twelve_poses_recover_offset_scale_and_cross_axis() {
    // Seed 7. Measured: offset error 1.5e-3 m/s² (σ 8.4e-4), C error 2.4e-4.
    let cal = run(&twelve(), true_symmetric(), AccelModel::Auto, 7);
    assert_eq!(cal.model, AccelModel::Symmetric);
    assert_eq!(cal.orientations, 12);
    assert_eq!(cal.poses.len(), 12);
    assert_eq!(cal.dof, 3);
    assert!((cal.gravity - STANDARD_GRAVITY).abs() < 1e-12);
    let eb = (cal.offset - true_offset()).amax();
    let ec = (cal.matrix - true_symmetric()).amax();
    println!(
        "offset err {eb:.2e}, C err {ec:.2e}, sigma b {:?}",
        cal.offset_sigma
    );
    assert!(eb < 5e-3, "offset error {eb}");
    assert!(ec < 1e-3, "matrix error {ec}");
    // The σ are of the size of the error (noise 0.02 over 200 samples).
    for i in 0..3 {
        assert!(cal.offset_sigma[i] > 1e-4 && cal.offset_sigma[i] < 1e-2);
        assert!((cal.offset[i] - true_offset()[i]).abs() < 5.0 * cal.offset_sigma[i]);
    }
    assert!(cal.residual_rms < 0.01, "{}", cal.residual_rms);
    assert!(cal.chi2_per_dof.unwrap() < 10.0);
}

#[test]
fn six_faces_recover_the_rotation_too() {
    // A rotation of 1.5° about z and 1° about x on top of the scale.
    let r = nalgebra::Rotation3::from_euler_angles(1f64.to_radians(), 0.0, 1.5f64.to_radians());
    let c = r.matrix() * true_symmetric();
    // Seed 11. Measured: offset error 5.7e-4 m/s², C error 1.8e-4.
    let cal = run(&faces(), c, AccelModel::Auto, 11);
    assert_eq!(cal.model, AccelModel::SixFace);
    assert_eq!(cal.dof, 6);
    let eb = (cal.offset - true_offset()).amax();
    let ec = (cal.matrix - c).amax();
    println!("six-face: offset err {eb:.2e}, C err {ec:.2e}");
    assert!(eb < 3e-3, "offset error {eb}");
    assert!(ec < 1e-3, "matrix error {ec}");
}

#[test]
fn six_faces_diagonal_is_exact_and_says_so() {
    let c = Matrix3::from_diagonal(&V::new(1.02, 0.985, 1.01));
    let cal = run(&faces(), c, AccelModel::Diagonal, 3);
    assert_eq!(cal.model, AccelModel::Diagonal);
    assert_eq!(cal.dof, 0);
    assert!(cal.chi2_per_dof.is_none());
    assert!(
        cal.warnings.iter().any(|w| w.contains("no residual")),
        "{:?}",
        cal.warnings
    );
    assert!((cal.offset - true_offset()).amax() < 1e-2);
    assert!((cal.matrix - c).amax() < 2e-3);
    // Exact fit: the residuals vanish.
    assert!(cal.residual_rms < 1e-6, "{}", cal.residual_rms);
}

#[test]
fn too_few_poses_are_refused_naming_the_missing_faces() {
    let dirs = vec![V::x(), -V::x(), V::y(), V::z()];
    let sim = simulate_poses(
        &dirs,
        true_offset(),
        true_symmetric(),
        STANDARD_GRAVITY,
        NOISE,
        HOLD,
        MOVES,
        5,
    )
    .unwrap();
    let err = calibrate_accel(&sim.accel, None, &PoseOptions::default()).unwrap_err();
    match &err {
        Error::TooFewPoses { got, need, missing } => {
            assert_eq!((*got, *need), (4, 6));
            assert!(missing.contains("−y up"), "{missing}");
            assert!(missing.contains("−z up"), "{missing}");
            assert!(!missing.contains("+x up"), "{missing}");
        }
        e => panic!("{e}"),
    }
    // The symmetric model asked for with the six faces only.
    let sim = simulate_poses(
        &faces(),
        true_offset(),
        true_symmetric(),
        STANDARD_GRAVITY,
        NOISE,
        HOLD,
        MOVES,
        5,
    )
    .unwrap();
    let err = calibrate_accel(&sim.accel, None, &opts(AccelModel::Symmetric)).unwrap_err();
    assert!(
        matches!(
            err,
            Error::TooFewPoses {
                got: 6,
                need: 9,
                ..
            }
        ),
        "{err}"
    );
}

#[test]
fn repeated_poses_are_one_orientation() {
    let mut dirs = faces();
    dirs.extend(faces());
    let c = Matrix3::from_diagonal(&V::new(1.02, 0.985, 1.01));
    let cal = run(&dirs, c, AccelModel::Auto, 9);
    assert_eq!(cal.poses.len(), 12);
    assert_eq!(cal.orientations, 6);
    assert_eq!(cal.model, AccelModel::SixFace);
}

#[test]
fn units_of_g_are_recognised() {
    let sim = simulate_poses(
        &twelve(),
        true_offset() / STANDARD_GRAVITY,
        true_symmetric(),
        1.0,
        NOISE / STANDARD_GRAVITY,
        HOLD,
        MOVES,
        7,
    )
    .unwrap();
    let cal = calibrate_accel(&sim.accel, None, &PoseOptions::default()).unwrap();
    assert_eq!(cal.gravity, 1.0);
    assert!((cal.offset * STANDARD_GRAVITY - true_offset()).amax() < 1e-2);
}

// ---------------------------------------------------------------- exports

fn ap_correct(p: &HashMap<String, f64>, a: V) -> V {
    // accel -= offset; accel.x *= scale.x; …
    let mut v = a;
    v.x -= p["INS_ACCOFFS_X"];
    v.y -= p["INS_ACCOFFS_Y"];
    v.z -= p["INS_ACCOFFS_Z"];
    v.x *= p["INS_ACCSCAL_X"];
    v.y *= p["INS_ACCSCAL_Y"];
    v.z *= p["INS_ACCSCAL_Z"];
    v
}

fn px4_correct(p: &HashMap<String, f64>, a: V) -> V {
    // _rotation (identity) * ((sample - thermal (0) - offset).emult(scale))
    let off = V::new(p["CAL_ACC0_XOFF"], p["CAL_ACC0_YOFF"], p["CAL_ACC0_ZOFF"]);
    let s = V::new(
        p["CAL_ACC0_XSCALE"],
        p["CAL_ACC0_YSCALE"],
        p["CAL_ACC0_ZSCALE"],
    );
    (a - off).component_mul(&s)
}

fn parse_ap(t: &str) -> HashMap<String, f64> {
    t.lines()
        .filter(|l| !l.starts_with('#') && !l.is_empty())
        .map(|l| {
            let (n, v) = l.split_once(',').unwrap();
            (n.into(), v.parse().unwrap())
        })
        .collect()
}

fn parse_px4(t: &str) -> HashMap<String, f64> {
    t.lines()
        .filter(|l| !l.starts_with('#') && !l.is_empty())
        .map(|l| {
            let f: Vec<&str> = l.split('\t').collect();
            (f[2].into(), f[3].parse().unwrap())
        })
        .collect()
}

fn check_exports(cal: &AccelCalibration, unit: f64) -> (f64, f64) {
    let ap = parse_ap(&accel::ardupilot(cal, 0).unwrap());
    let px = parse_px4(&accel::px4(cal, 0, Some(123)).unwrap());
    assert_eq!(px["CAL_ACC0_ID"], 123.0);
    let cost = accel::params(cal).unwrap().cost;
    let (mut worst_tilt, mut worst_rel) = (0.0f64, 0.0f64);
    for d in twelve() {
        // A raw reading (calibration unit) whose corrected value is g·d.
        let raw = cal.matrix.try_inverse().unwrap() * (d.normalize() * cal.gravity) + cal.offset;
        let ms2 = raw * unit; // the driver's m/s²
        let want = cal.matrix * (raw - cal.offset) * unit;
        for got in [ap_correct(&ap, ms2), px4_correct(&px, ms2)] {
            let rel = (got - want).norm() / want.norm();
            let tilt = (got.dot(&want) / (got.norm() * want.norm()))
                .clamp(-1.0, 1.0)
                .acos()
                .to_degrees();
            worst_rel = worst_rel.max(rel);
            worst_tilt = worst_tilt.max(tilt);
        }
    }
    assert!(
        worst_tilt <= cost.max_tilt_deg + 1e-4,
        "{worst_tilt} > {cost:?}"
    );
    (worst_rel, worst_tilt)
}

#[test]
fn diagonal_exports_reproduce_magcal_exactly() {
    let c = Matrix3::from_diagonal(&V::new(1.02, 0.985, 1.01));
    let cal = run(&faces(), c, AccelModel::Diagonal, 3);
    let (rel, _) = check_exports(&cal, 1.0);
    assert!(rel < 1e-6, "{rel}");
    assert!(
        accel::ardupilot(&cal, 0)
            .unwrap()
            .contains("Nothing of the correction is dropped")
    );
    // In units of g the offsets are converted to m/s².
    let mut g = cal.clone();
    g.offset /= STANDARD_GRAVITY;
    g.gravity = 1.0;
    let (rel, _) = check_exports(&g, STANDARD_GRAVITY);
    assert!(rel < 1e-6, "{rel}");
}

#[test]
fn cross_axis_exports_cost_what_they_state() {
    let cal = run(&twelve(), true_symmetric(), AccelModel::Symmetric, 7);
    let cost = accel::params(&cal).unwrap().cost;
    // 0.012 of cross-axis coupling: about 1 degree of tilt at worst.
    assert!(
        cost.max_tilt_deg > 0.3 && cost.max_tilt_deg < 2.0,
        "{cost:?}"
    );
    let (_, tilt) = check_exports(&cal, 1.0);
    // The twelve directions come close to the worst case.
    assert!(tilt > 0.5 * cost.max_tilt_deg, "{tilt} vs {cost:?}");
    let text = accel::ardupilot(&cal, 1).unwrap();
    assert!(text.contains("INS_ACC2OFFS_X,"), "{text}");
    assert!(text.contains("cross-axis terms of C are dropped"), "{text}");
}

#[test]
fn reversed_axis_is_refused() {
    let mut cal = run(&faces(), Matrix3::identity(), AccelModel::Diagonal, 3);
    cal.matrix[(1, 1)] = -1.0;
    assert!(accel::ardupilot(&cal, 0).is_err());
    assert!(accel::px4(&cal, 0, None).is_err());
}

#[test]
fn a_turning_gyro_vetoes_a_pose() {
    let sim = simulate_poses(
        &twelve(),
        true_offset(),
        true_symmetric(),
        STANDARD_GRAVITY,
        NOISE,
        HOLD,
        MOVES,
        7,
    )
    .unwrap();
    // The gyro reads 0.5 rad/s during the first pose, nothing elsewhere.
    let gyro: Vec<[f64; 3]> = (0..sim.accel.len())
        .map(|i| if i < HOLD { [0.0, 0.0, 0.5] } else { [0.0; 3] })
        .collect();
    let (poses, _) =
        magcal_core::accel_cal::detect_poses(&sim.accel, Some(&gyro), &PoseOptions::default())
            .unwrap();
    assert_eq!(poses.len(), 11);
    assert!(poses.iter().all(|p| p.start >= HOLD));
    let (poses, _) =
        magcal_core::accel_cal::detect_poses(&sim.accel, None, &PoseOptions::default()).unwrap();
    assert_eq!(poses.len(), 12);
    // A gyro of another length is refused.
    assert!(matches!(
        calibrate_accel(&sim.accel, Some(&gyro[1..]), &PoseOptions::default()),
        Err(Error::LengthMismatch { .. })
    ));
}

/// A MEMS gyro at rest reads its bias (here 4.5, −2 and 1 deg/s) plus
/// noise (0.1 deg/s): the rate is measured about the bias, so the still
/// poses are found — with the unit declared (deg/s, against 0.1 rad/s) and
/// without (against the typical window's rate) — and the pose the gyro
/// sees turning (30 deg/s) is still vetoed.
#[test]
fn a_biased_gyro_in_deg_s_finds_the_still_poses() {
    let sim = simulate_poses(
        &twelve(),
        true_offset(),
        true_symmetric(),
        STANDARD_GRAVITY,
        NOISE,
        HOLD,
        MOVES,
        7,
    )
    .unwrap();
    let mut state = 12345u64;
    let mut noise = || {
        // A sum of 12 uniforms: near-normal, σ = 1.
        (0..12)
            .map(|_| {
                state = state
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                (state >> 11) as f64 / (1u64 << 53) as f64
            })
            .sum::<f64>()
            - 6.0
    };
    let gyro: Vec<[f64; 3]> = (0..sim.accel.len())
        .map(|i| {
            let turn = if i < HOLD { 30.0 } else { 0.0 };
            [
                4.5 + 0.1 * noise(),
                -2.0 + 0.1 * noise(),
                1.0 + turn + 0.1 * noise(),
            ]
        })
        .collect();
    for to_rad in [None, Some(std::f64::consts::PI / 180.0)] {
        let opts = PoseOptions {
            gyro_to_rad: to_rad,
            ..PoseOptions::default()
        };
        let (poses, _) =
            magcal_core::accel_cal::detect_poses(&sim.accel, Some(&gyro), &opts).unwrap();
        assert_eq!(poses.len(), 11, "{to_rad:?}");
        assert!(poses.iter().all(|p| p.start >= HOLD), "{to_rad:?}");
    }
    // Declared (wrongly) as rad/s, the 0.1 of noise per axis is 0.1 rad/s:
    // the windows' rate about the bias (about 0.16) is above the 0.1 rad/s
    // limit and no pose is steady — a refusal, not a number.
    let opts = PoseOptions {
        gyro_to_rad: Some(1.0),
        ..PoseOptions::default()
    };
    let (poses, _) = magcal_core::accel_cal::detect_poses(&sim.accel, Some(&gyro), &opts).unwrap();
    assert!(poses.is_empty(), "{}", poses.len());
    // A unit that is not a positive number is refused.
    let opts = PoseOptions {
        gyro_to_rad: Some(0.0),
        ..PoseOptions::default()
    };
    assert!(matches!(
        magcal_core::accel_cal::detect_poses(&sim.accel, Some(&gyro), &opts),
        Err(Error::InvalidArgument(_))
    ));
}

#[test]
fn a_record_without_static_poses_names_all_six_faces() {
    // Pure motion: poses of one sample, each followed by motion.
    let sim = simulate_poses(
        &twelve(),
        true_offset(),
        true_symmetric(),
        STANDARD_GRAVITY,
        NOISE,
        1,
        100,
        2,
    )
    .unwrap();
    let err = calibrate_accel(&sim.accel, None, &PoseOptions::default()).unwrap_err();
    match err {
        Error::TooFewPoses {
            got: 0,
            need: 6,
            missing,
        } => {
            assert_eq!(missing.matches("no pose with").count(), 6, "{missing}");
        }
        e => panic!("{e}"),
    }
}
