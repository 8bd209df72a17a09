"""Checkpoints of phase 1: plain packing of level results, atomic units, resuming a
killed fit, and refusing a directory written for other arguments."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch as th
from conftest import TINY_ENV, random_demos, tiny_learner
from counting_degrader import CountingDegrader, read_counts

import s3rr_gym
import s3rr_gym.phase1.checkpoint as fingerprint_module
from s3rr_gym.degraders.base import DegradationContext, LevelResult, LevelSpec
from s3rr_gym.errors import ArtifactError, CheckpointMismatchError, S3RRError, SerializationError
from s3rr_gym.phase1.airl import AIRLRun
from s3rr_gym.phase1.checkpoint import Checkpoint, fit_arguments
from s3rr_gym.phase1.serialize import pack, unpack

TESTS_DIR = Path(__file__).resolve().parent


def _ctx(seed: int = 0, **learner_overrides) -> DegradationContext:
    learner = tiny_learner(seed, **learner_overrides)
    return DegradationContext(env_id=TINY_ENV, env_kwargs={}, airl=learner.airl, rollout=learner.rollout, seed=seed)


def _state_equal(a, b) -> bool:
    return set(a) == set(b) and all(th.equal(a[k], b[k]) for k in a)


@pytest.fixture(scope="module")
def demos():
    return random_demos(TINY_ENV, 2, seed=100)


@pytest.fixture(scope="module")
def level_result(demos) -> LevelResult:
    """One real level of the counting degrader (a tiny AIRL run and 2 rollouts)."""
    deg = CountingDegrader()
    spec = deg.levels(demos)[1]
    return deg.run_level(spec, demos, _ctx(), None)


def test_pack_unpack_round_trip_of_a_level_with_its_airl_run(level_result, tmp_path):
    packed = pack(level_result)
    # plain parts only: JSON tree, numeric arrays, bytes
    json.dumps(packed.tree)
    assert all(isinstance(a, np.ndarray) and a.dtype.kind in "biuf" for a in packed.arrays.values())
    assert all(isinstance(b, bytes) for b in packed.blobs.values())

    ck = Checkpoint(tmp_path / "ck", {"what": "round trip"})
    ck.save("level-001", packed)
    for back in (unpack(packed), unpack(ck.load("level-001"))):
        assert isinstance(back, LevelResult) and isinstance(back.airl, AIRLRun)
        assert back.spec == level_result.spec
        assert back.stats == dict(level_result.stats)
        assert len(back.trajectories) == len(level_result.trajectories)
        for t0, t1 in zip(level_result.trajectories, back.trajectories):
            assert np.array_equal(t0.obs, t1.obs) and np.array_equal(t0.acts, t1.acts)
            assert np.array_equal(t0.rews, t1.rews) and t0.terminal == t1.terminal
        # the discriminator, its g(s) term, and the generator behave identically
        assert _state_equal(level_result.airl.reward_net.state_dict(), back.airl.reward_net.state_dict())
        traj = level_result.trajectories[0]
        assert back.airl.reference_reward.trajectory_return(traj) == level_result.airl.reference_reward.trajectory_return(traj)
        obs = np.asarray(traj.obs[:20])
        th.manual_seed(5)
        a0, _ = level_result.airl.policy.predict(obs)
        th.manual_seed(5)
        a1, _ = back.airl.policy.predict(obs)
        assert np.array_equal(a0, a1)
        assert _state_equal(level_result.airl.policy.policy.state_dict(), back.airl.policy.policy.state_dict())


def test_pack_names_what_cannot_be_serialised():
    spec = LevelSpec(eta=0.5, params={"index": 0})
    bad = LevelResult(spec, (), None, {"ok": 1.0, "callback": lambda: None})
    with pytest.raises(SerializationError, match=r"stats\['callback'\].*function") as info:
        pack(bad, what="level 1 output")
    assert isinstance(info.value, (S3RRError, TypeError))
    with pytest.raises(SerializationError, match="dtype <U"):
        pack({"names": np.array(["a", "b"])})


def test_tuples_dicts_tensors_and_tags_survive_packing():
    value = {"t": (1, 2.5, None), "$type": "not a tag", "x": th.arange(3.0), "nested": [{"a": np.ones(2)}]}
    back = unpack(pack(value))
    assert back["t"] == (1, 2.5, None) and back["$type"] == "not a tag"
    assert th.equal(back["x"], th.arange(3.0)) and np.array_equal(back["nested"][0]["a"], np.ones(2))


def test_unit_write_is_atomic_and_corruption_is_detected(tmp_path):
    ck = Checkpoint(tmp_path, {"seed": 0})
    ck.save("level-000", pack({"w": np.arange(5.0)}))
    units = tmp_path / "units"
    assert sorted(p.name for p in units.iterdir()) == ["level-000"]  # no temporary left behind
    # a temporary folder left by a killed writer is ignored and cleaned up on reopen
    (units / ".tmp-level-001-xyz").mkdir()
    (units / ".tmp-level-001-xyz" / "arrays.safetensors").write_bytes(b"partial")
    ck = Checkpoint(tmp_path, {"seed": 0})
    assert ck.keys() == ("level-000",) and ck.load("level-001") is None
    assert not (units / ".tmp-level-001-xyz").exists()
    data = bytearray((units / "level-000" / "arrays.safetensors").read_bytes())
    data[-1] ^= 0xFF
    (units / "level-000" / "arrays.safetensors").write_bytes(bytes(data))
    with pytest.raises(ArtifactError, match=r"level-000.*SHA-256.*delete"):
        ck.load("level-000")


def test_mismatched_arguments_are_refused_naming_what_differs(demos, tmp_path, monkeypatch):
    deg = CountingDegrader()
    specs = deg.levels(demos)
    base = fit_arguments(deg, demos, _ctx(0), specs)
    Checkpoint(tmp_path, base)
    Checkpoint(tmp_path, fit_arguments(deg, demos, _ctx(0), specs))  # same arguments: accepted

    cases = {
        "seed: 0 -> 1": fit_arguments(deg, demos, _ctx(1), specs),
        "demos.sha256": fit_arguments(deg, demos[::-1], _ctx(0), specs),  # same demos, other order
        "degrader.config.etas": fit_arguments(CountingDegrader((0.0, 1.0)), demos, _ctx(0), CountingDegrader((0.0, 1.0)).levels(demos)),
        "env.kwargs.g": fit_arguments(deg, demos, DegradationContext(
            env_id=TINY_ENV, env_kwargs={"g": 9.0}, airl=_ctx().airl, rollout=_ctx().rollout, seed=0), specs),
        "airl.total_timesteps: 256 -> 512": fit_arguments(deg, demos, DegradationContext(
            env_id=TINY_ENV, env_kwargs={}, airl=_ctx().airl.replace(total_timesteps=512), rollout=_ctx().rollout, seed=0), specs),
    }
    for what, args in cases.items():
        with pytest.raises(CheckpointMismatchError, match="other arguments") as info:
            Checkpoint(tmp_path, args)
        assert what in str(info.value), (what, str(info.value))
        assert isinstance(info.value, (S3RRError, ValueError))

    stored_version = s3rr_gym.__version__
    # the version is read from the installed metadata (not by importing the package)
    monkeypatch.setattr(fingerprint_module, "package_version", lambda: "99.0.0")
    with pytest.raises(CheckpointMismatchError, match=rf"package_version: '{stored_version}' -> '99.0.0'"):
        Checkpoint(tmp_path, fit_arguments(deg, demos, _ctx(0), specs))


def test_fit_refuses_a_foreign_or_mismatched_directory_before_any_work(demos, tmp_path):
    counter = tmp_path / "count.txt"
    deg = CountingDegrader(counter=str(counter))
    Checkpoint(tmp_path / "ck", fit_arguments(deg, demos, _ctx(0), deg.levels(demos)))
    with pytest.raises(CheckpointMismatchError, match="seed: 0 -> 3"):
        tiny_learner(3).fit(demos, TINY_ENV, degrader=deg, checkpoint_dir=tmp_path / "ck")
    other = tmp_path / "not-a-checkpoint"
    other.mkdir()
    (other / "notes.txt").write_text("mine")
    with pytest.raises(CheckpointMismatchError, match="not an s3rr_gym checkpoint"):
        tiny_learner(0).fit(demos, TINY_ENV, degrader=deg, checkpoint_dir=other)
    assert read_counts(str(counter)) == {}  # no level ran


_KILLED_FIT = """
import sys
sys.path.insert(0, {tests!r})
from conftest import TINY_ENV, random_demos, tiny_learner
from counting_degrader import CountingDegrader

