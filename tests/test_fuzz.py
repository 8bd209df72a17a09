"""Bad input, as a careful user would try it: every case must raise the exact package
error class, before any work, with a message that names what is accepted (the fix).

The cases come from issue 10 ("raw tracebacks" and "wrong results, silently") plus
neighbours of each. A fit case runs a learner whose degrader writes a line to a file
when a level starts, so a check that fires late (after phase 1 began) fails the test.
"""

from __future__ import annotations

import math
import os
import re
import warnings
from pathlib import Path
from typing import Any, Callable, List, NamedTuple, Type

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from conftest import tiny_learner
from counting_degrader import CountingDegrader
from demo_helpers import make_demos
from imitation.data.types import Trajectory
from stable_baselines3.common.vec_env import DummyVecEnv

from s3rr_gym import (
    AIRLConfig,
    CurveConfig,
    LearnedReward,
    LearnedRewardVecWrapper,
    LearnedRewardWrapper,
    PPOConfig,
    RegressionConfig,
    RolloutConfig,
    S3RRRewardLearner,
)
from s3rr_gym._validate import check_device_available
from s3rr_gym.degraders.registry import get as get_degrader
from s3rr_gym.demos.convert import as_trajectories, validate_demos
from s3rr_gym.demos.formats import load_demos
from s3rr_gym.errors import (
    ArtifactError,
    ConfigError,
    DemoBoundsWarning,
    EnvironmentMismatchError,
    InvalidDemonstrationsError,
    OutputExistsError,
    S3RRError,
    SpaceMismatchError,
    UnknownDegraderError,
    UnknownEnvironmentError,
    UnsupportedRewardError,
)

INF, NAN = math.inf, math.nan


class Ctx(NamedTuple):
    tmp: Path
    demos: List[Any]
    counter: str

    def fit(self, demos: Any = "good", env_id: str = "Pendulum-v1", **kwargs: Any) -> Any:
        kwargs.setdefault("degrader", CountingDegrader((0.0, 1.0), counter=self.counter))
        return tiny_learner(0).fit(self.demos if isinstance(demos, str) and demos == "good" else demos, env_id, **kwargs)

    def a_file(self) -> str:
        path = self.tmp / "a_file.txt"
        path.write_text("not a folder")
        return str(path)


class Case(NamedTuple):
    id: str
    run: Callable[[Ctx], Any]
    error: Type[Exception]
    match: str  # a regex that must find what is accepted / how to fix it


def _raw(env_id: str, n: int = 2) -> List[dict]:
    """Demos as plain mappings of lists (what a user's own pipeline hands in)."""
    return [{"obs": t.obs.tolist(), "acts": t.acts.tolist()} for t in make_demos([12 + i for i in range(n)])]


def _cheetah_reward(**kwargs: Any) -> LearnedReward:
    env = gym.make("HalfCheetah-v4")
    try:
        return LearnedReward(env.observation_space, env.action_space, hidden_sizes=(4,), ensemble_size=1,
                             env_id="HalfCheetah-v4", **kwargs)
    finally:
        env.close()


def _pendulum_reward(low: float = -1.0) -> LearnedReward:
    # Pendulum's real observation box is [-1, -1, -8] .. [1, 1, 8]
    return LearnedReward(gym.spaces.Box(low, 1.0, (3,)), gym.spaces.Box(-2.0, 2.0, (1,)),
                         hidden_sizes=(4,), ensemble_size=1, env_id="Pendulum-v1")


def _random_bytes_file(ctx: Ctx, name: str, size: int = 4096) -> str:
    path = ctx.tmp / name
    path.write_bytes(np.random.default_rng(0).bytes(size))
    return str(path)


