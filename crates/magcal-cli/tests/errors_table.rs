//! docs/errors.md, row by row: every row of its table is run here and its
//! message, code and exit code checked against what magcal does.
//!
//! The test reads the table from the document, so the document cannot
//! drift from the program: a row without a case here fails, a case without
//! a row fails, and a row whose message, code or exit code is not what the
//! input gives fails. In a message, `PATH` stands for the input's path and
//! `…` for any text. The Python column is checked by
//! `tests/python/test_errors.py::test_errors_table` on the same rows.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use assert_cmd::cargo::cargo_bin_cmd;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// One row of the table.
#[derive(Debug)]
struct Row {
    number: String,
    input: String,
    message: Option<String>,
    code: Option<String>,
    exit: Option<u8>,
}

/// The text between the first pair of backticks of a cell.
fn backticked(cell: &str) -> Option<String> {
    let a = cell.find('`')?;
    let b = cell[a + 1..].find('`')?;
    Some(cell[a + 1..a + 1 + b].to_string())
}

fn table() -> Vec<Row> {
    let text = std::fs::read_to_string(root().join("docs/errors.md")).unwrap();
    let mut rows = Vec::new();
    let mut header: Option<Vec<String>> = None;
    for line in text.lines() {
        if !line.starts_with('|') {
            if header.is_some() && !rows.is_empty() {
                break;
            }
            continue;
        }
        let cells: Vec<String> = line
            .trim()
            .trim_matches('|')
            .split(" | ")
            .map(|c| c.trim().to_string())
            .collect();
        if header.is_none() {
            if cells.first().map(String::as_str) == Some("#") {
                header = Some(cells);
            }
            continue;
        }
        let h = header.as_ref().unwrap();
        if cells[0].starts_with("---") {
            continue;
        }
        assert_eq!(
            cells.len(),
            h.len(),
            "row {} of docs/errors.md has {} cells for {} columns",
            cells[0],
            cells.len(),
            h.len()
        );
        let col = |name: &str| {
            let i = h.iter().position(|c| c == name).unwrap_or_else(|| {
                panic!("docs/errors.md has no column '{name}'");
            });
            cells[i].clone()
        };
        let exit = col("exit");
        rows.push(Row {
            number: cells[0].clone(),
            input: col("bad input"),
            message: backticked(&col("message")),
            code: backticked(&col("code")),
            exit: exit.split_whitespace().next().and_then(|e| e.parse().ok()),
        });
    }
    assert!(rows.len() >= 25, "docs/errors.md lists {} rows", rows.len());
    rows
}

/// Whether `text` matches `pattern`, where `…` stands for any text.
fn matches(pattern: &str, text: &str) -> bool {
    let parts: Vec<&str> = pattern.split('…').collect();
    let mut rest = text;
    for (i, p) in parts.iter().enumerate() {
        let p = p.trim_end_matches(' ').trim_start_matches(' ');
        if p.is_empty() {
            continue;
        }
        if i == 0 && !pattern.starts_with('…') {
            let Some(r) = rest.strip_prefix(p) else {
                return false;
            };
            rest = r;
        } else {
            let Some(k) = rest.find(p) else {
                return false;
            };
            rest = &rest[k + p.len()..];
        }
    }
    parts.last().is_some_and(|l| l.trim().is_empty()) || rest.is_empty()
}

/// What an input gives.
#[derive(Debug)]
struct Outcome {
    /// The message (the stderr line after `magcal: `), if it failed.
    message: Option<String>,
    /// The error's code, or the codes of the warnings.
    codes: Vec<String>,
    /// The exit code (`None` where there is no CLI: a library call).
    exit: Option<u8>,
}

fn sample_text() -> String {
    std::fs::read_to_string(root().join("data/sample_three_turns.csv")).unwrap()
}

/// The sample's header and data rows.
fn sample_rows() -> (String, Vec<String>) {
    let text = sample_text();
    let mut lines = text.lines().filter(|l| !l.starts_with('#'));
    let header = lines.next().unwrap().to_string();
    (header, lines.map(str::to_string).collect())
}

fn csv_of(header: &str, rows: &[String]) -> String {
    let mut t = format!("{header}\n");
    for r in rows {
        t.push_str(r);
        t.push('\n');
    }
    t
}

