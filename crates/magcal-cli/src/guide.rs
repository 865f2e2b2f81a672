//! Following the three-turn protocol from the accelerometer and gyro:
//! which body axis is vertical, how far the current turn has gone, which
//! turns are complete, how much of the sphere the magnetometer has seen.
//!
//! The same [`TurnTracker`] drives the live guide of `magcal capture` and
//! labels the turns of a `log.bin` for `magcal calibrate`:
//!
//! - A body axis is **vertical** when the accelerometer (the specific
//!   force, pointing up at rest) lies within [`ENTER_VERTICAL_DEG`] of it;
//!   it stays vertical until it leaves [`LEAVE_VERTICAL_DEG`] (hysteresis).
//!   The axis points *down* when its accelerometer component is negative.
//! - A **segment** is a run of samples with the same axis vertical,
//!   pointing the same way. Its turn angle is the gyro's rate about that
//!   axis integrated over the host time stamps.
//! - A segment is a **complete turn** once it has turned
//!   [`COMPLETE_TURN_DEG`]. For labelling, each axis keeps its best
//!   segment: the one that turned most (or, without a gyro, the longest);
//!   the calibration itself still checks that the turn is a full
//!   revolution.

use magcal_core::Axis;
use nalgebra::Vector3;

/// An axis becomes vertical within this angle of the accelerometer.
pub const ENTER_VERTICAL_DEG: f64 = 15.0;
/// … and stops being vertical beyond this angle.
pub const LEAVE_VERTICAL_DEG: f64 = 25.0;
/// A segment that turned this far counts as a complete turn.
pub const COMPLETE_TURN_DEG: f64 = 345.0;
/// A time step longer than this (a gap in the data) is integrated as this.
pub const MAX_STEP_S: f64 = 0.25;
/// Segments shorter than this are ignored for labelling.
pub const MIN_SEGMENT_SAMPLES: usize = 12;

/// A run of samples with one body axis vertical.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Segment {
    /// The vertical body axis.
    pub axis: Axis,
    /// Whether it points down.
    pub down: bool,
    /// Index of the first sample.
    pub start: usize,
    /// One past the last sample.
    pub end: usize,
    /// Signed turn angle about the axis, degrees (`None` without gyro).
    pub angle_deg: Option<f64>,
}

impl Segment {
    /// Number of samples.
    pub fn len(&self) -> usize {
        self.end - self.start
    }

    /// Whether it holds no sample.
    pub fn is_empty(&self) -> bool {
        self.end == self.start
    }

    /// Whether it turned [`COMPLETE_TURN_DEG`].
    pub fn is_complete(&self) -> bool {
        self.angle_deg.is_some_and(|a| a.abs() >= COMPLETE_TURN_DEG)
    }

    fn score(&self) -> (f64, usize) {
        (self.angle_deg.map_or(0.0, f64::abs), self.len())
    }
}

/// Follows the protocol sample by sample, in constant memory.
///
/// # Examples
/// ```
/// use magcal_cli::guide::TurnTracker;
/// use magcal_core::simulate::{simulate, SimConfig};
/// let sim = simulate(&SimConfig::paper_protocol(1)).unwrap();
/// let mut t = TurnTracker::new();
/// for i in 0..sim.len() {
///     t.push(sim.time[i], Some(sim.accel[i]), Some(sim.gyro[i]));
/// }
/// assert_eq!(t.complete(), [true, true, true]); // x, y, z
/// assert_eq!(t.labels(sim.len()), sim.turns);
/// ```
#[derive(Debug, Clone, Default)]
pub struct TurnTracker {
    n: usize,
    last_t: Option<f64>,
    current: Option<Segment>,
    best: [Option<Segment>; 3],
}

impl TurnTracker {
    /// A tracker that has seen nothing.
    pub fn new() -> Self {
        Self::default()
    }

    /// Samples seen.
    pub fn len(&self) -> usize {
        self.n
    }

    /// Whether no sample has been seen.
    pub fn is_empty(&self) -> bool {
        self.n == 0
    }

    /// The vertical axis of an accelerometer reading, if any, and whether
    /// it points down; `current` gives the hysteresis.
    fn vertical(a: &[f64; 3], current: Option<(Axis, bool)>) -> Option<(Axis, bool)> {
        let v = Vector3::from(*a);
        let n = v.norm();
        if !(n > 0.0) || !n.is_finite() {
            return None;
        }
        if let Some((axis, down)) = current {
            let c = v[axis.index()] / n;
            let c = if down { -c } else { c };
            if c >= LEAVE_VERTICAL_DEG.to_radians().cos() {
                return Some((axis, down));
            }
        }
        let k = v.iamax();
        let c = v[k].abs() / n;
        if c >= ENTER_VERTICAL_DEG.to_radians().cos() {
            Axis::from_index(k).map(|axis| (axis, v[k] < 0.0))
        } else {
            None
        }
    }

