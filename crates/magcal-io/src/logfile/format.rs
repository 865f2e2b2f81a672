//! Byte layout of `log.bin` version 1.1 (all integers little-endian; 1.1
//! adds the metadata key `correction_registers` to 1.0).

use serde_json::{Map, Value};

use crate::adis16480::{self, SampleWords};

/// The file's first eight bytes: `\x89 M C L \r \n \x1a \n` (a high-bit
/// byte, a line ending in both conventions and a DOS end-of-file, so that
/// a text-mode transfer that damages the file is detected at once).
pub const MAGIC: [u8; 8] = [0x89, b'M', b'C', b'L', b'\r', b'\n', 0x1A, b'\n'];

/// Major version: readers refuse any other.
pub const VERSION_MAJOR: u16 = 1;
/// Minor version written: readers accept any minor of their major. 1.1
/// adds the metadata key [`META_CORRECTION_REGISTERS`](super::META_CORRECTION_REGISTERS)
/// (the device's correction registers during the capture).
pub const VERSION_MINOR: u16 = 1;

/// Bytes of the header before the metadata.
pub const HEADER_FIXED_LEN: usize = 92;
/// Largest header a reader accepts (metadata included).
pub const MAX_HEADER_LEN: usize = 1 << 20;
/// Largest record a reader accepts.
pub const MAX_RECORD_LEN: usize = 4096;

/// Layout 1: ADIS16480 register words.
pub const LAYOUT_ADIS16480: u16 = 1;
/// Layout 2: values from a text-line device.
pub const LAYOUT_LINES: u16 = 2;

/// Record length of layout 1.
pub const RECORD_LEN_ADIS16480: usize = 56;
/// Record length of layout 2.
pub const RECORD_LEN_LINES: usize = 92;

/// Status bit 0: the link was resynchronised (or input was lost) before
/// this record: samples may be missing just before it.
pub const STATUS_RESYNC: u16 = 1 << 0;
/// Layout 2 status bit 8: the accelerometer values are present.
pub const STATUS_HAS_ACCEL: u16 = 1 << 8;
/// Layout 2 status bit 9: the gyro values are present.
pub const STATUS_HAS_GYRO: u16 = 1 << 9;

/// The CRC of every header and record: CRC-32/ISO-HDLC (polynomial
/// 0x04C11DB7 reflected, init and xor-out 0xFFFFFFFF; the CRC of zlib,
/// PNG and Ethernet; check value 0xCBF43926 for `"123456789"`).
///
/// This is the reference definition (the `crc` crate's byte-wise table);
/// the reader and the writer use [`crc32`], which computes the same value
/// an order of magnitude faster.
pub const CRC32: crc::Crc<u32> = crc::Crc::<u32>::new(&crc::CRC_32_ISO_HDLC);

/// CRC-32/ISO-HDLC of `bytes`: the same value as [`CRC32`]`.checksum(bytes)`
/// (and Python's `zlib.crc32`), computed by `crc32fast` (PCLMULQDQ or
/// slice-by-16, chosen at run time: several GB/s on records of 52 bytes).
///
/// # Examples
/// ```
/// use magcal_io::logfile::{CRC32, crc32};
/// assert_eq!(crc32(b"123456789"), 0xCBF4_3926);
/// assert_eq!(crc32(b"log.bin"), CRC32.checksum(b"log.bin"));
/// ```
#[inline]
pub fn crc32(bytes: &[u8]) -> u32 {
    crc32fast::hash(bytes)
}

/// Whether `prefix` (the first bytes of a file) starts like a `log.bin`.
///
/// # Examples
/// ```
/// assert!(magcal_io::logfile::is_log(&magcal_io::logfile::MAGIC));
/// assert!(!magcal_io::logfile::is_log(b"t,mx,my,mz\n"));
/// ```
pub fn is_log(prefix: &[u8]) -> bool {
    prefix.starts_with(&MAGIC)
}

