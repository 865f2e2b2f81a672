//! The gyro's unit and frame from the data, optional channels with holes,
//! and turn labels given in part (issue 11, items 1, 3 and 5).

use std::f64::consts::PI;

use magcal_core::methods::channels::{InputKind, Origin};
use magcal_core::methods::gyro::{GyroOptions, GyroUnit};
use magcal_core::methods::{Input, Options, calibrate};
use magcal_core::simulate::{SimConfig, Simulation, simulate};
use magcal_core::{Axis, Error, Method};
use nalgebra::Matrix3;

const DEG: f64 = PI / 180.0;

fn opts() -> Options {
    Options {
        bootstrap_runs: 0,
        ..Options::default()
    }
}

fn imu(sim: &Simulation) -> Input<'_> {
    Input::new(&sim.mag)
        .with_accel(&sim.accel)
        .with_gyro(&sim.gyro)
        .with_time(&sim.time)
}

/// The protocol with each turn taking `seconds` at `rate_hz`.
fn protocol(seed: u64, seconds: f64, rate_hz: f64) -> SimConfig {
    let mut cfg = SimConfig::paper_protocol(seed);
    cfg.rate_hz = rate_hz;
    for t in &mut cfg.turns {
        t.samples = (seconds * rate_hz).round() as usize;
    }
    cfg
}

#[test]
fn fast_rotation_in_rad_s_is_measured_as_rad_s() {
    // One revolution in 1.05 s: about 6 rad/s (unevenness 0.3: up to 7.8).
    let sim = simulate(&protocol(11, 2.0 * PI / 6.0, 200.0)).unwrap();
    let cal = calibrate(Method::Auto, &imu(&sim), &opts()).unwrap();
    let g = cal.gyro.as_ref().unwrap();
    assert_eq!(g.how, "measured", "{g:?}");
    assert_eq!(g.unit.as_deref(), Some("rad/s"));
    let (s, e) = (g.scale.unwrap(), g.scale_sigma.unwrap());
    // Seed 11: scale 1.00x, σ well below 1 %.
    assert!((s - 1.0).abs() < 0.03, "{s} ± {e}");
    assert!(e < 0.01, "{e}");
    assert_eq!(g.agrees, Some(true), "{g:?}");
    assert!(g.axes_angle_deg.unwrap() < 3.0, "{g:?}");
}

#[test]
fn slow_rotation_in_deg_s_is_measured_as_deg_s() {
    // One revolution in 180 s: 2 deg/s, sampled at 20 Hz.
    let sim = simulate(&protocol(12, 180.0, 20.0))
        .unwrap()
        .with_gyro_frame(&Matrix3::identity(), DEG);
    let cal = calibrate(Method::Auto, &imu(&sim), &opts()).unwrap();
    let g = cal.gyro.as_ref().unwrap();
    assert_eq!(g.how, "measured", "{g:?}");
    assert_eq!(g.unit.as_deref(), Some("deg/s"));
    let s = g.scale.unwrap() / DEG;
    assert!((s - 1.0).abs() < 0.05, "{s}");
    assert_eq!(cal.method, Method::Accel, "{:?}", cal.warnings);
    assert!(sim.truth.heading_error_deg(&cal.offset, &cal.matrix) < 0.1);
}

#[test]
fn the_same_recording_in_rad_s_or_deg_s_gives_the_same_calibration() {
    let rad = simulate(&SimConfig::paper_protocol(13)).unwrap();
    let deg = rad.clone().with_gyro_frame(&Matrix3::identity(), DEG);
    let a = calibrate(Method::Auto, &imu(&rad), &opts()).unwrap();
    let b = calibrate(Method::Auto, &imu(&deg), &opts()).unwrap();
    assert_eq!(a.method, Method::Accel);
    assert_eq!(a.method, b.method);
    assert_eq!(b.gyro.as_ref().unwrap().unit.as_deref(), Some("deg/s"));
    let d = (a.matrix - b.matrix).abs().max() + (a.offset - b.offset).abs().max();
    assert!(d < 1e-9, "{d:e}");
    // A declared unit gives the same result again, without time stamps.
    let o = Options {
        gyro: GyroOptions {
            unit: Some(GyroUnit::DegPerS),
            declared_by: None,
        },
        ..opts()
    };
    let input = Input::new(&deg.mag)
        .with_accel(&deg.accel)
        .with_gyro(&deg.gyro);
    let c = calibrate(Method::Auto, &input, &o).unwrap();
    assert_eq!(c.gyro.as_ref().unwrap().how, "declared");
    let d = (a.matrix - c.matrix).abs().max();
    assert!(d < 1e-9, "{d:e}");
}

