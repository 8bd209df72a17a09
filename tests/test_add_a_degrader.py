"""docs/degraders.md's promise: a new degrader is one copied file and one entry-point line.

The test follows the page: it copies the example plugin's file under the module name the
page uses, installs the page's entry-point line the way pip would (a ``.dist-info``
folder with ``entry_points.txt`` on ``sys.path``, which is what ``importlib.metadata``
reads), and fits with the new name through the package's own registry."""

from __future__ import annotations

import re
import shutil
import sys
from pathlib import Path

import numpy as np
import pytest
from demo_helpers import make_demos

import s3rr_gym.degraders.registry as registry
from s3rr_gym import AIRLConfig, PPOConfig, RegressionConfig, RolloutConfig, S3RRRewardLearner

REPO = Path(__file__).resolve().parent.parent
PAGE = (REPO / "docs" / "degraders.md").read_text()
EXAMPLE = REPO / "examples" / "plugin_degrader" / "s3rr_plugin_example.py"


def _the_pages_entry_point():
    (block,) = re.findall(r"```toml\n(.*?)```", PAGE, flags=re.DOTALL)
    lines = [ln.strip() for ln in block.strip().splitlines()]
    assert lines[0] == '[project.entry-points."s3rr_gym.degraders"]' and len(lines) == 2
    name, value = (part.strip().strip('"') for part in lines[1].split("=", 1))
    return name, value


@pytest.fixture
def installed_copy(tmp_path, monkeypatch):
    name, value = _the_pages_entry_point()
    module, cls = value.split(":")
    assert f"into your package as `{module}.py`" in PAGE  # the file name the page says
    shutil.copy(EXAMPLE, tmp_path / f"{module}.py")  # step 1: copy the file (as it is)
    info = tmp_path / "my_plugin-0.1.dist-info"  # step 2-3: the line, installed
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: my-plugin\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text(f"[s3rr_gym.degraders]\n{name} = {value}\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    registry._default.clear_cache()
    try:
        yield name, module, cls
    finally:
        monkeypatch.undo()
        sys.modules.pop(module, None)
        registry._default.clear_cache()


def test_a_copied_file_and_one_entry_point_line_make_a_degrader(installed_copy):
    name, module, cls = installed_copy
    assert name in registry.available() and name not in registry.BUILTINS
    deg = registry.get(name, levels=(0.0, 1.0))
    assert type(deg).__name__ == cls and type(deg).__module__ == module
    assert [s.eta for s in deg.levels([])] == [0.0, 1.0]
    learner = S3RRRewardLearner(
        seed=0, progress=False,
        airl=AIRLConfig(total_timesteps=128, n_envs=2, demo_batch_size=32, n_disc_updates_per_round=1,
                        ppo=PPOConfig(n_steps=64, batch_size=64, n_epochs=1, net_arch=(8,)),
                        reward_hid_sizes=(8,), potential_hid_sizes=(8,)),
        rollout=RolloutConfig(rollouts_per_level=1, max_episode_steps=20),
        regression=RegressionConfig(hidden_sizes=(8,), ensemble_size=1, iterations=5, n_snippets=40,
                                    snippet_min_length=5, snippet_max_length=20),
    )
    result = learner.fit(make_demos([20, 20]), "Pendulum-v1", degrader=name)  # by the new name
    assert result.dataset.levels == (0.0, 0.25, 0.5, 0.75, 1.0)
    # the copied file really ran: at eta = 1 it plays the action box's centre (0 for Pendulum)
    assert all(np.all(d.trajectory.acts == 0.0) for d in result.dataset.at(1.0))


def test_without_the_line_the_name_is_unknown():
    name, _ = _the_pages_entry_point()
    registry._default.clear_cache()
    assert name not in registry.available()
