//! End-to-end tests of the `magcal` binary.

use std::path::{Path, PathBuf};
use std::process::Output;

use assert_cmd::cargo::cargo_bin_cmd;
use serde_json::Value;

fn sample_path() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../data/sample_three_turns.csv")
}

fn sample_text() -> String {
    std::fs::read_to_string(sample_path()).expect("the shipped sample exists")
}

fn run(args: &[&str]) -> Output {
    cargo_bin_cmd!("magcal")
        .args(args)
        .output()
        .expect("magcal runs")
}

fn code(o: &Output) -> i32 {
    o.status.code().expect("exited normally")
}

fn stdout(o: &Output) -> String {
    String::from_utf8(o.stdout.clone()).expect("utf-8 stdout")
}

fn stderr(o: &Output) -> String {
    String::from_utf8(o.stderr.clone()).expect("utf-8 stderr")
}

/// The sample's header and data rows (comments dropped).
fn sample_rows() -> (String, Vec<String>) {
    let text = sample_text();
    let mut lines = text.lines().filter(|l| !l.starts_with('#'));
    let header = lines.next().unwrap().to_string();
    (header, lines.map(str::to_string).collect())
}

fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

#[test]
fn shipped_sample_is_simulator_output() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("sample_three_turns.csv");
    let o = run(&["simulate", "--seed", "2026", "--out", s(&out)]);
    assert_eq!(code(&o), 0, "{}", stderr(&o));
    let fresh = std::fs::read(&out).unwrap();
    let shipped = std::fs::read(sample_path()).unwrap();
    assert!(
        fresh == shipped,
        "data/sample_three_turns.csv differs from `magcal simulate --seed 2026`: regenerate it with \
         `cargo run -p magcal-cli -- simulate --seed 2026 --out data/sample_three_turns.csv`"
    );
    assert!(sample_text().contains("# regenerate: magcal simulate --seed 2026 --out FILE.csv\n"));
}

#[test]
fn calibrate_sample_prints_the_three_steps() {
    let o = run(&["calibrate", "--method", "paper", s(&sample_path())]);
    assert_eq!(code(&o), 0, "{}", stderr(&o));
    let out = stdout(&o);
    assert!(
        out.starts_with("method: paper (functional: range)\n"),
        "{out}"
    );
    assert!(out.contains("samples: 2160"), "{out}");
    for step in [
        "step 1: ellipsoid",
        "step 2: misalignment",
        "step 3: non_orthogonality",
    ] {
        assert!(out.contains(step), "missing {step}:\n{out}");
    }
    assert!(out.contains("J "), "{out}");
    assert!(out.contains("iterations"), "{out}");
    assert!(out.contains("termination"), "{out}");
    assert!(stderr(&o).is_empty(), "{}", stderr(&o));
}

fn check_schema(doc: &Value) {
    assert_eq!(doc["schema"], "magcal.calibration/1");
    assert_eq!(doc["method"], "paper");
    assert_eq!(doc["n_samples"], 2160);
    let offset = doc["offset"].as_array().unwrap();
    assert_eq!(offset.len(), 3);
    assert!(offset.iter().all(Value::is_f64));
    let matrix = doc["matrix"].as_array().unwrap();
    assert_eq!(matrix.len(), 3);
    for row in matrix {
        let row = row.as_array().unwrap();
        assert_eq!(row.len(), 3);
        assert!(row.iter().all(Value::is_f64));
    }
    assert!(doc["warnings"].is_array());
    let steps = doc["steps"].as_array().unwrap();
    let names: Vec<&str> = steps.iter().map(|s| s["name"].as_str().unwrap()).collect();
    assert_eq!(names, ["ellipsoid", "misalignment", "non_orthogonality"]);
    for step in steps {
        for key in [
            "name",
            "equations",
            "parameters",
            "j_before",
            "j_after",
            "iterations",
            "evaluations",
            "termination",
            "converged",
            "gradient_norm",
        ] {
            assert!(step.get(key).is_some(), "step lacks {key}: {step}");
        }
        assert!(step["parameters"].is_object());
        assert!(step["iterations"].is_u64());
        assert!(step["j_after"].is_f64());
    }
    for step in &steps[1..] {
        assert!(step["j_before"].is_f64());
        assert!(step["j_after"].as_f64() <= step["j_before"].as_f64());
        assert!(step["termination"].is_string());
        assert!(step["iterations"].as_u64().unwrap() >= 1);
    }
}

fn matrix(doc: &Value) -> [[f64; 3]; 3] {
    let m = &doc["matrix"];
    [0, 1, 2].map(|i| [0, 1, 2].map(|j| m[i][j].as_f64().unwrap()))
}

fn offset(doc: &Value) -> [f64; 3] {
    [0, 1, 2].map(|i| doc["offset"][i].as_f64().unwrap())
}

