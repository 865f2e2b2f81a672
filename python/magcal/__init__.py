"""magcal — three-axis magnetometer calibration.

The Python face of the magcal Rust core: the same code as the ``magcal``
command line, with NumPy arrays in and out. The three-step method of
Gainutdinova & Emaletdinova (``method="paper"``) and beyond (``"full"``,
``"mle"``, ``"accel"``, ``"sphere"``, ``"diag"``, ``"sym"``, ``"auto"``).

Every calibration is ``x_c = matrix @ (x - offset)`` (paper eq. 3)::

    import magcal
    sim = magcal.simulate(seed=1)
    cal = magcal.calibrate(sim.mag, turns=sim.turns)
    corrected = cal.apply(sim.mag)

Samples are (N, 3) float64 arrays. A C-contiguous float64 array is read in
place, without a copy; float32, integer, F-ordered or strided arrays and
nested lists are accepted and converted once (a copy). The GIL is released
while the Rust core fits.

Modules:
    magcal.paper: the paper's pipeline step by step.
    magcal.fleet: a table of calibrations (:func:`to_frame`, pandas) and
        batches of logs on a Dask cluster (``magcal.fleet.calibrate_paths``).
    magcal.plot: figures (needs the ``plot`` extra: ``pip install .[plot]``).

Errors are subclasses of :class:`MagcalError`: :class:`RefusedError` when
the data cannot be calibrated, :class:`UsageError` (also a ``ValueError``)
for a wrong call, :class:`InternalError` for a bug (a caught panic); shape
and dtype mistakes raise ``ValueError`` / ``TypeError`` naming the expected
shape.
"""

from __future__ import annotations

from typing import Any

from . import fleet, paper
from ._magcal import (
    AccelCalibration,
    AngleStepResult,
    Calibration,
    DegenerateDataError,
    DeviceError,
    DocumentError,
    EllipsoidFit,
    InsufficientDataError,
    InternalError,
    InvalidArgumentError,
    LogData,
    LogFormatError,
    MagcalError,
    NewtonOptions,
    NewtonResult,
    NonFiniteError,
    NotConvergedError,
    PaperResult,
    Quality,
    RefusedError,
    Simulation,
    Step,
    Step1Result,
    Truth,
    Uncertainty,
    UsageError,
    __version__,
    calibrate,
    calibrate_accel,
    calibrate_files,
    cholesky_upper,
    discrete_newton,
    fit_ellipsoid,
    non_orthogonality,
    read_log,
    rotation_from_angles,
    simulate,
)
from .fleet import to_frame

__all__ = [
    # calibrating
    "calibrate",
    "calibrate_files",
    "to_frame",
    "fleet",
    "Calibration",
    "Step",
    "Quality",
    "Uncertainty",
    "calibrate_accel",
    "AccelCalibration",
    # building blocks
    "fit_ellipsoid",
    "EllipsoidFit",
    "cholesky_upper",
    "discrete_newton",
    "NewtonOptions",
    "NewtonResult",
    "rotation_from_angles",
    "non_orthogonality",
    "paper",
    "Step1Result",
    "AngleStepResult",
    "PaperResult",
    # data
    "read_log",
    "LogData",
    "simulate",
    "Simulation",
    "Truth",
    # errors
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
]


def __getattr__(name: str) -> Any:
    """Imports ``magcal.plot`` on first use (it needs matplotlib)."""
    if name == "plot":
        import importlib

        return importlib.import_module(".plot", __name__)
    raise AttributeError(f"module 'magcal' has no attribute {name!r}")