CONFIG_CASES = [
    # non-finite numbers (issue: a NaN reward / a late raw torch error)
    Case("regression-lr-inf", lambda c: RegressionConfig(learning_rate=INF), ConfigError, r"learning_rate must be a finite number > 0.*inf"),
    Case("regression-lr-nan", lambda c: RegressionConfig(learning_rate=NAN), ConfigError, r"learning_rate must be a finite number > 0"),
    Case("ppo-lr-inf", lambda c: PPOConfig(learning_rate=INF), ConfigError, r"learning_rate must be a finite number > 0"),
    Case("ppo-clip-nan", lambda c: PPOConfig(clip_range=NAN), ConfigError, r"clip_range must be a finite number > 0"),
    Case("ppo-ent-coef-inf", lambda c: PPOConfig(ent_coef=INF), ConfigError, r"ent_coef must be a finite number >= 0"),
    Case("ppo-gamma-above-1", lambda c: PPOConfig(gamma=1.5), ConfigError, r"gamma must be a finite number > 0 and <= 1"),
    Case("ppo-gamma-string", lambda c: PPOConfig(gamma="0.9"), ConfigError, r"gamma must be a finite number.*\(a str\)"),
    Case("ppo-max-grad-norm-bool", lambda c: PPOConfig(max_grad_norm=True), ConfigError, r"max_grad_norm must be a finite number > 0"),
    Case("airl-disc-lr-inf", lambda c: AIRLConfig(disc_learning_rate=INF), ConfigError, r"disc_learning_rate must be a finite number"),
    Case("regression-init-std-inf", lambda c: RegressionConfig(init_std=INF), ConfigError, r"init_std must be a finite number > 0"),
    Case("regression-target-scale-nan", lambda c: RegressionConfig(target_scale=NAN), ConfigError, r"target_scale must be a finite number > 0"),
    Case("regression-l2-negative", lambda c: RegressionConfig(l2=-0.1), ConfigError, r"l2 must be a finite number >= 0"),
    Case("regression-val-fraction-string", lambda c: RegressionConfig(validation_fraction="0.2"), ConfigError, r"validation_fraction must be a finite number >= 0 and < 1"),
    Case("regression-val-fraction-one", lambda c: RegressionConfig(validation_fraction=1.0), ConfigError, r"validation_fraction must be .*< 1"),
    Case("regression-eta-gap-nan", lambda c: RegressionConfig(ranking_min_eta_gap=NAN), ConfigError, r"ranking_min_eta_gap must be a finite number >= 0"),
    # sequences of ints (issue: "256" -> (2, 5, 6), (2.7, 9.9) -> (2, 9), "64" -> (6, 4))
    Case("hidden-sizes-string", lambda c: RegressionConfig(hidden_sizes="256"), ConfigError, r"hidden_sizes must be a list/tuple of positive int layer widths.*'256' \(a str\)"),
    Case("hidden-sizes-fractional", lambda c: RegressionConfig(hidden_sizes=(2.7, 9.9)), ConfigError, r"hidden_sizes must be a list/tuple of positive int.*element 2.7 is not an int"),
    Case("net-arch-string", lambda c: PPOConfig(net_arch="64"), ConfigError, r"net_arch must be a list/tuple of positive int layer widths"),
    Case("hidden-sizes-int", lambda c: RegressionConfig(hidden_sizes=256), ConfigError, r"hidden_sizes must be a list/tuple.*\(an int\)"),
    Case("hidden-sizes-bool", lambda c: RegressionConfig(hidden_sizes=[True, 8]), ConfigError, r"hidden_sizes must be a list/tuple of positive int"),
    Case("hidden-sizes-nan", lambda c: RegressionConfig(hidden_sizes=[NAN]), ConfigError, r"hidden_sizes must be a list/tuple of positive int"),
    Case("reward-hid-sizes-zero", lambda c: AIRLConfig(reward_hid_sizes=(0,)), ConfigError, r"reward_hid_sizes must be .* each between 1 and 16,384"),
    Case("potential-hid-sizes-negative", lambda c: AIRLConfig(potential_hid_sizes=(-3,)), ConfigError, r"potential_hid_sizes must be .* each between 1 and"),
    Case("hidden-sizes-too-wide", lambda c: RegressionConfig(hidden_sizes=(10**6,)), ConfigError, r"each between 1 and 16,384"),
    Case("hidden-sizes-too-deep", lambda c: RegressionConfig(hidden_sizes=(4,) * 65), ConfigError, r"at most 64 hidden layers"),
    # memory caps (issue: PPOConfig(n_steps=10**8) -> MemoryError in SB3)
    Case("ppo-n-steps-huge", lambda c: PPOConfig(n_steps=10**8), ConfigError, r"n_steps must be a positive int <= 2,097,152.*exhaust memory"),
    Case("airl-round-too-large", lambda c: AIRLConfig(n_envs=600, ppo=PPOConfig(n_steps=8192)), ConfigError, r"one AIRL round .* exceeds the cap.*lower ppo.n_steps or n_envs"),
    Case("airl-n-envs-huge", lambda c: AIRLConfig(n_envs=10**6), ConfigError, r"n_envs must be a positive int <= 1,024"),
    Case("airl-replay-buffer-huge", lambda c: AIRLConfig(gen_replay_buffer_capacity=10**9), ConfigError, r"gen_replay_buffer_capacity must be a positive int <= "),
    Case("regression-minibatch-huge", lambda c: RegressionConfig(batch_size=10**5), ConfigError, r"minibatch .* exceeds the cap.*lower batch_size or snippet_max_length"),
    Case("regression-n-snippets-huge", lambda c: RegressionConfig(n_snippets=10**9), ConfigError, r"n_snippets must be a positive int <= 10,000,000"),
    Case("regression-ensemble-zero", lambda c: RegressionConfig(ensemble_size=0), ConfigError, r"ensemble_size must be a positive int <= 64"),
    Case("regression-ensemble-huge", lambda c: RegressionConfig(ensemble_size=10**6), ConfigError, r"ensemble_size must be a positive int <= 64"),
    Case("rollouts-per-level-huge", lambda c: RolloutConfig(rollouts_per_level=10**9), ConfigError, r"rollouts_per_level must be a positive int <= 10,000"),
    Case("max-episode-steps-float", lambda c: RolloutConfig(max_episode_steps=100.0), ConfigError, r"max_episode_steps must be a positive int.*\(a float\)"),
    # ints, bools and choices
    Case("ppo-n-epochs-float", lambda c: PPOConfig(n_epochs=2.5), ConfigError, r"n_epochs must be a positive int"),
    Case("regression-iterations-bool", lambda c: RegressionConfig(iterations=True), ConfigError, r"iterations must be a positive int"),
    Case("regression-use-actions-string", lambda c: RegressionConfig(use_actions="no"), ConfigError, r"use_actions must be True or False, got 'no'"),
    Case("regression-normalize-inputs-int", lambda c: RegressionConfig(normalize_inputs=2), ConfigError, r"normalize_inputs must be True or False"),
    Case("airl-normalize-reward-string", lambda c: AIRLConfig(normalize_reward="false"), ConfigError, r"normalize_reward must be True or False"),
    Case("curve-normalize-string", lambda c: CurveConfig(normalize="yes"), ConfigError, r"normalize must be True or False"),
    Case("regression-loss-unknown", lambda c: RegressionConfig(loss="mse"), ConfigError, r"loss must be one of 'regression', 'ranking'"),
    Case("airl-device-bad-string", lambda c: AIRLConfig(device="gpu"), ConfigError, r"device must be a torch device string such as 'cpu'"),
    Case("airl-device-int", lambda c: AIRLConfig(device=0), ConfigError, r"device must be a torch device string"),
    Case("airl-ppo-dict", lambda c: AIRLConfig(ppo={"n_steps": 8}), ConfigError, r"ppo must be a PPOConfig"),
    Case("airl-less-than-a-round", lambda c: AIRLConfig(total_timesteps=10), ConfigError, r"less than one AIRL round"),
    Case("airl-replay-below-batch", lambda c: AIRLConfig(gen_replay_buffer_capacity=16), ConfigError, r"use None or a value >= demo_batch_size"),
    Case("regression-snippets-inverted", lambda c: RegressionConfig(snippet_min_length=50, snippet_max_length=10), ConfigError, r"snippet_max_length \(10\) must exceed snippet_min_length \(50\)"),
    Case("regression-horizon-zero", lambda c: RegressionConfig(horizon=0), ConfigError, r"horizon must be a positive int"),
    Case("regression-torch-threads-zero", lambda c: RegressionConfig(torch_threads=0), ConfigError, r"torch_threads must be a positive int"),
    Case("curve-max-evaluations-float", lambda c: CurveConfig(max_evaluations=1e4), ConfigError, r"max_evaluations must be a positive int"),
]