/// Relative spread (std / mean) of |m · (x − offset)| over the samples.
fn radius_spread(m: &[[f64; 3]; 3], x0: &[f64; 3], xs: &[[f64; 3]]) -> f64 {
    let radii: Vec<f64> = xs
        .iter()
        .map(|x| {
            let d = [x[0] - x0[0], x[1] - x0[1], x[2] - x0[2]];
            (0..3)
                .map(|i| {
                    let c = m[i][0] * d[0] + m[i][1] * d[1] + m[i][2] * d[2];
                    c * c
                })
                .sum::<f64>()
                .sqrt()
        })
        .collect();
    let n = radii.len() as f64;
    let mean = radii.iter().sum::<f64>() / n;
    let var = radii.iter().map(|r| (r - mean).powi(2)).sum::<f64>() / n;
    var.sqrt() / mean
}

#[test]
fn json_file_has_the_documented_schema_and_a_row_major_matrix() {
    let dir = tempfile::tempdir().unwrap();
    let json = dir.path().join("cal.json");
    let o = run(&[
        "calibrate",
        "--method",
        "paper",
        s(&sample_path()),
        "--json",
        s(&json),
    ]);
    assert_eq!(code(&o), 0, "{}", stderr(&o));
    assert!(stdout(&o).contains("step 1: ellipsoid"));
    let doc: Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    check_schema(&doc);
    assert!(doc.get("truth").is_none());

    // x_c = matrix · (x − offset) lies on a sphere: |x_c| is nearly constant.
    let samples = magcal_cli::csv_input::read_path(&sample_path()).unwrap();
    let (m, x0) = (matrix(&doc), offset(&doc));
    let spread = radius_spread(&m, &x0, &samples.mag);
    assert!(spread < 2e-3, "relative spread of |x_c| = {spread}");

    // Row-major: the matrix is the true correction up to a scale factor
    // (the paper normalises one scale factor to 1); its transpose is not.
    let truth = dir.path().join("truth.json");
    let o = run(&[
        "simulate",
        "--seed",
        "2026",
        "--out",
        s(&dir.path().join("s.csv")),
        "--truth",
        s(&truth),
    ]);
    assert_eq!(code(&o), 0, "{}", stderr(&o));
    let t: Value = serde_json::from_str(&std::fs::read_to_string(&truth).unwrap()).unwrap();
    let tc = [0, 1, 2].map(|i| [0, 1, 2].map(|j| t["correction"][i][j].as_f64().unwrap()));
    let mt = [0, 1, 2].map(|i| [0, 1, 2].map(|j| m[j][i]));
    let (d, d_t) = (scaled_distance(&m, &tc), scaled_distance(&mt, &tc));
    assert!(d < 0.01, "distance to the true correction {d}");
    assert!(d_t > 5.0 * d, "transposed: {d_t} vs {d}");
}

/// Largest entry of `|c·a − b|` with `c` the least-squares scale.
fn scaled_distance(a: &[[f64; 3]; 3], b: &[[f64; 3]; 3]) -> f64 {
    let (mut ab, mut aa) = (0.0, 0.0);
    for i in 0..3 {
        for j in 0..3 {
            ab += a[i][j] * b[i][j];
            aa += a[i][j] * a[i][j];
        }
    }
    let c = ab / aa;
    let mut worst = 0.0_f64;
    for i in 0..3 {
        for j in 0..3 {
            worst = worst.max((c * a[i][j] - b[i][j]).abs());
        }
    }
    worst
}

#[test]
fn json_to_stdout_and_report_to_stderr() {
    let o = run(&[
        "calibrate",
        "--method",
        "paper",
        s(&sample_path()),
        "--json",
        "-",
    ]);
    assert_eq!(code(&o), 0, "{}", stderr(&o));
    let doc: Value = serde_json::from_str(&stdout(&o)).expect("stdout is JSON");
    check_schema(&doc);
    assert!(
        stderr(&o).contains("step 3: non_orthogonality"),
        "{}",
        stderr(&o)
    );
    // the library reads it back
    let back = magcal_cli::json::CalibrationDoc::from_json(&stdout(&o)).unwrap();
    let cal = back.to_calibration().unwrap();
    assert_eq!(cal.method, magcal_core::Method::Paper);
}

#[test]
fn truth_gives_the_heading_error() {
    let dir = tempfile::tempdir().unwrap();
    let (csv, truth) = (dir.path().join("s.csv"), dir.path().join("truth.json"));
    let o = run(&[
        "simulate",
        "--seed",
        "2026",
        "--out",
        s(&csv),
        "--truth",
        s(&truth),
    ]);
    assert_eq!(code(&o), 0, "{}", stderr(&o));
    let t: Value = serde_json::from_str(&std::fs::read_to_string(&truth).unwrap()).unwrap();
    assert_eq!(t["schema"], "magcal.truth/1");
    assert_eq!(t["seed"], 2026);
    for key in [
        "offset",
        "distortion",
        "correction",
        "field",
        "noise_sigma",
        "n_samples",
    ] {
        assert!(t.get(key).is_some(), "truth lacks {key}");
    }
    assert_eq!(t["correction"].as_array().unwrap().len(), 3);
    assert_eq!(t["field"]["inclination_deg"], 71.0);

    let o = run(&[
        "calibrate",
        "--method",
        "paper",
        s(&sample_path()),
        "--truth",
        s(&truth),
        "--json",
        "-",
    ]);
    assert_eq!(code(&o), 0, "{}", stderr(&o));
    let doc: Value = serde_json::from_str(&stdout(&o)).unwrap();
    let err = doc["truth"]["heading_error_deg"].as_f64().unwrap();
    assert!(err > 0.0 && err < 1.0, "heading error {err} deg");
    assert!(doc["truth"]["max_heading_error_deg"].as_f64().unwrap() >= err);
    assert!(stderr(&o).contains("heading error"), "{}", stderr(&o));
}

