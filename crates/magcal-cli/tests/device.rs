//! End-to-end tests of the device path over real pseudo-terminals:
//! `magcal emulate` on one side, `magcal capture / write / read-registers`
//! on the other, through the serialport crate as on real hardware.
//!
//! Every command runs with a timeout: a hang fails the test instead of
//! blocking CI.

use std::fs::File;
use std::io::BufReader;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use assert_cmd::cargo::cargo_bin;
use magcal_cli::commands::truth_from_doc;
use magcal_cli::device::correction::{Normalization, RegisterCodes, device_correction};
use magcal_cli::emulator::Scenario;
use magcal_cli::json::{AdisDoc, CalibrationDoc, TruthDoc};
use magcal_cli::logfile::{LogReader, Record};
use magcal_core::geometry::{heading, wrap_angle};
use nalgebra::{Matrix3, Vector3};

/// The e2e heading-error target, degrees rms.
const HEADING_TARGET_DEG: f64 = 0.1;
/// Emulated magnetometer rate of these tests, Hz (720 samples per turn:
/// 4.3 s per protocol).
const RATE: &str = "500";
/// Longest any single command may take.
const CMD_TIMEOUT: Duration = Duration::from_secs(60);

/// The device tests run one at a time: each starts an emulator and a
/// capture process, and several in parallel on a small machine starve the
/// emulator past the serial timeouts the tests rely on.
static DEVICE_LOCK: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn one_at_a_time() -> std::sync::MutexGuard<'static, ()> {
    DEVICE_LOCK.lock().unwrap_or_else(|e| e.into_inner())
}

/// The method the end-to-end tests calibrate with.
fn method() -> &'static str {
    "auto"
}

fn bin() -> PathBuf {
    cargo_bin("magcal")
}

/// An emulator process, killed (by its pid, it is our child) on drop.
struct Emulator {
    child: Child,
    link: PathBuf,
}

impl Emulator {
    fn start(dir: &Path, args: &[&str]) -> Emulator {
        let link = dir.join("pty");
        let child = Command::new(bin())
            .args(["emulate", "--quiet", "--link"])
            .arg(&link)
            .args(args)
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .expect("magcal emulate starts");
        let t0 = Instant::now();
        while std::fs::symlink_metadata(&link).is_err() {
            assert!(
                t0.elapsed() < Duration::from_secs(20),
                "the emulator did not link {}",
                link.display()
            );
            std::thread::sleep(Duration::from_millis(10));
        }
        Emulator { child, link }
    }

    fn port(&self) -> &str {
        self.link.to_str().unwrap()
    }

