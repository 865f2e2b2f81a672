//! Where a calibration came from: the `provenance` and `sensor` objects of
//! a `magcal.calibration/1` document (docs/cli.md, "Provenance and the
//! sensor's identity").
//!
//! - [`ProvenanceDoc`]: the magcal version, the options the calibration
//!   ran with, and a SHA-256 of the input — of the input file's bytes (all
//!   of them, as read from the disk or the stream, whatever the reader kept)
//!   for a file, of the samples for arrays given from Python.
//! - [`SensorDoc`]: the sensor's identity when the input carries one: the
//!   ADIS16480's serial number from a `log.bin` header, an ArduPilot
//!   compass's `COMPASS_DEV_ID` or a PX4 magnetometer's `device_id`, so a
//!   fleet table can be keyed by sensor ([`SensorDoc::id`]).

use std::fs::File;
use std::io::{self, Read};
use std::path::Path;

use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use crate::Error;
use crate::input::{CalibrationInput, ReadOptions, read_stream};

/// The `provenance` object of a calibration document.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ProvenanceDoc {
    /// The magcal version that calibrated (`"0.1.0"`).
    pub magcal_version: String,
    /// The options of the run, by the front end's names (`method` as
    /// asked, e.g. `"auto"`; `robust`, `bootstrap_runs`, …); options left
    /// at their default are written too, so the object alone says how the
    /// calibration ran.
    pub options: serde_json::Map<String, serde_json::Value>,
    /// The hash of the input; absent when there was none to take.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub input: Option<InputHash>,
}

impl ProvenanceDoc {
    /// A provenance with this crate's version.
    pub fn new(
        options: serde_json::Map<String, serde_json::Value>,
        input: Option<InputHash>,
    ) -> Self {
        ProvenanceDoc {
            magcal_version: env!("CARGO_PKG_VERSION").to_string(),
            options,
            input,
        }
    }
}

/// A SHA-256 of the input.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct InputHash {
    /// The SHA-256, 64 lowercase hex digits.
    pub sha256: String,
    /// What was hashed: `"bytes"` (the input file's bytes, every one of
    /// them: `sha256sum FILE` prints the same digits) or `"samples"` (arrays
    /// from Python: the magnetometer samples as little-endian f64, x y z per
    /// sample, then the accelerometer's and the gyro's if given, each
    /// channel preceded by its tag `mag`, `accel`, `gyro`).
    pub of: String,
    /// How many bytes were hashed.
    pub bytes: u64,
}

/// The `sensor` object of a calibration document: who measured.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct SensorDoc {
    /// One string that names the sensor across logs, the key of a fleet
    /// table: `"adis16480:serial:1234"` (the product and SERIAL_NUM),
    /// `"ardupilot:dev_id:97539"` (COMPASS_DEV_ID), `"px4:device_id:396297"`.
    pub id: String,
    /// `"adis16480"` (or `"adis16488"`, `"adis1648x"`), `"ardupilot"`,
    /// `"px4"`.
    pub kind: String,
    /// The ADIS16480's SERIAL_NUM register (a `log.bin` header).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub serial_number: Option<u16>,
    /// The ADIS16480's PROD_ID register.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub prod_id: Option<u16>,
    /// The autopilot's device id (ArduPilot `COMPASS_DEV_ID`, PX4
    /// `device_id`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub device_id: Option<u32>,
    /// The flight log's compass instance calibrated.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub instance: Option<usize>,
}

impl SensorDoc {
    /// The identity an input carries: a `log.bin` of an ADIS1648x (its
    /// serial number), a flight log's compass with a device id; `None` for
    /// a CSV, a `log.bin` of another layout or with SERIAL_NUM 0 (what
    /// `magcal simulate` writes), a compass without an id (or id 0).
    pub fn of_input(input: &CalibrationInput) -> Option<SensorDoc> {
        match input {
            CalibrationInput::Log(l) => {
                let h = &l.header;
                // SERIAL_NUM 0: no serial number (a simulated log).
                if h.layout != crate::logfile::LAYOUT_ADIS16480 || h.serial_num == 0 {
                    return None;
                }
                let kind = match h.prod_id {
                    crate::adis16480::PROD_ID_ADIS16480 => "adis16480",
                    crate::adis16480::PROD_ID_ADIS16488 => "adis16488",
                    _ => "adis1648x",
                };
                Some(SensorDoc {
                    id: format!("{kind}:serial:{}", h.serial_num),
                    kind: kind.to_string(),
                    serial_number: Some(h.serial_num),
                    prod_id: Some(h.prod_id),
                    device_id: None,
                    instance: None,
                })
            }
            CalibrationInput::Csv(_) => None,
            CalibrationInput::Flight(f) => {
                let id = f.device_id.filter(|&d| d != 0)?;
                let kind = match f.format {
                    crate::flight::FlightFormat::ArduPilot => ("ardupilot", "dev_id"),
                    crate::flight::FlightFormat::Px4 => ("px4", "device_id"),
                };
                Some(SensorDoc {
                    id: format!("{}:{}:{id}", kind.0, kind.1),
                    kind: kind.0.to_string(),
                    serial_number: None,
                    prod_id: None,
                    device_id: Some(id),
                    instance: Some(f.instance),
                })
            }
        }
    }
}

