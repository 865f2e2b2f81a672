//! What the live guide of `magcal capture` shows, computed from the
//! samples — pure state and arithmetic, no terminal: [`GuideStats`]
//! accumulates per sample what the [`TurnTracker`] and [`Coverage`] do not
//! keep, [`View::new`] turns one snapshot into the numbers and sentences
//! shown, [`View::plain_line`] is the fallback for a stderr that is not a
//! terminal, and `guide_tui` draws the same [`View`] with ratatui.
//!
//! - **The step.** For a turn method (`paper`, `full`, `mle`) the three
//!   turns of the protocol in the order z, y, x: "turn 2 of 3: hold body y
//!   vertical and turn it through a full circle". For `accel` — what `auto`
//!   runs when the device has an accelerometer, always the case on the
//!   ADIS16480 — there are no turns to hold: the guide says so and asks for
//!   varied, slow motion instead.
//! - **Level enough.** A turn method assumes the held axis is exactly
//!   vertical; a tilt `τ` leaks the vertical field into the horizontal, a
//!   heading error of about `τ · tan I` (docs/accuracy.md: 0.3° costs about
//!   0.6° at I = 71°). The held axis is level enough when that is at most
//!   [`LEVEL_BUDGET_DEG`]: `τ ≤ LEVEL_BUDGET_DEG / tan I`, with I estimated
//!   from the samples (the angle between the field, around the centre of a
//!   sphere fitted to it, and the accelerometer), [`DEFAULT_INCLINATION_DEG`] until there
//!   are enough. `accel` measures the vertical per sample and has no such
//!   limit: the tilt is shown for information only.
//! - **What is missing**: the turns not yet complete (turn methods), the
//!   principal field directions no sample came within 30° of
//!   ([`magcal_core::coverage`]), and for `accel` the accelerometer's needs
//!   (static samples, gravity along enough body directions — the same
//!   thresholds as the method's `NotStatic` and `GravityNotVaried`).
//!
//! Whether the recording will calibrate is not guessed here: the capture
//! ends by running the calibration itself (`crate::verdict`).

use magcal_core::{Axis, Method};
use nalgebra::{Matrix3, Vector3};

use crate::guide::{COMPLETE_TURN_DEG, Coverage, TurnTracker};

/// The heading error (degrees) a turn method may lose to the tilt of the
/// held axis: the "level enough" threshold is `LEVEL_BUDGET_DEG / tan I`.
pub const LEVEL_BUDGET_DEG: f64 = 0.5;

/// The inclination assumed for the level threshold until the samples give
/// one, degrees.
pub const DEFAULT_INCLINATION_DEG: f64 = 60.0;

/// Samples of (field, accelerometer) pairs the inclination estimate needs.
pub const MIN_INCLINATION_PAIRS: usize = 50;

/// Static samples the `accel` method needs at least (its `NotStatic`).
pub const MIN_STATIC: u64 = 20;

/// The gravity spread `sqrt(λmin / λmax)` of the static accelerometer
/// directions the `accel` method needs at least (its `GravityNotVaried`).
pub const MIN_GRAVITY_SPREAD: f64 = 0.05;

/// A sample counts as static for the guide when `| |a| − 1 g |` is below
/// this fraction (the `accel` method's default tolerance) …
pub const STATIC_ACCEL_TOLERANCE: f64 = 0.05;
/// … and the gyro rate below this, rad/s.
pub const STATIC_GYRO_RATE: f64 = 2.0;

/// Most (field, accelerometer) pairs kept for the inclination estimate.
const PAIRS_CAPACITY: usize = 1024;

/// The level threshold of a turn method at inclination `inclination_deg`:
/// `LEVEL_BUDGET_DEG / tan I`, degrees (I clamped to 5°–85°).
///
/// # Examples
/// ```
/// use magcal_cli::guide_view::level_limit_deg;
/// assert!((level_limit_deg(45.0) - 0.5).abs() < 1e-9);
/// assert!((level_limit_deg(71.0) - 0.172).abs() < 1e-3);
/// ```
pub fn level_limit_deg(inclination_deg: f64) -> f64 {
    let i = inclination_deg.abs().clamp(5.0, 85.0).to_radians();
    (LEVEL_BUDGET_DEG.to_radians() / i.tan()).to_degrees()
}

