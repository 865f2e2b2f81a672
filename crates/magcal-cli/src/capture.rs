//! `magcal capture`: recording a device into a `log.bin` until a duration,
//! a sample count or a stop request (Ctrl-C) ends it, with a live guide
//! through the three-turn protocol.
//!
//! The loop is generic over a [`Source`] (the ADIS16480 through the Bus
//! Pirate, or a device printing text lines) and over the log's sink, so
//! the same code is tested with a size-capped writer (the full-disk path)
//! and run on a file. Every exit path — the end, Ctrl-C, an unplugged
//! device, a full disk — flushes what was recorded; only a SIGKILL or a
//! power cut can lose the records of the last [`FLUSH_INTERVAL`].
//!
//! [`FLUSH_INTERVAL`]: crate::logfile::FLUSH_INTERVAL

use std::io::{self, Read};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use crate::device::adis16480::{Adis16480, DeviceError, Identity, SampleWords};
use crate::device::bus::FrameBus;
use crate::guide::{Coverage, TurnTracker};
use crate::guide_view::GuideStats;
use crate::logfile::{
    AdisRecord, Durable, Header, LinesRecord, LogWriter, Record, STATUS_RESYNC, WriteError,
};

/// How long the ADIS source waits between polls that found no new data.
pub const POLL_IDLE: Duration = Duration::from_micros(250);

/// Transactions in a row that may fail (each after the driver's own
/// retries) before the ADIS source gives up on the link.
pub const MAX_CONSECUTIVE_FAILURES: u32 = 10;

/// A sample from a source, before it gets its record number.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Raw {
    /// ADIS16480 register words.
    Adis(SampleWords),
    /// Text-line values.
    Lines {
        /// Magnetometer.
        mag: [f64; 3],
        /// Accelerometer, if printed.
        accel: Option<[f64; 3]>,
        /// Gyro, if printed.
        gyro: Option<[f64; 3]>,
    },
}

/// Why a source stopped.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SourceError {
    /// The device went away.
    #[error("the device disconnected: {0}")]
    Disconnected(String),
    /// The device or its link failed in another way.
    #[error("{0}")]
    Device(String),
}

/// Something that produces samples.
pub trait Source {
    /// Blocks until a new sample arrives (`Ok(Some)`), `stop` is set or
    /// `deadline` passes (`Ok(None)`). The flag says whether the link was
    /// resynchronised (samples may be missing) since the last sample.
    ///
    /// # Errors
    /// [`SourceError`].
    fn next(
        &mut self,
        stop: &AtomicBool,
        deadline: Option<Instant>,
    ) -> Result<Option<(Raw, bool)>, SourceError>;
}

/// The ADIS16480 through any [`FrameBus`], polling SYS_E_FLAG bit 8.
#[derive(Debug)]
pub struct AdisSource<B> {
    /// The driver.
    pub dev: Adis16480<B>,
    recoveries: u64,
    failures: u32,
}

impl<B: FrameBus> AdisSource<B> {
    /// A source on an identified device.
    pub fn new(dev: Adis16480<B>) -> Self {
        let recoveries = dev.recoveries();
        AdisSource {
            dev,
            recoveries,
            failures: 0,
        }
    }

    fn fail(&self, e: DeviceError<B::Error>) -> SourceError {
        if is_disconnect(&e) {
            SourceError::Disconnected(e.to_string())
        } else {
            SourceError::Device(format!(
                "the link to the device keeps failing ({e}) after {} resynchronisations",
                self.dev.recoveries()
            ))
        }
    }
}

/// Whether a device error means the device is gone.
pub fn is_disconnect<E: std::error::Error + 'static>(e: &DeviceError<E>) -> bool {
    let DeviceError::Bus(inner) = e else {
        return false;
    };
    let any: &(dyn std::error::Error + 'static) = inner;
    #[cfg(feature = "device")]
    if let Some(bp) = any.downcast_ref::<crate::device::buspirate::BusPirateError>() {
        return bp.is_disconnect();
    }
    let _ = any;
    false
}