    /// Waits for the emulator to exit by itself (the disconnect fault).
    fn wait_exit(&mut self, limit: Duration) -> bool {
        let t0 = Instant::now();
        while t0.elapsed() < limit {
            if self.child.try_wait().unwrap().is_some() {
                return true;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        false
    }
}

impl Drop for Emulator {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn run(args: &[&str]) -> Output {
    assert_cmd::Command::new(bin())
        .args(args)
        .timeout(CMD_TIMEOUT)
        .output()
        .expect("magcal runs")
}

fn code(o: &Output) -> i32 {
    o.status
        .code()
        .unwrap_or_else(|| panic!("killed (timeout?): {}", text(&o.stderr)))
}

fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn records(
    path: &Path,
) -> (
    Vec<Record>,
    magcal_cli::logfile::ReadStats,
    magcal_cli::logfile::Header,
) {
    let mut r = LogReader::new(BufReader::new(File::open(path).unwrap())).unwrap();
    let recs: Vec<Record> = r.by_ref().collect();
    assert!(r.error().is_none());
    (recs, r.stats(), r.header().clone())
}

fn adis(rec: &Record) -> &magcal_cli::logfile::AdisRecord {
    match rec {
        Record::Adis(a) => a,
        Record::Lines(_) => panic!("not an ADIS record"),
    }
}

/// The device's output for scenario sample `k` with `codes` applied:
/// what the emulator must have put in X/Y/Z_MAGN_OUT.
fn expected_magn(scenario: &Scenario, codes: &RegisterCodes, k: u64) -> [u16; 3] {
    let m = codes.apply(&Vector3::from(scenario.sample(k).mag_gauss));
    [0, 1, 2].map(|i| ((m[i] * 10_000.0).round() as i16) as u16)
}

/// Relative standard deviation of |m| over the samples.
fn radius_spread(ms: &[[f64; 3]]) -> f64 {
    let r: Vec<f64> = ms.iter().map(|m| Vector3::from(*m).norm()).collect();
    let mean = r.iter().sum::<f64>() / r.len() as f64;
    let var = r.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / r.len() as f64;
    var.sqrt() / mean
}

#[test]
fn emulate_capture_calibrate_write_capture_again() {
    let _one_at_a_time = one_at_a_time();
    let t_start = Instant::now();
    let dir = tempfile::tempdir().unwrap();
    let truth_path = dir.path().join("truth.json");
    let emu = Emulator::start(dir.path(), &["--rate", RATE, "--truth", s(&truth_path)]);
    let log1 = dir.path().join("log1.bin");
    let log2 = dir.path().join("log2.bin");
    let cal = dir.path().join("cal.json");

    // 1. capture one pass of the protocol
    let o = run(&[
        "capture",
        "--port",
        emu.port(),
        "--out",
        s(&log1),
        "--samples",
        "2160",
    ]);
    assert_eq!(code(&o), 0, "{}", text(&o.stderr));
    let summary = text(&o.stdout);
    assert!(summary.contains("2160 records"), "{summary}");
    // The live guide integrates the gyro over host time stamps, which a
    // loaded machine delivering records in bursts can shorten; the labels
    // the calibration uses come from the core's time-free detection, checked
    // below through the report.
    assert!(summary.contains("complete"), "{summary}");
    let (recs, stats, header) = records(&log1);
    assert_eq!(recs.len(), 2160);
    assert_eq!((stats.corrupt, stats.truncated_bytes), (0, 0));
    assert_eq!(header.prod_id, 0x4060);
    // SEQ_CNT follows the scenario: lossless, in order
    for (i, r) in recs.iter().enumerate() {
        assert_eq!(adis(r).words.seq_cnt as usize, i);
    }
    let raw: Vec<[f64; 3]> = recs.iter().map(|r| r.mag(&header)).collect();
    let raw_spread = radius_spread(&raw);

    // 2. calibrate, with the registers
    let m = method();
    let o = run(&[
        "calibrate",
        s(&log1),
        "--method",
        m,
        "--functional",
        "variance",
        "--truth",
        s(&truth_path),
        "--registers",
        "--json",
        s(&cal),
    ]);
    assert_eq!(code(&o), 0, "{}", text(&o.stderr));
    let report = text(&o.stdout);
    assert!(report.contains("ADIS16480 registers"), "{report}");
    assert!(report.contains("m_out = (I + S) m_raw + H"), "{report}");
    // The three turns were found in the log (time-free detection).
    for turn in ["turn x", "turn y", "turn z"] {
        assert!(report.contains(turn), "{turn} not labelled:\n{report}");
    }
    let doc = CalibrationDoc::from_json(&std::fs::read_to_string(&cal).unwrap()).unwrap();
    let calib_error = doc.truth.as_ref().unwrap().heading_error_deg;
    let adis_doc: AdisDoc = doc.adis16480.clone().expect("adis16480 section");
    assert_eq!(adis_doc.registers.len(), 12);
    let codes = adis_doc.codes();

    // 3. write and persist
    let o = run(&[
        "write",
        "--port",
        emu.port(),
        "--from",
        s(&cal),
        "--persist",
    ]);
    assert_eq!(code(&o), 0, "{}", text(&o.stderr));
    let out = text(&o.stdout);
    assert!(out.contains("all match"), "{out}");
    assert!(out.contains("FLSHCNT 3 -> 4"), "{out}");
    let o = run(&["read-registers", "--port", emu.port()]);
    assert_eq!(code(&o), 0, "{}", text(&o.stderr));
    let regs = text(&o.stdout);
    assert!(regs.contains("FLSHCNT: 4"), "{regs}");
    for r in &adis_doc.registers {
        assert!(
            regs.contains(&format!("{:<14} {}  {}", r.name, r.address, r.word)),
            "{regs}\n{r:?}"
        );
    }

    // 4. capture again: the device now outputs the corrected field
    let o = run(&[
        "capture",
        "--port",
        emu.port(),
        "--out",
        s(&log2),
        "--samples",
        "2160",
    ]);
    assert_eq!(code(&o), 0, "{}", text(&o.stderr));
    let (recs2, stats2, header2) = records(&log2);
    assert_eq!((recs2.len(), stats2.corrupt), (2160, 0));
    let scenario = Scenario::new(2026, RATE.parse().unwrap(), None, None).unwrap();
    for r in &recs2 {
        let a = adis(r);
        assert_eq!(
            a.words.magn,
            expected_magn(&scenario, &codes, u64::from(a.words.seq_cnt))
        );
    }
    let corrected: Vec<[f64; 3]> = recs2.iter().map(|r| r.mag(&header2)).collect();
    let spread = radius_spread(&corrected);
    assert!(
        spread < 2e-3 && spread < raw_spread / 10.0,
        "on a sphere? {spread} vs raw {raw_spread}"
    );

    // Heading error of the identity calibration of the new output against
    // the emulator's truth: the device now applies (I + S), H to the raw
    // sensor x = C b + x0.
    let truth_doc = TruthDoc::from_json(&std::fs::read_to_string(&truth_path).unwrap()).unwrap();
    let mut truth = truth_from_doc(&truth_doc);
    let (c2, x2) = codes.compose(&truth.distortion, &truth.offset);
    truth.distortion = c2;
    truth.offset = x2;
    let identity_error = truth.heading_error_deg(&Vector3::zeros(), &Matrix3::identity());

    // And from the data themselves: the level turn about z, per sample
    // against the simulator's true body field (SEQ_CNT is the index),
    // averaged in 36 heading bins so that the noise averages out.
    let mut bins = vec![(0.0, 0usize); 36];
    for (r, m) in recs2.iter().zip(&corrected) {
        let k = adis(r).words.seq_cnt as usize;
        if k >= 720 {
            continue;
        }
        let b = Vector3::from(scenario.sim.truth.body_field[k]);
        let err = wrap_angle(heading(&Vector3::from(*m)) - heading(&b)).to_degrees();
        let psi = heading(&b).to_degrees().rem_euclid(360.0);
        let bin = &mut bins[(psi / 10.0) as usize % 36];
        bin.0 += err;
        bin.1 += 1;
    }
    let means: Vec<f64> = bins
        .iter()
        .filter(|b| b.1 > 0)
        .map(|b| b.0 / b.1 as f64)
        .collect();
    let data_error = (means.iter().map(|e| e * e).sum::<f64>() / means.len() as f64).sqrt();

    eprintln!(
        "e2e ({m}): calibration heading error {calib_error:.4} deg; after the write: identity on the device output {identity_error:.4} deg rms, from the captured data {data_error:.4} deg rms (36 bins); |m| spread {spread:.2e} (raw {raw_spread:.2e}); {:.1} s",
        t_start.elapsed().as_secs_f64()
    );
    assert!(calib_error < HEADING_TARGET_DEG, "{calib_error}");
    assert!(identity_error < HEADING_TARGET_DEG, "{identity_error}");
    assert!(data_error < HEADING_TARGET_DEG, "{data_error}");

    // 5. writing the same values again touches nothing
    let o = run(&[
        "write",
        "--port",
        emu.port(),
        "--from",
        s(&cal),
        "--persist",
    ]);
    assert_eq!(code(&o), 0, "{}", text(&o.stderr));
    assert!(
        text(&o.stdout).contains("already hold"),
        "{}",
        text(&o.stdout)
    );

    // 6. each log's header records the registers the device applied while
    // it was recorded, and calibrating the second log undoes them: the
    // result is the correction of the raw sensor again, it compares with
    // the raw sensor's truth, and its registers are the first ones (the
    // same samples, requantised by the device's output).
    assert_eq!(
        header.correction_registers().unwrap(),
        Some(RegisterCodes::IDENTITY)
    );
    assert_eq!(header2.correction_registers().unwrap(), Some(codes));
    let cal2 = dir.path().join("cal2.json");
    let o = run(&[
        "calibrate",
        s(&log2),
        "--method",
        m,
        "--functional",
        "variance",
        "--truth",
        s(&truth_path),
        "--registers",
        "--json",
        s(&cal2),
    ]);
    assert_eq!(code(&o), 0, "{}", text(&o.stderr));
    let report2 = text(&o.stdout);
    assert!(
        report2.contains("applied during the capture undone"),
        "{report2}"
    );
    let doc2 = CalibrationDoc::from_json(&std::fs::read_to_string(&cal2).unwrap()).unwrap();
    let recal_error = doc2.truth.as_ref().unwrap().heading_error_deg;
    let cc = doc2.capture_correction.clone().expect("capture_correction");
    assert!(cc.recorded && cc.undone, "{cc:?}");
    assert_eq!(cc.hard_iron_codes, Some(codes.hard_iron));
    assert_eq!(cc.soft_iron_codes, Some(codes.soft_iron));
    let codes2 = doc2.adis16480.clone().expect("adis16480 section").codes();
    let diff = codes
        .words()
        .iter()
        .zip(codes2.words())
        .map(|(a, b)| (i32::from(*a as i16) - i32::from(b as i16)).abs())
        .max()
        .unwrap();
    eprintln!(
        "after the write: calibration of the corrected log {recal_error:.4} deg against the raw truth; registers differ by at most {diff} codes"
    );
    assert!(recal_error < HEADING_TARGET_DEG, "{recal_error}");
    assert!(diff <= 3, "{codes:?} vs {codes2:?}");
    // The first log's calibration says its registers were zero.
    let cc1 = doc.capture_correction.clone().expect("capture_correction");
    assert!(cc1.recorded && !cc1.undone, "{cc1:?}");
    drop(emu);
}

#[test]
fn sigkill_mid_capture_loses_at_most_the_last_second() {
    let _one_at_a_time = one_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    let emu = Emulator::start(dir.path(), &["--rate", RATE]);
    let log = dir.path().join("log.bin");
    let mut child = Command::new(bin())
        .args([
            "capture",
            "--quiet",
            "--port",
            emu.port(),
            "--out",
            s(&log),
            "--duration",
            "60",
        ])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_millis(2600));
    let killed_at = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .unwrap()
        .as_secs_f64();
    child.kill().unwrap(); // SIGKILL
    child.wait().unwrap();
    let (recs, stats, header) = records(&log);
    assert_eq!(stats.corrupt, 0);
    assert!(recs.len() > 300, "{} records", recs.len());
    let start = header.start_unix_ns as f64 * 1e-9;
    let last = recs.last().unwrap().time_s();
    let lost = killed_at - (start + last);
    eprintln!(
        "SIGKILL: {} records kept, the last {lost:.3} s before the kill lost, {} bytes of a partial record",
        recs.len(),
        stats.truncated_bytes
    );
    assert!(lost <= 1.0, "lost {lost} s");
    for (i, r) in recs.iter().enumerate() {
        assert_eq!(r.seq() as usize, i);
    }
}

#[test]
fn ctrl_c_loses_nothing() {
    let _one_at_a_time = one_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    let emu = Emulator::start(dir.path(), &["--rate", RATE]);
    let log = dir.path().join("log.bin");
    let child = Command::new(bin())
        .args(["capture", "--port", emu.port(), "--out", s(&log)])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_millis(1500));
    let st = Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(st.success());
    let t0 = Instant::now();
    let out = child.wait_with_output().unwrap();
    assert!(t0.elapsed() < Duration::from_secs(10));
    assert_eq!(out.status.code(), Some(0), "{}", text(&out.stderr));
    let (recs, stats, _) = records(&log);
    assert_eq!((stats.corrupt, stats.truncated_bytes), (0, 0));
    let line = text(&out.stdout);
    assert!(
        line.contains(&format!(": {} records", recs.len())),
        "{line} vs {}",
        recs.len()
    );
    assert!(recs.len() > 200);
}

#[test]
fn disconnect_mid_capture_loses_no_completed_record() {
    let _one_at_a_time = one_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    let mut emu = Emulator::start(
        dir.path(),
        &["--rate", RATE, "--fault", "disconnect-after=700"],
    );
    let log = dir.path().join("log.bin");
    let o = run(&[
        "capture",
        "--port",
        emu.port(),
        "--out",
        s(&log),
        "--duration",
        "30",
    ]);
    assert_eq!(code(&o), 2, "{}", text(&o.stderr));
    let err = text(&o.stderr);
    assert!(err.contains("disconnected"), "{err}");
    assert!(err.contains("700 records before are saved"), "{err}");
    let (recs, stats, _) = records(&log);
    assert_eq!(recs.len(), 700);
    assert_eq!(
        (stats.corrupt, stats.truncated_bytes, stats.sequence_gaps),
        (0, 0, 0)
    );
    for (i, r) in recs.iter().enumerate() {
        assert_eq!(adis(r).words.seq_cnt as usize, i);
    }
    assert!(
        emu.wait_exit(Duration::from_secs(5)),
        "the emulator exits after the disconnect"
    );
}

#[test]
fn garbage_and_dropped_replies_are_recovered_without_corrupting_data() {
    let _one_at_a_time = one_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    let emu = Emulator::start(
        dir.path(),
        &[
            "--rate",
            RATE,
            "--seed",
            "11",
            "--fault",
            "garbage=0.005",
            "--fault",
            "drop=0.005",
        ],
    );
    let log = dir.path().join("log.bin");
    let t0 = Instant::now();
    let o = run(&[
        "capture",
        "--port",
        emu.port(),
        "--out",
        s(&log),
        "--samples",
        "1000",
        "--timeout-ms",
        "50",
    ]);
    assert_eq!(code(&o), 0, "{}", text(&o.stderr));
    let (recs, stats, _) = records(&log);
    assert_eq!((recs.len(), stats.corrupt), (1000, 0));
    assert!(stats.resyncs > 0, "the faults caused resynchronisations");
    // every record holds exactly what the emulated part output
    let scenario = Scenario::new(11, RATE.parse().unwrap(), None, None).unwrap();
    let mut last = None;
    for r in &recs {
        let a = adis(r);
        let k = u64::from(a.words.seq_cnt);
        assert_eq!(
            a.words.magn,
            expected_magn(&scenario, &RegisterCodes::IDENTITY, k)
        );
        assert!(last.is_none_or(|l| k > l), "in order");
        last = Some(k);
    }
    eprintln!(
        "faults: 1000 records in {:.1} s, {} after resynchronisations, last SEQ_CNT {}",
        t0.elapsed().as_secs_f64(),
        stats.resyncs,
        last.unwrap()
    );
}

#[test]
fn a_link_that_keeps_failing_is_a_clear_error_not_a_hang() {
    let _one_at_a_time = one_at_a_time();
    for fault in ["garbage=1", "drop=1"] {
        let dir = tempfile::tempdir().unwrap();
        let emu = Emulator::start(dir.path(), &["--fault", fault]);
        let t0 = Instant::now();
        let o = run(&[
            "capture",
            "--port",
            emu.port(),
            "--out",
            s(&dir.path().join("l.bin")),
            "--timeout-ms",
            "50",
        ]);
        let took = t0.elapsed();
        assert_eq!(code(&o), 2, "{fault}: {}", text(&o.stderr));
        let err = text(&o.stderr);
        assert!(err.starts_with("magcal: "), "{err}");
        assert!(
            err.contains("garbled") || err.contains("no reply in time"),
            "{fault}: {err}"
        );
        assert!(took < Duration::from_secs(15), "{fault}: {took:?}");
    }
}

#[test]
fn nothing_answering_is_a_clear_error() {
    let _one_at_a_time = one_at_a_time();
    // a pty whose far side never answers
    let (_master, slave) = serialport::TTYPort::pair().unwrap();
    let name = serialport::SerialPort::name(&slave).unwrap();
    drop(slave);
    let dir = tempfile::tempdir().unwrap();
    let o = run(&["read-registers", "--port", &name, "--timeout-ms", "50"]);
    assert_eq!(code(&o), 2, "{}", text(&o.stderr));
    assert!(
        text(&o.stderr).contains("no Bus Pirate answered"),
        "{}",
        text(&o.stderr)
    );
    let o = run(&[
        "capture",
        "--port",
        "/nonexistent/tty",
        "--out",
        s(&dir.path().join("l.bin")),
    ]);
    assert_eq!(code(&o), 2);
    assert!(
        text(&o.stderr).contains("cannot open /nonexistent/tty"),
        "{}",
        text(&o.stderr)
    );
    assert!(
        !dir.path().join("l.bin").exists(),
        "no file without a device"
    );
    let o = run(&["capture", "--out", s(&dir.path().join("l.bin"))]);
    assert_eq!(code(&o), 2);
    assert!(text(&o.stderr).contains("--port"), "{}", text(&o.stderr));
}

#[test]
fn wrong_prod_id_is_refused_with_exit_1() {
    let _one_at_a_time = one_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    let emu = Emulator::start(dir.path(), &["--fault", "prod-id=0x4065"]);
    let o = run(&[
        "capture",
        "--port",
        emu.port(),
        "--out",
        s(&dir.path().join("l.bin")),
    ]);
    assert_eq!(code(&o), 1, "{}", text(&o.stderr));
    assert!(text(&o.stderr).contains("ADIS16485"), "{}", text(&o.stderr));
    assert!(
        text(&o.stderr).contains("no magnetometer"),
        "{}",
        text(&o.stderr)
    );
    let dir2 = tempfile::tempdir().unwrap();
    let emu2 = Emulator::start(dir2.path(), &["--fault", "prod-id=0x1234"]);
    let o = run(&["read-registers", "--port", emu2.port()]);
    assert_eq!(code(&o), 1, "{}", text(&o.stderr));
    assert!(
        text(&o.stderr).contains("unexpected PROD_ID 0x1234"),
        "{}",
        text(&o.stderr)
    );
}

fn write_cal_json(dir: &Path) -> PathBuf {
    let t = Matrix3::new(1.01, 0.02, -0.01, -0.015, 0.99, 0.005, 0.02, -0.01, 1.0);
    let x0 = Vector3::new(0.12, -0.08, 0.045);
    let mut cal = magcal_core::Calibration::new(magcal_core::Method::Paper, x0, t);
    cal.n_samples = 100;
    let mut doc = CalibrationDoc::from_calibration(&cal);
    let d = device_correction(&x0, &t, Normalization::S33, 0.5).unwrap();
    doc.adis16480 = Some(AdisDoc::from_correction(&d));
    let p = dir.join("cal.json");
    std::fs::write(&p, doc.to_json_pretty()).unwrap();
    p
}

#[test]
fn failed_flash_update_is_exit_1() {
    let _one_at_a_time = one_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    let cal = write_cal_json(dir.path());
    let emu = Emulator::start(dir.path(), &["--fault", "flash-fail"]);
    let o = run(&[
        "write",
        "--port",
        emu.port(),
        "--from",
        s(&cal),
        "--persist",
    ]);
    assert_eq!(code(&o), 1, "{}", text(&o.stderr));
    let err = text(&o.stderr);
    assert!(err.contains("flash update failed"), "{err}");
    assert!(err.contains("bit 6"), "{err}");
    // the registers were written and verified before the flash update
    assert!(text(&o.stdout).contains("all match"), "{}", text(&o.stdout));
    let o = run(&["read-registers", "--port", emu.port()]);
    assert!(
        text(&o.stdout).contains("FLSHCNT: 3"),
        "{}",
        text(&o.stdout)
    );
}

#[test]
fn dry_run_prints_frames_and_touches_no_port() {
    let _one_at_a_time = one_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    let cal = write_cal_json(dir.path());
    let o = run(&["write", "--from", s(&cal), "--dry-run", "--persist"]);
    assert_eq!(code(&o), 0, "{}", text(&o.stderr));
    let out = text(&o.stdout);
    assert!(out.contains("0x8002  select page 2"), "{out}");
    assert!(
        out.contains("0x8208  write GLOB_CMD low byte 0x08 (flash update)"),
        "{out}"
    );
    assert!(out.contains("read FLSHCNT_LOW"), "{out}");
    let writes = out
        .lines()
        .filter(|l| l.contains("  write SOFT_IRON_") || l.contains("  write HARD_IRON_"))
        .count();
    assert_eq!(writes, 24);
    // without the adis16480 section: a clear usage error
    let doc: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&cal).unwrap()).unwrap();
    let mut bare = doc.clone();
    bare.as_object_mut().unwrap().remove("adis16480");
    let p = dir.path().join("bare.json");
    std::fs::write(&p, bare.to_string()).unwrap();
    let o = run(&["write", "--from", s(&p), "--dry-run"]);
    assert_eq!(code(&o), 2);
    assert!(
        text(&o.stderr).contains("--registers"),
        "{}",
        text(&o.stderr)
    );
}

