//! Where the samples came from, the optional channels' holes, and turn
//! labels given in part.
//!
//! - [`Origin`] tells the methods what kind of input the samples came from
//!   (a CSV, a log.bin, a flight log, arrays) and where each sample sits in
//!   it, so that every message names a sample in the input's own terms
//!   (a CSV's 1-based file line, a log.bin's record) and gives advice that
//!   fits it (no CSV column for a log.bin).
//! - A non-finite accelerometer or gyro value takes that sample out of the
//!   steps that use that channel only (the near-static selection, the turn
//!   detection, the gyro check), with one warning naming the samples
//!   ([`nonfinite_warnings`]); the magnetometer must be finite everywhere.
//! - Turn labels: a label column that is empty everywhere means "detect
//!   the turns"; turns labelled in part keep their labels and the missing
//!   turns are detected ([`merge_labels`]).

use crate::error::Error;
use crate::geometry::Axis;
use crate::methods::Input;
use crate::quality::DetectedTurn;

/// The kind of input the samples came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum InputKind {
    /// Arrays handed to the library (no file).
    #[default]
    Arrays,
    /// A CSV file (positions are 1-based file lines).
    Csv,
    /// A magcal log.bin (positions are record numbers).
    LogBin,
    /// An ArduPilot or PX4 flight log (positions are sample numbers).
    FlightLog,
}

impl InputKind {
    /// What one position is called: `"line"`, `"record"`, `"sample"`.
    pub fn position_name(self) -> &'static str {
        match self {
            InputKind::Csv => "line",
            InputKind::LogBin => "record",
            InputKind::FlightLog | InputKind::Arrays => "sample",
        }
    }

    /// The input's name for messages.
    pub fn name(self) -> &'static str {
        match self {
            InputKind::Arrays => "the input",
            InputKind::Csv => "the CSV",
            InputKind::LogBin => "the log.bin",
            InputKind::FlightLog => "the flight log",
        }
    }
}

/// Where the samples came from ([`Input::origin`]).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Origin<'a> {
    /// The kind of input.
    pub kind: InputKind,
    /// Each sample's position in it (a CSV's 1-based file line, a
    /// log.bin's record number); `None`: 0-based sample indices.
    pub positions: Option<&'a [u64]>,
}

/// Positions listed in full in a message; more are abbreviated.
pub const LISTED: usize = 8;

impl Origin<'_> {
    /// `"lines 12, 13 and 40"`, `"record 5"`, `"samples 3 and 4 (0-based)"`
    /// for the samples `idx` (abbreviated past [`LISTED`]).
    ///
    /// # Examples
    /// ```
    /// use magcal_core::methods::channels::{InputKind, Origin};
    /// let lines = [2, 3, 5, 9];
    /// let o = Origin { kind: InputKind::Csv, positions: Some(&lines) };
    /// assert_eq!(o.name_samples(&[0, 1, 3]), "lines 2, 3 and 9");
    /// assert_eq!(Origin::default().name_samples(&[4]), "sample 4 (0-based)");
    /// ```
    pub fn name_samples(&self, idx: &[usize]) -> String {
        let word = self.kind.position_name();
        let mut names: Vec<String> = idx
            .iter()
            .take(LISTED)
            .map(|&i| match self.positions.and_then(|p| p.get(i)) {
                Some(p) => p.to_string(),
                None => i.to_string(),
            })
            .collect();
        let more = idx.len().saturating_sub(LISTED);
        let list = match names.len() {
            0 => String::new(),
            1 => names.remove(0),
            _ if more > 0 => format!("{} and {more} more", names.join(", ")),
            _ => {
                let last = names.pop().unwrap_or_default();
                format!("{} and {last}", names.join(", "))
            }
        };
        let word = if self.positions.is_none() {
            "sample"
        } else {
            word
        };
        let plural = if idx.len() > 1 { "s" } else { "" };
        let based = if self.positions.is_none() {
            " (0-based)"
        } else {
            ""
        };
        format!("{word}{plural} {list}{based}")
    }
}

/// The samples whose `channel` holds a NaN or an infinity.
pub fn nonfinite(channel: &[[f64; 3]]) -> Vec<usize> {
    channel
        .iter()
        .enumerate()
        .filter(|(_, v)| v.iter().any(|x| !x.is_finite()))
        .map(|(i, _)| i)
        .collect()
}

