//! `full`: the whole Cholesky factor and the alignment rotation in closed
//! form (algorithm.md §6).
//!
//! Step 1 fits `S = UᵀU`; every `T = D U` with `D` a rotation is equally
//! consistent with the ellipsoid (eq. 9). In the sphere space
//! `y = U (x − x0)` the samples of the turn about body axis `e_k` lie on a
//! circle whose plane normal `n_k` must map onto `±e_k`. Finding the
//! rotation that best maps the three measured normals onto the three body
//! axes is Wahba's problem, solved by one SVD with the determinant fixed.
//!
//! Each normal is oriented towards its circle (so `n_k · y > 0`), and
//! `D n_k = σ e_k` with one common sign σ; of the two σ the one whose
//! proper rotation leaves the smaller residual is taken. The residual
//! refuses turns that do not fit three perpendicular body axes at all
//! (mislabelled turns). It cannot refuse a mirrored (left-handed) sensor:
//! for one, the *other* σ gives a proper rotation `−D` that fits exactly as
//! well — the data determine only the product of the handedness, the
//! hemisphere and the held axes' pointing. σ is therefore not the
//! hemisphere: the pipeline settles the signs from the statements
//! (`--hemisphere`, `--location`, `--mag-handedness`) and the data
//! ([`crate::conventions`]), refuses when they are not settled, and turns
//! the correction into the mirrored one (det T < 0) when they say so.

use nalgebra::{Matrix3, SymmetricEigen, Vector3};

use crate::error::{Error, Result};
use crate::geometry::Axis;
use crate::methods::functional::TurnSamples;
use crate::methods::paper::Step1;

/// Largest angle, degrees, between a rotated turn normal and its body axis
/// for the alignment to be accepted.
pub const MAX_ALIGNMENT_RESIDUAL_DEG: f64 = 10.0;

/// The closed-form alignment.
#[derive(Debug, Clone, PartialEq)]
pub struct Alignment {
    /// The rotation `D` (`T = D U`).
    pub rotation: Matrix3<f64>,
    /// Sign of the vertical field along the turn axes: +1 when it points
    /// along them (northern hemisphere, axes down), −1 otherwise.
    pub vertical_sign: f64,
    /// Unit plane normals of the three turns in sphere space (x, y, z),
    /// oriented towards their circles.
    pub normals: [Vector3<f64>; 3],
    /// Angle between `D n_k` and `σ e_k`, degrees, per turn.
    pub residual_deg: [f64; 3],
    /// Inclination seen in each turn, radians (`asin(σ · n_k · centroid)`).
    pub inclination_per_turn: [f64; 3],
    /// Their mean, radians.
    pub inclination: f64,
}

/// Best rotation `D` with `D a_k ≈ b_k` (Wahba's problem, equal weights):
/// `B = Σ b_k a_kᵀ = U Σ Vᵀ`, `D = U diag(1, 1, det(U Vᵀ)) Vᵀ`.
///
/// # Examples
/// ```
/// use magcal_core::methods::full::wahba;
/// use magcal_core::geometry::rotation_from_angles;
/// let r = rotation_from_angles([0.1, -0.2, 0.3]);
/// let a = [nalgebra::Vector3::x(), nalgebra::Vector3::y(), nalgebra::Vector3::z()];
/// let b = a.map(|v| r * v);
/// assert!((wahba(&a, &b) - r).norm() < 1e-12);
/// ```
pub fn wahba(a: &[Vector3<f64>], b: &[Vector3<f64>]) -> Matrix3<f64> {
    let mut m = Matrix3::zeros();
    for (ak, bk) in a.iter().zip(b) {
        m += bk * ak.transpose();
    }
    let svd = m.svd(true, true);
    let u = svd.u.expect("u requested");
    let v_t = svd.v_t.expect("v requested");
    let d = (u * v_t).determinant().signum();
    u * Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, d)) * v_t
}

/// Plane through a turn's points in sphere space: unit normal oriented so
/// that `normal · centroid > 0`, and that offset.
pub(crate) fn turn_plane(points: &[Vector3<f64>]) -> (Vector3<f64>, f64) {
    let n = points.len() as f64;
    let c = points.iter().sum::<Vector3<f64>>() / n;
    let mut scatter = Matrix3::zeros();
    for p in points {
        let d = p - c;
        scatter += d * d.transpose();
    }
    let eig = SymmetricEigen::new(scatter);
    let k = eig.eigenvalues.imin();
    let mut normal = eig.eigenvectors.column(k).into_owned();
    if normal.dot(&c) < 0.0 {
        normal = -normal;
    }
    (normal, normal.dot(&c))
}

