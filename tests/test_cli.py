"""The s3rr-gym console script, end to end on a tiny Pendulum budget.

The session fixture runs ``demos`` and ``fit`` once in subprocesses (the real console
script and ``python -m s3rr_gym``); the other commands reuse that run folder. Bad-input
cases call ``cli.main`` in-process (same code path, no interpreter start-up), and one
of them also runs as a subprocess to check the exit status and the single stderr line.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path
from typing import List

import gymnasium as gym
import numpy as np
import pytest

from s3rr_gym import LearnedReward, cli, reward_correlation
from s3rr_gym.demos.formats import load_npz, save_npz
from s3rr_gym.phase1.rollouts import collect_episodes

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
LEVELS = [0.0, 0.33, 0.66, 1.0]
TINY_CONFIG = {
    "seed": 3,
    "airl": {"total_timesteps": 256, "n_envs": 2, "demo_batch_size": 64, "n_disc_updates_per_round": 2,
             "reward_hid_sizes": [16], "potential_hid_sizes": [16],
             "ppo": {"n_steps": 64, "n_epochs": 1, "net_arch": [16, 16]}},
    "rollout": {"max_episode_steps": 60},
    "regression": {"iterations": 20, "hidden_sizes": [16], "ensemble_size": 1, "n_snippets": 200,
                   "snippet_min_length": 10, "snippet_max_length": 40, "init_std": 0.1,
                   "learning_rate": 3e-3},
    "degrader": {"name": "noise", "levels": LEVELS},
}


def _env() -> dict:
    env = dict(os.environ)
    env.update(OMP_NUM_THREADS="1", MKL_NUM_THREADS="1", MPLBACKEND="Agg", PYTHONUNBUFFERED="1")
    return env


def _script() -> List[str]:
    exe = Path(sys.executable).with_name("s3rr-gym")
    return [str(exe)] if exe.exists() else [shutil.which("s3rr-gym") or "s3rr-gym"]


def run_cli(args: List[str], cwd: Path, *, module: bool = False,
            timeout: int = 240) -> subprocess.CompletedProcess:
    cmd = ([sys.executable, "-m", "s3rr_gym"] if module else _script()) + args
    return subprocess.run(cmd, cwd=cwd, env=_env(), capture_output=True, text=True, timeout=timeout)


def _ok(proc: subprocess.CompletedProcess) -> subprocess.CompletedProcess:
    assert proc.returncode == 0, f"exit {proc.returncode}\nstdout:\n{proc.stdout}\nstderr:\n{proc.stderr}"
    return proc


class Session:
    def __init__(self, root: Path, demos: subprocess.CompletedProcess, fit: subprocess.CompletedProcess):
        self.root, self.demos_proc, self.fit_proc = root, demos, fit
        self.demos = root / "demos.npz"
        self.run = root / "runs" / "x"


@pytest.fixture(scope="session")
def session(tmp_path_factory) -> Session:
    root = tmp_path_factory.mktemp("cli")
    (root / "tiny.json").write_text(json.dumps(TINY_CONFIG))
    demos = _ok(run_cli([
        "demos", "Pendulum-v1", "--target-return=-1e9", "--n", "3", "-o", "demos.npz",
        "--max-episode-steps", "60", "--hyperparams", "n_steps:64", "n_envs:2", "use_sde:False",
        "--save-agent", "demo_agent.zip",
    ], root))
    fit = _ok(run_cli([
        "fit", "demos.npz", "Pendulum-v1", "--degrader", "noise", "-o", "runs/x", "--config", "tiny.json",
        "--rollouts-per-level", "2", "--regression-iterations", "30", "--tensorboard",
    ], root, module=True))
    return Session(root, demos, fit)


def main_inproc(argv, capsys):
    code = cli.main(argv)
    out, err = capsys.readouterr()
    return code, out, err


def _one_error_line(code, err, *fragments):
    assert code == 1
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("s3rr-gym: error: "), err
    assert "Traceback" not in err
    for frag in fragments:
        assert frag in lines[0], lines[0]


# -- demos -----------------------------------------------------------------------------------
def test_demos_writes_the_episodes_and_the_agent(session):
    trajs = load_npz(session.demos)
    assert len(trajs) == 3 and all(len(t) == 60 for t in trajs)
    returns = [float(np.sum(t.rews)) for t in trajs]
    assert f"{np.mean(returns):.1f}" in session.demos_proc.stdout
    assert (session.root / "demo_agent.zip").stat().st_size > 0
    # piped stderr: readable log lines, no carriage-return redraws
    assert "\r" not in session.demos_proc.stderr


def test_demos_from_checkpoint(session, capsys, tmp_path):
    code, out, _ = main_inproc([
        "demos", "Pendulum-v1", "--from-checkpoint", str(session.root / "demo_agent.zip"), "--n", "2",
        "-o", str(tmp_path / "ck.npz"), "--max-episode-steps", "15", "--deterministic", "-q",
    ], capsys)
    assert code == 0 and "from" in out
    assert [len(t) for t in load_npz(tmp_path / "ck.npz")] == [15, 15]


def test_demos_bad_input(capsys, tmp_path):
    code, _, err = main_inproc(["demos", "Pendulum-v1", "-o", str(tmp_path / "d.npz")], capsys)
    _one_error_line(code, err, "--target-return", "--from-checkpoint")
    code, _, err = main_inproc(
        ["demos", "NoSuchEnv-v0", "--target-return", "0", "-o", str(tmp_path / "d.npz")], capsys)
    _one_error_line(code, err, "NoSuchEnv-v0")


# -- fit ------------------------------------------------------------------------------------------
def test_fit_writes_the_run_folder(session):
    run = session.run
    for name in ("reward/reward.json", "reward/reward.safetensors", "dataset.npz", "curve.json",
                 "diagnostics.json", "config.json", "report.json"):
        assert (run / name).is_file(), name
    for png in ("plots/degradation_curve.png", "plots/return_scatter.png"):
        data = (run / png).read_bytes()
        assert data.startswith(PNG_MAGIC) and len(data) > 5000, png
    config = json.loads((run / "config.json").read_text())
    # flags override the config file, which overrides the defaults
    assert config["rollout"]["rollouts_per_level"] == 2 and config["regression"]["iterations"] == 30
    assert config["regression"]["hidden_sizes"] == [16] and config["seed"] == 3
    report = json.loads((run / "report.json").read_text())
    assert [lv["eta"] for lv in report["levels"]] == LEVELS
    assert report["n_trajectories"] == 2 * len(LEVELS) and report["seed"] == 3
    assert report["demos"]["n"] == 3 and report["demos_source"] == "demos.npz"
    # the report's learned returns are the saved reward's
    reward = LearnedReward.load(run)
    data = load_npz(run / "dataset.npz")
    with np.load(run / "dataset.npz") as f:
        etas = f["eta"]
    learned0 = np.mean([reward.trajectory_return(t) for t, e in zip(data, etas) if e == 0.0])
    assert report["levels"][0]["learned_return_mean"] == pytest.approx(learned0, rel=1e-5)
    assert "wrote the run folder" in session.fit_proc.stdout


def test_fit_progress_is_readable_when_piped(session):
    err = session.fit_proc.stderr
    assert "\r" not in err
    assert "noise: levels: 4/4 (100%)" in err
    assert "regression: member 1/1: 30/30 (100%)" in err


def test_fit_tensorboard_scalars(session):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    tb = session.run / "tb"
    assert (tb / "airl_00").is_dir(), "imitation's AIRL logs go to their own sub-folder"
    acc = EventAccumulator(str(tb / "s3rr"))
    acc.Reload()
    tags = acc.Tags()["scalars"]
    assert "regression/member_0/train_loss" in tags and "levels/true_return_mean" in tags
    report = json.loads((session.run / "report.json").read_text())
    logged = [e.value for e in acc.Scalars("levels/true_return_mean")]
    expected = [lv["true_return_mean"] for lv in report["levels"]]
    np.testing.assert_allclose(logged, expected, rtol=1e-5)
    airl = EventAccumulator(str(tb / "airl_00" / "raw" / "disc"))
    airl.Reload()
    assert any("disc_loss" in t for t in airl.Tags()["scalars"])


def test_fit_bad_input_is_one_line(session, capsys, tmp_path):
    proc = run_cli(["fit", "missing.npz", "Pendulum-v1", "-o", "runs/y"], tmp_path)
    assert proc.returncode == 1
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("s3rr-gym: error: ") and "missing.npz" in lines[0]
    assert not (tmp_path / "runs" / "y").exists()
    # unknown degrader: the message lists the choices
    code, _, err = main_inproc(["fit", str(session.demos), "Pendulum-v1", "--degrader", "nope", "-o",
                                str(tmp_path / "r")], capsys)
    _one_error_line(code, err, "nope", "noise")
    # a config key that does not exist is named, with the valid ones
    (tmp_path / "bad.json").write_text(json.dumps({"regression": {"iterationz": 3}}))
    code, _, err = main_inproc(["fit", str(session.demos), "Pendulum-v1", "-o", str(tmp_path / "r"),
                                "--config", str(tmp_path / "bad.json")], capsys)
    _one_error_line(code, err, "iterationz", "iterations")
    # an existing fit is not overwritten by accident
    code, _, err = main_inproc(["fit", str(session.demos), "Pendulum-v1", "-o", str(session.run)], capsys)
    _one_error_line(code, err, "--overwrite")


def test_fit_tensorboard_without_the_package(session, capsys, monkeypatch, tmp_path):
    from s3rr_gym import logs

    monkeypatch.setattr(logs, "tensorboard_available", lambda: False)
    code, _, err = main_inproc(["fit", str(session.demos), "Pendulum-v1", "-o", str(tmp_path / "r"),
                                "--config", str(session.root / "tiny.json"), "--tensorboard", "-q"], capsys)
    _one_error_line(code, err, "pip install tensorboard")


def test_fit_reads_toml_config(tmp_path):
    (tmp_path / "c.toml").write_text('seed = 5\n[airl]\nn_envs = 2\n[airl.ppo]\nn_steps = 32\n'
                                     '[degrader]\nname = "noise"\nlevels = [0.0, 1.0]\n')
    args = cli.build_parser().parse_args(["fit", "d.npz", "Pendulum-v1", "-o", "x", "--config",
                                          str(tmp_path / "c.toml"), "--airl-timesteps", "640"])
    s = cli._fit_settings(args)
    assert s["seed"] == 5 and s["airl"].ppo.n_steps == 32 and s["airl"].total_timesteps == 640
    assert s["degrader"] == "noise" and s["degrader_kwargs"] == {"levels": [0.0, 1.0]}


# -- train ------------------------------------------------------------------------------------------
def test_train_ppo_saves_and_evaluates_on_the_true_reward(session):
    from stable_baselines3 import PPO

    proc = _ok(run_cli(["train", "runs/x", "--algo", "ppo", "--timesteps", "128", "-o", "agents/ppo.zip",
                        "--hyperparams", "n_steps:64", "n_envs:2", "use_sde:False", "--eval-episodes", "2",
                        "--quiet"], session.root))
    assert proc.stderr == ""  # --quiet: no progress, no log lines
    agent = session.root / "agents" / "ppo.zip"
    evaluation = json.loads((session.root / "agents" / "ppo.eval.json").read_text())
    assert evaluation["timesteps"] == 128 and evaluation["env_id"] == "Pendulum-v1"
    # the reported true returns are what the saved agent gets from the raw env
    model = PPO.load(agent, device="cpu")
    for i, ep in enumerate(evaluation["episodes"]):
        env = gym.make("Pendulum-v1")
        obs, _ = env.reset(seed=0 + 10_000 + i)
        total, done = 0.0, False
        while not done:
            obs, r, term, trunc, _ = env.step(model.predict(obs[None], deterministic=True)[0][0])
            total += float(r)
            done = term or trunc
        assert ep["true_return"] == pytest.approx(total, rel=1e-6)
    returns = [e["true_return"] for e in evaluation["episodes"]]
    assert evaluation["true_return_mean"] == pytest.approx(np.mean(returns))
    assert f"{evaluation['true_return_mean']:.1f}" in proc.stdout


def test_train_sac_and_bad_run(session, capsys, tmp_path):
    code, out, _ = main_inproc([
        "train", str(session.run), "--algo", "sac", "--timesteps", "40", "-o", str(tmp_path / "sac.zip"),
        "--hyperparams", "learning_starts:30", "batch_size:16", "policy_kwargs:dict(net_arch=[8])",
        "--eval-episodes", "1", "-q",
    ], capsys)
    assert code == 0 and (tmp_path / "sac.zip").is_file()
    evaluation = json.loads((tmp_path / "sac.eval.json").read_text())
    assert evaluation["algo"] == "sac" and len(evaluation["episodes"]) == 1
    code, _, err = main_inproc(["train", str(tmp_path / "no_run"), "--timesteps", "10"], capsys)
    _one_error_line(code, err, "no_run")


# -- evaluate ---------------------------------------------------------------------------------------
def test_evaluate_held_out(session, tmp_path):
    env_fn = lambda: gym.make("Pendulum-v1", max_episode_steps=40)  # noqa: E731
    rng = np.random.default_rng(0)
    held = collect_episodes(lambda o: rng.uniform(-2, 2, (len(o), 1)), env_fn, 3, seed=50)
    held += collect_episodes(lambda o: np.zeros((len(o), 1)), env_fn, 2, seed=60)
    save_npz(session.root / "held_out.npz", held)
    proc = _ok(run_cli(["evaluate", "runs/x", "--trajectories", "held_out.npz"], session.root))
    report = json.loads(proc.stdout)
    expected = reward_correlation(LearnedReward.load(session.run), held)
    assert report["n"] == 5 and report["set"].startswith("held-out")
    assert report["pearson"] == pytest.approx(expected.pearson, rel=1e-6)
    assert report["spearman"] == pytest.approx(expected.spearman, rel=1e-6)
    assert json.loads((session.run / "evaluation" / "held_out.json").read_text())["n"] == 5
    assert (session.run / "evaluation" / "held_out_scatter.png").read_bytes().startswith(PNG_MAGIC)


def test_evaluate_defaults_to_the_run_dataset_and_bad_input(session, capsys, tmp_path):
    code, out, _ = main_inproc(["evaluate", str(session.run), "-o", str(tmp_path), "--no-plots"], capsys)
    report = json.loads(out)
    assert code == 0 and "optimistic" in report["set"] and report["n"] == 2 * len(LEVELS)
    no_rews = [{"obs": np.zeros((4, 3)), "acts": np.zeros((3, 1))}] * 2
    save_npz(tmp_path / "norews.npz", no_rews)
    code, _, err = main_inproc(["evaluate", str(session.run), "--trajectories", str(tmp_path / "norews.npz")],
                               capsys)
    _one_error_line(code, err, "rews")


# -- degraders / quickstart / module ------------------------------------------------------------------
def test_degraders_lists_names_and_descriptions(tmp_path):
    from s3rr_gym.degraders import describe

    proc = _ok(run_cli(["degraders"], tmp_path))
    names = describe()
    lines = proc.stdout.strip().splitlines()
    assert len(lines) == len(names)
    for line, (name, text) in zip(lines, names.items()):
        assert line.split()[0] == name and line.endswith(text)
    assert {"noise", "weight_sparsity"} <= set(names)


def test_degraders_json_and_bad_option(capsys):
    code, out, _ = main_inproc(["degraders", "--json"], capsys)
    assert code == 0 and "noise" in json.loads(out)
    with pytest.raises(SystemExit) as info:  # argparse: usage error, status 2
        cli.main(["degraders", "--bogus"])
    assert info.value.code == 2
    assert "unrecognized arguments: --bogus" in capsys.readouterr().err


def test_quickstart_subcommand_forwards_to_the_quickstart(monkeypatch, capsys):
    from s3rr_gym import quickstart

    seen = {}

    def fake_run(env_id, **kwargs):
        seen.update(env_id=env_id, **kwargs)
        return {"ok": True}

    monkeypatch.setattr(quickstart, "run", fake_run)
    code, out, _ = main_inproc(["quickstart", "--tiny", "--env", "Pendulum-v1", "--seed", "4", "-q"], capsys)
    assert code == 0 and json.loads(out) == {"ok": True}
    assert seen["env_id"] == "Pendulum-v1" and seen["seed"] == 4 and seen["budget"] == quickstart.TINY
    assert seen["progress"] is False
    for flags, budget in ((["--full"], quickstart.FULL), ([], quickstart.QuickstartBudget())):
        code, _, _ = main_inproc(["quickstart", *flags, "-q"], capsys)
        assert code == 0 and seen["budget"] == budget


@pytest.mark.slow
def test_quickstart_tiny_end_to_end(tmp_path):
    _ok(run_cli(["quickstart", "--tiny", "--env", "Pendulum-v1", "-o", "qs"], tmp_path, timeout=600))
    assert (tmp_path / "qs" / "report.json").is_file()


def test_parse_pairs():
    pairs = ["a:1", "b:1e-3", "c:True", "d:relu", "e:[1, 2]", "f:dict(net_arch=[8], x=0.5)"]
    got = cli.parse_pairs(pairs, "x")
    assert got == {"a": 1, "b": 1e-3, "c": True, "d": "relu", "e": [1, 2], "f": {"net_arch": [8], "x": 0.5}}
    with pytest.raises(cli.ConfigError, match="key:value"):
        cli.parse_pairs(["novalue"], "--hyperparams")
