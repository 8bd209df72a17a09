"""Levels as Ray tasks: on a local Ray started by the test (2 CPUs), and on a Ray
cluster given by address. Skipped when Ray is not installed (``s3rr-gym[ray]``)."""

from __future__ import annotations

import subprocess
import sys

import pytest
import torch as th
from conftest import TINY_LEVELS, tiny_learner

from s3rr_gym.degraders.noise import NoiseDegrader

ray = pytest.importorskip("ray")


def _state_equal(a, b) -> bool:
    return set(a) == set(b) and all(th.equal(a[k], b[k]) for k in a)


def test_ray_fit_on_a_local_ray_matches_the_serial_fit(tiny_fit):
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        result = tiny_learner(tiny_fit.seed, executor="ray").fit(
            tiny_fit.demos, tiny_fit.env_id, degrader=NoiseDegrader(levels=TINY_LEVELS)
        )
        assert ray.is_initialized()  # a Ray the fit did not start is left running
    finally:
        ray.shutdown()
    assert result.diagnostics["execution"]["executor"] == "ray"
    assert result.diagnostics["execution"]["ran"] == ["level-000", "level-001", "level-002", "level-003", "prepare"]
    assert _state_equal(result.reward_net.state_dict(), tiny_fit.result.reward_net.state_dict())
    assert [d.eta for d in result.dataset] == [d.eta for d in tiny_fit.result.dataset]


_CLUSTER = """
import sys, ray
ray.init(num_cpus=2, include_dashboard=False)
print(ray.get_runtime_context().gcs_address, flush=True)
sys.stdin.read()  # hold the cluster until the test closes stdin
ray.shutdown()
"""


@pytest.mark.slow
def test_ray_fit_against_a_cluster_address(tiny_fit):
    """A cluster owned by another process; the fit connects with ``ray_address`` and
    disconnects at the end, leaving the cluster up."""
    cluster = subprocess.Popen(
        [sys.executable, "-c", _CLUSTER], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True
    )
    try:
        address = cluster.stdout.readline().strip()
        assert address, "the Ray cluster did not start"
        assert not ray.is_initialized()
        result = tiny_learner(tiny_fit.seed, executor="ray", ray_address=address).fit(
            tiny_fit.demos, tiny_fit.env_id, degrader=NoiseDegrader(levels=TINY_LEVELS)
        )
        assert not ray.is_initialized()  # the fit disconnected what it connected
        assert cluster.poll() is None  # and left the cluster running
    finally:
        cluster.stdin.close()
        cluster.wait(timeout=120)
    assert result.diagnostics["execution"]["address"] == address
    assert _state_equal(result.reward_net.state_dict(), tiny_fit.result.reward_net.state_dict())