/// Aligns the sphere space of step 1 to the body axes from the three
/// labelled turns (algorithm.md §6).
///
/// # Errors
/// The turn refusals of [`TurnSamples::new`], and
/// [`Error::AxesInconsistent`] when no sign of the vertical field gives a
/// proper rotation within [`MAX_ALIGNMENT_RESIDUAL_DEG`].
pub fn align(samples: &[[f64; 3]], labels: &[Option<Axis>], step1: &Step1) -> Result<Alignment> {
    let turns = TurnSamples::new(samples, labels, &step1.fit.offset, &step1.u)?;
    let planes = Axis::ALL.map(|axis| turn_plane(turns.turn(axis)));
    let normals = planes.map(|(n, _)| n);
    let axes = Axis::ALL.map(Axis::unit);
    let mut best: Option<(f64, Matrix3<f64>, [f64; 3], f64)> = None;
    for sign in [1.0, -1.0] {
        let targets = axes.map(|e| e * sign);
        let d = wahba(&normals, &targets);
        let res = [0, 1, 2].map(|k| {
            let c = (d * normals[k]).dot(&targets[k]).clamp(-1.0, 1.0);
            c.acos().to_degrees()
        });
        let worst = res.iter().copied().fold(0.0, f64::max);
        if best.as_ref().is_none_or(|b| worst < b.0) {
            best = Some((worst, d, res, sign));
        }
    }
    let (worst, rotation, residual_deg, vertical_sign) = best.expect("two candidates");
    if !(worst <= MAX_ALIGNMENT_RESIDUAL_DEG) {
        return Err(Error::AxesInconsistent {
            residual_deg: worst,
        });
    }
    let inclination_per_turn =
        planes.map(|(_, offset)| (vertical_sign * offset).clamp(-1.0, 1.0).asin());
    let inclination = inclination_per_turn.iter().sum::<f64>() / 3.0;
    Ok(Alignment {
        rotation,
        vertical_sign,
        normals,
        residual_deg,
        inclination_per_turn,
        inclination,
    })
}

/// The `full` correction `T = D U` (unit field) and its alignment.
///
/// # Errors
/// As [`align`].
///
/// # Examples
/// ```
/// use magcal_core::methods::{full, paper};
/// use magcal_core::simulate::{SimConfig, simulate};
/// let sim = simulate(&SimConfig::paper_protocol(5)).unwrap();
/// let s1 = paper::step1(&sim.mag, magcal_core::fit::Solver::Qr).unwrap();
/// let (t, a) = full::correction(&sim.mag, &sim.turns, &s1).unwrap();
/// assert_eq!(a.vertical_sign, 1.0);
/// assert!((a.inclination.to_degrees() - 71.0).abs() < 0.5);
/// assert!(sim.truth.heading_error_deg(&s1.fit.offset, &t) < 0.3);
/// ```
pub fn correction(
    samples: &[[f64; 3]],
    labels: &[Option<Axis>],
    step1: &Step1,
) -> Result<(Matrix3<f64>, Alignment)> {
    let a = align(samples, labels, step1)?;
    Ok((a.rotation * step1.u, a))
}

use crate::calibration::{Method, ParamValue};
use crate::methods::estimator::{
    Estimator, Outcome, closed_form_step, ellipsoid_step, need_labels, rotation_params,
};
use crate::methods::{Input, Options};
/// `full` as the pipeline runs it: step 1, the closed-form alignment and
/// their step reports.
#[derive(Debug, Clone, Copy)]
pub(crate) struct FullMethod;

impl Estimator for FullMethod {
    fn run(
        &self,
        input: &Input<'_>,
        labels: Option<&[Option<Axis>]>,
        _opts: &Options,
    ) -> Result<Outcome> {
        let mag = input.mag;
        let labels = need_labels(labels)?;
        let (s1, t, a) = run_full(mag, labels)?;
        let mut params = rotation_params(&a.rotation);
        params.push(("vertical_sign".into(), ParamValue::Scalar(a.vertical_sign)));
        params.push((
            "residual_deg".into(),
            ParamValue::Vector(a.residual_deg.to_vec()),
        ));
        params.push((
            "inclination_per_turn_deg".into(),
            ParamValue::Vector(
                a.inclination_per_turn
                    .iter()
                    .map(|v| v.to_degrees())
                    .collect(),
            ),
        ));
        let steps = vec![
            ellipsoid_step(&s1.fit, &s1.u),
            closed_form_step("alignment", "algorithm.md 6 (Wahba)", params),
        ];
        let mut o = Outcome::new(
            s1.fit.offset,
            t,
            steps,
            Some(a.inclination),
            None,
            s1.fit.rcond,
            Method::Full,
        );
        o.warnings = alignment_warnings(&a);
        Ok(o)
    }
}

/// Step 1 and the closed-form alignment: the start of `full` and `mle`.
pub(crate) fn run_full(
    mag: &[[f64; 3]],
    labels: &[Option<Axis>],
) -> Result<(Step1, Matrix3<f64>, Alignment)> {
    let s1 = crate::methods::paper::step1(mag, crate::fit::Solver::Auto)?;
    let (t, a) = correction(mag, labels, &s1)?;
    Ok((s1, t, a))
}

/// Warnings about an alignment rotation that is implausibly large for a
/// sensor mounted square to the body.
pub(crate) fn alignment_warnings(a: &Alignment) -> Vec<String> {
    let angle = crate::geometry::rotation_angle(&a.rotation).to_degrees();
    let mut w = Vec::new();
    if angle > 30.0 {
        let mut msg = format!(
            "the sensor axes are rotated by {angle:.0} degrees from the body axes: expected if the sensor is mounted rotated, otherwise the turns are mislabelled"
        );
        if a.vertical_sign < 0.0 {
            msg.push_str(
                ", or — since the vertical field came out pointing up — one sensor axis is flipped (a left-handed triad): in the northern hemisphere with the axes held down, check the sensor's axis signs",
            );
        }
        w.push(msg);
    }
    w
}
