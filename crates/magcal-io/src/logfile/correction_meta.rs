//! The device's correction registers at the time of a capture, recorded in
//! the header's metadata (`log.bin` version 1.1, key
//! [`META_CORRECTION_REGISTERS`]).
//!
//! An ADIS16480 applies its 12 correction registers to what it outputs
//! (`m_out = (I + S) m_raw + H`, the assumed equation of
//! [`crate::adis16480::correction`]). A log recorded after `magcal write`
//! therefore holds the *corrected* output; `magcal capture` reads the
//! registers before the first sample and stores them here, so that the
//! calibration can undo them ([`RawRecovery`]) and compute the correction
//! of the raw sensor — which is what the registers must hold.
//!
//! The value is a JSON object of the 12 register names (`HARD_IRON_X` …
//! `SOFT_IRON_S33`) to their signed 16-bit codes, e.g.
//! `{"HARD_IRON_X": -1203, …, "SOFT_IRON_S33": 0}`. A file without the key
//! (every version 1.0 file, and text-line devices) did not record them.

use nalgebra::{Matrix3, Vector3};
use serde_json::{Map, Value};

use super::format::{Header, LAYOUT_ADIS16480};
use super::reader::LogError;
use crate::adis16480::correction::RegisterCodes;

/// The metadata key holding the correction registers during the capture.
pub const META_CORRECTION_REGISTERS: &str = "correction_registers";

/// The smallest `|det (I + S)|` whose inverse the reader applies: below it
/// the device's output has (nearly) lost an axis and the raw field cannot
/// be recovered.
pub const MIN_GAIN_DETERMINANT: f64 = 1e-3;

/// The JSON object of `codes` (register name → signed code).
///
/// # Examples
/// ```
/// use magcal_io::adis16480::correction::RegisterCodes;
/// let v = magcal_io::logfile::correction_registers_json(&RegisterCodes::IDENTITY);
/// assert_eq!(v["SOFT_IRON_S33"], 0);
/// assert_eq!(v.as_object().unwrap().len(), 12);
/// ```
pub fn correction_registers_json(codes: &RegisterCodes) -> Value {
    let mut m = Map::new();
    for (name, code) in codes.named() {
        m.insert(name.to_string(), Value::from(code));
    }
    Value::Object(m)
}

/// Parses the value of [`META_CORRECTION_REGISTERS`].
///
/// # Errors
/// A message naming what is wrong: not an object, a register missing, a
/// code that is not an integer in `-32768..=32767`, an unknown key.
pub fn parse_correction_registers(v: &Value) -> Result<RegisterCodes, String> {
    let Value::Object(m) = v else {
        return Err(format!(
            "\"{META_CORRECTION_REGISTERS}\" is not a JSON object"
        ));
    };
    let mut codes = RegisterCodes::IDENTITY;
    let mut words = codes.words();
    for (k, (name, _)) in RegisterCodes::IDENTITY.named().iter().enumerate() {
        let Some(c) = m.get(*name) else {
            return Err(format!(
                "\"{META_CORRECTION_REGISTERS}\" has no {name} (it needs all 12 registers)"
            ));
        };
        let code = c
            .as_i64()
            .and_then(|c| i16::try_from(c).ok())
            .ok_or_else(|| {
                format!(
                    "\"{META_CORRECTION_REGISTERS}\": {name} is {c}, not a signed 16-bit code (-32768 to 32767)"
                )
            })?;
        words[k] = code as u16;
    }
    if let Some(extra) = m
        .keys()
        .find(|k| !RegisterCodes::IDENTITY.named().iter().any(|(n, _)| n == k))
    {
        return Err(format!(
            "\"{META_CORRECTION_REGISTERS}\" has an unknown register '{extra}'"
        ));
    }
    codes = RegisterCodes::from_words(&words);
    Ok(codes)
}

impl Header {
    /// The correction registers the device held during the capture, if the
    /// header recorded them (`None`: a version 1.0 file, a text-line
    /// device).
    ///
    /// # Errors
    /// [`LogError::BadHeader`] for a malformed value (the reader checks
    /// this when it opens the file, so a header it returned is well
    /// formed).
    pub fn correction_registers(&self) -> Result<Option<RegisterCodes>, LogError> {
        self.metadata
            .get(META_CORRECTION_REGISTERS)
            .map(|v| parse_correction_registers(v).map_err(LogError::BadHeader))
            .transpose()
    }

    /// Records the correction registers the device holds during the
    /// capture.
    pub fn set_correction_registers(&mut self, codes: &RegisterCodes) {
        self.metadata.insert(
            META_CORRECTION_REGISTERS.to_string(),
            correction_registers_json(codes),
        );
    }
}

/// Recovers the raw sensor field from the output of a device that applied
/// its correction registers: `m_raw = (I + S)⁻¹ (m_out − H)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RawRecovery {
    /// The registers the device applied.
    pub codes: RegisterCodes,
    inverse: Matrix3<f64>,
    hard: Vector3<f64>,
}

impl RawRecovery {
    /// The recovery for a log with this header: `Ok(None)` when the header
    /// recorded no registers, or all-zero ones (the output is the raw
    /// field; nothing to undo).
    ///
    /// # Errors
    /// [`LogError::BadHeader`] for malformed registers, or registers whose
    /// `I + S` is (nearly) singular: [`MIN_GAIN_DETERMINANT`].
    pub fn for_header(h: &Header) -> Result<Option<RawRecovery>, LogError> {
        if h.layout != LAYOUT_ADIS16480 {
            return Ok(None);
        }
        match h.correction_registers()? {
            Some(codes) if codes != RegisterCodes::IDENTITY => Self::new(codes).map(Some),
            _ => Ok(None),
        }
    }