/// Which method the capture is for, and what that method needs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Plan {
    /// The method asked for (`--method`).
    pub method: Method,
    /// The method that will run: `auto` is `accel` when there is an
    /// accelerometer.
    pub effective: Method,
}

impl Plan {
    /// The plan for `method` on a device with (or without) an
    /// accelerometer.
    pub fn new(method: Method, has_accel: bool) -> Plan {
        let effective = match method {
            Method::Auto if has_accel => Method::Accel,
            m => m,
        };
        Plan { method, effective }
    }

    /// Whether the method needs the three vertical turns.
    pub fn needs_turns(&self) -> bool {
        matches!(self.effective, Method::Paper | Method::Full | Method::Mle)
    }

    /// Whether the method uses the accelerometer's vertical per sample.
    pub fn uses_accel(&self) -> bool {
        self.effective == Method::Accel
    }

    /// `"accel"`, or `"auto (accel: the device has an accelerometer)"`.
    pub fn describe(&self) -> String {
        if self.method == self.effective {
            self.method.as_str().to_string()
        } else {
            format!(
                "{} → {} (the device has an accelerometer)",
                self.method.as_str(),
                self.effective.as_str()
            )
        }
    }
}

/// What the guide accumulates per sample beyond the tracker and the
/// coverage, in constant memory.
#[derive(Debug, Clone)]
pub struct GuideStats {
    last_accel: Option<[f64; 3]>,
    static_n: u64,
    scatter: Matrix3<f64>,
    overruns: u64,
    pairs: Vec<([f64; 3], [f64; 3])>,
    pair_stride: usize,
    seen: usize,
}

impl Default for GuideStats {
    fn default() -> Self {
        GuideStats {
            last_accel: None,
            static_n: 0,
            scatter: Matrix3::zeros(),
            overruns: 0,
            pairs: Vec::new(),
            pair_stride: 1,
            seen: 0,
        }
    }
}

impl GuideStats {
    /// Nothing seen.
    pub fn new() -> Self {
        Self::default()
    }

    /// Takes one sample: magnetometer, accelerometer (g, or any unit with
    /// 1 at rest), gyro (rad/s), and whether the device flagged an overrun
    /// (ADIS16480 SYS_E_FLAG bit 7: samples were lost before this one).
    pub fn push(
        &mut self,
        mag: [f64; 3],
        accel: Option<[f64; 3]>,
        gyro: Option<[f64; 3]>,
        overrun: bool,
    ) {
        if overrun {
            self.overruns += 1;
        }
        let Some(a) = accel.filter(|a| a.iter().all(|v| v.is_finite())) else {
            return;
        };
        self.last_accel = Some(a);
        let av = Vector3::from(a);
        let n = av.norm();
        let slow = gyro.is_none_or(|g| Vector3::from(g).norm() <= STATIC_GYRO_RATE);
        if (n - 1.0).abs() <= STATIC_ACCEL_TOLERANCE && slow {
            self.static_n += 1;
            let d = av / n;
            self.scatter += d * d.transpose();
        }
        if mag.iter().all(|v| v.is_finite()) {
            if self.seen % self.pair_stride == 0 {
                if self.pairs.len() >= PAIRS_CAPACITY {
                    let mut i = 0;
                    self.pairs.retain(|_| {
                        i += 1;
                        i % 2 == 1
                    });
                    self.pair_stride *= 2;
                }
                self.pairs.push((mag, a));
            }
            self.seen += 1;
        }
    }

    /// The latest accelerometer reading.
    pub fn last_accel(&self) -> Option<[f64; 3]> {
        self.last_accel
    }