/// One warning per optional channel (accelerometer, gyro, time stamps)
/// that is not finite somewhere, naming the samples it leaves out.
pub fn nonfinite_warnings(input: &Input<'_>) -> Vec<String> {
    let origin = input.origin;
    let mut out = Vec::new();
    let time_bad: Option<Vec<usize>> = input.time.map(|t| {
        t.iter()
            .enumerate()
            .filter(|(_, v)| !v.is_finite())
            .map(|(i, _)| i)
            .collect()
    });
    let chans = [
        (
            "accelerometer",
            "ax, ay, az",
            input.accel.map(nonfinite),
            "the near-static selection and the turn detection",
        ),
        (
            "gyro",
            "gx, gy, gz",
            input.gyro.map(nonfinite),
            "the gyro check, the rate test and the turn detection",
        ),
        ("time stamp", "t", time_bad, "the gyro check"),
    ];
    for (what, cols, bad, steps) in chans {
        let Some(bad) = bad else { continue };
        if bad.is_empty() {
            continue;
        }
        let cols = if origin.kind == InputKind::Csv {
            format!(" (columns {cols})")
        } else {
            String::new()
        };
        out.push(format!(
            "the {what}{cols} is not a finite number at {} ({} of {} samples): those samples are left out of {steps} only",
            origin.name_samples(&bad),
            bad.len(),
            input.mag.len()
        ));
    }
    out
}

/// The magnetometer's first non-finite value, in the input's terms.
pub(crate) fn nonfinite_mag(input: &Input<'_>) -> Option<Error> {
    let (index, value) = input
        .mag
        .iter()
        .enumerate()
        .find_map(|(i, x)| x.iter().find(|v| !v.is_finite()).map(|v| (i, *v)))?;
    if input.origin.positions.is_none() {
        return Some(Error::NonFiniteSample { index, value });
    }
    Some(Error::DataCondition(format!(
        "the magnetometer reading at {} is not finite ({value}): repair or remove it and run again",
        input.origin.name_samples(&[index])
    )))
}

/// `true` when labels are given but none is set (an empty `turn` column).
pub fn all_unlabelled(turns: &[Option<Axis>]) -> bool {
    turns.iter().all(Option::is_none)
}

/// The axes labelled at least once.
pub fn labelled_axes(turns: &[Option<Axis>]) -> Vec<Axis> {
    Axis::ALL
        .into_iter()
        .filter(|a| turns.contains(&Some(*a)))
        .collect()
}

/// Given labels plus the detected turns of the axes the labels lack, each
/// detected turn only where no sample is labelled. Returns the labels and
/// the detected turns used.
pub fn merge_labels(
    given: &[Option<Axis>],
    detected: &[DetectedTurn],
) -> (Vec<Option<Axis>>, Vec<DetectedTurn>) {
    let have = labelled_axes(given);
    let mut labels = given.to_vec();
    let mut used = Vec::new();
    for t in detected {
        if have.contains(&t.axis) {
            continue;
        }
        let end = t.end.min(labels.len());
        let start = t.start.min(end);
        if labels[start..end].iter().any(Option::is_some) {
            continue;
        }
        for l in &mut labels[start..end] {
            *l = Some(t.axis);
        }
        used.push(t.clone());
    }
    (labels, used)
}

/// A refusal reworded in the input's own terms: turns that are missing
/// from a log.bin or a flight log were searched for, not labelled, so
/// the advice is to record them, not to label a column.
pub(crate) fn in_input_terms(err: Error, kind: InputKind, detected: bool) -> Error {
    let file = matches!(kind, InputKind::LogBin | InputKind::FlightLog);
    match err {
        Error::MissingTurn { axis } if file || detected => Error::DataCondition(format!(
            "{} holds no full turn about body {axis} (the turn detection found none): record one full turn with the body {axis} axis held vertical",
            kind.name()
        )),
        Error::InvalidArgument(m) if file && m.contains("needs accelerometer columns") => {
            Error::InvalidArgument(format!(
                "method 'accel' needs an accelerometer, and {} holds none",
                kind.name()
            ))
        }
        e => e,
    }
}
