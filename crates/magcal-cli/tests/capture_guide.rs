//! The live guide and the closing verdict of `magcal capture`, end to end:
//! `magcal emulate` on one pseudo-terminal (the device), the capture's
//! stderr on another (the user's terminal), and the verdict checked
//! against the exit code of `magcal calibrate` on the same log.

use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use assert_cmd::cargo::cargo_bin;

const RATE: &str = "500";
const CMD_TIMEOUT: Duration = Duration::from_secs(60);

/// These tests start emulators and captures: one at a time (as in
/// tests/device.rs), so that a small machine does not starve them.
static LOCK: std::sync::Mutex<()> = std::sync::Mutex::new(());

struct Emulator {
    child: Child,
    link: PathBuf,
}

impl Emulator {
    fn start(dir: &Path) -> Emulator {
        let link = dir.join("pty");
        let child = Command::new(cargo_bin("magcal"))
            .args(["emulate", "--quiet", "--rate", RATE, "--link"])
            .arg(&link)
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        let t0 = Instant::now();
        while std::fs::symlink_metadata(&link).is_err() {
            assert!(t0.elapsed() < Duration::from_secs(20), "no emulator link");
            std::thread::sleep(Duration::from_millis(10));
        }
        Emulator { child, link }
    }
}

impl Drop for Emulator {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Runs `magcal ARGS` with its stderr on a fresh pseudo-terminal: exit
/// code, stdout, and everything written to the terminal.
fn run_on_terminal(args: &[&str]) -> (i32, String, String) {
    let (mut master, slave) = serialport::TTYPort::pair().expect("a pty pair");
    let name = serialport::SerialPort::name(&slave).expect("the pty has a name");
    let term = std::fs::OpenOptions::new()
        .read(true)
        .write(true)
        .open(&name)
        .unwrap();
    let mut child = Command::new(cargo_bin("magcal"))
        .args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::from(term))
        .spawn()
        .unwrap();
    drop(slave);
    serialport::SerialPort::set_timeout(&mut master, Duration::from_millis(100)).unwrap();
    let reader = std::thread::spawn(move || {
        let mut out = Vec::new();
        let mut buf = [0u8; 4096];
        let t0 = Instant::now();
        while t0.elapsed() < CMD_TIMEOUT {
            match master.read(&mut buf) {
                Ok(0) => break,
                Ok(n) => out.extend_from_slice(&buf[..n]),
                Err(e) if e.kind() == std::io::ErrorKind::TimedOut => {}
                Err(_) => break, // EIO: every slave descriptor is closed
            }
        }
        out
    });
    let mut stdout = String::new();
    child
        .stdout
        .take()
        .unwrap()
        .read_to_string(&mut stdout)
        .unwrap();
    let t0 = Instant::now();
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        if t0.elapsed() > CMD_TIMEOUT {
            let _ = child.kill();
            panic!("capture timed out");
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    let term = String::from_utf8_lossy(&reader.join().unwrap()).into_owned();
    (status.code().unwrap(), stdout, term)
}

fn run(args: &[&str]) -> std::process::Output {
    assert_cmd::Command::new(cargo_bin("magcal"))
        .args(args)
        .timeout(CMD_TIMEOUT)
        .output()
        .unwrap()
}

/// The exit code a verdict line states: "… exits N …".
fn verdict_code(stdout: &str) -> i32 {
    let line = stdout
        .lines()
        .find(|l| l.starts_with("verdict: "))
        .unwrap_or_else(|| panic!("no verdict line in {stdout}"));
    let rest = &line[line.find("exits ").expect("exits N") + 6..];
    rest.chars()
        .take_while(char::is_ascii_digit)
        .collect::<String>()
        .parse()
        .unwrap()
}

fn calibrate_code(log: &Path, method: &str) -> i32 {
    let o = run(&["calibrate", log.to_str().unwrap(), "--method", method]);
    o.status.code().unwrap()
}

#[test]
fn the_guide_draws_on_a_terminal_and_the_verdict_is_calibrates_exit_code() {
    let _one = LOCK.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tempfile::tempdir().unwrap();
    let emu = Emulator::start(dir.path());
    let port = emu.link.to_str().unwrap().to_string();

    // A whole protocol, guided on a terminal: auto runs accel on the
    // ADIS16480, which needs no vertical turns.
    let log = dir.path().join("full.bin");
    let (code, stdout, term) = run_on_terminal(&[
        "capture",
        "--port",
        &port,
        "--out",
        log.to_str().unwrap(),
        "--samples",
        "2160",
    ]);
    assert_eq!(code, 0, "{stdout}\n{term}");
    for want in [
        "magcal capture — method auto → accel",
        "no vertical turns needed",
        "any tilt is fine",
        "dropped: 0 overruns",
        "coverage",
        "still missing",
        "\x1b[17A", // redrawn in place
    ] {
        assert!(term.contains(want), "{want:?} not on the terminal:\n{term}");
    }
    assert!(stdout.contains("will calibrate"), "{stdout}");
    assert_eq!(verdict_code(&stdout), 0);
    assert_eq!(calibrate_code(&log, "auto"), 0);

    // Too short a recording: the verdict says it will not calibrate, with
    // calibrate's own exit code and reason.
    let short = dir.path().join("short.bin");
    let (code, stdout, _) = run_on_terminal(&[
        "capture",
        "--port",
        &port,
        "--out",
        short.to_str().unwrap(),
        "--samples",
        "40",
        "--method",
        "paper",
    ]);
    assert_eq!(code, 0, "{stdout}");
    assert!(stdout.contains("will NOT calibrate"), "{stdout}");
    let v = verdict_code(&stdout);
    assert_eq!(v, calibrate_code(&short, "paper"), "{stdout}");
    assert_eq!(v, 1, "{stdout}");

    // stderr not a terminal: plain lines, and the turn protocol for paper.
    let plain = dir.path().join("plain.bin");
    let o = run(&[
        "capture",
        "--port",
        &port,
        "--out",
        plain.to_str().unwrap(),
        "--samples",
        "2160",
        "--method",
        "paper",
    ]);
    assert_eq!(
        o.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !err.contains('\x1b'),
        "no escape codes off a terminal: {err}"
    );
    assert!(err.contains("turn 1 of 3: hold body z vertical"), "{err}");
    assert!(err.contains("level enough"), "{err}");
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert_eq!(
        verdict_code(&stdout),
        calibrate_code(&plain, "paper"),
        "{stdout}"
    );
    drop(emu);
}
