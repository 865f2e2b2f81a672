//! Reading a `log.bin` for calibration: the records become the same
//! [`Samples`] the CSV reader gives, with the three turns labelled by the
//! core's turn detection ([`magcal_core::methods::detect`]: the vertical
//! axis from the accelerometer, the revolution from the magnetometer's
//! sweep — no host time stamps are involved, so a capture whose records
//! arrived in bursts is labelled the same as one that arrived evenly).
//!
//! A log whose header recorded non-zero correction registers (the device
//! applied a correction while it was recorded, `log.bin` 1.1) has that
//! correction undone record by record ([`RawRecovery`]): the samples are
//! the raw sensor's field, so the calibration is the correction of the raw
//! sensor, the one the registers must hold.

use std::fs::File;
use std::io::Read;

use magcal_core::reduce::BlockReducer;
use std::path::Path;

use crate::adis16480::correction::RegisterCodes;
use crate::csv_input::Samples;
use crate::logfile::{Header, LAYOUT_ADIS16480, LogError, LogReader, RawRecovery, ReadStats};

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
    /// The correction registers the device held during the capture, as
    /// the header recorded them (`None`: a version 1.0 file or a
    /// text-line device).
    pub capture_registers: Option<RegisterCodes>,
    /// Whether those registers were non-zero and undone: the samples are
    /// the raw sensor's field, `m_raw = (I + S)⁻¹ (m_out − H)`.
    pub correction_undone: bool,
    /// Records skipped for a NaN or infinite magnetometer reading, and the
    /// record number (`seq`) of the first of them.
    pub non_finite: (u64, Option<u64>),
}

/// The `capture_correction` section of a calibration of an ADIS16480
/// `log.bin`: which correction the device applied while the log was
/// recorded, and whether it was undone.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct CaptureCorrectionDoc {
    /// Whether the log recorded the registers (`log.bin` 1.1 and later).
    pub recorded: bool,
    /// HARD_IRON_X, _Y, _Z during the capture (signed codes); absent when
    /// not recorded.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub hard_iron_codes: Option<[i16; 3]>,
    /// SOFT_IRON_S11 … S33 during the capture, row-major; absent when not
    /// recorded.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub soft_iron_codes: Option<[[i16; 3]; 3]>,
    /// Whether a non-zero correction was undone before calibrating (the
    /// calibration is then of the raw sensor).
    pub undone: bool,
    /// What the calibration corrects, in words.
    pub note: String,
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

    /// What the calibration corrects, for an ADIS16480 log: `None` for a
    /// text-line device.
    pub fn correction_note(&self) -> Option<String> {
        if self.header.layout != LAYOUT_ADIS16480 {
            return None;
        }
        Some(match (self.capture_registers, self.correction_undone) {
            (Some(_), true) => "the device applied its correction registers during the capture: undone, so this calibration corrects the raw sensor (write it as is: it replaces the registers, it does not add to them)".to_string(),
            (Some(_), false) => "the correction registers were zero during the capture: the log holds the raw sensor".to_string(),
            (None, _) => "this log (log.bin 1.0) does not record the device's correction registers: if they were not zero during the capture, this calibration corrects the corrected output, not the raw sensor (record again with this magcal)".to_string(),
        })
    }

    /// The `capture_correction` JSON section (ADIS16480 logs only).
    pub fn capture_correction_doc(&self) -> Option<CaptureCorrectionDoc> {
        let note = self.correction_note()?;
        Some(CaptureCorrectionDoc {
            recorded: self.capture_registers.is_some(),
            hard_iron_codes: self.capture_registers.map(|c| c.hard_iron),
            soft_iron_codes: self.capture_registers.map(|c| c.soft_iron),
            undone: self.correction_undone,
            note,
        })
    }

    /// The warning a calibration of these samples carries when records
    /// with a NaN or infinite magnetometer reading were skipped (naming the
    /// first), `None` otherwise.
    pub fn non_finite_warning(&self) -> Option<String> {
        let (n, first) = self.non_finite;
        (n > 0).then(|| {
            format!(
                "{n} record(s) hold a non-finite magnetometer reading and were skipped (the first is record {})",
                first.unwrap_or(0)
            )
        })
    }

    /// The warning a calibration of these samples carries when damaged
    /// records were skipped or the log ends inside a record, `None`
    /// otherwise.
    pub fn damage_warning(&self) -> Option<String> {
        let st = &self.stats;
        (st.corrupt > 0 || st.truncated_bytes > 0).then(|| {
            format!(
                "the log.bin is damaged: {} damaged record(s) skipped (CRC mismatch), {} trailing byte(s) of a cut record ignored",
                st.corrupt, st.truncated_bytes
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
        match (self.capture_registers, self.correction_undone) {
            (_, true) => out
                .push_str("; correction registers applied during the capture undone (raw sensor)"),
            (None, _) if self.header.layout == LAYOUT_ADIS16480 => {
                out.push_str(
                    "; correction registers during the capture not recorded (log.bin 1.0)",
                );
            }
            _ => {}
        }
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
    let recovery = RawRecovery::for_header(&header)?;
    // (A limit this large never merges: every record is kept.)
    let mut reducer = BlockReducer::new(max_blocks.min(1 << 40));
    let mut non_finite = 0u64;
    let mut first_non_finite = None;
    for rec in reader.by_ref() {
        let m = rec.mag(&header);
        if m.iter().any(|v| !v.is_finite()) {
            first_non_finite.get_or_insert(u64::from(rec.seq()));
            non_finite += 1;
            continue;
        }
        let m = recovery.as_ref().map_or(m, |r| r.raw(m));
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
            first_non_finite,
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
        stats: reader.stats(),
        block: r.block,
        records: r.samples,
        capture_registers: header.correction_registers()?,
        correction_undone: recovery.is_some(),
        header,
        non_finite: (non_finite, first_non_finite),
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