#[test]
fn lines_protocol_capture_and_calibrate() {
    let _one_at_a_time = one_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    let truth = dir.path().join("truth.json");
    let emu = Emulator::start(
        dir.path(),
        &["--protocol", "lines", "--rate", RATE, "--truth", s(&truth)],
    );
    let log = dir.path().join("lines.bin");
    let o = run(&[
        "capture",
        "--protocol",
        "lines",
        "--port",
        emu.port(),
        "--out",
        s(&log),
        "--samples",
        "2160",
    ]);
    assert_eq!(code(&o), 0, "{}", text(&o.stderr));
    let (recs, stats, header) = records(&log);
    assert_eq!((recs.len(), stats.corrupt), (2160, 0));
    assert_eq!(header.layout, magcal_cli::logfile::LAYOUT_LINES);
    assert!(matches!(recs[0], Record::Lines(l) if l.accel.is_some() && l.gyro.is_some()));
    let o = run(&[
        "calibrate",
        s(&log),
        "--functional",
        "variance",
        "--truth",
        s(&truth),
        "--json",
        "-",
    ]);
    assert_eq!(code(&o), 0, "{}", text(&o.stderr));
    let doc: serde_json::Value = serde_json::from_str(&text(&o.stdout)).unwrap();
    let e = doc["truth"]["heading_error_deg"].as_f64().unwrap();
    assert!(e < 0.2, "{e}");
}