/// The header.
#[derive(Debug, Clone, PartialEq)]
pub struct Header {
    /// Minor version (the major is always [`VERSION_MAJOR`]).
    pub version_minor: u16,
    /// Bytes per record.
    pub record_len: u16,
    /// [`LAYOUT_ADIS16480`] or [`LAYOUT_LINES`].
    pub layout: u16,
    /// PROD_ID (0 for a text-line device).
    pub prod_id: u16,
    /// FIRM_REV.
    pub firm_rev: u16,
    /// FIRM_DM.
    pub firm_dm: u16,
    /// FIRM_Y.
    pub firm_y: u16,
    /// SERIAL_NUM.
    pub serial_num: u16,
    /// DEC_RATE during the capture.
    pub dec_rate: u16,
    /// Host wall-clock time at the start, nanoseconds since the UNIX epoch.
    pub start_unix_ns: i64,
    /// Requested recording rate, Hz; 0 for "every new sample".
    pub rate_hz: f64,
    /// Magnetometer counts per gauss (layout 1: 10000); for layout 2 the
    /// printed values are divided by it (1).
    pub mag_counts_per_gauss: f64,
    /// Counts of the 32-bit accelerometer value per g (layout 1:
    /// 81 920 000); layout 2: 1.
    pub accel_counts_per_g: f64,
    /// Counts of the 32-bit gyro value per degree per second (layout 1:
    /// 3 276 800); layout 2: printed units per degree per second (π/180
    /// for rad/s, 1 for deg/s).
    pub gyro_counts_per_dps: f64,
    /// Temperature: °C per LSB.
    pub temp_scale: f64,
    /// Temperature at code 0, °C.
    pub temp_offset: f64,
    /// Free metadata: a JSON object (command line, port, units, …).
    pub metadata: Map<String, Value>,
}

impl Header {
    /// A header for ADIS16480 register records with its scales.
    pub fn adis16480() -> Self {
        Header {
            version_minor: VERSION_MINOR,
            record_len: RECORD_LEN_ADIS16480 as u16,
            layout: LAYOUT_ADIS16480,
            prod_id: 0,
            firm_rev: 0,
            firm_dm: 0,
            firm_y: 0,
            serial_num: 0,
            dec_rate: 0,
            start_unix_ns: 0,
            rate_hz: 0.0,
            mag_counts_per_gauss: adis16480::MAG_COUNTS_PER_GAUSS,
            accel_counts_per_g: adis16480::ACCEL_COUNTS_PER_G,
            gyro_counts_per_dps: adis16480::GYRO_COUNTS_PER_DPS,
            temp_scale: adis16480::TEMP_LSB_C,
            temp_offset: adis16480::TEMP_OFFSET_C,
            metadata: Map::new(),
        }
    }

    /// A header for text-line records; `gyro_units_per_dps` is the
    /// printed gyro unit per degree per second (1 for °/s, π/180 for
    /// rad/s).
    pub fn lines(gyro_units_per_dps: f64) -> Self {
        Header {
            record_len: RECORD_LEN_LINES as u16,
            layout: LAYOUT_LINES,
            mag_counts_per_gauss: 1.0,
            accel_counts_per_g: 1.0,
            gyro_counts_per_dps: gyro_units_per_dps,
            temp_scale: 0.0,
            temp_offset: 0.0,
            ..Header::adis16480()
        }
    }

    /// The encoded header, CRC included.
    pub fn encode(&self) -> Vec<u8> {
        let meta = serde_json::to_vec(&Value::Object(self.metadata.clone()))
            .expect("a JSON map always serialises");
        let mut b = Vec::with_capacity(HEADER_FIXED_LEN + meta.len() + 4);
        b.extend_from_slice(&MAGIC);
        b.extend_from_slice(&VERSION_MAJOR.to_le_bytes());
        b.extend_from_slice(&self.version_minor.to_le_bytes());
        let header_len = (HEADER_FIXED_LEN + meta.len() + 4) as u32;
        b.extend_from_slice(&header_len.to_le_bytes());
        for v in [
            self.record_len,
            self.layout,
            self.prod_id,
            self.firm_rev,
            self.firm_dm,
            self.firm_y,
            self.serial_num,
            self.dec_rate,
        ] {
            b.extend_from_slice(&v.to_le_bytes());
        }
        b.extend_from_slice(&self.start_unix_ns.to_le_bytes());
        for v in [
            self.rate_hz,
            self.mag_counts_per_gauss,
            self.accel_counts_per_g,
            self.gyro_counts_per_dps,
            self.temp_scale,
            self.temp_offset,
        ] {
            b.extend_from_slice(&v.to_le_bytes());
        }
        b.extend_from_slice(&(meta.len() as u32).to_le_bytes());
        debug_assert_eq!(b.len(), HEADER_FIXED_LEN);
        b.extend_from_slice(&meta);
        let crc = crc32(&b);
        b.extend_from_slice(&crc.to_le_bytes());
        b
    }

