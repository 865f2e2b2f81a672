//! Stable machine-readable codes for every refusal and every warning.
//!
//! A script should match a code, never a message: messages are written for
//! people and may be reworded, codes never change meaning. A code is a
//! letter, three digits and a slug: `E` for a refusal or an error (always
//! [`Severity::Error`]), `W` for a warning (severity [`Severity::Warning`]
//! or [`Severity::Info`]), e.g. `E003-planar-data`, `W005-outliers-rejected`.
//! The tables are [`ERROR_CODES`] and [`WARNING_CODES`]; `docs/errors.md`
//! lists them.
//!
//! Both are looked up by rules, so they tolerate messages and variants added
//! later: an error by the name of its variant (`kind`, as the Python
//! exception's `kind` attribute holds it) and, where one variant covers
//! several conditions, a fragment of its message; a warning by a fragment of
//! its message. Anything no rule knows gets the generic
//! [`UNCLASSIFIED_ERROR`] or [`UNCLASSIFIED_WARNING`] — a code of its own is
//! then one row in the table (and one row in `docs/errors.md`).
//!
//! # Examples
//! ```
//! use magcal_core::codes::{Severity, Warning, error_code};
//! let e = magcal_core::Error::PlanarData { ratio: 1e-4 };
//! assert_eq!(e.code(), "E003-planar-data");
//! assert_eq!(error_code("NoHeader", ""), "E102-csv-no-header");
//! let w = Warning::classify("3 sample(s) rejected as outliers (beyond 4 robust standard deviations)");
//! assert_eq!((w.code, w.severity), ("W005-outliers-rejected", Severity::Warning));
//! assert_eq!(Warning::classify("something new").code, "W000-unclassified");
//! ```

/// How serious a diagnostic is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
#[cfg_attr(feature = "serde", serde(rename_all = "lowercase"))]
pub enum Severity {
    /// Worth knowing; the calibration is as good as the data allow.
    Info,
    /// The calibration was made but may be poor: read the message.
    Warning,
    /// A refusal or an error: no calibration was made.
    Error,
}

impl Severity {
    /// `"info"`, `"warning"` or `"error"`.
    pub fn as_str(self) -> &'static str {
        match self {
            Severity::Info => "info",
            Severity::Warning => "warning",
            Severity::Error => "error",
        }
    }
}

/// A warning with its code and severity: the objects of the calibration
/// document's `warning_details` (its `warnings` strings are the messages).
#[derive(Debug, Clone, PartialEq, Eq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub struct Warning {
    /// The stable code (`W…`).
    pub code: &'static str,
    /// The severity.
    pub severity: Severity,
    /// The message, as in `warnings`.
    pub message: String,
}

impl Warning {
    /// The code and severity of a warning message ([`WARNING_CODES`]; an
    /// unknown message is [`UNCLASSIFIED_WARNING`], severity warning).
    pub fn classify(message: &str) -> Warning {
        let (code, severity) = WARNING_CODES
            .iter()
            .find(|r| r.fragments.iter().all(|f| message.contains(f)))
            .map_or((UNCLASSIFIED_WARNING, Severity::Warning), |r| {
                (r.code, r.severity)
            });
        Warning {
            code,
            severity,
            message: message.to_string(),
        }
    }

    /// Every warning of a list, classified.
    pub fn classify_all(messages: &[String]) -> Vec<Warning> {
        messages.iter().map(|m| Warning::classify(m)).collect()
    }
}

/// The code of a warning no rule knows.
pub const UNCLASSIFIED_WARNING: &str = "W000-unclassified";

/// The code of an error no rule knows.
pub const UNCLASSIFIED_ERROR: &str = "E000-unclassified";

/// A warning rule: the first rule whose fragments all occur in the
/// message gives its code.
#[derive(Debug, Clone, Copy)]
pub struct WarningRule {
    /// The code.
    pub code: &'static str,
    /// The severity.
    pub severity: Severity,
    /// Text that every message of this warning contains.
    pub fragments: &'static [&'static str],
}

