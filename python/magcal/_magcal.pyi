"""Type stubs of ``magcal._magcal``, the Rust extension behind ``magcal``.

Hand-written; ``python -m mypy.stubtest magcal._magcal`` checks them against
the built module (scripts/test-python.sh).
"""

import os
from pathlib import Path
from typing import Any, Callable, Optional, Sequence, Union, final

import numpy as np
import numpy.typing as npt

#: Anything NumPy can turn into an array of real numbers.
_ArrayLike = npt.ArrayLike
_F64Array = npt.NDArray[np.float64]
#: Turn labels: a sequence of 'x', 'y', 'z', '' (or None) — a list or a NumPy
#: string array.
_Turns = Union[Sequence[Optional[str]], npt.NDArray[Any]]
_Path = Union[str, "os.PathLike[str]"]

__all__ = [
    "MagcalError",
    "RefusedError",
    "UsageError",
    "InternalError",
    "InsufficientDataError",
    "DegenerateDataError",
    "NonFiniteError",
    "NotConvergedError",
    "InvalidArgumentError",
    "LogFormatError",
    "DocumentError",
    "DeviceError",
    "__version__",
    "SUMMARY_COLUMNS",
    "SUMMARY_WARNING_SEPARATOR",
    "Calibration",
    "Step",
    "Quality",
    "Uncertainty",
    "calibrate",
    "calibrate_files",
    "AccelCalibration",
    "calibrate_accel",
    "_calibration_from_json",
    "_cli_main",
    "EllipsoidFit",
    "NewtonOptions",
    "NewtonResult",
    "Step1Result",
    "AngleStepResult",
    "PaperResult",
    "fit_ellipsoid",
    "_time_fit_ellipsoid_in_rust",
    "cholesky_upper",
    "discrete_newton",
    "paper_step1",
    "paper_step2",
    "paper_step3",
    "paper_calibrate",
    "paper_functional",
    "rotation_from_angles",
    "non_orthogonality",
    "LogData",
    "read_log",
    "Simulation",
    "Truth",
    "simulate",
    "calibration_stages",
    "coverage_map",
    "figure_svg",
    "judge_coverage",
    "residuals",
    "_input_copied",
]

__version__: str
#: The columns of the summary table (``--summary``, ``magcal.fleet.COLUMNS``).
SUMMARY_COLUMNS: tuple[str, ...]
#: The separator of the warnings in its ``warnings`` column.
SUMMARY_WARNING_SEPARATOR: str

# ---------------------------------------------------------------------------
# Errors

class MagcalError(Exception):
    """Base class of every error magcal raises on purpose."""

    kind: str
    details: dict[str, Any]
    code: str
    """The stable machine-readable code, e.g. ``"E001-too-few-samples"`` (docs/errors.md)."""

class RefusedError(MagcalError):
    """The data cannot be calibrated (the base of the refusals)."""

class UsageError(MagcalError, ValueError):
    """The call is wrong, not the data."""

class InternalError(MagcalError):
    """magcal panicked: a bug, please report it."""

class InsufficientDataError(RefusedError):
    """The data are not enough to calibrate."""

class DegenerateDataError(RefusedError):
    """The data do not define what the method needs."""

class NonFiniteError(RefusedError, ValueError):
    """A sample holds NaN or an infinity."""

class NotConvergedError(RefusedError):
    """A minimisation stopped before any convergence test passed."""

class InvalidArgumentError(UsageError):
    """An argument is outside its domain."""

class LogFormatError(MagcalError):
    """A CSV or log.bin file does not have the documented format."""

class DocumentError(MagcalError, ValueError):
    """Text that is not a magcal.calibration/1 JSON document."""

class DeviceError(MagcalError):
    """The ADIS16480 side: register range, serial or device failure."""

# ---------------------------------------------------------------------------
# Calibrating