    /// The length of the record layout this header names, if it is known.
    pub fn layout_len(&self) -> Option<usize> {
        match self.layout {
            LAYOUT_ADIS16480 => Some(RECORD_LEN_ADIS16480),
            LAYOUT_LINES => Some(RECORD_LEN_LINES),
            _ => None,
        }
    }

    /// A one-line description of the device, e.g. `"ADIS16480 (PROD_ID
    /// 0x4060), firmware 1.06 (2025-04-12), serial 0x1234"`.
    pub fn device_description(&self) -> String {
        match self.layout {
            LAYOUT_ADIS16480 => {
                let name = match self.prod_id {
                    adis16480::PROD_ID_ADIS16480 => "ADIS16480",
                    adis16480::PROD_ID_ADIS16488 => "ADIS16488",
                    _ => "ADIS1648x",
                };
                let id = adis16480::Identity {
                    product: adis16480::Product::Adis16480,
                    prod_id: self.prod_id,
                    firm_rev: self.firm_rev,
                    firm_dm: self.firm_dm,
                    firm_y: self.firm_y,
                    serial: self.serial_num,
                };
                format!(
                    "{name} (PROD_ID 0x{:04X}), firmware {}, serial 0x{:04X}",
                    self.prod_id,
                    id.firmware(),
                    self.serial_num
                )
            }
            _ => "a text-line device".to_string(),
        }
    }
}

/// One record of layout 1: the raw ADIS16480 words of one sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct AdisRecord {
    /// Record number, from 0.
    pub seq: u32,
    /// Host monotonic time since the start, nanoseconds.
    pub t_ns: u64,
    /// Host status bits ([`STATUS_RESYNC`]).
    pub status: u16,
    /// The register words.
    pub words: SampleWords,
}

/// One record of layout 2: values printed by a text-line device.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct LinesRecord {
    /// Record number, from 0.
    pub seq: u32,
    /// Host monotonic time since the start, nanoseconds.
    pub t_ns: u64,
    /// Status bits ([`STATUS_RESYNC`], accel / gyro present).
    pub status: u16,
    /// Magnetometer, printed units.
    pub mag: [f64; 3],
    /// Accelerometer, if printed.
    pub accel: Option<[f64; 3]>,
    /// Gyro, if printed.
    pub gyro: Option<[f64; 3]>,
}

/// A record of either layout.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Record {
    /// Layout 1.
    Adis(AdisRecord),
    /// Layout 2.
    Lines(LinesRecord),
}

impl Record {
    /// The record number.
    pub fn seq(&self) -> u32 {
        match self {
            Record::Adis(r) => r.seq,
            Record::Lines(r) => r.seq,
        }
    }

    /// Host time since the start, seconds.
    pub fn time_s(&self) -> f64 {
        let ns = match self {
            Record::Adis(r) => r.t_ns,
            Record::Lines(r) => r.t_ns,
        };
        ns as f64 * 1e-9
    }

    /// The status bits.
    pub fn status(&self) -> u16 {
        match self {
            Record::Adis(r) => r.status,
            Record::Lines(r) => r.status,
        }
    }

    /// Magnetometer in gauss for layout 1 (`code / counts_per_gauss`, exact
    /// to the last bit), as printed for layout 2.
    pub fn mag(&self, h: &Header) -> [f64; 3] {
        match self {
            Record::Adis(r) => r
                .words
                .magn
                .map(|v| f64::from(v as i16) / h.mag_counts_per_gauss),
            Record::Lines(r) => r.mag.map(|v| v / h.mag_counts_per_gauss),
        }
    }

    /// Accelerometer (g for layout 1), if present.
    pub fn accel(&self, h: &Header) -> Option<[f64; 3]> {
        match self {
            Record::Adis(r) => Some(
                r.words
                    .accel
                    .map(|p| f64::from(pair(p)) / h.accel_counts_per_g),
            ),
            Record::Lines(r) => r.accel.map(|a| a.map(|v| v / h.accel_counts_per_g)),
        }
    }

