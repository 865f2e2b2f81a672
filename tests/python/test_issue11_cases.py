"""The cases of issue 11's first list that no other Python test ran (the
Python face of crates/magcal-cli/tests/issue11_cases.rs and
conventions_gyro.rs): x or y negated with turns only, one NaN in an
accelerometer cell of a CSV (channel and 1-based line), half a log.bin with
auto's reasons, and the predicted heading error under tilted turns."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

import magcal
from logbin import write_lines_log


def misfit(t: np.ndarray, p: np.ndarray, sim: magcal.Simulation) -> float:
    m = t @ p @ sim.truth.distortion
    det = np.linalg.det(m)
    if not det > 0:
        return float("inf")
    return float(np.abs(m / np.cbrt(det) - np.eye(3)).max())


@pytest.mark.parametrize("axis", ["mx", "my"])
@pytest.mark.parametrize("method", ["paper", "full", "mle"])
def test_x_or_y_negated_with_turns_only(axis: str, method: str) -> None:
    sim = magcal.simulate(seed=11, samples_per_turn=360)
    p = np.diag([-1.0, 1.0, 1.0] if axis == "mx" else [1.0, -1.0, 1.0])
    mag = sim.mag @ p.T
    with pytest.raises(magcal.DegenerateDataError) as e:
        magcal.calibrate(mag, turns=sim.turns, method=method)
    assert f"{axis} looks negated" in str(e.value)
    assert e.value.code == "E026-signs-not-settled"
    cal = magcal.calibrate(mag, turns=sim.turns, method=method, mag_handedness="mirrored")
    # Measured below 1.7e-3 through the CLI (conventions_signs.rs).
    assert misfit(cal.matrix, p, sim) < 5e-3
    assert any("the magnetometer is mirrored" in w for w in cal.warnings)


def test_a_nan_accelerometer_cell_in_a_csv_names_channel_and_line(tmp_path: Path) -> None:
    sim = magcal.simulate(seed=38)
    rows = ["t,mx,my,mz,ax,ay,az,gx,gy,gz"]
    for i in range(len(sim)):
        v = [sim.time[i], *sim.mag[i], *sim.accel[i], *sim.gyro[i]]
        rows.append(",".join(repr(float(x)) for x in v))
    # Sample 40 is on file line 42 (the header is line 1).
    f = rows[41].split(",")
    f[5] = "nan"
    rows[41] = ",".join(f)
    p = tmp_path / "nan.csv"
    p.write_text("\n".join(rows) + "\n")
    [cal] = magcal.calibrate_files([p])
    assert isinstance(cal, magcal.Calibration), cal
    assert cal.method == "accel"
    assert any(
        "accelerometer (columns ax, ay, az)" in w and "line 42" in w for w in cal.warnings
    ), cal.warnings


def test_half_a_log_bin_gives_every_reason_in_its_own_terms(tmp_path: Path) -> None:
    sim = magcal.simulate(seed=40)
    keep = np.array([t != "x" for t in sim.turns])
    p = tmp_path / "half.bin"
    write_lines_log(p, sim.mag[keep], sim.accel[keep], sim.gyro[keep])
    [cal] = magcal.calibrate_files([p])
    assert isinstance(cal, magcal.Calibration), cal
    w = cal.warnings
    accel = [i for i, m in enumerate(w) if m.startswith("auto: candidate 'accel' refused")]
    mle = [
        i
        for i, m in enumerate(w)
        if m.startswith("auto: candidate 'mle' refused")
        and "the log.bin holds no full turn about body x" in m
    ]
    assert accel and mle and accel[0] < mle[0], w
    assert not any("column" in m for m in w), w


@pytest.mark.parametrize("tilt", [0.3, 3.0])
def test_the_predicted_heading_error_under_tilt_covers_the_actual_one(tilt: float) -> None:
    # Issue 11 on main 119a290: mle at 0.3 deg predicted 0.008 deg for
    # 0.66 deg actual. Measured through the CLI: predicted / actual 0.94-1.15
    # seed by seed with an accelerometer, 0.84-1.00 over the seeds with
    # the tilt as an allowance.
    ratios, pred, act = [], [], []
    for seed in range(4):
        sim = magcal.simulate(seed=seed, tilt_deg=tilt)
        cal = magcal.calibrate(sim.mag, accel=sim.accel, turns=sim.turns, method="mle")
        h = cal.heading_error
        assert h is not None
        assert all(t["source"] == "accelerometer" for t in h["turn_tilts"])
        actual = sim.truth.heading_error_deg(cal.offset, cal.matrix)
        ratios.append(h["level_turn_deg"] / actual)
        only = magcal.calibrate(sim.mag, turns=sim.turns, method="mle", turn_tilt=tilt)
        pred.append(only.heading_error["level_turn_deg"])
        act.append(sim.truth.heading_error_deg(only.offset, only.matrix))
    assert all(0.5 <= r <= 2.0 for r in ratios), ratios
    ratio = math.sqrt(np.mean(np.square(pred)) / np.mean(np.square(act)))
    assert 0.33 <= ratio <= 3.0, (pred, act)