@final
class Step:
    """What one step of a method did."""

    @property
    def name(self) -> str: ...
    @property
    def equations(self) -> str: ...
    @property
    def parameters(self) -> dict[str, Union[float, _F64Array]]: ...
    @property
    def j_before(self) -> Optional[float]: ...
    @property
    def j_after(self) -> Optional[float]: ...
    @property
    def iterations(self) -> int: ...
    @property
    def evaluations(self) -> int: ...
    @property
    def termination(self) -> Optional[str]: ...
    @property
    def converged(self) -> Optional[bool]: ...
    @property
    def gradient_norm(self) -> Optional[float]: ...
    def to_dict(self) -> dict[str, Any]: ...

@final
class Quality:
    """Quality figures of a calibration."""

    @property
    def residual_rms(self) -> float: ...
    @property
    def field_strength(self) -> float: ...
    @property
    def inclination_deg(self) -> Optional[float]: ...
    @property
    def inclination_spread_deg(self) -> Optional[float]: ...
    @property
    def rejected_outliers(self) -> int: ...
    @property
    def samples_used(self) -> int: ...
    @property
    def condition_number(self) -> float: ...
    @property
    def coverage(self) -> dict[str, Any]: ...
    @property
    def turns(self) -> list[dict[str, Any]]: ...
    @property
    def detected_turns(self) -> list[dict[str, Any]]: ...
    def to_dict(self) -> dict[str, Any]: ...

@final
class Uncertainty:
    """Uncertainty of a calibration."""

    @property
    def noise_sigma(self) -> float: ...
    @property
    def offset_std(self) -> _F64Array: ...
    @property
    def matrix_std(self) -> _F64Array: ...
    @property
    def inclination_std_deg(self) -> Optional[float]: ...
    @property
    def predicted_heading_error_deg(self) -> Optional[float]: ...
    @property
    def basis(self) -> str: ...
    def to_dict(self) -> dict[str, Any]: ...

@final
class Calibration:
    """A calibration: ``x_c = matrix @ (x - offset)``."""

    def __new__(cls, offset: _ArrayLike, matrix: _ArrayLike, method: str) -> "Calibration": ...
    @property
    def method(self) -> str: ...
    @property
    def offset(self) -> _F64Array: ...
    @property
    def matrix(self) -> _F64Array: ...
    @property
    def n_samples(self) -> int: ...
    @property
    def steps(self) -> list[Step]: ...
    @property
    def warnings(self) -> list[str]: ...
    @property
    def quality(self) -> Optional[Quality]: ...
    @property
    def uncertainty(self) -> Optional[Uncertainty]: ...
    @property
    def conventions(self) -> Optional[dict[str, Any]]: ...
    @property
    def earth_field(self) -> Optional[dict[str, Any]]: ...
    @property
    def heading_error(self) -> Optional[dict[str, Any]]: ...
    @property
    def gyro(self) -> Optional[dict[str, Any]]: ...
    def apply(self, x: _ArrayLike) -> _F64Array: ...
    def export(
        self,
        fmt: str,
        *,
        compass: Optional[int] = None,
        firmware: str = "4.2",
        custom_slot: int = 1,
        units: str = "gauss",
        internal: bool = False,
        device_id: Optional[int] = None,
        inclination: Optional[float] = None,
    ) -> str: ...
    def adis16480_registers(self, normalization: Union[str, float, None] = None) -> dict[str, Any]: ...
    def to_json(self) -> str: ...
    @staticmethod
    def from_json(text: str) -> "Calibration": ...
    def compare(self, other: "Calibration", inclination_deg: Optional[float] = None) -> dict[str, Any]: ...
    def __reduce__(self) -> tuple[Callable[[str], "Calibration"], tuple[str]]: ...

def _calibration_from_json(text: str) -> Calibration: ...