LEARNER_CASES = [
    Case("seed-negative", lambda c: S3RRRewardLearner(seed=-1), ConfigError, r"seed must be an int between 0 and 2\*\*63 - 1, got -1"),
    Case("seed-2**63", lambda c: S3RRRewardLearner(seed=2**63), ConfigError, r"seed must be an int between 0 and 2\*\*63 - 1"),
    Case("seed-2**70", lambda c: S3RRRewardLearner(seed=2**70), ConfigError, r"seed must be an int between 0 and 2\*\*63 - 1"),
    Case("seed-bool", lambda c: S3RRRewardLearner(seed=True), ConfigError, r"seed must be an int .*\(a bool\)"),
    Case("seed-float", lambda c: S3RRRewardLearner(seed=1.0), ConfigError, r"seed must be an int .*\(a float\)"),
    Case("seed-string", lambda c: S3RRRewardLearner(seed="0"), ConfigError, r"seed must be an int .*\(a str\)"),
    Case("learner-airl-dict", lambda c: S3RRRewardLearner(airl={"n_envs": 2}), ConfigError, r"airl must be an AIRLConfig or None"),
    Case("learner-regression-wrong-config", lambda c: S3RRRewardLearner(regression=PPOConfig()), ConfigError, r"regression must be an RegressionConfig or None"),
    Case("learner-shortcut-negative", lambda c: S3RRRewardLearner(regression_iterations=-5), ConfigError, r"iterations must be a positive int"),
    Case("learner-device-unavailable", lambda c: S3RRRewardLearner(airl=AIRLConfig(device="cuda:7")), ConfigError, r"(CUDA is not available|this machine has \d+ CUDA device).*'cpu'"),
    Case("learner-device-weird", lambda c: check_device_available("meta"), ConfigError, r"runs on 'cpu', 'cuda' or 'mps'"),
    Case("learner-n-jobs-zero", lambda c: S3RRRewardLearner(n_jobs=0), ConfigError, r"n_jobs"),
    Case("learner-executor-unknown", lambda c: S3RRRewardLearner(executor="threads"), ConfigError, r"executor must be one of 'serial'"),
    Case("learner-progress-string", lambda c: S3RRRewardLearner(progress="no"), ConfigError, r"progress must be True or False"),
    Case("learner-tensorboard-under-file", lambda c: S3RRRewardLearner(tensorboard_log=os.path.join(c.a_file(), "tb")), ConfigError, r"tensorboard_log=.* lies under .*which is a file"),
]