impl<B: FrameBus> Source for AdisSource<B> {
    fn next(
        &mut self,
        stop: &AtomicBool,
        deadline: Option<Instant>,
    ) -> Result<Option<(Raw, bool)>, SourceError> {
        loop {
            if stop.load(Ordering::Relaxed) || deadline.is_some_and(|d| Instant::now() >= d) {
                return Ok(None);
            }
            let w = match self.dev.read_sample() {
                Ok(w) => {
                    self.failures = 0;
                    w
                }
                Err(e)
                    if Adis16480::<B>::is_transient(&e)
                        && self.failures < MAX_CONSECUTIVE_FAILURES =>
                {
                    self.failures += 1;
                    if let Err(e) = self.dev.recover() {
                        return Err(self.fail(e));
                    }
                    continue;
                }
                Err(e) => return Err(self.fail(e)),
            };
            if w.is_fresh() {
                let resynced = self.dev.recoveries() != self.recoveries;
                self.recoveries = self.dev.recoveries();
                return Ok(Some((Raw::Adis(w), resynced)));
            }
            std::thread::sleep(POLL_IDLE);
        }
    }
}

/// A device printing one sample per text line,
/// `mx,my,mz[,ax,ay,az[,gx,gy,gz]]` (comma, semicolon, tab or space
/// separated; lines starting with `#` and lines that do not parse are
/// skipped and counted).
#[derive(Debug)]
pub struct LinesSource<R> {
    port: R,
    buf: Vec<u8>,
    start: usize,
    /// Lines that did not parse.
    pub skipped: u64,
    skipped_since: bool,
}

impl<R: Read> LinesSource<R> {
    /// A source reading `port` (whose reads time out now and then).
    pub fn new(port: R) -> Self {
        LinesSource {
            port,
            buf: Vec::with_capacity(4096),
            start: 0,
            skipped: 0,
            skipped_since: false,
        }
    }
}

/// Parses one text line; `None` if it is not a sample.
///
/// # Examples
/// ```
/// use magcal_cli::capture::{parse_line, Raw};
/// assert_eq!(parse_line("0.1,0.2,0.3"), Some(Raw::Lines { mag: [0.1, 0.2, 0.3], accel: None, gyro: None }));
/// assert!(matches!(parse_line("1 2 3 0 0 -1"), Some(Raw::Lines { accel: Some(_), gyro: None, .. })));
/// assert_eq!(parse_line("# header"), None);
/// assert_eq!(parse_line("1,2"), None);
/// ```
pub fn parse_line(line: &str) -> Option<Raw> {
    let line = line.trim();
    if line.is_empty() || line.starts_with('#') {
        return None;
    }
    let vals: Vec<f64> = line
        .split([',', ';', '\t', ' '])
        .filter(|s| !s.is_empty())
        .map(str::parse::<f64>)
        .collect::<Result<_, _>>()
        .ok()?;
    if !(vals.len() == 3 || vals.len() == 6 || vals.len() == 9)
        || vals[..3].iter().any(|v| !v.is_finite())
    {
        return None;
    }
    let t = |k: usize| [vals[k], vals[k + 1], vals[k + 2]];
    Some(Raw::Lines {
        mag: t(0),
        accel: (vals.len() >= 6).then(|| t(3)),
        gyro: (vals.len() == 9).then(|| t(6)),
    })
}

