//! Reading a `log.bin`: validating, streaming, counting damage.

use std::io::{self, Read};

use serde_json::Value;

use super::format::{
    HEADER_FIXED_LEN, Header, MAGIC, MAX_HEADER_LEN, MAX_RECORD_LEN, Record, STATUS_RESYNC,
    VERSION_MAJOR, crc32,
};

/// Why a file cannot be read at all (damage to individual records is
/// counted in [`ReadStats`] instead).
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum LogError {
    /// The file does not start with the magic bytes.
    #[error(
        "not a magcal log.bin: the file does not start with the magic bytes 89 4D 43 4C 0D 0A 1A 0A"
    )]
    NotALog,
    /// The file ends inside the header.
    #[error(
        "the file ends inside its header ({got} of {need} bytes): the capture was cut before it started"
    )]
    TruncatedHeader {
        /// Bytes present.
        got: usize,
        /// Bytes needed.
        need: usize,
    },
    /// The major version is not one this reader knows.
    #[error(
        "log.bin version {major}.{minor} is not supported: this magcal reads version {VERSION_MAJOR}.x"
    )]
    UnsupportedVersion {
        /// Major version found.
        major: u16,
        /// Minor version found.
        minor: u16,
    },
    /// A readable header but not one usable record after it.
    #[error(
        "the log.bin has no records after its header ({corrupt} damaged, {non_finite} with a non-finite magnetometer reading{}, {truncated_bytes} trailing bytes of a cut record): the capture stopped before the first sample — record again",
        first_non_finite.map(|k| format!(" (the first is record {k})")).unwrap_or_default()
    )]
    NoRecords {
        /// Damaged records skipped.
        corrupt: u64,
        /// Records skipped for a NaN or infinite magnetometer reading.
        non_finite: u64,
        /// The record number (`seq`, 0-based) of the first of them.
        first_non_finite: Option<u64>,
        /// Bytes of a record cut at the end.
        truncated_bytes: usize,
    },
    /// The header is damaged.
    #[error("the header is damaged: {0}")]
    BadHeader(String),
    /// The record layout is unknown.
    #[error(
        "unknown record layout {layout} (record length {record_len}): written by a newer magcal?"
    )]
    UnknownLayout {
        /// The layout found.
        layout: u16,
        /// Its record length.
        record_len: u16,
    },
    /// A read failed.
    #[error("read error: {0}")]
    Io(#[from] io::Error),
}

/// What the reader found, so far.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ReadStats {
    /// Valid records returned.
    pub records: u64,
    /// Records skipped because their CRC did not match.
    pub corrupt: u64,
    /// Bytes of an incomplete record at the end of the file (0: none).
    pub truncated_bytes: usize,
    /// Jumps in the record sequence numbers (records missing or corrupt).
    pub sequence_gaps: u64,
    /// Records flagged as following a resynchronisation of the link.
    pub resyncs: u64,
}

impl ReadStats {
    /// One line for humans, e.g. `"2160 records, 0 corrupt, complete"`.
    pub fn summary(&self) -> String {
        let tail = if self.truncated_bytes > 0 {
            format!(
                "truncated ({} bytes of a last record ignored)",
                self.truncated_bytes
            )
        } else {
            "not truncated".to_string()
        };
        format!(
            "{} records, {} corrupt skipped, {}",
            self.records, self.corrupt, tail
        )
    }
}

