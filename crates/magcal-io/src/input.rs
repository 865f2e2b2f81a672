//! Reading a calibration input of any format, detected from its content.
//!
//! [`read_for_calibration`] opens the file once (or reads standard input
//! for `-`), reads its first bytes into a buffer and detects the format
//! from them, then hands the buffered bytes followed by the rest of the
//! stream to the format's reader: nothing is read twice, so a pipe or a
//! FIFO (`magcal calibrate <(cat log.csv)`, `cat log.bin | magcal
//! calibrate -`) loses no byte.
//!
//! | first bytes | format |
//! | --- | --- |
//! | `89 4D 43 4C 0D 0A 1A 0A` | magcal `log.bin` ([`crate::logfile`]) |
//! | `A3 95 80` (an `FMT` message) | ArduPilot DataFlash ([`crate::ardupilot`]) |
//! | `55 4C 6F 67 01 12 35` (`ULog`) | PX4 ULog ([`crate::px4`]) |
//! | text | CSV ([`crate::csv_input`]) |
//!
//! Anything else — bytes that are neither one of the magics nor text — is
//! refused with [`Error::UnknownFormat`] instead of being parsed as CSV.

use std::fs::File;
use std::io::{self, Cursor, Read};
use std::path::Path;

use crate::Error;
use crate::csv_input::Samples;
use crate::flight::FlightLog;
use crate::log_input::LogSamples;

/// How many leading bytes are read to detect the format.
pub const SNIFF_LEN: usize = 512;

/// The magic of a PX4 ULog file (`"ULog"`, then `01 12 35`).
pub const ULOG_MAGIC: [u8; 7] = [0x55, 0x4C, 0x6F, 0x67, 0x01, 0x12, 0x35];

/// A format, as detected from the first bytes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Detected {
    /// magcal's `log.bin`.
    LogBin,
    /// ArduPilot DataFlash.
    DataFlash,
    /// PX4 ULog.
    ULog,
    /// Text: read as CSV.
    Csv,
    /// None of these.
    Unknown,
}

impl Detected {
    /// The format's name.
    pub fn name(self) -> &'static str {
        match self {
            Detected::LogBin => "log.bin",
            Detected::DataFlash => "ArduPilot DataFlash",
            Detected::ULog => "PX4 ULog",
            Detected::Csv => "CSV",
            Detected::Unknown => "unknown",
        }
    }
}

/// The format of a file whose first bytes are `head` (up to
/// [`SNIFF_LEN`] of them; fewer for a shorter file).
///
/// # Examples
/// ```
/// use magcal_io::input::{detect, Detected};
/// assert_eq!(detect(b"t,mx,my,mz\n0,1,2,3\n"), Detected::Csv);
/// assert_eq!(detect(&magcal_io::logfile::MAGIC), Detected::LogBin);
/// assert_eq!(detect(&[0xA3, 0x95, 0x80, 0x80, 89]), Detected::DataFlash);
/// assert_eq!(detect(b"ULog\x01\x12\x35\x01"), Detected::ULog);
/// assert_eq!(detect(&[0x7F, b'E', b'L', b'F', 0, 0]), Detected::Unknown);
/// ```
pub fn detect(head: &[u8]) -> Detected {
    if crate::logfile::is_log(head) {
        return Detected::LogBin;
    }
    if crate::dataflash::is_dataflash(head) {
        return Detected::DataFlash;
    }
    if head.starts_with(&ULOG_MAGIC) {
        return Detected::ULog;
    }
    if looks_like_text(head) {
        Detected::Csv
    } else {
        Detected::Unknown
    }
}

/// No NUL byte, and valid UTF-8 except possibly a character cut at the
/// end — or text in another 8-bit encoding (Latin-1, say): at least 95 %
/// printable ASCII, so that the CSV reader names the line that is not
/// UTF-8 instead of calling the file an unknown binary format.
fn looks_like_text(head: &[u8]) -> bool {
    if head.contains(&0) {
        return false;
    }
    match std::str::from_utf8(head) {
        Ok(_) => true,
        Err(e) if e.error_len().is_none() => true,
        Err(_) => {
            let ascii = head
                .iter()
                .filter(|b| b.is_ascii_graphic() || b.is_ascii_whitespace())
                .count();
            ascii * 20 >= head.len() * 19
        }
    }
}