    fn close_current(&mut self) {
        if let Some(seg) = self.current.take()
            && seg.len() >= MIN_SEGMENT_SAMPLES
        {
            let slot = &mut self.best[seg.axis.index()];
            if slot.is_none_or(|b| seg.score() > b.score()) {
                *slot = Some(seg);
            }
        }
    }

    /// Takes one sample: host time (seconds), accelerometer (any unit),
    /// gyro (rad/s).
    pub fn push(&mut self, t_s: f64, accel: Option<[f64; 3]>, gyro_rad_s: Option<[f64; 3]>) {
        let i = self.n;
        self.n += 1;
        let dt = match self.last_t {
            Some(p) if t_s.is_finite() && t_s >= p => (t_s - p).min(MAX_STEP_S),
            _ => 0.0,
        };
        if t_s.is_finite() {
            self.last_t = Some(t_s);
        }
        let cur = self.current.map(|s| (s.axis, s.down));
        let vertical = accel.and_then(|a| Self::vertical(&a, cur));
        if vertical != cur {
            self.close_current();
            self.current = vertical.map(|(axis, down)| Segment {
                axis,
                down,
                start: i,
                end: i,
                angle_deg: gyro_rad_s.map(|_| 0.0),
            });
        }
        if let Some(seg) = self.current.as_mut() {
            seg.end = i + 1;
            if seg.end - seg.start > 1 {
                match (seg.angle_deg.as_mut(), gyro_rad_s) {
                    (Some(a), Some(g)) if g[seg.axis.index()].is_finite() => {
                        *a += g[seg.axis.index()].to_degrees() * dt;
                    }
                    (Some(_), None) => seg.angle_deg = None,
                    _ => {}
                }
            }
        }
    }

    /// The segment in progress.
    pub fn current(&self) -> Option<&Segment> {
        self.current.as_ref()
    }

    /// The best segment of each axis (x, y, z), the current one included.
    pub fn best(&self) -> [Option<Segment>; 3] {
        let mut best = self.best;
        if let Some(seg) = self.current
            && seg.len() >= MIN_SEGMENT_SAMPLES
        {
            let slot = &mut best[seg.axis.index()];
            if slot.is_none_or(|b| seg.score() > b.score()) {
                *slot = Some(seg);
            }
        }
        best
    }

    /// Whether a complete turn about x, y and z has been seen.
    pub fn complete(&self) -> [bool; 3] {
        self.best().map(|s| s.is_some_and(|s| s.is_complete()))
    }

    /// Turn labels for the `n` samples pushed: each axis's best segment
    /// labelled with its axis, everything else `None`.
    pub fn labels(&self, n: usize) -> Vec<Option<Axis>> {
        let mut out = vec![None; n];
        for seg in self.best().into_iter().flatten() {
            for l in out.iter_mut().take(seg.end.min(n)).skip(seg.start) {
                *l = Some(seg.axis);
            }
        }
        out
    }

    /// A one-line status: the vertical axis, the current turn's angle, the
    /// complete turns, e.g. `"vertical +z (down) turned 212° | turns: z ✓ y · x ·"`.
    pub fn status_line(&self) -> String {
        let now = match self.current {
            Some(s) => {
                let dir = if s.down { "down" } else { "up" };
                let angle = s.angle_deg.map_or_else(
                    || "no gyro".to_string(),
                    |a| format!("turned {:.0}°", a.abs()),
                );
                format!("vertical {} ({dir}) {angle}", s.axis)
            }
            None => "no axis vertical".to_string(),
        };
        let done = self.complete();
        let marks: Vec<String> = [Axis::Z, Axis::Y, Axis::X]
            .iter()
            .map(|a| format!("{a} {}", if done[a.index()] { "✓" } else { "·" }))
            .collect();
        format!("{now} | turns: {}", marks.join(" "))
    }
}

/// Sphere coverage of the magnetometer during a capture, in constant
/// memory: keeps every k-th sample (k doubling as needed, at most
/// [`Coverage::CAPACITY`] kept) and measures the directions from the
/// midrange centre of what it saw.
#[derive(Debug, Clone, Default)]
pub struct Coverage {
    kept: Vec<[f64; 3]>,
    stride: usize,
    seen: usize,
    min: [f64; 3],
    max: [f64; 3],
}

impl Coverage {
    /// Most samples kept.
    pub const CAPACITY: usize = 4096;

    /// Nothing seen yet.
    pub fn new() -> Self {
        Coverage {
            stride: 1,
            min: [f64::INFINITY; 3],
            max: [f64::NEG_INFINITY; 3],
            ..Coverage::default()
        }
    }

