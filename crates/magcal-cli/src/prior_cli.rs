//! `magcal calibrate --prior cal.json|log` and `--no-prior`: refining an
//! earlier calibration (docs/methods.md, "Refining an earlier
//! calibration"), and the report lines of the prior and of the wobble.

use std::path::Path;

use anyhow::{Context as _, Result};
use magcal_core::Calibration;
use magcal_core::methods::prior::Prior;
use magcal_io::flight::FlightLog;
use magcal_io::json::CalibrationDoc;
use nalgebra::{Matrix3, Vector3};

use crate::cli::CalibrateArgs;

/// The `--prior` value that names a flight log's stored calibration.
pub const LOG: &str = "log";

/// Whether a stored calibration is the autopilot's default (offset 0,
/// identity matrix): a compass never calibrated, which says nothing.
pub fn is_uncalibrated(f: &FlightLog) -> bool {
    f.stored.offset == [0.0; 3]
        && f.stored.matrix == [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
}

/// The prior the arguments ask for, for the input `path` (`flight` when it
/// is a flight log): none by default and with `--no-prior`; a calibration
/// document with `--prior cal.json`; the log's stored calibration with
/// `--prior log`.
///
/// # Errors
/// `--prior log` for an input that is not a flight log, or whose stored
/// calibration is the autopilot's default; an unreadable or invalid
/// calibration document (all usage errors, exit 2).
pub fn prior_for(
    args: &CalibrateArgs,
    path: &Path,
    flight: Option<&FlightLog>,
) -> Result<Option<Prior>> {
    if args.no_prior {
        return Ok(None);
    }
    let Some(p) = &args.prior else {
        return Ok(None);
    };
    if p.as_os_str() == LOG {
        let Some(f) = flight else {
            anyhow::bail!(
                "--prior log uses a flight log's stored calibration, but {} is not a flight log (give a calibration JSON, e.g. --prior ./cal.json)",
                path.display()
            );
        };
        anyhow::ensure!(
            !is_uncalibrated(f),
            "--prior log: the stored calibration of {} is the autopilot's default (offset 0, identity): the compass was never calibrated, there is no prior to use",
            path.display()
        );
        return Ok(Some(Prior {
            offset: Vector3::from(f.stored.offset),
            matrix: Matrix3::from_fn(|r, c| f.stored.matrix[r][c]),
            covariance: None,
            source: format!(
                "{} (stored calibration, {})",
                LOG, f.correction.parameter_set
            ),
        }));
    }
    let text = std::fs::read_to_string(p)
        .with_context(|| format!("cannot read the prior {}", p.display()))?;
    let cal = CalibrationDoc::from_json(&text)
        .and_then(|d| d.to_calibration())
        .with_context(|| format!("reading the prior {}", p.display()))?;
    Ok(Some(Prior::from_calibration(
        &cal,
        &p.display().to_string(),
    )))
}

/// The report lines of a calibration's prior and wobble (empty without
/// either), and the offer of a flight log's stored calibration.
pub fn report_lines(cal: &Calibration, flight: Option<&FlightLog>, args: &CalibrateArgs) -> String {
    let mut out = String::new();
    if let Some(p) = &cal.prior {
        out.push_str(&format!(
            "prior: {} (covariance: {}); distance in prior sigma:\n",
            p.source, p.covariance
        ));
        for g in &p.groups {
            out.push_str(&format!(
                "  {:<12} result {:>8.3}  data alone {:>8.3}  pulled by the prior {:>8.3}\n",
                g.group, g.from_prior_sigma, g.data_from_prior_sigma, g.pull_sigma
            ));
        }
    } else if let Some(f) = flight
        && !args.no_prior
        && args.prior.is_none()
        && !is_uncalibrated(f)
    {
        out.push_str(
            "prior: none (the log's stored calibration can refine this one: --prior log)\n",
        );
    }
    if let Some(w) = &cal.wobble {
        let turns: Vec<String> = w
            .turns
            .iter()
            .map(|t| {
                format!(
                    "{} {:.2} deg{}",
                    t.axis,
                    t.sigma_w_deg,
                    if t.significant { "" } else { " (none)" }
                )
            })
            .collect();
        out.push_str(&format!(
            "wobble of the turns (sigma_w): {}{}\n",
            turns.join(", "),
            match (w.weighted, w.pooled) {
                (true, true) => "; the turns are weighted by the largest (they agree)",
                (true, false) => "; the turns are weighted by it",
                _ => "",
            }
        ));
    }
    out
}