/// Reads exactly `buf.len()` bytes unless the input ends; returns the
/// bytes read.
fn read_full<R: Read>(r: &mut R, buf: &mut [u8]) -> io::Result<usize> {
    let mut got = 0;
    while got < buf.len() {
        match r.read(&mut buf[got..]) {
            Ok(0) => break,
            Ok(n) => got += n,
            Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
    }
    Ok(got)
}

fn le16(b: &[u8], o: usize) -> u16 {
    u16::from_le_bytes([b[o], b[o + 1]])
}
fn le32(b: &[u8], o: usize) -> u32 {
    u32::from_le_bytes([b[o], b[o + 1], b[o + 2], b[o + 3]])
}
fn le64(b: &[u8], o: usize) -> [u8; 8] {
    let mut a = [0u8; 8];
    a.copy_from_slice(&b[o..o + 8]);
    a
}

/// Parses and checks a complete header (`b` is exactly `header_len`
/// bytes).
fn parse_header(b: &[u8]) -> Result<Header, LogError> {
    let len = b.len();
    let crc_stored = le32(b, len - 4);
    if crc32(&b[..len - 4]) != crc_stored {
        return Err(LogError::BadHeader("its CRC-32 does not match".into()));
    }
    let meta_len = le32(b, 88) as usize;
    if HEADER_FIXED_LEN + meta_len + 4 != len {
        return Err(LogError::BadHeader(format!(
            "metadata length {meta_len} does not match the header length {len}"
        )));
    }
    let meta = &b[HEADER_FIXED_LEN..HEADER_FIXED_LEN + meta_len];
    let metadata = match serde_json::from_slice::<Value>(meta) {
        Ok(Value::Object(m)) => m,
        Ok(_) => {
            return Err(LogError::BadHeader(
                "the metadata is not a JSON object".into(),
            ));
        }
        Err(e) => {
            return Err(LogError::BadHeader(format!(
                "the metadata is not JSON: {e}"
            )));
        }
    };
    if let Some(v) = metadata.get(super::META_CORRECTION_REGISTERS) {
        super::parse_correction_registers(v).map_err(LogError::BadHeader)?;
    }
    let f = |o: usize| f64::from_le_bytes(le64(b, o));
    Ok(Header {
        version_minor: le16(b, 10),
        record_len: le16(b, 16),
        layout: le16(b, 18),
        prod_id: le16(b, 20),
        firm_rev: le16(b, 22),
        firm_dm: le16(b, 24),
        firm_y: le16(b, 26),
        serial_num: le16(b, 28),
        dec_rate: le16(b, 30),
        start_unix_ns: i64::from_le_bytes(le64(b, 32)),
        rate_hz: f(40),
        mag_counts_per_gauss: f(48),
        accel_counts_per_g: f(56),
        gyro_counts_per_dps: f(64),
        temp_scale: f(72),
        temp_offset: f(80),
        metadata,
    })
}

/// Bytes the reader asks its input for at once (rounded up to a whole
/// number of records): large reads, so that a `File` costs one system
/// call per ~64 KiB and a slice one `memcpy`, and a buffer small enough to
/// stay in the L2 cache while its records are checked and decoded.
pub const READ_CHUNK: usize = 64 * 1024;

/// Streams the records of a `log.bin` in constant memory.
///
/// The iterator yields valid records only; a record whose CRC fails is
/// skipped and counted, an incomplete last record ends the stream and is
/// reported in [`ReadStats::truncated_bytes`]. A read error ends the
/// stream and is kept in [`LogReader::error`]. No input makes it panic.
///
/// The input is read in large blocks ([`READ_CHUNK`] bytes, into one
/// buffer allocated by [`LogReader::new`]) and each record is checked and
/// decoded in place: no allocation per record, and no need to wrap a
/// `File` in a `BufReader`. A record is returned as soon as it has arrived
/// whole: a pipe is streamed without waiting for a full block.
///
/// # Examples
/// ```
/// use magcal_io::logfile::{LogReader, LogError};
/// assert!(matches!(LogReader::new(&b"t,mx,my,mz\n"[..]), Err(LogError::NotALog)));
/// ```
#[derive(Debug)]
pub struct LogReader<R> {
    input: R,
    header: Header,
    /// The block buffer (its length is its capacity, fixed at creation).
    buf: Vec<u8>,
    /// Start of the bytes not yet parsed in `buf`.
    pos: usize,
    /// End of the bytes read into `buf`.
    end: usize,
    /// `header.record_len`, as a `usize`.
    record_len: usize,
    stats: ReadStats,
    next_seq: Option<u32>,
    done: bool,
    error: Option<io::Error>,
}

impl<R: Read> LogReader<R> {
    /// Reads and checks the header.
    ///
    /// # Errors
    /// [`LogError`] when the file is not a log, is cut inside its header,
    /// has another major version, a damaged header or an unknown layout.
    pub fn new(mut input: R) -> Result<Self, LogError> {
        let mut fixed = [0u8; 16];
        let got = read_full(&mut input, &mut fixed)?;
        if got < MAGIC.len() || fixed[..8] != MAGIC {
            if got < MAGIC.len() && MAGIC.starts_with(&fixed[..got]) && got > 0 {
                return Err(LogError::TruncatedHeader { got, need: 16 });
            }
            return Err(LogError::NotALog);
        }
        if got < 16 {
            return Err(LogError::TruncatedHeader { got, need: 16 });
        }
        let (major, minor) = (le16(&fixed, 8), le16(&fixed, 10));
        if major != VERSION_MAJOR {
            return Err(LogError::UnsupportedVersion { major, minor });
        }
        let header_len = le32(&fixed, 12) as usize;
        if !(HEADER_FIXED_LEN + 4..=MAX_HEADER_LEN).contains(&header_len) {
            return Err(LogError::BadHeader(format!(
                "header length {header_len} is outside {}..={MAX_HEADER_LEN}",
                HEADER_FIXED_LEN + 4
            )));
        }
        let mut b = vec![0u8; header_len];
        b[..16].copy_from_slice(&fixed);
        let got = 16 + read_full(&mut input, &mut b[16..])?;
        if got < header_len {
            return Err(LogError::TruncatedHeader {
                got,
                need: header_len,
            });
        }
        let header = parse_header(&b)?;
        let rl = usize::from(header.record_len);
        match header.layout_len() {
            Some(min) if rl >= min && rl <= MAX_RECORD_LEN => {}
            _ => {
                return Err(LogError::UnknownLayout {
                    layout: header.layout,
                    record_len: header.record_len,
                });
            }
        }
        Ok(LogReader {
            input,
            buf: vec![0u8; READ_CHUNK.div_ceil(rl) * rl],
            pos: 0,
            end: 0,
            record_len: rl,
            header,
            stats: ReadStats::default(),
            next_seq: None,
            done: false,
            error: None,
        })
    }

    /// The header.
    pub fn header(&self) -> &Header {
        &self.header
    }

    /// What was found so far (complete once the iterator is exhausted).
    pub fn stats(&self) -> ReadStats {
        self.stats
    }

    /// The read error that ended the stream, if any.
    pub fn error(&self) -> Option<&io::Error> {
        self.error.as_ref()
    }

    /// Takes the read error that ended the stream, if any.
    pub fn take_error(&mut self) -> Option<io::Error> {
        self.error.take()
    }

    /// Makes sure `buf[pos..end]` holds at least one whole record, reading
    /// from the input as needed; `false` at the end of the stream (the
    /// input ended, with the partial record counted as truncation, or a
    /// read failed).
    #[inline]
    fn fill(&mut self) -> bool {
        let rl = self.record_len;
        if self.end - self.pos >= rl {
            return true;
        }
        if self.done {
            return false;
        }
        self.refill()
    }

    #[cold]
    fn refill(&mut self) -> bool {
        let rl = self.record_len;
        // Move the partial record (fewer than `rl` bytes) to the front.
        self.buf.copy_within(self.pos..self.end, 0);
        self.end -= self.pos;
        self.pos = 0;
        while self.end < rl {
            match self.input.read(&mut self.buf[self.end..]) {
                Ok(0) => {
                    self.stats.truncated_bytes = self.end;
                    self.done = true;
                    return false;
                }
                Ok(n) => self.end += n.min(self.buf.len() - self.end),
                Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
                Err(e) => {
                    self.error = Some(e);
                    self.done = true;
                    return false;
                }
            }
        }
        true
    }
}

/// Checks one record's CRC, decodes it and counts it: `None` (and one more
/// corrupt record) when the CRC does not match.
#[inline(always)]
fn check_and_decode(
    layout: u16,
    bytes: &[u8],
    stats: &mut ReadStats,
    next_seq: &mut Option<u32>,
) -> Option<Record> {
    let n = bytes.len();
    let (data, crc) = bytes.split_at(n - 4);
    if crc32(data) != le32(crc, 0) {
        stats.corrupt += 1;
        return None;
    }
    let Some(rec) = Record::decode(layout, bytes) else {
        stats.corrupt += 1;
        return None;
    };
    let seq = rec.seq();
    if let Some(expect) = *next_seq
        && seq != expect
    {
        stats.sequence_gaps += 1;
    }
    *next_seq = Some(seq.wrapping_add(1));
    if rec.status() & STATUS_RESYNC != 0 {
        stats.resyncs += 1;
    }
    stats.records += 1;
    Some(rec)
}

impl<R: Read> Iterator for LogReader<R> {
    type Item = Record;

    #[inline]
    fn next(&mut self) -> Option<Record> {
        while self.fill() {
            let start = self.pos;
            self.pos += self.record_len;
            let bytes = &self.buf[start..self.pos];
            if let Some(rec) = check_and_decode(
                self.header.layout,
                bytes,
                &mut self.stats,
                &mut self.next_seq,
            ) {
                return Some(rec);
            }
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::logfile::{AdisRecord, LogWriter, RECORD_LEN_ADIS16480};
    use proptest::prelude::*;

    fn sample_file(n: u32) -> Vec<u8> {
        let mut h = Header::adis16480();
        h.metadata.insert("note".into(), "test".into());
        let mut w = LogWriter::create(Vec::new(), &h).unwrap();
        for s in 0..n {
            let mut r = AdisRecord {
                seq: s,
                t_ns: u64::from(s) * 10_000_000,
                ..AdisRecord::default()
            };
            r.words.magn = [s as u16, 2, 3];
            w.append(&Record::Adis(r)).unwrap();
        }
        w.finish().unwrap()
    }

    #[test]
    fn corrupt_records_are_skipped_and_counted() {
        let mut b = sample_file(5);
        let hl = b.len() - 5 * RECORD_LEN_ADIS16480;
        b[hl + RECORD_LEN_ADIS16480 + 30] ^= 0x40; // damage record 1
        let mut r = LogReader::new(b.as_slice()).unwrap();
        let seqs: Vec<u32> = r.by_ref().map(|r| r.seq()).collect();
        assert_eq!(seqs, [0, 2, 3, 4]);
        let s = r.stats();
        assert_eq!((s.records, s.corrupt, s.sequence_gaps), (4, 1, 1));
        assert_eq!(s.truncated_bytes, 0);
    }

    #[test]
    fn truncation_is_reported() {
        let b = sample_file(3);
        let cut = &b[..b.len() - 10];
        let mut r = LogReader::new(cut).unwrap();
        assert_eq!(r.by_ref().count(), 2);
        assert_eq!(r.stats().truncated_bytes, RECORD_LEN_ADIS16480 - 10);
        assert!(r.stats().summary().contains("truncated"));
        let hl = b.len() - 3 * RECORD_LEN_ADIS16480;
        assert!(matches!(
            LogReader::new(&b[..hl - 1]),
            Err(LogError::TruncatedHeader { .. })
        ));
        assert!(matches!(
            LogReader::new(&b[..5]),
            Err(LogError::TruncatedHeader { .. })
        ));
        assert!(matches!(LogReader::new(&b[..0]), Err(LogError::NotALog)));
    }

    #[test]
    fn header_damage_and_versions() {
        let mut b = sample_file(1);
        b[40] ^= 1;
        assert!(matches!(
            LogReader::new(b.as_slice()),
            Err(LogError::BadHeader(_))
        ));
        let mut b = sample_file(1);
        b[8] = 2;
        assert!(matches!(
            LogReader::new(b.as_slice()),
            Err(LogError::UnsupportedVersion { major: 2, .. })
        ));
        let mut b = sample_file(1);
        b[12..16].copy_from_slice(&u32::MAX.to_le_bytes());
        assert!(matches!(
            LogReader::new(b.as_slice()),
            Err(LogError::BadHeader(_))
        ));
    }

    #[test]
    fn a_newer_minor_with_longer_records_still_reads() {
        // minor 7, records 60 bytes: 4 unknown bytes before the CRC
        let mut h = Header::adis16480();
        h.version_minor = 7;
        h.record_len = 60;
        let mut out = h.encode();
        let mut rec = Vec::new();
        Record::Adis(AdisRecord::default()).encode_into(&mut rec);
        let mut long = rec[..52].to_vec();
        long.extend([9, 9, 9, 9]);
        let crc = crc32(&long);
        long.extend(crc.to_le_bytes());
        out.extend(&long);
        let mut r = LogReader::new(out.as_slice()).unwrap();
        assert_eq!(r.next(), Some(Record::Adis(AdisRecord::default())));
        assert_eq!(r.header().version_minor, 7);
    }

    /// Streams in constant memory: a reader over an endless generator
    /// holds one block buffer whatever it reads.
    #[test]
    fn streams_without_growing() {
        struct Endless {
            header: Vec<u8>,
            pos: usize,
            rec: Vec<u8>,
        }
        impl Read for Endless {
            fn read(&mut self, buf: &mut [u8]) -> io::Result<usize> {
                let n = buf.len().min(4096);
                for b in buf.iter_mut().take(n) {
                    *b = if self.pos < self.header.len() {
                        self.header[self.pos]
                    } else {
                        let k = (self.pos - self.header.len()) % self.rec.len();
                        self.rec[k]
                    };
                    self.pos += 1;
                }
                Ok(n)
            }
        }
        let mut rec = Vec::new();
        Record::Adis(AdisRecord::default()).encode_into(&mut rec);
        let src = Endless {
            header: Header::adis16480().encode(),
            pos: 0,
            rec,
        };
        let mut r = LogReader::new(src).unwrap();
        let cap = r.buf.capacity();
        assert_eq!(r.by_ref().take(200_000).count(), 200_000);
        assert_eq!(r.buf.capacity(), cap);
        assert_eq!(r.stats().sequence_gaps, 199_999); // all seq 0
    }

    use crate::input::ShortReads;

    /// Records spanning several blocks come out whole, and the counts are
    /// those of a record-by-record read.
    #[test]
    fn records_across_block_boundaries() {
        let n = (3 * READ_CHUNK / RECORD_LEN_ADIS16480 + 7) as u32;
        let mut b = sample_file(n);
        let hl = b.len() - n as usize * RECORD_LEN_ADIS16480;
        // damage the record that straddles the first block boundary
        let k = READ_CHUNK.div_ceil(RECORD_LEN_ADIS16480);
        b[hl + k * RECORD_LEN_ADIS16480 - 1] ^= 1;
        b.truncate(b.len() - 3);
        let mut r = LogReader::new(b.as_slice()).unwrap();
        let seqs: Vec<u32> = r.by_ref().map(|r| r.seq()).collect();
        let expect: Vec<u32> = (0..n - 1).filter(|&s| s as usize != k - 1).collect();
        assert_eq!(seqs, expect);
        let s = r.stats();
        assert_eq!((s.corrupt, s.sequence_gaps), (1, 1));
        assert_eq!(s.truncated_bytes, RECORD_LEN_ADIS16480 - 3);
        assert!(r.error().is_none());
    }

    /// A read error keeps every record completed before it, ends the
    /// stream, and is not mistaken for truncation.
    #[test]
    fn read_error_ends_the_stream_after_the_complete_records() {
        let b = sample_file(10);
        let cut = b.len() - 3 * RECORD_LEN_ADIS16480 - 5;
        let src =
            ShortReads::new(&b[..cut], &[100, 0, 7]).failing_with(io::ErrorKind::ConnectionReset);
        let mut r = LogReader::new(src).unwrap();
        assert_eq!(r.by_ref().count(), 6);
        assert_eq!(r.next(), None);
        assert_eq!(r.stats().truncated_bytes, 0);
        let e = r.take_error().expect("the read error is kept");
        assert_eq!(e.kind(), io::ErrorKind::ConnectionReset);
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(256))]

        /// Any pattern of short and interrupted reads gives the records
        /// and counts of reading the same bytes from a slice.
        #[test]
        fn short_reads_read_like_a_slice(
            sizes in proptest::collection::vec(0usize..200, 1..8),
            cut in 0usize..1200,
            flip in 0usize..1200,
        ) {
            prop_assume!(sizes.iter().any(|&s| s > 0));
            let mut b = sample_file(15);
            let hl = b.len() - 15 * RECORD_LEN_ADIS16480;
            let flip = hl + flip % (b.len() - hl);
            b[flip] ^= 0x10;
            b.truncate(b.len() - cut.min(b.len() - hl));
            let mut whole = LogReader::new(b.as_slice()).unwrap();
            let want: Vec<Record> = whole.by_ref().collect();
            let src = ShortReads::new(&b, &sizes);
            let mut r = LogReader::new(src).unwrap();
            let got: Vec<Record> = r.by_ref().collect();
            prop_assert_eq!(got, want);
            prop_assert_eq!(r.stats(), whole.stats());
        }

        /// Random bytes never panic the reader.
        #[test]
        fn random_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..400)) {
            if let Ok(r) = LogReader::new(bytes.as_slice()) {
                let _ = r.count();
            }
            let mut with_magic = MAGIC.to_vec();
            with_magic.extend(&bytes);
            if let Ok(r) = LogReader::new(with_magic.as_slice()) {
                let _ = r.count();
            }
        }

        /// Any truncation and any flipped byte of a valid file: the
        /// reader never panics, never returns more records than were
        /// written, and returns every record it returns intact.
        #[test]
        fn truncations_and_flips(cut in 0usize..2000, flip in 0usize..2000, bit in 0u8..8) {
            let good = sample_file(12);
            let mut b = good.clone();
            let flip = flip % b.len();
            b[flip] ^= 1 << bit;
            b.truncate(cut.min(b.len()));
            if let Ok(mut r) = LogReader::new(b.as_slice()) {
                let recs: Vec<Record> = r.by_ref().collect();
                prop_assert!(recs.len() <= 12);
                for rec in &recs {
                    let Record::Adis(a) = rec else { panic!("layout") };
                    prop_assert_eq!(u32::from(a.words.magn[0]), a.seq);
                }
                let s = r.stats();
                prop_assert_eq!(s.records as usize, recs.len());
            }
        }
    }
}
