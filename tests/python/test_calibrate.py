"""calibrate(), Calibration and the round trip on simulated data."""

from __future__ import annotations

import json

import numpy as np
import pytest

import magcal


def test_round_trip_on_simulated_data(sim: magcal.Simulation) -> None:
    for method in ["paper", "full", "mle", "auto"]:
        cal = magcal.calibrate(sim.mag, turns=sim.turns, method=method)
        assert cal.method == ("mle" if method == "auto" else method)
        truth = sim.truth
        # the offset within a few noise levels of the truth
        assert np.abs(cal.offset - truth.offset).max() < 2e-3, (method, cal.offset)
        # the matrix equals the true correction up to the output scale
        t = truth.correction
        k = np.linalg.norm(cal.matrix) / np.linalg.norm(t)
        assert np.abs(cal.matrix - k * t).max() < 0.02, method
        # the corrected field is a sphere: |x_c| nearly constant
        r = np.linalg.norm(cal.apply(sim.mag), axis=1)
        assert r.std() / r.mean() < 5e-3
        # a trustworthy heading: about twice what each method reaches on
        # seed 1 (measured: paper 0.236, full 0.083, mle and auto 0.017 deg)
        limit = {"paper": 0.5, "full": 0.2, "mle": 0.04, "auto": 0.04}[method]
        assert truth.heading_error_deg(cal.offset, cal.matrix) < limit, method


def test_mle_is_at_least_as_good_as_paper(sim: magcal.Simulation) -> None:
    paper = magcal.calibrate(sim.mag, turns=sim.turns, method="paper")
    mle = magcal.calibrate(sim.mag, turns=sim.turns, method="mle")
    e = sim.truth.heading_error_deg
    assert e(mle.offset, mle.matrix) <= e(paper.offset, paper.matrix) + 0.05


def test_apply_is_matrix_times_x_minus_offset_with_an_asymmetric_matrix() -> None:
    # An asymmetric matrix, so that a transposition anywhere cannot hide.
    offset = np.array([1.0, -2.0, 0.5])
    matrix = np.array([[1.0, 2.0, 3.0], [0.0, 1.0, 4.0], [5.0, 0.0, 1.0]])
    cal = magcal.Calibration(offset, matrix, "paper")
    assert np.array_equal(cal.matrix, matrix)  # row-major in, row-major out
    assert np.array_equal(cal.offset, offset)
    x = np.array([2.0, 0.0, 1.0])
    expected = matrix @ (x - offset)
    assert np.array_equal(expected, [1.0 + 4.0 + 1.5, 2.0 + 2.0, 5.0 + 0.5])
    np.testing.assert_allclose(cal.apply(x), expected, rtol=0, atol=1e-14)
    assert cal.apply(x).shape == (3,)
    xs = np.array([[2.0, 0.0, 1.0], [0.0, 0.0, 0.0], [1.0, -2.0, 0.5], [-3.0, 7.0, 2.0]])
    out = cal.apply(xs)
    assert out.shape == (4, 3)
    np.testing.assert_allclose(out, (xs - offset) @ matrix.T, rtol=0, atol=1e-13)
    np.testing.assert_allclose(out[2], 0.0, atol=0)
    # not the transpose
    assert not np.allclose(out, (xs - offset) @ matrix)
    # a list works as well
    np.testing.assert_allclose(cal.apply([2.0, 0.0, 1.0]), expected, atol=1e-14)


def test_apply_empty_and_shapes(paper_cal: magcal.Calibration) -> None:
    assert paper_cal.apply(np.zeros((0, 3))).shape == (0, 3)
    with pytest.raises(ValueError, match=r"\(3,\) or \(N, 3\)"):
        paper_cal.apply(np.zeros((4, 2)))
    with pytest.raises(ValueError, match=r"\(3,\) or \(N, 3\)"):
        paper_cal.apply(np.zeros(4))


