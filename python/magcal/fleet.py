"""Fleets: a table of calibrations, and batches of logs on a Dask cluster.

:func:`to_frame` turns calibrations (from :func:`magcal.calibrate_files`,
:func:`calibrate_paths` or :func:`magcal.calibrate`) into a pandas
DataFrame with the columns of ``magcal calibrate … --summary summary.csv``
(docs/cli.md, "The summary table"), one row per calibration; write it with
``df.to_parquet(...)`` (needs pyarrow) or ``df.to_csv(...)``.

:func:`calibrate_paths` calibrates a batch of logs on a
``dask.distributed`` cluster: each task calibrates a chunk of the paths
with :func:`magcal.calibrate_files` on its worker (all of the worker's
cores), the results come back pickled (a :class:`magcal.Calibration`
pickles exactly) in the order given. Paths may be local paths or fsspec
URLs (``s3://…``, ``gcs://…``, ``file://…``), opened on the worker with
``fsspec`` — see docs/fleet.md.

pandas, dask and fsspec are imported only when used.
"""

from __future__ import annotations

import importlib
import json
import math
import os
from typing import Any, Callable, Dict, List, Optional, Sequence, Tuple, Union

from ._magcal import SUMMARY_COLUMNS, SUMMARY_WARNING_SEPARATOR, Calibration, calibrate_files

__all__ = ["COLUMNS", "WARNING_SEPARATOR", "to_frame", "summary_rows", "calibrate_paths"]

#: The summary's columns, in order (the same as ``--summary``; a public
#: contract: columns are added at the end, never renamed or removed).
#: Defined once, in the Rust crate that writes ``--summary``.
COLUMNS: Tuple[str, ...] = tuple(SUMMARY_COLUMNS)

#: The separator of the warnings in the ``warnings`` column.
WARNING_SEPARATOR: str = SUMMARY_WARNING_SEPARATOR


def _source_of(obj: object, doc: Optional[Dict[str, Any]]) -> Optional[str]:
    if doc is not None and doc.get("source") is not None:
        return str(doc["source"])
    name = getattr(obj, "filename", None)
    if name is not None:
        return str(name)
    for note in getattr(obj, "__notes__", ()) or ():
        if isinstance(note, str) and note.startswith("while calibrating "):
            return note[len("while calibrating ") :]
    return None


def summary_rows(
    cals: Sequence[Union[Calibration, BaseException]],
    sources: Optional[Sequence[Optional[str]]] = None,
) -> List[Dict[str, Any]]:
    """The rows of :func:`to_frame` as dictionaries (no pandas needed).

    Args:
        cals: calibrations, or exceptions in their place (from
            ``calibrate_files(..., errors='return')``): an exception is a row
            with ``status`` ``'error'`` and its message in ``error``.
        sources: a name per entry for the ``source`` column; by default the
            document's ``source`` (what :func:`magcal.calibrate_files` sets),
            or for an exception the file it names.

    Returns:
        list of dict: one per entry, keys :data:`COLUMNS`, ``None`` where the
        calibration has no such figure.
    """
    if sources is not None and len(sources) != len(cals):
        raise ValueError(f"sources has {len(sources)} names for {len(cals)} calibrations")
    rows: List[Dict[str, Any]] = []
    for i, c in enumerate(cals):
        row: Dict[str, Any] = dict.fromkeys(COLUMNS)
        if isinstance(c, BaseException):
            row["source"] = sources[i] if sources is not None else _source_of(c, None)
            row["status"] = "error"
            row["error"] = str(c)
            rows.append(row)
            continue
        if not isinstance(c, Calibration):
            raise TypeError(f"cals[{i}] is a {type(c).__name__}, not a magcal.Calibration or an exception")
        doc = json.loads(c.to_json())
        row["source"] = sources[i] if sources is not None else _source_of(c, doc)
        row["status"] = "ok"
        row["error"] = None
        sensor = doc.get("sensor")
        row["sensor"] = sensor.get("id") if sensor else None
        row["method"] = doc["method"]
        row["n_samples"] = int(doc["n_samples"])
        for j, axis in enumerate("xyz"):
            row[f"offset_{axis}"] = float(doc["offset"][j])
            for k in range(3):
                row[f"matrix_{j + 1}{k + 1}"] = float(doc["matrix"][j][k])
        unc = doc.get("uncertainty") or {}
        q = doc.get("quality") or {}
        row["predicted_heading_error_deg"] = unc.get("predicted_heading_error_deg")
        row["inclination_deg"] = q.get("inclination_deg")
        row["field_strength"] = q.get("field_strength")
        row["residual_rms"] = q.get("residual_rms")
        row["coverage"] = (q.get("coverage") or {}).get("fraction")
        red = doc.get("reduction")
        row["condensed_block"] = int(red["block"]) if red else 1
        warnings = list(doc.get("warnings") or [])
        row["n_warnings"] = len(warnings)
        row["warnings"] = WARNING_SEPARATOR.join(warnings)
        prov = doc.get("provenance") or {}
        row["input_sha256"] = (prov.get("input") or {}).get("sha256")
        row["magcal_version"] = prov.get("magcal_version")
        rows.append(row)
    return rows