/// Options of [`read_for_calibration_with`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ReadOptions {
    /// A flight log's compass instance (`--compass N`); `None` for the
    /// default choice.
    pub compass: Option<usize>,
    /// The block reducer's limit for a `log.bin`.
    pub max_blocks: usize,
}

impl Default for ReadOptions {
    fn default() -> Self {
        ReadOptions {
            compass: None,
            max_blocks: magcal_core::reduce::DEFAULT_MAX_BLOCKS,
        }
    }
}

/// A calibration input as `magcal calibrate` (and Python's
/// `calibrate_files`) reads it.
#[derive(Debug, Clone)]
pub enum CalibrationInput {
    /// A `log.bin`, streamed through the block reducer.
    Log(Box<LogSamples>),
    /// A CSV, streamed (condensed into block means beyond
    /// [`ReadOptions::max_blocks`] rows, [`crate::csv_stream`]).
    Csv(Samples),
    /// An ArduPilot or PX4 flight log, the onboard correction undone.
    Flight(Box<FlightLog>),
}

impl CalibrationInput {
    /// The samples to calibrate.
    pub fn samples(&self) -> &Samples {
        match self {
            CalibrationInput::Log(l) => &l.samples,
            CalibrationInput::Csv(s) => s,
            CalibrationInput::Flight(f) => &f.samples,
        }
    }

    /// Warnings the calibration of these samples carries (a `log.bin`
    /// condensed into blocks, a flight log's notes).
    pub fn warnings(&self) -> Vec<String> {
        match self {
            CalibrationInput::Log(l) => l
                .reduction_warning()
                .into_iter()
                .chain(l.non_finite_warning())
                .chain(l.damage_warning())
                .collect(),
            CalibrationInput::Csv(s) => s
                .condensed
                .map(|c| c.warning(s.len()))
                .into_iter()
                .collect(),
            CalibrationInput::Flight(f) => f.warnings.clone(),
        }
    }
}

/// Reads `path` for calibration with the default options
/// ([`read_for_calibration_with`]).
///
/// # Errors
/// [`Error`].
pub fn read_for_calibration(path: &Path) -> Result<CalibrationInput, Error> {
    read_for_calibration_with(path, &ReadOptions::default())
}

/// Reads `path` (`-`: standard input) for calibration, the format detected
/// from its content (module documentation).
///
/// # Errors
/// [`Error::Open`] when it cannot be opened or read, [`Error::UnknownFormat`],
/// or the format's own error.
pub fn read_for_calibration_with(
    path: &Path,
    opts: &ReadOptions,
) -> Result<CalibrationInput, Error> {
    let open_err = |source: io::Error| Error::Open {
        path: path.to_path_buf(),
        source,
    };
    if path.as_os_str() == "-" {
        read_stream(io::stdin().lock(), opts).map_err(|e| e.with_path(path))
    } else {
        let f = File::open(path).map_err(open_err)?;
        read_stream(io::BufReader::with_capacity(1 << 16, f), opts).map_err(|e| e.with_path(path))
    }
}

