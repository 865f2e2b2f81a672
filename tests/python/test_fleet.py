"""Fleets: provenance and sensor identity in every document, the fleet
table (``magcal.to_frame``, Parquet), file-like inputs, the progress
callback of ``calibrate_files``, batches on a Dask ``LocalCluster`` of
worker processes, condensed arrays, and the ``magcal`` console entry
point."""

from __future__ import annotations

import hashlib
import io
import json
import re
import shutil
import signal
import subprocess
import sys
from pathlib import Path
from typing import Any, List, Tuple

import numpy as np
import pytest

import magcal
from magcal import fleet


@pytest.fixture()
def sample(repo: Path) -> Path:
    return repo / "data" / "sample_three_turns.csv"


def doc(cal: magcal.Calibration) -> Any:
    return json.loads(cal.to_json())


def test_provenance_of_a_file_hashes_its_bytes(sample: Path) -> None:
    cal = magcal.calibrate_files([sample])[0]
    assert isinstance(cal, magcal.Calibration)
    d = doc(cal)
    p = d["provenance"]
    assert p["magcal_version"] == magcal.__version__
    assert p["input"] == {
        "sha256": hashlib.sha256(sample.read_bytes()).hexdigest(),
        "of": "bytes",
        "bytes": sample.stat().st_size,
    }
    assert p["options"]["method"] == "auto"
    assert p["options"]["robust"] is True
    assert p["options"]["bootstrap_runs"] == 16
    assert d["source"] == str(sample)
    # A CSV carries no identity.
    assert "sensor" not in d
    # The provenance survives the JSON and pickle round trips.
    back = magcal.Calibration.from_json(cal.to_json())
    assert doc(back)["provenance"] == p
    opts = doc(magcal.calibrate_files([sample], method="sphere", bootstrap_runs=3)[0])["provenance"]["options"]
    assert (opts["method"], opts["bootstrap_runs"]) == ("sphere", 3)


def test_provenance_of_arrays_hashes_the_samples(sim: magcal.Simulation) -> None:
    a = doc(magcal.calibrate(sim.mag, turns=sim.turns, method="paper"))["provenance"]
    assert a["input"]["of"] == "samples"
    assert a["input"]["bytes"] == 3 + 24 * len(sim.mag)
    want = hashlib.sha256(b"mag" + np.ascontiguousarray(sim.mag, dtype="<f8").tobytes()).hexdigest()
    assert a["input"]["sha256"] == want
    assert a["options"]["method"] == "paper"
    moved = sim.mag.copy()
    moved[0, 0] += 1e-12
    b = doc(magcal.calibrate(moved, turns=sim.turns, method="paper"))["provenance"]
    assert b["input"]["sha256"] != a["input"]["sha256"]


def test_to_frame_has_the_summary_columns(sample: Path, tmp_path: Path) -> None:
    pd = pytest.importorskip("pandas")
    bad = tmp_path / "bad.csv"
    bad.write_text("mx,my,mz\n0.1,0.2,0.3\n")
    cals = magcal.calibrate_files([sample, bad], errors="return")
    df = magcal.to_frame(cals)
    assert list(df.columns) == list(fleet.COLUMNS)
    assert len(df) == 2
    ok, err = df.iloc[0], df.iloc[1]
    cal = cals[0]
    assert isinstance(cal, magcal.Calibration)
    assert ok["source"] == str(sample) and ok["status"] == "ok" and pd.isna(ok["error"])
    assert ok["method"] == cal.method
    np.testing.assert_array_equal([ok["offset_x"], ok["offset_y"], ok["offset_z"]], cal.offset)
    np.testing.assert_array_equal(
        np.array([[ok[f"matrix_{i}{j}"] for j in (1, 2, 3)] for i in (1, 2, 3)]), cal.matrix
    )
    assert cal.quality is not None and cal.uncertainty is not None
    assert ok["field_strength"] == cal.quality.field_strength
    assert ok["coverage"] == cal.quality.coverage["fraction"]
    assert ok["predicted_heading_error_deg"] == cal.uncertainty.predicted_heading_error_deg
    assert ok["inclination_deg"] == cal.quality.inclination_deg
    assert ok["n_warnings"] == len(cal.warnings)
    assert ok["condensed_block"] == 1
    assert ok["input_sha256"] == hashlib.sha256(sample.read_bytes()).hexdigest()
    assert err["status"] == "error" and err["source"] == str(bad)
    assert "samples" in err["error"]
    assert pd.isna(err["offset_x"])
    # Parquet through pandas (pyarrow), read back the same.
    pytest.importorskip("pyarrow")
    out = tmp_path / "fleet.parquet"
    df.to_parquet(out)
    back = pd.read_parquet(out)
    assert list(back.columns) == list(fleet.COLUMNS)
    assert back["offset_x"].iloc[0] == ok["offset_x"]
    assert back["status"].tolist() == ["ok", "error"]
    # Wrong entries are refused.
    with pytest.raises(TypeError, match="cals\\[0\\]"):
        magcal.to_frame(["x"])  # type: ignore[list-item]
    with pytest.raises(ValueError, match="sources"):
        magcal.to_frame(cals, sources=["a"])


