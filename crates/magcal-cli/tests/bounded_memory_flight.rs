//! An ArduPilot DataFlash log is streamed, not read whole
//! (`magcal_io::dataflash_stream`): a long log piped into `magcal calibrate
//! -` is read to its end in bounded memory (docs/performance.md, "Flight
//! logs from a pipe").

use std::io::Write;
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use magcal_io::dataflash::Parser;

fn magcal() -> PathBuf {
    PathBuf::from(env!("CARGO_BIN_EXE_magcal"))
}

/// Peak resident memory of a running process, kB (`VmHWM`).
fn peak_kb(pid: u32) -> Option<u64> {
    let s = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    s.lines()
        .find_map(|l| l.strip_prefix("VmHWM:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
}

/// The real fixture (pymavlink's test log: FMT, PARM, 8 records of each
/// compass) followed by `MAGCAL_STREAM_BYTES` (default 512 MiB) of one of
/// its own messages that the reader decodes and drops (not MAG, IMU, GPS,
/// PARM), piped into `magcal calibrate -`: the whole stream is read
/// (the refusal counts the 8 compass samples, which only the end of the
/// parse knows) and the peak resident memory stays under 32 MB (6 MB measured
/// for 512 MiB in 2.1 s on a loaded 2-core machine) — a reader
/// holding the log would need more than the stream.
#[test]
fn a_long_dataflash_stream_is_read_in_bounded_memory() {
    let total: u64 = std::env::var("MAGCAL_STREAM_BYTES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(512 << 20);
    let fixture = std::fs::read(
        PathBuf::from(env!("CARGO_MANIFEST_DIR"))
            .join("../../tests/data/real/logs/ardupilot_test.BIN"),
    )
    .unwrap();
    // One message the reader does not keep, bytes and all.
    let filler = {
        let mut p = Parser::new(&fixture).unwrap();
        let mut found = None;
        while let Some(m) = p.next() {
            let m = m.unwrap();
            let keep = ["FMT", "PARM", "MSG", "FMTU", "UNIT", "MULT"];
            let n = m.name();
            if !keep.contains(&n)
                && !n.starts_with("MAG")
                && !n.starts_with("IMU")
                && !n.starts_with("GPS")
                && m.format.length > 20
            {
                found = Some(fixture[m.offset..m.offset + m.format.length].to_vec());
                break;
            }
        }
        found.expect("a message to repeat")
    };
    let mut child = Command::new(magcal())
        .args(["calibrate", "-"])
        .stdin(Stdio::piped())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let pid = child.id();
    let mut stdin = child.stdin.take().unwrap();
    let start = Instant::now();
    let writer = std::thread::spawn(move || {
        let mut block = Vec::with_capacity(1 << 20);
        while block.len() + filler.len() <= 1 << 20 {
            block.extend_from_slice(&filler);
        }
        let mut sent = 0u64;
        if stdin.write_all(&fixture).is_err() {
            return sent;
        }
        sent += fixture.len() as u64;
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
    assert!(
        sent >= total,
        "magcal stopped reading after {sent} bytes: {stderr}"
    );
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(stderr.contains("only 8 samples"), "{stderr}");
    assert!(peak > 0, "VmHWM was never read");
    assert!(peak < 32 * 1024, "peak resident memory {} MB", peak / 1024);
}