#[test]
fn variance_functional() {
    let o = run(&[
        "calibrate",
        "--method",
        "paper",
        s(&sample_path()),
        "--functional",
        "variance",
        "--json",
        "-",
    ]);
    assert_eq!(code(&o), 0, "{}", stderr(&o));
    assert!(stderr(&o).starts_with("method: paper (functional: variance)\n"));
    check_schema(&serde_json::from_str(&stdout(&o)).unwrap());
}

#[test]
fn missing_file_is_exit_2() {
    let o = run(&["calibrate", "/nonexistent/log.csv"]);
    assert_eq!(code(&o), 2);
    let err = stderr(&o);
    assert!(err.starts_with("magcal: "), "{err}");
    assert!(err.contains("/nonexistent/log.csv"), "{err}");
    // The operating system's reason once, not quoted twice.
    assert_eq!(err.matches("os error 2").count(), 1, "{err}");
    assert!(stdout(&o).is_empty());
}

#[test]
fn a_panic_exits_3_with_one_line_asking_for_a_report() {
    let o = cargo_bin_cmd!("magcal")
        .args(["calibrate", s(&sample_path())])
        .env("MAGCAL_TEST_PANIC", "1")
        .output()
        .expect("magcal runs");
    assert_eq!(code(&o), 3, "{}", stderr(&o));
    let err = stderr(&o);
    assert!(
        err.starts_with("magcal: internal error (please report it"),
        "{err}"
    );
    assert!(err.contains("MAGCAL_TEST_PANIC is set"), "{err}");
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(stdout(&o).is_empty());
}

#[test]
fn missing_truth_file_is_exit_2() {
    let o = run(&[
        "calibrate",
        "--method",
        "paper",
        s(&sample_path()),
        "--truth",
        "/nonexistent/truth.json",
    ]);
    assert_eq!(code(&o), 2, "{}", stderr(&o));
    assert!(stderr(&o).contains("truth"));
}

#[test]
fn usage_errors_are_exit_2() {
    assert_eq!(code(&run(&[])), 2);
    assert_eq!(code(&run(&["frobnicate"])), 2);
    assert_eq!(code(&run(&["calibrate", "x.csv", "--method", "magic"])), 2);
    assert_eq!(
        code(&run(&["calibrate", "x.csv", "--functional", "median"])),
        2
    );
    assert_eq!(code(&run(&["simulate", "--out", "x.csv"])), 2); // no seed
    let o = run(&["simulate", "--seed", "1", "--out", "-", "--noise", "-1"]);
    assert_eq!(code(&o), 2);
    assert!(stderr(&o).contains("--noise"), "{}", stderr(&o));
    assert_eq!(code(&run(&["--help"])), 0);
    assert_eq!(code(&run(&["calibrate", "--help"])), 0);
}

#[test]
fn missing_mx_column_names_the_columns() {
    let dir = tempfile::tempdir().unwrap();
    let p = write(dir.path(), "bad.csv", "t,my,mz,qw\n0,1,2,3\n");
    let o = run(&["calibrate", "--method", "paper", s(&p)]);
    assert_eq!(code(&o), 2);
    let err = stderr(&o);
    assert!(err.contains("missing required column mx"), "{err}");
    assert!(err.contains("t, my, mz, qw"), "{err}");
}

/// The sample with the `turn` field rewritten by `relabel`.
fn relabelled(relabel: impl Fn(&str) -> &'static str) -> String {
    let (header, rows) = sample_rows();
    let mut out = format!("{header}\n");
    for r in rows {
        let (rest, turn) = r.rsplit_once(',').unwrap();
        out.push_str(&format!("{rest},{}\n", relabel(turn)));
    }
    out
}

#[test]
fn only_the_z_turn_labelled_detects_the_others_and_says_so() {
    // The sample has an accelerometer: the unlabelled turns are detected
    // (issue 11); the report says which turns were labelled.
    let dir = tempfile::tempdir().unwrap();
    let text = relabelled(|t| if t == "z" { "z" } else { "" });
    let p = write(dir.path(), "z_only.csv", &text);
    let o = run(&["calibrate", "--method", "paper", s(&p)]);
    assert_eq!(code(&o), 0, "{}", stderr(&o));
    let out = stdout(&o);
    assert!(
        out.contains("turns labelled in the input: z; detected from the accelerometer"),
        "{out}"
    );
}

