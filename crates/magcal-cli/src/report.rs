//! The human-readable report of `magcal calibrate`.
//!
//! Numbers are printed at fixed precision (six decimals, or six significant
//! decimals in exponent form for magnitudes below 1e-4 or from 1e6 on), so
//! that the same calibration always prints the same text.

use std::fmt::Write as _;

use magcal_core::{Calibration, ParamValue, StepReport};

use crate::device::correction::{DeviceCorrection, Normalization};
use crate::json::TruthCheck;

/// What the report says besides the calibration itself.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Context {
    /// Where the samples came from (a file name), if known.
    pub source: Option<String>,
    /// The functional minimised in steps 2 and 3 (`"range"`, `"variance"`).
    pub functional: Option<String>,
    /// Input columns that were not used.
    pub ignored_columns: Vec<String>,
    /// The comparison with a known truth, if one was given.
    pub truth: Option<TruthCheck>,
    /// For a log.bin: the device and what the reader found.
    pub log: Option<String>,
    /// The ADIS16480 register form (`--registers`).
    pub adis: Option<DeviceCorrection>,
}

/// Formats one number: `{:.6}` for `0` and magnitudes in `[1e-4, 1e6)`,
/// `{:.6e}` otherwise (and `nan`, `inf`, `-inf` as such).
///
/// # Examples
/// ```
/// use magcal_cli::report::num;
/// assert_eq!(num(0.5), "0.500000");
/// assert_eq!(num(-2.5e-7), "-2.500000e-7");
/// assert_eq!(num(0.0), "0.000000");
/// ```
pub fn num(v: f64) -> String {
    let a = v.abs();
    if !v.is_finite() {
        format!("{v}")
    } else if a == 0.0 || (1e-4..1e6).contains(&a) {
        format!("{v:.6}")
    } else {
        format!("{v:.6e}")
    }
}

/// A value of the functional J, `{:.3e}` (`-` when it does not apply).
///
/// # Examples
/// ```
/// assert_eq!(magcal_cli::report::j_value(Some(1.5e-3)), "1.500e-3");
/// assert_eq!(magcal_cli::report::j_value(None), "-");
/// ```
pub fn j_value(j: Option<f64>) -> String {
    match j {
        Some(v) if v.is_finite() => format!("{v:.3e}"),
        Some(v) => format!("{v}"),
        None => "-".to_string(),
    }
}

fn row(values: &[f64]) -> String {
    values
        .iter()
        .map(|v| format!("{:>14}", num(*v)))
        .collect::<Vec<_>>()
        .join("")
}

fn bracketed(values: &[f64]) -> String {
    let inner = values
        .iter()
        .map(|v| num(*v))
        .collect::<Vec<_>>()
        .join(", ");
    format!("[{inner}]")
}

fn write_param(out: &mut String, name: &str, value: &ParamValue) {
    let label = format!("  {name:<14}");
    let label = if label.ends_with(' ') {
        label
    } else {
        format!("{label} ")
    };
    match value {
        ParamValue::Scalar(v) => {
            let _ = writeln!(out, "{label}{}", num(*v));
        }
        ParamValue::Vector(v) => {
            let _ = writeln!(out, "{label}{}", bracketed(v));
        }
        ParamValue::Matrix(rows) => {
            if rows.is_empty() {
                let _ = writeln!(out, "{label}[]");
            }
            for (i, r) in rows.iter().enumerate() {
                let l = if i == 0 { label.as_str() } else { "" };
                let _ = writeln!(out, "{l:<16}{}", bracketed(r));
            }
        }
    }
}

fn write_step(out: &mut String, k: usize, step: &StepReport) {
    let _ = writeln!(out, "step {k}: {} ({})", step.name, step.equations);
    for (name, value) in &step.parameters {
        write_param(out, name, value);
    }
    if step.j_before.is_some() || step.j_after.is_some() {
        let _ = writeln!(
            out,
            "  {:<14}{} -> {}",
            "J",
            j_value(step.j_before),
            j_value(step.j_after)
        );
    }
    match step.termination {
        None if step.iterations > 0 => {
            let _ = writeln!(out, "  {:<14}{}", "iterations", step.iterations);
        }
        None => {
            let _ = writeln!(out, "  {:<14}closed form", "solved");
        }
        Some(t) => {
            let grad = step
                .gradient_norm
                .map(|g| format!(", final |gradient| {g:.3e}"))
                .unwrap_or_default();
            let _ = writeln!(
                out,
                "  {:<14}{} ({} evaluations{grad})",
                "iterations", step.iterations, step.evaluations
            );
            let _ = writeln!(out, "  {:<14}{}", "termination", t.sentence());
        }
    }
}