#[test]
fn full_disk_stops_the_capture_with_a_clear_error() {
    let _one_at_a_time = one_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    let emu = Emulator::start(dir.path(), &["--rate", RATE]);
    let o = run(&[
        "capture",
        "--port",
        emu.port(),
        "--out",
        "/dev/full",
        "--force",
        "--samples",
        "10",
    ]);
    assert_eq!(code(&o), 2, "{}", text(&o.stderr));
    let err = text(&o.stderr);
    assert!(err.contains("disk is full"), "{err}");
}

/// The capture loop over the real pty path with a sink that fills up like
/// a disk: the capture stops with the disk-full error and everything
/// written before the disk filled reads back.
#[test]
fn full_disk_mid_capture_keeps_what_was_written() {
    let _one_at_a_time = one_at_a_time();
    use magcal_cli::capture::{self, AdisSource, CaptureError, Limits};
    use magcal_cli::device::adis16480::Adis16480;
    use magcal_cli::device::buspirate::{BusPirate, BusPirateConfig};
    use magcal_cli::logfile::{CappedWriter, LogWriter, WriteError};
    use std::sync::atomic::AtomicBool;

    let dir = tempfile::tempdir().unwrap();
    let emu = Emulator::start(dir.path(), &["--rate", RATE]);
    let bp = BusPirate::open(emu.port(), BusPirateConfig::default()).unwrap();
    let mut dev = Adis16480::new(bp);
    let id = dev.identify().unwrap();
    let header = capture::adis_header(&id, 0, None, 0);
    let header_len = header.encode().len() as u64;
    let cap = header_len + 300 * 56 + 17; // room for 300.3 records
    let mut log = LogWriter::create(CappedWriter::new(Vec::new(), cap), &header).unwrap();
    let stop = AtomicBool::new(false);
    let mut src = AdisSource::new(dev);
    let lim = Limits {
        duration: Some(Duration::from_secs(20)),
        ..Limits::default()
    };
    let err = capture::run(&mut src, &mut log, &header, lim, &stop, &mut |_| {}).unwrap_err();
    let CaptureError::Write { error, summary } = &err else {
        panic!("{err}")
    };
    assert!(
        matches!(
            error,
            WriteError::DiskFull {
                records_saved: 300,
                ..
            }
        ),
        "{error}"
    );
    assert!(summary.records >= 300);
    src.dev.into_bus().close();
    drop(log);
}

