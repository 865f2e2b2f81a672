//! ArduPilot DataFlash logs (`.bin`): the self-describing message stream.
//!
//! A DataFlash log is a sequence of messages, each `A3 95 TYPE` followed by
//! its fields, little-endian. Message type 128 is `FMT`, which defines every
//! other type: its name, length, the format characters of its fields and
//! their column names. Logs of ArduPilot 3.9 and later also carry `UNIT`,
//! `MULT` and `FMTU` (the unit and multiplier of every column).
//!
//! [`Parser`] walks the messages of a log held in memory, in order, and
//! decodes fields on demand with the scalings of the format characters
//! (`c`/`C`/`e`/`E` × 0.01, `L` × 1e-7 degrees), exactly as pymavlink's
//! `DFReader` does (the reference reader, compared field by field in
//! `tests/python`). Bytes that do not start a message of a known type are
//! skipped one at a time and counted (as `DFReader` does); a truncated last
//! message is counted, not an error. A malformed `FMT` (a format character
//! that does not exist, a length that does not match its fields) is an
//! error, [`DataFlashError::BadFormat`].
//!
//! The extraction of the magnetometer, IMU, GPS and parameters, and the
//! undoing of the onboard correction, are in [`crate::ardupilot`].

use std::collections::HashMap;
use std::sync::Arc;

/// First header byte of every message.
pub const HEAD1: u8 = 0xA3;
/// Second header byte of every message.
pub const HEAD2: u8 = 0x95;
/// Message type of `FMT`.
pub const FMT_TYPE: u8 = 128;
/// Length of an `FMT` message, header included.
pub const FMT_LEN: usize = 89;

/// Whether `bytes` (the first bytes of a file) start like a DataFlash log:
/// the header of an `FMT` message.
///
/// # Examples
/// ```
/// assert!(magcal_io::dataflash::is_dataflash(&[0xA3, 0x95, 0x80, 0x80, 89]));
/// assert!(!magcal_io::dataflash::is_dataflash(b"t,mx,my,mz\n"));
/// ```
pub fn is_dataflash(bytes: &[u8]) -> bool {
    bytes.len() >= 3 && bytes[0] == HEAD1 && bytes[1] == HEAD2 && bytes[2] == FMT_TYPE
}

/// Why a DataFlash log cannot be read.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum DataFlashError {
    /// The file does not start with an `FMT` message.
    #[error(
        "not an ArduPilot DataFlash log: it does not start with an FMT message (bytes A3 95 80)"
    )]
    NotDataFlash,
    /// An `FMT` message that cannot describe a message.
    #[error("byte {offset}: FMT of message type {type_id} ('{name}') is malformed: {reason}")]
    BadFormat {
        /// Byte offset of the `FMT` message.
        offset: usize,
        /// The type it defines.
        type_id: u8,
        /// The name it gives.
        name: String,
        /// What is wrong.
        reason: String,
    },
    /// A message the reader needs lacks a column.
    #[error(
        "message {message} has no column {column}: this log's {message} is not one magcal knows"
    )]
    MissingColumn {
        /// Message name.
        message: String,
        /// Column name.
        column: String,
    },
}

/// The byte size of one field of format character `c`, or `None` for a
/// character that is not a DataFlash format character.
pub fn field_size(c: u8) -> Option<usize> {
    Some(match c {
        b'b' | b'B' | b'M' => 1,
        b'h' | b'H' | b'c' | b'C' => 2,
        b'i' | b'I' | b'f' | b'e' | b'E' | b'L' | b'n' => 4,
        b'd' | b'q' | b'Q' => 8,
        b'N' => 16,
        b'Z' | b'a' => 64,
        _ => return None,
    })
}

/// A decoded field.
#[derive(Debug, Clone, PartialEq)]
pub enum Value {
    /// A number (integers exactly; the scaled characters already scaled).
    Num(f64),
    /// A text field (`n`, `N`, `Z`), NUL padding removed.
    Text(String),
    /// An `a` field: 32 signed 16-bit values.
    Array(Vec<i16>),
}

