"""ArduPilot DataFlash logs: magcal's reader against pymavlink's DFReader,
field by field, on pymavlink's own test log (tests/data/real/logs)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import magcal

FIXTURE = Path(__file__).resolve().parents[1] / "data" / "real" / "logs" / "ardupilot_test.BIN"
GRAVITY = 9.80665  # ArduPilot's GRAVITY_MSS

from pymavlink import DFReader  # noqa: E402  (a test extra: pyproject.toml)


def reference(compass: int) -> dict:
    """Everything the comparison needs, read by pymavlink."""
    name = ["MAG", "MAG2", "MAG3"][compass]
    log = DFReader.DFReader_binary(str(FIXTURE), zero_time_base=True)
    params: dict[str, float] = {}
    mags, imus, gps = [], [], None
    while True:
        m = log.recv_match(type=["PARM", name, "IMU", "GPS"])
        if m is None:
            break
        t = m.get_type()
        if t == "PARM":
            params[m.Name] = m.Value
        elif t == name:
            mags.append((m.TimeUS, [m.MagX, m.MagY, m.MagZ], [m.OfsX, m.OfsY, m.OfsZ], [m.MOfsX, m.MOfsY, m.MOfsZ]))
        elif t == "IMU":
            imus.append((m.TimeUS, [m.AccX, m.AccY, m.AccZ], [m.GyrX, m.GyrY, m.GyrZ]))
        elif t == "GPS" and gps is None and m.Status >= 3:
            gps = (m.Lat, m.Lng, m.Alt)
    return {"params": params, "mags": mags, "imus": imus, "gps": gps}


def test_dataflash_reader_matches_dfreader() -> None:
    # read_log reads the default compass, COMPASS_PRIMARY = 0 here (the other
    # instances are checked against the firmware's equation in Rust,
    # crates/magcal-io/tests/flight_logs.rs).
    compass = 0
    ref = reference(compass)
    p = ref["params"]
    sfx = "" if compass == 0 else str(compass + 1)
    ofs = np.array([p[f"COMPASS_OFS{sfx}_{a}"] for a in "XYZ"])
    dia = [p[f"COMPASS_DIA{sfx}_{a}"] for a in "XYZ"]
    odi = [p[f"COMPASS_ODI{sfx}_{a}"] for a in "XYZ"]
    w = np.array([[dia[0], odi[0], odi[1]], [odi[0], dia[1], odi[2]], [odi[1], odi[2], dia[2]]])

    data = magcal.read_log(FIXTURE)
    assert data.format == "ardupilot"
    meta = data.metadata
    assert meta["instance"] == 0 and meta["units"] == "milligauss"
    assert meta["firmware"].startswith("ArduPlane V3.8.2")
    rows = [ref["mags"][int(line) - 1] for line in data.lines]
    t_us = np.array([r[0] for r in rows], dtype=float)
    assert data.time is not None
    np.testing.assert_allclose(data.time, t_us * 1e-6, rtol=0, atol=1e-9)
    logged = np.array([r[1] for r in rows], dtype=float)
    mofs = np.array([r[3] for r in rows], dtype=float)
    # The logged offsets are the parameters, truncated to int16.
    for r in rows:
        assert np.all(np.abs(np.trunc(ofs) - np.array(r[2])) <= 1)
    # raw = W^-1 (logged - MOfs) - OFS (no COMPASS_SCALE in a 3.8 log)
    expected = np.linalg.solve(w, (logged - mofs).T).T - ofs
    np.testing.assert_allclose(data.mag, expected, rtol=0, atol=1e-4)
    # The IMU interpolated onto the compass time stamps, in g and rad/s.
    it = np.array([r[0] for r in ref["imus"]], dtype=float)
    acc = np.array([r[1] for r in ref["imus"]])
    gyr = np.array([r[2] for r in ref["imus"]])
    assert data.accel is not None and data.gyro is not None
    for k in range(3):
        np.testing.assert_allclose(data.accel[:, k], np.interp(t_us, it, acc[:, k]) / GRAVITY, atol=1e-6)
        np.testing.assert_allclose(data.gyro[:, k], np.interp(t_us, it, gyr[:, k]), atol=1e-7)
    # The first 3D fix.
    lat, lng, alt = ref["gps"]
    assert meta["location"]["latitude_deg"] == pytest.approx(lat, abs=1e-7)
    assert meta["location"]["longitude_deg"] == pytest.approx(lng, abs=1e-7)
    assert meta["location"]["altitude_m"] == pytest.approx(alt, abs=1e-6)
    # The stored calibration in magcal's form: x_c = T (x - x0), x0 = -OFS, T = W.
    np.testing.assert_allclose(meta["stored_calibration"]["offset"], -ofs, atol=1e-5)
    np.testing.assert_allclose(meta["stored_calibration"]["matrix"], w, atol=1e-6)


def test_calibrate_files_refuses_the_short_flight_log() -> None:
    # 8 compass records: too few to calibrate, refused with the reason.
    out = magcal.calibrate_files([FIXTURE], errors="return")
    assert len(out) == 1
    assert "8 samples" in str(out[0])
    assert isinstance(out[0], magcal.InsufficientDataError), out[0]


@pytest.mark.parametrize("compass", [1, 2])
def test_read_log_chooses_the_compass(compass: int) -> None:
    # compass=N reads MAG{N+1}: its records and time stamps, as DFReader
    # reads them (the correction undone is checked per instance in Rust,
    # crates/magcal-io/tests/flight_logs.rs).
    ref = reference(compass)
    data = magcal.read_log(FIXTURE, compass=compass)
    assert data.metadata["instance"] == compass
    rows = [ref["mags"][int(line) - 1] for line in data.lines]
    assert len(rows) == len(ref["mags"])
    assert data.time is not None
    np.testing.assert_allclose(data.time, np.array([r[0] for r in rows]) * 1e-6, atol=1e-9)
    default = magcal.read_log(FIXTURE)
    assert not np.allclose(data.mag, default.mag)


def test_read_log_compass_needs_a_flight_log(tmp_path) -> None:  # type: ignore[no-untyped-def]
    p = tmp_path / "log.csv"
    p.write_text("mx,my,mz\n1,2,3\n")
    with pytest.raises(ValueError, match="not an ArduPilot or PX4 log"):
        magcal.read_log(p, compass=1)
    with pytest.raises(Exception, match="compass"):
        magcal.read_log(FIXTURE, compass=7)