def test_attributes(paper_cal: magcal.Calibration, sim: magcal.Simulation) -> None:
    cal = paper_cal
    assert cal.method == "paper"
    assert cal.offset.shape == (3,) and cal.offset.dtype == np.float64
    assert cal.matrix.shape == (3, 3) and cal.matrix.dtype == np.float64
    assert cal.n_samples == len(sim)
    assert [s.name for s in cal.steps] == ["ellipsoid", "misalignment", "non_orthogonality"]
    s2 = cal.steps[1]
    assert s2.equations == "eq. 11-12"
    assert s2.j_after is not None and s2.j_before is not None and s2.j_after < s2.j_before
    assert s2.iterations > 0 and s2.evaluations > s2.iterations
    assert s2.termination in {"gradient_tolerance", "step_tolerance", "cost_tolerance", "no_progress"}
    assert isinstance(s2.converged, bool)
    theta = s2.parameters["theta_rad"]
    assert isinstance(theta, np.ndarray) and theta.shape == (3,)
    s1 = cal.steps[0]
    assert s1.parameters["S"].shape == (3, 3)
    assert s1.termination is None and s1.iterations == 0
    assert isinstance(cal.steps[2].parameters["q12"], float)
    assert s2.to_dict()["name"] == "misalignment"
    q = cal.quality
    assert q is not None
    assert 0 < q.residual_rms < 0.01
    assert q.field_strength > 0
    assert q.inclination_deg is not None and abs(q.inclination_deg - 71.0) < 0.5
    assert 0 <= q.coverage["fraction"] <= 1
    assert q.samples_used + q.rejected_outliers == len(sim)
    # One entry per labelled turn, in body-axis order (x, y, z).
    assert [t["axis"] for t in q.turns] == ["x", "y", "z"]
    assert "residual_rms" in q.to_dict()
    u = cal.uncertainty
    assert u is not None
    assert u.offset_std.shape == (3,) and u.matrix_std.shape == (3, 3)
    assert u.noise_sigma > 0
    assert u.basis
    assert "noise_sigma" in u.to_dict()
    assert all(isinstance(w, str) for w in cal.warnings)


def test_repr_is_useful(paper_cal: magcal.Calibration) -> None:
    r = repr(paper_cal)
    assert r.startswith("Calibration(method='paper', offset=[0.12")
    assert "matrix=[[" in r and "n_samples=2160" in r and "steps=3" in r
    assert "Step(name='misalignment'" in repr(paper_cal.steps[1])
    assert repr(paper_cal.quality).startswith("Quality(residual_rms=")
    assert repr(paper_cal.uncertainty).startswith("Uncertainty(")
    assert repr(magcal.simulate(seed=2)).startswith("Simulation(seed=2, samples=2160")


def test_json_round_trip_is_the_cli_schema(paper_cal: magcal.Calibration) -> None:
    text = paper_cal.to_json()
    doc = json.loads(text)
    assert doc["schema"] == "magcal.calibration/1"
    assert doc["method"] == "paper"
    assert doc["matrix"] == paper_cal.matrix.tolist()  # rows of the matrix
    assert doc["offset"] == paper_cal.offset.tolist()
    assert [s["name"] for s in doc["steps"]] == ["ellipsoid", "misalignment", "non_orthogonality"]
    back = magcal.Calibration.from_json(text)
    assert back.method == "paper"
    assert np.array_equal(back.matrix, paper_cal.matrix)
    assert np.array_equal(back.offset, paper_cal.offset)
    assert back.n_samples == paper_cal.n_samples
    assert [s.name for s in back.steps] == [s.name for s in paper_cal.steps]
    assert back.warnings == paper_cal.warnings
    assert back.to_json() == text
    x = np.array([[0.3, -0.1, 0.4], [0.1, 0.2, 0.3]])
    assert np.array_equal(back.apply(x), paper_cal.apply(x))


def test_from_json_of_the_shipped_cli_style_document() -> None:
    # A minimal document as another program might write it (unknown fields
    # are ignored by the schema's promise).
    doc = {
        "schema": "magcal.calibration/1",
        "method": "sym",
        "offset": [1.0, 2.0, 3.0],
        "matrix": [[1.0, 0.1, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 2.0]],
        "n_samples": 10,
        "steps": [],
        "future_field": {"ignored": True},
    }
    cal = magcal.Calibration.from_json(json.dumps(doc))
    assert cal.matrix[0, 1] == 0.1 and cal.matrix[2, 2] == 2.0
    assert cal.quality is None and cal.uncertainty is None and cal.steps == []


def test_every_method_name(sim: magcal.Simulation) -> None:
    for method in ["sphere", "diag", "sym"]:
        cal = magcal.calibrate(sim.mag, method=method, bootstrap_runs=0)
        assert cal.method == method
        assert cal.uncertainty is None
    cal = magcal.calibrate(sim.mag, accel=sim.accel, gyro=sim.gyro, method="accel")
    assert cal.method == "accel"
    # auto without turns picks an ellipsoid model
    assert magcal.calibrate(sim.mag, bootstrap_runs=0).method in {"sphere", "diag", "sym"}