impl Value {
    /// The number, if it is one.
    pub fn as_f64(&self) -> Option<f64> {
        match self {
            Value::Num(v) => Some(*v),
            _ => None,
        }
    }
}

/// One message type, as an `FMT` defines it.
#[derive(Debug, Clone, PartialEq)]
pub struct Format {
    /// The message type byte.
    pub type_id: u8,
    /// Total length, header included.
    pub length: usize,
    /// Name (`MAG`, `IMU`, …).
    pub name: String,
    /// Format characters, one per column.
    pub format: Vec<u8>,
    /// Column names.
    pub columns: Vec<String>,
    /// Byte offset of each column within the body (after the 3 header bytes).
    offsets: Vec<usize>,
}

impl Format {
    pub(crate) fn new(
        offset: usize,
        type_id: u8,
        length: usize,
        name: &str,
        format: &str,
        columns: &str,
    ) -> Result<Self, DataFlashError> {
        let bad = |reason: String| DataFlashError::BadFormat {
            offset,
            type_id,
            name: name.to_string(),
            reason,
        };
        let format = format.as_bytes().to_vec();
        let columns: Vec<String> = if columns.is_empty() {
            Vec::new()
        } else {
            columns.split(',').map(str::to_string).collect()
        };
        if columns.len() != format.len() {
            return Err(bad(format!(
                "{} format characters but {} column names",
                format.len(),
                columns.len()
            )));
        }
        let mut offsets = Vec::with_capacity(format.len());
        let mut at = 0;
        for &c in &format {
            let size = field_size(c)
                .ok_or_else(|| bad(format!("'{}' is not a format character", c as char)))?;
            offsets.push(at);
            at += size;
        }
        if at + 3 != length {
            return Err(bad(format!(
                "the fields take {} bytes but the message length is {length} (3 header bytes included)",
                at + 3
            )));
        }
        Ok(Format {
            type_id,
            length,
            name: name.to_string(),
            format,
            columns,
            offsets,
        })
    }

    /// The index of column `name`.
    pub fn column(&self, name: &str) -> Option<usize> {
        self.columns.iter().position(|c| c == name)
    }

    /// The index of column `name`, or [`DataFlashError::MissingColumn`].
    ///
    /// # Errors
    /// The column does not exist.
    pub fn require(&self, name: &str) -> Result<usize, DataFlashError> {
        self.column(name)
            .ok_or_else(|| DataFlashError::MissingColumn {
                message: self.name.clone(),
                column: name.to_string(),
            })
    }
}

/// One message: its format and its body (the bytes after the header).
#[derive(Debug, Clone)]
pub struct Message<'a> {
    /// Its format.
    pub format: Arc<Format>,
    /// The body.
    pub body: &'a [u8],
    /// Byte offset of the message in the log.
    pub offset: usize,
}

fn text(b: &[u8]) -> String {
    let end = b.iter().position(|&c| c == 0).unwrap_or(b.len());
    String::from_utf8_lossy(&b[..end]).into_owned()
}

