//! The pipeline every method runs in: input checks, turn detection, the
//! robust loop (outlier rejection and re-runs), the output scale, the
//! quality report and the uncertainty (the method's own or a bootstrap).

use nalgebra::{Matrix3, Vector3};

use crate::calibration::{Calibration, Method};
use crate::error::{Error, Result};
use crate::geometry::Axis;
use crate::methods::{
    Input, Options, assess, channels, detect, heading_error, paper, robust, run, screening,
    selection,
};

/// Refuses components that stick at their extreme value (saturation or
/// clipping): more than 2 % of the samples, and at least 10, exactly at
/// the component's minimum or maximum.
///
/// # Errors
/// [`Error::Saturated`].
pub fn check_saturation(mag: &[[f64; 3]]) -> Result<()> {
    for axis in Axis::ALL {
        let k = axis.index();
        let (lo, hi) = mag
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), x| {
                (l.min(x[k]), h.max(x[k]))
            });
        for value in [lo, hi] {
            let count = mag.iter().filter(|x| x[k] == value).count();
            if count >= 10 && count as f64 > 0.02 * mag.len() as f64 {
                return Err(Error::Saturated {
                    component: axis,
                    value,
                    count,
                });
            }
        }
    }
    Ok(())
}

pub(crate) fn check_input(input: &Input<'_>) -> Result<()> {
    let n = input.mag.len();
    let lens = [
        ("the turn labels", input.turns.map(<[_]>::len)),
        ("the accelerometer", input.accel.map(<[_]>::len)),
        ("the gyro", input.gyro.map(<[_]>::len)),
        ("the time stamps", input.time.map(<[_]>::len)),
    ];
    for (what, len) in lens {
        if let Some(got) = len
            && got != n
        {
            return Err(Error::LengthMismatch {
                what,
                got,
                samples: n,
            });
        }
    }
    if let Some(e) = crate::methods::channels::nonfinite_mag(input) {
        return Err(e);
    }
    if n < crate::fit::ellipsoid::UNKNOWNS {
        return Err(Error::TooFewSamples {
            got: n,
            need: crate::fit::ellipsoid::UNKNOWNS,
            what: "a calibration",
        });
    }
    check_magnitude(input.mag)?;
    check_saturation(input.mag)?;
    screening::check_motion(input.mag)
}

/// Refuses samples that are all the same point, or so large that the fit's
/// fourth-power sums overflow: each with the real reason, before a fit
/// could blame something else (saturation, too few samples).
fn check_magnitude(mag: &[[f64; 3]]) -> Result<()> {
    let first = mag[0];
    if mag.iter().all(|x| *x == first) {
        return Err(Error::DataCondition(format!(
            "all {} samples are the same reading ({}, {}, {}): the sensor did not move or its output is stuck — record while turning the device through many directions",
            mag.len(),
            first[0],
            first[1],
            first[2]
        )));
    }
    let big = mag
        .iter()
        .flat_map(|x| x.iter())
        .fold(0.0f64, |m, v| m.max(v.abs()));
    // Sums of n fourth powers of differences up to 2·big must stay finite.
    if !((2.0 * big).powi(4) * mag.len() as f64).is_finite() {
        return Err(Error::DataCondition(format!(
            "the samples are too large to fit (up to {big:e}; their fourth powers overflow): the unit is wrong or the values are garbage — rescale them (e.g. to gauss or tesla)"
        )));
    }
    Ok(())
}

pub(crate) fn subset<T: Copy>(v: &[T], keep: &[bool]) -> Vec<T> {
    v.iter()
        .zip(keep)
        .filter(|(_, k)| **k)
        .map(|(x, _)| *x)
        .collect()
}

