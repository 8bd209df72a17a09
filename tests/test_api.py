"""The public surface: a small top level, every error class in ``s3rr_gym.errors`` under
one base class, ``replace()`` on every config, one torch-threads setting."""

from __future__ import annotations

import dataclasses
import importlib
import inspect
import warnings
from pathlib import Path

import pytest
import torch as th
from conftest import TINY_ENV, tiny_learner

import s3rr_gym
from s3rr_gym import errors
from s3rr_gym.config import AIRLConfig, CurveConfig, PPOConfig, RegressionConfig, RolloutConfig
from s3rr_gym.degraders.noise import NoiseDegrader
from s3rr_gym.quickstart import QuickstartBudget
from s3rr_gym.reward import LearnedReward

ROOT = Path(s3rr_gym.__file__).resolve().parent
MODULES = sorted(
    ".".join(p.relative_to(ROOT.parent).with_suffix("").parts).removesuffix(".__init__")
    for p in ROOT.rglob("*.py") if p.name != "__main__.py"
)


def test_the_top_level_is_small():
    assert set(s3rr_gym.__all__) == {
        "S3RRRewardLearner", "S3RRResult", "LearnedReward", "LearnedRewardWrapper", "LearnedRewardVecWrapper",
        "AIRLConfig", "PPOConfig", "RolloutConfig", "CurveConfig", "RegressionConfig",
        "get_degrader", "available_degraders", "errors", "__version__",
    }
    assert not [n for n in s3rr_gym.__all__ if n.endswith("Error")]  # errors: s3rr_gym.errors
    namespace: dict = {}
    exec("from s3rr_gym import *", namespace)
    assert inspect.ismodule(namespace["errors"]) and namespace["errors"] is errors
    assert "noise" in namespace["available_degraders"]()
    assert type(namespace["get_degrader"]("noise")) is NoiseDegrader


def test_earlier_top_level_names_still_import():
    from s3rr_gym import (  # noqa: F401
        ConfigError,
        Correlation,
        DegradationDataset,
        DegradedTrajectory,
        S3RRError,
        UnknownDegraderError,
        as_trajectories,
        reward_correlation,
    )
    from s3rr_gym.wrappers import ResetNeeded  # its home before s3rr_gym.errors

    assert ConfigError is errors.ConfigError and ResetNeeded is errors.ResetNeeded


def _package_classes(base):
    for name in MODULES:
        for obj in vars(importlib.import_module(name)).values():
            if inspect.isclass(obj) and issubclass(obj, base) and obj.__module__.startswith("s3rr_gym"):
                yield obj


def test_every_error_class_lives_in_errors_under_one_base():
    found = set(_package_classes(BaseException))
    assert errors.ResetNeeded in found and len(found) >= 20
    for cls in found:
        assert cls.__module__ == "s3rr_gym.errors", f"{cls.__name__} is defined in {cls.__module__}"
        assert getattr(errors, cls.__name__) is cls and cls.__name__ in errors.__all__
        if issubclass(cls, Warning):
            assert issubclass(cls, errors.S3RRWarning)
        else:
            assert issubclass(cls, errors.S3RRError), cls
            # and a built-in one, so callers can catch either
            assert cls is errors.S3RRError or any(
                b.__module__ == "builtins" and b is not Exception for b in cls.__mro__[1:]), cls
    assert set(errors.__all__) == {c.__name__ for c in found}


CONFIGS = [
    (PPOConfig, "n_epochs", 3, -1),
    (AIRLConfig, "total_timesteps", 40_960, 0),
    (RolloutConfig, "rollouts_per_level", 2, 0),
    (CurveConfig, "method", "isotonic", "cubic"),
    (RegressionConfig, "iterations", 10, 0),
    (QuickstartBudget, "n_demos", 2, 0),
]


@pytest.mark.parametrize("cls, name, good, bad", CONFIGS, ids=[c[0].__name__ for c in CONFIGS])
def test_every_config_has_replace(cls, name, good, bad):
    base = cls()
    new = base.replace(**{name: good})
    assert type(new) is cls and getattr(new, name) == good and getattr(base, name) != good
    assert {f.name: getattr(new, f.name) for f in dataclasses.fields(cls) if f.name != name} == \
           {f.name: getattr(base, f.name) for f in dataclasses.fields(cls) if f.name != name}
    with pytest.raises(errors.ConfigError):  # validated again
        base.replace(**{name: bad})
    with pytest.raises(errors.ConfigError, match=rf"{cls.__name__} has no field\(s\) 'bogus'; valid: .*\b{name}\b"):
        base.replace(bogus=1)


def test_every_config_class_is_covered():
    import s3rr_gym.config as config

    classes = {c for c in vars(config).values()
               if inspect.isclass(c) and dataclasses.is_dataclass(c) and c.__module__ == config.__name__}
    assert classes == {c[0] for c in CONFIGS if c[0] is not QuickstartBudget}


def test_regression_torch_threads_is_deprecated():
    with pytest.warns(FutureWarning, match=r"S3RRRewardLearner\(torch_threads=\.\.\.\)"):
        cfg = RegressionConfig(torch_threads=2)
    assert cfg.torch_threads == 2
    with warnings.catch_warnings():
        warnings.simplefilter("error", FutureWarning)
        RegressionConfig()  # the default does not warn


def test_the_learner_torch_threads_reaches_both_phases(tiny_demos, monkeypatch):
    import s3rr_gym.learner as learner_module

    seen = []
    real = learner_module.regress

    def spy(*args, **kwargs):  # the real regression, recording its torch threads
        seen.append(kwargs.get("torch_threads"))
        out = real(*args, progress=lambda *a: seen.append(th.get_num_threads()),
                   **{k: v for k, v in kwargs.items() if k != "progress"})
        return out

    monkeypatch.setattr(learner_module, "regress", spy)
    before = th.get_num_threads()
    learner = tiny_learner(0, torch_threads=2)
    assert learner.executor.describe()["torch_threads"] == 2
    learner.fit(tiny_demos, TINY_ENV, degrader=NoiseDegrader(levels=(0.0, 1.0)))
    assert seen[0] == 2 and set(seen[1:]) == {2}
    assert th.get_num_threads() == before  # the caller's setting restored
    # the default: 1 thread a phase-1 level, the regression as torch is set
    auto = tiny_learner(0)
    assert auto.torch_threads == "auto" and auto.executor.describe()["torch_threads"] == 1
    with pytest.raises(errors.ConfigError, match=r"torch_threads must be 'auto', a positive int or None"):
        tiny_learner(0, torch_threads="many")


def test_regress_takes_the_threads_and_restores_them(tiny_fit):
    from s3rr_gym.phase3.regression import regress

    res = tiny_fit.result
    reward = LearnedReward(res.reward_net.observation_space, res.reward_net.action_space, hidden_sizes=(8,),
                           ensemble_size=1)
    seen = []
    before = th.get_num_threads()
    regress(reward, res.dataset, res.curve, RegressionConfig(iterations=50, n_snippets=100, snippet_max_length=60,
                                                             snippet_min_length=10, ensemble_size=1),
            seed=0, progress=lambda *a: seen.append(th.get_num_threads()), torch_threads=before + 1)
    assert seen and set(seen) == {before + 1} and th.get_num_threads() == before
