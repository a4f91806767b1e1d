"""The Ray engine against a local Ray started here (``ray.init(num_cpus=2)``)."""

from __future__ import annotations

import json
import logging
import os
import socket
import sys

import pytest

from vid2cad_fg.batch import BatchSettings, discover, run_batch
from vid2cad_fg.batch.ray_engine import check_reachable, import_ray
from vid2cad_fg.core.errors import Vid2CadError

from .videos import assert_same_alignments, make_videos

try:
    import ray
except ImportError:
    ray = None
needs_ray = pytest.mark.skipif(ray is None, reason="ray is not installed (pip install -e "
                                                   "'.[ray]')")


@pytest.fixture(scope="module")
def local_ray():
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")     # nothing leaves the machine
    ray.init(num_cpus=2, include_dashboard=False, logging_level=logging.WARNING,
             log_to_driver=False)
    yield
    ray.shutdown()


@needs_ray
def test_ray_gives_the_local_results_failures_and_resumption(local_ray, tmp_path):
    src = make_videos(tmp_path / "in", 4, seed=100, corrupt=2)
    local = run_batch(discover(src), BatchSettings(out_dir=tmp_path / "local"), workers=1)
    remote = run_batch(discover(src), BatchSettings(out_dir=tmp_path / "ray"), engine="ray",
                       workers=2)
    assert sorted(remote.solved) == sorted(local.solved) == ["v00", "v01", "v03"]
    assert remote.failures == local.failures and [f["name"] for f in remote.failures] == ["v02"]
    assert all(int(o.worker.split(":")[1]) != os.getpid() for o in remote.outcomes)
    for name in local.solved:
        assert_same_alignments(_json(tmp_path / "ray" / name / "alignments.json"),
                               _json(tmp_path / "local" / name / "alignments.json"))
    again = run_batch(discover(src), BatchSettings(out_dir=tmp_path / "ray"), engine="ray",
                      workers=2)
    assert again.solved == [] and sorted(again.skipped) == ["v00", "v01", "v03"]
    assert ray.is_initialized()            # a Ray the engine did not start stays up


def _json(path):
    return json.loads(path.read_text())


def test_without_ray_the_engine_says_how_to_install_it(monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)
    with pytest.raises(Vid2CadError, match=r"pip install 'vid2cad-fg\[ray\]'"):
        import_ray()


def test_an_address_nobody_listens_on_fails_fast():
    with socket.socket() as s:            # a port that was free a moment ago
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    for address in (f"127.0.0.1:{port}", f"ray://127.0.0.1:{port}"):
        with pytest.raises(Vid2CadError, match=f"--address {address}: cannot reach Ray there"):
            check_reachable(address, timeout=2)
    check_reachable("auto")               # left to Ray
