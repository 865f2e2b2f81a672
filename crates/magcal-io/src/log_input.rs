//! Reading a `log.bin` for calibration: the records become the same
//! [`Samples`] the CSV reader gives, with the three turns labelled by the
//! core's turn detection ([`magcal_core::methods::detect`]: the vertical
//! axis from the accelerometer, the revolution from the magnetometer's
//! sweep — no host time stamps are involved, so a capture whose records
//! arrived in bursts is labelled the same as one that arrived evenly).

use std::fs::File;
use std::io::Read;

use magcal_core::reduce::BlockReducer;
use std::path::Path;

use crate::csv_input::Samples;
use crate::logfile::{Header, LogError, LogReader, ReadStats};

/// A log read for calibration.
#[derive(Debug, Clone)]
pub struct LogSamples {
    /// The samples: magnetometer (header units: gauss for an ADIS16480),
    /// accelerometer, gyro (rad/s), host time (s), turn labels; `lines`
    /// holds each sample's record number + 1.
    pub samples: Samples,
    /// The header.
    pub header: Header,
    /// What the reader found.
    pub stats: ReadStats,
    /// Records averaged into each sample (1: every record is a sample; see
    /// [`read_reduced`]).
    pub block: usize,
    /// Valid records read.
    pub records: u64,
}

impl LogSamples {
    /// The warning a calibration of these samples carries when the log was
    /// condensed into block means ([`read_reduced`]), `None` otherwise.
    pub fn reduction_warning(&self) -> Option<String> {
        (self.block > 1).then(|| {
            format!(
                "the log's {} records were averaged in blocks of {} consecutive records \
                 ({} blocks) to bound memory; noise figures are per block (about {:.1}x \
                 smaller than per record)",
                self.records,
                self.block,
                self.samples.len(),
                (self.block as f64).sqrt()
            )
        })
    }

    /// `"ADIS16480 (PROD_ID 0x4060), …; 2160 records, 0 corrupt skipped,
    /// not truncated"`.
    pub fn summary(&self) -> String {
        let mut out = format!(
            "{}; {}",
            self.header.device_description(),
            self.stats.summary()
        );
        if self.block > 1 {
            out.push_str(&format!(
                "; averaged in blocks of {} consecutive records ({} blocks) to fit in memory",
                self.block,
                self.samples.len()
            ));
        }
        out
    }
}

/// Whether the file at `path` starts with the `log.bin` magic.
///
/// # Errors
/// The file cannot be opened or read.
pub fn is_log_file(path: &Path) -> std::io::Result<bool> {
    let mut f = File::open(path)?;
    let mut b = [0u8; 8];
    let mut got = 0;
    while got < 8 {
        match f.read(&mut b[got..])? {
            0 => break,
            n => got += n,
        }
    }
    Ok(crate::logfile::is_log(&b[..got]))
}

/// Reads a log's records into samples and labels its turns (every record
/// kept: [`read_reduced`] with no limit).
///
/// # Errors
/// [`LogError`] for a file that is not a readable log (damaged records are
/// skipped and counted, not errors).
pub fn read<R: Read>(input: R) -> Result<LogSamples, LogError> {
    read_reduced(input, usize::MAX)
}

/// Reads a log for calibration in bounded memory: the records stream
/// through a [`BlockReducer`] that keeps at most `max_blocks` means of
/// consecutive records (a log with no more records than that comes through
/// exactly), then the turns are labelled on what was kept.
///
/// # Errors
/// As [`read`].
pub fn read_reduced<R: Read>(input: R, max_blocks: usize) -> Result<LogSamples, LogError> {
    let mut reader = LogReader::new(input)?;
    let header = reader.header().clone();
    // (A limit this large never merges: every record is kept.)
    let mut reducer = BlockReducer::new(max_blocks.min(1 << 40));
    let mut non_finite = 0u64;
    for rec in reader.by_ref() {
        let m = rec.mag(&header);
        if m.iter().any(|v| !v.is_finite()) {
            non_finite += 1;
            continue;
        }
        reducer.push(
            u64::from(rec.seq()) + 1,
            rec.time_s(),
            m,
            rec.accel(&header),
            rec.gyro_rad_s(&header),
        );
    }
    if let Some(e) = reader.take_error() {
        return Err(LogError::Io(e));
    }
    let r = reducer.finish();
    if r.samples == 0 {
        let stats = reader.stats();
        return Err(LogError::NoRecords {
            corrupt: stats.corrupt,
            non_finite,
            truncated_bytes: stats.truncated_bytes,
        });
    }
    let mut s = Samples {
        mag: r.mag,
        accel: r.accel,
        gyro: r.gyro,
        time: Some(r.time),
        lines: r.first,
        kind: magcal_core::methods::channels::InputKind::LogBin,
        ..Samples::default()
    };
    if s.accel.is_some() || s.gyro.is_some() {
        // Data that cannot be calibrated are refused later, with the reason;
        // here they are just left unlabelled.
        s.turns = magcal_core::methods::detect::detect_turns(
            &s.mag,
            s.accel.as_deref(),
            s.gyro.as_deref(),
        )
        .ok()
        .filter(|d| !d.turns.is_empty())
        .map(|d| d.labels);
    }
    Ok(LogSamples {
        samples: s,
        header,
        stats: reader.stats(),
        block: r.block,
        records: r.samples,
    })
}

/// Reads the log at `path` for calibration in bounded memory
/// ([`read_reduced`]).
///
/// # Errors
/// As [`read`], plus the file cannot be opened.
pub fn read_path_reduced(path: &Path, max_blocks: usize) -> Result<LogSamples, LogError> {
    read_reduced(File::open(path)?, max_blocks)
}

/// Reads the log at `path`.
///
/// # Errors
/// As [`read`], plus the file cannot be opened.
pub fn read_path(path: &Path) -> Result<LogSamples, LogError> {
    read(File::open(path)?)
}

// The reader of calibration inputs of every format (content-detected,
// from a file or a pipe) is `crate::input`; these names stay for callers.
pub use crate::input::{CalibrationInput, read_for_calibration};

/// Why [`read_for_calibration`] could not read a file: magcal-io's one
/// error type.
pub type CalibrationInputError = crate::Error;