#[test]
fn no_turn_column_is_exit_1() {
    let dir = tempfile::tempdir().unwrap();
    let (_, rows) = sample_rows();
    let mut text = "t,mx,my,mz\n".to_string();
    for r in rows {
        let f: Vec<&str> = r.split(',').collect();
        text.push_str(&format!("{},{},{},{}\n", f[0], f[1], f[2], f[3]));
    }
    let p = write(dir.path(), "no_turns.csv", &text);
    let o = run(&["calibrate", "--method", "paper", s(&p)]);
    assert_eq!(code(&o), 1, "{}", stderr(&o));
    assert!(stderr(&o).contains("turn"), "{}", stderr(&o));
}

#[test]
fn planar_data_is_exit_1() {
    let dir = tempfile::tempdir().unwrap();
    let (header, rows) = sample_rows();
    let mut text = format!("{header}\n");
    for r in rows.iter().filter(|r| r.ends_with(",z")) {
        text.push_str(r);
        text.push('\n');
    }
    let p = write(dir.path(), "planar.csv", &text);
    let o = run(&["calibrate", "--method", "paper", s(&p)]);
    assert_eq!(code(&o), 1, "{}", stderr(&o));
    let err = stderr(&o);
    assert!(err.starts_with("magcal: cannot calibrate"), "{err}");
    assert!(err.contains("turn"), "{err}");
}

#[test]
fn too_few_samples_is_exit_1() {
    let dir = tempfile::tempdir().unwrap();
    let (header, rows) = sample_rows();
    let mut text = format!("{header}\n");
    for r in rows.iter().step_by(240).take(9) {
        text.push_str(r);
        text.push('\n');
    }
    let p = write(dir.path(), "few.csv", &text);
    let o = run(&["calibrate", "--method", "paper", s(&p)]);
    assert_eq!(code(&o), 1, "{}", stderr(&o));
    assert!(stderr(&o).contains("samples"), "{}", stderr(&o));
}

#[test]
fn nan_in_mz_names_the_line() {
    let dir = tempfile::tempdir().unwrap();
    let text = sample_text();
    // replace mz of the 101st data row
    let mut lines: Vec<String> = text.lines().map(str::to_string).collect();
    let first_data = lines.iter().position(|l| l.starts_with("t,")).unwrap() + 1;
    let k = first_data + 100;
    let mut f: Vec<String> = lines[k].split(',').map(str::to_string).collect();
    f[3] = "nan".into();
    lines[k] = f.join(",");
    let p = write(dir.path(), "nan.csv", &(lines.join("\n") + "\n"));
    let o = run(&["calibrate", "--method", "paper", s(&p)]);
    assert_eq!(code(&o), 1, "{}", stderr(&o));
    let err = stderr(&o);
    let line = k + 1;
    assert!(err.contains(&format!("line {line}, column mz")), "{err}");
    assert!(err.contains("remove"), "{err}");
}

#[test]
fn unparseable_number_is_exit_2_with_line_and_column() {
    let dir = tempfile::tempdir().unwrap();
    let p = write(dir.path(), "bad.csv", "# c\nmx,my,mz\n1,2,3\n1,2,three\n");
    let o = run(&["calibrate", "--method", "paper", s(&p)]);
    assert_eq!(code(&o), 2);
    assert!(
        stderr(&o).contains("line 4, column mz: 'three' is not a number"),
        "{}",
        stderr(&o)
    );
}

#[test]
fn comments_extra_columns_and_any_column_order_are_accepted() {
    let dir = tempfile::tempdir().unwrap();
    let (_, rows) = sample_rows();
    // columns reordered, renamed in upper case, plus quaternion columns
    let mut text = "# logged by a test\nqw,qx,TURN,MZ,MY,MX,extra\n".to_string();
    for (i, r) in rows.iter().enumerate() {
        let f: Vec<&str> = r.split(',').collect();
        if i == 500 {
            text.push_str("# a comment in the middle\n");
        }
        text.push_str(&format!(
            "1.0,0.0,{},{},{},{},abc\n",
            f[10], f[3], f[2], f[1]
        ));
    }
    let p = write(dir.path(), "extra.csv", &text);
    let a = run(&["calibrate", "--method", "paper", s(&p), "--json", "-"]);
    assert_eq!(code(&a), 0, "{}", stderr(&a));
    assert!(
        stderr(&a).contains("ignored columns: qw, qx, extra"),
        "{}",
        stderr(&a)
    );
    let b = run(&[
        "calibrate",
        "--method",
        "paper",
        s(&sample_path()),
        "--json",
        "-",
    ]);
    let (da, db): (Value, Value) = (
        serde_json::from_str(&stdout(&a)).unwrap(),
        serde_json::from_str(&stdout(&b)).unwrap(),
    );
    assert_eq!(da["offset"], db["offset"]);
    assert_eq!(da["matrix"], db["matrix"]);
}

