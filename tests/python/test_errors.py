"""Every exception class, raised for real by the Rust core, and the
hierarchy under magcal.MagcalError."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import magcal

CLASSES = [
    magcal.InsufficientDataError,
    magcal.DegenerateDataError,
    magcal.NonFiniteError,
    magcal.NotConvergedError,
    magcal.InvalidArgumentError,
    magcal.LogFormatError,
    magcal.DocumentError,
    magcal.DeviceError,
    magcal.RefusedError,
    magcal.UsageError,
    magcal.InternalError,
]


def test_hierarchy() -> None:
    assert issubclass(magcal.MagcalError, Exception)
    for cls in CLASSES:
        assert issubclass(cls, magcal.MagcalError), cls
        assert cls.__module__ == "magcal"
        assert cls.__doc__
    for cls in [magcal.NonFiniteError, magcal.InvalidArgumentError, magcal.DocumentError]:
        assert issubclass(cls, ValueError)
    assert not issubclass(magcal.InsufficientDataError, ValueError)
    # Refusals (the data cannot be calibrated), usage errors, bugs.
    for cls in [
        magcal.InsufficientDataError,
        magcal.DegenerateDataError,
        magcal.NonFiniteError,
        magcal.NotConvergedError,
    ]:
        assert issubclass(cls, magcal.RefusedError), cls
    assert issubclass(magcal.InvalidArgumentError, magcal.UsageError)
    assert issubclass(magcal.UsageError, ValueError)
    for cls in CLASSES:
        if cls is not magcal.InternalError:
            assert not issubclass(cls, magcal.InternalError), cls
        if cls not in (magcal.RefusedError, magcal.InsufficientDataError, magcal.DegenerateDataError,
                       magcal.NonFiniteError, magcal.NotConvergedError):
            assert not issubclass(cls, magcal.RefusedError), cls
    assert magcal.MagcalError.__doc__ and "kind" in magcal.MagcalError.__doc__


def sphere(n: int = 500) -> np.ndarray:
    i = np.arange(n) + 0.5
    z = 1 - 2 * i / n
    t = i * 2.399963
    r = np.sqrt(1 - z * z)
    return np.column_stack([r * np.cos(t), r * np.sin(t), z])


def test_insufficient_data(sim: magcal.Simulation) -> None:
    with pytest.raises(magcal.InsufficientDataError) as e:
        magcal.calibrate(sim.mag[:5])
    assert e.value.kind == "TooFewSamples"
    assert e.value.details == {"got": 5, "need": 9, "what": "a calibration"}
    assert "record more samples" in str(e.value)
    # samples in a plane: the device was turned about one axis only
    flat = sphere() * [1.0, 1.0, 0.0] + [0.0, 0.0, 0.3]
    with pytest.raises(magcal.InsufficientDataError) as e:
        magcal.fit_ellipsoid(flat)
    assert e.value.kind == "PlanarData"
    # a turn is missing
    turns = np.where(sim.turns == "x", "", sim.turns)
    with pytest.raises(magcal.InsufficientDataError) as e:
        magcal.calibrate(sim.mag, turns=turns, method="paper")
    assert e.value.kind == "MissingTurn" and e.value.details["axis"] == "x"


def test_degenerate_data() -> None:
    with pytest.raises(magcal.DegenerateDataError) as e:
        magcal.cholesky_upper([[1.0, 2.0], [2.0, 1.0]])
    assert e.value.kind == "NotPositiveDefinite"
    assert e.value.details["pivot"] == 1
    # a hyperboloid is not an ellipsoid
    n = 600
    v, t = np.linspace(-1.0, 1.0, n), np.arange(n) * 2.399963
    hyper = np.column_stack([np.cosh(v) * np.cos(t), np.cosh(v) * np.sin(t), np.sinh(v)])
    with pytest.raises(magcal.DegenerateDataError) as e:
        magcal.fit_ellipsoid(hyper)
    assert e.value.kind == "NotAnEllipsoid"
    assert len(e.value.details["eigenvalues"]) == 3


def test_non_finite(sim: magcal.Simulation) -> None:
    mag = sim.mag.copy()
    mag[17, 1] = np.nan
    with pytest.raises(magcal.NonFiniteError) as e:
        magcal.calibrate(mag)
    assert e.value.kind == "NonFiniteSample"
    assert e.value.details["index"] == 17
    with pytest.raises(ValueError):  # also a ValueError
        magcal.calibrate(mag)
    mag[17, 1] = np.inf
    with pytest.raises(magcal.NonFiniteError):
        magcal.fit_ellipsoid(mag)


def test_not_converged(sim: magcal.Simulation) -> None:
    s1 = magcal.paper.step1(sim.mag)
    with pytest.raises(magcal.NotConvergedError) as e:
        magcal.paper.step2(sim.mag, sim.turns, s1, newton=magcal.NewtonOptions(max_iterations=1))
    assert e.value.kind == "NotConverged"
    assert e.value.details["termination"] == "max_iterations"
    assert e.value.details["iterations"] == 1

    def rosenbrock(x: np.ndarray) -> float:
        return float((1 - x[0]) ** 2 + 100 * (x[1] - x[0] ** 2) ** 2)

    with pytest.raises(magcal.NotConvergedError):
        magcal.discrete_newton(rosenbrock, [-1.2, 1.0], max_iterations=2, check=True)
    r = magcal.discrete_newton(rosenbrock, [-1.2, 1.0], max_iterations=2)
    assert r.termination == "max_iterations" and not r.converged and not r.usable


def test_invalid_argument(sim: magcal.Simulation) -> None:
    with pytest.raises(magcal.InvalidArgumentError) as e:
        magcal.calibrate(sim.mag, method="magic")
    assert e.value.kind == "InvalidArgument"
    assert "paper" in str(e.value)
    assert isinstance(e.value, ValueError)
    with pytest.raises(magcal.InvalidArgumentError):
        magcal.calibrate(sim.mag, method="accel")  # no accelerometer
    with pytest.raises(magcal.InvalidArgumentError):
        magcal.simulate(rate_hz=-1.0)


def test_log_format(tmp_path: Path) -> None:
    bad = tmp_path / "bad.csv"
    bad.write_text("mx,my,mz\n1,2,3\n1,two,3\n")
    with pytest.raises(magcal.LogFormatError) as e:
        magcal.read_log(bad)
    assert e.value.kind == "BadNumber" and e.value.details["line"] == 3
    assert "line 3" in str(e.value)
    nocols = tmp_path / "nocols.csv"
    nocols.write_text("a,b,c\n1,2,3\n")
    with pytest.raises(magcal.LogFormatError) as e:
        magcal.read_log(nocols)
    assert e.value.kind == "MissingColumns"
    # a log.bin whose header is damaged
    from logbin import LOG_FORMAT_TEST_VECTOR

    b = bytearray(bytes.fromhex(LOG_FORMAT_TEST_VECTOR))
    b[30] ^= 0xFF
    damaged = tmp_path / "damaged.bin"
    damaged.write_bytes(bytes(b))
    with pytest.raises(magcal.LogFormatError) as e:
        magcal.read_log(damaged)
    assert e.value.kind == "BadHeader"
    with pytest.raises(FileNotFoundError):
        magcal.read_log(tmp_path / "missing.csv")


def test_document() -> None:
    with pytest.raises(magcal.DocumentError) as e:
        magcal.Calibration.from_json("{not json")
    assert e.value.kind == "Json"
    with pytest.raises(magcal.DocumentError) as e:
        magcal.Calibration.from_json('{"schema": "magcal.truth/1", "method": "paper", "offset": [0,0,0],'
                                     ' "matrix": [[1,0,0],[0,1,0],[0,0,1]], "n_samples": 0, "steps": []}')
    assert e.value.kind == "Schema"
    with pytest.raises(ValueError):
        magcal.Calibration.from_json("[]")
    with pytest.raises(magcal.InvalidArgumentError):
        magcal.Calibration.from_json('{"schema": "magcal.calibration/1", "method": "magic", "offset": [0,0,0],'
                                     ' "matrix": [[1,0,0],[0,1,0],[0,0,1]], "n_samples": 0, "steps": []}')


def test_device() -> None:
    # a 4 gauss offset does not fit HARD_IRON (±3.2767 gauss): refused, never clipped
    cal = magcal.Calibration([4.0, 0.0, 0.0], np.eye(3), "paper")
    with pytest.raises(magcal.DeviceError) as e:
        cal.adis16480_registers("det")
    assert e.value.kind == "OutOfRange"
    assert e.value.details["register"] == "HARD_IRON_X"
    assert "nothing is clipped" in str(e.value)
    neg = magcal.Calibration([0.0, 0.0, 0.0], np.diag([1.0, 1.0, -1.0]), "paper")
    with pytest.raises(magcal.DeviceError) as e:
        neg.adis16480_registers()
    assert e.value.kind == "BadScale"


@pytest.mark.parametrize(
    "mag",
    [
        np.zeros((0, 3)),
        np.zeros((9, 3)),
        np.ones((100, 3)),
        np.full((50, 3), 1e308),
        np.full((50, 3), 1e-308),
        np.vstack([np.eye(3)] * 10),
        np.random.default_rng(0).normal(size=(30, 3)) * 1e12,
    ],
)
def test_odd_input_raises_a_magcal_error_never_a_panic(mag: np.ndarray) -> None:
    for method in ["auto", "paper", "mle", "sphere", "sym", "accel"]:
        turns = np.array(["z"] * len(mag))
        try:
            magcal.calibrate(mag, turns=turns, accel=mag if method == "accel" else None, method=method)
        except magcal.InternalError as e:  # a caught panic: a bug
            pytest.fail(f"{method}: {type(e).__name__}: {e}")
        except magcal.MagcalError:
            pass
        except BaseException as e:  # a PanicException is a BaseException
            pytest.fail(f"{method}: {type(e).__name__}: {e}")
    for f in [magcal.fit_ellipsoid, magcal.paper.step1]:
        try:
            f(mag)
        except magcal.InternalError as e:
            pytest.fail(f"{f.__name__}: {e}")
        except magcal.MagcalError:
            pass


def test_wrong_typical_x_is_a_usage_error_not_a_panic(sim: magcal.Simulation) -> None:
    # Step 3 has 6 parameters: 2 or 3 typical values cannot fit.
    for k in [2, 3]:
        opts = magcal.NewtonOptions(typical_x=[1.0] * k)
        with pytest.raises(magcal.InvalidArgumentError, match="typical_x") as e:
            magcal.paper.calibrate(sim.mag, sim.turns, newton=opts)
        assert isinstance(e.value, magcal.UsageError) and isinstance(e.value, ValueError)
        assert not isinstance(e.value, magcal.InternalError)


def _every_kind_of_error(tmp_path: Path, sim: magcal.Simulation) -> list[BaseException]:
    errs: list[BaseException] = []
    attempts = [
        lambda: magcal.calibrate(sim.mag[:5]),
        lambda: magcal.calibrate(sim.mag, method="magic"),
        lambda: magcal.Calibration.from_json("{not json"),
        lambda: magcal.calibrate(np.full((50, 3), np.inf)),  # (NaN != NaN in details)
    ]
    bad = tmp_path / "bad.csv"
    bad.write_text("mx,my,mz\n1,2,3\n1,two,3\n")
    attempts.append(lambda: magcal.read_log(bad))
    for f in attempts:
        try:
            f()
        except magcal.MagcalError as e:
            errs.append(e)
    return errs


def test_every_error_pickles_exactly(tmp_path: Path, sim: magcal.Simulation) -> None:
    import pickle

    errs = _every_kind_of_error(tmp_path, sim)
    assert len(errs) == 5
    for cls in CLASSES:
        errs.append(cls("made by hand"))
    for e in errs:
        back = pickle.loads(pickle.dumps(e))
        assert type(back) is type(e)
        assert str(back) == str(e) and back.args == e.args
        assert getattr(back, "kind", None) == getattr(e, "kind", None)
        assert getattr(back, "details", None) == getattr(e, "details", None)


def test_an_exception_in_the_objective_propagates_unchanged() -> None:
    class Boom(Exception):
        pass

    calls = []

    def f(x: np.ndarray) -> float:
        calls.append(1)
        if len(calls) > 3:
            raise Boom("from f")
        return float(x @ x)

    with pytest.raises(Boom, match="from f"):
        magcal.discrete_newton(f, [1.0, 2.0])
    assert len(calls) == 4  # stopped at once
    with pytest.raises(TypeError, match="real number"):
        magcal.discrete_newton(lambda x: "no", [1.0])
    with pytest.raises(TypeError, match="callable"):
        magcal.discrete_newton(42, [1.0])  # type: ignore[arg-type]


def test_every_error_has_its_stable_code(sim: magcal.Simulation, tmp_path: Path) -> None:
    """`code` is the stable code of docs/errors.md, and survives pickling."""
    import pickle

    with pytest.raises(magcal.InsufficientDataError) as e:
        magcal.calibrate(sim.mag[:5])
    assert e.value.code == "E001-too-few-samples"
    assert pickle.loads(pickle.dumps(e.value)).code == "E001-too-few-samples"
    flat = sphere() * [1.0, 1.0, 0.0] + [0.0, 0.0, 0.3]
    with pytest.raises(magcal.InsufficientDataError) as e:
        magcal.fit_ellipsoid(flat)
    assert e.value.code == "E003-planar-data"
    p = tmp_path / "header.csv"
    p.write_text("t,mx,my,mz\n")
    with pytest.raises(magcal.MagcalError) as e:
        magcal.read_log(p)
    assert e.value.code == "E101-csv-no-data-rows"