    /// Gyro in radians per second, if present.
    pub fn gyro_rad_s(&self, h: &Header) -> Option<[f64; 3]> {
        let dps = match self {
            Record::Adis(r) => Some(
                r.words
                    .gyro
                    .map(|p| f64::from(pair(p)) / h.gyro_counts_per_dps),
            ),
            Record::Lines(r) => r.gyro.map(|g| g.map(|v| v / h.gyro_counts_per_dps)),
        };
        dps.map(|g| g.map(f64::to_radians))
    }

    /// Encodes the record into `out` (its length is the layout's).
    pub fn encode_into(&self, out: &mut Vec<u8>) {
        let start = out.len();
        match self {
            Record::Adis(r) => {
                out.extend_from_slice(&r.seq.to_le_bytes());
                out.extend_from_slice(&r.t_ns.to_le_bytes());
                let w = &r.words;
                let [g0, g1, g2] = w.gyro;
                let [a0, a1, a2] = w.accel;
                let words: [u16; 20] = [
                    r.status,
                    w.sys_e_flag,
                    w.diag_sts,
                    w.seq_cnt,
                    w.temp_out,
                    w.magn[0],
                    w.magn[1],
                    w.magn[2],
                    g0[0],
                    g0[1],
                    g1[0],
                    g1[1],
                    g2[0],
                    g2[1],
                    a0[0],
                    a0[1],
                    a1[0],
                    a1[1],
                    a2[0],
                    a2[1],
                ];
                for v in words {
                    out.extend_from_slice(&v.to_le_bytes());
                }
            }
            Record::Lines(r) => {
                out.extend_from_slice(&r.seq.to_le_bytes());
                out.extend_from_slice(&r.t_ns.to_le_bytes());
                let mut status = r.status & !(STATUS_HAS_ACCEL | STATUS_HAS_GYRO);
                if r.accel.is_some() {
                    status |= STATUS_HAS_ACCEL;
                }
                if r.gyro.is_some() {
                    status |= STATUS_HAS_GYRO;
                }
                out.extend_from_slice(&status.to_le_bytes());
                out.extend_from_slice(&0u16.to_le_bytes());
                let nan = [f64::NAN; 3];
                for v in r
                    .mag
                    .iter()
                    .chain(&r.accel.unwrap_or(nan))
                    .chain(&r.gyro.unwrap_or(nan))
                {
                    out.extend_from_slice(&v.to_le_bytes());
                }
            }
        }
        let crc = crc32(&out[start..]);
        out.extend_from_slice(&crc.to_le_bytes());
    }

    /// Decodes a record of `layout` from `b` (at least the layout's length;
    /// the CRC has been checked by the caller). `None` for an unknown
    /// layout or a `b` too short for it.
    #[inline]
    pub(crate) fn decode(layout: u16, b: &[u8]) -> Option<Record> {
        match layout {
            LAYOUT_ADIS16480 => {
                let b: &[u8; RECORD_LEN_ADIS16480] =
                    b.get(..RECORD_LEN_ADIS16480)?.try_into().ok()?;
                Some(Record::Adis(decode_adis(b)))
            }
            LAYOUT_LINES => {
                let b: &[u8; RECORD_LEN_LINES] = b.get(..RECORD_LEN_LINES)?.try_into().ok()?;
                Some(Record::Lines(decode_lines(b)))
            }
            _ => None,
        }
    }
}

/// The little-endian `u16` at `o` of a fixed-size record (the offsets are
/// constants, so the bounds checks vanish).
#[inline(always)]
fn u16_at<const N: usize>(b: &[u8; N], o: usize) -> u16 {
    u16::from_le_bytes([b[o], b[o + 1]])
}

#[inline(always)]
fn u32_at<const N: usize>(b: &[u8; N], o: usize) -> u32 {
    u32::from_le_bytes([b[o], b[o + 1], b[o + 2], b[o + 3]])
}

#[inline(always)]
fn u64_at<const N: usize>(b: &[u8; N], o: usize) -> u64 {
    let mut a = [0u8; 8];
    a.copy_from_slice(&b[o..o + 8]);
    u64::from_le_bytes(a)
}

