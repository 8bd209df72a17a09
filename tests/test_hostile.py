"""Issue 18: files others send you. No code runs from a run folder, a checkpoint, an
agent or a demo file; every edit is refused naming the file; every bad input gets the
package's own error (one line on the command line). The cases live in
``hostile_cases.py`` (shared with ``benchmarks/hostile_before_after.py``); here each
must end ``clear`` (or ``safe``: a pickle ignored, nothing ran), and random single-bit
flips of every file of a saved run and of a checkpoint must load identical content or
raise a package error: never a raw exception, never silently different content."""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

import hostile_cases as H
import numpy as np
import pytest

from s3rr_gym.errors import S3RRError


@pytest.fixture(scope="module")
def materials(tmp_path_factory) -> H.Materials:
    return H.build_materials(tmp_path_factory.mktemp("hostile") / "m")


@pytest.fixture(autouse=True)
def _restore_sys_path():
    before = list(sys.path)
    yield
    sys.path[:] = before
    sys.modules.pop("s3rr_evilmod", None)


@pytest.mark.parametrize("case", H.CASES, ids=[c.id for c in H.CASES])
def test_hostile_case(case, materials, tmp_path):
    out = H.classify(case, H.Ctx(tmp_path, materials))
    assert not (tmp_path / H.SENTINEL_NAME).exists(), f"code ran: {out}"
    allowed = ("clear", "safe") if case.loads_ok else ("clear",)
    assert out["kind"] in allowed, out


def test_fit_refuses_before_work(materials, tmp_path):
    """The fit cases fail before phase 1 starts (the counting degrader logs each level)."""
    for case in H.CASES:
        if case.id.startswith("fit-") and "degrader" not in case.id and "checkpoint" not in case.id \
                and "npz" not in case.id:
            H.classify(case, H.Ctx(tmp_path, materials))
    assert not (tmp_path / "levels-started.txt").exists()


def _flips(files, n, seed):
    rng = np.random.default_rng(seed)
    for path in files:
        size = path.stat().st_size
        for _ in range(n):
            yield path, int(rng.integers(size)), int(rng.integers(8))


def _flip_sweep(root: Path, open_all, n: int, seed: int) -> dict:
    baseline = open_all()
    counts = {"identical": 0, "refused": 0}
    files = sorted(p for p in root.rglob("*") if p.is_file())
    assert len(files) >= 5
    for path, offset, bit in _flips(files, n, seed):
        original = path.read_bytes()
        H.flip_byte(path, offset, bit)
        try:
            got = open_all()
        except S3RRError:
            counts["refused"] += 1
        except Exception as exc:  # pragma: no cover - the failure this test exists for
            pytest.fail(f"flip of bit {bit} at {offset} of {path.relative_to(root)}: raw {type(exc).__name__}: {exc}")
        else:
            assert H.same(got, baseline), f"flip of bit {bit} at {offset} of {path.relative_to(root)} loaded other content"
            counts["identical"] += 1
        finally:
            path.write_bytes(original)
    return counts


def _run_sweep(materials, tmp_path, n, seed):
    run = tmp_path / "run"
    shutil.copytree(materials.run, run)
    return _flip_sweep(run, lambda: H.open_run_fully(run), n, seed)


def _checkpoint_sweep(materials, tmp_path, n, seed):
    ck = tmp_path / "ckpt"
    shutil.copytree(materials.ckpt, ck)
    return _flip_sweep(ck, lambda: H.open_checkpoint_fully(ck, materials.arguments), n, seed)


def test_bit_flips_of_a_run_folder(materials, tmp_path):
    counts = _run_sweep(materials, tmp_path, 3, seed=0)
    assert counts["refused"] > 0


def test_bit_flips_of_a_checkpoint(materials, tmp_path):
    counts = _checkpoint_sweep(materials, tmp_path, 3, seed=0)
    assert counts["refused"] > 0


@pytest.mark.slow
def test_bit_flips_sweep(materials, tmp_path):
    _run_sweep(materials, tmp_path / "a", 60, seed=1)
    _checkpoint_sweep(materials, tmp_path / "b", 30, seed=1)


def test_no_pickle_is_loaded_when_opening(materials, monkeypatch):
    """Opening a run folder and a checkpoint never reaches pickle or cloudpickle."""
    import pickle

    import cloudpickle

    def refuse(*args, **kwargs):
        raise AssertionError("unpickling was attempted")

    monkeypatch.setattr(cloudpickle, "loads", refuse)
    monkeypatch.setattr(pickle, "loads", refuse)
    monkeypatch.setattr(pickle, "load", refuse)
    H.open_run_fully(materials.run)
    H.open_checkpoint_fully(materials.ckpt, materials.arguments)


def test_verify_names_the_edited_file(materials, tmp_path):
    from s3rr_gym.errors import ArtifactError
    from s3rr_gym.run_folder import read_run

    run = tmp_path / "run"
    shutil.copytree(materials.run, run)
    read_run(run).verify()
    with open(run / "reward" / "reward.json", "a") as f:
        f.write(" ")  # still the same JSON: only the digest can tell
    with pytest.raises(ArtifactError, match=r"reward\.json does not match its SHA-256"):
        read_run(run).verify()
    with pytest.raises(ArtifactError, match=r"reward\.json does not match its SHA-256"):
        read_run(run).reward()


def test_agents_saved_by_the_package_load_without_pickle(tmp_path, monkeypatch):
    """save_agent writes .policy.json and .vecnormalize.npz; load_agent needs no pickle,
    and the loaded policy acts like the saved one."""
    import cloudpickle
    import gymnasium as gym
    from stable_baselines3 import PPO
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import VecNormalize

    from s3rr_gym.agents import load_agent, save_agent

    venv = VecNormalize(make_vec_env("Pendulum-v1", n_envs=1, seed=0))
    import torch as th
    model = PPO("MlpPolicy", venv, n_steps=64, batch_size=64, device="cpu", seed=0,
                policy_kwargs={"net_arch": [8], "activation_fn": th.nn.Tanh})
    model.learn(64)
    path = save_agent(model, venv, tmp_path / "agent.zip")
    assert (tmp_path / "agent.policy.json").is_file() and (tmp_path / "agent.vecnormalize.npz").is_file()
    monkeypatch.setattr(cloudpickle, "loads", lambda *a, **k: pytest.fail("unpickled"))
    env = gym.make("Pendulum-v1")
    loaded, stats = load_agent(path, observation_space=env.observation_space, action_space=env.action_space)
    obs = np.random.default_rng(0).standard_normal((5, 3)).astype(np.float32)
    np.testing.assert_allclose(loaded.predict(obs, deterministic=True)[0], model.predict(obs, deterministic=True)[0])
    assert loaded.policy.mlp_extractor.policy_net[1].__class__ is th.nn.Tanh
    np.testing.assert_allclose(stats.obs_rms.mean, venv.obs_rms.mean)
