"""The README is the front door: short, its links resolve, its two fresh-machine commands
are the ones CI runs, and its API example runs (here on a budget of seconds)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
README = (REPO / "README.md").read_text()

#: The README's example, with its budgets swapped for seconds-long ones: each left side
#: must occur exactly once, so a change to the example shows here.
TINY = {
    '"HalfCheetah-v4"': '"Pendulum-v1"',
    "make_demos(env_id, target_return=1000, n_episodes=10, seed=0)":
        "make_demos(env_id, target_return=-1000, n_episodes=2, max_timesteps=256, eval_every=128, eval_episodes=1,"
        " hyperparams={'n_steps': 64, 'batch_size': 64}, progress=False, seed=0)",
    "S3RRRewardLearner(seed=0)":
        "S3RRRewardLearner(seed=0, progress=False, rollouts_per_level=1, airl=AIRLConfig(total_timesteps=256, n_envs=2,"
        " demo_batch_size=64, ppo=PPOConfig(n_steps=64, batch_size=64)),"
        " regression=RegressionConfig(iterations=20, ensemble_size=1, n_snippets=100))",
    'degrader="noise"': 'degrader=get_degrader("noise", levels=[0.0, 1.0])',
    'SAC("MlpPolicy", env).learn(1_000_000)': 'SAC("MlpPolicy", env, learning_starts=0, batch_size=8).learn(16)',
}


def _python_blocks(text: str):
    return re.findall(r"```python\n(.*?)```", text, flags=re.DOTALL)


def test_the_readme_is_short_and_its_links_resolve():
    assert len(README.splitlines()) <= 160
    links = re.findall(r"\]\(([^)#\s]+)\)", README)
    assert {"docs/degraders.md", "docs/usage.md", "docs/cli.md", "docs/results.md", "docs/design.md"} <= set(links)
    missing = [link for link in links if not link.startswith("http") and not (REPO / link).exists()]
    assert missing == []
    # the modern stack's one-liner, as CI's modern lane installs it
    assert "pip install torch==2.13.0 uv && uv pip install --override overrides.txt -e ." in README
    assert "uv pip install --override overrides.txt -e" in (REPO / ".ci" / "run").read_text()


def test_the_two_fresh_machine_commands():
    commands = [ln for ln in README.splitlines() if ln.startswith("python3 -m venv .venv")]
    assert commands == [
        "python3 -m venv .venv && . .venv/bin/activate && pip install torch==2.13.0 && pip install -e . && "
        "python examples/quickstart.py",
        'python3 -m venv .venv && . .venv/bin/activate && pip install torch==2.13.0 && pip install -e ".[test,ray]" '
        "&& pip install ./examples/plugin_degrader && python -m pytest -q",
    ]
    # CI runs the README's test command: the same installs and `python -m pytest -q`
    ci = (REPO / ".ci" / "run").read_text()
    for step in ('pip install torch==2.13.0', 'pip install -e ".[test,ray]"', "pip install ./examples/plugin_degrader",
                 'python -m pytest -q -rs "$@"'):
        assert step in ci, step


def test_the_readme_example_runs_on_a_tiny_budget(tmp_path, monkeypatch):
    (block,) = [b for b in _python_blocks(README) if "S3RRRewardLearner" in b]
    assert len(block.strip().splitlines()) <= 14  # the API in a dozen lines
    for old, new in TINY.items():
        assert block.count(old) == 1, f"the README example no longer holds {old!r}: update TINY"
        block = block.replace(old, new)
    monkeypatch.chdir(tmp_path)
    namespace: dict = {}
    exec("from s3rr_gym import AIRLConfig, PPOConfig, RegressionConfig, get_degrader\n" + block, namespace)
    result = namespace["result"]
    assert result.reward_net.env_id == "Pendulum-v1"
    loaded = namespace["LearnedReward"].load("runs/cheetah")
    assert loaded.env_id == "Pendulum-v1"
    env = namespace["env"]
    env.reset(seed=0)
    *_, info = env.step(env.action_space.sample())
    assert "original_reward" in info


@pytest.mark.parametrize("page", ["degraders.md", "usage.md", "cli.md", "results.md", "design.md"])
def test_every_docs_page_is_there_and_links_resolve(page):
    text = (REPO / "docs" / page).read_text()
    links = re.findall(r"\]\(([^)#\s]+)\)", text)
    missing = [link for link in links if not link.startswith("http") and not (REPO / "docs" / link).exists()]
    assert missing == [], f"docs/{page} links to missing {missing}"