#[test]
fn simulate_to_stdout_is_deterministic() {
    let args = [
        "simulate",
        "--seed",
        "7",
        "--samples-per-turn",
        "50",
        "--out",
        "-",
    ];
    let (a, b) = (run(&args), run(&args));
    assert_eq!(code(&a), 0, "{}", stderr(&a));
    assert_eq!(a.stdout, b.stdout);
    let text = stdout(&a);
    assert!(
        text.contains(
            "# regenerate: magcal simulate --seed 7 --samples-per-turn 50 --out FILE.csv\n"
        )
    );
    assert!(text.contains("\nt,mx,my,mz,ax,ay,az,gx,gy,gz,turn\n"));
    assert_eq!(
        text.lines().filter(|l| !l.starts_with('#')).count(),
        1 + 150
    );
    let c = run(&[
        "simulate",
        "--seed",
        "8",
        "--samples-per-turn",
        "50",
        "--out",
        "-",
    ]);
    assert_ne!(a.stdout, c.stdout);
}

#[test]
fn default_method_is_auto_and_reports_quality_and_uncertainty() {
    let dir = tempfile::tempdir().unwrap();
    let truth = dir.path().join("truth.json");
    let out = dir.path().join("s.csv");
    assert_eq!(
        code(&run(&[
            "simulate",
            "--seed",
            "2026",
            "--out",
            s(&out),
            "--truth",
            s(&truth)
        ])),
        0
    );
    // The sample has an accelerometer: auto picks accel.
    let o = run(&[
        "calibrate",
        s(&sample_path()),
        "--truth",
        s(&truth),
        "--json",
        "-",
    ]);
    assert_eq!(code(&o), 0, "{}", stderr(&o));
    let doc: Value = serde_json::from_str(&stdout(&o)).unwrap();
    assert_eq!(doc["method"], "accel");
    let q = &doc["quality"];
    assert!(q["residual_rms"].as_f64().unwrap() < 0.01);
    assert!((q["inclination_deg"].as_f64().unwrap() - 71.0).abs() < 0.5);
    assert!(q["coverage"]["fraction"].as_f64().unwrap() > 0.2);
    let u = &doc["uncertainty"];
    assert_eq!(u["basis"], "fisher");
    let predicted = u["predicted_heading_error_deg"].as_f64().unwrap();
    let observed = doc["truth"]["heading_error_deg"].as_f64().unwrap();
    assert!(observed < 0.05, "auto heading error {observed} deg");
    assert!(predicted > 0.0 && predicted < 0.1, "predicted {predicted}");
    // Every method is reachable by name.
    for m in [
        "paper", "full", "mle", "accel", "sphere", "diag", "sym", "auto",
    ] {
        let o = run(&["calibrate", "--method", m, s(&sample_path()), "--json", "-"]);
        assert_eq!(code(&o), 0, "{m}: {}", stderr(&o));
        let doc: Value = serde_json::from_str(&stdout(&o)).unwrap();
        if m != "auto" {
            assert_eq!(doc["method"], m);
        }
    }
}

#[test]
fn plot_writes_an_svg_figure() {
    let dir = tempfile::tempdir().unwrap();
    let svg = dir.path().join("fig.svg");
    let o = run(&[
        "calibrate",
        "--method",
        "paper",
        s(&sample_path()),
        "--plot",
        s(&svg),
    ]);
    assert_eq!(code(&o), 0, "{}", stderr(&o));
    let text = std::fs::read_to_string(&svg).unwrap();
    assert!(
        text.starts_with("<svg") || text.contains("<svg"),
        "not an SVG"
    );
    assert!(
        text.len() > 10_000,
        "figure too small: {} bytes",
        text.len()
    );
    assert!(text.contains("step"), "no step panels");
    // The CLI says where it wrote the figure.
    assert!(
        stderr(&o).contains(&format!("wrote {}", svg.display())),
        "{}",
        stderr(&o)
    );
    // A correct three-turn recording is complete for the paper's method.
    assert!(
        text.contains("complete: turn x 12/12, turn y 12/12, turn z 12/12"),
        "coverage verdict missing"
    );
}

#[test]
fn a_batch_calibrates_every_file_and_reports_each_failure_in_place() {
    let dir = tempfile::tempdir().unwrap();
    let bad = write(dir.path(), "bad.csv", "mx,my,mz\n0.1,0.2,0.3\n");
    let sample = sample_path();
    let out = run(&["calibrate", s(&sample), s(&bad), s(&sample), "--json", "-"]);
    assert_eq!(code(&out), 1, "{}", stderr(&out));
    let docs: Value = serde_json::from_str(&stdout(&out)).unwrap();
    let docs = docs.as_array().unwrap();
    assert_eq!(docs.len(), 3);
    for i in [0, 2] {
        assert_eq!(docs[i]["schema"], "magcal.calibration/1");
        assert_eq!(docs[i]["source"], s(&sample));
    }
    assert_eq!(docs[0]["offset"], docs[2]["offset"]);
    assert_eq!(docs[1]["source"], s(&bad));
    assert!(docs[1]["error"].as_str().unwrap().contains("bad.csv"));
    let err = stderr(&out);
    assert!(
        err.contains("1 of 3 files could not be calibrated"),
        "{err}"
    );
    assert!(err.contains(&format!("==> {} <==", s(&bad))), "{err}");
    // One file keeps the single-document output.
    let one = run(&["calibrate", s(&sample), "--json", "-"]);
    let doc: Value = serde_json::from_str(&stdout(&one)).unwrap();
    assert!(doc.is_object() && doc.get("source").is_none());
    // A figure or a truth is for one file.
    let svg = dir.path().join("x.svg");
    let o = run(&["calibrate", s(&sample), s(&sample), "--plot", s(&svg)]);
    assert_eq!(code(&o), 2, "{}", stderr(&o));
    assert!(stderr(&o).contains("one input file"));
}