FIT_CASES = [
    # env and env_kwargs (issue: raw tracebacks)
    Case("fit-env-kwargs-list", lambda c: c.fit(env_kwargs=[("g", 9.8)]), ConfigError, r"env_kwargs must be a mapping of gymnasium.make keyword arguments"),
    Case("fit-env-kwargs-string", lambda c: c.fit(env_kwargs="g=9.8"), ConfigError, r"env_kwargs must be a mapping"),
    Case("fit-env-kwargs-unknown", lambda c: c.fit(env_kwargs={"bogus": 1}), ConfigError, r"not accepted by Pendulum-v1.*valid keywords: .*\bg\b.*max_episode_steps"),
    Case("fit-env-kwargs-unknown-mujoco", lambda c: c.fit(env_kwargs={"bogus": 1}, env_id="HalfCheetah-v4"), ConfigError, r"not accepted by HalfCheetah-v4.*ctrl_cost_weight"),
    Case("fit-env-kwargs-int-key", lambda c: c.fit(env_kwargs={1: 2}), ConfigError, r"env_kwargs keys must be strings"),
    Case("fit-env-unknown", lambda c: c.fit(env_id="NoSuchEnv-v0"), UnknownEnvironmentError, r"cannot make env 'NoSuchEnv-v0'"),
    Case("fit-env-not-a-string", lambda c: c.fit(env_id=5), UnknownEnvironmentError, r"env_id must be a string"),
    # checkpoint_dir (issue: "" silently disables checkpointing; under a file / not a path)
    Case("fit-checkpoint-dir-empty", lambda c: c.fit(checkpoint_dir=""), ConfigError, r"checkpoint_dir is an empty path; pass None for none, or a folder"),
    Case("fit-checkpoint-dir-blank", lambda c: c.fit(checkpoint_dir="  "), ConfigError, r"checkpoint_dir is an empty path"),
    Case("fit-checkpoint-dir-int", lambda c: c.fit(checkpoint_dir=5), ConfigError, r"checkpoint_dir must be a folder path \(str or os.PathLike\) or None"),
    Case("fit-checkpoint-dir-under-file", lambda c: c.fit(checkpoint_dir=os.path.join(c.a_file(), "ckpt")), ConfigError, r"lies under .*a_file.txt', which is a file.*choose another path"),
    Case("fit-checkpoint-dir-is-file", lambda c: c.fit(checkpoint_dir=c.a_file()), ConfigError, r"is an existing file, not a folder"),
    # demos (issue: strings / ragged -> raw tracebacks)
    Case("demos-obs-string", lambda c: c.fit([{"obs": "abc", "acts": [[0.0]]}]), InvalidDemonstrationsError, r"demo 0: obs is a str, expected a \(T\+1, \*obs_shape\) array of numbers"),
    Case("demos-obs-strings-array", lambda c: c.fit([{"obs": [["a", "b", "c"]] * 3, "acts": [[0.0]] * 2}]), InvalidDemonstrationsError, r"demo 0: obs has dtype <U1 \(strings\), expected"),
    Case("demos-obs-ragged", lambda c: c.fit([{"obs": [[1, 2, 3], [4, 5]], "acts": [[0.0]]}]), InvalidDemonstrationsError, r"demo 0: obs is ragged \(rows of different lengths\)"),
    Case("demos-acts-object-array", lambda c: c.fit([{"obs": np.zeros((3, 3)), "acts": np.array([np.zeros(1), np.zeros(2)], dtype=object)}]), InvalidDemonstrationsError, r"demo 0: acts is an object array"),
    Case("demos-rews-strings", lambda c: c.fit([{"obs": np.zeros((3, 3)), "acts": np.zeros((2, 1)), "rews": ["x", "y"]}]), InvalidDemonstrationsError, r"demo 0: rews has dtype"),
    Case("demos-obs-dict", lambda c: c.fit([{"obs": {"pos": np.zeros((3, 3))}, "acts": np.zeros((2, 1))}]), InvalidDemonstrationsError, r"dict of arrays.*FlattenObservation"),
    Case("demos-terminal-string", lambda c: c.fit([{"obs": np.zeros((3, 3)), "acts": np.zeros((2, 1)), "terminal": "False"}]), InvalidDemonstrationsError, r"terminal must be True or False, got 'False'"),
    Case("demos-trajectory-strings", lambda c: c.fit([Trajectory(obs=np.array([["a"] * 3] * 3), acts=np.zeros((2, 1)), infos=None, terminal=True)]), InvalidDemonstrationsError, r"demo 0: obs has dtype <U1 \(strings\)"),
    Case("demos-one-array", lambda c: c.fit(np.zeros((5, 3))), InvalidDemonstrationsError, r"demos is a list of trajectories, not one array"),
    Case("demos-empty", lambda c: c.fit([]), InvalidDemonstrationsError, r"demos is empty; pass at least one trajectory"),
    Case("demos-none", lambda c: c.fit(None), InvalidDemonstrationsError, r"demos is None; pass a non-empty sequence"),
    Case("demos-no-transitions", lambda c: c.fit([{"obs": np.zeros((1, 3)), "acts": np.zeros((0, 1))}]), InvalidDemonstrationsError, r"demo 0 has no transitions"),
    Case("demos-missing-acts", lambda c: c.fit([{"obs": np.zeros((3, 3))}]), InvalidDemonstrationsError, r"without key\(s\) \['acts'\]; expected 'obs'"),
    Case("demos-lengths", lambda c: c.fit([{"obs": np.zeros((3, 3)), "acts": np.zeros((3, 1))}]), InvalidDemonstrationsError, r"needs len\(obs\) == len\(acts\) \+ 1"),
    Case("demos-nan", lambda c: c.fit([{"obs": np.full((3, 3), np.nan), "acts": np.zeros((2, 1))}]), InvalidDemonstrationsError, r"demo 0: obs holds 9 NaN/inf value"),
    Case("demos-missing-file", lambda c: c.fit(str(c.tmp / "nope.npz")), InvalidDemonstrationsError, r"nope.npz' does not exist"),
    Case("demos-wrong-width", lambda c: c.fit([{"obs": np.zeros((3, 4)), "acts": np.zeros((2, 1))}]), SpaceMismatchError, r"observations have shape \(4,\) but the env's observation space has shape \(3,\)"),
    Case("demos-far-outside-bounds-error", lambda c: c.fit([{**d, "obs": np.asarray(d["obs"]) * 100} for d in _raw("Pendulum-v1")], demo_bounds="error"), InvalidDemonstrationsError, r"of the demo observations .* lie outside Pendulum-v1's observation bounds"),
    Case("demos-bounds-option-unknown", lambda c: c.fit(demo_bounds="strict"), ConfigError, r"must be one of 'warn', 'error', 'ignore'"),
    Case("demos-random-bytes-npz", lambda c: c.fit(_random_bytes_file(c, "demos.npz")), InvalidDemonstrationsError, r"is not a valid \.npz file .*save_npz"),
    Case("demos-empty-npz", lambda c: load_demos(_random_bytes_file(c, "empty.npz", size=0)), InvalidDemonstrationsError, r"is not a valid \.npz file"),
    # degraders (issue: get("noise", bogus=1), levels=["a","b"], levels=None -> raw tracebacks)
    Case("degrader-unknown-setting", lambda c: get_degrader("noise", bogus=1), ConfigError, r"degrader 'noise' has no setting\(s\) 'bogus'; valid: levels, noisy_airl, noisy_epsilons"),
    Case("degrader-levels-strings", lambda c: get_degrader("noise", levels=["a", "b"]), ConfigError, r"noise levels must be a list of at least 2 distinct numbers in \[0, 1\]"),
    Case("degrader-levels-none", lambda c: get_degrader("noise", levels=None), ConfigError, r"noise levels must be a list of at least 2 distinct numbers"),
    Case("degrader-levels-string", lambda c: get_degrader("noise", levels="01"), ConfigError, r"noise levels must be a list"),
    Case("degrader-levels-nan", lambda c: get_degrader("noise", levels=[0.0, NAN]), ConfigError, r"noise levels must lie in \[0, 1\]"),
    Case("degrader-levels-bools", lambda c: get_degrader("noise", levels=[False, True]), ConfigError, r"noise levels must be a list"),
    Case("degrader-sparsity-lambda-inf", lambda c: get_degrader("weight_sparsity", lambdas=[INF, 0.0]), ConfigError, r"lambdas must be finite numbers >= 0"),
    Case("degrader-unknown-name", lambda c: c.fit(degrader="gaussian"), UnknownDegraderError, r"unknown degrader 'gaussian'; available: .*noise"),
    Case("degrader-wrong-type", lambda c: c.fit(degrader=5), UnknownDegraderError, r"degrader must be a registered name, a Degrader instance or a list"),
    Case("degrader-empty-list", lambda c: c.fit(degrader=[]), ConfigError, r"CompositeDegrader needs at least one degrader"),
    Case("degrader-demo-reduction-too-few", lambda c: c.fit(degrader=get_degrader("demo_reduction", counts=(1, 3, 6, 10))), ConfigError, r"needs \d+ demos but 2 were given; pass more demos or a schedule"),
    Case("degrader-demo-reduction-too-few-transitions", lambda c: c.fit(degrader=get_degrader("demo_reduction", transitions=(1000, 10))), ConfigError, r"needs 1000 demo transitions but the 2 demos hold 61; pass more demos or a schedule"),
]