def calibrate(
    mag: _ArrayLike,
    *,
    accel: Optional[_ArrayLike] = None,
    gyro: Optional[_ArrayLike] = None,
    turns: Optional[_Turns] = None,
    time: Optional[_ArrayLike] = None,
    method: str = "auto",
    robust: Optional[bool] = None,
    normalization: Union[str, float, None] = None,
    bootstrap_runs: Optional[int] = None,
    functional: Optional[str] = None,
    condense: Optional[int] = None,
    hemisphere: Optional[str] = None,
    mag_handedness: Optional[str] = None,
    accel_convention: Optional[str] = None,
    held_up: Optional[Sequence[str]] = None,
    location: Union[str, Sequence[float], None] = None,
    date: Optional[str] = None,
    mag_unit: Optional[str] = None,
    turn_tilt: Optional[float] = None,
    gyro_unit: Optional[str] = None,
    prior: Union[Calibration, _Path, None] = None,
) -> Calibration: ...
def _cli_main(argv: Sequence[Union[str, os.PathLike[str]]]) -> int: ...
def calibrate_files(
    paths: Sequence[Union[_Path, Any]],
    *,
    method: str = "auto",
    robust: Optional[bool] = None,
    normalization: Union[str, float, None] = None,
    bootstrap_runs: Optional[int] = None,
    functional: Optional[str] = None,
    errors: str = "raise",
    progress: Optional[Any] = None,
    turn_tilt: Optional[float] = None,
    gyro_unit: Optional[str] = None,
    prior: Union[Calibration, _Path, None] = None,
) -> list[Union[Calibration, BaseException]]: ...

@final
class AccelCalibration:
    """An accelerometer calibration: ``a_c = matrix @ (a - offset)``."""

    @property
    def model(self) -> str: ...
    @property
    def offset(self) -> _F64Array: ...
    @property
    def matrix(self) -> _F64Array: ...
    @property
    def offset_sigma(self) -> _F64Array: ...
    @property
    def matrix_sigma(self) -> _F64Array: ...
    @property
    def gravity(self) -> float: ...
    @property
    def noise(self) -> float: ...
    @property
    def orientations(self) -> int: ...
    @property
    def dof(self) -> int: ...
    @property
    def residual_rms(self) -> float: ...
    @property
    def chi2_per_dof(self) -> Optional[float]: ...
    @property
    def supported(self) -> str: ...
    @property
    def warnings(self) -> list[str]: ...
    @property
    def poses(self) -> list[dict[str, Any]]: ...
    def apply(self, a: _ArrayLike) -> _F64Array: ...
    def export(self, fmt: str, *, imu: int = 0, device_id: Optional[int] = None) -> str: ...

def calibrate_accel(
    accel: Union[_ArrayLike, _Path],
    *,
    gyro: Optional[_ArrayLike] = None,
    model: str = "auto",
    gravity: Optional[float] = None,
    noise: Optional[float] = None,
    window: Optional[int] = None,
) -> AccelCalibration: ...

# ---------------------------------------------------------------------------
# Building blocks

@final
class EllipsoidFit:
    """A fitted ellipsoid ``(x - offset)ᵀ S (x - offset) = 1``."""

    @property
    def offset(self) -> _F64Array: ...
    @property
    def s(self) -> _F64Array: ...
    @property
    def u(self) -> float: ...
    @property
    def e(self) -> _F64Array: ...
    @property
    def centre(self) -> _F64Array: ...
    @property
    def scale(self) -> float: ...
    @property
    def rcond(self) -> float: ...
    @property
    def algebraic_rms(self) -> float: ...
    @property
    def n_samples(self) -> int: ...
    @property
    def solver(self) -> str: ...
    def semi_axes(self) -> _F64Array: ...
    def mean_radius(self) -> float: ...

def fit_ellipsoid(x: _ArrayLike, *, solver: str = "auto") -> EllipsoidFit: ...
# For scripts/compare_performance.py only (not part of the API).
def _time_fit_ellipsoid_in_rust(x: _ArrayLike, repeats: int, *, solver: str = "auto") -> list[float]: ...
def cholesky_upper(s: _ArrayLike) -> _F64Array: ...

@final
class NewtonOptions:
    """Options of the discrete Newton minimiser."""

    def __new__(
        cls,
        *,
        max_iterations: Optional[int] = None,
        gradient_tolerance: Optional[float] = None,
        step_tolerance: Optional[float] = None,
        cost_tolerance: Optional[float] = None,
        cost_window: Optional[int] = None,
        typical_x: Union[float, _ArrayLike, None] = None,
        typical_cost: Optional[float] = None,
        max_backtracks: Optional[int] = None,
        armijo: Optional[float] = None,
    ) -> "NewtonOptions": ...
    @staticmethod
    def paper() -> "NewtonOptions": ...
    @property
    def max_iterations(self) -> int: ...
    @property
    def gradient_tolerance(self) -> float: ...
    @property
    def step_tolerance(self) -> float: ...
    @property
    def cost_tolerance(self) -> float: ...
    @property
    def cost_window(self) -> int: ...
    @property
    def typical_x(self) -> list[float]: ...
    @property
    def typical_cost(self) -> float: ...
    @property
    def max_backtracks(self) -> int: ...
    @property
    def armijo(self) -> float: ...

