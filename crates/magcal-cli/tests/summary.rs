//! `magcal calibrate … --summary summary.csv`: the fleet table, and the
//! provenance and sensor identity of the documents (docs/cli.md, "Fleets").

use std::path::{Path, PathBuf};
use std::process::Output;

use assert_cmd::cargo::cargo_bin_cmd;
use serde_json::Value;
use sha2::{Digest, Sha256};

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn run(args: &[&str]) -> Output {
    cargo_bin_cmd!("magcal")
        .args(args)
        .output()
        .expect("magcal runs")
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn sha256(p: &Path) -> String {
    Sha256::digest(std::fs::read(p).unwrap())
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

/// The column names listed in docs/cli.md's summary table, in order.
fn documented_columns() -> Vec<String> {
    let text = std::fs::read_to_string(repo().join("docs/cli.md")).unwrap();
    let section = &text[text.find("### The summary table").expect("documented")..];
    section
        .lines()
        .skip_while(|l| !l.starts_with("| column |"))
        .skip(2)
        .take_while(|l| l.starts_with('|'))
        .map(|l| {
            let cell = l.split('|').nth(1).unwrap().trim();
            cell.trim_matches('`').to_string()
        })
        .collect()
}

fn read_summary(p: &Path) -> (Vec<String>, Vec<Vec<String>>) {
    let mut r = csv::Reader::from_path(p).unwrap();
    let header = r.headers().unwrap().iter().map(str::to_string).collect();
    let rows = r
        .records()
        .map(|x| x.unwrap().iter().map(str::to_string).collect())
        .collect();
    (header, rows)
}

#[test]
fn a_batch_writes_one_row_per_file_in_the_documented_columns() {
    let dir = tempfile::tempdir().unwrap();
    let sample = repo().join("data/sample_three_turns.csv");
    let bad = dir.path().join("bad.csv");
    std::fs::write(&bad, "mx,my,mz\n0.1,0.2,0.3\n").unwrap();
    let bin = dir.path().join("sim.bin");
    let o = run(&["simulate", "--seed", "4", "--out", s(&bin)]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let summary = dir.path().join("summary.csv");
    let json = dir.path().join("all.json");
    let o = run(&[
        "calibrate",
        s(&sample),
        s(&bad),
        s(&bin),
        "--json",
        s(&json),
        "--summary",
        s(&summary),
    ]);
    // One file failed: the batch's exit code is its.
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    // No progress bar when stderr is not a terminal.
    assert!(!stderr(&o).contains("files, "), "{}", stderr(&o));

    let (header, rows) = read_summary(&summary);
    assert_eq!(header, documented_columns());
    assert_eq!(header, magcal_io::summary::COLUMNS);
    assert_eq!(rows.len(), 3);
    let col = |name: &str| header.iter().position(|h| h == name).unwrap();
    let docs: Vec<Value> = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();

    let ok = &rows[0];
    assert_eq!(ok[col("source")], s(&sample));
    assert_eq!(ok[col("status")], "ok");
    assert_eq!(ok[col("error")], "");
    assert_eq!(ok[col("sensor")], "", "a CSV has no identity");
    let d = &docs[0];
    assert_eq!(ok[col("method")], d["method"].as_str().unwrap());
    for (i, a) in ["x", "y", "z"].iter().enumerate() {
        let v: f64 = ok[col(&format!("offset_{a}"))].parse().unwrap();
        assert_eq!(v, d["offset"][i].as_f64().unwrap());
        for j in 0..3 {
            let m: f64 = ok[col(&format!("matrix_{}{}", i + 1, j + 1))]
                .parse()
                .unwrap();
            assert_eq!(m, d["matrix"][i][j].as_f64().unwrap());
        }
    }
    let fs: f64 = ok[col("field_strength")].parse().unwrap();
    assert_eq!(fs, d["quality"]["field_strength"].as_f64().unwrap());
    let cov: f64 = ok[col("coverage")].parse().unwrap();
    assert_eq!(cov, d["quality"]["coverage"]["fraction"].as_f64().unwrap());
    let phe: f64 = ok[col("predicted_heading_error_deg")].parse().unwrap();
    assert_eq!(
        phe,
        d["uncertainty"]["predicted_heading_error_deg"]
            .as_f64()
            .unwrap()
    );
    assert_eq!(ok[col("condensed_block")], "1");
    assert_eq!(ok[col("input_sha256")], sha256(&sample));
    assert_eq!(ok[col("magcal_version")], env!("CARGO_PKG_VERSION"));

    let err = &rows[1];
    assert_eq!(err[col("status")], "error");
    assert!(err[col("error")].contains("samples"), "{err:?}");
    assert_eq!(err[col("offset_x")], "");

    // The simulated log.bin: hashed by its bytes; SERIAL_NUM 0 is no identity.
    assert_eq!(rows[2][col("status")], "ok");
    assert_eq!(rows[2][col("input_sha256")], sha256(&bin));
    assert_eq!(rows[2][col("sensor")], "");

    // The documents carry the provenance.
    let p = &d["provenance"];
    assert_eq!(p["magcal_version"], env!("CARGO_PKG_VERSION"));
    assert_eq!(p["input"]["sha256"], sha256(&sample));
    assert_eq!(p["input"]["of"], "bytes");
    assert_eq!(
        p["input"]["bytes"],
        std::fs::metadata(&sample).unwrap().len()
    );
    assert_eq!(p["options"]["method"], "auto");
    assert_eq!(p["options"]["robust"], true);
    assert_eq!(p["options"]["bootstrap_runs"], 16);
    assert_eq!(p["options"]["functional"], "range");
    assert_eq!(p["options"]["compass"], Value::Null);
}

#[test]
fn one_file_writes_one_row_and_a_failure_is_a_row_too() {
    let dir = tempfile::tempdir().unwrap();
    let sample = repo().join("data/sample_three_turns.csv");
    let summary = dir.path().join("one.csv");
    let o = run(&[
        "calibrate",
        s(&sample),
        "--method",
        "sphere",
        "--summary",
        s(&summary),
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let (_, rows) = read_summary(&summary);
    assert_eq!(rows.len(), 1);
    assert_eq!(rows[0][4], "sphere");

    let bad = dir.path().join("bad.csv");
    std::fs::write(&bad, "mx,my,mz\n0.1,0.2,0.3\n").unwrap();
    let o = run(&["calibrate", s(&bad), "--summary", s(&summary)]);
    assert_eq!(o.status.code(), Some(1));
    let (_, rows) = read_summary(&summary);
    assert_eq!((rows.len(), rows[0][1].as_str()), (1, "error"));

    // Not for the accelerometer.
    let o = run(&[
        "calibrate",
        s(&sample),
        "--sensor",
        "accel",
        "--summary",
        s(&summary),
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("--summary"), "{}", stderr(&o));
}
