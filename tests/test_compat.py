"""The two supported stacks (gymnasium 0.29 / SB3 2.2.1 and gymnasium 1.x / SB3 2.9 / numpy 2):
default env versions, wrapper attribute access, vector-env autoreset, MuJoCo's settotalmass
warning, and what the package may load. Every test runs in both CI lanes."""

from __future__ import annotations

import ast
from pathlib import Path

import gymnasium as gym
import mujoco
import numpy as np
import pytest
from stable_baselines3.common.vec_env import DummyVecEnv

import s3rr_gym
from s3rr_gym import LearnedRewardVecWrapper, LearnedRewardWrapper
from s3rr_gym._compat import GYMNASIUM_1, default_env_id, env_attr, make_env, quiet_mujoco_compile
from s3rr_gym.errors import ConfigError, EnvironmentMismatchError

PACKAGE = Path(s3rr_gym.__file__).resolve().parent


def _mujoco_version() -> tuple:
    return tuple(int(p) for p in mujoco.__version__.split(".")[:2])


def test_default_env_version_follows_gymnasium():
    major = int(gym.__version__.split(".")[0])
    assert GYMNASIUM_1 == (major >= 1)
    assert default_env_id("Ant") == ("Ant-v5" if major >= 1 else "Ant-v4")
    gym.spec(default_env_id("HalfCheetah"))  # registered on this gymnasium
    gym.spec("HalfCheetah-v4")  # -v4 stays accepted on both


def test_quickstart_and_cli_default_to_the_newest_mujoco_version():
    import inspect

    from s3rr_gym import quickstart
    from s3rr_gym.cli import build_parser

    assert inspect.signature(quickstart.run).parameters["env_id"].default is None
    args = build_parser().parse_args(["quickstart"])
    assert args.env == default_env_id("HalfCheetah")


def test_wrapper_on_the_default_mujoco_env(reward_factory):
    env_id = default_env_id("HalfCheetah")
    base = make_env(env_id)
    reward = reward_factory(base.observation_space, base.action_space, env_id=env_id)
    env = LearnedRewardWrapper(base, reward)
    obs, _ = env.reset(seed=0)
    env.action_space.seed(0)
    action = env.action_space.sample()
    obs2, r, _, _, info = env.step(action)
    # the wrapper's float32 numpy copy sums in another order than torch: on HalfCheetah's 17
    # inputs through random std-0.5 weights they differ by up to ~3e-6 (0.4% of unseeded
    # draws failed at atol 1e-6)
    assert np.isclose(r, reward.predict(obs[None], action[None], obs2[None])[0], rtol=1e-5, atol=1e-5)
    assert isinstance(info["original_reward"], float)
    # attributes of the inner MuJoCo env: gymnasium 1.x wrappers no longer forward them
    assert env_attr(env, "frame_skip") == 5
    assert env.unwrapped.frame_skip == 5
    assert env_attr(env, "no_such_attribute", "default") == "default"
    other = default_env_id("Walker2d")  # same shapes, other physics: refused by its id
    with pytest.raises(EnvironmentMismatchError, match=f"learned on '{env_id}' but the env is '{other}'"):
        LearnedRewardVecWrapper(DummyVecEnv([lambda: make_env(other)]), reward)


def test_lean_vec_env_reads_attributes_through_the_wrapper_stack():
    # the AIRL round's LeanVecEnv steps the envs of imitation's DummyVecEnv; SB3 and imitation ask
    # it for attributes of the inner env (gymnasium 1.x wrappers no longer forward them)
    from s3rr_gym.phase1.vec_env import LeanVecEnv

    venv = LeanVecEnv([make_env("HalfCheetah-v4") for _ in range(2)])
    assert venv.get_attr("frame_skip") == [5, 5]
    assert venv.get_attr("spec", [1])[0].id == "HalfCheetah-v4"
    assert len(venv.env_method("get_body_com", "torso", indices=[0])[0]) == 3
    with pytest.raises(AttributeError):
        venv.get_attr("no_such_attribute")
    venv.close()


