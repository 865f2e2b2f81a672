//! `magcal calibrate --prior cal.json|log` and `--no-prior` end to end
//! (docs/cli.md, docs/methods.md "Refining an earlier calibration"), and
//! the `wobble` section of `mle`.

use std::path::{Path, PathBuf};
use std::process::Output;

use assert_cmd::cargo::cargo_bin_cmd;
use serde_json::Value;

fn sample_path() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../data/sample_three_turns.csv")
}

fn run(args: &[&str]) -> Output {
    cargo_bin_cmd!("magcal")
        .args(args)
        .output()
        .expect("magcal runs")
}

fn text(b: &[u8]) -> String {
    String::from_utf8(b.to_vec()).unwrap()
}

fn json_of(o: &Output) -> Value {
    assert_eq!(o.status.code(), Some(0), "{}", text(&o.stderr));
    serde_json::from_slice(&o.stdout).expect("a JSON document on stdout")
}

fn nums(v: &Value) -> Vec<f64> {
    match v {
        Value::Array(a) => a.iter().flat_map(nums).collect(),
        Value::Number(n) => vec![n.as_f64().unwrap()],
        other => panic!("not numbers: {other}"),
    }
}

fn max_diff(a: &Value, b: &Value) -> f64 {
    let (a, b) = (nums(a), nums(b));
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(&b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}

/// The shipped sample calibrated by `method`, as `name` in `dir`.
fn calibrate_to(dir: &Path, method: &str, name: &str) -> (PathBuf, Value) {
    let p = dir.join(name);
    let o = run(&[
        "calibrate",
        sample_path().to_str().unwrap(),
        "--method",
        method,
        "--json",
        p.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o.stderr));
    let v = serde_json::from_str(&std::fs::read_to_string(&p).unwrap()).unwrap();
    (p, v)
}

/// The prior's covariance multiplied by `k` (a sharper or vaguer prior).
fn scaled_prior(dir: &Path, doc: &Value, k: f64, name: &str) -> PathBuf {
    let mut d = doc.clone();
    let m = &mut d["uncertainty"]["covariance"]["matrix"];
    for row in m.as_array_mut().unwrap() {
        for v in row.as_array_mut().unwrap() {
            *v = Value::from(v.as_f64().unwrap() * k);
        }
    }
    let p = dir.join(name);
    std::fs::write(&p, serde_json::to_string(&d).unwrap()).unwrap();
    p
}

/// A calibration of its own data as the prior: the data and the prior
/// agree, so nothing moves and every group is 0 σ from the prior.
#[test]
fn a_prior_equal_to_the_fit_changes_nothing_and_reports_every_group() {
    let dir = tempfile::tempdir().unwrap();
    let (cal, plain) = calibrate_to(dir.path(), "mle", "cal.json");
    let o = run(&[
        "calibrate",
        sample_path().to_str().unwrap(),
        "--method",
        "mle",
        "--prior",
        cal.to_str().unwrap(),
        "--json",
        "-",
    ]);
    let v = json_of(&o);
    assert!(max_diff(&v["offset"], &plain["offset"]) < 1e-9);
    assert!(max_diff(&v["matrix"], &plain["matrix"]) < 1e-9);
    let p = &v["prior"];
    assert!(p["source"].as_str().unwrap().ends_with("cal.json"), "{p}");
    assert_eq!(p["covariance"], "prior");
    let groups: Vec<&str> = p["groups"]
        .as_array()
        .unwrap()
        .iter()
        .map(|g| g["group"].as_str().unwrap())
        .collect();
    assert_eq!(groups, ["offset", "scale_shape", "rotation"]);
    for g in p["groups"].as_array().unwrap() {
        for k in ["from_prior_sigma", "data_from_prior_sigma", "pull_sigma"] {
            assert!(g[k].as_f64().unwrap() < 1e-6, "{g}");
        }
    }
    // The report says it too.
    let o = run(&[
        "calibrate",
        sample_path().to_str().unwrap(),
        "--method",
        "mle",
        "--prior",
        cal.to_str().unwrap(),
    ]);
    let out = text(&o.stdout);
    assert!(
        out.contains("prior: ") && out.contains("scale_shape"),
        "{out}"
    );
}

/// Another method's calibration as the prior: a vague prior (σ × 10⁸)
/// gives the plain fit to 1e-9, a sharp one (σ × 10⁻⁸) the prior.
#[test]
fn a_vague_prior_gives_the_plain_fit_and_a_sharp_one_the_prior() {
    let dir = tempfile::tempdir().unwrap();
    let (_, plain) = calibrate_to(dir.path(), "mle", "plain.json");
    let (_, other) = calibrate_to(dir.path(), "full", "full.json");
    let vague = scaled_prior(dir.path(), &other, 1e16, "vague.json");
    let sharp = scaled_prior(dir.path(), &other, 1e-16, "sharp.json");
    let with = |p: &Path| {
        json_of(&run(&[
            "calibrate",
            sample_path().to_str().unwrap(),
            "--method",
            "mle",
            "--prior",
            p.to_str().unwrap(),
            "--json",
            "-",
        ]))
    };
    let v = with(&vague);
    assert!(max_diff(&v["offset"], &plain["offset"]) < 1e-9);
    assert!(max_diff(&v["matrix"], &plain["matrix"]) < 1e-9);
    let v = with(&sharp);
    assert!(
        max_diff(&v["offset"], &other["offset"]) < 1e-7,
        "{}",
        v["offset"]
    );
    assert!(
        max_diff(&v["matrix"], &other["matrix"]) < 1e-7,
        "{}",
        v["matrix"]
    );
    // The data alone are many prior σ from it, the result is not.
    let g = &v["prior"]["groups"][0];
    assert!(g["data_from_prior_sigma"].as_f64().unwrap() > 1e3, "{g}");
    assert!(g["from_prior_sigma"].as_f64().unwrap() < 1e-2, "{g}");
}

#[test]
fn no_prior_overrides_prior() {
    let dir = tempfile::tempdir().unwrap();
    let (cal, plain) = calibrate_to(dir.path(), "full", "cal.json");
    let v = json_of(&run(&[
        "calibrate",
        sample_path().to_str().unwrap(),
        "--method",
        "full",
        "--prior",
        cal.to_str().unwrap(),
        "--no-prior",
        "--json",
        "-",
    ]));
    assert!(v.get("prior").is_none());
    assert_eq!(v["offset"], plain["offset"]);
}

#[test]
fn bad_priors_are_usage_errors() {
    let dir = tempfile::tempdir().unwrap();
    let sample = sample_path();
    let sample = sample.to_str().unwrap();
    // Not a flight log.
    let o = run(&["calibrate", sample, "--prior", "log"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        text(&o.stderr).contains("not a flight log"),
        "{}",
        text(&o.stderr)
    );
    // No such file.
    let missing = dir.path().join("missing.json");
    let o = run(&["calibrate", sample, "--prior", missing.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        text(&o.stderr).contains("cannot read the prior"),
        "{}",
        text(&o.stderr)
    );
    // Not a calibration.
    let o = run(&["calibrate", sample, "--prior", sample]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o.stderr));
    // A singular matrix.
    let p = dir.path().join("singular.json");
    std::fs::write(
        &p,
        r#"{"schema": "magcal.calibration/1", "method": "sym", "offset": [0.1, 0.2, 0.3], "matrix": [[1, 0, 0], [0, 1, 0], [0, 0, 0]], "n_samples": 0, "steps": []}"#,
    )
    .unwrap();
    let o = run(&["calibrate", sample, "--prior", p.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    assert!(text(&o.stderr).contains("singular"), "{}", text(&o.stderr));
    // A covariance of the wrong size.
    let p = dir.path().join("cov.json");
    std::fs::write(
        &p,
        r#"{"schema": "magcal.calibration/1", "method": "sym", "offset": [0.1, 0.2, 0.3], "matrix": [[1, 0, 0], [0, 1, 0], [0, 0, 1]], "n_samples": 0, "steps": [],
            "uncertainty": {"noise_sigma": 0.0, "offset_std": [0, 0, 0], "matrix_std": [[0, 0, 0], [0, 0, 0], [0, 0, 0]], "basis": "fisher",
            "covariance": {"parameters": [], "units": [], "matrix": [[1.0]]}}}"#,
    )
    .unwrap();
    let o = run(&["calibrate", sample, "--prior", p.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o.stderr));
    assert!(text(&o.stderr).contains("12 x 12"), "{}", text(&o.stderr));
}

/// A prior without a covariance gets the stated default σ.
#[test]
fn a_prior_without_covariance_gets_the_default() {
    let dir = tempfile::tempdir().unwrap();
    let (_, other) = calibrate_to(dir.path(), "full", "full.json");
    let mut d = other.clone();
    d.as_object_mut().unwrap().remove("uncertainty");
    let p = dir.path().join("bare.json");
    std::fs::write(&p, serde_json::to_string(&d).unwrap()).unwrap();
    let v = json_of(&run(&[
        "calibrate",
        sample_path().to_str().unwrap(),
        "--method",
        "mle",
        "--prior",
        p.to_str().unwrap(),
        "--json",
        "-",
    ]));
    assert_eq!(v["prior"]["covariance"], "default");
}

/// `--prior log`: the flight log's stored calibration is the prior; the
/// default is no prior, and the report offers it.
#[test]
fn prior_log_uses_the_stored_calibration_of_a_flight_log() {
    // A simulated DataFlash log (the shipped fixture has 8 samples only).
    let dir = tempfile::tempdir().unwrap();
    let sim =
        magcal_core::simulate::simulate(&magcal_core::simulate::SimConfig::paper_protocol(14))
            .unwrap();
    let params = magcal_io::ardupilot::CompassParams {
        offset: [-120.5, 64.25, 210.0],
        diagonals: [1.04, 0.97, 1.08],
        offdiagonals: [0.015, -0.02, 0.01],
        scale: Some(1.1),
    };
    let mut buf = Vec::new();
    magcal_io::ardupilot::write_simulated(&mut buf, &sim, &params, 50.0).unwrap();
    let path = dir.path().join("flight.bin");
    std::fs::write(&path, buf).unwrap();
    let log = path.to_str().unwrap();
    let plain = run(&["calibrate", log, "--json", "-"]);
    let plain_v = json_of(&plain);
    assert!(plain_v.get("prior").is_none());
    let o = run(&["calibrate", log]);
    assert!(
        text(&o.stdout).contains("--prior log"),
        "{}",
        text(&o.stdout)
    );
    let v = json_of(&run(&["calibrate", log, "--prior", "log", "--json", "-"]));
    let p = &v["prior"];
    assert!(p["source"].as_str().unwrap().starts_with("log"), "{p}");
    assert_eq!(p["covariance"], "default");
    let stored = &v["flight_log"]["stored_calibration"];
    assert_eq!(p["prior_offset"], stored["offset"]);
    for g in p["groups"].as_array().unwrap() {
        for k in ["from_prior_sigma", "data_from_prior_sigma", "pull_sigma"] {
            assert!(g[k].as_f64().unwrap().is_finite(), "{g}");
        }
    }
    // The prior pulled the result: it is not the plain fit.
    assert!(max_diff(&v["matrix"], &plain_v["matrix"]) > 0.0);
    let o = run(&["calibrate", log, "--prior", "log"]);
    assert!(
        text(&o.stdout).contains("pulled by the prior"),
        "{}",
        text(&o.stdout)
    );
    let v = json_of(&run(&[
        "calibrate",
        log,
        "--prior",
        "log",
        "--no-prior",
        "--json",
        "-",
    ]));
    assert!(v.get("prior").is_none());
    assert_eq!(v["offset"], plain_v["offset"]);
}

/// `mle` reports the wobble of each turn.
#[test]
fn mle_reports_the_wobble_of_each_turn() {
    let v = json_of(&run(&[
        "calibrate",
        sample_path().to_str().unwrap(),
        "--method",
        "mle",
        "--json",
        "-",
    ]));
    let w = &v["wobble"];
    assert_eq!(w["turns"].as_array().unwrap().len(), 3, "{w}");
    for t in w["turns"].as_array().unwrap() {
        assert!(t["sigma_w_deg"].as_f64().unwrap() >= 0.0);
    }
    let v = json_of(&run(&[
        "calibrate",
        sample_path().to_str().unwrap(),
        "--method",
        "full",
        "--json",
        "-",
    ]));
    assert!(v.get("wobble").is_none());
}
