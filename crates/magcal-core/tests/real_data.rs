//! Real recordings from public repositories (licences in each file's
//! header, copied with the files into `tests/data/real/`). There is no
//! ground-truth calibration for them, so the checks are truth-free: after
//! calibration the field strength must be nearly constant and, with an
//! accelerometer, so must the dip angle (the angle between the field and
//! gravity).

use magcal_core::Method;
use magcal_core::methods::{Input, Options, calibrate};
use nalgebra::Vector3;

/// Reads the named columns of a project-format CSV (`#` comments, header).
fn read(path: &str, cols: &[&str]) -> Vec<Vec<f64>> {
    let full = format!(
        "{}/../../tests/data/real/{path}",
        env!("CARGO_MANIFEST_DIR")
    );
    let text = std::fs::read_to_string(&full).unwrap_or_else(|e| panic!("{full}: {e}"));
    let mut lines = text
        .lines()
        .filter(|l| !l.starts_with('#') && !l.trim().is_empty());
    let header: Vec<&str> = lines.next().unwrap().split(',').map(str::trim).collect();
    let idx: Vec<usize> = cols
        .iter()
        .map(|c| header.iter().position(|h| h == c).unwrap())
        .collect();
    lines
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            idx.iter()
                .map(|&i| f[i].trim().parse::<f64>().unwrap())
                .collect()
        })
        .collect()
}

fn spread(v: &[f64]) -> f64 {
    let m = v.iter().sum::<f64>() / v.len() as f64;
    (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / v.len() as f64).sqrt() / m.abs()
}

#[test]
fn accelerometer_and_magnetometer_by_hand() {
    let rows = read(
        "accmag_hand_sphere.csv",
        &["mx", "my", "mz", "ax", "ay", "az"],
    );
    let mag: Vec<[f64; 3]> = rows.iter().map(|r| [r[0], r[1], r[2]]).collect();
    let acc: Vec<[f64; 3]> = rows.iter().map(|r| [r[3], r[4], r[5]]).collect();
    // The field points up against this accelerometer (|I| = 18 deg): a
    // proper magnetometer in the south or a mirrored one in the north —
    // the data cannot tell, the recording does not say, and magcal refuses
    // until told. The checks below hold for either reading; take the
    // proper one.
    let e = calibrate(
        Method::Auto,
        &Input::new(&mag).with_accel(&acc),
        &Options::default(),
    )
    .unwrap_err();
    assert!(matches!(e, magcal_core::Error::Conventions(_)), "{e}");
    let mut opts = Options::default();
    opts.conventions.hemisphere = Some(magcal_core::conventions::Hemisphere::South);
    let cal = calibrate(Method::Auto, &Input::new(&mag).with_accel(&acc), &opts).unwrap();
    assert_eq!(cal.method, Method::Accel);
    let q = cal.quality.as_ref().unwrap();
    let raw_norm: Vec<f64> = mag.iter().map(|x| Vector3::from(*x).norm()).collect();
    let cor: Vec<Vector3<f64>> = mag.iter().map(|x| Vector3::from(cal.apply(*x))).collect();
    let cor_norm: Vec<f64> = cor.iter().map(|v| v.norm()).collect();
    let dip = |vs: &[Vector3<f64>]| -> Vec<f64> {
        vs.iter()
            .zip(&acc)
            .map(|(v, a)| {
                (v.dot(&(-Vector3::from(*a))) / (v.norm() * Vector3::from(*a).norm()))
                    .asin()
                    .to_degrees()
            })
            .collect()
    };
    let raw_vecs: Vec<Vector3<f64>> = mag.iter().map(|x| Vector3::from(*x) - cal.offset).collect();
    let (dip_raw, dip_cal) = (dip(&raw_vecs), dip(&cor));
    let sd = |v: &[f64]| {
        let m = v.iter().sum::<f64>() / v.len() as f64;
        (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / v.len() as f64).sqrt()
    };
    eprintln!(
        "accmag: |m| spread raw {:.4} -> {:.4}; dip sd (offset only) {:.2} deg -> {:.2} deg; inclination {:.1} deg; rejected {}; coverage {:.2}",
        spread(&raw_norm),
        spread(&cor_norm),
        sd(&dip_raw),
        sd(&dip_cal),
        q.inclination_deg.unwrap(),
        q.rejected_outliers,
        q.coverage.fraction
    );
    assert!(
        spread(&cor_norm) < 0.25 * spread(&raw_norm),
        "field strength not flattened"
    );
    assert!(sd(&dip_cal) < sd(&dip_raw), "dip angle not steadier");
    assert!(sd(&dip_cal) < 3.0, "dip sd {:.2} deg", sd(&dip_cal));
}

#[test]
fn qmc5883l_raw_counts_by_hand() {
    let rows = read("qmc5883l_hand_sphere.csv", &["mx", "my", "mz"]);
    let mag: Vec<[f64; 3]> = rows.iter().map(|r| [r[0], r[1], r[2]]).collect();
    let cal = calibrate(Method::Auto, &Input::new(&mag), &Options::default()).unwrap();
    assert!(matches!(
        cal.method,
        Method::Sym | Method::Diag | Method::Sphere
    ));
    assert!(cal.warnings.iter().any(|w| w.contains("not observable")));
    let raw: Vec<f64> = mag
        .iter()
        .map(|x| (Vector3::from(*x) - cal.offset).norm())
        .collect();
    let cor: Vec<f64> = mag
        .iter()
        .map(|x| Vector3::from(cal.apply(*x)).norm())
        .collect();
    let q = cal.quality.as_ref().unwrap();
    eprintln!(
        "qmc5883l: model {}, |m| spread (offset removed) {:.4} -> {:.4}, rejected {}, coverage {:.2}",
        cal.method,
        spread(&raw),
        spread(&cor),
        q.rejected_outliers,
        q.coverage.fraction
    );
    // The sensor is noisy: held still, its components scatter by 60-150
    // counts on a radius of about 6500 (1-2.5 %), so a few percent of
    // radial spread is what a correct fit leaves.
    assert!(spread(&cor) < 0.35 * spread(&raw));
    assert!(q.residual_rms < 0.08, "residual {}", q.residual_rms);
}