#[test]
fn a_declared_unit_the_data_contradict_is_refused() {
    let sim = simulate(&SimConfig::paper_protocol(14))
        .unwrap()
        .with_gyro_frame(&Matrix3::identity(), DEG);
    let o = Options {
        gyro: GyroOptions {
            unit: Some(GyroUnit::RadPerS),
            declared_by: Some("--gyro-unit".into()),
        },
        ..opts()
    };
    let e = calibrate(Method::Auto, &imu(&sim), &o).unwrap_err();
    assert!(matches!(e, Error::DataCondition(_)), "{e}");
    let m = e.to_string();
    assert!(m.contains("declared rad/s (--gyro-unit)"), "{m}");
    assert!(m.contains("the gyro reads deg/s"), "{m}");
}

#[test]
fn without_time_stamps_or_a_declaration_the_unit_is_undetermined() {
    // deg/s: 50 deg/s during the turns is 50 "rad/s" — with the rate test
    // the accelerometer method would see no static sample.
    let sim = simulate(&SimConfig::paper_protocol(15))
        .unwrap()
        .with_gyro_frame(&Matrix3::identity(), DEG);
    let input = Input::new(&sim.mag)
        .with_accel(&sim.accel)
        .with_gyro(&sim.gyro);
    let cal = calibrate(Method::Auto, &input, &opts()).unwrap();
    let g = cal.gyro.as_ref().unwrap();
    assert_eq!(g.how, "undetermined");
    assert_eq!(g.unit, None);
    assert_eq!(cal.method, Method::Accel);
    assert!(
        cal.warnings
            .iter()
            .any(|w| w.contains("unit is undetermined") && w.contains("no time stamps")),
        "{:?}",
        cal.warnings
    );
}

#[test]
fn a_gyro_mounted_90_degrees_from_the_accelerometer_is_found() {
    // Gyro x along body −y, gyro y along body x.
    let frame = Matrix3::new(0.0, -1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0);
    let base = simulate(&SimConfig::paper_protocol(16)).unwrap();
    let sim = base.clone().with_gyro_frame(&frame, 1.0);
    let cal = calibrate(Method::Auto, &imu(&sim), &opts()).unwrap();
    let g = cal.gyro.as_ref().unwrap();
    assert_eq!(g.unit.as_deref(), Some("rad/s"));
    assert_eq!(g.reference.as_deref(), Some("accelerometer"));
    assert_eq!(g.agrees, Some(false));
    let axes = g.axes.clone().unwrap();
    assert_eq!(axes, ["-y".to_string(), "+x".into(), "+z".into()]);
    assert!(g.flipped_axes.is_empty());
    assert!(g.axes_angle_deg.unwrap() < 3.0, "{g:?}");
    assert!(
        cal.warnings
            .iter()
            .any(|w| w.contains("axes are not the accelerometer's")),
        "{:?}",
        cal.warnings
    );
    // The rate is frame-free: the calibration is the unrotated gyro's.
    let plain = calibrate(Method::Auto, &imu(&base), &opts()).unwrap();
    assert!((plain.matrix - cal.matrix).abs().max() < 1e-9);
}

#[test]
fn a_gyro_axis_with_a_flipped_sign_is_named() {
    let frame = Matrix3::from_diagonal(&nalgebra::Vector3::new(1.0, -1.0, 1.0));
    let sim = simulate(&SimConfig::paper_protocol(17))
        .unwrap()
        .with_gyro_frame(&frame, 1.0);
    for method in [Method::Accel, Method::Mle] {
        let cal = calibrate(method, &imu(&sim), &opts()).unwrap();
        let g = cal.gyro.as_ref().unwrap();
        assert_eq!(g.flipped_axes, vec!["y".to_string()], "{method}: {g:?}");
        assert_eq!(g.agrees, Some(false));
        assert!(
            cal.warnings
                .iter()
                .any(|w| w.contains("gyro's y axis reads the opposite sign")),
            "{method}: {:?}",
            cal.warnings
        );
    }
}

#[test]
fn a_non_finite_accelerometer_cell_drops_that_sample_only() {
    let sim = simulate(&SimConfig::paper_protocol(18)).unwrap();
    let clean = calibrate(Method::Auto, &imu(&sim), &opts()).unwrap();
    let mut accel = sim.accel.clone();
    accel[100][1] = f64::NAN;
    accel[900][2] = f64::INFINITY;
    let mut gyro = sim.gyro.clone();
    gyro[5][0] = f64::NAN;
    let lines: Vec<u64> = (0..sim.len() as u64).map(|i| i + 2).collect();
    let mut input = Input::new(&sim.mag)
        .with_accel(&accel)
        .with_gyro(&gyro)
        .with_time(&sim.time);
    input.origin = Origin {
        kind: InputKind::Csv,
        positions: Some(&lines),
    };
    let cal = calibrate(Method::Auto, &input, &opts()).unwrap();
    assert_eq!(cal.method, Method::Accel);
    let w = cal
        .warnings
        .iter()
        .find(|w| w.contains("accelerometer"))
        .unwrap();
    assert!(w.contains("columns ax, ay, az"), "{w}");
    assert!(w.contains("lines 102 and 902"), "{w}");
    assert!(
        cal.warnings
            .iter()
            .any(|w| w.contains("gyro") && w.contains("line 7")),
        "{:?}",
        cal.warnings
    );
    let e0 = sim.truth.heading_error_deg(&clean.offset, &clean.matrix);
    let e1 = sim.truth.heading_error_deg(&cal.offset, &cal.matrix);
    assert!((e1 - e0).abs() < 0.01, "{e0} {e1}");
    // Arrays: 0-based sample indices.
    let input = Input::new(&sim.mag).with_accel(&accel);
    let cal = calibrate(Method::Accel, &input, &opts()).unwrap();
    assert!(
        cal.warnings
            .iter()
            .any(|w| w.contains("samples 100 and 900 (0-based)")),
        "{:?}",
        cal.warnings
    );
}