#[test]
fn rate_sets_dec_rate_and_caps_the_recording_and_meta_lands_in_the_header() {
    let _one_at_a_time = one_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    let emu = Emulator::start(dir.path(), &["--rate", RATE]);
    let log = dir.path().join("log.bin");
    let o = run(&[
        "capture",
        "--port",
        emu.port(),
        "--out",
        s(&log),
        "--rate",
        "100",
        "--duration",
        "1.5",
        "--meta",
        "operator=test",
        "--meta",
        "site=bench",
    ]);
    assert_eq!(code(&o), 0, "{}", text(&o.stderr));
    let (recs, _, header) = records(&log);
    assert_eq!(header.dec_rate, 24); // round(2460 / 100) - 1
    assert_eq!(header.rate_hz, 100.0);
    assert!(
        (60..=160).contains(&recs.len()),
        "{} records in 1.5 s at 100 Hz",
        recs.len()
    );
    for w in recs.windows(2) {
        let dt = w[1].time_s() - w[0].time_s();
        assert!(dt >= 0.0099 * 0.999, "{dt}");
    }
    assert_eq!(header.metadata["operator"], "test");
    assert_eq!(header.metadata["site"], "bench");
    assert_eq!(header.metadata["protocol"], "adis16480");
    assert!(
        header.metadata["command"]
            .as_str()
            .unwrap()
            .contains("capture")
    );
    // an existing --out is refused without --force
    let o = run(&[
        "capture",
        "--port",
        emu.port(),
        "--out",
        s(&log),
        "--samples",
        "1",
    ]);
    assert_eq!(code(&o), 2);
    assert!(text(&o.stderr).contains("--force"), "{}", text(&o.stderr));
    let o = run(&[
        "capture",
        "--port",
        emu.port(),
        "--out",
        s(&log),
        "--samples",
        "5",
        "--force",
    ]);
    assert_eq!(code(&o), 0, "{}", text(&o.stderr));
    assert_eq!(records(&log).0.len(), 5);
}