@final
class NewtonResult:
    """What the discrete Newton minimiser found."""

    @property
    def x(self) -> _F64Array: ...
    @property
    def value(self) -> float: ...
    @property
    def initial_value(self) -> float: ...
    @property
    def gradient(self) -> _F64Array: ...
    @property
    def gradient_norm(self) -> float: ...
    @property
    def iterations(self) -> int: ...
    @property
    def evaluations(self) -> int: ...
    @property
    def max_damping(self) -> float: ...
    @property
    def termination(self) -> str: ...
    @property
    def converged(self) -> bool: ...
    @property
    def usable(self) -> bool: ...
    @property
    def message(self) -> str: ...

def discrete_newton(
    f: Any,
    x0: _ArrayLike,
    *,
    gradient: Optional[Any] = None,
    hessian: Optional[Any] = None,
    options: Optional[NewtonOptions] = None,
    check: bool = False,
    max_iterations: Optional[int] = None,
    gradient_tolerance: Optional[float] = None,
    step_tolerance: Optional[float] = None,
    cost_tolerance: Optional[float] = None,
    cost_window: Optional[int] = None,
    typical_x: Union[float, _ArrayLike, None] = None,
    typical_cost: Optional[float] = None,
    max_backtracks: Optional[int] = None,
    armijo: Optional[float] = None,
) -> NewtonResult: ...

@final
class Step1Result:
    """Step 1 of the paper: ellipsoid, Cholesky factor, scale factors."""

    @property
    def fit(self) -> EllipsoidFit: ...
    @property
    def u(self) -> _F64Array: ...
    @property
    def diag_u(self) -> _F64Array: ...
    @property
    def scale_factors(self) -> _F64Array: ...

@final
class AngleStepResult:
    """A Newton-fitted step of the paper (step 2 or 3)."""

    @property
    def params(self) -> _F64Array: ...
    @property
    def j_before(self) -> float: ...
    @property
    def j_after(self) -> float: ...
    @property
    def report(self) -> NewtonResult: ...

@final
class PaperResult:
    """Everything the paper's three steps produced."""

    @property
    def calibration(self) -> Calibration: ...
    @property
    def step1(self) -> Step1Result: ...
    @property
    def step2(self) -> AngleStepResult: ...
    @property
    def step3(self) -> AngleStepResult: ...
    @property
    def rotation(self) -> _F64Array: ...
    @property
    def non_orthogonality(self) -> _F64Array: ...

def paper_step1(mag: _ArrayLike, *, solver: str = "auto") -> Step1Result: ...
def paper_step2(
    mag: _ArrayLike,
    turns: _Turns,
    step1: Step1Result,
    *,
    functional: Optional[str] = None,
    newton: Optional[NewtonOptions] = None,
) -> AngleStepResult: ...
def paper_step3(
    mag: _ArrayLike,
    turns: _Turns,
    step1: Step1Result,
    theta: _ArrayLike,
    *,
    functional: Optional[str] = None,
    newton: Optional[NewtonOptions] = None,
) -> AngleStepResult: ...
def paper_calibrate(
    mag: _ArrayLike,
    turns: _Turns,
    *,
    functional: Optional[str] = None,
    solver: str = "auto",
    normalization: Union[str, float, None] = None,
    newton: Optional[NewtonOptions] = None,
) -> PaperResult: ...
def paper_functional(
    matrix: _ArrayLike,
    mag: _ArrayLike,
    turns: _Turns,
    offset: _ArrayLike,
    pre: Optional[_ArrayLike] = None,
    *,
    functional: Optional[str] = None,
) -> float: ...
def rotation_from_angles(theta: _ArrayLike) -> _F64Array: ...
def non_orthogonality(q: _ArrayLike) -> _F64Array: ...