const fn w(
    code: &'static str,
    severity: Severity,
    fragments: &'static [&'static str],
) -> WarningRule {
    WarningRule {
        code,
        severity,
        fragments,
    }
}

/// The warnings, in lookup order (the first match wins).
pub const WARNING_CODES: &[WarningRule] = &[
    w(
        "W001-turns-detected",
        Severity::Info,
        &["no turn column: detected"],
    ),
    w(
        "W002-poor-coverage",
        Severity::Warning,
        &["of the sphere of directions"],
    ),
    w(
        "W003-ill-conditioned",
        Severity::Warning,
        &["ill-conditioned (condition number"],
    ),
    w(
        "W004-auto-fallback",
        Severity::Info,
        &["auto: fell back to"],
    ),
    w(
        "W005-outliers-rejected",
        Severity::Warning,
        &["rejected as outliers"],
    ),
    w(
        "W006-misalignment-unobservable",
        Severity::Warning,
        &["the misalignment rotation is not observable"],
    ),
    w(
        "W007-accelerometer-frame",
        Severity::Info,
        &["the alignment is to the accelerometer's frame"],
    ),
    w(
        "W008-log-condensed",
        Severity::Info,
        &["averaged in blocks of"],
    ),
    w(
        "W013-log-non-finite-records",
        Severity::Warning,
        &["hold a non-finite magnetometer reading and were skipped"],
    ),
    w(
        "W014-log-damaged",
        Severity::Warning,
        &["the log.bin is damaged:"],
    ),
    w(
        "W009-accel-exact-fit",
        Severity::Warning,
        &["the fit is exact, no residual is left"],
    ),
    w(
        "W010-accel-poses-not-spread",
        Severity::Warning,
        &["orientations are not well spread"],
    ),
    w(
        "W011-accel-residuals-large",
        Severity::Warning,
        &["times the noise: the poses were not all static"],
    ),
    w(
        "W012-accel-few-orientations",
        Severity::Info,
        &["orientations for the cross-axis terms"],
    ),
    w(
        "W015-screening-rejected-many",
        Severity::Warning,
        &["SCREENING REJECTED"],
    ),
    w(
        "W016-second-magnetic-environment",
        Severity::Warning,
        &["second magnetic environment"],
    ),
    w(
        "W017-shape-held",
        Severity::Info,
        &["the samples do not determine"],
    ),
    w(
        "W018-assumption-check",
        Severity::Warning,
        &["explains the field magnitude worse"],
    ),
    w(
        "W019-no-heading-prediction",
        Severity::Warning,
        &["no heading-error prediction:"],
    ),
    w(
        "W020-residual-above-noise",
        Severity::Warning,
        &["the noise from successive differences"],
    ),
    w(
        "W021-mirrored-magnetometer",
        Severity::Warning,
        &["the magnetometer is mirrored"],
    ),
    w(
        "W022-inclination-off-model",
        Severity::Warning,
        &["the measured inclination", "differs from the model"],
    ),
    w(
        "W023-field-strength-off-model",
        Severity::Warning,
        &["the measured field strength", "times the model"],
    ),
    w(
        "W024-earth-model-unavailable",
        Severity::Info,
        &["earth field:", "no model check"],
    ),
    w(
        "W025-gyro-unit-undetermined",
        Severity::Warning,
        &["the gyro's unit is undetermined"],
    ),
    w(
        "W026-gyro-axes-disagree",
        Severity::Warning,
        &["(gyro x, y, z read"],
    ),
    w(
        "W027-channel-not-finite",
        Severity::Warning,
        &["is not a finite number at"],
    ),
    w(
        "W028-turns-partly-labelled",
        Severity::Info,
        &["turns labelled in the input"],
    ),
    w(
        "W029-turn-column-empty",
        Severity::Info,
        &["the turn column is empty everywhere"],
    ),
    w(
        "W030-time-stamps-irregular",
        Severity::Warning,
        &["the time stamps are irregular"],
    ),
    w(
        "W031-auto-wobble-full",
        Severity::Info,
        &["auto: 'mle' found significant hand wobble"],
    ),
    w(
        "W101-flight-samples-outside-imu",
        Severity::Warning,
        &["lie outside the IMU's time span"],
    ),
    w(
        "W102-flight-frames-differ",
        Severity::Info,
        &["in the body frame; the magnetometer is sensor_mag"],
    ),
    w(
        "W103-flight-calibration-changes",
        Severity::Warning,
        &["change during the log"],
    ),
    w(
        "W104-flight-no-prior",
        Severity::Info,
        &["no stored calibration offered"],
    ),
    w(
        "W105-flight-offset-set-mismatch",
        Severity::Warning,
        &["its logged offsets match parameter set"],
    ),
    w(
        "W106-flight-motor-compensation",
        Severity::Info,
        &["records a motor compensation"],
    ),
    w(
        "W107-flight-non-finite-samples",
        Severity::Warning,
        &["magnetometer readings are not finite"],
    ),
];