    /// The recovery for `codes`.
    ///
    /// # Errors
    /// [`LogError::BadHeader`] when `I + S` is (nearly) singular.
    ///
    /// # Examples
    /// ```
    /// use magcal_io::adis16480::correction::RegisterCodes;
    /// use magcal_io::logfile::RawRecovery;
    /// use nalgebra::Vector3;
    /// let mut c = RegisterCodes::IDENTITY;
    /// c.hard_iron[0] = 1000; // +0.1 gauss
    /// c.soft_iron[1][1] = 0x4000; // y × 1.5
    /// let r = RawRecovery::new(c).unwrap();
    /// let raw = [0.2, 0.1, 0.4];
    /// let out = c.apply(&Vector3::from(raw));
    /// let back = r.raw([out.x, out.y, out.z]);
    /// assert!((Vector3::from(back) - Vector3::from(raw)).norm() < 1e-12);
    /// ```
    pub fn new(codes: RegisterCodes) -> Result<RawRecovery, LogError> {
        let g = codes.gain_matrix();
        let det = g.determinant();
        let inverse = g
            .try_inverse()
            .filter(|_| det.abs() >= MIN_GAIN_DETERMINANT);
        let Some(inverse) = inverse else {
            return Err(LogError::BadHeader(format!(
                "the correction registers recorded in the header give I + S with determinant {det:.3e}: the device's output lost an axis, the raw field cannot be recovered"
            )));
        };
        Ok(RawRecovery {
            codes,
            inverse,
            hard: codes.hard_iron_gauss(),
        })
    }

    /// The raw field of one output sample (gauss).
    #[inline]
    pub fn raw(&self, out: [f64; 3]) -> [f64; 3] {
        let r = self.inverse * (Vector3::from(out) - self.hard);
        [r.x, r.y, r.z]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::logfile::LogReader;

    fn codes() -> RegisterCodes {
        RegisterCodes {
            hard_iron: [-1203, 455, 32767],
            soft_iron: [[328, -12, 0], [7, -900, 3], [0, 1, -4000]],
        }
    }

    #[test]
    fn registers_round_trip_through_a_file() {
        let mut h = Header::adis16480();
        h.set_correction_registers(&codes());
        let b = h.encode();
        let r = LogReader::new(b.as_slice()).unwrap();
        assert_eq!(r.header().correction_registers().unwrap(), Some(codes()));
        // a 1.0 header has none
        let h0 = Header {
            version_minor: 0,
            ..Header::adis16480()
        };
        let r = LogReader::new(h0.encode().as_slice()).map(|r| r.header().clone());
        assert_eq!(r.unwrap().correction_registers().unwrap(), None);
    }

    #[test]
    fn malformed_registers_are_a_header_error() {
        let cases: [(Value, &str); 5] = [
            (Value::from(3), "not a JSON object"),
            (serde_json::json!({"HARD_IRON_X": 1}), "has no HARD_IRON_Y"),
            (
                {
                    let mut v = correction_registers_json(&codes());
                    v["SOFT_IRON_S12"] = Value::from(40000);
                    v
                },
                "SOFT_IRON_S12 is 40000",
            ),
            (
                {
                    let mut v = correction_registers_json(&codes());
                    v["SOFT_IRON_S12"] = Value::from(1.5);
                    v
                },
                "SOFT_IRON_S12 is 1.5",
            ),
            (
                {
                    let mut v = correction_registers_json(&codes());
                    v["SOFT_IRON_S44"] = Value::from(1);
                    v
                },
                "unknown register 'SOFT_IRON_S44'",
            ),
        ];
        for (v, want) in cases {
            let mut h = Header::adis16480();
            h.metadata.insert(META_CORRECTION_REGISTERS.into(), v);
            let err = LogReader::new(h.encode().as_slice()).unwrap_err();
            assert!(
                matches!(&err, LogError::BadHeader(m) if m.contains(want)),
                "{err} (want {want})"
            );
        }
    }

    #[test]
    fn recovery_inverts_the_device_equation() {
        let c = codes();
        let r = RawRecovery::new(c).unwrap();
        for raw in [[0.2, -0.1, 0.45], [0.0, 0.0, 0.0], [-0.5, 0.3, -0.2]] {
            let out = c.apply(&Vector3::from(raw));
            let back = r.raw([out.x, out.y, out.z]);
            assert!((Vector3::from(back) - Vector3::from(raw)).norm() < 1e-12);
        }
        // zero registers: nothing to undo
        let mut h = Header::adis16480();
        h.set_correction_registers(&RegisterCodes::IDENTITY);
        assert_eq!(RawRecovery::for_header(&h).unwrap(), None);
        h.set_correction_registers(&c);
        assert_eq!(RawRecovery::for_header(&h).unwrap().unwrap().codes, c);
        // S11 = -1: the output has no x: refused
        let mut s = RegisterCodes::IDENTITY;
        s.soft_iron[0][0] = i16::MIN;
        let err = RawRecovery::new(s).unwrap_err();
        assert!(err.to_string().contains("cannot be recovered"), "{err}");
    }
}