impl<R: Read> Source for LinesSource<R> {
    fn next(
        &mut self,
        stop: &AtomicBool,
        deadline: Option<Instant>,
    ) -> Result<Option<(Raw, bool)>, SourceError> {
        loop {
            // A complete line in the buffer?
            if let Some(pos) = self.buf[self.start..].iter().position(|b| *b == b'\n') {
                let end = self.start + pos;
                let line = String::from_utf8_lossy(&self.buf[self.start..end]).into_owned();
                self.start = end + 1;
                if self.start > 2048 {
                    self.buf.drain(..self.start);
                    self.start = 0;
                }
                let trimmed = line.trim();
                if trimmed.is_empty() || trimmed.starts_with('#') {
                    continue;
                }
                match parse_line(&line) {
                    Some(raw) => {
                        let flag = std::mem::take(&mut self.skipped_since);
                        return Ok(Some((raw, flag)));
                    }
                    None => {
                        self.skipped += 1;
                        self.skipped_since = true;
                        continue;
                    }
                }
            }
            if self.buf.len() - self.start > 4096 {
                // no newline in 4 KiB: not a text-line device
                self.skipped += 1;
                self.skipped_since = true;
                self.buf.clear();
                self.start = 0;
            }
            if stop.load(Ordering::Relaxed) || deadline.is_some_and(|d| Instant::now() >= d) {
                return Ok(None);
            }
            let mut chunk = [0u8; 1024];
            match self.port.read(&mut chunk) {
                Ok(0) => return Err(SourceError::Disconnected("end of input".into())),
                Ok(n) => self.buf.extend_from_slice(&chunk[..n]),
                Err(e)
                    if matches!(
                        e.kind(),
                        io::ErrorKind::TimedOut
                            | io::ErrorKind::WouldBlock
                            | io::ErrorKind::Interrupted
                    ) => {}
                Err(e) => {
                    let gone = matches!(e.kind(), io::ErrorKind::BrokenPipe)
                        || matches!(e.raw_os_error(), Some(5 | 6 | 19));
                    return Err(if gone {
                        SourceError::Disconnected(e.to_string())
                    } else {
                        SourceError::Device(format!("serial read error: {e}"))
                    });
                }
            }
        }
    }
}

/// When to stop.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Limits {
    /// Stop after this long.
    pub duration: Option<Duration>,
    /// Stop after this many records.
    pub samples: Option<u64>,
    /// Record at most this many samples per second (others are read and
    /// dropped).
    pub rate_hz: Option<f64>,
}

/// A snapshot for the progress display.
#[derive(Debug, Clone)]
pub struct Progress<'a> {
    /// Records written.
    pub records: u64,
    /// Seconds since the start.
    pub elapsed_s: f64,
    /// Records per second over the last second or so.
    pub rate_hz: f64,
    /// The protocol tracker.
    pub tracker: &'a TurnTracker,
    /// Sphere coverage so far, 0 to 1.
    pub coverage: f64,
    /// The coverage itself (the directions seen), for the guide's map.
    pub coverage_state: &'a Coverage,
    /// The guide's per-sample statistics (tilt, overruns, gravity).
    pub stats: &'a GuideStats,
    /// Records flagged as following a link resynchronisation.
    pub resyncs: u64,
}

impl Progress<'_> {
    /// The progress line: samples, rate, vertical axis, turn angle,
    /// complete turns, coverage.
    pub fn line(&self) -> String {
        format!(
            "{:>7} samples  {:6.1} Hz  {:6.1} s | {} | coverage {:3.0}%",
            self.records,
            self.rate_hz,
            self.elapsed_s,
            self.tracker.status_line(),
            100.0 * self.coverage
        )
    }
}

/// How a capture ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Ending {
    /// The duration or sample count was reached.
    Limit,
    /// A stop was requested (Ctrl-C, SIGTERM).
    Stopped,
}

/// What a capture did.
#[derive(Debug, Clone)]
pub struct Summary {
    /// Records written (and flushed).
    pub records: u64,
    /// Seconds recorded.
    pub elapsed_s: f64,
    /// Records flagged as following a resynchronisation.
    pub resyncs: u64,
    /// The protocol tracker at the end.
    pub tracker: TurnTracker,
    /// Sphere coverage at the end.
    pub coverage: f64,
    /// The coverage itself at the end.
    pub coverage_state: Coverage,
    /// The guide's per-sample statistics at the end.
    pub stats: GuideStats,
    /// Seconds since the start and records per second at the end.
    pub rate_hz: f64,
}