WRAPPER_CASES = [
    # issue: a HalfCheetah-v4 reward wraps Walker2d-v4 (same shapes) without a word
    Case("wrapper-other-env", lambda c: LearnedRewardWrapper(gym.make("Walker2d-v4"), _cheetah_reward()), EnvironmentMismatchError, r"learned on 'HalfCheetah-v4' but the env is 'Walker2d-v4'.*allow_env_mismatch=True"),
    Case("vec-wrapper-other-env", lambda c: LearnedRewardVecWrapper(DummyVecEnv([lambda: gym.make("Walker2d-v4")]), _cheetah_reward()), EnvironmentMismatchError, r"learned on 'HalfCheetah-v4' but the env is 'Walker2d-v4'.*allow_env_mismatch=True"),
    Case("wrapper-other-bounds", lambda c: LearnedRewardWrapper(gym.make("Pendulum-v1"), _pendulum_reward()), EnvironmentMismatchError, r"observation bounds \[-1, 1\] .*differ from the env's.*allow_env_mismatch=True"),
    Case("wrapper-other-shape", lambda c: LearnedRewardWrapper(gym.make("Hopper-v4"), _cheetah_reward(), allow_env_mismatch=True), SpaceMismatchError, r"observations of shape \(17,\) but the env's observation space has shape \(11,\)"),
    Case("wrapper-normalize-string", lambda c: LearnedRewardWrapper(gym.make("HalfCheetah-v4"), _cheetah_reward(), normalize="yes"), ConfigError, r"normalize must be True or False"),
    Case("vec-wrapper-update-stats-int", lambda c: LearnedRewardVecWrapper(DummyVecEnv([lambda: gym.make("HalfCheetah-v4")]), _cheetah_reward(), update_stats=2), ConfigError, r"update_stats must be True or False"),
    Case("wrapper-not-a-reward", lambda c: LearnedRewardWrapper(gym.make("Pendulum-v1"), "runs/x"), UnsupportedRewardError, r"LearnedReward.load\(path\)"),
    Case("reward-load-missing", lambda c: LearnedReward.load(c.tmp / "nothing"), ArtifactError, r"no saved reward at .*reward.json is missing"),
    Case("wrapper-opt-out-not-bool", lambda c: LearnedRewardWrapper(gym.make("HalfCheetah-v4"), _cheetah_reward(), allow_env_mismatch="yes"), ConfigError, r"allow_env_mismatch must be True or False"),
]


# -- the reward itself (LearnedReward's own arguments) ------------------------------------

_BOX3, _BOX1 = gym.spaces.Box(-1.0, 1.0, (3,)), gym.spaces.Box(-1.0, 1.0, (1,))
REWARD_CASES = [
    Case("reward-ensemble-zero", lambda c: LearnedReward(_BOX3, _BOX1, ensemble_size=0), ConfigError, r"ensemble_size must be an int between 1 and 64"),
    Case("reward-width-negative", lambda c: LearnedReward(_BOX3, _BOX1, hidden_sizes=(-4,)), ConfigError, r"hidden_sizes must be .* each between 1 and"),
    Case("reward-width-string", lambda c: LearnedReward(_BOX3, _BOX1, hidden_sizes="16"), ConfigError, r"hidden_sizes must be a list/tuple of positive int"),
    Case("reward-use-actions-string", lambda c: LearnedReward(_BOX3, _BOX1, use_actions="yes"), ConfigError, r"use_actions must be True or False"),
    Case("reward-input-std-zero", lambda c: LearnedReward(_BOX3, _BOX1, input_std=np.zeros(3)), ConfigError, r"input_std must be > 0"),
    Case("reward-input-mean-nan", lambda c: LearnedReward(_BOX3, _BOX1, input_mean=[0.0, np.nan, 0.0]), ConfigError, r"input_mean must be finite"),
    Case("reward-input-mean-wrong-size", lambda c: LearnedReward(_BOX3, _BOX1, input_mean=np.zeros(4)), ConfigError, r"input_mean must hold 3 values"),
    Case("reward-predict-wrong-width", lambda c: LearnedReward(_BOX3, _BOX1, hidden_sizes=(4,)).predict(None, None, np.zeros((5, 6))), SpaceMismatchError, r"next_obs has shape \(5, 6\), but the reward expects observations of shape \(3,\)"),
    Case("reward-predict-none", lambda c: LearnedReward(_BOX3, _BOX1, hidden_sizes=(4,)).predict(None, None, None), SpaceMismatchError, r"next_obs is None; this reward needs observations"),
]

ALL_CASES = CONFIG_CASES + LEARNER_CASES + FIT_CASES + WRAPPER_CASES + REWARD_CASES