# ---------------------------------------------------------------------------
# Data

@final
class LogData:
    """The samples of a log file, column by column."""

    @property
    def mag(self) -> _F64Array: ...
    @property
    def accel(self) -> Optional[_F64Array]: ...
    @property
    def gyro(self) -> Optional[_F64Array]: ...
    @property
    def time(self) -> Optional[_F64Array]: ...
    @property
    def turns(self) -> Optional[npt.NDArray[np.str_]]: ...
    @property
    def lines(self) -> npt.NDArray[np.uint64]: ...
    @property
    def format(self) -> str: ...
    @property
    def path(self) -> Path: ...
    @property
    def metadata(self) -> dict[str, Any]: ...
    def __len__(self) -> int: ...

def read_log(path: _Path, *, compass: Optional[int] = None) -> LogData: ...

@final
class Truth:
    """The ground truth of a simulation."""

    @property
    def distortion(self) -> _F64Array: ...
    @property
    def correction(self) -> _F64Array: ...
    @property
    def offset(self) -> _F64Array: ...
    @property
    def field_ned(self) -> _F64Array: ...
    @property
    def field_strength(self) -> float: ...
    @property
    def inclination_deg(self) -> float: ...
    @property
    def declination_deg(self) -> float: ...
    @property
    def misalignment(self) -> Optional[_F64Array]: ...
    @property
    def non_orthogonality(self) -> Optional[_F64Array]: ...
    @property
    def scales(self) -> Optional[_F64Array]: ...
    @property
    def body_field(self) -> _F64Array: ...
    @property
    def attitude(self) -> _F64Array: ...
    def heading_errors_deg(self, offset: _ArrayLike, matrix: _ArrayLike) -> _F64Array: ...
    def heading_error_deg(self, offset: _ArrayLike, matrix: _ArrayLike) -> float: ...

@final
class Simulation:
    """A simulated recording."""

    @property
    def mag(self) -> _F64Array: ...
    @property
    def accel(self) -> _F64Array: ...
    @property
    def gyro(self) -> _F64Array: ...
    @property
    def time(self) -> _F64Array: ...
    @property
    def turns(self) -> npt.NDArray[np.str_]: ...
    @property
    def truth(self) -> Truth: ...
    @property
    def seed(self) -> int: ...
    def __len__(self) -> int: ...

def simulate(
    seed: int = 0,
    *,
    noise_free: bool = False,
    turns: Optional[str] = None,
    samples_per_turn: Optional[int] = None,
    pointing: Optional[str] = None,
    tilt_deg: Optional[float] = None,
    unevenness: Optional[float] = None,
    tumble_samples: Optional[int] = None,
    noise_sigma: Optional[float] = None,
    quantization: Optional[float] = None,
    accel_noise: Optional[float] = None,
    gyro_noise: Optional[float] = None,
    rate_hz: Optional[float] = None,
    offset: Optional[_ArrayLike] = None,
    scales: Optional[_ArrayLike] = None,
    misalignment_deg: Optional[_ArrayLike] = None,
    non_orthogonality: Optional[_ArrayLike] = None,
    distortion: Optional[_ArrayLike] = None,
    field_strength: Optional[float] = None,
    inclination_deg: Optional[float] = None,
    declination_deg: Optional[float] = None,
) -> Simulation: ...

# ---------------------------------------------------------------------------
# Pictures (the data; magcal.plot draws them)

def calibration_stages(mag: _ArrayLike, calibration: Calibration) -> list[tuple[str, _F64Array]]: ...
def coverage_map(samples: _ArrayLike) -> dict[str, Any]: ...
def figure_svg(
    mag: _ArrayLike,
    calibration: Calibration,
    path: _Path,
    turns: Optional[_Turns] = None,
    unit: Optional[str] = None,
) -> None: ...
def judge_coverage(
    samples: _ArrayLike,
    method: str,
    turns: Optional[_Turns] = None,
) -> dict[str, Any]: ...
def residuals(samples: _ArrayLike) -> tuple[float, _F64Array]: ...
def _input_copied(x: _ArrayLike) -> tuple[bool, list[int]]: ...