/// An error rule: the error whose variant is `kind` (and whose message
/// contains `fragment`, when it is not empty) has `code`.
#[derive(Debug, Clone, Copy)]
pub struct ErrorRule {
    /// The code.
    pub code: &'static str,
    /// The variant's name.
    pub kind: &'static str,
    /// Text the message must contain (`""`: any).
    pub fragment: &'static str,
}

const fn e(code: &'static str, kind: &'static str, fragment: &'static str) -> ErrorRule {
    ErrorRule {
        code,
        kind,
        fragment,
    }
}

/// The errors, in lookup order (the first match wins). `E0xx`: the
/// calibration (the core); `E1xx`: CSV; `E2xx`: log.bin; `E3xx`: the JSON
/// documents and the ADIS16480 registers; `E4xx`: flight logs; `E5xx`: the
/// device; `E9xx`: files, usage and bugs.
pub const ERROR_CODES: &[ErrorRule] = &[
    e("E001-too-few-samples", "TooFewSamples", ""),
    e("E002-linear-data", "LinearData", ""),
    e("E003-planar-data", "PlanarData", ""),
    e("E004-non-finite-sample", "NonFiniteSample", ""),
    e("E005-rank-deficient", "RankDeficient", ""),
    e("E006-not-an-ellipsoid", "NotAnEllipsoid", ""),
    e("E007-not-positive-definite", "NotPositiveDefinite", ""),
    e("E008-missing-turn", "MissingTurn", ""),
    e("E009-turn-too-short", "TurnTooShort", ""),
    e("E010-incomplete-turn", "IncompleteTurn", ""),
    e("E011-label-count", "LabelCount", ""),
    e("E012-not-converged", "NotConverged", ""),
    e("E013-axes-inconsistent", "AxesInconsistent", ""),
    e("E014-length-mismatch", "LengthMismatch", ""),
    e("E015-not-static", "NotStatic", ""),
    e("E016-gravity-not-varied", "GravityNotVaried", ""),
    e("E017-saturated", "Saturated", ""),
    e("E018-too-few-poses", "TooFewPoses", ""),
    e(
        "E019-identical-samples",
        "DataCondition",
        "are the same reading",
    ),
    e("E020-overflow", "DataCondition", "fourth powers overflow"),
    e(
        "E021-vertical-sign-disagrees",
        "DataCondition",
        "disagree on the sign of the vertical",
    ),
    e("E022-singular-correction", "DataCondition", "singular"),
    e(
        "E023-still-recording",
        "DataCondition",
        "the samples cover too few directions",
    ),
    e(
        "E024-gyro-unit-contradicted",
        "DataCondition",
        "the gyro unit is declared",
    ),
    e(
        "E025-registers-mirrored",
        "Conventions",
        "the correction is mirrored",
    ),
    e("E026-signs-not-settled", "Conventions", ""),
    e("E029-data-condition", "DataCondition", ""),
    e("E030-interrupted", "Interrupted", ""),
    e("E031-invalid-argument", "InvalidArgument", ""),
    e("E101-csv-no-data-rows", "NoDataRows", ""),
    e("E102-csv-no-header", "NoHeader", ""),
    e("E103-csv-missing-columns", "MissingColumns", ""),
    e("E104-csv-duplicate-column", "DuplicateColumn", ""),
    e("E105-csv-bad-number", "BadNumber", ""),
    e("E106-csv-bad-turn", "BadTurn", ""),
    e("E107-csv-non-finite-mag", "NonFiniteMag", ""),
    e("E108-csv-ragged-row", "RaggedRow", ""),
    e("E109-csv-unreadable", "Csv", ""),
    e("E110-csv-not-utf8", "NotUtf8", ""),
    e("E201-log-not-a-log", "NotALog", ""),
    e("E202-log-truncated-header", "TruncatedHeader", ""),
    e("E203-log-unsupported-version", "UnsupportedVersion", ""),
    e("E204-log-no-records", "NoRecords", ""),
    e("E205-ulog-bad-header", "BadHeader", "ULog"),
    e("E206-log-bad-header", "BadHeader", ""),
    e("E207-log-unknown-layout", "UnknownLayout", ""),
    e("E208-log-disk-full", "DiskFull", ""),
    e("E301-document-schema", "Schema", ""),
    e("E302-document-json", "Json", ""),
    e("E303-register-out-of-range", "OutOfRange", ""),
    e("E304-register-bad-scale", "BadScale", ""),
    e("E401-flight-not-dataflash", "NotDataFlash", ""),
    e("E402-flight-bad-format", "BadFormat", ""),
    e("E403-flight-missing-column", "MissingColumn", ""),
    e("E404-flight-no-compass", "NoCompass", ""),
    e("E405-flight-no-such-compass", "NoSuchCompass", ""),
    e("E406-flight-no-usable-compass", "NoUsableCompass", ""),
    e("E407-flight-missing-parameter", "MissingParameter", ""),
    e("E408-flight-bad-parameter", "BadParameter", ""),
    e("E409-flight-offset-mismatch", "OffsetMismatch", ""),
    e("E410-flight-unexpected-unit", "UnexpectedUnit", ""),
    e("E411-flight-truncated", "Truncated", ""),
    e("E412-flight-no-calibration", "NoCalibration", ""),
    e("E413-flight-short-message", "ShortMessage", ""),
    e("E414-flight-unknown-topic", "UnknownTopic", ""),
    e("E501-device-no-bus-pirate", "NoBusPirate", ""),
    e("E502-device-refused", "Refused", ""),
    e("E503-device-timeout", "Timeout", ""),
    e("E504-device-desync", "Desync", ""),
    e("E505-device-noisy", "Noisy", ""),
    e("E506-device-disconnected", "Disconnected", ""),
    e("E507-device-no-magnetometer", "NoMagnetometer", ""),
    e("E508-device-unknown-product", "UnknownProduct", ""),
    e("E509-device-verify-mismatch", "VerifyMismatch", ""),
    e("E510-device-flash-failed", "FlashFailed", ""),
    e(
        "E511-device-flash-counter-unchanged",
        "FlashCounterUnchanged",
        "",
    ),
    e("E601-export-mirrored", "Mirrored", ""),
    e("E901-not-found", "Open", "No such file"),
    e("E902-is-a-directory", "Open", "Is a directory"),
    e("E903-cannot-open", "Open", ""),
    e("E904-read-error", "Io", ""),
    e("E904-read-error", "Read", ""),
    e("E905-unknown-format", "UnknownFormat", ""),
    e("E906-unsupported-format", "UnsupportedFormat", ""),
    e("E907-usage", "Usage", ""),
    e("E908-internal", "Panic", ""),
    e("E908-internal", "InternalError", ""),
];

