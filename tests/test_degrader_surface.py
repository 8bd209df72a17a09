"""The degrader extension surface: built-ins found from code (a source checkout needs no
install), the rule when a plugin takes a built-in's name, and the action hook of
``Degrader.rollouts`` that lets a level change actions without its own rollout loop."""

from __future__ import annotations

import importlib.metadata
import warnings

import numpy as np
import pytest
from conftest import TINY_ENV, random_demos, tiny_learner

import s3rr_gym.degraders as degraders
from s3rr_gym.degraders import DegraderRegistry, NoiseDegrader
from s3rr_gym.degraders.base import DegradationContext
from s3rr_gym.degraders.registry import BUILTINS, GROUP


def ep(name: str, value: str) -> importlib.metadata.EntryPoint:
    return importlib.metadata.EntryPoint(name=name, value=value, group=GROUP)


def test_builtins_are_found_without_any_installed_entry_point(monkeypatch):
    # a source checkout that was never pip-installed has no entry points at all
    monkeypatch.setattr(importlib.metadata, "entry_points", lambda **kw: ())
    reg = DegraderRegistry()
    assert reg.available() == tuple(sorted(BUILTINS))
    assert reg.get_class("noise") is NoiseDegrader
    assert set(degraders.describe()) >= set(BUILTINS)


def test_a_plugin_with_a_builtin_name_is_skipped_and_the_warning_names_it():
    reg = DegraderRegistry([ep("noise", "s3rr_no_such_plugin_pkg:MyNoise"), ep("other", BUILTINS["demo_reduction"])],
                           builtins=BUILTINS)
    with pytest.warns(RuntimeWarning) as record:
        cls = reg.get_class("noise")
    assert cls is NoiseDegrader  # the built-in wins
    messages = [str(w.message) for w in record]
    assert len(messages) == 1, messages  # the plugin was not even imported (no "failed to load")
    assert "s3rr_no_such_plugin_pkg:MyNoise" in messages[0] and "built-in" in messages[0]
    assert "other" in reg.available()  # plugins with free names still load


def test_our_own_declaration_of_a_builtin_is_not_a_clash():
    reg = DegraderRegistry([ep("noise", BUILTINS["noise"])], builtins=BUILTINS)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert reg.get_class("noise") is NoiseDegrader


@pytest.fixture(scope="module")
def airl_run():
    learner = tiny_learner(0)
    ctx = DegradationContext(env_id=TINY_ENV, env_kwargs={}, airl=learner.airl, rollout=learner.rollout, seed=0)
    deg = NoiseDegrader(levels=(0.0, 1.0))
    return deg, ctx, deg.prepare(random_demos(TINY_ENV, 2, seed=3), ctx)


def test_rollouts_action_transform(airl_run):
    deg, ctx, run = airl_run
    plain = deg.rollouts(run, ctx, seed=5)
    same = deg.rollouts(run, ctx, seed=5, action_transform=lambda acts, rng: acts)
    for a, b in zip(plain, same):  # an identity transform changes nothing
        np.testing.assert_array_equal(a.acts, b.acts)
    seen = []

    def centre(acts, rng):
        seen.append((acts.shape, isinstance(rng, np.random.Generator)))
        return np.zeros_like(acts)

    zero = deg.rollouts(run, ctx, seed=5, action_transform=centre)
    assert len(zero) == ctx.rollout.rollouts_per_level
    assert all(np.all(t.acts == 0.0) for t in zero)  # the transformed actions are played
    assert all(shape[1:] == (1,) and is_rng for shape, is_rng in seen)
    assert any(np.any(t.acts != 0.0) for t in plain)
    # with epsilon, the transform sees the epsilon-greedy actions and the level's own rng
    noisy = deg.rollouts(run, ctx, seed=5, epsilon=1.0, action_transform=lambda acts, rng: acts + 0.0)
    again = deg.rollouts(run, ctx, seed=5, epsilon=1.0)
    for a, b in zip(noisy, again):
        np.testing.assert_array_equal(a.acts, b.acts)