/// The core options of a run as a provenance's `options`: `method` (as
/// asked, `"auto"` included), `robust`, `normalization`
/// (`"preserve_volume"`, `"unit_field"` or a field strength),
/// `bootstrap_runs` and `functional` (`"range"`, `"variance"`). A front end
/// adds its own (the CLI's `compass`, `registers`, …).
pub fn core_options(
    method: magcal_core::Method,
    opts: &magcal_core::methods::Options,
) -> serde_json::Map<String, serde_json::Value> {
    use magcal_core::methods::paper::Normalization;
    use serde_json::{Value, json};
    let mut m = serde_json::Map::new();
    m.insert("method".into(), json!(method.as_str()));
    m.insert("robust".into(), json!(opts.robust));
    let norm = match opts.normalization {
        Normalization::PreserveVolume => json!("preserve_volume"),
        Normalization::UnitField => json!("unit_field"),
        Normalization::FieldStrength(f) => json!(f),
    };
    m.insert("normalization".into(), norm);
    m.insert("bootstrap_runs".into(), json!(opts.bootstrap_runs));
    m.insert(
        "functional".into(),
        Value::String(opts.paper.form.as_str().to_string()),
    );
    m
}

/// A reader that hashes what passes through it.
struct Hashing<R> {
    inner: R,
    hasher: Sha256,
    bytes: u64,
}

impl<R: Read> Read for Hashing<R> {
    fn read(&mut self, buf: &mut [u8]) -> io::Result<usize> {
        let n = self.inner.read(buf)?;
        self.hasher.update(&buf[..n]);
        self.bytes += n as u64;
        Ok(n)
    }
}

