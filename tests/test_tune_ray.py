"""The Ray executor against a real single-node Ray cluster started by this test (GCS, raylet and
worker processes; no mock): same study and same sweep as the serial executor, and a second
driver (the ``offboard sweep --ray ADDRESS`` command) joining the cluster by its address."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

ray = pytest.importorskip(
    "ray", reason="Ray is not importable: install the optional extra (pip install 'offboard[ray]')"
)

from offboard.config.gains import load_gains  # noqa: E402
from offboard.tune.executors import RayExecutor, SerialExecutor  # noqa: E402
from offboard.tune.problem import ToyProblem  # noqa: E402
from offboard.tune.study import completed, open_study, optimise  # noqa: E402
from offboard.tune.sweep import SweepSettings, run_task, tasks  # noqa: E402

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def cluster() -> Iterator[str]:
    """A local single-node cluster owned by this process; yields its GCS address."""
    if ray.is_initialized():
        ray.shutdown()
    ray.init(num_cpus=2, object_store_memory=80 * 2**20, include_dashboard=False,
             log_to_driver=False, configure_logging=False)
    try:
        yield str(ray.get_runtime_context().gcs_address)
    finally:
        ray.shutdown()


def test_ray_and_serial_executors_give_the_same_study(cluster: str, tmp_path: Path) -> None:
    ex = RayExecutor(cluster)  # already connected: uses this process' connection
    assert ex.workers == 2
    a = optimise(ToyProblem(), open_study(tmp_path / "a.log", "toy", "tpe", 1), ex, 8,
                 batch=4, seed=1)
    b = optimise(ToyProblem(), open_study(tmp_path / "b.log", "toy", "tpe", 1),
                 SerialExecutor(), 8, batch=4, seed=1)
    assert [t.params for t in completed(a.study)] == [t.params for t in completed(b.study)]
    assert a.best_value == b.best_value
    ex.close()  # not owned: the cluster stays up for the next test
    assert ray.is_initialized()


def _settings() -> SweepSettings:
    return SweepSettings("ch3-circle-gust", "bsmc", "ndo", load_gains("thesis"),
                         rate_hz=100.0, duration_s=6.0)


def test_a_second_driver_joins_the_cluster_by_address_and_gets_the_serial_results(
        cluster: str) -> None:
    ts = tasks(_settings(), 2)
    serial = SerialExecutor().map(run_task, ts)
    env = {**os.environ, "RAY_USAGE_STATS_ENABLED": "0"}
    proc = subprocess.run(
        [sys.executable, "-m", "offboard.app.cli", "sweep", "ch3-circle-gust", "--gains",
         "thesis", "--samples", "2", "--duration", "6", "--rate", "100", "--ray", cluster,
         "--json"],
        cwd=REPO, env=env, capture_output=True, text=True, timeout=240, check=False)
    assert proc.returncode == 0, proc.stderr[-2000:]
    out = json.loads(proc.stdout)
    assert out["executor"] == "ray (2 CPUs)"
    assert [s["pos_rms_norm"] for s in out["samples"]] == [r["pos_rms_norm"] for r in serial]
    assert [s["saturation_ticks"] for s in out["samples"]] == [
        r["saturation_ticks"] for r in serial]