impl Summary {
    /// One line: `"2160 records in 4.3 s (499.9 Hz), turns z y x complete,
    /// coverage 58%"`.
    pub fn line(&self) -> String {
        let done = self.tracker.complete();
        let turns: Vec<&str> = [
            magcal_core::Axis::Z,
            magcal_core::Axis::Y,
            magcal_core::Axis::X,
        ]
        .iter()
        .filter(|a| done[a.index()])
        .map(|a| a.as_str())
        .collect();
        let turns = if turns.is_empty() {
            "no complete turn".to_string()
        } else {
            format!("turns {} complete", turns.join(" "))
        };
        let rate = if self.elapsed_s > 0.0 {
            self.records as f64 / self.elapsed_s
        } else {
            0.0
        };
        let resync = if self.resyncs > 0 {
            format!(", {} after link resynchronisations", self.resyncs)
        } else {
            String::new()
        };
        format!(
            "{} records in {:.1} s ({:.1} Hz), {turns}, coverage {:.0}%{resync}",
            self.records,
            self.elapsed_s,
            rate,
            100.0 * self.coverage
        )
    }
}

/// Why a capture stopped early. The summary says what was saved.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum CaptureError {
    /// The source failed (an unplugged device, a link that keeps failing).
    #[error("{error}: the {} records before are saved", summary.records)]
    Source {
        /// The source's error.
        error: SourceError,
        /// What was saved.
        summary: Box<Summary>,
    },
    /// The log could not be written (a full disk).
    #[error("{error}")]
    Write {
        /// The writer's error.
        error: WriteError,
        /// What was recorded (the writer says how much is on disk).
        summary: Box<Summary>,
    },
}

/// The scales needed to feed the tracker from a raw sample.
fn physical(raw: &Raw, h: &Header) -> ([f64; 3], Option<[f64; 3]>, Option<[f64; 3]>) {
    let rec = match raw {
        Raw::Adis(w) => Record::Adis(AdisRecord {
            words: *w,
            ..AdisRecord::default()
        }),
        Raw::Lines { mag, accel, gyro } => Record::Lines(LinesRecord {
            mag: *mag,
            accel: *accel,
            gyro: *gyro,
            ..LinesRecord::default()
        }),
    };
    (rec.mag(h), rec.accel(h), rec.gyro_rad_s(h))
}