@pytest.fixture(scope="module")
def demos() -> List[Any]:
    return make_demos([30, 31])


@pytest.mark.parametrize("case", ALL_CASES, ids=[c.id for c in ALL_CASES])
def test_bad_input_raises_a_package_error_naming_the_fix(case: Case, demos, tmp_path):
    if case.id == "learner-device-unavailable" and th.cuda.device_count() > 7:
        pytest.skip("this machine has a cuda:7")
    ctx = Ctx(tmp_path, demos, str(tmp_path / "levels-started.txt"))
    with pytest.raises(case.error, match=case.match) as info:
        case.run(ctx)
    exc = info.value
    assert type(exc) is case.error, f"{type(exc).__name__} raised, {case.error.__name__} expected"
    assert isinstance(exc, S3RRError) and isinstance(exc, (ValueError, TypeError))
    assert "\n" not in str(exc), "a package error is one line"
    assert not os.path.exists(ctx.counter), "the check fired after phase 1 had started"


def test_case_ids_are_unique():
    ids = [c.id for c in ALL_CASES]
    cli_ids = [c[0] for c in CLI_CASES] + [c.id for c in CLI_RUN_CASES]
    assert len(cli_ids) == len(set(cli_ids))
    assert len(ids) == len(set(ids))


# -- the opt-outs and the accepted neighbours of the refused cases ------------------------


def test_allow_env_mismatch_lets_a_deliberate_transfer_through():
    reward = _cheetah_reward()
    env = LearnedRewardWrapper(gym.make("Walker2d-v4"), reward, allow_env_mismatch=True)
    obs, _ = env.reset(seed=0)
    _, r, *_ = env.step(env.action_space.sample())
    assert np.isfinite(r)
    assert env.spec.additional_wrappers[-1].kwargs["allow_env_mismatch"] is True  # the spec re-creates it alike
    venv = LearnedRewardVecWrapper(DummyVecEnv([lambda: gym.make("Walker2d-v4")]), reward, allow_env_mismatch=True)
    venv.reset()
    assert venv.step(np.zeros((1, 6), np.float32))[1].shape == (1,)


def test_reward_without_env_id_skips_the_id_check_but_not_the_bounds():
    env = gym.make("Pendulum-v1")
    reward = LearnedReward(env.observation_space, env.action_space, hidden_sizes=(4,), ensemble_size=1)
    LearnedRewardWrapper(env, reward)  # no recorded id: nothing to compare
    with pytest.raises(EnvironmentMismatchError, match="bounds"):
        LearnedRewardWrapper(gym.make("Pendulum-v1"), LearnedReward(
            gym.spaces.Box(-1.0, 1.0, (3,)), env.action_space, hidden_sizes=(4,), ensemble_size=1))


def test_demos_outside_the_bounds_warn_with_the_fraction_by_default():
    env = gym.make("Pendulum-v1")
    demos = as_trajectories(_raw("Pendulum-v1"))
    with warnings.catch_warnings():
        warnings.simplefilter("error", DemoBoundsWarning)  # inside the bounds: no warning
        validate_demos(demos, env.observation_space, env.action_space)
    far = as_trajectories([{**d, "acts": np.asarray(d["acts"]) * 10} for d in _raw("Pendulum-v1")])
    with pytest.warns(DemoBoundsWarning, match=r"\d+\.\d% of the demo actions .* lie outside Pendulum-v1's action bounds \[-2, 2\], by up to"):
        validate_demos(far, env.observation_space, env.action_space, env_id="Pendulum-v1")
    with pytest.warns(DemoBoundsWarning) as caught:
        validate_demos(far, env.observation_space, env.action_space)
    assert "observations" not in str(caught[0].message)  # only the actions are outside
    with warnings.catch_warnings():
        warnings.simplefilter("error", DemoBoundsWarning)  # "ignore": no warning
        validate_demos(far, env.observation_space, env.action_space, bounds="ignore")


def test_accepted_neighbours_of_refused_values():
    # integral floats (from a JSON / TOML file) and () are fine; so are numpy ints
    assert RegressionConfig(hidden_sizes=[64.0, 32]).hidden_sizes == (64, 32)
    assert RegressionConfig(hidden_sizes=()).hidden_sizes == ()
    assert PPOConfig(net_arch=np.array([8, 8])).net_arch == (8, 8)
    assert PPOConfig(gamma=1.0, learning_rate=np.float32(1e-3)).gamma == 1.0
    assert AIRLConfig(device="auto").device == "auto"
    assert S3RRRewardLearner(seed=np.int64(5), progress=False).seed == 5
    assert S3RRRewardLearner(seed=2**63 - 1, progress=False).seed == 2**63 - 1
    assert get_degrader("noise", levels=[0, 1]).levels([])[1].eta == 1.0



# -- the CLI, in process: one line on stderr, exit status 1, no traceback ------------------

CLI_CASES = [
    ("fit-seed-negative", ["--seed", "-1"], None, r"seed must be an int between 0 and 2\*\*63 - 1, got -1"),
    ("fit-env-kwargs-unknown", ["--env-kwargs", "bogus:1"], None, r"not accepted by Pendulum-v1 .*valid keywords: .*\bg\b"),
    ("fit-config-bad-degrader-levels", [], {"degrader": {"name": "noise", "levels": ["a", "b"]}}, r"noise levels must be a list of at least 2 distinct numbers in \[0, 1\]"),
    ("fit-config-unknown-degrader-setting", [], {"degrader": {"name": "noise", "bogus": 1}}, r"degrader 'noise' has no setting\(s\) 'bogus'; valid: levels"),
    ("fit-config-inf-learning-rate", [], {"regression": {"learning_rate": "inf"}}, r"learning_rate must be a finite number > 0"),
]