/// Reads the first [`SNIFF_LEN`] bytes of `r` (fewer at its end).
fn sniff<R: Read>(r: &mut R) -> io::Result<Vec<u8>> {
    let mut head = vec![0u8; SNIFF_LEN];
    let mut got = 0;
    while got < head.len() {
        match r.read(&mut head[got..]) {
            Ok(0) => break,
            Ok(n) => got += n,
            Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
    }
    head.truncate(got);
    Ok(head)
}

/// Reads a calibration input from a stream, the format detected from its
/// first bytes (which are then read again from a buffer, not the stream).
///
/// # Errors
/// As [`read_for_calibration_with`]; an [`Error::Open`] carries the path
/// `-`.
pub fn read_stream<R: Read>(mut r: R, opts: &ReadOptions) -> Result<CalibrationInput, Error> {
    let head = sniff(&mut r).map_err(|source| Error::Open {
        path: "-".into(),
        source,
    })?;
    let kind = detect(&head);
    let whole = Cursor::new(head).chain(r);
    Ok(match kind {
        Detected::LogBin => CalibrationInput::Log(Box::new(crate::log_input::read_reduced(
            whole,
            opts.max_blocks,
        )?)),
        Detected::Csv => {
            CalibrationInput::Csv(crate::csv_stream::read_reduced(whole, opts.max_blocks)?)
        }
        Detected::DataFlash => {
            // Streamed: the log's bytes are not held (crate::dataflash_stream).
            let o = crate::ardupilot::ReadOptions {
                compass: opts.compass,
            };
            let log = crate::ardupilot::read_from(whole, &o).map_err(|source| Error::Open {
                path: "-".into(),
                source,
            })??;
            CalibrationInput::Flight(Box::new(log))
        }
        Detected::ULog => {
            // Streamed: only the topics the reader uses are kept
            // (crate::ulog::parse_from).
            let o = crate::px4::ReadOptions {
                compass: opts.compass,
            };
            let log = crate::px4::read_from(whole, &o).map_err(|source| Error::Open {
                path: "-".into(),
                source,
            })??;
            CalibrationInput::Flight(Box::new(log))
        }
        Detected::Unknown => {
            let mut h = whole.into_inner().0.into_inner();
            h.truncate(8);
            return Err(Error::UnknownFormat {
                head: h
                    .iter()
                    .map(|b| format!("{b:02X}"))
                    .collect::<Vec<_>>()
                    .join(" "),
            });
        }
    })
}

/// A reader of a byte slice that hands its bytes out in the given read
/// sizes, cycled — as a pipe delivers data — so that a test or a fuzz
/// target can check a streamed reader against the whole read: a size of 0
/// is an [`io::ErrorKind::Interrupted`] read (to be retried), and at the
/// end the reader fails with `fail` instead of reporting the end, when
/// set.
///
/// # Examples
/// ```
/// use std::io::Read;
/// let mut r = magcal_io::input::ShortReads::new(b"abcdef", &[1, 0, 2]);
/// let mut buf = [0u8; 8];
/// assert_eq!(r.read(&mut buf).unwrap(), 1);
/// assert!(r.read(&mut buf).is_err());
/// assert_eq!(r.read(&mut buf).unwrap(), 2);
/// let mut rest = Vec::new();
/// r.read_to_end(&mut rest).unwrap();
/// assert_eq!(rest, b"def");
/// ```
#[derive(Debug, Clone)]
pub struct ShortReads<'a> {
    bytes: &'a [u8],
    sizes: Vec<usize>,
    k: usize,
    fail: Option<io::ErrorKind>,
}

impl<'a> ShortReads<'a> {
    /// Reads of `bytes` of the sizes `sizes` in turn (an empty list: one
    /// byte at a time).
    pub fn new(bytes: &'a [u8], sizes: &[usize]) -> Self {
        ShortReads {
            bytes,
            sizes: if sizes.is_empty() {
                vec![1]
            } else {
                sizes.to_vec()
            },
            k: 0,
            fail: None,
        }
    }

    /// The same, failing with `kind` at the end.
    pub fn failing_with(mut self, kind: io::ErrorKind) -> Self {
        self.fail = Some(kind);
        self
    }
}

impl Read for ShortReads<'_> {
    fn read(&mut self, buf: &mut [u8]) -> io::Result<usize> {
        if self.bytes.is_empty() {
            return match self.fail {
                Some(kind) => Err(kind.into()),
                None => Ok(0),
            };
        }
        let size = self.sizes[self.k % self.sizes.len()];
        self.k += 1;
        if size == 0 {
            return Err(io::ErrorKind::Interrupted.into());
        }
        let n = size.min(buf.len()).min(self.bytes.len());
        buf[..n].copy_from_slice(&self.bytes[..n]);
        self.bytes = &self.bytes[n..];
        Ok(n)
    }
}