/// The sample with its mx and my columns swapped (a mirrored magnetometer).
fn swap_mx_my(header: &str, rows: &[String]) -> String {
    let swapped: Vec<String> = rows
        .iter()
        .map(|r| {
            let mut c: Vec<&str> = r.split(',').collect();
            c.swap(1, 2);
            c.join(",")
        })
        .collect();
    csv_of(header, &swapped)
}

/// Runs `magcal calibrate PATH --json OUT [extra]` and collects the outcome.
fn calibrate(path: &Path, extra: &[&str]) -> (Outcome, String) {
    let dir = tempfile::tempdir().unwrap();
    let json = dir.path().join("out.json");
    let o = cargo_bin_cmd!("magcal")
        .arg("calibrate")
        .arg(path)
        .arg("--json")
        .arg(&json)
        .args(extra)
        .output()
        .unwrap();
    let stderr = String::from_utf8(o.stderr).unwrap();
    let exit = o.status.code().map(|c| c as u8);
    let doc: Option<serde_json::Value> = std::fs::read_to_string(&json)
        .ok()
        .map(|t| serde_json::from_str(&t).unwrap());
    let mut codes = Vec::new();
    if let Some(d) = &doc {
        if let Some(c) = d.get("code").and_then(|c| c.as_str()) {
            codes.push(c.to_string());
        }
        if let Some(ws) = d.get("warning_details").and_then(|w| w.as_array()) {
            codes.extend(ws.iter().map(|w| w["code"].as_str().unwrap().to_string()));
        }
    }
    let message = stderr
        .lines()
        .find_map(|l| l.strip_prefix("magcal: "))
        .map(str::to_string);
    (
        Outcome {
            message: if exit == Some(0) { None } else { message },
            codes,
            exit,
        },
        stderr,
    )
}

fn file(dir: &Path, name: &str, bytes: impl AsRef<[u8]>) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, bytes).unwrap();
    p
}

/// A simulated log.bin (ADIS16480 layout) of three turns.
fn log_bin(dir: &Path) -> Vec<u8> {
    let p = dir.join("sim.bin");
    let o = cargo_bin_cmd!("magcal")
        .args([
            "simulate",
            "--seed",
            "1",
            "--samples-per-turn",
            "200",
            "--out",
        ])
        .arg(&p)
        .output()
        .unwrap();
    assert!(o.status.success());
    std::fs::read(p).unwrap()
}

/// The header length of a log.bin (bytes before the first record).
fn header_len(bin: &[u8]) -> usize {
    u32::from_le_bytes(bin[12..16].try_into().unwrap()) as usize
}

/// A library call's error as the CLI would report it.
fn library(err: anyhow::Error) -> Outcome {
    Outcome {
        message: Some(magcal_cli::commands::render_error(&err)),
        codes: vec![magcal_cli::error_codes::error_code(&err).to_string()],
        exit: None,
    }
}