@pytest.mark.parametrize("case", CLI_CASES, ids=[c[0] for c in CLI_CASES])
def test_cli_bad_input_is_one_line_and_exit_1(case, demos, tmp_path, capsys):
    import json

    from s3rr_gym.cli import main
    from s3rr_gym.demos.formats import save_npz

    _, flags, config, match = case
    save_npz(tmp_path / "demos.npz", demos)
    argv = ["fit", str(tmp_path / "demos.npz"), "Pendulum-v1", "-o", str(tmp_path / "run"), "-q", *flags]
    if config is not None:
        (tmp_path / "config.json").write_text(json.dumps(config).replace('"inf"', "Infinity"))
        argv += ["--config", str(tmp_path / "config.json")]
    assert main(argv) == 1
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("s3rr-gym: error: "), err
    assert "Traceback" not in err
    assert re.search(match, err), err
    assert not (tmp_path / "run" / "reward").exists()


# -- the CLI on a run folder: train / evaluate / writers, checked before any training ------

TWIN_ENV = "S3RRFuzzPendulumTwin-v0"  # Pendulum-v1's spaces and bounds under another id


class RunCtx(NamedTuple):
    run: Path  # a real (tiny) run folder on Pendulum-v1
    root: Path  # holds the shared input files below
    tmp: Path  # this case's own folder

    @property
    def agent(self) -> str:
        return str(self.tmp / "agent.zip")

    @property
    def tb(self) -> Path:  # SB3 creates it when learn() starts: its absence proves no training ran
        return self.tmp / "tb"

    def train(self, *flags: str) -> List[str]:
        return ["train", str(self.run), "--timesteps", "64", "-o", self.agent, "-q",
                "--tensorboard-log", str(self.tb), *flags]

    def evaluate(self, trajectories: str, *flags: str) -> List[str]:
        return ["evaluate", str(self.run), "--trajectories", str(self.root / trajectories),
                "-o", str(self.tmp / "eval"), "--no-plots", "-q", *flags]


class CliCase(NamedTuple):
    id: str
    argv: Callable[[RunCtx], List[str]]
    error: Type[Exception]
    match: str


def _existing(path: Path) -> str:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(b"mine")
    return str(path)


CLI_RUN_CASES = [
    # train: the reward's env against the env it is about to wrap
    CliCase("train-other-env", lambda c: c.train("--env", TWIN_ENV), EnvironmentMismatchError,
            rf"learned on 'Pendulum-v1' but the env is '{TWIN_ENV}'; wrap a Pendulum-v1 env, or pass --allow-env-mismatch"),
    CliCase("train-other-shape-despite-opt-out", lambda c: c.train("--env", "HalfCheetah-v4", "--allow-env-mismatch"),
            SpaceMismatchError, r"the reward expects observations of shape \(3,\) but the env's observation space has shape \(17,\)"),
    CliCase("train-unknown-env", lambda c: c.train("--env", "NoSuchEnv-v0"), UnknownEnvironmentError, r"cannot make env 'NoSuchEnv-v0'"),
    # train: budgets and counts (issue: --n-envs 0 silently used the default, --eval-episodes 0 printed nan)
    CliCase("train-n-envs-zero", lambda c: c.train("--n-envs", "0"), ConfigError, r"--n-envs must be a positive number of PPO envs, got 0 \(leave it out for rl-zoo's default\)"),
    CliCase("train-n-envs-negative", lambda c: c.train("--n-envs", "-2"), ConfigError, r"--n-envs must be a positive number of PPO envs, got -2"),
    CliCase("train-n-envs-with-sac", lambda c: c.train("--algo", "sac", "--n-envs", "4"), ConfigError, r"--n-envs applies to --algo ppo only \(SAC trains on one env\), got 4"),
    CliCase("train-hyperparams-n-envs-zero", lambda c: c.train("--hyperparams", "n_envs:0"), ConfigError, r"n_envs must be a positive int, got 0"),
    CliCase("train-eval-episodes-zero", lambda c: c.train("--eval-episodes", "0"), ConfigError, r"--eval-episodes must be positive, got 0"),
    CliCase("train-eval-episodes-negative", lambda c: c.train("--eval-episodes", "-1"), ConfigError, r"--eval-episodes must be positive, got -1"),
    CliCase("train-seed-negative", lambda c: c.train("--seed", "-1"), ConfigError, r"--seed must be an int between 0 and 2\*\*31 - 1, got -1"),
    CliCase("train-seed-huge", lambda c: c.train("--seed", str(2**40)), ConfigError, r"--seed must be an int between 0 and 2\*\*31 - 1"),
    CliCase("train-hyperparams-n-steps-zero", lambda c: c.train("--hyperparams", "n_steps:0"), ConfigError, r"bad PPO hyperparameters .*n_steps \* n_envs. must be greater than 1"),
    CliCase("train-output-under-a-file", lambda c: c.train("-o", os.path.join(_existing(c.tmp / "f"), "agent.zip")), ConfigError, r"agent.zip lies under .*f, which is a file; choose another path"),
    CliCase("demos-output-under-a-file", lambda c: ["demos", "Pendulum-v1", "--target-return=-1e9", "-o", os.path.join(_existing(c.tmp / "f"), "d.npz"), "-q"], ConfigError, r"d.npz lies under .*f, which is a file"),
    CliCase("demos-seed-negative", lambda c: ["demos", "Pendulum-v1", "--target-return=-1e9", "-o", str(c.tmp / "d.npz"), "--seed", "-3", "-q"], ConfigError, r"--seed must be an int between 0 and 2\*\*31 - 1, got -3"),
    CliCase("train-timesteps-zero", lambda c: c.train("--timesteps", "0"), ConfigError, r"--timesteps must be positive, got 0"),
    # writers refuse existing outputs before any work
    CliCase("train-output-exists", lambda c: [*c.train(), "-o", _existing(c.tmp / "mine.zip")], OutputExistsError, r"mine.zip already exists; pass --overwrite to replace it"),
    CliCase("fit-output-exists", lambda c: ["fit", str(c.root / "demos.npz"), "Pendulum-v1", "-o", str(c.run), "-q"], OutputExistsError, r"already holds a run; pass --overwrite to replace it"),
    CliCase("fit-output-is-a-file", lambda c: ["fit", str(c.root / "demos.npz"), "Pendulum-v1", "-o", _existing(c.tmp / "f"), "--overwrite", "-q"], OutputExistsError, r"exists and is a file; refusing to replace it \(overwrite replaces only run folders\)"),
    CliCase("demos-output-exists", lambda c: ["demos", "Pendulum-v1", "--target-return=-1e9", "-o", _existing(c.tmp / "d.npz"), "-q"], OutputExistsError, r"d.npz already exists; pass --overwrite"),
    # evaluate (issue: another env's trajectories gave a Pearson of 0.62 and exit 0)
    CliCase("evaluate-other-env-trajectories", lambda c: c.evaluate("twin.npz"), EnvironmentMismatchError,
            rf"were recorded on '{TWIN_ENV}' but the reward was learned on 'Pendulum-v1'; evaluate on Pendulum-v1 trajectories, or pass --allow-env-mismatch"),
    CliCase("evaluate-other-width-trajectories", lambda c: c.evaluate("cheetah.npz"), SpaceMismatchError, r"has shape \(\d+, 17\), but the reward expects observations of shape \(3,\)"),
    CliCase("evaluate-other-width-despite-opt-out", lambda c: c.evaluate("cheetah.npz", "--allow-env-mismatch"), SpaceMismatchError, r"but the reward expects observations of shape \(3,\)"),
    CliCase("evaluate-missing-trajectories", lambda c: c.evaluate("nope.npz"), InvalidDemonstrationsError, r"nope.npz' does not exist"),
]


