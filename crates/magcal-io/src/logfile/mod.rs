//! `log.bin`: magcal's crash-safe capture container (version 1.1).
//!
//! The byte layout, the versioning rules and a hex test vector are in
//! `docs/log-format.md`; this module is its implementation.
//!
//! - A header: magic `89 4D 43 4C 0D 0A 1A 0A`, version, record length and
//!   layout, device identity, scales, rate, start time, free JSON metadata,
//!   and a CRC-32.
//! - Fixed-size records, each with a sequence number, a host time stamp,
//!   status bits, the raw register words (or values) and its own CRC-32
//!   (CRC-32/ISO-HDLC, the zlib/PNG CRC).
//!
//! [`LogWriter`] appends records and flushes (and syncs to disk) at least
//! every [`FLUSH_INTERVAL`] and on [`LogWriter::finish`], so a capture cut
//! at any moment leaves a valid file whose only possible defect is a
//! partial last record. [`LogReader`] validates the header, streams the
//! records in constant memory, skips and counts corrupt ones, reports a
//! truncated tail, and never panics on any input.

mod correction_meta;
mod format;
mod reader;
mod writer;

pub use correction_meta::{
    META_CORRECTION_REGISTERS, MIN_GAIN_DETERMINANT, RawRecovery, correction_registers_json,
    parse_correction_registers,
};
pub use format::{
    AdisRecord, CRC32, HEADER_FIXED_LEN, Header, LAYOUT_ADIS16480, LAYOUT_LINES, LinesRecord,
    MAGIC, MAX_HEADER_LEN, MAX_RECORD_LEN, RECORD_LEN_ADIS16480, RECORD_LEN_LINES, Record,
    STATUS_RESYNC, VERSION_MAJOR, VERSION_MINOR, crc32, is_log,
};
pub use reader::{LogError, LogReader, READ_CHUNK, ReadStats};
pub use writer::{CappedWriter, Durable, FLUSH_INTERVAL, LogWriter, WriteError};