    /// Static samples seen (for `accel`).
    pub fn static_samples(&self) -> u64 {
        self.static_n
    }

    /// Samples the device flagged as following an overrun.
    pub fn overruns(&self) -> u64 {
        self.overruns
    }

    /// `sqrt(λmin / λmax)` of the scatter of the static gravity directions
    /// (0: gravity seen along one direction only; the `accel` method needs
    /// [`MIN_GRAVITY_SPREAD`]).
    pub fn gravity_spread(&self) -> f64 {
        if self.static_n == 0 {
            return 0.0;
        }
        let ev = nalgebra::SymmetricEigen::new(self.scatter).eigenvalues;
        let max = ev.max();
        if max > 0.0 {
            (ev.min().max(0.0) / max).sqrt()
        } else {
            0.0
        }
    }

    /// The centre of the sphere fitted to the kept field samples (linear
    /// least squares, `|m − c|² = r²`), `None` while the samples do not
    /// determine it (too few, or too few directions: one turn).
    fn sphere_centre(&self) -> Option<Vector3<f64>> {
        if self.pairs.len() < MIN_INCLINATION_PAIRS {
            return None;
        }
        // |m|² = 2 m·c + (r² − |c|²): linear in (c, k).
        let mut ata = nalgebra::Matrix4::<f64>::zeros();
        let mut atb = nalgebra::Vector4::<f64>::zeros();
        for (m, _) in &self.pairs {
            let row = nalgebra::Vector4::new(2.0 * m[0], 2.0 * m[1], 2.0 * m[2], 1.0);
            let b = m[0] * m[0] + m[1] * m[1] + m[2] * m[2];
            ata += row * row.transpose();
            atb += row * b;
        }
        let ev = nalgebra::SymmetricEigen::new(ata).eigenvalues;
        if !(ev.min() > 1e-6 * ev.max()) {
            return None;
        }
        let x = ata.cholesky()?.solve(&atb);
        let c = Vector3::new(x[0], x[1], x[2]);
        c.iter().all(|v| v.is_finite()).then_some(c)
    }

    /// The magnetic inclination (degrees, positive when the field points
    /// down) from the angle between the field around its fitted centre and
    /// the accelerometer, once [`MIN_INCLINATION_PAIRS`] samples are kept
    /// and they determine the centre.
    pub fn inclination_deg(&self) -> Option<f64> {
        let c = self.sphere_centre()?;
        let mut sum = 0.0;
        let mut n = 0usize;
        for (m, a) in &self.pairs {
            let (m, a) = (Vector3::from(*m) - c, Vector3::from(*a));
            let (nm, na) = (m.norm(), a.norm());
            if nm > 0.0 && na > 0.0 {
                // The accelerometer points up at rest; a field pointing
                // down (positive inclination) has m · up < 0.
                sum += -m.dot(&a) / (nm * na);
                n += 1;
            }
        }
        (n > 0).then(|| (sum / n as f64).clamp(-1.0, 1.0).asin().to_degrees())
    }
}

/// The three turns in the protocol's order.
pub const TURN_ORDER: [Axis; 3] = [Axis::Z, Axis::Y, Axis::X];

/// The current turn, as shown.
#[derive(Debug, Clone, PartialEq)]
pub struct TurnView {
    /// The vertical body axis.
    pub axis: Axis,
    /// Whether it points down.
    pub down: bool,
    /// Degrees turned about it so far (`None` without a gyro).
    pub angle_deg: Option<f64>,
}

/// The held (or nearest) axis's tilt from vertical, as shown.
#[derive(Debug, Clone, PartialEq)]
pub struct TiltView {
    /// The body axis nearest the vertical.
    pub axis: Axis,
    /// Its angle from the vertical, degrees.
    pub tilt_deg: f64,
    /// The level-enough threshold for a turn method, degrees (`None` for
    /// `accel`, which has none).
    pub limit_deg: Option<f64>,
    /// The inclination the threshold used, degrees, and whether it was
    /// estimated from the samples (else [`DEFAULT_INCLINATION_DEG`]).
    pub inclination_deg: (f64, bool),
}