#[test]
fn an_empty_turn_column_means_detect_the_turns() {
    let sim = simulate(&SimConfig::paper_protocol(19)).unwrap();
    let empty = vec![None; sim.len()];
    let input = Input::new(&sim.mag)
        .with_accel(&sim.accel)
        .with_turns(&empty);
    let cal = calibrate(Method::Mle, &input, &opts()).unwrap();
    assert!(
        cal.warnings
            .iter()
            .any(|w| w.starts_with("the turn column is empty everywhere: detected 3 turn(s)")),
        "{:?}",
        cal.warnings
    );
    assert!(sim.truth.heading_error_deg(&cal.offset, &cal.matrix) < 0.1);
}

#[test]
fn partly_labelled_turns_keep_their_labels_and_the_rest_is_detected() {
    let sim = simulate(&SimConfig::paper_protocol(20)).unwrap();
    let only_z: Vec<Option<Axis>> = sim
        .turns
        .iter()
        .map(|t| t.filter(|a| *a == Axis::Z))
        .collect();
    let input = Input::new(&sim.mag)
        .with_accel(&sim.accel)
        .with_turns(&only_z);
    let cal = calibrate(Method::Mle, &input, &opts()).unwrap();
    let w = cal
        .warnings
        .iter()
        .find(|w| {
            w.starts_with("turns labelled in the input: z; detected from the accelerometer: ")
        })
        .unwrap_or_else(|| panic!("{:?}", cal.warnings));
    assert!(w.contains("y (samples") && w.contains("x (samples"), "{w}");
    let q = cal.quality.as_ref().unwrap();
    let det: Vec<Axis> = q.detected_turns.iter().map(|t| t.axis).collect();
    assert_eq!(det, vec![Axis::Y, Axis::X]);
    assert!(sim.truth.heading_error_deg(&cal.offset, &cal.matrix) < 0.1);
}

#[test]
fn a_turn_missing_from_a_log_bin_is_explained_in_its_terms() {
    // Two turns only, labelled as the log.bin reader labels them.
    let mut cfg = SimConfig::paper_protocol(21);
    cfg.turns.truncate(2);
    let sim = simulate(&cfg).unwrap();
    let lines: Vec<u64> = (1..=sim.len() as u64).collect();
    let mut input = Input::new(&sim.mag).with_turns(&sim.turns);
    input.origin = Origin {
        kind: InputKind::LogBin,
        positions: Some(&lines),
    };
    let e = calibrate(Method::Mle, &input, &opts()).unwrap_err();
    let m = e.to_string();
    assert!(
        m.contains("the log.bin holds no full turn about body x"),
        "{m}"
    );
    assert!(!m.contains("column"), "{m}");
}

#[test]
fn auto_keeps_every_candidates_reason_in_order() {
    // Turns about z and y only: accel sees gravity along two axes, mle
    // misses the x turn, an ellipsoid model calibrates.
    let mut cfg = SimConfig::paper_protocol(22);
    cfg.turns.truncate(2);
    let sim = simulate(&cfg).unwrap();
    let cal = calibrate(Method::Auto, &imu(&sim), &opts()).unwrap();
    let a = cal.auto.as_ref().unwrap();
    let refused: Vec<Method> = a
        .candidates
        .iter()
        .filter(|c| c.outcome == "refused")
        .map(|c| c.method)
        .collect();
    assert_eq!(&refused[..2], &[Method::Accel, Method::Mle], "{a:?}");
    let w: Vec<&String> = cal
        .warnings
        .iter()
        .filter(|w| w.starts_with("auto: candidate"))
        .collect();
    assert!(w[0].contains("'accel'") && w[1].contains("'mle'"), "{w:?}");
    assert!(w[1].contains("no full turn about body x"), "{w:?}");
    // Every candidate refusing for one reason: that reason, typed.
    let one: Vec<[f64; 3]> = sim.mag[..720].to_vec();
    let tilted: Vec<[f64; 3]> = sim.accel[..720].to_vec();
    let e = calibrate(Method::Auto, &Input::new(&one).with_accel(&tilted), &opts()).unwrap_err();
    let m = e.to_string();
    assert!(
        matches!(e, Error::PlanarData { .. }),
        "one reason, typed: {m}"
    );
}