#[inline]
fn decode_adis(b: &[u8; RECORD_LEN_ADIS16480]) -> AdisRecord {
    let w = |k: usize| u16_at(b, 12 + 2 * k);
    AdisRecord {
        seq: u32_at(b, 0),
        t_ns: u64_at(b, 4),
        status: w(0),
        words: SampleWords {
            sys_e_flag: w(1),
            diag_sts: w(2),
            seq_cnt: w(3),
            temp_out: w(4),
            magn: [w(5), w(6), w(7)],
            gyro: [[w(8), w(9)], [w(10), w(11)], [w(12), w(13)]],
            accel: [[w(14), w(15)], [w(16), w(17)], [w(18), w(19)]],
        },
    }
}

#[inline]
fn decode_lines(b: &[u8; RECORD_LEN_LINES]) -> LinesRecord {
    let status = u16_at(b, 12);
    let v = |k: usize| f64::from_bits(u64_at(b, 16 + 8 * k));
    LinesRecord {
        seq: u32_at(b, 0),
        t_ns: u64_at(b, 4),
        status: status & !(STATUS_HAS_ACCEL | STATUS_HAS_GYRO),
        mag: [v(0), v(1), v(2)],
        accel: (status & STATUS_HAS_ACCEL != 0).then(|| [v(3), v(4), v(5)]),
        gyro: (status & STATUS_HAS_GYRO != 0).then(|| [v(6), v(7), v(8)]),
    }
}

fn pair(p: [u16; 2]) -> i32 {
    ((u32::from(p[1]) << 16) | u32::from(p[0])) as i32
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn record_lengths_match_the_layouts() {
        let mut b = Vec::new();
        Record::Adis(AdisRecord::default()).encode_into(&mut b);
        assert_eq!(b.len(), RECORD_LEN_ADIS16480);
        b.clear();
        Record::Lines(LinesRecord::default()).encode_into(&mut b);
        assert_eq!(b.len(), RECORD_LEN_LINES);
    }

    #[test]
    fn records_round_trip() {
        let r = Record::Adis(AdisRecord {
            seq: 7,
            t_ns: 123_456_789,
            status: STATUS_RESYNC,
            words: SampleWords {
                sys_e_flag: 0x0100,
                diag_sts: 2,
                seq_cnt: 3,
                temp_out: 4,
                magn: [5, 6, 7],
                gyro: [[8, 9], [10, 11], [12, 13]],
                accel: [[14, 15], [16, 17], [18, 19]],
            },
        });
        let mut b = Vec::new();
        r.encode_into(&mut b);
        assert_eq!(Record::decode(LAYOUT_ADIS16480, &b), Some(r));
        let l = Record::Lines(LinesRecord {
            seq: 1,
            t_ns: 2,
            status: 0,
            mag: [0.1, 0.2, 0.3],
            accel: None,
            gyro: Some([1.0, 2.0, 3.0]),
        });
        b.clear();
        l.encode_into(&mut b);
        assert_eq!(Record::decode(LAYOUT_LINES, &b), Some(l));
        assert_eq!(Record::decode(9, &b), None);
    }

    proptest::proptest! {
        /// The fast CRC is the reference CRC, for every length and
        /// alignment.
        #[test]
        fn fast_crc_is_the_reference_crc(
            bytes in proptest::collection::vec(proptest::prelude::any::<u8>(), 0..600),
            skip in 0usize..16,
        ) {
            let b = &bytes[skip.min(bytes.len())..];
            proptest::prop_assert_eq!(crc32(b), CRC32.checksum(b));
        }
    }

    #[test]
    fn header_layout() {
        let mut h = Header::adis16480();
        h.metadata.insert("k".into(), "v".into());
        let b = h.encode();
        assert_eq!(&b[..8], &MAGIC);
        assert_eq!(b.len(), HEADER_FIXED_LEN + br#"{"k":"v"}"#.len() + 4);
        assert_eq!(
            u32::from_le_bytes(b[12..16].try_into().unwrap()) as usize,
            b.len()
        );
        let crc = u32::from_le_bytes(b[b.len() - 4..].try_into().unwrap());
        assert_eq!(crc, crc32(&b[..b.len() - 4]));
    }
}