impl TiltView {
    /// Whether the tilt is within the threshold (`None`: no threshold).
    pub fn level_enough(&self) -> Option<bool> {
        self.limit_deg.map(|l| self.tilt_deg <= l)
    }
}

/// One snapshot of the guide: everything the display shows.
#[derive(Debug, Clone, PartialEq)]
pub struct View {
    /// The plan.
    pub plan: Plan,
    /// What to do now, one sentence.
    pub step: String,
    /// The turn in progress, if an axis is vertical.
    pub turn: Option<TurnView>,
    /// Turns complete, x, y, z.
    pub complete: [bool; 3],
    /// The tilt, if there is an accelerometer.
    pub tilt: Option<TiltView>,
    /// Records written.
    pub records: u64,
    /// Seconds since the start.
    pub elapsed_s: f64,
    /// Records per second.
    pub rate_hz: f64,
    /// Samples after an overrun (the device lost samples).
    pub overruns: u64,
    /// Records after a link resynchronisation.
    pub resyncs: u64,
    /// Share of the 96 direction bins hit.
    pub coverage: f64,
    /// The direction bins hit, 8 bands (from +z at the top to −z) of 12
    /// longitude sectors (from −180°).
    pub coverage_map: [[bool; magcal_core::coverage::SECTORS]; magcal_core::coverage::BANDS],
    /// What is still missing besides field directions, short phrases.
    pub missing: Vec<String>,
    /// The principal field directions no sample came within 30° of
    /// (`magcal_core::coverage`'s names, e.g. `"+z"`, `"-x+y"`).
    pub missing_directions: Vec<String>,
}

/// The inputs of one snapshot.
#[derive(Debug, Clone, Copy)]
pub struct Snapshot<'a> {
    /// The plan.
    pub plan: Plan,
    /// The protocol tracker.
    pub tracker: &'a TurnTracker,
    /// The magnetometer coverage.
    pub coverage: &'a Coverage,
    /// The per-sample statistics.
    pub stats: &'a GuideStats,
    /// Records written.
    pub records: u64,
    /// Seconds since the start.
    pub elapsed_s: f64,
    /// Records per second.
    pub rate_hz: f64,
    /// Records after a link resynchronisation.
    pub resyncs: u64,
}

/// The bin of a unit direction: the core's equal-area bins
/// (`magcal_core::coverage`), band 0 at −z.
fn bin(u: &Vector3<f64>) -> (usize, usize) {
    use magcal_core::coverage::{BANDS, SECTORS};
    let band = (((u.z + 1.0) * 0.5 * BANDS as f64).floor().max(0.0) as usize).min(BANDS - 1);
    let lon = u.y.atan2(u.x) + std::f64::consts::PI;
    let sector = ((lon / std::f64::consts::TAU * SECTORS as f64)
        .floor()
        .max(0.0) as usize)
        .min(SECTORS - 1);
    (band, sector)
}

fn angle_from_axis(a: &[f64; 3]) -> Option<(Axis, f64)> {
    let v = Vector3::from(*a);
    let n = v.norm();
    if !(n > 0.0 && n.is_finite()) {
        return None;
    }
    let k = v.iamax();
    let c = (v[k].abs() / n).clamp(-1.0, 1.0);
    Axis::from_index(k).map(|axis| (axis, c.acos().to_degrees()))
}

/// At most `n` names, then "…".
fn names(list: &[String], n: usize) -> String {
    let mut s = list.iter().take(n).cloned().collect::<Vec<_>>().join(" ");
    if list.len() > n {
        s.push_str(" …");
    }
    s
}