    /// Takes one magnetometer sample.
    pub fn push(&mut self, m: [f64; 3]) {
        if m.iter().any(|v| !v.is_finite()) {
            return;
        }
        for (k, v) in m.iter().enumerate() {
            self.min[k] = self.min[k].min(*v);
            self.max[k] = self.max[k].max(*v);
        }
        if self.seen % self.stride.max(1) == 0 {
            if self.kept.len() >= Self::CAPACITY {
                let mut i = 0;
                self.kept.retain(|_| {
                    i += 1;
                    i % 2 == 1
                });
                self.stride = self.stride.max(1) * 2;
            }
            self.kept.push(m);
        }
        self.seen += 1;
    }

    /// The midrange centre of every sample seen (`None` before the first).
    pub fn centre(&self) -> Option<[f64; 3]> {
        (self.seen > 0).then(|| [0, 1, 2].map(|k| 0.5 * (self.min[k] + self.max[k])))
    }

    /// The samples kept (every k-th one, at most [`Coverage::CAPACITY`]).
    pub fn kept(&self) -> &[[f64; 3]] {
        &self.kept
    }

    /// Fraction of the 96 equal-area direction bins hit (0 to 1).
    pub fn fraction(&self) -> f64 {
        if self.kept.is_empty() {
            return 0.0;
        }
        let c = Vector3::from([0, 1, 2].map(|k| 0.5 * (self.min[k] + self.max[k])));
        magcal_core::coverage::coverage(self.kept.iter().map(|m| Vector3::from(*m) - c)).fraction
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use magcal_core::simulate::{SimConfig, simulate};

    #[test]
    fn follows_the_simulated_protocol() {
        let sim = simulate(&SimConfig::paper_protocol(4)).unwrap();
        let mut t = TurnTracker::new();
        let mut seen_z_progress = false;
        for i in 0..sim.len() {
            t.push(sim.time[i], Some(sim.accel[i]), Some(sim.gyro[i]));
            if i == 360 {
                let s = t.current().unwrap();
                assert_eq!((s.axis, s.down), (Axis::Z, true));
                let a = s.angle_deg.unwrap().abs();
                assert!((120.0..240.0).contains(&a), "{a}");
                assert!(t.status_line().starts_with("vertical z (down) turned"));
                assert!(t.status_line().ends_with("turns: z · y · x ·"));
                seen_z_progress = true;
            }
        }
        assert!(seen_z_progress);
        assert_eq!(t.complete(), [true; 3]);
        assert!(
            t.status_line().ends_with("turns: z ✓ y ✓ x ✓"),
            "{}",
            t.status_line()
        );
        assert_eq!(t.labels(sim.len()), sim.turns);
        for s in t.best().into_iter().flatten() {
            let a = s.angle_deg.unwrap().abs();
            assert!((355.0..365.0).contains(&a), "{a}");
        }
    }

    #[test]
    fn without_gyro_the_longest_segment_wins() {
        let mut t = TurnTracker::new();
        let down_z = [0.0, 0.0, -1.0];
        for i in 0..20 {
            t.push(i as f64, Some(down_z), None);
        }
        for i in 20..25 {
            t.push(i as f64, Some([1.0, 1.0, 0.0]), None);
        }
        for i in 25..75 {
            t.push(i as f64, Some(down_z), None);
        }
        let l = t.labels(75);
        assert!(l[..20].iter().all(Option::is_none));
        assert!(l[25..].iter().all(|a| *a == Some(Axis::Z)));
        assert_eq!(t.complete(), [false; 3]);
        assert!(t.status_line().contains("no gyro"));
    }

    #[test]
    fn hysteresis_keeps_a_tilted_axis() {
        let mut t = TurnTracker::new();
        t.push(0.0, Some([0.0, 0.0, -1.0]), None);
        let tilt = 20f64.to_radians();
        t.push(0.1, Some([tilt.sin(), 0.0, -tilt.cos()]), None);
        assert_eq!(t.current().unwrap().len(), 2);
        // not vertical enough to start a segment
        let mut u = TurnTracker::new();
        u.push(0.0, Some([tilt.sin(), 0.0, -tilt.cos()]), None);
        assert!(u.current().is_none());
        u.push(0.1, Some([f64::NAN, 0.0, 0.0]), None);
        u.push(0.2, None, None);
        assert!(u.current().is_none());
    }

    #[test]
    fn coverage_stays_bounded() {
        let mut c = Coverage::new();
        for i in 0..100_000 {
            let t = i as f64 * 0.001;
            c.push([t.cos(), t.sin(), 0.1 * (7.0 * t).sin()]);
        }
        assert!(c.kept.len() <= Coverage::CAPACITY);
        let f = c.fraction();
        assert!(f > 0.2 && f < 0.5, "{f}");
    }
}
