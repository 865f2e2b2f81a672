//! The sensor's identity and the input hash of the real flight-log
//! fixtures (tests/data/real/logs, with their licences there).

use std::path::{Path, PathBuf};

use magcal_io::input::ReadOptions;
use magcal_io::provenance::{SensorDoc, read_for_calibration_hashed};

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../tests/data/real/logs")
        .join(name)
}

#[test]
fn ardupilot_compass_dev_id() {
    let p = fixture("ardupilot_test.BIN");
    let (input, hash) = read_for_calibration_hashed(&p, &ReadOptions::default()).unwrap();
    assert_eq!(hash.of, "bytes");
    assert_eq!(hash.bytes, std::fs::metadata(&p).unwrap().len());
    let s = SensorDoc::of_input(&input).unwrap();
    assert_eq!(s.kind, "ardupilot");
    assert_eq!(s.device_id, Some(466441));
    assert_eq!(s.instance, Some(0));
    assert_eq!(s.id, "ardupilot:dev_id:466441");
}

#[test]
fn px4_device_id_follows_the_compass() {
    let p = fixture("px4_sample_log_small.ulg");
    let (input, _) = read_for_calibration_hashed(&p, &ReadOptions::default()).unwrap();
    let s = SensorDoc::of_input(&input).unwrap();
    assert_eq!((s.kind.as_str(), s.device_id), ("px4", Some(592905)));
    assert_eq!(s.id, "px4:device_id:592905");
    assert_eq!(s.instance, Some(1));
    let o = ReadOptions {
        compass: Some(0),
        ..Default::default()
    };
    let (input, _) = read_for_calibration_hashed(&p, &o).unwrap();
    assert_eq!(SensorDoc::of_input(&input).unwrap().device_id, Some(589858));
}

#[test]
fn a_missing_file_is_an_open_error() {
    let err = read_for_calibration_hashed(Path::new("/nonexistent/x.bin"), &ReadOptions::default())
        .unwrap_err();
    assert!(matches!(err, magcal_io::Error::Open { .. }), "{err}");
}
