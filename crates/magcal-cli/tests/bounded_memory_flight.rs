//! Flight logs are streamed, not read whole: a long ArduPilot DataFlash
//! log (`magcal_io::dataflash_stream`) or PX4 ULog (`magcal_io::ulog::
//! parse_from`, which keeps only the topics the reader uses) piped into
//! `magcal calibrate -` is read to its end in bounded memory
//! (docs/performance.md, "Flight logs from a pipe").

mod common;

use magcal_io::dataflash::Parser;

use common::{pipe_into_calibrate, stream_bytes, test_data};

/// The peak resident memory the streamed readers must stay under: a
/// reader holding the stream (512 MiB by default) would need far more.
const PEAK_LIMIT_KB: u64 = 32 * 1024;

/// Pipes `head`, then `unit` repeated to `total` bytes, into `magcal
/// calibrate -`: the whole stream is read, the refusal (exit 1) says
/// `refusal`, and the peak resident memory stays under [`PEAK_LIMIT_KB`].
fn read_to_the_end_in_bounded_memory(head: Vec<u8>, unit: &[u8], total: u64, refusal: &str) {
    let p = pipe_into_calibrate(head, unit, total);
    assert!(
        p.sent >= total,
        "magcal stopped reading after {} bytes: {}",
        p.sent,
        p.stderr
    );
    assert_eq!(p.code, Some(1), "{}", p.stderr);
    assert!(p.stderr.contains(refusal), "{}", p.stderr);
    assert!(p.peak_kb > 0, "VmHWM was never read");
    assert!(
        p.peak_kb < PEAK_LIMIT_KB,
        "peak resident memory {} MB",
        p.peak_kb / 1024
    );
}

/// The real fixture (pymavlink's test log: FMT, PARM, 8 records of each
/// compass) followed by `MAGCAL_STREAM_BYTES` (default 512 MiB) of one of
/// its own messages that the reader decodes and drops (not MAG, IMU, GPS,
/// PARM), piped into `magcal calibrate -`: the whole stream is read
/// (the refusal counts the 8 compass samples, which only the end of the
/// parse knows) and the peak resident memory stays under 32 MB (6 MB measured
/// for 512 MiB in 2.1 s on a loaded 2-core machine).
#[test]
fn a_long_dataflash_stream_is_read_in_bounded_memory() {
    let total = stream_bytes(512 << 20);
    let fixture = std::fs::read(test_data("real/logs/ardupilot_test.BIN")).unwrap();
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
    read_to_the_end_in_bounded_memory(fixture, &filler, total, "only 8 samples");
}

/// The first data message (`D`) of the ULog `log` whose topic `wanted`
/// accepts, whole (its 3 header bytes included), and the topic's name.
fn ulog_data_message(log: &[u8], wanted: impl Fn(&str) -> bool) -> Option<(Vec<u8>, String)> {
    let mut names = std::collections::HashMap::new();
    let mut pos = 16;
    while pos + 3 <= log.len() {
        let size = usize::from(u16::from_le_bytes([log[pos], log[pos + 1]]));
        let body = log.get(pos + 3..pos + 3 + size)?;
        match log[pos + 2] {
            b'A' => {
                let id = u16::from_le_bytes([body[1], body[2]]);
                names.insert(id, String::from_utf8_lossy(&body[3..]).to_string());
            }
            b'D' => {
                let id = u16::from_le_bytes([body[0], body[1]]);
                if let Some(n) = names.get(&id).filter(|n| wanted(n)) {
                    return Some((log[pos..pos + 3 + size].to_vec(), n.clone()));
                }
            }
            _ => {}
        }
        pos += 3 + size;
    }
    None
}

/// The real PX4 fixture (pyulog's sample log: two `sensor_mag` instances
/// of 6 messages) followed by `MAGCAL_STREAM_BYTES` (default 512 MiB) of
/// one of its own data messages of a topic the reader does not use,
/// piped into `magcal calibrate -`: the whole stream is read (the
/// refusal counts the compass's samples, known only at the end) and the
/// peak resident memory stays under 32 MB. Before the streamed parse the
/// whole stream was read into memory.
#[test]
fn a_long_ulog_stream_is_read_in_bounded_memory() {
    let total = stream_bytes(512 << 20);
    let fixture = std::fs::read(test_data("real/logs/px4_sample_log_small.ulg")).unwrap();
    let (filler, topic) = ulog_data_message(&fixture, |n| !magcal_io::px4::TOPICS.contains(&n))
        .expect("a data message of a topic magcal does not use");
    assert!(filler.len() > 20, "{topic}: {} bytes", filler.len());
    read_to_the_end_in_bounded_memory(fixture, &filler, total, "only 6 samples");
}