/// The code of an error whose variant is `kind` and whose message is
/// `message` ([`ERROR_CODES`]; [`UNCLASSIFIED_ERROR`] when no rule knows
/// it).
pub fn error_code(kind: &str, message: &str) -> &'static str {
    ERROR_CODES
        .iter()
        .find(|r| r.kind == kind && message.contains(r.fragment))
        .map_or(UNCLASSIFIED_ERROR, |r| r.code)
}

/// The name of the innermost variant in an error's `Debug` text, looking
/// through the wrapper variants in `wrappers` (`Csv(NoHeader)` with
/// wrapper `Csv` gives `NoHeader`; `Open { .. }` gives `Open`).
pub fn variant_name<'a>(debug: &'a str, wrappers: &[&str]) -> &'a str {
    let mut s = debug;
    loop {
        let end = s
            .find(|c: char| !(c.is_ascii_alphanumeric() || c == '_'))
            .unwrap_or(s.len());
        let (name, rest) = s.split_at(end);
        match rest.strip_prefix('(') {
            Some(inner)
                if wrappers.contains(&name)
                    && inner.starts_with(|c: char| c.is_ascii_uppercase()) =>
            {
                s = inner;
            }
            _ => return name,
        }
    }
}

impl crate::Error {
    /// The error's stable code ([`ERROR_CODES`]).
    pub fn code(&self) -> &'static str {
        let debug = format!("{self:?}");
        error_code(variant_name(&debug, &[]), &self.to_string())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Error;

