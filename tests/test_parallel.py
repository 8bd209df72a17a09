"""Levels in parallel worker processes: same result as serial, level order, progress,
option checks, and a clear refusal of a script without a ``__main__`` guard."""

from __future__ import annotations

import dataclasses
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch as th
from conftest import TINY_ENV, TINY_LEVELS, tiny_learner
from counting_degrader import CountingDegrader

from s3rr_gym.degraders.base import DegradationContext
from s3rr_gym.degraders.noise import NoiseDegrader
from s3rr_gym.errors import ConfigError, MissingDependencyError, S3RRError
from s3rr_gym.phase1.executors import ProcessExecutor, SerialExecutor, make_executor

TESTS_DIR = Path(__file__).resolve().parent


def _state_equal(a, b) -> bool:
    return set(a) == set(b) and all(th.equal(a[k], b[k]) for k in a)


def _same_dataset(a, b) -> None:
    assert [d.eta for d in a] == [d.eta for d in b]
    for x, y in zip(a, b):
        assert np.array_equal(x.trajectory.obs, y.trajectory.obs)
        assert np.array_equal(x.trajectory.acts, y.trajectory.acts)
        assert x.reference_return == y.reference_return


def test_n_jobs_2_gives_the_same_learned_reward_as_n_jobs_1(tiny_fit):
    """The built-in noise degrader (its AIRL run as the shared step, then rollout
    levels) in 2 worker processes vs the session's serial fit with the same seed."""
    parallel = tiny_learner(tiny_fit.seed, n_jobs=2).fit(
        tiny_fit.demos, tiny_fit.env_id, degrader=NoiseDegrader(levels=TINY_LEVELS)
    )
    serial = tiny_fit.result
    assert parallel.diagnostics["execution"]["executor"] == "process"
    assert serial.diagnostics["execution"]["executor"] == "serial"
    assert _state_equal(parallel.reward_net.state_dict(), serial.reward_net.state_dict())
    _same_dataset(parallel.dataset, serial.dataset)
    assert parallel.dataset.levels == tuple(TINY_LEVELS)
    assert parallel.diagnostics["shared_airl"]["timesteps"] == serial.diagnostics["shared_airl"]["timesteps"]


def test_parallel_levels_come_back_in_level_order_with_worker_progress(tiny_demos, tmp_path):
    """Level 0 waits until level 1 has finished in the other worker; the output is
    still in level order, identical to the serial run, and the workers' AIRL progress
    reaches the parent."""
    learner = tiny_learner(0)
    events = []
    ctx = DegradationContext(
        env_id=TINY_ENV, env_kwargs={}, airl=learner.airl, rollout=learner.rollout, seed=0,
        progress=lambda label, done, total: events.append((label, done, total)),
    )
    ck = tmp_path / "ck"
    parallel = CountingDegrader((0.0, 0.5), order_dir=str(tmp_path)).degrade(
        tiny_demos, ctx, executor=ProcessExecutor(2), checkpoint_dir=ck
    )
    parallel_events = list(events)
    serial = CountingDegrader((0.0, 0.5)).degrade(tiny_demos, dataclasses.replace(ctx, progress=None))
    # the parent checkpointed both levels as they came back; a rerun reuses them
    counter = tmp_path / "count.txt"
    again = CountingDegrader((0.0, 0.5), counter=str(counter)).degrade(
        tiny_demos, dataclasses.replace(ctx, progress=None), executor=ProcessExecutor(2), checkpoint_dir=ck
    )
    assert not counter.exists() and again.run_info["reused"] == ["level-000", "level-001"]
    assert [lv.stats["pid"] for lv in again.levels] == [lv.stats["pid"] for lv in parallel.levels]

    assert [lv.spec.eta for lv in parallel.levels] == [0.0, 0.5]
    pids = {lv.stats["pid"] for lv in parallel.levels}
    assert len(pids) == 2 and os.getpid() not in pids  # two workers, not this process
    for p, s in zip(parallel.levels, serial.levels):
        assert p.spec == s.spec
        for tp, ts in zip(p.trajectories, s.trajectories):
            assert np.array_equal(tp.obs, ts.obs) and np.array_equal(tp.acts, ts.acts)
        assert _state_equal(p.airl.reward_net.state_dict(), s.airl.reward_net.state_dict())
    assert _state_equal(parallel.reference_reward.state_dict(), serial.reference_reward.state_dict())

    rounds = learner.airl.total_timesteps // learner.airl.round_timesteps
    for i in (1, 2):
        label = f"level {i}/2: counting: AIRL eta={(i - 1) * 0.5:g}"
        assert (label, rounds, rounds) in parallel_events, parallel_events
    done = [d for label, d, _ in parallel_events if label == "counting_test: levels"]
    assert done == [0, 1, 2]
    # level 1 (index 1, no sleep) finished first: the parent saw one level done while
    # level 0's AIRL progress had not reached its end yet
    first_done = parallel_events.index(("counting_test: levels", 1, 2))
    assert ("level 1/2: counting: AIRL eta=0", rounds, rounds) in parallel_events[first_done:]


def test_executor_options_are_checked():
    with pytest.raises(ConfigError, match="n_jobs must be a positive int or -1"):
        make_executor(n_jobs=0)
    with pytest.raises(ConfigError, match="'serial', 'process', 'ray'"):
        make_executor("threads")
    with pytest.raises(ConfigError, match="needs executor='ray'"):
        make_executor("process", n_jobs=2, ray_address="auto")
    with pytest.raises(ConfigError, match="needs executor='process'"):
        make_executor("serial", n_jobs=2)
    with pytest.raises(ConfigError, match="torch_threads"):
        tiny_learner(0, n_jobs=2, torch_threads=0)
    assert make_executor(n_jobs=-1).n_jobs >= 1
    assert isinstance(make_executor(n_jobs=1), SerialExecutor)


def test_missing_ray_names_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` now raises ImportError
    with pytest.raises(MissingDependencyError, match=r"s3rr-gym\[ray\]") as info:
        tiny_learner(0, executor="ray")
    assert isinstance(info.value, (S3RRError, ImportError))


_UNGUARDED = """
import sys
sys.path.insert(0, {tests!r})
from conftest import TINY_ENV, random_demos, tiny_learner
from counting_degrader import CountingDegrader

# no `if __name__ == "__main__":` guard: every spawned worker runs this again
tiny_learner(0, n_jobs=2).fit(random_demos(TINY_ENV, 2, seed=100), TINY_ENV, degrader=CountingDegrader())
"""


@pytest.mark.slow  # three interpreters importing torch: 10-40 s on this machine
def test_a_script_without_main_guard_gets_a_clear_error(tmp_path):
    script = tmp_path / "unguarded.py"
    script.write_text(_UNGUARDED.format(tests=str(TESTS_DIR)))
    proc = subprocess.run([sys.executable, str(script)], cwd=tmp_path, capture_output=True, text=True, timeout=240)
    assert proc.returncode != 0
    # the parent's error and the worker's refusal both explain the guard
    assert "ParallelExecutionError" in proc.stderr
    assert 'if __name__ == "__main__":' in proc.stderr
    assert "inside a worker process while it imported the main script" in proc.stderr