impl View {
    /// The view of one snapshot.
    pub fn new(s: &Snapshot<'_>) -> View {
        use magcal_core::coverage::{BANDS, SECTORS};
        let plan = s.plan;
        let complete = s.tracker.complete();
        let turn = s.tracker.current().map(|seg| TurnView {
            axis: seg.axis,
            down: seg.down,
            angle_deg: seg.angle_deg.map(f64::abs),
        });
        let centre = s.coverage.centre();
        let tilt = s.stats.last_accel().and_then(|a| {
            // The held axis while a segment runs, else the nearest one.
            let (axis, tilt_deg) = match s.tracker.current() {
                Some(seg) => {
                    let v = Vector3::from(a);
                    let c = (v[seg.axis.index()].abs() / v.norm()).clamp(-1.0, 1.0);
                    (seg.axis, c.acos().to_degrees())
                }
                None => angle_from_axis(&a)?,
            };
            let est = s.stats.inclination_deg();
            let incl = est.map_or((DEFAULT_INCLINATION_DEG, false), |i| (i, true));
            Some(TiltView {
                axis,
                tilt_deg,
                limit_deg: plan.needs_turns().then(|| level_limit_deg(incl.0)),
                inclination_deg: incl,
            })
        });

        let mut map = [[false; SECTORS]; BANDS];
        let mut dirs = Vec::new();
        if let Some(c) = centre {
            let c = Vector3::from(c);
            for m in s.coverage.kept() {
                let d = Vector3::from(*m) - c;
                let n = d.norm();
                if n > 0.0 && n.is_finite() {
                    let (band, sector) = bin(&(d / n));
                    map[BANDS - 1 - band][sector] = true;
                    dirs.push(d);
                }
            }
        }
        let cov = magcal_core::coverage::coverage(dirs);

        let mut missing = Vec::new();
        let next = TURN_ORDER.iter().position(|a| !complete[a.index()]);
        let step = if plan.needs_turns() {
            for a in TURN_ORDER {
                if !complete[a.index()] {
                    missing.push(format!("turn {a}"));
                }
            }
            match next {
                Some(k) => {
                    let axis = TURN_ORDER[k];
                    let doing = turn.as_ref().is_some_and(|t| t.axis == axis);
                    let how = if doing {
                        format!("keep turning about it to {COMPLETE_TURN_DEG:.0}°")
                    } else {
                        "and turn it through a full circle".to_string()
                    };
                    format!("turn {} of 3: hold body {axis} vertical {how}", k + 1)
                }
                None => "all three turns are complete: stop (Ctrl-C), or tumble it for coverage"
                    .to_string(),
            }
        } else if plan.uses_accel() {
            if s.stats.static_samples() < MIN_STATIC {
                missing.push(format!(
                    "still moments ({} of {MIN_STATIC})",
                    s.stats.static_samples()
                ));
            }
            let spread = s.stats.gravity_spread();
            if spread < MIN_GRAVITY_SPREAD {
                missing.push(format!(
                    "gravity along more body axes (spread {spread:.2} < {MIN_GRAVITY_SPREAD})"
                ));
            }
            "accel: no vertical turns needed — turn it slowly through many orientations, pausing now and then"
                .to_string()
        } else {
            "turn it through as many orientations as you can (this method uses the field only)"
                .to_string()
        };
        let missing_directions = if s.records > 0 {
            cov.missing_directions.clone()
        } else {
            Vec::new()
        };
        View {
            plan,
            step,
            turn,
            complete,
            tilt,
            records: s.records,
            elapsed_s: s.elapsed_s,
            rate_hz: s.rate_hz,
            overruns: s.stats.overruns(),
            resyncs: s.resyncs,
            coverage: cov.fraction,
            coverage_map: map,
            missing,
            missing_directions,
        }
    }

