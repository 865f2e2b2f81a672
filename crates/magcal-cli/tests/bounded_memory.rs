//! Bounded resources on hostile input: a long CSV stream is read in
//! bounded memory and refused clearly, and headers that claim absurd sizes
//! allocate nothing large (docs/reliability.md).

mod common;

use std::path::Path;
use std::process::Command;

use common::{magcal, pipe_into_calibrate, stream_bytes};

/// A generated stream of one repeated line (`MAGCAL_STREAM_BYTES`, default
/// 1 GiB) piped into `magcal calibrate -`: the peak resident memory stays
/// under 200 MB and the run ends with the refusal of identical samples.
#[test]
fn a_gigabyte_of_one_repeated_line_is_read_in_bounded_memory_and_refused() {
    let total = stream_bytes(1 << 30);
    let p = pipe_into_calibrate(
        b"t,mx,my,mz,ax,ay,az,gx,gy,gz\n".to_vec(),
        b"0.125,0.0625,-0.25,0.5,0.001,0.002,-0.999,0.01,0.02,0.03\n",
        total,
    );
    let (sent, stderr, peak) = (p.sent, &p.stderr, p.peak_kb);
    assert!(
        sent >= total,
        "magcal stopped reading after {sent} bytes: {stderr}"
    );
    assert_eq!(p.code, Some(1), "{stderr}");
    assert!(stderr.contains("are the same reading"), "{stderr}");
    assert!(peak > 0, "VmHWM was never read");
    assert!(peak < 200 * 1024, "peak resident memory {} MB", peak / 1024);
}

/// Runs `magcal calibrate FILE` with its address space limited to 1 GB:
/// a reader that believed an absurd size would abort (exit 134) instead of
/// refusing the file.
fn calibrate_limited(path: &Path) -> (Option<i32>, String) {
    let out = Command::new("sh")
        .arg("-c")
        .arg("ulimit -v 1048576 && exec \"$0\" calibrate \"$1\"")
        .arg(magcal())
        .arg(path)
        .output()
        .unwrap();
    (out.status.code(), String::from_utf8(out.stderr).unwrap())
}

fn sim_log(dir: &Path) -> Vec<u8> {
    let p = dir.join("sim.bin");
    let o = Command::new(magcal())
        .args([
            "simulate",
            "--seed",
            "3",
            "--samples-per-turn",
            "50",
            "--out",
        ])
        .arg(&p)
        .output()
        .unwrap();
    assert!(o.status.success());
    std::fs::read(p).unwrap()
}

#[test]
fn headers_claiming_absurd_sizes_allocate_nothing_large() {
    let dir = tempfile::tempdir().unwrap();
    let bin = sim_log(dir.path());
    let header_len = u32::from_le_bytes(bin[12..16].try_into().unwrap()) as usize;
    let cases: Vec<(&str, Vec<u8>, i32, &str)> = vec![
        (
            "header_len",
            {
                let mut b = bin.clone();
                b[12..16].copy_from_slice(&u32::MAX.to_le_bytes());
                b
            },
            2,
            "header length 4294967295",
        ),
        (
            "metadata_len",
            {
                let mut b = bin.clone();
                b[88..92].copy_from_slice(&u32::MAX.to_le_bytes());
                b
            },
            2,
            "the header is damaged",
        ),
        (
            "record_len",
            {
                let mut b = bin.clone();
                b[16..18].copy_from_slice(&u16::MAX.to_le_bytes());
                b
            },
            2,
            "",
        ),
        (
            "records numbered up to 2^32 - 1",
            {
                // every record's seq claims the end of the counter: a reader
                // that sized anything by record number would need 2^32 slots
                let mut b = bin.clone();
                let k = (b.len() - header_len) / 56;
                let last = header_len + 56 * (k - 1);
                b[last..last + 4].copy_from_slice(&u32::MAX.to_le_bytes());
                b
            },
            0,
            "",
        ),
    ];
    for (what, bytes, exit, message) in cases {
        let p = dir.path().join(format!("{}.bin", what.replace(' ', "_")));
        std::fs::write(&p, bytes).unwrap();
        let (code, stderr) = calibrate_limited(&p);
        assert!(
            code == Some(exit) || (exit == 0 && code == Some(1)),
            "{what}: exit {code:?}: {stderr}"
        );
        assert!(stderr.contains(message), "{what}: {stderr}");
    }
}