    #[test]
    fn every_code_is_well_formed_and_unique_per_meaning() {
        let mut seen = std::collections::HashMap::new();
        for r in ERROR_CODES {
            assert!(
                r.code.starts_with('E') && r.code.as_bytes()[4] == b'-',
                "{}",
                r.code
            );
            if let Some(prev) = seen.insert(&r.code[..4], r.code) {
                assert_eq!(prev, r.code, "two codes share a number");
            }
        }
        for r in WARNING_CODES {
            assert!(
                r.code.starts_with('W') && r.code.as_bytes()[4] == b'-',
                "{}",
                r.code
            );
            assert!(seen.insert(&r.code[..4], r.code).is_none(), "{}", r.code);
        }
    }

    #[test]
    fn core_errors_have_their_codes() {
        assert_eq!(
            Error::TooFewSamples {
                got: 1,
                need: 9,
                what: "a calibration"
            }
            .code(),
            "E001-too-few-samples"
        );
        assert_eq!(
            Error::DataCondition("all 20 samples are the same reading (0, 0, 0)".into()).code(),
            "E019-identical-samples"
        );
        assert_eq!(
            Error::DataCondition("other".into()).code(),
            "E029-data-condition"
        );
        assert_eq!(
            Error::InvalidArgument("x".into()).code(),
            "E031-invalid-argument"
        );
        assert_eq!(Error::Interrupted.code(), "E030-interrupted");
        assert_eq!(
            Error::Saturated {
                component: crate::Axis::X,
                value: 1.0,
                count: 3
            }
            .code(),
            "E017-saturated"
        );
    }

    #[test]
    fn variant_names_look_through_wrappers_only() {
        assert_eq!(variant_name("Csv(NoHeader)", &["Csv"]), "NoHeader");
        assert_eq!(variant_name("Log(Io(Os { code: 2 }))", &["Log"]), "Io");
        assert_eq!(variant_name("Open { path: \"x\" }", &["Csv"]), "Open");
        assert_eq!(
            variant_name("InvalidArgument(\"x\")", &["InvalidArgument"]),
            "InvalidArgument"
        );
        assert_eq!(variant_name("Interrupted", &[]), "Interrupted");
    }

    #[test]
    fn warnings_are_classified_and_unknown_ones_tolerated() {
        let w = Warning::classify("auto: fell back to 'full'");
        assert_eq!((w.code, w.severity), ("W004-auto-fallback", Severity::Info));
        let w = Warning::classify("a brand-new warning");
        assert_eq!(
            (w.code, w.severity),
            (UNCLASSIFIED_WARNING, Severity::Warning)
        );
        assert_eq!(w.message, "a brand-new warning");
        #[cfg(feature = "serde")]
        {
            let j = serde_json::to_value(Warning::classify("x")).unwrap();
            assert_eq!(j["severity"], "warning");
        }
    }
}