impl Message<'_> {
    /// The message name.
    pub fn name(&self) -> &str {
        &self.format.name
    }

    /// Field `i`, decoded (with the format character's scaling).
    pub fn value(&self, i: usize) -> Option<Value> {
        let c = *self.format.format.get(i)?;
        let at = self.format.offsets[i];
        let b = self.body.get(at..at + field_size(c)?)?;
        let le2 = || [b[0], b[1]];
        let le4 = || [b[0], b[1], b[2], b[3]];
        let le8 = || [b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7]];
        Some(match c {
            b'b' => Value::Num(f64::from(b[0] as i8)),
            b'B' | b'M' => Value::Num(f64::from(b[0])),
            b'h' => Value::Num(f64::from(i16::from_le_bytes(le2()))),
            b'H' => Value::Num(f64::from(u16::from_le_bytes(le2()))),
            b'c' => Value::Num(f64::from(i16::from_le_bytes(le2())) * 0.01),
            b'C' => Value::Num(f64::from(u16::from_le_bytes(le2())) * 0.01),
            b'i' => Value::Num(f64::from(i32::from_le_bytes(le4()))),
            b'I' => Value::Num(f64::from(u32::from_le_bytes(le4()))),
            b'e' => Value::Num(f64::from(i32::from_le_bytes(le4())) * 0.01),
            b'E' => Value::Num(f64::from(u32::from_le_bytes(le4())) * 0.01),
            b'L' => Value::Num(f64::from(i32::from_le_bytes(le4())) * 1e-7),
            b'f' => Value::Num(f64::from(f32::from_le_bytes(le4()))),
            b'd' => Value::Num(f64::from_le_bytes(le8())),
            b'q' => Value::Num(i64::from_le_bytes(le8()) as f64),
            b'Q' => Value::Num(u64::from_le_bytes(le8()) as f64),
            b'n' | b'N' | b'Z' => Value::Text(text(b)),
            b'a' => Value::Array(
                b.chunks_exact(2)
                    .map(|p| i16::from_le_bytes([p[0], p[1]]))
                    .collect(),
            ),
            _ => return None,
        })
    }

    /// Field `i` as a number.
    pub fn num(&self, i: usize) -> Option<f64> {
        self.value(i)?.as_f64()
    }

    /// Field `i` as a raw `u64` (for `Q` time stamps, exactly).
    pub fn u64(&self, i: usize) -> Option<u64> {
        let c = *self.format.format.get(i)?;
        let at = self.format.offsets[i];
        let b = self.body.get(at..at + field_size(c)?)?;
        Some(match c {
            b'Q' | b'q' => u64::from_le_bytes(b.try_into().ok()?),
            b'I' | b'i' => u64::from(u32::from_le_bytes(b.try_into().ok()?)),
            _ => return None,
        })
    }

    /// Field `i` as text.
    pub fn text(&self, i: usize) -> Option<String> {
        match self.value(i)? {
            Value::Text(s) => Some(s),
            _ => None,
        }
    }

    /// Field named `name`, decoded.
    pub fn get(&self, name: &str) -> Option<Value> {
        self.value(self.format.column(name)?)
    }
}

/// What the parser skipped.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ParseStats {
    /// Messages decoded (`FMT` included).
    pub messages: u64,
    /// Bytes skipped because they did not start a message of a known type.
    pub skipped_bytes: u64,
    /// Whether the log ends inside a message.
    pub truncated: bool,
}

/// The message table of a log being parsed — the built-in `FMT`, then
/// every type an `FMT` defines — and the counts: what the in-memory
/// [`Parser`] and the
/// [`StreamParser`](crate::dataflash_stream::StreamParser) share, so that
/// both read a message the same way (only where the bytes come from
/// differs).
#[derive(Debug)]
pub(crate) struct Decoder {
    formats: Vec<Option<Arc<Format>>>,
    by_name: HashMap<String, Arc<Format>>,
    pub(crate) stats: ParseStats,
    pub(crate) failed: bool,
}

impl Decoder {
    pub(crate) fn new() -> Self {
        let mut formats = vec![None; 256];
        // FMT describes itself; a log repeats that, but its own FMT need
        // not come first.
        formats[usize::from(FMT_TYPE)] = Some(Arc::new(
            Format::new(
                0,
                FMT_TYPE,
                FMT_LEN,
                "FMT",
                "BBnNZ",
                "Type,Length,Name,Format,Columns",
            )
            .expect("the built-in FMT is valid"),
        ));
        Decoder {
            formats,
            by_name: HashMap::new(),
            stats: ParseStats::default(),
            failed: false,
        }
    }