#[test]
fn a_long_log_bin_is_condensed_in_blocks_and_still_calibrates() {
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("long.bin");
    let truth = dir.path().join("truth.json");
    // 3 × 50 000 records: more than the 131 072 kept as they are.
    let o = run(&[
        "simulate",
        "--seed",
        "5",
        "--rate",
        "2460",
        "--samples-per-turn",
        "50000",
        "--out",
        s(&log),
        "--truth",
        s(&truth),
    ]);
    assert_eq!(code(&o), 0, "{}", stderr(&o));
    let out = run(&["calibrate", s(&log), "--truth", s(&truth), "--json", "-"]);
    assert_eq!(code(&out), 0, "{}", stderr(&out));
    let doc: Value = serde_json::from_str(&stdout(&out)).unwrap();
    assert_eq!(doc["schema"], "magcal.calibration/1");
    assert_eq!(doc["reduction"]["records"], 150_000);
    assert_eq!(doc["reduction"]["block"], 2);
    assert_eq!(doc["reduction"]["blocks"], 75_000);
    assert!(
        doc["warnings"]
            .as_array()
            .unwrap()
            .iter()
            .any(|w| w.as_str().unwrap().contains("averaged in blocks of 2"))
    );
    let e = doc["truth"]["heading_error_deg"].as_f64().unwrap();
    assert!(e < 0.05, "heading error {e} deg");
    assert!(stderr(&out).contains("averaged in blocks of 2 consecutive records"));
}

/// Writes `text` to a fresh temporary file named `name` and runs
/// `magcal calibrate` on it.
fn calibrate_text(name: &str, bytes: &[u8]) -> Output {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join(name);
    std::fs::write(&p, bytes).unwrap();
    run(&["calibrate", s(&p)])
}

#[test]
fn header_only_csv_is_no_data_rows_exit_1() {
    let o = calibrate_text("h.csv", b"t,mx,my,mz\n");
    assert_eq!(code(&o), 1, "{}", stderr(&o));
    assert!(stderr(&o).contains("no data rows"), "{}", stderr(&o));
}

#[test]
fn a_first_row_of_numbers_is_no_header_row_exit_2() {
    let o = calibrate_text("n.csv", b"0.000000,-0.0361,0.52\n0.1,0.2,0.3\n");
    assert_eq!(code(&o), 2, "{}", stderr(&o));
    assert!(
        stderr(&o).contains("the file has no header row"),
        "{}",
        stderr(&o)
    );
}

// ---- format detection from the content, from a file or a pipe ----------

fn ardupilot_fixture() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/data/real/logs/ardupilot_test.BIN")
}

fn matrix_of(json: &str) -> Value {
    let v: Value = serde_json::from_str(json).expect("JSON document");
    v["matrix"].clone()
}

/// `magcal calibrate -` reads standard input through a real pipe: the
/// same calibration as from the file.
#[test]
fn calibrate_reads_a_pipe_on_stdin() {
    let from_file = run(&["calibrate", s(&sample_path()), "--json", "-"]);
    assert_eq!(code(&from_file), 0, "{}", stderr(&from_file));
    let piped = cargo_bin_cmd!("magcal")
        .args(["calibrate", "-", "--json", "-"])
        .write_stdin(std::fs::read(sample_path()).unwrap())
        .output()
        .unwrap();
    assert_eq!(code(&piped), 0, "{}", stderr(&piped));
    assert_eq!(matrix_of(&stdout(&piped)), matrix_of(&stdout(&from_file)));
}

/// `magcal calibrate <(cat x.csv)`: a FIFO is opened once, so its first
/// bytes (the format sniff) are not lost (they were: the first 8 bytes).
#[test]
fn calibrate_reads_a_process_substitution_fifo() {
    let bin = assert_cmd::cargo::cargo_bin!("magcal");
    let o = std::process::Command::new("bash")
        .arg("-c")
        .arg(format!(
            "'{}' calibrate <(cat '{}') --json -",
            bin.display(),
            sample_path().display()
        ))
        .output()
        .unwrap();
    assert_eq!(code(&o), 0, "{}", stderr(&o));
    let from_file = run(&["calibrate", s(&sample_path()), "--json", "-"]);
    assert_eq!(matrix_of(&stdout(&o)), matrix_of(&stdout(&from_file)));
}

