"""calibrate_accel: the accelerometer calibration from static poses, from
arrays and from a file, and its ArduPilot export loaded with pymavlink's
mavparm and applied in ArduPilot's convention (accel -= OFFS; *= SCAL)."""

import numpy as np
import pytest

import magcal

from pymavlink import mavparm

G = 9.80665
SEED = 11


def _poses(seed: int = SEED, n_orient: int = 12, per_pose: int = 150):
    """Static poses of an accelerometer with a diagonal error, separated by
    moves: (samples, true offset, true correction)."""
    rng = np.random.default_rng(seed)
    b = np.array([0.21, -0.13, 0.35])
    c = np.diag([1.012, 0.991, 1.004])  # a_c = C (a - b)
    cinv = np.linalg.inv(c)
    # the six faces, then tilted poses
    dirs = [np.eye(3)[i] * s for i in range(3) for s in (1.0, -1.0)]
    while len(dirs) < n_orient:
        v = rng.normal(size=3)
        dirs.append(v / np.linalg.norm(v))
    out = []
    prev = dirs[0]
    for d in dirs:
        for t in np.linspace(0.0, 1.0, 40):  # a move between poses
            v = (1 - t) * prev + t * d
            out.append(cinv @ (G * v / np.linalg.norm(v)) + b + rng.normal(size=3) * 0.3)
        for _ in range(per_pose):
            out.append(cinv @ (G * d) + b + rng.normal(size=3) * 0.004)
        prev = d
    return np.array(out), b, c


def test_recovers_offset_and_scale_from_arrays() -> None:
    a, b, c = _poses()
    cal = magcal.calibrate_accel(a)
    assert cal.orientations >= 12
    assert cal.gravity == pytest.approx(G)
    # noise 0.004 m/s^2 per sample, 150 samples a pose: errors of ~1e-3
    assert np.abs(cal.offset - b).max() < 3e-3, cal.offset
    assert np.abs(np.diag(cal.matrix) - np.diag(c)).max() < 5e-4, cal.matrix
    assert np.all(cal.offset_sigma > 0)
    corrected = cal.apply(a[-10:])
    assert np.abs(np.linalg.norm(corrected, axis=1) - G).max() < 0.02
    assert cal.apply(a[-1]).shape == (3,)
    assert len(cal.poses) >= 12 and "face" in cal.poses[0]
    assert "AccelCalibration(model=" in repr(cal)


def test_ardupilot_export_loads_with_mavparm_and_corrects(tmp_path) -> None:  # type: ignore[no-untyped-def]
    a, _, _ = _poses()
    cal = magcal.calibrate_accel(a, model="diagonal")
    assert cal.model == "diagonal"
    path = tmp_path / "accel.param"
    path.write_text(cal.export("ardupilot", imu=1))
    params = mavparm.MAVParmDict()
    params.load(str(path))
    ofs = np.array([params[f"INS_ACC2OFFS_{k}"] for k in "XYZ"])
    scl = np.array([params[f"INS_ACC2SCAL_{k}"] for k in "XYZ"])
    for x in a[::97]:
        got = (x - ofs) * scl  # AP_InertialSensor: accel -= OFFS; accel *= SCAL
        want = cal.apply(x)
        assert np.linalg.norm(got - want) / np.linalg.norm(want) < 1e-6
    px4 = cal.export("px4", imu=0, device_id=1310988)
    assert "CAL_ACC0_XOFF" in px4 and "CAL_ACC0_ID" in px4
    with pytest.raises(ValueError, match="not an accelerometer export"):
        cal.export("matlab")


def test_from_a_csv_file(tmp_path) -> None:  # type: ignore[no-untyped-def]
    a, b, _ = _poses()
    path = tmp_path / "poses.csv"
    np.savetxt(path, a, delimiter=",", header="ax,ay,az", comments="")
    cal = magcal.calibrate_accel(str(path))
    same = magcal.calibrate_accel(a)
    np.testing.assert_allclose(cal.offset, same.offset, rtol=0, atol=1e-9)
    assert np.abs(cal.offset - b).max() < 3e-3
    with pytest.raises(ValueError, match="gyro comes from the file"):
        magcal.calibrate_accel(path, gyro=np.zeros((len(a), 3)))


def test_too_few_poses_are_refused_naming_what_is_missing() -> None:
    a, _, _ = _poses(n_orient=6)
    with pytest.raises(magcal.InsufficientDataError):
        magcal.calibrate_accel(a[: len(a) // 2])
    with pytest.raises(magcal.InvalidArgumentError):
        magcal.calibrate_accel(a, model="cubic")