def to_frame(
    cals: Sequence[Union[Calibration, BaseException]],
    sources: Optional[Sequence[Optional[str]]] = None,
) -> Any:
    """A pandas DataFrame of calibrations: one row per entry, the columns of
    ``magcal calibrate … --summary`` (:data:`COLUMNS`, docs/cli.md).

    Numbers are float64 (NaN where a calibration has no such figure, and on
    the rows of errors); ``n_samples``, ``condensed_block`` and
    ``n_warnings`` are nullable integers (``Int64``), the text columns
    strings, missing ones NaN or None (pandas' choice). ``df.to_parquet(path)`` writes it (with pyarrow
    installed).

    Args:
        cals, sources: as for :func:`summary_rows`.

    Returns:
        pandas.DataFrame
    """
    pd: Any = importlib.import_module("pandas")
    rows = summary_rows(cals, sources)
    df = pd.DataFrame.from_records(rows, columns=list(COLUMNS))
    for col in ("n_samples", "condensed_block", "n_warnings"):
        df[col] = df[col].astype("Int64")
    floats = [c for c in COLUMNS if c.startswith(("offset_", "matrix_"))] + [
        "predicted_heading_error_deg",
        "inclination_deg",
        "field_strength",
        "residual_rms",
        "coverage",
    ]
    for col in floats:
        df[col] = df[col].astype("float64")
    for col in ("source", "status", "error", "sensor", "method", "warnings", "input_sha256", "magcal_version"):
        df[col] = df[col].astype(object)
    return df


def _calibrate_chunk(paths: Sequence[str], kwargs: Dict[str, Any]) -> List[Union[Calibration, BaseException]]:
    """What one Dask task runs on its worker: local paths as they are, URLs
    (``scheme://…``) opened with fsspec, all calibrated by
    :func:`magcal.calibrate_files` with ``errors='return'``."""
    inputs: List[Any] = []
    opened: List[Any] = []
    try:
        for p in paths:
            if "://" in p:
                fsspec: Any = importlib.import_module("fsspec")
                f = fsspec.open(p, "rb").open()
                opened.append(f)
                inputs.append(f)
            else:
                inputs.append(p)
        return calibrate_files(inputs, errors="return", **kwargs)
    finally:
        for f in opened:
            f.close()


def calibrate_paths(
    client: Any,
    paths: Sequence[Union[str, "os.PathLike[str]"]],
    *,
    chunk_size: Optional[int] = None,
    errors: str = "raise",
    progress: Optional[Callable[[int, int], Any]] = None,
    **kwargs: Any,
) -> List[Union[Calibration, BaseException]]:
    """Calibrates a batch of logs on a ``dask.distributed`` cluster.

    The paths are cut into chunks; each chunk is one task, calibrated on a
    worker by :func:`magcal.calibrate_files` (on all of that worker's
    threads' cores), and the calibrations come back pickled. The results are
    those of ``magcal.calibrate_files(paths, **kwargs)`` on one machine,
    bit for bit (the core's sums do not depend on the thread count).

    Args:
        client: a ``dask.distributed.Client``.
        paths: local paths (every worker must see them: a shared file
            system) or fsspec URLs (``s3://bucket/log.bin``; opened on the
            worker, which needs fsspec and the file system's package).
        chunk_size: paths per task; by default enough for about four tasks
            per worker.
        errors: 'raise' (default): raise the first failure (in the order
            given) once all have run; 'return': the exception in its place.
        progress: a callable ``progress(done, total)`` called (here, on the
            client) as each chunk comes back, ``done`` counting paths.
        **kwargs: ``method``, ``robust``, ``normalization``,
            ``bootstrap_runs``, ``functional``, as for
            :func:`magcal.calibrate_files`.

    Returns:
        list: one :class:`magcal.Calibration` (or, with ``errors='return'``,
        an exception) per path, in the order given.
    """
    if errors not in ("raise", "return"):
        raise ValueError(f"errors={errors!r} is not known: use 'raise' or 'return'")
    for bad in ("errors", "progress", "paths"):
        kwargs.pop(bad, None)
    names = [os.fspath(p) for p in paths]
    if not names:
        return []
    if chunk_size is None:
        workers = max(1, len(client.scheduler_info().get("workers", {})))
        chunk_size = max(1, math.ceil(len(names) / (4 * workers)))
    if chunk_size < 1:
        raise ValueError(f"chunk_size must be at least 1, got {chunk_size}")
    chunks = [names[i : i + chunk_size] for i in range(0, len(names), chunk_size)]
    futures = [client.submit(_calibrate_chunk, c, kwargs, pure=False) for c in chunks]
    index = {f.key: i for i, f in enumerate(futures)}
    results: List[Optional[List[Union[Calibration, BaseException]]]] = [None] * len(chunks)
    distributed: Any = importlib.import_module("distributed")
    done = 0
    for fut in distributed.as_completed(futures):
        i = index[fut.key]
        results[i] = fut.result()
        done += len(chunks[i])
        if progress is not None:
            progress(done, len(names))
    out: List[Union[Calibration, BaseException]] = [r for chunk in results for r in (chunk or [])]
    if errors == "raise":
        for r in out:
            if isinstance(r, BaseException):
                raise r
    return out