    /// The format of the message whose first three bytes are `head`;
    /// `None` (the byte is skipped and counted) when they do not start a
    /// message of a known type.
    pub(crate) fn lookup(&mut self, head: &[u8]) -> Option<Arc<Format>> {
        let fmt = if head[0] == HEAD1 && head[1] == HEAD2 {
            self.formats[usize::from(head[2])].clone()
        } else {
            None
        };
        if fmt.is_none() {
            self.stats.skipped_bytes += 1;
        }
        fmt
    }

    /// Takes a whole message of format `fmt` at byte `offset` (`body`: the
    /// bytes after its header); an `FMT` defines its type.
    ///
    /// # Errors
    /// A malformed `FMT`; the parse stops after it.
    pub(crate) fn accept(
        &mut self,
        fmt: &Format,
        offset: usize,
        body: &[u8],
    ) -> Result<(), DataFlashError> {
        self.stats.messages += 1;
        if fmt.type_id != FMT_TYPE {
            return Ok(());
        }
        let t = body[0];
        let len = usize::from(body[1]);
        let name = text(&body[2..6]);
        let format = text(&body[6..22]);
        let columns = text(&body[22..86]);
        match Format::new(offset, t, len, &name, &format, &columns) {
            Ok(f) => {
                let f = Arc::new(f);
                if t != FMT_TYPE {
                    self.formats[usize::from(t)] = Some(f.clone());
                }
                self.by_name.insert(name, f);
                Ok(())
            }
            Err(e) => {
                self.failed = true;
                Err(e)
            }
        }
    }

    /// The format of message `name`, if an `FMT` defined it so far.
    pub(crate) fn format(&self, name: &str) -> Option<&Arc<Format>> {
        self.by_name.get(name)
    }
}

/// Walks the messages of a DataFlash log held in memory.
#[derive(Debug)]
pub struct Parser<'a> {
    data: &'a [u8],
    pos: usize,
    decoder: Decoder,
}

impl<'a> Parser<'a> {
    /// A parser of `data`.
    ///
    /// # Errors
    /// [`DataFlashError::NotDataFlash`] when `data` does not start with an
    /// `FMT` message.
    pub fn new(data: &'a [u8]) -> Result<Self, DataFlashError> {
        if !is_dataflash(data) {
            return Err(DataFlashError::NotDataFlash);
        }
        Ok(Parser {
            data,
            pos: 0,
            decoder: Decoder::new(),
        })
    }

    /// What was skipped so far.
    pub fn stats(&self) -> ParseStats {
        self.decoder.stats
    }

    /// The format of message `name`, if an `FMT` defined it so far.
    pub fn format(&self, name: &str) -> Option<&Arc<Format>> {
        self.decoder.format(name)
    }

    /// The next message, `None` at the end.
    ///
    /// # Errors
    /// A malformed `FMT` ([`DataFlashError::BadFormat`]); the parser stops
    /// after it.
    #[allow(clippy::should_implement_trait)]
    pub fn next(&mut self) -> Option<Result<Message<'a>, DataFlashError>> {
        if self.decoder.failed {
            return None;
        }
        let d: &'a [u8] = self.data;
        loop {
            if self.pos + 3 > d.len() {
                if self.pos < d.len() {
                    self.decoder.stats.truncated = true;
                    self.pos = d.len();
                }
                return None;
            }
            let p = self.pos;
            let Some(fmt) = self.decoder.lookup(&d[p..p + 3]) else {
                self.pos += 1;
                continue;
            };
            if p + fmt.length > d.len() {
                self.decoder.stats.truncated = true;
                self.pos = d.len();
                return None;
            }
            let body = &d[p + 3..p + fmt.length];
            self.pos += fmt.length;
            if let Err(e) = self.decoder.accept(&fmt, p, body) {
                return Some(Err(e));
            }
            return Some(Ok(Message {
                format: fmt,
                body,
                offset: p,
            }));
        }
    }
}
