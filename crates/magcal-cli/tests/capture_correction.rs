//! A log recorded while the ADIS16480 applied its correction registers
//! (after `magcal write`): the header records them (log.bin 1.1), and
//! `calibrate` undoes them, so the result — and `--truth` — is of the raw
//! sensor. Logs are built here exactly as the emulator's part would output
//! them (the device equation, then the 0.1 mgauss quantisation); the
//! emulator over a pseudo-terminal runs the same path in `tests/device.rs`.

use std::path::Path;

use assert_cmd::cargo::cargo_bin;
use magcal_cli::device::adis16480::SampleWords;
use magcal_cli::device::correction::{Normalization, RegisterCodes, device_correction};
use magcal_cli::emulator::Scenario;
use magcal_cli::json::CalibrationDoc;
use magcal_cli::logfile::{AdisRecord, Header, LogWriter, Record};
use nalgebra::{Matrix3, Vector3};

const SEED: u64 = 2026;
const RATE: f64 = 500.0;

/// A log of one pass of the emulator's scenario, output through `codes`;
/// `record` says whether the header records them (1.1) or not (a 1.0
/// file, as written before they were recorded).
fn write_log(path: &Path, scenario: &Scenario, codes: &RegisterCodes, record: bool) {
    let mut h = Header::adis16480();
    h.prod_id = 0x4060;
    if record {
        h.set_correction_registers(codes);
    } else {
        h.version_minor = 0;
    }
    let mut w = LogWriter::create(Vec::new(), &h).unwrap();
    for k in 0..scenario.len() as u64 {
        let s = scenario.sample(k);
        let out = codes.apply(&Vector3::from(s.mag_gauss));
        let words =
            SampleWords::from_physical([out.x, out.y, out.z], s.accel_g, s.gyro_rad_s, k as u16);
        w.append(&Record::Adis(AdisRecord {
            seq: k as u32,
            t_ns: (k as f64 / RATE * 1e9) as u64,
            status: 0,
            words,
        }))
        .unwrap();
    }
    std::fs::write(path, w.finish().unwrap()).unwrap();
}

fn calibrate(log: &Path, truth: &Path, json: &Path) -> (i32, String, CalibrationDoc) {
    let o = assert_cmd::Command::new(cargo_bin("magcal"))
        .args(["calibrate", "--method", "auto", "--registers", "--truth"])
        .arg(truth)
        .arg("--json")
        .arg(json)
        .arg(log)
        .timeout(std::time::Duration::from_secs(60))
        .output()
        .unwrap();
    let code = o.status.code().unwrap();
    assert_eq!(code, 0, "{}", String::from_utf8_lossy(&o.stderr));
    let doc = CalibrationDoc::from_json(&std::fs::read_to_string(json).unwrap()).unwrap();
    (code, String::from_utf8_lossy(&o.stdout).into_owned(), doc)
}

#[test]
fn a_log_recorded_through_the_registers_calibrates_the_raw_sensor() {
    let dir = tempfile::tempdir().unwrap();
    let scenario = Scenario::new(SEED, RATE, None, None).unwrap();
    let truth = dir.path().join("truth.json");
    let tdoc = scenario.truth_doc();
    std::fs::write(&truth, tdoc.to_json_pretty()).unwrap();

    // 1. the raw sensor (registers zero), as the first capture sees it
    let raw_log = dir.path().join("raw.bin");
    write_log(&raw_log, &scenario, &RegisterCodes::IDENTITY, true);
    let (_, report, raw_doc) = calibrate(&raw_log, &truth, &dir.path().join("raw.json"));
    assert!(!report.contains("undone"), "{report}");
    let raw_err = raw_doc.truth.unwrap().heading_error_deg;
    let codes = raw_doc.adis16480.unwrap().codes();
    assert_ne!(codes, RegisterCodes::IDENTITY);

    // 2. the same motion through those registers (after `write`), recorded
    let cor_log = dir.path().join("corrected.bin");
    write_log(&cor_log, &scenario, &codes, true);
    let (_, report, doc) = calibrate(&cor_log, &truth, &dir.path().join("cor.json"));
    assert!(
        report.contains("correction registers applied during the capture undone"),
        "{report}"
    );
    let err = doc.truth.as_ref().unwrap().heading_error_deg;
    let cc = doc.capture_correction.clone().unwrap();
    assert!(cc.recorded && cc.undone);
    assert_eq!(cc.soft_iron_codes, Some(codes.soft_iron));
    let codes2 = doc.adis16480.as_ref().unwrap().codes();
    let diff = codes
        .words()
        .iter()
        .zip(codes2.words())
        .map(|(a, b)| (i32::from(*a as i16) - i32::from(b as i16)).abs())
        .max()
        .unwrap();

    // 3. the same file without the registers in its header (log.bin 1.0):
    // calibrated as if it were raw, the correction of the corrected output
    // — what magcal did before, and what `--truth` then misjudged.
    let old_log = dir.path().join("old.bin");
    write_log(&old_log, &scenario, &codes, false);
    let (_, report, old_doc) = calibrate(&old_log, &truth, &dir.path().join("old.json"));
    assert!(
        report.contains("correction registers during the capture not recorded"),
        "{report}"
    );
    let old_err = old_doc.truth.as_ref().unwrap().heading_error_deg;
    assert!(!old_doc.capture_correction.unwrap().recorded);

    eprintln!(
        "seed {SEED}: raw log {raw_err:.4} deg, corrected log (registers undone) {err:.4} deg, \
         the same without the registers recorded {old_err:.2} deg; registers differ by {diff} codes"
    );
    // Undoing the registers gives the raw calibration back: the same
    // heading error to within the requantisation, the same registers.
    assert!(raw_err < 0.1, "{raw_err}");
    assert!((err - raw_err).abs() < 0.02, "{err} vs {raw_err}");
    assert!(diff <= 3, "{codes:?} vs {codes2:?}");
    // Not undoing them is wrong by degrees (37.7 deg on this scenario).
    assert!(old_err > 10.0, "{old_err}");

    // The registers of the corrected log's calibration, composed with the
    // device equation, correct the raw sensor like the first ones.
    let t = Matrix3::from_fn(|i, j| tdoc.correction[i][j]);
    let x0 = Vector3::from(tdoc.offset);
    let ideal = device_correction(&x0, &t, Normalization::S33, 1.0).unwrap();
    let b = Vector3::new(0.2, -0.1, 0.4);
    let dist = Matrix3::from_fn(|i, j| tdoc.distortion[i][j]);
    let raw = dist * b + x0;
    let want = ideal.codes.apply(&raw);
    let got = codes2.apply(&raw);
    assert!((want - got).norm() / want.norm() < 2e-3, "{want} vs {got}");
}