demos = random_demos(TINY_ENV, 2, seed=100)
deg = CountingDegrader(counter={counter!r}, gate={gate!r})
tiny_learner(0).fit(demos, TINY_ENV, degrader=deg, checkpoint_dir={ck!r})
print("FINISHED")
"""


def test_fit_killed_after_its_first_level_resumes_without_retraining_it(demos, tmp_path):
    ck, counter, gate = tmp_path / "ck", tmp_path / "count.txt", tmp_path / "gate"
    script = tmp_path / "fit.py"
    script.write_text(_KILLED_FIT.format(tests=str(TESTS_DIR), counter=str(counter), gate=str(gate), ck=str(ck)))
    proc = subprocess.Popen(
        [sys.executable, str(script)], cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
        start_new_session=True,
    )
    try:
        done_marker = ck / "units" / "level-000" / "unit.json"
        deadline = time.monotonic() + 120
        while not done_marker.exists():
            assert proc.poll() is None, proc.communicate()[1].decode()[-3000:]
            assert time.monotonic() < deadline, "level 0 did not finish in time"
            time.sleep(0.05)
        # level 1 has started (it waits at the gate) when level 0's unit is on disk
        while read_counts(str(counter)).get(1, 0) < 1:
            assert time.monotonic() < deadline
            time.sleep(0.05)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
        proc.communicate()
    assert proc.returncode == -signal.SIGKILL
    assert read_counts(str(counter)) == {0: 1, 1: 1}
    assert not (ck / "units" / "level-001").exists()

    resumed = tiny_learner(0).fit(demos, TINY_ENV, degrader=CountingDegrader(counter=str(counter)), checkpoint_dir=ck)
    counts = read_counts(str(counter))
    assert counts == {0: 1, 1: 2, 2: 1}, counts  # level 0 was not trained again
    execution = resumed.diagnostics["execution"]
    assert execution["reused"] == ["level-000"] and execution["ran"] == ["level-001", "level-002"]

    fresh = tiny_learner(0).fit(demos, TINY_ENV, degrader=CountingDegrader())
    assert _state_equal(resumed.reward_net.state_dict(), fresh.reward_net.state_dict())
    assert [d.eta for d in resumed.dataset] == [d.eta for d in fresh.dataset]
    for a, b in zip(resumed.dataset, fresh.dataset):
        assert np.array_equal(a.trajectory.obs, b.trajectory.obs) and a.reference_return == b.reference_return

    # a third run reuses every level and trains nothing
    again = tiny_learner(0).fit(demos, TINY_ENV, degrader=CountingDegrader(counter=str(counter)), checkpoint_dir=ck)
    assert read_counts(str(counter)) == counts
    assert again.diagnostics["execution"]["ran"] == []
    assert _state_equal(again.reward_net.state_dict(), fresh.reward_net.state_dict())


def test_noise_fit_checkpoints_its_shared_airl_run(tiny_fit, tmp_path):
    """The built-in noise degrader: its AIRL run (the shared step) and its rollout
    levels are checkpointed; a level recomputed on resume uses the stored AIRL run."""
    from conftest import TINY_LEVELS

    from s3rr_gym.degraders.noise import NoiseDegrader

    ck = tmp_path / "ck"
    first = tiny_learner(0).fit(tiny_fit.demos, TINY_ENV, degrader=NoiseDegrader(levels=TINY_LEVELS), checkpoint_dir=ck)
    assert sorted(p.name for p in (ck / "units").iterdir()) == ["level-000", "level-001", "level-002", "level-003", "prepare"]
    assert any(p.suffix == ".zip" for p in (ck / "units" / "prepare").iterdir())  # the SB3 model zip
    assert _state_equal(first.reward_net.state_dict(), tiny_fit.result.reward_net.state_dict())

    import shutil

    shutil.rmtree(ck / "units" / "level-002")
    resumed = tiny_learner(0).fit(tiny_fit.demos, TINY_ENV, degrader=NoiseDegrader(levels=TINY_LEVELS), checkpoint_dir=ck)
    execution = resumed.diagnostics["execution"]
    assert execution["ran"] == ["level-002"]
    assert execution["reused"] == ["level-000", "level-001", "level-003", "prepare"]
    assert _state_equal(resumed.reward_net.state_dict(), tiny_fit.result.reward_net.state_dict())
    # the stored AIRL run's stats, wall time included: it was not trained again
    assert resumed.diagnostics["shared_airl"] == first.diagnostics["shared_airl"]