/// Records from `source` into `log` until a limit, `stop`, or an error,
/// calling `progress` about ten times a second. The log is flushed on
/// every exit path (`finish` is left to the caller, which owns the sink).
///
/// # Errors
/// [`CaptureError`], after flushing what was recorded.
pub fn run<S: Source, W: Durable>(
    source: &mut S,
    log: &mut LogWriter<W>,
    header: &Header,
    limits: Limits,
    stop: &AtomicBool,
    progress: &mut dyn FnMut(&Progress<'_>),
) -> Result<Summary, CaptureError> {
    let start = Instant::now();
    let deadline = limits.duration.map(|d| start + d);
    let min_step = limits
        .rate_hz
        .filter(|r| *r > 0.0)
        .map(|r| Duration::from_secs_f64(0.999 / r));
    let mut tracker = TurnTracker::new();
    let mut coverage = Coverage::new();
    let mut records = 0u64;
    let mut resyncs = 0u64;
    let mut last_kept: Option<Instant> = None;
    let mut pending_resync = false;
    let mut last_progress = start;
    let mut window = (start, 0u64);
    let mut rate = 0.0;
    let mut cov = 0.0;
    let mut stats = GuideStats::new();

    let summary =
        |records, tracker: &TurnTracker, coverage: &Coverage, stats: &GuideStats, resyncs| {
            let elapsed_s = start.elapsed().as_secs_f64();
            Summary {
                records,
                elapsed_s,
                resyncs,
                tracker: tracker.clone(),
                coverage: coverage.fraction(),
                coverage_state: coverage.clone(),
                stats: stats.clone(),
                rate_hz: if elapsed_s > 0.0 {
                    records as f64 / elapsed_s
                } else {
                    0.0
                },
            }
        };

    loop {
        if limits.samples.is_some_and(|n| records >= n) {
            break;
        }
        let next = source.next(stop, deadline);
        let (raw, resynced) = match next {
            Ok(Some(s)) => s,
            Ok(None) => break,
            Err(error) => {
                let flushed = log.flush();
                let s = summary(records, &tracker, &coverage, &stats, resyncs);
                return Err(match flushed {
                    Ok(()) => CaptureError::Source {
                        error,
                        summary: Box::new(s),
                    },
                    Err(error) => CaptureError::Write {
                        error,
                        summary: Box::new(s),
                    },
                });
            }
        };
        pending_resync |= resynced;
        let now = Instant::now();
        if let (Some(step), Some(prev)) = (min_step, last_kept)
            && now.duration_since(prev) < step
        {
            continue;
        }
        last_kept = Some(now);
        let t_ns = u64::try_from(now.duration_since(start).as_nanos()).unwrap_or(u64::MAX);
        let status = if std::mem::take(&mut pending_resync) {
            resyncs += 1;
            STATUS_RESYNC
        } else {
            0
        };
        let seq = records as u32;
        let rec = match raw {
            Raw::Adis(words) => Record::Adis(AdisRecord {
                seq,
                t_ns,
                status,
                words,
            }),
            Raw::Lines { mag, accel, gyro } => Record::Lines(LinesRecord {
                seq,
                t_ns,
                status,
                mag,
                accel,
                gyro,
            }),
        };
        if let Err(error) = log.append(&rec) {
            let s = summary(records, &tracker, &coverage, &stats, resyncs);
            return Err(CaptureError::Write {
                error,
                summary: Box::new(s),
            });
        }
        records += 1;
        let (m, a, g) = physical(&raw, header);
        tracker.push(t_ns as f64 * 1e-9, a, g);
        coverage.push(m);
        let overrun = matches!(&raw, Raw::Adis(w) if w.sys_e_flag & crate::device::adis16480::FLAG_OVERRUN != 0);
        stats.push(m, a, g, overrun);
        if now.duration_since(last_progress) >= Duration::from_millis(100) {
            last_progress = now;
            let span = now.duration_since(window.0).as_secs_f64();
            if span >= 1.0 {
                rate = (records - window.1) as f64 / span;
                window = (now, records);
            } else if window.1 == 0 && span > 0.0 {
                rate = records as f64 / span;
            }
            cov = coverage.fraction();
            progress(&Progress {
                records,
                elapsed_s: start.elapsed().as_secs_f64(),
                rate_hz: rate,
                tracker: &tracker,
                coverage: cov,
                coverage_state: &coverage,
                stats: &stats,
                resyncs,
            });
        }
    }
    let _ = cov;
    let s = summary(records, &tracker, &coverage, &stats, resyncs);
    if let Err(error) = log.flush() {
        return Err(CaptureError::Write {
            error,
            summary: Box::new(s),
        });
    }
    Ok(s)
}

/// A header for an identified ADIS16480.
pub fn adis_header(
    id: &Identity,
    dec_rate: u16,
    rate_hz: Option<f64>,
    start_unix_ns: i64,
) -> Header {
    Header {
        prod_id: id.prod_id,
        firm_rev: id.firm_rev,
        firm_dm: id.firm_dm,
        firm_y: id.firm_y,
        serial_num: id.serial,
        dec_rate,
        start_unix_ns,
        rate_hz: rate_hz.unwrap_or(0.0),
        ..Header::adis16480()
    }
}

/// The DEC_RATE for a requested output rate: `round(2460 / rate) − 1`,
/// clamped to 0–2047.
///
/// # Examples
/// ```
/// assert_eq!(magcal_cli::capture::dec_rate_for(2460.0), 0);
/// assert_eq!(magcal_cli::capture::dec_rate_for(100.0), 24);
/// assert_eq!(magcal_cli::capture::dec_rate_for(0.1), 2047);
/// ```
pub fn dec_rate_for(rate_hz: f64) -> u16 {
    let d = (crate::device::adis16480::BASE_RATE_HZ / rate_hz).round() - 1.0;
    d.clamp(0.0, 2047.0) as u16
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::logfile::{CappedWriter, LogReader};

    /// A source of `n` fake ADIS samples, one every call.
    struct Fake {
        left: u32,
        fail_at_end: bool,
    }
    impl Source for Fake {
        fn next(
            &mut self,
            stop: &AtomicBool,
            _: Option<Instant>,
        ) -> Result<Option<(Raw, bool)>, SourceError> {
            if stop.load(Ordering::Relaxed) {
                return Ok(None);
            }
            if self.left == 0 {
                return if self.fail_at_end {
                    Err(SourceError::Disconnected("unplugged".into()))
                } else {
                    Ok(None)
                };
            }
            self.left -= 1;
            let w = SampleWords {
                magn: [self.left as u16, 0, 0],
                accel: [[0, 0], [0, 0], [0, (-1250i16) as u16]],
                ..SampleWords::default()
            };
            Ok(Some((Raw::Adis(w), false)))
        }
    }

    #[test]
    fn disconnect_keeps_every_record() {
        let h = Header::adis16480();
        let mut log = LogWriter::create(Vec::new(), &h).unwrap();
        let stop = AtomicBool::new(false);
        let mut src = Fake {
            left: 300,
            fail_at_end: true,
        };
        let err = run(
            &mut src,
            &mut log,
            &h,
            Limits::default(),
            &stop,
            &mut |_| {},
        )
        .unwrap_err();
        let CaptureError::Source { summary, .. } = err else {
            panic!("{err}")
        };
        assert_eq!(summary.records, 300);
        let bytes = log.finish().unwrap();
        let mut r = LogReader::new(bytes.as_slice()).unwrap();
        assert_eq!(r.by_ref().count(), 300);
        assert_eq!(r.stats().corrupt, 0);
    }

    #[test]
    fn sample_limit_and_stop_flag() {
        let h = Header::adis16480();
        let mut log = LogWriter::create(Vec::new(), &h).unwrap();
        let stop = AtomicBool::new(false);
        let mut src = Fake {
            left: 1000,
            fail_at_end: false,
        };
        let lim = Limits {
            samples: Some(10),
            ..Limits::default()
        };
        let s = run(&mut src, &mut log, &h, lim, &stop, &mut |_| {}).unwrap();
        assert_eq!(s.records, 10);
        stop.store(true, Ordering::Relaxed);
        let s = run(
            &mut src,
            &mut log,
            &h,
            Limits::default(),
            &stop,
            &mut |_| {},
        )
        .unwrap();
        assert_eq!(s.records, 0);
    }

    #[test]
    fn full_disk_stops_the_capture_and_keeps_what_was_written() {
        let h = Header::adis16480();
        let cap = h.encode().len() as u64 + 100 * 56 + 20;
        let mut log = LogWriter::create(CappedWriter::new(Vec::new(), cap), &h).unwrap();
        let stop = AtomicBool::new(false);
        let mut src = Fake {
            left: 1000,
            fail_at_end: false,
        };
        // no flush happens within 500 ms here, so the final flush hits the cap
        let err = run(
            &mut src,
            &mut log,
            &h,
            Limits::default(),
            &stop,
            &mut |_| {},
        )
        .unwrap_err();
        let CaptureError::Write { error, .. } = &err else {
            panic!("{err}")
        };
        assert_eq!(error.records_saved(), 100);
        assert!(err.to_string().contains("disk is full"), "{err}");
    }

    #[test]
    fn lines_source_parses_and_skips() {
        let text = b"# hello\n0.1,0.2,0.3\ngarbage\n\n1;2;3;0;0;-1;0.1;0.2;0.3\r\n1,2\n";
        let mut src = LinesSource::new(&text[..]);
        let stop = AtomicBool::new(false);
        let (a, f) = src.next(&stop, None).unwrap().unwrap();
        assert!(!f);
        assert!(matches!(a, Raw::Lines { accel: None, .. }));
        let (b, f) = src.next(&stop, None).unwrap().unwrap();
        assert!(f, "a skipped line is flagged");
        assert!(matches!(b, Raw::Lines { gyro: Some(_), .. }));
        assert!(src.next(&stop, None).is_err()); // end of input
        assert_eq!(src.skipped, 2);
    }
}