impl<R: Read> Hashing<R> {
    /// Reads the rest (what the format's reader left) into the hash.
    fn finish(mut self) -> io::Result<InputHash> {
        io::copy(&mut self, &mut io::sink())?;
        Ok(InputHash {
            sha256: hex(&self.hasher.finalize()),
            of: "bytes".to_string(),
            bytes: self.bytes,
        })
    }
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

/// Reads a calibration input from a stream as
/// [`crate::input::read_stream`] does, and the SHA-256 of every byte of the
/// stream (read to its end).
///
/// # Errors
/// As [`crate::input::read_stream`]; a failed read of the rest is an
/// [`Error::Open`] with the path `-`.
pub fn read_stream_hashed<R: Read>(
    r: R,
    opts: &ReadOptions,
) -> Result<(CalibrationInput, InputHash), Error> {
    let mut h = Hashing {
        inner: r,
        hasher: Sha256::new(),
        bytes: 0,
    };
    let input = read_stream(&mut h, opts)?;
    let hash = h.finish().map_err(|source| Error::Open {
        path: "-".into(),
        source,
    })?;
    Ok((input, hash))
}

/// [`crate::input::read_for_calibration_with`] and the SHA-256 of the
/// file's bytes (`-`: standard input).
///
/// # Errors
/// As [`crate::input::read_for_calibration_with`].
pub fn read_for_calibration_hashed(
    path: &Path,
    opts: &ReadOptions,
) -> Result<(CalibrationInput, InputHash), Error> {
    if path.as_os_str() == "-" {
        read_stream_hashed(io::stdin().lock(), opts).map_err(|e| e.with_path(path))
    } else {
        let f = File::open(path).map_err(|source| Error::Open {
            path: path.to_path_buf(),
            source,
        })?;
        read_stream_hashed(io::BufReader::with_capacity(1 << 16, f), opts)
            .map_err(|e| e.with_path(path))
    }
}

/// Rows of samples hashed per `update` by [`samples_hash`].
const HASH_CHUNK_ROWS: usize = 1024;

/// The SHA-256 of samples given as arrays ([`InputHash::of`] `"samples"`).
pub fn samples_hash(
    mag: &[[f64; 3]],
    accel: Option<&[[f64; 3]]>,
    gyro: Option<&[[f64; 3]]>,
) -> InputHash {
    let mut hasher = Sha256::new();
    let mut bytes = 0u64;
    for (tag, rows) in [("mag", Some(mag)), ("accel", accel), ("gyro", gyro)] {
        let Some(rows) = rows else { continue };
        hasher.update(tag.as_bytes());
        bytes += tag.len() as u64;
        // The same bytes as one `update` per value, in chunks (an `update`
        // per 8 bytes cost more than the hash itself on 10⁶ samples).
        let mut buf = Vec::with_capacity(24 * HASH_CHUNK_ROWS);
        for chunk in rows.chunks(HASH_CHUNK_ROWS) {
            buf.clear();
            for v in chunk.iter().flatten() {
                buf.extend_from_slice(&v.to_le_bytes());
            }
            hasher.update(&buf);
        }
        bytes += 24 * rows.len() as u64;
    }
    InputHash {
        sha256: hex(&hasher.finalize()),
        of: "samples".to_string(),
        bytes,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hashes_every_byte_of_a_stream() {
        let text = "mx,my,mz\n1,2,3\n4,5,6\n";
        let (input, h) = read_stream_hashed(text.as_bytes(), &ReadOptions::default()).unwrap();
        assert_eq!(input.samples().len(), 2);
        assert_eq!(h.of, "bytes");
        assert_eq!(h.bytes, text.len() as u64);
        // sha256 of the same bytes, computed independently.
        assert_eq!(h.sha256, hex(&Sha256::digest(text.as_bytes())));
        assert_eq!(SensorDoc::of_input(&input), None);
    }

    fn log_bin(serial: u16) -> Vec<u8> {
        use crate::adis16480::SampleWords;
        use crate::logfile::{AdisRecord, Header, LogWriter, Record};
        let mut h = Header::adis16480();
        h.serial_num = serial;
        h.prod_id = crate::adis16480::PROD_ID_ADIS16480;
        let mut buf = Vec::new();
        let mut w = LogWriter::create(&mut buf, &h).unwrap();
        for i in 0..10u32 {
            let words =
                SampleWords::from_physical([0.3, 0.1, 0.4], [0.0, 0.0, 1.0], [0.0; 3], i as u16);
            w.append(&Record::Adis(AdisRecord {
                seq: i,
                t_ns: u64::from(i) * 1_000_000,
                status: 0,
                words,
            }))
            .unwrap();
        }
        w.finish().unwrap();
        buf
    }

    #[test]
    fn a_log_bin_names_its_adis16480() {
        let buf = log_bin(1234);
        let (input, h) = read_stream_hashed(buf.as_slice(), &ReadOptions::default()).unwrap();
        assert_eq!(h.bytes, buf.len() as u64);
        assert_eq!(h.sha256, hex(&Sha256::digest(&buf)));
        let s = SensorDoc::of_input(&input).unwrap();
        assert_eq!(s.id, "adis16480:serial:1234");
        assert_eq!(s.serial_number, Some(1234));
        assert_eq!(s.prod_id, Some(crate::adis16480::PROD_ID_ADIS16480));
        let (input, _) =
            read_stream_hashed(log_bin(0).as_slice(), &ReadOptions::default()).unwrap();
        assert_eq!(SensorDoc::of_input(&input), None);
    }

    #[test]
    fn sample_hashes_tell_channels_apart() {
        let m = [[1.0, 2.0, 3.0]];
        let a = samples_hash(&m, None, None);
        let b = samples_hash(&m, Some(&m), None);
        let c = samples_hash(&m, None, Some(&m));
        assert_eq!(a.of, "samples");
        assert_eq!(a.bytes, 3 + 24);
        assert_ne!(a.sha256, b.sha256);
        assert_ne!(b.sha256, c.sha256);
        assert_eq!(a, samples_hash(&[[1.0, 2.0, 3.0]], None, None));
        assert_eq!(a.sha256.len(), 64);
    }

    #[test]
    fn chunked_sample_hash_is_the_hash_of_every_value_in_order() {
        // More rows than a chunk, not a multiple of it: the same bytes as
        // one update per value (the hash of earlier versions).
        let m: Vec<[f64; 3]> = (0..2 * HASH_CHUNK_ROWS + 7)
            .map(|i| [i as f64, -(i as f64) / 3.0, 1e-3 * i as f64])
            .collect();
        let mut h = Sha256::new();
        for (tag, rows) in [("mag", &m), ("accel", &m)] {
            h.update(tag.as_bytes());
            for v in rows.iter().flatten() {
                h.update(v.to_le_bytes());
            }
        }
        let got = samples_hash(&m, Some(&m), None);
        assert_eq!(got.sha256, hex(&h.finalize()));
        assert_eq!(got.bytes, 3 + 5 + 2 * 24 * m.len() as u64);
        // One pinned value, so that a change of the bytes hashed shows.
        assert_eq!(
            samples_hash(&[[1.0, 2.0, 3.0]], None, None).sha256,
            "7c672fa89db8a863dd36d1d66ef42f5ff396c1cd3e1e8bdbe3646ccb23dde225"
        );
    }
}