/// A DataFlash log is detected from its content whatever its name, read,
/// and refused for the right reason (8 compass records are too few), not
/// as invalid CSV.
#[test]
fn a_dataflash_log_is_detected_by_content() {
    let dir = tempfile::tempdir().unwrap();
    let renamed = dir.path().join("flight.csv");
    std::fs::copy(ardupilot_fixture(), &renamed).unwrap();
    for p in [ardupilot_fixture(), renamed] {
        let o = run(&["calibrate", s(&p)]);
        let err = stderr(&o);
        assert_eq!(code(&o), 1, "{err}");
        assert!(!err.contains("CSV") && !err.contains("utf-8"), "{err}");
        assert!(err.starts_with("magcal: cannot calibrate"), "{err}");
    }
    // From a pipe too.
    let o = cargo_bin_cmd!("magcal")
        .args(["calibrate", "-"])
        .write_stdin(std::fs::read(ardupilot_fixture()).unwrap())
        .output()
        .unwrap();
    assert_eq!(code(&o), 1, "{}", stderr(&o));
    // A compass that is not in the log: usage error naming those that are.
    let o = run(&["calibrate", s(&ardupilot_fixture()), "--compass", "7"]);
    assert_eq!(code(&o), 2);
    assert!(
        stderr(&o).contains("compass 7 has no MAG data in this log; compasses with data: 0, 1, 2"),
        "{}",
        stderr(&o)
    );
}

#[test]
fn semicolon_and_tab_separated_files_calibrate_like_the_comma_file() {
    let comma = run(&["calibrate", "--json", "-", s(&sample_path())]);
    assert_eq!(code(&comma), 0, "{}", stderr(&comma));
    let want: Value = serde_json::from_str(&stdout(&comma)).unwrap();
    let text = sample_text();
    // Semicolons with decimal commas (a European spreadsheet), and tabs.
    let semi: String = text
        .lines()
        .map(|l| {
            if l.starts_with('#') {
                l.to_string()
            } else {
                l.replace(',', ";").replace('.', ",")
            }
        })
        .collect::<Vec<_>>()
        .join("\n");
    let tab = text.replace(',', "\t");
    for (name, body) in [("semi.csv", semi), ("tab.csv", tab)] {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join(name);
        std::fs::write(&p, body).unwrap();
        let o = run(&["calibrate", "--json", "-", s(&p)]);
        assert_eq!(code(&o), 0, "{name}: {}", stderr(&o));
        let got: Value = serde_json::from_str(&stdout(&o)).unwrap();
        assert_eq!(got["offset"], want["offset"], "{name}");
        assert_eq!(got["matrix"], want["matrix"], "{name}");
    }
}

#[test]
fn huge_and_identical_samples_name_the_real_problem_exit_1() {
    let mut big = String::from("mx,my,mz\n");
    for i in 0..200 {
        let a = i as f64 * 0.1;
        big.push_str(&format!("{}e160,{}e160,{}\n", a.cos(), a.sin(), i % 7));
    }
    let o = calibrate_text("big.csv", big.as_bytes());
    assert_eq!(code(&o), 1, "{}", stderr(&o));
    assert!(stderr(&o).contains("too large to fit"), "{}", stderr(&o));
    let mut same = String::from("mx,my,mz\n");
    for _ in 0..20 {
        same.push_str("0.1,0.2,0.3\n");
    }
    let o = calibrate_text("same.csv", same.as_bytes());
    assert_eq!(code(&o), 1, "{}", stderr(&o));
    assert!(
        stderr(&o).contains("all 20 samples are the same reading"),
        "{}",
        stderr(&o)
    );
}

#[test]
fn a_log_bin_without_records_is_no_records_exit_1() {
    let h = magcal_cli::logfile::Header::adis16480();
    let w = magcal_cli::logfile::LogWriter::create(Vec::new(), &h).unwrap();
    let bytes = w.finish().unwrap();
    let o = calibrate_text("empty.bin", &bytes);
    assert_eq!(code(&o), 1, "{}", stderr(&o));
    assert!(stderr(&o).contains("no records"), "{}", stderr(&o));
}

/// Bytes that are no format magcal reads: a clear error, exit 2, the
/// cause printed once.
#[test]
fn an_unknown_binary_is_refused_with_its_first_bytes() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("x.bin");
    std::fs::write(&p, [0x7F, b'E', b'L', b'F', 2, 1, 1, 0, 0, 0]).unwrap();
    let o = run(&["calibrate", s(&p)]);
    assert_eq!(code(&o), 2);
    let err = stderr(&o);
    assert!(
        err.contains("not a format magcal reads (its first bytes are 7F 45 4C 46 02 01 01 00)"),
        "{err}"
    );
    assert_eq!(err.matches("first bytes").count(), 1, "{err}");
}

