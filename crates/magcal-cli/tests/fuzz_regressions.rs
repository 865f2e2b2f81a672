//! The fuzz targets' bodies (`fuzz/bodies/`) run by stable `cargo test` on
//! every input committed for them: the minimised corpora
//! (`fuzz/corpus/<target>/`) and every input that once crashed a target
//! (`tests/data/fuzz/<target>/`, each named after what it found). A body
//! panics on a bug, so a regression fails here without a nightly toolchain.
//! See docs/reliability.md.

use std::path::{Path, PathBuf};

#[path = "../../../fuzz/bodies/calibrate.rs"]
mod calibrate;
#[path = "../../../fuzz/bodies/csv.rs"]
mod csv;
#[path = "../../../fuzz/bodies/dataflash.rs"]
mod dataflash;
#[cfg(feature = "device")]
#[path = "../../../fuzz/bodies/device.rs"]
mod device;
#[path = "../../../fuzz/bodies/json.rs"]
mod json;
#[path = "../../../fuzz/bodies/logbin.rs"]
mod logbin;
#[path = "../../../fuzz/bodies/ulog.rs"]
mod ulog;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// Runs `body` on every file for `target`; returns how many there were.
fn run_all(target: &str, body: fn(&[u8])) -> usize {
    let mut n = 0;
    for dir in [
        root().join("fuzz/corpus").join(target),
        root().join("tests/data/fuzz").join(target),
    ] {
        let Ok(entries) = std::fs::read_dir(&dir) else {
            continue;
        };
        let mut files: Vec<PathBuf> = entries.map(|e| e.unwrap().path()).collect();
        files.sort();
        for f in files {
            let data = std::fs::read(&f).unwrap();
            let r = std::panic::catch_unwind(|| body(&data));
            assert!(r.is_ok(), "fuzz target {target} fails on {}", f.display());
            n += 1;
        }
    }
    n
}

macro_rules! target {
    ($name:ident, $min:expr) => {
        #[test]
        fn $name() {
            let n = run_all(stringify!($name), $name::run);
            assert!(
                n >= $min,
                "only {n} committed inputs for {}: the corpus is missing",
                stringify!($name)
            );
        }
    };
}

target!(logbin, 5);
target!(csv, 5);
target!(json, 3);
target!(dataflash, 2);
target!(ulog, 2);
#[cfg(feature = "device")]
target!(device, 3);
target!(calibrate, 3);