def test_options(sim: magcal.Simulation) -> None:
    unit = magcal.calibrate(sim.mag, turns=sim.turns, method="paper", normalization="unit_field",
                            bootstrap_runs=0, robust=False)
    r = np.linalg.norm(unit.apply(sim.mag), axis=1)
    assert abs(r.mean() - 1.0) < 0.01
    field = magcal.calibrate(sim.mag, turns=sim.turns, method="paper", normalization=50.0,
                             bootstrap_runs=0)
    r = np.linalg.norm(field.apply(sim.mag), axis=1)
    assert abs(r.mean() - 50.0) < 0.5
    var = magcal.calibrate(sim.mag, turns=sim.turns, method="paper", functional="variance",
                           bootstrap_runs=0)
    assert sim.truth.heading_error_deg(var.offset, var.matrix) < 0.3  # measured 0.150 (seed 1)
    with pytest.raises(ValueError, match="normalization"):
        magcal.calibrate(sim.mag, normalization="huge")
    with pytest.raises(magcal.InvalidArgumentError, match="range"):
        magcal.calibrate(sim.mag, functional="cubic")


def test_time_and_accel_lengths(sim: magcal.Simulation) -> None:
    cal = magcal.calibrate(sim.mag, turns=sim.turns, time=sim.time, method="paper", bootstrap_runs=0)
    assert cal.method == "paper"
    with pytest.raises(magcal.InvalidArgumentError) as e:
        magcal.calibrate(sim.mag, accel=sim.accel[:-1])
    assert e.value.kind == "LengthMismatch"
    assert isinstance(e.value, ValueError)


def test_adis16480_registers(sim: magcal.Simulation) -> None:
    cal = magcal.calibrate(sim.mag, turns=sim.turns, method="mle")
    regs = cal.adis16480_registers()
    names = [r["name"] for r in regs["registers"]]
    assert names[:3] == ["HARD_IRON_X", "HARD_IRON_Y", "HARD_IRON_Z"]
    assert names[3] == "SOFT_IRON_S11" and names[-1] == "SOFT_IRON_S33"
    assert len(names) == 12
    assert regs["normalization"] == "s33"
    assert regs["soft_iron_codes"][2][2] == 0  # 1 + s33 = 1 exactly
    # H = -k T x0, 0.1 mgauss per code
    k = regs["scale"]
    h = -k * cal.matrix @ cal.offset
    np.testing.assert_allclose(np.array(regs["hard_iron_codes"]) * 1e-4, h, atol=0.6e-4)
    # (I + S) = k T, 1/32768 per code
    s = np.array(regs["soft_iron_codes"]) / 32768.0
    np.testing.assert_allclose(np.eye(3) + s, k * cal.matrix, atol=1.0 / 32768)
    det = cal.adis16480_registers("det")
    assert det["normalization"] == "det" and det["scale"] == 1.0
    fs = cal.adis16480_registers(0.48)
    assert fs["normalization"] == "field_strength"
    with pytest.raises(ValueError):
        cal.adis16480_registers("loud")
    with pytest.raises(TypeError):
        cal.adis16480_registers([1])  # type: ignore[arg-type]


def test_robust_false_turns_screening_off_and_the_json_says_so(sim: magcal.Simulation) -> None:
    mag = np.array(sim.mag, dtype=float)
    mag[100, 0] += 1.0  # one gross spike
    on = json.loads(magcal.calibrate(mag, method="sym").to_json())
    assert on["screening"]["enabled"] is True
    assert on["screening"]["rejected"] >= 1
    assert on["screening"]["ranges"][0]["first"] == 100
    assert on["screening"]["ranges"][0]["kind"] == "spike"
    scores = on["model_selection"]["cv"]["scores"]
    assert [s["model"] for s in scores] == ["sphere", "diag", "sym"]
    assert all(s["cv_rms"] is not None for s in scores)
    off = json.loads(magcal.calibrate(mag, method="sym", robust=False).to_json())
    assert off["screening"]["enabled"] is False
    assert off["screening"]["rejected"] == 0
    assert off["quality"]["rejected_outliers"] == 0