    /// The turn line: `"turn z (down): 212° of 360° | done: z ✓ y · x ·"`.
    pub fn turn_line(&self) -> String {
        let now = match &self.turn {
            Some(t) => {
                let dir = if t.down { "down" } else { "up" };
                match t.angle_deg {
                    Some(a) => format!("body {} vertical ({dir}): turned {a:.0}° of 360°", t.axis),
                    None => format!("body {} vertical ({dir}): no gyro", t.axis),
                }
            }
            None => "no body axis vertical".to_string(),
        };
        let marks: Vec<String> = TURN_ORDER
            .iter()
            .map(|a| {
                format!(
                    "{a} {}",
                    if self.complete[a.index()] {
                        "✓"
                    } else {
                        "·"
                    }
                )
            })
            .collect();
        format!("{now} | turns: {}", marks.join(" "))
    }

    /// The tilt line, e.g. `"tilt of z from vertical 0.12° (level enough:
    /// ≤ 0.17° at I = 71°)"`, or for `accel` `"… (accel measures the
    /// vertical per sample: any tilt is fine)"`.
    pub fn tilt_line(&self) -> String {
        match &self.tilt {
            None => "tilt: no accelerometer".to_string(),
            Some(t) => {
                let (i, est) = t.inclination_deg;
                let judged = match (t.limit_deg, t.level_enough()) {
                    (Some(l), Some(ok)) => format!(
                        "{}: ≤ {l:.2}° at I = {i:.0}°{}",
                        if ok {
                            "level enough"
                        } else {
                            "NOT level enough"
                        },
                        if est { "" } else { " (assumed)" }
                    ),
                    _ if self.plan.uses_accel() => {
                        "accel measures the vertical per sample: any tilt is fine".to_string()
                    }
                    _ => "this method does not use the vertical".to_string(),
                };
                format!(
                    "tilt of {} from vertical {:.2}° ({judged})",
                    t.axis, t.tilt_deg
                )
            }
        }
    }

    /// The rate line: `"1434 samples  99.9 Hz  14.4 s  dropped: 0 overruns, 0 resyncs"`.
    pub fn rate_line(&self) -> String {
        format!(
            "{} samples  {:.1} Hz  {:.1} s  dropped: {} overruns, {} resyncs",
            self.records, self.rate_hz, self.elapsed_s, self.overruns, self.resyncs
        )
    }

    /// The missing line: `"still missing: turn x; turn y"`, or `"still
    /// missing: nothing"`.
    pub fn missing_line(&self) -> String {
        if self.missing.is_empty() && self.missing_directions.is_empty() {
            "still missing: nothing".to_string()
        } else if self.missing.is_empty() {
            "still missing: field directions only (below)".to_string()
        } else {
            format!("still missing: {}", self.missing.join("; "))
        }
    }

    /// The directions line: `"field directions not seen yet: +z -x+y …"`
    /// (at most 12 names), or `"field directions: every principal direction seen"`.
    pub fn directions_line(&self) -> String {
        if self.missing_directions.is_empty() {
            "field directions: every principal direction seen within 30°".to_string()
        } else {
            format!(
                "field directions not seen yet ({} of 26): {}",
                self.missing_directions.len(),
                names(&self.missing_directions, 12)
            )
        }
    }

    /// The coverage map as 8 rows of 12 characters, `#` for a bin hit, `·`
    /// for one not yet.
    pub fn map_rows(&self) -> Vec<String> {
        self.coverage_map
            .iter()
            .map(|row| row.iter().map(|h| if *h { '#' } else { '·' }).collect())
            .collect()
    }