/// Each row's input, by the row's number.
fn case(n: &str, dir: &Path) -> (Outcome, PathBuf) {
    let (header, rows) = sample_rows();
    let csv = |name: &str, text: String| file(dir, name, text);
    let run = |p: PathBuf, extra: &[&str]| (calibrate(&p, extra).0, p);
    match n {
        "missing file" => run(dir.join("missing.csv"), &[]),
        "a directory" => run(dir.to_path_buf(), &[]),
        "empty file" => run(csv("empty.csv", String::new()), &[]),
        "header row only" => run(csv("header.csv", format!("{header}\n")), &[]),
        "no header row (the first row is numbers)" => {
            let r: Vec<String> = (0..20).map(|i| format!("{i},0.1,0.2,0.3")).collect();
            run(csv("numbers.csv", csv_of(&r[0], &r[1..])), &[])
        }
        "semicolons (decimal commas) or tabs" => {
            let semi = sample_text()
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
            run(csv("semicolons.csv", semi), &[])
        }
        "a non-numeric cell" => {
            let mut r = rows.clone();
            r[1] = "0.01,0.2,two,0.3,0,0,1,0,0,0,z".into();
            run(csv("word.csv", csv_of(&header, &r)), &[])
        }
        "a cell that is not UTF-8 (Latin-1 text)" => {
            let mut text = csv_of(&header, &rows).into_bytes();
            // Line 3's first cell gets a Latin-1 degree sign (0xB0).
            let at = text
                .iter()
                .enumerate()
                .filter(|(_, b)| **b == b'\n')
                .nth(1)
                .unwrap()
                .0
                + 1;
            text.insert(at, 0xB0);
            let path = dir.join("latin1.csv");
            std::fs::write(&path, text).unwrap();
            run(path, &[])
        }
        "NaN in mx" | "NaN in my" | "NaN in mz" | "inf in mx" | "-inf in my" | "infinity in mz" => {
            let (value, channel) = n.split_once(" in ").unwrap();
            let col = 1 + ["mx", "my", "mz"]
                .iter()
                .position(|c| *c == channel)
                .unwrap();
            let mut r = rows.clone();
            let mut cells: Vec<String> = r[1].split(',').map(str::to_string).collect();
            cells[col] = value.into();
            r[1] = cells.join(",");
            run(
                csv(&format!("nonfinite{col}{value}.csv"), csv_of(&header, &r)),
                &[],
            )
        }
        "one sample" => run(csv("one.csv", csv_of(&header, &rows[..1])), &[]),
        "twenty identical samples" => {
            let r = vec!["0,0.1,0.2,0.3".to_string(); 20];
            run(csv("same.csv", csv_of("t,mx,my,mz", &r)), &[])
        }
        "eight identical samples" => {
            let r = vec!["0,0.1,0.2,0.3".to_string(); 8];
            run(csv("eight.csv", csv_of("t,mx,my,mz", &r)), &[])
        }
        "samples of size 1e160" => {
            let r: Vec<String> = (0..50)
                .map(|i| {
                    let a = i as f64 * 0.7;
                    format!(
                        "{i},{:e},{:e},{:e}",
                        1e160 * a.cos(),
                        1e160 * a.sin(),
                        1e159 * ((i % 7) as f64 - 3.0)
                    )
                })
                .collect();
            run(csv("huge.csv", csv_of("t,mx,my,mz", &r)), &[])
        }
        "all on a plane" => {
            let r: Vec<String> = (0..200)
                .map(|i| {
                    let a = i as f64 * 0.05;
                    format!(
                        "{i},{},{},{}",
                        0.5 * a.cos(),
                        0.5 * a.sin(),
                        0.3 + 0.1 * a.cos()
                    )
                })
                .collect();
            run(csv("plane.csv", csv_of("t,mx,my,mz", &r)), &[])
        }
        "a log.bin with a header and no record" => {
            let bin = log_bin(dir);
            run(file(dir, "norecords.bin", &bin[..header_len(&bin)]), &[])
        }
        "a log.bin whose header is damaged" => {
            let mut bin = log_bin(dir);
            bin[30] ^= 0xFF; // DEC_RATE: the header CRC no longer matches
            run(file(dir, "badheader.bin", bin), &[])
        }
        "`NewtonOptions(typical_x=[1, 2])` for the paper's steps" => {
            let mut opts = magcal_core::methods::Options::default();
            opts.paper.newton.typical_x = vec![1.0, 2.0];
            let s = magcal_io::csv_input::read(sample_text().as_bytes()).unwrap();
            let e = magcal_core::methods::calibrate(magcal_core::Method::Paper, &s.input(), &opts)
                .unwrap_err();
            (library(e.into()), PathBuf::new())
        }
        "`bootstrap_runs` above 100 000" => {
            let opts = magcal_core::methods::Options {
                bootstrap_runs: 100_001,
                ..Default::default()
            };
            let s = magcal_io::csv_input::read(sample_text().as_bytes()).unwrap();
            let e = magcal_core::methods::calibrate(magcal_core::Method::Paper, &s.input(), &opts)
                .unwrap_err();
            (library(e.into()), PathBuf::new())
        }
        "Ctrl-C during a long calibration (Python)" => (
            Outcome {
                message: None,
                codes: vec![magcal_core::Error::Interrupted.code().to_string()],
                exit: None,
            },
            PathBuf::new(),
        ),
        "a bug (a panic)" => {
            let p = csv("sample.csv", sample_text());
            let o = cargo_bin_cmd!("magcal")
                .arg("calibrate")
                .arg(&p)
                .env("MAGCAL_TEST_PANIC", "1")
                .output()
                .unwrap();
            let stderr = String::from_utf8(o.stderr).unwrap();
            (
                Outcome {
                    message: stderr
                        .lines()
                        .find_map(|l| l.strip_prefix("magcal: "))
                        .map(str::to_string),
                    codes: vec![magcal_core::codes::error_code("Panic", "").to_string()],
                    exit: o.status.code().map(|c| c as u8),
                },
                p,
            )
        }
        "all on a line" => {
            // all on a line
            let r: Vec<String> = (0..100)
                .map(|i| {
                    let a = i as f64 * 0.01;
                    format!("{i},{a},{},{}", 2.0 * a, -a)
                })
                .collect();
            run(csv("line.csv", csv_of("t,mx,my,mz", &r)), &[])
        }
        "a single turn (the sample's z turn alone, `--method paper`)" => {
            // a single turn: only the z turn of the sample
            let r: Vec<String> = rows.iter().filter(|l| l.ends_with(",z")).cloned().collect();
            run(
                csv("oneturn.csv", csv_of(&header, &r)),
                &["--method", "paper"],
            )
        }
        "a half turn (the first half of each turn, `--method auto`)" => {
            let mut r = Vec::new();
            for axis in [",z", ",y", ",x"] {
                let t: Vec<String> = rows.iter().filter(|l| l.ends_with(axis)).cloned().collect();
                r.extend_from_slice(&t[..t.len() / 2]);
            }
            run(csv("halfturn.csv", csv_of(&header, &r)), &[])
        }
        "a half turn (the first half of each turn, `--method paper`)" => {
            // a half turn: the first half of each turn
            let mut r = Vec::new();
            for axis in [",z", ",y", ",x"] {
                let t: Vec<String> = rows.iter().filter(|l| l.ends_with(axis)).cloned().collect();
                r.extend_from_slice(&t[..t.len() / 2]);
            }
            run(
                csv("halfturn.csv", csv_of(&header, &r)),
                &["--method", "paper"],
            )
        }
        "saturated values (mx clipped at 60 % of its largest value)" => {
            // saturated: mx clipped at its largest value in many samples
            let max = rows
                .iter()
                .map(|l| l.split(',').nth(1).unwrap().parse::<f64>().unwrap())
                .fold(f64::MIN, f64::max);
            let clip = 0.6 * max;
            let r: Vec<String> = rows
                .iter()
                .map(|l| {
                    let mut c: Vec<String> = l.split(',').map(str::to_string).collect();
                    let v: f64 = c[1].parse().unwrap();
                    c[1] = format!("{}", v.min(clip));
                    c.join(",")
                })
                .collect();
            run(csv("saturated.csv", csv_of(&header, &r)), &[])
        }
        "a unit mix-up (the second half of the rows in milligauss)" => {
            // a unit mix-up: the second half of the rows in milligauss
            let half = rows.len() / 2;
            let r: Vec<String> = rows
                .iter()
                .enumerate()
                .map(|(i, l)| {
                    let mut c: Vec<String> = l.split(',').map(str::to_string).collect();
                    if i >= half {
                        for cell in c.iter_mut().skip(1).take(3) {
                            let v: f64 = cell.parse().unwrap();
                            *cell = format!("{}", 1000.0 * v);
                        }
                    }
                    c.join(",")
                })
                .collect();
            run(csv("units.csv", csv_of(&header, &r)), &[])
        }
        "a truncated log.bin (cut inside its last record)" => {
            let bin = log_bin(dir);
            let cut = bin.len() - 20;
            run(file(dir, "truncated.bin", &bin[..cut]), &[])
        }
        "a flipped bit in a log.bin record" => {
            let mut bin = log_bin(dir);
            let h = header_len(&bin);
            bin[h + 56 * 10 + 23] ^= 0x10; // a bit of record 10's magnetometer
            run(file(dir, "flipped.bin", bin), &[])
        }
        "a wrong magic" => {
            let mut bin = log_bin(dir);
            bin[1] = b'X';
            run(file(dir, "magic.bin", bin), &[])
        }
        "a future format version (log.bin 2.0)" => {
            let mut bin = log_bin(dir);
            bin[8] = 2;
            run(file(dir, "future.bin", bin), &[])
        }
        "a header claiming an absurd length (2³² − 1 bytes)" => {
            let mut bin = log_bin(dir);
            bin[12..16].copy_from_slice(&u32::MAX.to_le_bytes());
            run(file(dir, "absurd.bin", bin), &[])
        }
        "a serial timeout (nothing answers on the port)" => {
            use magcal_cli::device::buspirate::{BusPirate, BusPirateConfig};
            let cfg = BusPirateConfig {
                timeout: std::time::Duration::from_millis(5),
                ..Default::default()
            };
            let e = BusPirate::connect(Silent, cfg).unwrap_err();
            (library(e.into()), PathBuf::new())
        }
        "a wrong PROD_ID (0x1234)" => {
            use magcal_cli::device::adis16480::Adis16480;
            use magcal_cli::device::bus::ScriptedBus;
            let bus = ScriptedBus::new()
                .frame(0x8000, 0)
                .frame(0x7E00, 0)
                .frame(0x8003, 0x1234)
                .frame(0x7800, 0)
                .frame(0x7A00, 0)
                .frame(0x7C00, 0)
                .frame(0x8004, 0)
                .frame(0x2000, 0)
                .frame(0x0000, 0);
            let e = Adis16480::new(bus).identify().unwrap_err();
            let e = magcal_cli::commands::DeviceFailure::from_device(e);
            let exit = magcal_cli::commands::exit_code(&anyhow::Error::new(
                magcal_cli::commands::DeviceFailure {
                    message: e.message.clone(),
                    verification: e.verification,
                },
            ));
            let mut o = library(e.into());
            o.exit = Some(exit);
            (o, PathBuf::new())
        }
        "a register value out of range (a 5 gauss offset, `--registers`)" => {
            // a hard-iron offset beyond the registers' ±3.2767 gauss
            let r: Vec<String> = rows
                .iter()
                .map(|l| {
                    let mut c: Vec<String> = l.split(',').map(str::to_string).collect();
                    let v: f64 = c[1].parse().unwrap();
                    c[1] = format!("{}", v + 5.0);
                    c.join(",")
                })
                .collect();
            run(csv("offset.csv", csv_of(&header, &r)), &["--registers"])
        }
        "a truncated ArduPilot DataFlash log (its first 2000 bytes)" => {
            let data =
                std::fs::read(root().join("tests/data/real/logs/ardupilot_test.BIN")).unwrap();
            run(file(dir, "cut.BIN", &data[..2000]), &[])
        }
        "a PX4 ULog with a bad magic" => {
            let mut data =
                std::fs::read(root().join("tests/data/real/logs/px4_sample_log_small.ulg"))
                    .unwrap();
            data[4] = 0x02; // the magic's version byte
            run(file(dir, "badmagic.ulg", data), &[])
        }
        "a PX4 ULog cut short (its first 3000 bytes)" => {
            let data = std::fs::read(root().join("tests/data/real/logs/px4_sample_log_small.ulg"))
                .unwrap();
            run(file(dir, "cut.ulg", &data[..3000]), &[])
        }
        "an unknown binary format (an ELF header)" => run(
            file(dir, "elf", [0x7F, b'E', b'L', b'F', 2, 1, 1, 0, 0, 0]),
            &[],
        ),
        "a still recording: the sensor did not move (`tests/data/real/sunsided_unmoved_x_forward_head.csv`)" => {
            run(
                root().join("tests/data/real/sunsided_unmoved_x_forward_head.csv"),
                &[],
            )
        }
        "mx and my swapped (a mirrored magnetometer), nothing stated" => {
            run(csv("swapped.csv", swap_mx_my(&header, &rows)), &[])
        }
        "`--registers` for mx and my swapped, `--mag-handedness mirrored`" => run(
            csv("swapped_reg.csv", swap_mx_my(&header, &rows)),
            &["--mag-handedness", "mirrored", "--registers"],
        ),
        "a gyro unit the data contradict (`--gyro-unit deg/s` on the sample's rad/s gyro)" => run(
            csv("gyro_rad.csv", csv_of(&header, &rows)),
            &["--gyro-unit", "deg/s"],
        ),
        "bursty time stamps (`tests/data/real/sunsided_set2/rotate-ccw-around-z-pointing-up.csv`, `--accel-convention gravity`)" => {
            run(
                root().join("tests/data/real/sunsided_set2/rotate-ccw-around-z-pointing-up.csv"),
                &["--accel-convention", "gravity"],
            )
        }
        "a log.bin whose every record is damaged" => {
            let mut bin = log_bin(dir);
            let h = header_len(&bin);
            // record 5's X_MAGN_OUT is fine, but a layout-2 style NaN is
            // impossible in layout 1: make every record's CRC fail instead
            for k in 0..(bin.len() - h) / 56 {
                bin[h + 56 * k + 23] ^= 0x01;
            }
            run(file(dir, "allbad.bin", bin), &[])
        }
        other => panic!(
            "docs/errors.md row '{other}' has no case in crates/magcal-cli/tests/errors_table.rs"
        ),
    }
}

