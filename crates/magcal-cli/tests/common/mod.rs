//! What the CLI's integration tests share: the binary under test, and a
//! long stream piped into `magcal calibrate -` with its peak memory
//! watched (`bounded_memory.rs`, `bounded_memory_flight.rs`).
#![allow(dead_code)] // each test file uses a part

use std::io::Write;
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// The `magcal` binary of this build.
pub fn magcal() -> PathBuf {
    PathBuf::from(env!("CARGO_BIN_EXE_magcal"))
}

/// A file of the repository's `tests/data/`.
pub fn test_data(rel: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../tests/data")
        .join(rel)
}

/// Peak resident memory of a running process, kB (`VmHWM`).
pub fn peak_kb(pid: u32) -> Option<u64> {
    let s = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    s.lines()
        .find_map(|l| l.strip_prefix("VmHWM:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
}

/// The stream length a bounded-memory test pipes: `MAGCAL_STREAM_BYTES`
/// when set, else `default`.
pub fn stream_bytes(default: u64) -> u64 {
    std::env::var("MAGCAL_STREAM_BYTES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

/// What [`pipe_into_calibrate`] saw.
#[derive(Debug)]
pub struct Piped {
    /// Bytes written before magcal stopped reading or the stream ended.
    pub sent: u64,
    /// The peak resident memory, kB (0 when it was never read).
    pub peak_kb: u64,
    /// magcal's exit code.
    pub code: Option<i32>,
    /// Its standard error.
    pub stderr: String,
}

/// Pipes `head`, then `unit` repeated (in blocks of about 1 MiB) until at
/// least `total` bytes are sent, into `magcal calibrate -`, polling its
/// peak resident memory every 20 ms.
pub fn pipe_into_calibrate(head: Vec<u8>, unit: &[u8], total: u64) -> Piped {
    assert!(!unit.is_empty());
    let mut child = Command::new(magcal())
        .args(["calibrate", "-"])
        .stdin(Stdio::piped())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let pid = child.id();
    let mut stdin = child.stdin.take().unwrap();
    let mut block = Vec::with_capacity((1 << 20) + unit.len());
    while block.len() + unit.len() <= 1 << 20 || block.is_empty() {
        block.extend_from_slice(unit);
    }
    let start = Instant::now();
    let writer = std::thread::spawn(move || {
        let mut sent = 0u64;
        if stdin.write_all(&head).is_err() {
            return sent;
        }
        sent += head.len() as u64;
        while sent < total {
            if stdin.write_all(&block).is_err() {
                break; // magcal stopped reading
            }
            sent += block.len() as u64;
        }
        sent
    });
    let mut peak = 0;
    while child.try_wait().unwrap().is_none() {
        if let Some(p) = peak_kb(pid) {
            peak = peak.max(p);
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let sent = writer.join().unwrap();
    let out = child.wait_with_output().unwrap();
    let stderr = String::from_utf8(out.stderr).unwrap();
    eprintln!(
        "{sent} bytes in {:.1} s, peak resident {} MB",
        start.elapsed().as_secs_f64(),
        peak / 1024
    );
    Piped {
        sent,
        peak_kb: peak,
        code: out.status.code(),
        stderr,
    }
}