@pytest.mark.parametrize("n_envs", [1, 2])
def test_gymnasium_vector_env_autoreset(n_envs, reward_factory):
    # A gymnasium vector env of LearnedRewardWrapper sub-envs: each sub-env's own step computes
    # the learned reward on the observation that step returned, so the reward of the last step
    # is r(terminal observation) under both autoreset conventions (0.29: reset in the same step,
    # terminal observation in info["final_observation"]; 1.x: reset on the next step, which
    # returns reward 0 and the new episode's first observation).
    base = gym.make("Pendulum-v1")
    reward = reward_factory(base.observation_space, base.action_space, env_id="Pendulum-v1")
    fns = [lambda: LearnedRewardWrapper(gym.make("Pendulum-v1", max_episode_steps=3), reward)] * n_envs
    venv = gym.vector.SyncVectorEnv(fns)
    obs, _ = venv.reset(seed=0)
    act = np.zeros((n_envs, 1), dtype=np.float32)
    for t in range(3):
        prev = obs
        obs, r, term, trunc, info = venv.step(act)
        if t < 2:
            np.testing.assert_allclose(r, reward.predict(prev, act, obs), rtol=1e-5, atol=1e-6)
    assert trunc.all()
    if GYMNASIUM_1:
        last = obs  # NEXT_STEP autoreset: the terminal observation is returned
        np.testing.assert_allclose(r, reward.predict(prev, act, last), rtol=1e-5, atol=1e-6)
        obs, r, term, trunc, info = venv.step(act)  # the reset step
        assert np.all(r == 0) and not trunc.any()
    else:
        last = np.stack(info["final_observation"])
        np.testing.assert_allclose(r, reward.predict(prev, act, last), rtol=1e-5, atol=1e-6)
    # the next episode's first step is again r(s') of that episode
    prev = obs
    obs, r, _, _, _ = venv.step(act)
    np.testing.assert_allclose(r, reward.predict(prev, act, obs), rtol=1e-5, atol=1e-6)
    venv.close()


def test_vec_wrapper_refuses_a_gymnasium_vector_env(reward_factory):
    base = gym.make("Pendulum-v1")
    reward = reward_factory(base.observation_space, base.action_space, env_id="Pendulum-v1")
    venv = gym.vector.SyncVectorEnv([lambda: gym.make("Pendulum-v1")])
    with pytest.raises(ConfigError, match="SB3 VecEnv.*LearnedRewardWrapper"):
        LearnedRewardVecWrapper(venv, reward)
    venv.close()


def test_settotalmass_warning_is_filtered_where_the_package_makes_envs(capfd):
    make_env("HalfCheetah-v4")
    out, err = capfd.readouterr()
    assert "settotalmass" not in out + err
    if _mujoco_version() >= (3, 16):  # MuJoCo 3.16 deprecated the attribute gymnasium's XML sets
        gym.make("HalfCheetah-v4")
        out, err = capfd.readouterr()
        assert "settotalmass" in out + err  # the filter is needed, and is only ours


def test_other_mujoco_warnings_still_print(capfd):
    before = mujoco.get_mju_user_warning()
    with quiet_mujoco_compile():
        handler = mujoco.get_mju_user_warning()
        handler("compiler attribute 'settotalmass' is deprecated and will be removed")
        handler("some other MuJoCo warning")
    out, err = capfd.readouterr()
    assert "some other MuJoCo warning" in err and "settotalmass" not in out + err
    assert mujoco.get_mju_user_warning() is before  # restored


def _torch_load_calls():
    """Every call of torch.load in the package (imported as torch or th)."""
    for path in sorted(PACKAGE.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
            if isinstance(node, ast.Call) and ast.unparse(node.func) in ("torch.load", "th.load"):
                yield path.relative_to(PACKAGE), node


def test_every_torch_load_uses_weights_only():
    bad = [f"{p}:{n.lineno}" for p, n in _torch_load_calls()
           if not any(k.arg == "weights_only" and isinstance(k.value, ast.Constant) and k.value.value is True
                      for k in n.keywords)]
    assert not bad, f"torch.load without weights_only=True: {bad}"


def test_nothing_goes_through_imitations_pickle_based_serialize():
    # imitation.data.serialize.load unpickles (.pkl) or jsonpickle-decodes infos; the policies'
    # serialize loads pickled SB3 objects from the Hub: the package imports neither
    hits = []
    for path in sorted(PACKAGE.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module:
                names = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
            hits += [f"{path.relative_to(PACKAGE)}:{node.lineno} {n}" for n in names
                     if n.startswith("imitation.") and n.endswith(".serialize")]
    assert not hits, hits
