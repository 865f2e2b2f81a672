//! The PX4 ULog reader on the real fixture
//! (tests/data/real/logs/px4_sample_log_small.ulg, pyulog's sample log).
//!
//! The oracle [`correct_oracle`] is a transliteration of PX4's
//! `calibration::Magnetometer::Correct()`,
//! `src/lib/sensor_calibration/Magnetometer.hpp` at PX4/PX4-Autopilot
//! commit 033e9cee3625392e07633088a3ebeb245a9f1dd4:
//! `return _rotation * (_scale * ((data + _power * _power_compensation) - _offset));`
//! (power compensation zero in the fixture).

use std::path::PathBuf;

use magcal_io::input::ShortReads;
use magcal_io::px4::{self, Px4Error, ReadOptions, Source};
use magcal_io::ulog;

fn fixture() -> Vec<u8> {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../tests/data/real/logs/px4_sample_log_small.ulg");
    std::fs::read(p).expect("fixture")
}

/// PX4's `Correct()`, written out independently from the parameters.
fn correct_oracle(u: &ulog::ULog<'_>, slot: usize, raw: [f64; 3]) -> [f64; 3] {
    let p = |s: &str| u.param(&format!("CAL_MAG{slot}_{s}")).unwrap_or(0.0);
    let off = [p("XOFF"), p("YOFF"), p("ZOFF")];
    let d = [p("XSCALE"), p("YSCALE"), p("ZSCALE")];
    let o = [p("XODIAG"), p("YODIAG"), p("ZODIAG")];
    let s = [[d[0], o[0], o[1]], [o[0], d[1], o[2]], [o[1], o[2], d[2]]];
    let v: Vec<f64> = (0..3).map(|i| raw[i] - off[i]).collect();
    let sv: Vec<f64> = (0..3)
        .map(|i| (0..3).map(|j| s[i][j] * v[j]).sum())
        .collect();
    let rot = p("ROT");
    // Rotation: ROTATION_YAW_180 (4) is diag(-1, -1, 1); NONE (0) identity.
    let code = if rot < 0.0 {
        u.param("SENS_BOARD_ROT").unwrap()
    } else {
        rot
    };
    let r = match code as i64 {
        0 => [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
        4 => [[-1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, 1.0]],
        c => panic!("oracle knows rotations 0 and 4, not {c}"),
    };
    // Board offsets apply to internal sensors only.
    let sv = if rot < 0.0 {
        let e = |n: &str| u.param(n).unwrap_or(0.0).to_radians();
        let (x, y, z) = (
            e("SENS_BOARD_X_OFF"),
            e("SENS_BOARD_Y_OFF"),
            e("SENS_BOARD_Z_OFF"),
        );
        let m = nalgebra::Rotation3::from_euler_angles(x, y, z).into_inner()
            * nalgebra::Matrix3::from_row_slice(&r.concat());
        let w = m * nalgebra::Vector3::new(sv[0], sv[1], sv[2]);
        return [w.x, w.y, w.z];
    } else {
        sv
    };
    [0, 1, 2].map(|i| (0..3).map(|j| r[i][j] * sv[j]).sum())
}

#[test]
fn parses_sensor_mag_parameters_and_info() {
    let data = fixture();
    let u = ulog::parse(&data).unwrap();
    assert!(!u.truncated);
    let mags = u.instances("sensor_mag");
    assert_eq!(mags.len(), 2);
    for m in &mags {
        assert_eq!(m.data.len(), 6);
    }
    assert_eq!(
        mags[0].column("device_id").unwrap()[0] as u32,
        u.param("CAL_MAG0_ID").unwrap() as u32
    );
    assert_eq!(
        mags[1].column("device_id").unwrap()[0] as u32,
        u.param("CAL_MAG1_ID").unwrap() as u32
    );
    assert_eq!(u.param("CAL_MAG_PRIME"), Some(592905.0));
    assert_eq!(u.param("SENS_BOARD_ROT"), Some(4.0));
    assert_eq!(u.instances("vehicle_magnetometer")[0].data.len(), 319);
    assert_eq!(u.info_str("sys_name").as_deref(), Some("PX4"));
}

#[test]
fn default_reads_raw_sensor_mag_of_the_prime_device() {
    let data = fixture();
    let f = px4::read(&data, &ReadOptions::default()).unwrap();
    assert_eq!(f.device_id, Some(592905), "CAL_MAG_PRIME's device");
    assert_eq!(f.instance, 1, "found by device id, not instance number");
    assert_eq!(f.correction.description, "none: raw sensor_mag");
    assert_eq!(f.units, "gauss");
    assert_eq!(f.instances.len(), 2);
    assert!(f.samples.len() <= 6 && f.samples.len() + f.dropped == 6);
    assert!(f.location.is_some(), "vehicle_gps_position has a fix");
    let f1 = px4::read(&data, &ReadOptions { compass: Some(0) }).unwrap();
    assert_eq!(f1.device_id, Some(589858));
    let e = px4::read(&data, &ReadOptions { compass: Some(5) }).unwrap_err();
    assert!(matches!(e, Px4Error::NoSuchCompass { requested: 5, .. }));
    assert_eq!(e.exit_code(), 2);
}

/// vehicle_magnetometer's correction undone, then re-applied by the
/// oracle: every logged sample reproduced to 1 mG.
#[test]
fn undone_vehicle_magnetometer_reproduced_by_the_oracle() {
    let data = fixture();
    let u = ulog::parse(&data).unwrap();
    let f = px4::read_parsed(
        &u,
        &ReadOptions::default(),
        Some(Source::VehicleMagnetometer),
    )
    .unwrap();
    assert_eq!(f.correction.parameter_set, "CAL_MAG1_*");
    assert!(
        f.correction.description.contains("CAL_MAG1_ROT = 0"),
        "{}",
        f.correction.description
    );
    let t = u.instances("vehicle_magnetometer")[0];
    let ts = t.timestamps().unwrap();
    let cols: Vec<Vec<f64>> = (0..3)
        .map(|i| t.column(&format!("magnetometer_ga[{i}]")).unwrap())
        .collect();
    let times = f.samples.time.as_ref().unwrap();
    let mut worst = 0.0f64;
    for (k, raw) in f.samples.mag.iter().enumerate() {
        let i = f.samples.lines[k] as usize - 1;
        assert_eq!((ts[i] as f64 * 1e-6), times[k]);
        let back = correct_oracle(&u, 1, *raw);
        for a in 0..3 {
            worst = worst.max((back[a] - cols[a][i]).abs());
        }
    }
    assert!(f.samples.len() > 300, "{}", f.samples.len());
    // 1 mG = 1e-3 gauss; float round trip is ~1e-7 G.
    assert!(worst < 1e-3, "worst {worst} G");
    assert!(worst < 1e-5, "worst {worst} G");
    // The raw field differs from the logged one (the correction is real).
    let i0 = f.samples.lines[0] as usize - 1;
    assert!((f.samples.mag[0][0] - cols[0][i0]).abs() > 1e-3);
}

/// 300 seeded (xorshift, seed 14) random damages of the first 200 kB, each
/// read whole and cut at a random byte: never a panic.
#[test]
fn damaged_ulogs_never_panic() {
    let data = fixture();
    let mut rng = 14u64;
    let mut next = || {
        rng ^= rng << 13;
        rng ^= rng >> 7;
        rng ^= rng << 17;
        rng
    };
    for _ in 0..300 {
        let mut d = data[..200_000].to_vec();
        for _ in 0..20 {
            let i = (next() as usize) % d.len();
            d[i] = next() as u8;
        }
        let cut = (next() as usize) % d.len();
        let _ = px4::read(&d, &ReadOptions::default());
        let _ = px4::read(&d[..cut], &ReadOptions::default());
    }
    let e = px4::read(&data[..10], &ReadOptions::default()).unwrap_err();
    assert_eq!(e.exit_code(), 2);
    // Cut before any magnetometer data: said so, exit 2.
    let e = px4::read(&data[..5000], &ReadOptions::default()).unwrap_err();
    assert!(matches!(e, Px4Error::Truncated { bytes: 5000 }), "{e}");
    assert_eq!(e.exit_code(), 2);
}

/// The streamed read (`px4::read_from`, which keeps only the topics it
/// uses) gives what the whole read gives, bit for bit — the whole file,
/// every compass, cut at many places, read a few bytes at a time — and
/// the streamed parse keeps the same subscriptions, parameters and
/// information, with data only for `px4::TOPICS`.
#[test]
fn the_streamed_read_gives_the_whole_read() {
    let data = fixture();
    let s = ulog::parse_from(ShortReads::new(&data, &[1, 2, 0, 7, 3]), &|name| {
        px4::TOPICS.contains(&name)
    })
    .unwrap()
    .unwrap();
    assert_eq!(s.bytes, data.len() as u64);
    let (whole, streamed) = (ulog::parse(&data).unwrap(), s.view());
    assert_eq!(whole.topics.len(), streamed.topics.len());
    let mut kept = 0;
    for (a, b) in whole.topics.iter().zip(&streamed.topics) {
        assert_eq!(
            (&a.name, a.multi_id, &a.format),
            (&b.name, b.multi_id, &b.format)
        );
        if px4::TOPICS.contains(&a.name.as_str()) {
            assert_eq!(a.data, b.data, "{}", a.name);
            kept += a.data.len();
        } else {
            assert!(b.data.is_empty(), "{} was kept", a.name);
        }
    }
    assert!(kept > 300, "only {kept} messages of the topics magcal uses");
    assert_eq!(whole.initial_params, streamed.initial_params);
    assert_eq!(whole.changed_params, streamed.changed_params);
    assert_eq!(whole.info, streamed.info);
    assert_eq!(whole.formats, streamed.formats);
    assert_eq!(
        (
            whole.version,
            whole.start_us,
            whole.truncated,
            whole.skipped_messages
        ),
        (
            streamed.version,
            streamed.start_us,
            streamed.truncated,
            streamed.skipped_messages
        )
    );
    let cuts = [
        0,
        5,
        16,
        17,
        18,
        19,
        400,
        data.len() / 3,
        data.len() / 2,
        data.len() - 1,
    ];
    for compass in [None, Some(0), Some(1), Some(5)] {
        let o = ReadOptions { compass };
        for &n in cuts.iter().chain([data.len()].iter()) {
            let a = format!("{:?}", px4::read(&data[..n], &o));
            let b = px4::read_from(ShortReads::new(&data[..n], &[n % 7, 5, 4096]), &o).unwrap();
            assert_eq!(
                a,
                format!("{b:?}"),
                "compass {compass:?}, the first {n} bytes"
            );
        }
    }
}
