"""Handedness, hemisphere and the accelerometer's sign; the Earth field
model (hemisphere=, mag_handedness=, accel_convention=, held_up=,
location=, date=)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

import magcal


def improper_permutations() -> list[np.ndarray]:
    out = []
    for perm in itertools.permutations(range(3)):
        for signs in itertools.product([1.0, -1.0], repeat=3):
            p = np.zeros((3, 3))
            for i in range(3):
                p[i, perm[i]] = signs[i]
            if np.linalg.det(p) < 0:
                out.append(p)
    return out


def misfit(t: np.ndarray, p: np.ndarray, sim: magcal.Simulation) -> float:
    """How far ``T P C`` is from a multiple of the identity (inf when its
    determinant is not positive: a wrong handedness)."""
    m = t @ p @ sim.truth.distortion
    det = np.linalg.det(m)
    if not det > 0:
        return float("inf")
    return float(np.abs(m / np.cbrt(det) - np.eye(3)).max())


def simulate(inclination: float, pointing: str = "down") -> magcal.Simulation:
    return magcal.simulate(
        seed=11, samples_per_turn=360, inclination_deg=inclination, pointing=pointing
    )


# Measured through the CLI on the same simulations (seed 11, 360 samples
# per turn): worst accel 3.3e-4, mle 2.4e-4, full 1.2e-3, paper 1.7e-3;
# about three times that.
TOL = {"accel": 1e-3, "mle": 1e-3, "full": 4e-3, "paper": 5e-3}


@pytest.mark.parametrize("hemisphere,inclination", [("north", 71.0), ("south", -71.0)])
def test_accel_every_improper_permutation_when_the_hemisphere_is_stated(
    hemisphere: str, inclination: float
) -> None:
    sim = simulate(inclination)
    for p in improper_permutations():
        mag = sim.mag @ p.T
        cal = magcal.calibrate(
            mag, accel=sim.accel, gyro=sim.gyro, method="accel", hemisphere=hemisphere
        )
        assert misfit(cal.matrix, p, sim) < TOL["accel"], p
        c = cal.conventions
        assert c is not None
        assert c["mag_handedness"] == "mirrored"
        assert c["mag_handedness_from"] == "derived"
        assert c["nearest_permutation"]
        assert any("the magnetometer is mirrored" in w for w in cal.warnings)


def test_accel_improper_north_unstated_is_refused_naming_the_readings() -> None:
    sim = simulate(71.0)
    swap = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    with pytest.raises(magcal.MagcalError) as e:
        magcal.calibrate(sim.mag @ swap.T, accel=sim.accel, gyro=sim.gyro, method="accel")
    msg = str(e.value)
    assert "--hemisphere south" in msg
    assert "mx and my look swapped" in msg
    assert "--accel-convention gravity" in msg
    assert e.value.kind == "Conventions"


def test_gravity_accelerometer() -> None:
    sim = simulate(71.0)
    with pytest.raises(magcal.MagcalError):
        magcal.calibrate(sim.mag, accel=-sim.accel, gyro=sim.gyro, method="accel")
    cal = magcal.calibrate(
        sim.mag, accel=-sim.accel, gyro=sim.gyro, method="accel", accel_convention="gravity"
    )
    assert misfit(cal.matrix, np.eye(3), sim) < TOL["accel"]
    assert cal.conventions["accel_convention"] == "gravity"
    assert cal.conventions["accel_convention_from"] == "stated"


@pytest.mark.parametrize("method", ["paper", "full", "mle"])
def test_turn_methods_with_swapped_axes_and_turn_labels(method: str) -> None:
    sim = simulate(71.0)
    swap = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    mag = sim.mag @ swap.T
    with pytest.raises(magcal.MagcalError) as e:
        magcal.calibrate(mag, turns=sim.turns, method=method)
    assert "gap of" not in str(e.value)
    assert "mx and my look swapped" in str(e.value)
    cal = magcal.calibrate(mag, turns=sim.turns, method=method, hemisphere="north")
    assert misfit(cal.matrix, swap, sim) < TOL[method]
    assert np.linalg.det(cal.matrix) < 0


@pytest.mark.parametrize("method", ["paper", "full", "mle"])
def test_mz_negated_is_never_a_confident_180(method: str) -> None:
    sim = simulate(71.0)
    neg = np.diag([1.0, 1.0, -1.0])
    mag = sim.mag @ neg.T
    with pytest.raises(magcal.MagcalError) as e:
        magcal.calibrate(mag, turns=sim.turns, method=method)
    assert "mz looks negated" in str(e.value)
    cal = magcal.calibrate(mag, turns=sim.turns, method=method, mag_handedness="mirrored")
    assert misfit(cal.matrix, neg, sim) < TOL[method]
    assert cal.conventions["hemisphere"] == "north"
    assert cal.conventions["hemisphere_from"] == "derived"


def test_turn_only_data_with_the_held_axes_up() -> None:
    sim = simulate(71.0, pointing="up")
    # Every held axis up (all three): the product is that of all down in
    # the south, so with nothing stated it is refused...
    with pytest.raises(magcal.MagcalError) as e:
        magcal.calibrate(sim.mag, turns=sim.turns, method="full")
    assert "pointing up" in str(e.value)
    # ... and right once the pointing is stated.
    cal = magcal.calibrate(sim.mag, turns=sim.turns, method="full", held_up=["x", "y", "z"])
    assert misfit(cal.matrix, np.eye(3), sim) < TOL["full"]
    assert [h["pointing"] for h in cal.conventions["held_axes"]] == ["up"] * 3


def test_location_gives_the_model_and_settles_the_hemisphere() -> None:
    sim = simulate(-71.0)
    cal = magcal.calibrate(
        sim.mag,
        accel=sim.accel,
        gyro=sim.gyro,
        method="accel",
        location=(-42.88, 147.33, 50.0),
        date="2026-03-01",
    )
    assert misfit(cal.matrix, np.eye(3), sim) < TOL["accel"]
    assert cal.conventions["hemisphere"] == "south"
    assert cal.conventions["hemisphere_from"] == "location"
    ef = cal.earth_field
    assert ef is not None
    assert ef["expected"]["model"] == "WMM2025"
    assert ef["expected"]["inclination_deg"] < -60
    assert ef["date_from"] == "stated"
    # The strength check with a declared unit: the simulated field is 0.5
    # (gauss), the model's about 0.6 gauss there; in µT it is 1000x off.
    cal = magcal.calibrate(
        sim.mag,
        accel=sim.accel,
        gyro=sim.gyro,
        method="accel",
        location="-42.88,147.33",
        date="2026-03-01",
        mag_unit="uT",
    )
    assert cal.earth_field["strength_ratio"] < 0.01
    assert any("unit is not uT" in w for w in cal.warnings)


def test_location_noaa_value_through_the_model() -> None:
    # NOAA's WMM2025 test value: 2025.0, 65 km, 43 N 93 E: D 0.50, I 64.10,
    # F 55626.621348 nT.
    sim = simulate(64.1)
    cal = magcal.calibrate(
        sim.mag,
        accel=sim.accel,
        gyro=sim.gyro,
        method="accel",
        location=(43.0, 93.0, 65000.0),
        date="2025-01-01",
    )
    e = cal.earth_field["expected"]
    assert abs(e["declination_deg"] - 0.50) <= 0.01
    assert abs(e["inclination_deg"] - 64.10) <= 0.01
    assert abs(e["strength_nt"] - 55626.621348) <= 1.0
    assert abs(cal.earth_field["inclination_difference_deg"]) < 0.5


def test_bad_arguments() -> None:
    sim = simulate(71.0)
    with pytest.raises(magcal.MagcalError):
        magcal.calibrate(sim.mag, turns=sim.turns, hemisphere="up")
    with pytest.raises((ValueError, magcal.MagcalError)):
        magcal.calibrate(sim.mag, turns=sim.turns, location=(95.0, 0.0))
    with pytest.raises(ValueError):
        magcal.calibrate(sim.mag, turns=sim.turns, held_up=["w"])