def test_summary_columns_are_the_documented_contract(repo: Path) -> None:
    text = (repo / "docs" / "cli.md").read_text()
    start = text.index("### The summary table")
    # Up to the next heading: later sections have tables of their own.
    ends = [i for i in (text.find("\n## ", start), text.find("\n### ", start + 1)) if i > 0]
    section = text[start : min(ends, default=len(text))]
    documented = re.findall(r"^\| `([a-z0-9_]+)` \|", section, flags=re.M)
    assert documented == list(fleet.COLUMNS)


def test_file_like_inputs_give_the_same_calibration(sample: Path) -> None:
    by_path = magcal.calibrate_files([sample])[0]
    with open(sample, "rb") as f:
        streamed = magcal.calibrate_files([f, io.BytesIO(sample.read_bytes())])
    assert isinstance(by_path, magcal.Calibration)
    for cal in streamed:
        assert isinstance(cal, magcal.Calibration)
        np.testing.assert_array_equal(cal.offset, by_path.offset)
        np.testing.assert_array_equal(cal.matrix, by_path.matrix)
        assert doc(cal)["provenance"]["input"] == doc(by_path)["provenance"]["input"]
    assert doc(streamed[0])["source"] == str(sample)
    assert doc(streamed[1])["source"] == "<stream 1>"
    with open(sample) as text, pytest.raises(TypeError, match="binary mode"):
        magcal.calibrate_files([text])
    with pytest.raises(TypeError, match="paths\\[0\\]"):
        magcal.calibrate_files([42])  # type: ignore[list-item]


def test_progress_callback_and_tqdm_like(sample: Path) -> None:
    seen: List[Tuple[int, int]] = []
    out = magcal.calibrate_files([sample] * 3, progress=lambda done, total: seen.append((done, total)))
    assert len(out) == 3
    assert sorted(seen) == [(1, 3), (2, 3), (3, 3)]

    class Bar:
        n = 0

        def update(self, k: int) -> None:
            self.n += k

    bar = Bar()
    magcal.calibrate_files([sample] * 2, progress=bar)
    assert bar.n == 2

    def boom(done: int, total: int) -> None:
        raise RuntimeError("stop the batch")

    with pytest.raises(RuntimeError, match="stop the batch"):
        magcal.calibrate_files([sample], progress=boom)


def test_dask_local_cluster_matches_calibrate_files(sample: Path, tmp_path: Path) -> None:
    distributed = pytest.importorskip("distributed")
    pytest.importorskip("fsspec")
    paths = []
    for i in range(5):
        p = tmp_path / f"log{i}.csv"
        shutil.copy(sample, p)
        paths.append(str(p))
    bad = tmp_path / "bad.csv"
    bad.write_text("mx,my,mz\n0.1,0.2,0.3\n")
    paths.append(str(bad))
    local = magcal.calibrate_files(paths, errors="return")
    # distributed replaces this process's SIGINT handler; later tests
    # (test_gil's Ctrl-C) need Python's own back.
    sigint = signal.getsignal(signal.SIGINT)
    try:
        _run_on_cluster(distributed, paths, bad, local)
    finally:
        signal.signal(signal.SIGINT, sigint)