    /// The fallback for a stderr that is not a terminal: one line.
    pub fn plain_line(&self) -> String {
        format!(
            "{} | {} | {} | coverage {:.0}% | {} | {} | {}",
            self.rate_line(),
            self.step,
            self.turn_line(),
            100.0 * self.coverage,
            self.tilt_line(),
            self.missing_line(),
            self.directions_line()
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use magcal_core::simulate::{SimConfig, simulate};

    fn feed(n: usize, plan: Plan) -> View {
        let sim = simulate(&SimConfig::paper_protocol(3)).unwrap();
        let mut t = TurnTracker::new();
        let mut c = Coverage::new();
        let mut g = GuideStats::new();
        for i in 0..n.min(sim.len()) {
            t.push(sim.time[i], Some(sim.accel[i]), Some(sim.gyro[i]));
            c.push(sim.mag[i]);
            g.push(sim.mag[i], Some(sim.accel[i]), Some(sim.gyro[i]), false);
        }
        View::new(&Snapshot {
            plan,
            tracker: &t,
            coverage: &c,
            stats: &g,
            records: n as u64,
            elapsed_s: 1.0,
            rate_hz: 100.0,
            resyncs: 0,
        })
    }

    #[test]
    fn turn_methods_walk_through_the_three_turns() {
        let plan = Plan::new(Method::Paper, true);
        assert!(plan.needs_turns());
        let v = feed(360, plan);
        assert!(
            v.step
                .starts_with("turn 1 of 3: hold body z vertical keep turning"),
            "{}",
            v.step
        );
        assert_eq!(v.missing[..3], ["turn z", "turn y", "turn x"]);
        let t = v.tilt.clone().unwrap();
        assert_eq!(t.axis, Axis::Z);
        // the simulated turns are exactly vertical: level enough
        assert_eq!(t.level_enough(), Some(true), "{}", v.tilt_line());
        let v = feed(1000, plan);
        assert!(v.step.starts_with("turn 2 of 3: hold body y"), "{}", v.step);
        let v = feed(usize::MAX, plan);
        assert!(
            v.step.starts_with("all three turns are complete"),
            "{}",
            v.step
        );
        assert!(
            !v.missing.iter().any(|m| m.starts_with("turn")),
            "{:?}",
            v.missing
        );
        // the simulation's field: I = 71° (estimated from the samples)
        let (i, est) = v.tilt.unwrap().inclination_deg;
        assert!(est && (i - 71.0).abs() < 3.0, "{i}");
    }

    #[test]
    fn accel_needs_no_turns_and_says_so() {
        let plan = Plan::new(Method::Auto, true);
        assert_eq!(plan.effective, Method::Accel);
        assert!(!plan.needs_turns());
        let v = feed(360, plan);
        assert!(v.step.contains("no vertical turns needed"), "{}", v.step);
        assert!(!v.missing_directions.is_empty());
        assert!(v.directions_line().contains("not seen yet"));
        assert!(!v.missing.iter().any(|m| m.starts_with("turn")));
        assert!(
            v.tilt_line().contains("any tilt is fine"),
            "{}",
            v.tilt_line()
        );
        // one turn about z: gravity seen along z only
        assert!(
            v.missing.iter().any(|m| m.starts_with("gravity")),
            "{:?}",
            v.missing
        );
        let v = feed(usize::MAX, plan);
        assert!(
            !v.missing.iter().any(|m| m.starts_with("gravity")),
            "{:?}",
            v.missing
        );
    }

    #[test]
    fn the_map_counts_what_the_core_counts() {
        let sim = simulate(&SimConfig::paper_protocol(5)).unwrap();
        let mut c = Coverage::new();
        for m in &sim.mag {
            c.push(*m);
        }
        let v = View::new(&Snapshot {
            plan: Plan::new(Method::Paper, true),
            tracker: &TurnTracker::new(),
            coverage: &c,
            stats: &GuideStats::new(),
            records: 1,
            elapsed_s: 0.0,
            rate_hz: 0.0,
            resyncs: 0,
        });
        let hits = v.coverage_map.iter().flatten().filter(|h| **h).count();
        assert_eq!(hits as f64 / 96.0, c.fraction());
        assert_eq!(v.coverage, c.fraction());
        assert_eq!(v.map_rows().len(), 8);
    }

    #[test]
    fn level_threshold_follows_the_inclination() {
        assert!(level_limit_deg(71.0) < level_limit_deg(30.0));
        assert!(level_limit_deg(90.0).is_finite());
        let mut g = GuideStats::new();
        g.push([0.0; 3], Some([0.0, 0.0, 1.0]), None, true);
        assert_eq!(g.overruns(), 1);
        assert_eq!(g.gravity_spread(), 0.0);
    }
}
