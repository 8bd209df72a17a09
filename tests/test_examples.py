"""Every example runs, as a script, on its --tiny smoke budget (subprocesses)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import pytest
import yaml

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"


def _run(script: str, *args: str, cwd: Path, timeout: int = 120,
         **env_vars: str) -> subprocess.CompletedProcess:
    env = dict(os.environ, OMP_NUM_THREADS="1", MKL_NUM_THREADS="1", MPLBACKEND="Agg", **env_vars)
    proc = subprocess.run([sys.executable, str(EXAMPLES / script), *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=timeout)
    assert proc.returncode == 0, f"{script} exited {proc.returncode}\n{proc.stdout}\n{proc.stderr}"
    return proc


@pytest.fixture(scope="session")
def run_folder(tiny_fit, tmp_path_factory) -> Path:
    """The session's tiny Pendulum fit, saved as a run folder."""
    return tiny_fit.result.save(tmp_path_factory.mktemp("examples") / "run", report=False)


def _true_return(stdout: str) -> float:
    line = [ln for ln in stdout.splitlines() if "true return" in ln][-1]
    return float(line.split("true return")[1].split()[0])


def _is_pendulum_true_return(value: float) -> bool:
    # Pendulum's reward lies in [-16.3, 0] a step (200 steps). An agent trained for a few
    # dozen steps swings like a random one, far below -100; a (normalised) learned return
    # printed by mistake would sit near 0.
    return -16.3 * 200 <= value < -100.0


def test_sac_single_env(run_folder, tmp_path):
    proc = _run("train_sac_learned_reward.py", "--reward", str(run_folder), "--tiny", cwd=tmp_path)
    assert "SAC, 64 steps" in proc.stdout
    assert _is_pendulum_true_return(_true_return(proc.stdout))


def test_ppo_vecenv(run_folder, tmp_path):
    # the env-var form of --tiny
    proc = _run("train_ppo_vecenv.py", "--reward", str(run_folder), cwd=tmp_path, S3RR_EXAMPLES_TINY="1")
    assert "PPO (2 envs), 128 steps" in proc.stdout
    assert _is_pendulum_true_return(_true_return(proc.stdout))


def test_rl_zoo_env_wrapper(run_folder, tmp_path):
    proc = _run("rl_zoo_env_wrapper.py", "--env", "Pendulum-v1", "--reward", str(run_folder), "--tiny",
                cwd=tmp_path)
    assert "s3rr_gym.wrappers.rl_zoo_wrapper" in proc.stdout
    assert _is_pendulum_true_return(_true_return(proc.stdout))


def test_rl_zoo_yaml_names_an_importable_wrapper(run_folder):
    """What rl-zoo does with the file: import the dotted name, call it on an env."""
    import importlib

    from s3rr_gym.errors import SpaceMismatchError
    from s3rr_gym.wrappers import LearnedRewardWrapper, rl_zoo_wrapper

    conf = yaml.safe_load((EXAMPLES / "rl_zoo_hyperparams.yml").read_text())
    assert set(conf) == {"HalfCheetah-v4", "HalfCheetah-v5", "Pendulum-v1"}
    for env_id, hp in conf.items():
        (name, kwargs), = hp["env_wrapper"][0].items()
        module, _, attr = name.rpartition(".")
        factory = getattr(importlib.import_module(module), attr)
        assert factory is rl_zoo_wrapper, f"{env_id}: {name}"
        assert set(kwargs) == {"reward_path", "normalize"} and kwargs["normalize"] is True
        if env_id not in gym.registry:  # MuJoCo -v5 envs came with gymnasium 1.0 (the modern lane)
            assert env_id.endswith("-v5") and int(gym.__version__.split(".")[0]) < 1, env_id
            continue
        # every entry is called the way rl-zoo calls it, on the session's Pendulum reward
        env = gym.make(env_id)
        if env_id != "Pendulum-v1":
            # a Pendulum reward around another env is refused, naming the mismatch
            with pytest.raises(SpaceMismatchError, match=r"shape \(3,\) but .* shape \(17,\)"):
                factory(env, **{**kwargs, "reward_path": str(run_folder)})
            continue
        env = factory(env, **{**kwargs, "reward_path": str(run_folder)})
        assert isinstance(env, LearnedRewardWrapper) and env.normalize is True
        env.reset(seed=0)
        _, r, *_, info = env.step(env.action_space.sample())
        assert "original_reward" in info and r != info["original_reward"]


@pytest.mark.slow
def test_quickstart_example_tiny(tmp_path):
    _run("quickstart.py", "--tiny", "--env", "Pendulum-v1", cwd=tmp_path, timeout=600)