/// The report for a calibration.
///
/// # Examples
/// ```
/// use magcal_core::{Calibration, Method};
/// use nalgebra::{Matrix3, Vector3};
/// let cal = Calibration::new(Method::Paper, Vector3::new(0.1, 0.2, 0.3), Matrix3::identity());
/// let text = magcal_cli::report::render(&cal, &Default::default());
/// assert!(text.starts_with("method: paper\n"));
/// assert!(text.contains("0.100000"));
/// ```
pub fn render(cal: &Calibration, ctx: &Context) -> String {
    let mut out = String::new();
    let _ = write!(out, "method: {}", cal.method);
    if let Some(f) = &ctx.functional
        && cal.method == magcal_core::Method::Paper
    {
        let _ = write!(out, " (functional: {f})");
    }
    out.push('\n');
    let _ = write!(out, "samples: {}", cal.n_samples);
    if let Some(src) = &ctx.source {
        let _ = write!(out, " from {src}");
    }
    out.push('\n');
    if let Some(log) = &ctx.log {
        let _ = writeln!(out, "log: {log}");
    }
    if !ctx.ignored_columns.is_empty() {
        let _ = writeln!(out, "ignored columns: {}", ctx.ignored_columns.join(", "));
    }
    if let Some(g) = &cal.gyro {
        let _ = write!(
            out,
            "gyro: {} ({})",
            g.unit.as_deref().unwrap_or("unit undetermined"),
            g.how
        );
        if let (Some(s), Some(e)) = (g.scale, g.scale_sigma) {
            let _ = write!(out, ", measured {s:.5} ± {e:.5} rad/s per unit");
        }
        if let Some(a) = &g.axes {
            let _ = write!(
                out,
                ", axes {} {} {} of the {}",
                a[0],
                a[1],
                a[2],
                g.reference.as_deref().unwrap_or("reference")
            );
        }
        out.push('\n');
    }
    out.push('\n');

    let o = &cal.offset;
    let _ = writeln!(out, "offset x0 (input units):");
    let _ = writeln!(out, "{}", row(&[o.x, o.y, o.z]));
    let _ = writeln!(out, "matrix T (x_c = T (x - x0)):");
    for r in magcal_core::calibration::matrix_rows(&cal.matrix) {
        let _ = writeln!(out, "{}", row(&r));
    }

    for (k, step) in cal.steps.iter().enumerate() {
        out.push('\n');
        write_step(&mut out, k + 1, step);
    }

    if let Some(q) = &cal.quality {
        out.push('\n');
        write_quality(&mut out, q);
    }
    if let Some(u) = &cal.uncertainty {
        out.push('\n');
        write_uncertainty(&mut out, u);
    }
    write_conventions(&mut out, cal);
    if let Some(h) = &cal.heading_error {
        out.push('\n');
        write_heading_error(&mut out, h);
    }

    if !cal.warnings.is_empty() {
        out.push('\n');
        let _ = writeln!(out, "warnings:");
        for w in &cal.warnings {
            let _ = writeln!(out, "  - {w}");
        }
    }

    if let Some(d) = &ctx.adis {
        out.push('\n');
        write_registers(&mut out, d);
    }

    if let Some(t) = &ctx.truth {
        out.push('\n');
        let _ = write!(
            out,
            "against the truth: heading error {:.3} deg rms",
            t.heading_error_deg
        );
        if let Some(m) = t.max_heading_error_deg {
            let _ = write!(out, " (max {m:.3} deg)");
        }
        out.push_str(" over a level full turn\n");
    }
    out
}

