"""calibrate(prior=...): refining an earlier calibration (docs/methods.md,
"Refining an earlier calibration"), and the wobble section of mle."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import magcal


def _with_covariance_scaled(cal: magcal.Calibration, k: float, path: Path) -> Path:
    doc = json.loads(cal.to_json())
    m = doc["uncertainty"]["covariance"]["matrix"]
    doc["uncertainty"]["covariance"]["matrix"] = [[v * k for v in row] for row in m]
    path.write_text(json.dumps(doc))
    return path


def test_prior_as_a_calibration_or_a_path(sim: magcal.Simulation, tmp_path: Path) -> None:
    plain = magcal.calibrate(sim.mag, turns=sim.turns, method="mle")
    assert "prior" not in json.loads(plain.to_json())
    # Its own fit as the prior: nothing moves.
    same = magcal.calibrate(sim.mag, turns=sim.turns, method="mle", prior=plain)
    np.testing.assert_allclose(same.offset, plain.offset, rtol=0, atol=1e-12)
    np.testing.assert_allclose(same.matrix, plain.matrix, rtol=0, atol=1e-12)
    doc = json.loads(same.to_json())
    assert doc["prior"]["source"] == "Calibration"
    assert doc["prior"]["covariance"] == "prior"
    assert [g["group"] for g in doc["prior"]["groups"]] == ["offset", "scale_shape", "rotation"]
    # The same from its JSON file.
    p = tmp_path / "cal.json"
    p.write_text(plain.to_json())
    from_file = magcal.calibrate(sim.mag, turns=sim.turns, method="mle", prior=p)
    np.testing.assert_allclose(from_file.offset, plain.offset, rtol=0, atol=1e-12)
    assert json.loads(from_file.to_json())["prior"]["source"].endswith("cal.json")
    from_str = magcal.calibrate(sim.mag, turns=sim.turns, method="mle", prior=str(p))
    np.testing.assert_allclose(from_str.matrix, plain.matrix, rtol=0, atol=1e-12)


def test_vague_and_sharp_priors(sim: magcal.Simulation, tmp_path: Path) -> None:
    plain = magcal.calibrate(sim.mag, turns=sim.turns, method="mle")
    other = magcal.calibrate(sim.mag, turns=sim.turns, method="paper")
    vague = _with_covariance_scaled(other, 1e16, tmp_path / "vague.json")
    sharp = _with_covariance_scaled(other, 1e-16, tmp_path / "sharp.json")
    v = magcal.calibrate(sim.mag, turns=sim.turns, method="mle", prior=vague)
    np.testing.assert_allclose(v.offset, plain.offset, rtol=0, atol=1e-9)
    np.testing.assert_allclose(v.matrix, plain.matrix, rtol=0, atol=1e-9)
    s = magcal.calibrate(sim.mag, turns=sim.turns, method="mle", prior=sharp)
    np.testing.assert_allclose(s.offset, other.offset, rtol=0, atol=1e-7)
    np.testing.assert_allclose(s.matrix, other.matrix, rtol=0, atol=1e-7)


def test_bad_priors(sim: magcal.Simulation, tmp_path: Path) -> None:
    with pytest.raises(TypeError):
        magcal.calibrate(sim.mag, turns=sim.turns, prior=42)  # type: ignore[arg-type]
    with pytest.raises(OSError):
        magcal.calibrate(sim.mag, turns=sim.turns, prior=tmp_path / "missing.json")
    bad = tmp_path / "bad.json"
    bad.write_text("{}")
    with pytest.raises(magcal.DocumentError):
        magcal.calibrate(sim.mag, turns=sim.turns, prior=bad)


def test_mle_reports_the_wobble_of_each_turn(sim: magcal.Simulation) -> None:
    doc = json.loads(magcal.calibrate(sim.mag, turns=sim.turns, method="mle").to_json())
    w = doc["wobble"]
    assert [t["axis"] for t in w["turns"]] == ["x", "y", "z"]
    # The simulator's turns are clean: no significant wobble, not weighted.
    assert not w["weighted"]
    assert all(not t["significant"] and t["sigma_w_deg"] == 0.0 for t in w["turns"])


def test_prior_log_needs_a_flight_log(sim: magcal.Simulation, tmp_path: Path) -> None:
    # prior='log' (the CLI's --prior log) is a flight log's stored
    # calibration: arrays and a CSV carry none, and say so.
    with pytest.raises(magcal.InvalidArgumentError, match="not a flight log"):
        magcal.calibrate(sim.mag, turns=sim.turns, prior="log")
    p = tmp_path / "sim.csv"
    rows = [f"{m[0]!r},{m[1]!r},{m[2]!r},{t}" for m, t in zip(sim.mag.tolist(), sim.turns)]
    p.write_text("mx,my,mz,turn\n" + "\n".join(rows) + "\n")
    out = magcal.calibrate_files([p], prior="log", errors="return")
    assert isinstance(out[0], magcal.InvalidArgumentError), out[0]
    assert "not a flight log" in str(out[0])
    # prior=None is the plain fit, as --no-prior.
    plain = magcal.calibrate(sim.mag, turns=sim.turns, method="mle")
    none = magcal.calibrate(sim.mag, turns=sim.turns, method="mle", prior=None)
    np.testing.assert_array_equal(none.matrix, plain.matrix)
    # The same prior for every file of calibrate_files.
    same = magcal.calibrate_files([p], method="mle", prior=plain)
    assert json.loads(same[0].to_json())["prior"]["source"] == "Calibration"