pub(crate) fn calibrate_one(
    method: Method,
    input: &Input<'_>,
    opts: &Options,
    warnings: &mut Vec<String>,
) -> Result<Calibration> {
    let mag = input.mag;
    // Turn labels: given, or detected for the turn-based methods.
    let mut detection = None;
    let sensors = input.accel.is_some() || input.gyro.is_some();
    let mut given_axes: Option<Vec<Axis>> = None;
    let labels: Option<Vec<Option<Axis>>> = match input.turns {
        // Labels given for fewer than three turns (none: an empty turn
        // column): keep them, detect the rest.
        Some(t) if method.needs_turns() && sensors && channels::labelled_axes(t).len() < 3 => {
            let d = detect::detect_turns(mag, input.accel, input.gyro)?;
            let (labels, used) = channels::merge_labels(t, &d.turns);
            given_axes = Some(channels::labelled_axes(t));
            detection = Some(detect::Detection {
                labels: labels.clone(),
                turns: used,
            });
            Some(labels)
        }
        Some(t) => Some(t.to_vec()),
        None if method.needs_turns() && sensors => {
            let d = detect::detect_turns(mag, input.accel, input.gyro)?;
            let labels = d.labels.clone();
            detection = Some(d);
            Some(labels)
        }
        None => None,
    };
    if let Some(d) = &detection {
        let found: Vec<String> = d
            .turns
            .iter()
            .map(|t| {
                format!(
                    "{} (samples {}-{}, {:.0} deg)",
                    t.axis,
                    t.start,
                    t.end - 1,
                    t.revolution_deg
                )
            })
            .collect();
        let found = if found.is_empty() {
            "none".to_string()
        } else {
            found.join(", ")
        };
        let source = d
            .turns
            .first()
            .map(|t| t.source.as_str())
            .unwrap_or("sensors");
        let names = |axes: &[Axis]| {
            axes.iter()
                .map(|a| a.to_string())
                .collect::<Vec<_>>()
                .join(", ")
        };
        let kind = input.origin.kind;
        warnings.push(match &given_axes {
            None => format!(
                "no turn column: detected {} turn(s) from the {source}: {found}",
                d.turns.len()
            ),
            Some(g) if g.is_empty() => format!(
                "the turn column is empty everywhere: detected {} turn(s) from the {source}: {found}",
                d.turns.len()
            ),
            Some(g) if matches!(kind, channels::InputKind::LogBin | channels::InputKind::FlightLog) => {
                format!(
                    "{}: turns found when reading it: {}; the others searched for again from the {source}: {found}",
                    kind.name(),
                    names(g)
                )
            }
            Some(g) => format!(
                "turns labelled in the input: {}; detected from the {source}: {found}",
                names(g)
            ),
        });
    }

    // Screening ([`screening`]): rejection by the residual of a robust
    // fit, isolated samples only unless a coherent group fails its joint
    // test; then, for labelled turns, samples off their turn's plane (so
    // that they cannot spoil a method's own start).
    let screened = if opts.robust {
        screening::screen(mag, input.time).ok()
    } else {
        None
    };
    let mut keep = match &screened {
        Some(s) => s.keep.clone(),
        None => vec![true; mag.len()],
    };
    let protected = match &screened {
        Some(s) => s.protected.clone(),
        None => vec![false; mag.len()],
    };
    if opts.robust
        && let Some(l) = labels.as_deref()
    {
        for _ in 0..robust::MAX_ROUNDS {
            let sub = subset(mag, &keep);
            let Ok((offset, u)) = crate::fit::fit_ellipsoid(&sub)
                .and_then(|f| crate::linalg::cholesky_upper(&f.s).map(|u| (f.offset, u)))
            else {
                break;
            };
            let mut new_keep = keep.clone();
            robust::plane_outliers(mag, l, &offset, &u, &keep, &mut new_keep);
            screening::restore_coherent(mag, &keep, &protected, &mut new_keep);
            if new_keep == keep {
                break;
            }
            keep = new_keep;
        }
    }
    let mut out;
    let mut rounds = 0;
    loop {
        rounds += 1;
        let sub_mag = subset(mag, &keep);
        let sub_labels = labels.as_ref().map(|l| subset(l, &keep));
        let sub_accel = input.accel.map(|a| subset(a, &keep));
        let sub_gyro = input.gyro.map(|g| subset(g, &keep));
        let sub = Input {
            mag: &sub_mag,
            turns: sub_labels.as_deref(),
            accel: sub_accel.as_deref(),
            gyro: sub_gyro.as_deref(),
            time: None,
            origin: input.origin,
        };
        out = run(method, &sub, sub_labels.as_deref(), opts)?;
        if !opts.robust || rounds >= robust::MAX_ROUNDS {
            break;
        }
        let use_labels = if out.method.needs_turns() {
            labels.as_deref()
        } else {
            None
        };
        let mut new_keep =
            robust::residual_outliers(mag, use_labels, &out.offset, &out.t_unit, &keep);
        screening::restore_coherent(mag, &keep, &protected, &mut new_keep);
        if new_keep == keep {
            break;
        }
        keep = new_keep;
    }
    let rejected = keep.iter().filter(|k| !**k).count();

    // Signs (handedness, hemisphere, held axes) of the turn methods: the
    // correction is right up to a diagonal sign matrix G (crate::conventions).
    let mut sign_fix = Matrix3::identity();
    if out.method.needs_turns()
        && let Some(l) = labels.as_deref()
    {
        let kept_mag = subset(mag, &keep);
        let kept_labels = subset(l, &keep);
        let pointing = match (&detection, input.accel) {
            (Some(d), _) => held_pointing(&d.turns),
            (None, Some(a)) => {
                crate::conventions::pointing_from_accel(&subset(a, &keep), &kept_labels)
            }
            (None, None) => None,
        };
        let (g, rep) = crate::conventions::settle_turns(
            &kept_mag,
            &kept_labels,
            &out.offset,
            &out.t_unit,
            pointing,
            &opts.conventions,
        )?;
        crate::conventions::apply_sign_fix(&mut out, &g, &rep);
        sign_fix = g;
        out.conventions = Some(rep);
    }

    // Output scale.
    let scale = match opts.normalization {
        paper::Normalization::UnitField => 1.0,
        paper::Normalization::FieldStrength(f) => f,
        paper::Normalization::PreserveVolume => out.t_unit.determinant().abs().powf(-1.0 / 3.0),
    };
    if !(scale.is_finite() && scale > 0.0) {
        let msg = format!("the output scale must be a positive number, got {scale}");
        // A field strength is the caller's; the volume-preserving scale
        // comes from the data (a singular fitted correction).
        return Err(match opts.normalization {
            paper::Normalization::FieldStrength(_) => Error::InvalidArgument(msg),
            _ => Error::DataCondition(msg),
        });
    }
    let matrix = out.t_unit * scale;

    let kept_mag = subset(mag, &keep);
    let kept_labels = labels.as_ref().map(|l| subset(l, &keep));
    let kept_accel = input.accel.map(|a| subset(a, &keep));
    let (out_inclination, out_rcond) = (out.inclination, out.rcond);
    let quality_at = |offset: Vector3<f64>, t_unit: Matrix3<f64>| {
        let mut q = assess::quality(&assess::QualityInput {
            mag: &kept_mag,
            labels: kept_labels.as_deref(),
            accel: kept_accel.as_deref(),
            offset,
            t_unit,
            scale,
            inclination: out_inclination,
            rejected: 0,
            // Finite also for a singular design (rcond 0: the largest
            // finite condition, and the warning below).
            condition_number: 1.0 / (out_rcond * out_rcond).max(f64::MIN_POSITIVE),
        });
        q.rejected_outliers = rejected;
        q.samples_used = mag.len() - rejected;
        if let Some(d) = &detection {
            q.detected_turns = d.turns.clone();
        }
        q
    };
    let mut quality = quality_at(out.offset, out.t_unit);
    if quality.coverage.fraction < 0.2 {
        warnings.push(format!(
            "the samples cover only {:.0} % of the sphere of directions (missing: {}): the ellipsoid is poorly determined — turn the device through more orientations",
            100.0 * quality.coverage.fraction,
            quality.coverage.missing_directions.join(" ")
        ));
    }
    if quality.condition_number > 1e8 {
        warnings.push(format!(
            "the ellipsoid fit is ill-conditioned (condition number {:.1e}): add more varied orientations",
            quality.condition_number
        ));
    }

    // Uncertainty: the method's own, or a bootstrap of it.
    let uncertainty = match out.uncertainty.take() {
        Some(mut u) => {
            for row in &mut u.matrix_std {
                for v in row.iter_mut() {
                    *v *= scale;
                }
            }
            if let Some(c) = &mut u.covariance {
                c.scale_matrix(scale);
            }
            Some(u)
        }
        None if opts.bootstrap_runs > 0 => {
            let boot_labels = kept_labels.clone();
            let boot_accel = kept_accel.clone();
            let boot_gyro = input.gyro.map(|g| subset(g, &keep));
            let m = out.method;
            let mut ro = opts.clone();
            ro.robust = false;
            let refit = move |xs: &[[f64; 3]]| -> Result<(Vector3<f64>, Matrix3<f64>)> {
                let inp = Input {
                    mag: xs,
                    turns: boot_labels.as_deref(),
                    accel: boot_accel.as_deref(),
                    gyro: boot_gyro.as_deref(),
                    time: None,
                    origin: Default::default(),
                };
                run(m, &inp, boot_labels.as_deref(), &ro).map(|o| (o.offset, sign_fix * o.t_unit))
            };
            let heading_observable = !matches!(m, Method::Sphere | Method::Diag | Method::Sym);
            let inc = out
                .inclination
                .or(quality.inclination_deg.map(f64::to_radians));
            assess::bootstrap(
                &kept_mag,
                if m.needs_turns() {
                    kept_labels.as_deref()
                } else {
                    None
                },
                &out.offset,
                &out.t_unit,
                scale,
                if heading_observable { inc } else { None },
                opts.bootstrap_runs,
                &refit,
            )
        }
        None => None,
    };

    let (heading_error, he_warnings) = {
        let ro = Options {
            robust: false,
            ..opts.clone()
        };
        let l = kept_labels.clone();
        let m = out.method;
        let refit = move |xs: &[[f64; 3]]| -> Result<(Vector3<f64>, Matrix3<f64>)> {
            let inp = Input {
                turns: l.as_deref(),
                ..Input::new(xs)
            };
            run(m, &inp, l.as_deref(), &ro).map(|o| (o.offset, o.t_unit))
        };
        heading_error::predict(
            &heading_error::PredictionInput {
                method: m,
                all_mag: mag,
                mag: &kept_mag,
                labels: kept_labels.as_deref(),
                accel: kept_accel.as_deref(),
                offset: out.offset,
                t_unit: out.t_unit,
                scale,
                inclination: out
                    .inclination
                    .or(quality.inclination_deg.map(f64::to_radians)),
                uncertainty: uncertainty.as_ref(),
            },
            &opts.prediction,
            &refit,
        )
    };

    // Refining an earlier calibration: the MAP estimate (methods::prior).
    let (offset, matrix, uncertainty, prior_report) = match &opts.prior.prior {
        None => (out.offset, matrix, uncertainty, None),
        Some(p) => {
            let radius = quality.field_strength / scale;
            let preserve = matches!(opts.normalization, paper::Normalization::PreserveVolume);
            let map = crate::methods::prior::refine(
                p,
                &out.offset,
                &matrix,
                uncertainty.as_ref(),
                radius,
                preserve,
            )?;
            quality = quality_at(map.offset, map.matrix / scale);
            let u = uncertainty
                .as_ref()
                .map(|u| crate::methods::prior::posterior_uncertainty(u, &map.covariance));
            (map.offset, map.matrix, u, Some(map.report))
        }
    };
    let mut cal = Calibration::new(out.method, offset, matrix);
    cal.wobble = out.wobble.take();
    cal.prior = prior_report;
    cal.n_samples = mag.len();
    cal.steps = out.steps;
    cal.warnings = out.warnings;
    cal.warnings.extend(he_warnings);
    cal.heading_error = Some(heading_error);
    if rejected > 0 {
        cal.warnings.push(format!(
            "{rejected} sample(s) rejected as outliers (beyond {} robust standard deviations)",
            robust::OUTLIER_THRESHOLD
        ));
    }
    let screening_report = match &screened {
        Some(s) => s.finish(&keep, input.time),
        None => screening::ScreeningReport::disabled(),
    };
    if screening_report.loud {
        let listed: Vec<String> = screening_report
            .ranges
            .iter()
            .take(8)
            .map(|r| match (r.t_first, r.t_last) {
                (Some(a), Some(b)) => {
                    format!("{}-{} ({a:.1}-{b:.1} s, {})", r.first, r.last, r.kind)
                }
                _ => format!("{}-{} ({})", r.first, r.last, r.kind),
            })
            .collect();
        cal.warnings.push(format!(
            "SCREENING REJECTED {:.1} % OF THE SAMPLES (more than {:.0} %): {}{} — the fit disagrees with a systematic part of the recording (another magnetic environment, saturation, a wrong model); look at those samples before trusting the calibration, or rerun with --no-robust to compare",
            100.0 * screening_report.fraction,
            100.0 * screening::WARN_FRACTION,
            listed.join(", "),
            if screening_report.ranges.len() > 8 { ", ..." } else { "" }
        ));
    }
    for g in screening_report
        .groups
        .iter()
        .filter(|g| g.decision == "second_environment")
    {
        let d = g.offset_shift.unwrap_or([0.0; 3]);
        cal.warnings.push(format!(
            "samples {}-{} look like a second magnetic environment (their own offset differs by ({:.3e}, {:.3e}, {:.3e}), {:.0} sigma): left out of the fit",
            g.first,
            g.last,
            d[0],
            d[1],
            d[2],
            g.offset_shift_sigma.unwrap_or(f64::NAN)
        ));
    }
    let kept_time = input.time.map(|t| subset(t, &keep));
    let (ms, ms_warnings) = selection::report(
        out.method,
        &kept_mag,
        kept_time.as_deref(),
        &out.offset,
        &out.t_unit,
        out.shape.take(),
        &opts.selection,
    );
    cal.warnings.extend(ms_warnings);
    cal.screening = Some(screening_report);
    cal.model_selection = Some(ms);
    cal.quality = Some(quality);
    cal.uncertainty = uncertainty;
    if let Some(rep) = out.conventions.take() {
        if let Some(w) = crate::conventions::mirrored_warning(&rep) {
            cal.warnings.push(w);
        }
        cal.conventions = Some(rep);
    }
    Ok(cal)
}

/// The held axes' pointing (`+1` down) from the detected turns, when every
/// axis has one.
fn held_pointing(turns: &[crate::quality::DetectedTurn]) -> Option<[f64; 3]> {
    let mut p = [0.0; 3];
    for t in turns {
        if t.pointing != 0 && p[t.axis.index()] == 0.0 {
            p[t.axis.index()] = f64::from(t.pointing.signum());
        }
    }
    p.iter().all(|v| *v != 0.0).then_some(p)
}