/// The settled signs and the Earth field model, when there are any.
fn write_conventions(out: &mut String, cal: &Calibration) {
    if let Some(c) = &cal.conventions {
        out.push('\n');
        let _ = writeln!(out, "conventions:");
        let _ = writeln!(
            out,
            "  {:<24}{} ({})",
            "magnetometer",
            c.mag_handedness.as_str(),
            c.mag_handedness_from.as_str()
        );
        let _ = writeln!(
            out,
            "  {:<24}{} ({})",
            "hemisphere",
            c.hemisphere.as_str(),
            c.hemisphere_from.as_str()
        );
        if let (Some(a), Some(f)) = (c.accel_convention, c.accel_convention_from) {
            let _ = writeln!(
                out,
                "  {:<24}{} ({})",
                "accelerometer",
                a.as_str(),
                f.as_str()
            );
        }
        for h in &c.held_axes {
            let _ = writeln!(
                out,
                "  {:<24}{} ({})",
                format!("held axis {}", h.axis.as_str()),
                h.pointing,
                h.from.as_str()
            );
        }
    }
    if let Some(e) = &cal.earth_field
        && let Some(f) = &e.expected
    {
        out.push('\n');
        let _ = writeln!(
            out,
            "earth field ({} at {:.4}, {:.4}, {:.0} m, {}):",
            f.model,
            f.location.latitude_deg,
            f.location.longitude_deg,
            f.location.altitude_m,
            f.date
        );
        let _ = writeln!(
            out,
            "  {:<24}{:+.2} deg (1 sigma {:.2}): true heading = magnetic heading + declination",
            "declination", f.declination_deg, f.declination_sigma_deg
        );
        let _ = writeln!(
            out,
            "  {:<24}{:.2} deg (1 sigma {:.2})",
            "inclination", f.inclination_deg, f.inclination_sigma_deg
        );
        let _ = writeln!(
            out,
            "  {:<24}{:.0} nT (1 sigma {:.0})",
            "field strength", f.strength_nt, f.strength_sigma_nt
        );
    }
}

fn write_quality(out: &mut String, q: &magcal_core::quality::Quality) {
    let _ = writeln!(out, "quality:");
    let _ = writeln!(
        out,
        "  {:<24}{:.2e} (relative rms of |x_c|)",
        "residual", q.residual_rms
    );
    let _ = writeln!(out, "  {:<24}{}", "field strength", num(q.field_strength));
    if let Some(i) = q.inclination_deg {
        let spread = q
            .inclination_spread_deg
            .map(|s| format!(" (spread across turns {s:.3} deg)"))
            .unwrap_or_default();
        let _ = writeln!(out, "  {:<24}{i:.3} deg{spread}", "inclination");
    }
    for t in &q.turns {
        let tilt = t
            .tilt_deg
            .map(|d| format!(", tilt {d:.2} deg"))
            .unwrap_or_default();
        let _ = writeln!(
            out,
            "  {:<24}{} samples, J {:.2e}{tilt}",
            format!("turn {}", t.axis),
            t.samples,
            t.j
        );
    }
    for t in &q.detected_turns {
        let _ = writeln!(
            out,
            "  {:<24}{}: samples {}-{}, {:.0} deg (from the {})",
            "detected turn",
            t.axis,
            t.start,
            t.end.saturating_sub(1),
            t.revolution_deg,
            t.source
        );
    }
    let c = &q.coverage;
    let _ = writeln!(
        out,
        "  {:<24}{:.0} % ({} of {} direction bins)",
        "sphere coverage",
        100.0 * c.fraction,
        c.bins_hit,
        c.bins_total
    );
    let _ = writeln!(
        out,
        "  {:<24}{} of {} samples",
        "rejected outliers",
        q.rejected_outliers,
        q.samples_used + q.rejected_outliers
    );
    let _ = writeln!(
        out,
        "  {:<24}{:.1e}",
        "condition number", q.condition_number
    );
}

fn write_uncertainty(out: &mut String, u: &magcal_core::quality::Uncertainty) {
    let _ = writeln!(out, "uncertainty ({}):", u.basis);
    match u.predicted_heading_error_deg {
        Some(h) => {
            let _ = writeln!(
                out,
                "  {:<24}{h:.4} deg rms (1 sigma, level full turn)",
                "predicted heading error"
            );
        }
        None => {
            let _ = writeln!(
                out,
                "  {:<24}not observable with this method",
                "predicted heading error"
            );
        }
    }
    let _ = writeln!(out, "  {:<24}{}", "noise sigma", num(u.noise_sigma));
    let _ = writeln!(out, "  {:<24}{}", "offset std", bracketed(&u.offset_std));
    if let Some(i) = u.inclination_std_deg {
        let _ = writeln!(out, "  {:<24}{i:.4} deg", "inclination std");
    }
}

