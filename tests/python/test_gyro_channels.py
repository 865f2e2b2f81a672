"""The gyro's unit and frame from the data, optional channels with holes,
turn labels given in part (issue 11, items 1, 3 and 5)."""

from __future__ import annotations

import math

import numpy as np
import pytest

import magcal

DEG = math.pi / 180.0


def imu(sim: magcal.Simulation, gyro: np.ndarray | None = None, **kw):
    g = sim.gyro if gyro is None else gyro
    return magcal.calibrate(
        sim.mag, accel=sim.accel, gyro=g, time=sim.time, bootstrap_runs=0, **kw
    )


def test_fast_rotation_in_rad_s() -> None:
    # One revolution in 1.05 s at 200 Hz: about 6 rad/s.
    sim = magcal.simulate(41, samples_per_turn=210, rate_hz=200.0)
    g = imu(sim).gyro
    assert g["unit"] == "rad/s" and g["how"] == "measured", g
    assert abs(g["scale"] - 1.0) < 0.03, g
    assert g["agrees"] is True


def test_slow_rotation_in_deg_s() -> None:
    # One revolution in 180 s at 20 Hz: 2 deg/s.
    sim = magcal.simulate(42, samples_per_turn=3600, rate_hz=20.0)
    cal = imu(sim, np.degrees(sim.gyro))
    assert cal.gyro["unit"] == "deg/s", cal.gyro
    assert cal.method == "accel"
    assert abs(cal.gyro["scale"] / DEG - 1.0) < 0.05


def test_same_recording_in_rad_s_or_deg_s_is_the_same_calibration() -> None:
    sim = magcal.simulate(43)
    a = imu(sim)
    b = imu(sim, np.degrees(sim.gyro))
    assert a.method == b.method == "accel"
    np.testing.assert_allclose(a.matrix, b.matrix, rtol=0, atol=1e-9)
    np.testing.assert_allclose(a.offset, b.offset, rtol=0, atol=1e-9)
    c = magcal.calibrate(
        sim.mag, accel=sim.accel, gyro=np.degrees(sim.gyro), gyro_unit="deg/s",
        bootstrap_runs=0,
    )
    assert c.gyro["how"] == "declared"
    np.testing.assert_allclose(a.matrix, c.matrix, rtol=0, atol=1e-9)


def test_a_contradicted_declaration_is_refused() -> None:
    sim = magcal.simulate(44)
    with pytest.raises(magcal.DegenerateDataError, match="the gyro reads deg/s"):
        imu(sim, np.degrees(sim.gyro), gyro_unit="rad/s")
    with pytest.raises(magcal.InvalidArgumentError, match="rad/s or deg/s"):
        imu(sim, gyro_unit="rpm")


def test_without_time_the_unit_is_undetermined() -> None:
    sim = magcal.simulate(45)
    cal = magcal.calibrate(
        sim.mag, accel=sim.accel, gyro=np.degrees(sim.gyro), bootstrap_runs=0
    )
    assert cal.gyro["how"] == "undetermined" and cal.gyro["unit"] is None
    assert cal.method == "accel"
    assert any("unit is undetermined" in w for w in cal.warnings), cal.warnings


def test_a_gyro_mounted_90_degrees_and_a_flipped_axis() -> None:
    sim = magcal.simulate(46)
    frame = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    g = imu(sim, sim.gyro @ frame.T).gyro
    assert g["axes"] == ["-y", "+x", "+z"], g
    assert g["agrees"] is False and g["flipped_axes"] == []
    flip = np.diag([1.0, 1.0, -1.0])
    cal = imu(sim, sim.gyro @ flip.T)
    assert cal.gyro["flipped_axes"] == ["z"], cal.gyro
    assert any("gyro's z axis reads the opposite sign" in w for w in cal.warnings)


def test_a_nan_accelerometer_value_drops_that_sample_only() -> None:
    sim = magcal.simulate(47)
    accel = np.array(sim.accel)
    accel[10, 0] = np.nan
    cal = magcal.calibrate(sim.mag, accel=accel, bootstrap_runs=0)
    assert cal.method == "accel"
    assert any("sample 10 (0-based)" in w for w in cal.warnings), cal.warnings
    assert sim.truth.heading_error_deg(cal.offset, cal.matrix) < 0.1


def test_empty_and_partial_turn_labels() -> None:
    sim = magcal.simulate(48)
    empty = [""] * len(sim)
    cal = magcal.calibrate(sim.mag, accel=sim.accel, turns=empty, method="mle")
    assert any(w.startswith("the turn column is empty everywhere") for w in cal.warnings)
    only_z = [t if t == "z" else "" for t in sim.turns]
    cal = magcal.calibrate(sim.mag, accel=sim.accel, turns=only_z, method="mle")
    assert any(
        w.startswith("turns labelled in the input: z; detected") for w in cal.warnings
    ), cal.warnings
    assert [t["axis"] for t in cal.quality.detected_turns] == ["y", "x"]
