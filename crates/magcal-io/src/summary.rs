//! The fleet table: one row per calibrated input, the columns of
//! `magcal calibrate … --summary summary.csv` and of Python's
//! `magcal.to_frame(cals)` (docs/cli.md, "The summary table"; a public
//! contract: columns are added at the end, never renamed or removed).

use crate::json::CalibrationDoc;

/// The summary's columns, in order.
pub const COLUMNS: &[&str] = &[
    "source",
    "status",
    "error",
    "sensor",
    "method",
    "n_samples",
    "offset_x",
    "offset_y",
    "offset_z",
    "matrix_11",
    "matrix_12",
    "matrix_13",
    "matrix_21",
    "matrix_22",
    "matrix_23",
    "matrix_31",
    "matrix_32",
    "matrix_33",
    "predicted_heading_error_deg",
    "inclination_deg",
    "field_strength",
    "residual_rms",
    "coverage",
    "condensed_block",
    "n_warnings",
    "warnings",
    "input_sha256",
    "magcal_version",
];

/// The separator of the warnings in the `warnings` column.
pub const WARNING_SEPARATOR: &str = " | ";

/// A number as the shortest text that reads back to the same f64.
fn num(v: f64) -> String {
    format!("{v}")
}

fn opt(v: Option<f64>) -> String {
    v.map(num).unwrap_or_default()
}

/// The row of one input: its calibration document, or the error that
/// stopped it (`status` `"error"`, the calibration's columns empty).
pub fn row(source: &str, outcome: Result<&CalibrationDoc, &str>) -> Vec<String> {
    let mut r = vec![String::new(); COLUMNS.len()];
    r[0] = source.to_string();
    match outcome {
        Err(e) => {
            r[1] = "error".to_string();
            r[2] = e.to_string();
        }
        Ok(d) => {
            r[1] = "ok".to_string();
            r[3] = d.sensor.as_ref().map(|s| s.id.clone()).unwrap_or_default();
            r[4] = d.method.clone();
            r[5] = d.n_samples.to_string();
            for (i, (o, row)) in d.offset.iter().zip(&d.matrix).enumerate() {
                r[6 + i] = num(*o);
                for (j, m) in row.iter().enumerate() {
                    r[9 + 3 * i + j] = num(*m);
                }
            }
            r[18] = opt(d
                .uncertainty
                .as_ref()
                .and_then(|u| u.predicted_heading_error_deg));
            r[19] = opt(d.quality.as_ref().and_then(|q| q.inclination_deg));
            r[20] = opt(d.quality.as_ref().map(|q| q.field_strength));
            r[21] = opt(d.quality.as_ref().map(|q| q.residual_rms));
            r[22] = opt(d.quality.as_ref().map(|q| q.coverage.fraction));
            r[23] = d.reduction.as_ref().map_or(1, |x| x.block).to_string();
            r[24] = d.warnings.len().to_string();
            r[25] = d.warnings.join(WARNING_SEPARATOR);
            if let Some(p) = &d.provenance {
                r[26] = p
                    .input
                    .as_ref()
                    .map(|h| h.sha256.clone())
                    .unwrap_or_default();
                r[27] = p.magcal_version.clone();
            }
        }
    }
    r
}

/// Writes the table as CSV (a header row, then one row per entry).
///
/// # Errors
/// A failed write.
pub fn write_csv<W: std::io::Write>(out: W, rows: &[Vec<String>]) -> csv::Result<()> {
    let mut w = csv::Writer::from_writer(out);
    w.write_record(COLUMNS)?;
    for r in rows {
        w.write_record(r)?;
    }
    w.flush()?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rows_have_every_column() {
        let cal = crate::json::tests::sample_calibration();
        let doc = CalibrationDoc::from_calibration(&cal);
        let ok = row("a.bin", Ok(&doc));
        let bad = row("b.bin", Err("no data"));
        assert_eq!(ok.len(), COLUMNS.len());
        assert_eq!(bad.len(), COLUMNS.len());
        assert_eq!(ok[1], "ok");
        assert_eq!(ok[6].parse::<f64>().unwrap(), doc.offset[0]);
        assert_eq!(ok[10].parse::<f64>().unwrap(), doc.matrix[0][1]);
        assert_eq!(bad[1..3], ["error".to_string(), "no data".to_string()]);
        let mut out = Vec::new();
        write_csv(&mut out, &[ok, bad]).unwrap();
        let text = String::from_utf8(out).unwrap();
        assert!(text.starts_with("source,status,error,sensor,method,n_samples,offset_x"));
        assert_eq!(text.lines().count(), 3);
    }
}