@pytest.fixture(scope="module")
def cli_run(tiny_fit, tmp_path_factory) -> Any:
    """A tiny real run folder (the session's shared fit, saved without plots) and the
    trajectory files the cases read."""
    from conftest import random_demos

    from s3rr_gym.demos.formats import save_npz

    if TWIN_ENV not in gym.registry:
        gym.register(id=TWIN_ENV, entry_point="gymnasium.envs.classic_control.pendulum:PendulumEnv",
                     max_episode_steps=200)
    root = tmp_path_factory.mktemp("fuzz-cli")
    run = tiny_fit.result.save(root / "run", report=False)
    save_npz(root / "demos.npz", tiny_fit.demos)
    save_npz(root / "twin.npz", random_demos(TWIN_ENV, 4, seed=7, max_steps=20), env_id=np.array(TWIN_ENV))
    save_npz(root / "cheetah.npz", random_demos("HalfCheetah-v4", 3, seed=7, max_steps=10))
    return run, root


@pytest.mark.parametrize("case", CLI_RUN_CASES, ids=[c.id for c in CLI_RUN_CASES])
def test_cli_run_folder_bad_input_is_one_line_before_any_work(case: CliCase, cli_run, tmp_path, capsys):
    from s3rr_gym.cli import main

    run, root = cli_run
    ctx = RunCtx(run, root, tmp_path)
    before = sorted(p.name for p in run.iterdir())
    assert main(case.argv(ctx)) == 1
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("s3rr-gym: error: "), err
    assert "Traceback" not in err
    assert re.search(case.match, err), err
    # --debug shows the exception itself: the exact package error class
    with pytest.raises(case.error) as info:
        main([*case.argv(RunCtx(run, root, tmp_path / "debug")), "--debug"])
    assert type(info.value) is case.error, f"{type(info.value).__name__} raised, {case.error.__name__} expected"
    assert isinstance(info.value, S3RRError) and isinstance(info.value, (ValueError, TypeError))
    # nothing ran: no SB3 learn() (it creates the TensorBoard folder), no agent, no evaluation
    for t in (tmp_path, tmp_path / "debug"):
        assert not (t / "tb").exists() and not (t / "agent.zip").exists() and not (t / "eval").exists()
    assert sorted(p.name for p in run.iterdir()) == before


def test_output_exists_error_is_an_artifact_and_a_file_exists_error(cli_run):
    from s3rr_gym import OutputExistsError as exported
    from s3rr_gym.run_folder import check_target

    run, _ = cli_run
    with pytest.raises(OutputExistsError, match=r"already holds a run; pass overwrite=True") as info:
        check_target(run, overwrite=False)
    assert exported is OutputExistsError
    assert isinstance(info.value, ArtifactError) and isinstance(info.value, FileExistsError)
    assert isinstance(info.value, ValueError)
    assert check_target(run, overwrite=True) == run


def test_cli_allow_env_mismatch_lets_a_deliberate_transfer_through(cli_run, tmp_path, capsys):
    import json

    from s3rr_gym.cli import main

    run, root = cli_run
    ctx = RunCtx(run, root, tmp_path)
    assert main(ctx.evaluate("twin.npz", "--allow-env-mismatch")) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["n"] == 4 and report["trajectories_env_id"] == TWIN_ENV and report["env_id"] == "Pendulum-v1"
    # a tiny PPO run on the twin env: the flag reaches the training and the evaluation wrappers
    code = main(["train", str(run), "--env", TWIN_ENV, "--allow-env-mismatch", "--timesteps", "64",
                 "--n-envs", "1", "--hyperparams", "n_steps:64", "batch_size:32", "--eval-episodes", "1",
                 "-o", ctx.agent, "-q"])
    assert code == 0, capsys.readouterr().err
    evaluation = json.loads((tmp_path / "agent.eval.json").read_text())
    assert evaluation["env_id"] == TWIN_ENV and evaluation["reward_env_id"] == "Pendulum-v1"
    assert evaluation["allow_env_mismatch"] is True and len(evaluation["episodes"]) == 1
