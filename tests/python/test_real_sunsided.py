"""A real board with every quirk of issue 11 at once (the Python face of
crates/magcal-cli/tests/real_sunsided.rs): sunsided/sensor-fusion data set 2,
tests/data/real/sunsided_set2 (EUPL-1.2, see its README) — an MPU-6050 gyro
in deg/s with x and y inverted, an accelerometer reporting gravity, bursty
host time stamps. The figures in the comments were measured on these
files; the tolerances are a small multiple."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

import magcal

DATA = Path(__file__).resolve().parents[1] / "data" / "real" / "sunsided_set2"
DEG = math.pi / 180.0
TURNS = [
    "rotate-ccw-around-x-pointing-forward.csv",
    "rotate-ccw-around-y-pointing-left.csv",
    "rotate-ccw-around-z-pointing-up.csv",
]


def recording(name: str) -> dict:
    """The channels of one recording; ``"three turns"`` joins the three
    rotation captures, each one second after the last."""
    if name != "three turns":
        log = magcal.read_log(DATA / name)
        return dict(mag=log.mag, accel=log.accel, gyro=log.gyro, time=log.time)
    parts = [magcal.read_log(DATA / f) for f in TURNS]
    times, offset = [], 0.0
    for p in parts:
        assert p.time is not None
        times.append(p.time + offset)
        offset += float(p.time[-1]) + 1.0
    return dict(
        mag=np.concatenate([p.mag for p in parts]),
        accel=np.concatenate([p.accel for p in parts]),
        gyro=np.concatenate([p.gyro for p in parts]),
        time=np.concatenate(times),
    )


# name: (CV of |x_c|, sd of the angle between x_c and gravity in degrees,
# predicted level-turn error in degrees), measured.
MEASURED = {
    "full-sphere-every-4th.csv": (0.0093, 2.02, 0.23),
    "three turns": (0.0079, 1.53, 0.20),
    "roll-and-tilt-at-45-90-every-2nd.csv": (0.0109, 1.77, 0.57),
}


@pytest.mark.parametrize("name", list(MEASURED))
def test_nothing_declared_is_refused_naming_the_gravity_reading(name: str) -> None:
    r = recording(name)
    with pytest.raises(magcal.DegenerateDataError) as e:
        magcal.calibrate(**r, bootstrap_runs=0)
    msg = str(e.value)
    assert e.value.code == "E026-signs-not-settled"
    assert e.value.kind == "Conventions"
    assert "`--accel-convention gravity`" in msg
    assert "`--hemisphere south`" in msg


@pytest.mark.parametrize("name", list(MEASURED))
@pytest.mark.parametrize("method", ["accel", "auto"])
def test_told_gravity_accel_calibrates_and_finds_the_gyro(name: str, method: str) -> None:
    r = recording(name)
    cal = magcal.calibrate(**r, method=method, accel_convention="gravity")
    assert cal.method == "accel"
    assert cal.conventions["accel_convention"] == "gravity"
    # The gyro: deg/s, x and y inverted.
    g = cal.gyro
    assert g["unit"] == "deg/s" and g["how"] == "measured", g
    assert abs(g["scale"] / DEG - 1.0) < 0.1, g
    assert 0.0 < g["scale_sigma"] < 0.05 * g["scale"], g
    assert g["axes"] == ["-x", "-y", "+z"], g
    assert g["flipped_axes"] == ["x", "y"], g
    assert any(
        w.startswith("the gyro's x and y axes read the opposite sign of the accelerometer's")
        for w in cal.warnings
    ), cal.warnings
    # The calibration.
    cv, spread, pred = MEASURED[name]
    xc = cal.apply(r["mag"])
    n = np.linalg.norm(xc, axis=1)
    a = r["accel"]
    cos = np.sum(xc * a, axis=1) / n / np.linalg.norm(a, axis=1)
    angle = np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))
    assert n.std() / n.mean() < 2.0 * cv
    assert angle.std() < 1.5 * spread
    assert 20.0 < angle.mean() < 30.0
    h = cal.heading_error
    assert h is not None and h["observable"]
    p = h["level_turn_deg"]
    assert math.isfinite(p) and pred / 3.0 < p < 3.0 * pred, h
    assert math.isfinite(h["all_attitudes_deg"])


def test_bursty_time_stamps_are_reported() -> None:
    log = magcal.read_log(DATA / TURNS[2])
    cal = magcal.calibrate(
        log.mag, accel=log.accel, gyro=log.gyro, time=log.time, accel_convention="gravity"
    )
    details = json.loads(cal.to_json())["warning_details"]
    w = [d for d in details if d["code"] == "W030-time-stamps-irregular"]
    assert len(w) == 1, cal.warnings
    assert w[0]["message"].startswith(
        "the time stamps are irregular: 192 of 1858 steps (10 %) are longer than 10 times"
        " the median step of 3.5 ms, up to 0.251 s"
    )
    r = recording("three turns")
    cal = magcal.calibrate(**r, accel_convention="gravity")
    assert any("drops the 2 gap(s) longer than 0.5 s" in m for m in cal.warnings), cal.warnings