#[test]
fn compare_tells_an_unchanged_calibration_from_a_changed_one() {
    let dir = tempfile::tempdir().unwrap();
    let a = dir.path().join("a.json");
    let o = run(&[
        "calibrate",
        "--method",
        "mle",
        s(&sample_path()),
        "--json",
        s(&a),
    ]);
    assert_eq!(code(&o), 0, "{}", stderr(&o));
    // The same calibration: no difference, within the uncertainty.
    let o = run(&["compare", s(&a), s(&a), "--json", "-"]);
    assert_eq!(code(&o), 0, "{}", stderr(&o));
    let c: serde_json::Value = serde_json::from_str(&stdout(&o)).unwrap();
    assert_eq!(c["heading_max_deg"], 0.0);
    assert_eq!(c["exceeds_uncertainty"], false);
    assert!(stderr(&o).contains("verdict: no change"), "{}", stderr(&o));
    // 2 mG more hard iron along x: changed.
    let mut doc: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&a).unwrap()).unwrap();
    let x = doc["offset"][0].as_f64().unwrap();
    doc["offset"][0] = serde_json::json!(x + 0.002);
    let b = dir.path().join("b.json");
    std::fs::write(&b, serde_json::to_string(&doc).unwrap()).unwrap();
    let o = run(&["compare", s(&a), s(&b)]);
    assert_eq!(code(&o), 0, "{}", stderr(&o));
    assert!(stdout(&o).contains("verdict: changed"), "{}", stdout(&o));
    // Not a calibration document: a usage error.
    let o = run(&["compare", s(&a), s(&sample_path())]);
    assert_eq!(code(&o), 2, "{}", stderr(&o));
}

/// A PX4 ULog is detected from its content (also from a pipe) and read:
/// its 6 sensor_mag records are refused as too few (exit 1), not as a
/// parse error; `--compass` outside the log is a usage error.
#[test]
fn a_ulog_is_read_and_refused_for_too_few_samples() {
    let p = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../tests/data/real/logs/px4_sample_log_small.ulg");
    let o = run(&["calibrate", s(&p)]);
    assert_eq!(code(&o), 1, "{}", stderr(&o));
    assert!(stderr(&o).contains("only 6 samples"), "{}", stderr(&o));
    let piped = cargo_bin_cmd!("magcal")
        .args(["calibrate", "-"])
        .write_stdin(std::fs::read(&p).unwrap())
        .output()
        .unwrap();
    assert_eq!(code(&piped), 1, "{}", stderr(&piped));
    assert!(stderr(&piped).contains("only 6 samples"));
    let o = run(&["calibrate", s(&p), "--compass", "3"]);
    assert_eq!(code(&o), 2, "{}", stderr(&o));
    assert!(
        stderr(&o).contains("compass 3 has no data"),
        "{}",
        stderr(&o)
    );
}

#[test]
fn no_robust_turns_screening_off_and_the_json_says_so() {
    let (header, rows) = sample_rows();
    let mut text = format!("{header}\n");
    for (i, r) in rows.iter().enumerate() {
        if i == 100 {
            // one gross spike: mx + 1 G
            let mut f: Vec<String> = r.split(',').map(str::to_string).collect();
            let mx: f64 = f[1].parse().unwrap();
            f[1] = format!("{}", mx + 1.0);
            text.push_str(&f.join(","));
        } else {
            text.push_str(r);
        }
        text.push('\n');
    }
    let dir = tempfile::tempdir().unwrap();
    let p = write(dir.path(), "spiked.csv", &text);
    let doc = |extra: &[&str]| -> Value {
        let mut args = vec!["calibrate", s(&p), "--method", "sym", "--json", "-"];
        args.extend_from_slice(extra);
        let o = run(&args);
        assert_eq!(code(&o), 0, "{}", stderr(&o));
        serde_json::from_str(&stdout(&o)).unwrap()
    };
    let on = doc(&[]);
    assert_eq!(on["screening"]["enabled"], true);
    assert!(on["screening"]["rejected"].as_u64().unwrap() >= 1);
    assert_eq!(
        on["screening"]["rejected"],
        on["quality"]["rejected_outliers"]
    );
    let spike = &on["screening"]["ranges"][0];
    assert_eq!(spike["first"], 100, "{spike}");
    assert_eq!(spike["kind"], "spike");
    let scores = on["model_selection"]["cv"]["scores"].as_array().unwrap();
    assert_eq!(scores.len(), 3);
    assert_eq!(scores[0]["model"], "sphere");
    assert!(on["model_selection"]["held"].as_array().unwrap().is_empty());
    let off = doc(&["--no-robust"]);
    assert_eq!(off["screening"]["enabled"], false);
    assert_eq!(off["screening"]["rejected"], 0);
    assert_eq!(off["quality"]["rejected_outliers"], 0);
}

#[test]
fn a_still_recording_is_refused_exit_1() {
    let p = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../tests/data/real/sunsided_unmoved_x_forward_head.csv");
    for method in ["auto", "sym", "mle", "accel"] {
        let o = run(&["calibrate", s(&p), "--method", method]);
        assert_eq!(code(&o), 1, "{method}: {}", stderr(&o));
        assert!(
            stderr(&o).contains("cover too few directions"),
            "{method}: {}",
            stderr(&o)
        );
    }
}
