//! Batches of logs: the provenance each document carries, the progress bar
//! on stderr and the `--summary` fleet table (`magcal_io::summary`).

use std::path::Path;
use std::time::{Duration, Instant};

use anyhow::{Context as _, Result};
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use magcal_core::methods::Options;
use magcal_io::json::CalibrationDoc;
use magcal_io::provenance::{InputHash, ProvenanceDoc, core_options};
use serde_json::json;

use crate::cli::CalibrateArgs;

/// The `provenance` of a document written by `magcal calibrate`: the core
/// options, then the CLI's own (`compass`, `registers`, `normalize`,
/// `accel_cal`), and the SHA-256 of the input file's bytes.
pub fn provenance(args: &CalibrateArgs, opts: &Options, hash: InputHash) -> ProvenanceDoc {
    let mut o = core_options(args.method.method(), opts);
    o.insert("compass".into(), json!(args.compass));
    o.insert("registers".into(), json!(args.registers));
    if args.registers {
        o.insert("normalize".into(), json!(args.normalize.as_str()));
    }
    o.insert(
        "accel_cal".into(),
        json!(args.accel_cal.as_ref().map(|p| p.display().to_string())),
    );
    ProvenanceDoc::new(o, Some(hash))
}

/// How long a batch runs before its progress bar appears.
pub const PROGRESS_DELAY: Duration = Duration::from_millis(500);

/// A progress bar over the files of a batch, on stderr: it appears once
/// the batch has run for [`PROGRESS_DELAY`] (a quick batch prints
/// nothing), and never when stderr is not a terminal (indicatif hides it).
pub struct Progress {
    bar: ProgressBar,
    start: Instant,
    shown: std::sync::atomic::AtomicBool,
}

impl Progress {
    /// A bar for `n` files.
    pub fn new(n: usize) -> Self {
        let bar = ProgressBar::with_draw_target(Some(n as u64), ProgressDrawTarget::hidden());
        if let Ok(style) = ProgressStyle::with_template(
            "calibrating {bar:30} {pos}/{len} files, {elapsed} ({eta} left)",
        ) {
            bar.set_style(style);
        }
        Progress {
            bar,
            start: Instant::now(),
            shown: std::sync::atomic::AtomicBool::new(false),
        }
    }

    /// One more file done.
    pub fn inc(&self) {
        use std::sync::atomic::Ordering;
        if self.start.elapsed() >= PROGRESS_DELAY && !self.shown.swap(true, Ordering::Relaxed) {
            self.bar.set_draw_target(ProgressDrawTarget::stderr());
        }
        self.bar.inc(1);
    }

    /// Removes the bar from the terminal.
    pub fn finish(&self) {
        self.bar.finish_and_clear();
    }
}

/// Writes the `--summary` table: one row per input, a document or the
/// error.
///
/// # Errors
/// A failed write.
pub fn write_summary(
    path: &Path,
    rows: &[(String, Result<&CalibrationDoc, String>)],
) -> Result<()> {
    let rows: Vec<Vec<String>> = rows
        .iter()
        .map(|(src, r)| magcal_io::summary::row(src, r.as_ref().map_err(|e| e.as_str()).copied()))
        .collect();
    let write = || -> Result<()> {
        let f = std::fs::File::create(path)?;
        magcal_io::summary::write_csv(std::io::BufWriter::new(f), &rows)?;
        Ok(())
    };
    write().with_context(|| format!("cannot write {}", path.display()))
}