def _run_on_cluster(distributed: Any, paths: List[str], bad: Path, local: List[Any]) -> None:
    with distributed.LocalCluster(
        processes=True, n_workers=2, threads_per_worker=1, dashboard_address=None
    ) as cluster, distributed.Client(cluster) as client:
        seen: List[int] = []
        remote = fleet.calibrate_paths(
            client, paths, chunk_size=2, errors="return", progress=lambda d, t: seen.append(d)
        )
        # The workers are other processes.
        pids = set(client.run(lambda: __import__("os").getpid()).values())
        assert len(pids) == 2 and not (pids & {__import__("os").getpid()})
        # A URL is opened on the worker through fsspec.
        url = "file://" + paths[0]
        by_url = fleet.calibrate_paths(client, [url])
        with pytest.raises(magcal.InsufficientDataError):
            fleet.calibrate_paths(client, [str(bad)])
    assert sorted(seen) == [2, 4, 6]
    assert len(remote) == len(local)
    for a, b in zip(local[:-1], remote[:-1]):
        assert isinstance(a, magcal.Calibration) and isinstance(b, magcal.Calibration)
        assert a.to_json() == b.to_json()
    assert isinstance(remote[-1], magcal.InsufficientDataError)
    assert str(remote[-1]) == str(local[-1])
    u = by_url[0]
    assert isinstance(u, magcal.Calibration)
    np.testing.assert_array_equal(u.matrix, local[0].matrix)  # type: ignore[union-attr]
    assert doc(u)["provenance"]["input"] == doc(local[0])["provenance"]["input"]  # type: ignore[arg-type]


def test_long_arrays_are_condensed_and_say_so() -> None:
    # Three turns of 200 000 samples each (0.0018 degrees apart).
    sim = magcal.simulate(seed=3, samples_per_turn=200_000)
    full = magcal.calibrate(sim.mag, turns=sim.turns, method="paper", condense=0, bootstrap_runs=0)
    fast = magcal.calibrate(sim.mag, turns=sim.turns, method="paper", bootstrap_runs=0)
    d = doc(fast)
    assert d["reduction"]["records"] == len(sim.mag)
    assert d["reduction"]["block"] == -(-len(sim.mag) // 32_768)  # what 32 768 blocks need
    assert d["reduction"]["blocks"] == fast.n_samples
    assert fast.n_samples <= 32_768 + 3
    assert any("averaged in blocks" in w for w in fast.warnings)
    assert "reduction" not in doc(full)
    assert d["provenance"]["options"]["condense"] == 32_768
    # The same calibration in meaning, and no worse: the paper's range
    # functional (max - min of the held component) sees the noise's
    # extremes, which block means shrink, so the condensed calibration is
    # closer to the truth (measured, seed 3: heading error 0.026 deg against
    # 0.240 deg with every sample; offset 3.4e-5 against 3.3e-4 from it).
    t = sim.truth
    assert t.heading_error_deg(fast.offset, fast.matrix) <= t.heading_error_deg(full.offset, full.matrix) + 0.01
    truth_offset = np.asarray(t.offset)
    assert np.abs(fast.offset - truth_offset).max() <= np.abs(full.offset - truth_offset).max() + 5e-5
    # Shuffled samples are not a recording: not condensed.
    rng = np.random.default_rng(0)
    order = rng.permutation(len(sim.mag))
    shuffled = magcal.calibrate(sim.mag[order], method="sphere", bootstrap_runs=0)
    assert "reduction" not in doc(shuffled)


def test_console_entry_point(tmp_path: Path, sample: Path) -> None:
    exe = shutil.which("magcal", path=str(Path(sys.executable).parent))
    assert exe is not None, "pip install . puts a magcal command next to the interpreter"
    r = subprocess.run([exe, "--version"], capture_output=True, text=True)
    assert r.returncode == 0 and magcal.__version__ in r.stdout
    summary = tmp_path / "summary.csv"
    r = subprocess.run(
        [exe, "calibrate", str(sample), "--json", str(tmp_path / "c.json"), "--summary", str(summary)],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 0, r.stderr
    header = summary.read_text().splitlines()[0]
    assert header.split(",") == list(fleet.COLUMNS)
    cli = json.loads((tmp_path / "c.json").read_text())
    py = doc(magcal.calibrate_files([sample])[0])
    assert cli["matrix"] == py["matrix"] and cli["provenance"]["input"] == py["provenance"]["input"]
    # The wheel has no device stack: the device subcommands say where to get it.
    r = subprocess.run([exe, "read-registers", "--port", "/dev/null"], capture_output=True, text=True)
    assert r.returncode == 2
    assert "cargo install --path crates/magcal-cli" in r.stderr