/// The predicted heading error with every part (noise, widening, tilt).
fn write_heading_error(
    out: &mut String,
    h: &magcal_core::methods::heading_error::HeadingErrorReport,
) {
    let _ = writeln!(out, "predicted heading error (noise, residual, turn tilt):");
    match (h.level_turn_deg, h.all_attitudes_deg) {
        (Some(l), Some(a)) => {
            let _ = writeln!(out, "  {:<24}{l:.4} deg rms (1 sigma)", "level full turn");
            let _ = writeln!(
                out,
                "  {:<24}{a:.4} deg rms (1 sigma, 3-D angle)",
                "all attitudes"
            );
        }
        _ => {
            let _ = writeln!(
                out,
                "  {:<24}none (heading not observable)",
                "level full turn"
            );
        }
    }
    if let Some(n) = h.noise {
        let _ = writeln!(
            out,
            "  {:<24}{:.4} / {:.4} deg (level / all), widened x{:.2}",
            "noise part", n.level_turn_deg, n.all_attitudes_deg, h.widening
        );
    }
    if let Some(t) = h.tilt
        && !h.turn_tilts.is_empty()
    {
        let tilts: Vec<String> = h
            .turn_tilts
            .iter()
            .map(|t| format!("{} {:.2} deg", t.axis, t.tilt_deg))
            .collect();
        let _ = writeln!(
            out,
            "  {:<24}{:.4} / {:.4} deg (level / all) for {} ({})",
            "turn tilt part",
            t.level_turn_deg,
            t.all_attitudes_deg,
            tilts.join(", "),
            h.turn_tilts[0].source
        );
    }
}