/// A serial line where nothing ever answers.
#[derive(Debug)]
struct Silent;

impl std::io::Read for Silent {
    fn read(&mut self, _: &mut [u8]) -> std::io::Result<usize> {
        Err(std::io::Error::new(std::io::ErrorKind::TimedOut, "timeout"))
    }
}

impl std::io::Write for Silent {
    fn write(&mut self, b: &[u8]) -> std::io::Result<usize> {
        Ok(b.len())
    }
    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

impl magcal_cli::device::buspirate::Link for Silent {
    fn set_read_timeout(&mut self, _: std::time::Duration) -> std::io::Result<()> {
        Ok(())
    }
    fn clear_input(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

#[test]
fn every_row_of_docs_errors_md_is_what_magcal_does() {
    let rows = table();
    let mut failures = BTreeMap::new();
    for row in &rows {
        let dir = tempfile::tempdir().unwrap();
        let (out, path) = case(&row.input, dir.path());
        let mut why = Vec::new();
        // (A row that calibrates quotes its warning; its code is checked.)
        if let Some(pattern) = row.message.as_ref().filter(|_| row.exit != Some(0)) {
            let pattern = pattern.replace("PATH", &path.display().to_string());
            match &out.message {
                Some(m) if matches(&pattern, m) => {}
                m => why.push(format!("message {m:?} does not match {pattern:?}")),
            }
        }
        if let Some(code) = &row.code {
            if !out.codes.iter().any(|c| c == code) {
                why.push(format!("codes {:?} do not hold {code}", out.codes));
            }
        }
        if let (Some(e), Some(got)) = (row.exit, out.exit) {
            if e != got {
                why.push(format!("exit {got}, the table says {e}"));
            }
        }
        if !why.is_empty() {
            failures.insert(format!("{} {}", row.number, row.input), why);
        }
    }
    assert!(
        failures.is_empty(),
        "docs/errors.md disagrees: {failures:#?}"
    );
}

#[test]
fn the_pattern_matcher_is_strict() {
    assert!(matches("reading PATH: cannot", "reading PATH: cannot"));
    assert!(matches("a … c", "a b c"));
    assert!(matches("… c", "a b c"));
    assert!(!matches("a … d", "a b c"));
    assert!(!matches("b", "a b"));
    assert!(matches("a …", "a b"));
}

/// Every code of the tables is documented, and every code the document
/// names exists.
#[test]
fn every_code_is_listed_in_docs_errors_md() {
    let text = std::fs::read_to_string(root().join("docs/errors.md")).unwrap();
    let known: Vec<&str> = magcal_core::codes::ERROR_CODES
        .iter()
        .map(|r| r.code)
        .chain(magcal_core::codes::WARNING_CODES.iter().map(|r| r.code))
        .collect();
    for c in &known {
        assert!(
            text.contains(&format!("`{c}`")),
            "{c} is not in docs/errors.md"
        );
    }
    for w in text.split('`') {
        let is_code = w.len() > 5
            && (w.starts_with('E') || w.starts_with('W'))
            && w[1..4].bytes().all(|b| b.is_ascii_digit())
            && w.as_bytes()[4] == b'-';
        if is_code && !w.ends_with("-unclassified") {
            assert!(
                known.contains(&w),
                "docs/errors.md names {w}, which no rule has"
            );
        }
    }
}