/// The ADIS16480 section of the report: the assumption, the eq. 13 form
/// as the registers will hold it, and the 12 codes.
fn write_registers(out: &mut String, d: &DeviceCorrection) {
    let norm = match d.normalization {
        Normalization::S33 => "s33 (1 + s33 = 1.0, as the paper's eq. 13)".to_string(),
        Normalization::Det => "det (the matrix as calibrated)".to_string(),
        Normalization::FieldStrength(f) => format!("field strength {f} G"),
    };
    let _ = writeln!(
        out,
        "ADIS16480 registers (normalisation: {norm}; scale k = {}):",
        num(d.scale)
    );
    let _ = writeln!(
        out,
        "  device equation, assumed (docs/device.md): m_out = (I + S) m_raw + H,"
    );
    let _ = writeln!(
        out,
        "  S_ij = code / 32768, H_i = code x 0.1 mG; the correction k T (x - x0) gives S = k T - I, H = -k T x0"
    );
    let _ = writeln!(out, "  eq. 13 form, as the registers hold it (gauss):");
    let g = d.codes.gain_matrix();
    let h = d.codes.hard_iron_gauss();
    let names = ["mx", "my", "mz"];
    for i in 0..3 {
        let mid = if i == 1 { "=" } else { " " };
        let plus = if i == 1 { "+" } else { " " };
        let _ = writeln!(
            out,
            "  [{}'] {mid} [{}{}{}] [{}] {plus} [{}]",
            names[i],
            format_args!("{:>11}", num(g[(i, 0)])),
            format_args!("{:>11}", num(g[(i, 1)])),
            format_args!("{:>11}", num(g[(i, 2)])),
            names[i],
            format_args!("{:>11}", num(h[i])),
        );
    }
    let _ = writeln!(out, "  register codes (page 2, written in this order):");
    let regs = crate::device::adis16480::regs::CORRECTION;
    for ((r, w), (_, code)) in regs.iter().zip(d.codes.words()).zip(d.codes.named()) {
        let _ = writeln!(
            out,
            "    {:<14} 0x{:02X}  0x{w:04X}  {code:>6}",
            r.name, r.addr
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use magcal_core::Method;
    use magcal_core::optimize::Termination;
    use nalgebra::{Matrix3, Vector3};

    #[test]
    fn numbers() {
        assert_eq!(num(1.0), "1.000000");
        assert_eq!(num(-0.0001), "-0.000100");
        assert_eq!(num(0.00009), "9.000000e-5");
        assert_eq!(num(1234567.0), "1.234567e6");
        assert_eq!(num(f64::NAN), "NaN");
        assert_eq!(j_value(Some(f64::INFINITY)), "inf");
    }

    /// The hand-made calibration of the JSON tests (a copy of magcal-io's
    /// `json::tests::sample_calibration`, which is private to that crate).
    fn sample_calibration() -> Calibration {
        let mut cal = Calibration::new(
            Method::Paper,
            Vector3::new(0.12, -0.08, 0.045),
            Matrix3::new(1.0, 0.01, -0.02, 0.03, 1.02, 0.04, -0.05, 0.06, 0.99),
        );
        cal.n_samples = 2160;
        cal.steps = vec![
            StepReport {
                name: "ellipsoid",
                equations: "eq. 6-8",
                parameters: vec![
                    (
                        "offset".into(),
                        ParamValue::Vector(vec![0.12, -0.08, 0.045]),
                    ),
                    ("scale".into(), ParamValue::Vector(vec![1.0, 1.02, 0.99])),
                ],
                j_before: None,
                j_after: Some(1.5e-3),
                iterations: 0,
                evaluations: 0,
                termination: None,
                gradient_norm: None,
            },
            StepReport {
                name: "misalignment",
                equations: "eq. 11-12",
                parameters: vec![
                    (
                        "theta".into(),
                        ParamValue::Vector(vec![0.026, -0.035, 0.044]),
                    ),
                    ("rms".into(), ParamValue::Scalar(0.5)),
                    (
                        "rotation".into(),
                        ParamValue::matrix3(&Matrix3::new(
                            1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0,
                        )),
                    ),
                ],
                j_before: Some(1.5e-3),
                j_after: Some(2.25e-6),
                iterations: 5,
                evaluations: 140,
                termination: Some(Termination::GradientTolerance),
                gradient_norm: Some(3.0e-11),
            },
        ];
        cal.warnings = vec!["a warning".into()];
        cal
    }

    /// The whole report of a hand-made calibration, as a snapshot.
    #[test]
    fn snapshot() {
        let cal = sample_calibration();
        let ctx = Context {
            source: Some("log.csv".into()),
            functional: Some("range".into()),
            ignored_columns: vec!["qw".into(), "qx".into()],
            truth: Some(TruthCheck {
                heading_error_deg: 0.123456,
                max_heading_error_deg: Some(0.25),
            }),
            ..Context::default()
        };
        let expected = "\
method: paper (functional: range)
samples: 2160 from log.csv
ignored columns: qw, qx

offset x0 (input units):
      0.120000     -0.080000      0.045000
matrix T (x_c = T (x - x0)):
      1.000000      0.010000     -0.020000
      0.030000      1.020000      0.040000
     -0.050000      0.060000      0.990000

step 1: ellipsoid (eq. 6-8)
  offset        [0.120000, -0.080000, 0.045000]
  scale         [1.000000, 1.020000, 0.990000]
  J             - -> 1.500e-3
  solved        closed form

step 2: misalignment (eq. 11-12)
  theta         [0.026000, -0.035000, 0.044000]
  rms           0.500000
  rotation      [1.000000, 2.000000, 3.000000]
                [4.000000, 5.000000, 6.000000]
                [7.000000, 8.000000, 9.000000]
  J             1.500e-3 -> 2.250e-6
  iterations    5 (140 evaluations, final |gradient| 3.000e-11)
  termination   converged: the gradient is below tolerance

warnings:
  - a warning

against the truth: heading error 0.123 deg rms (max 0.250 deg) over a level full turn
";
        let got = render(&cal, &ctx);
        assert_eq!(got, expected, "got:\n{got}");
    }

    #[test]
    fn registers_section() {
        use crate::device::correction::device_correction;
        use nalgebra::{Matrix3, Vector3};
        let t = Matrix3::new(1.01, 0.02, 0.0, -0.01, 0.99, 0.0, 0.0, 0.0, 1.0);
        let d =
            device_correction(&Vector3::new(0.1, 0.0, 0.0), &t, Normalization::S33, 0.5).unwrap();
        let cal = magcal_core::Calibration::new(magcal_core::Method::Paper, Vector3::zeros(), t);
        let ctx = Context {
            adis: Some(d),
            log: Some("ADIS16480".into()),
            ..Context::default()
        };
        let text = render(&cal, &ctx);
        assert!(text.contains("\nlog: ADIS16480\n"), "{text}");
        assert!(text.contains("m_out = (I + S) m_raw + H"), "{text}");
        assert!(
            text.contains("  [my'] = [  -0.010010   0.989990   0.000000] [my] + [   0.001000]"),
            "{text}"
        );
        assert!(
            text.contains("    HARD_IRON_X    0x28  0xFC0E   -1010"),
            "{text}"
        );
        assert!(
            text.contains("    SOFT_IRON_S33  0x3E  0x0000       0"),
            "{text}"
        );
    }
}
