"""The run folder (s3rr_gym.run_folder): one format from Python and the CLI, env kwargs
and terminal flags kept, no accidental overwrite, and an interrupted save that never
leaves a half-written or mixed run."""

from __future__ import annotations

import dataclasses
import hashlib
import json
import re
import subprocess
import sys
import time
from pathlib import Path
from typing import Dict

import numpy as np
import pytest
from conftest import TINY_ENV, TINY_LEVELS, tiny_learner

from s3rr_gym import ArtifactError, LearnedReward, S3RRResult, cli
from s3rr_gym import run_folder as rf
from s3rr_gym.degraders.noise import NoiseDegrader
from s3rr_gym.demos.formats import save_npz
from s3rr_gym.phase1.dataset import DegradationDataset

ENV_KWARGS = {"max_episode_steps": 40}  # Pendulum's own limit is 200: visible in every episode
TINY_CLI_CONFIG = {
    "seed": 0,
    "airl": {"total_timesteps": 256, "n_envs": 2, "demo_batch_size": 64, "n_disc_updates_per_round": 2,
             "reward_hid_sizes": [16], "potential_hid_sizes": [16],
             "ppo": {"n_steps": 64, "batch_size": 64, "n_epochs": 1, "net_arch": [16, 16]}},
    "rollout": {"rollouts_per_level": 2},
    "regression": {"iterations": 20, "hidden_sizes": [16], "ensemble_size": 1, "n_snippets": 200,
                   "snippet_min_length": 10, "snippet_max_length": 30, "init_std": 0.1,
                   "learning_rate": 3e-3},
    "degrader": {"name": "noise", "levels": list(TINY_LEVELS)},
    "env_kwargs": ENV_KWARGS,
}


def _tree_digest(folder: Path) -> Dict[str, str]:
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


def _temporaries(path: Path):
    return sorted(p.name for p in path.parent.iterdir() if p.name.startswith(f".{path.name}."))


@pytest.fixture(scope="module")
def py_fit(tiny_demos):
    """A tiny fit from Python with env kwargs (episodes capped at 40 steps)."""
    return tiny_learner(0).fit(tiny_demos, TINY_ENV, degrader=NoiseDegrader(levels=TINY_LEVELS),
                               env_kwargs=ENV_KWARGS)


@pytest.fixture(scope="module")
def folders(py_fit, tiny_demos, tmp_path_factory):
    root = tmp_path_factory.mktemp("runs")
    py = py_fit.save(root / "py")
    save_npz(root / "demos.npz", tiny_demos)
    (root / "tiny.json").write_text(json.dumps(TINY_CLI_CONFIG))
    code = cli.main(["fit", str(root / "demos.npz"), TINY_ENV, "--config", str(root / "tiny.json"),
                     "-o", str(root / "cli"), "-q"])
    assert code == 0
    return root, py, root / "cli"


def _npz_schema(path: Path):
    with np.load(path) as z:
        return {re.sub(r"_\d+$", "_i", k) for k in z.files}


def test_python_and_cli_write_the_same_format(folders):
    _, py, cli_run = folders
    assert sorted(p.name for p in py.iterdir()) == sorted(p.name for p in cli_run.iterdir())
    assert {"run.json", "reward", "dataset.npz", "curve.json", "diagnostics.json", "config.json",
            "report.json", "plots"} <= {p.name for p in py.iterdir()}
    schema = _npz_schema(py / "dataset.npz")
    assert schema == _npz_schema(cli_run / "dataset.npz")
    assert {"obs_i", "acts_i", "rews_i", "terminal_i", "eta", "reference_return", "true_return", "source"} == schema
    for name in ("run.json", "config.json", "report.json", "diagnostics.json", "curve.json"):
        a, b = (json.loads((f / name).read_text()) for f in (py, cli_run))
        assert sorted(a) == sorted(b), name
    # the env kwargs are in the manifest, the config and the report of both
    for folder in (py, cli_run):
        for name in ("run.json", "config.json", "report.json"):
            assert json.loads((folder / name).read_text())["env_kwargs"] == ENV_KWARGS, (folder, name)
        assert rf.read_run(folder).env_kwargs == ENV_KWARGS
    # the config is a valid --config file of the CLI
    assert set(json.loads((py / "config.json").read_text())) <= set(cli.CONFIG_KEYS)


def test_train_and_evaluate_keep_the_env_kwargs_of_a_python_save(folders, capsys):
    root, py, _ = folders
    code = cli.main(["train", str(py), "--timesteps", "64", "--hyperparams", "n_steps:32", "n_envs:2",
                     "use_sde:False", "--eval-episodes", "2", "-o", str(root / "agent.zip"), "-q"])
    assert code == 0
    evaluation = json.loads((root / "agent.eval.json").read_text())
    assert evaluation["env_kwargs"] == ENV_KWARGS
    assert [e["length"] for e in evaluation["episodes"]] == [40, 40]  # not Pendulum's 200
    capsys.readouterr()
    code = cli.main(["evaluate", str(py), "-o", str(root / "ev"), "--no-plots"])
    report = json.loads(capsys.readouterr().out)
    assert code == 0 and report["env_kwargs"] == ENV_KWARGS and report["env_id"] == TINY_ENV


def test_saved_and_loaded_result_is_the_same(py_fit, folders):
    _, py, _ = folders
    back = S3RRResult.load(py)
    assert back.curve == py_fit.curve and len(back.dataset) == len(py_fit.dataset)
    for a, b in zip(back.dataset, py_fit.dataset):
        assert (a.eta, a.source) == (b.eta, b.source) and a.reference_return == pytest.approx(b.reference_return)
        np.testing.assert_array_equal(a.trajectory.obs, b.trajectory.obs)
        assert len(a.trajectory) == 40
    x = np.concatenate([d.trajectory.obs for d in py_fit.dataset])
    np.testing.assert_array_equal(back.reward_net.predict(None, None, x), py_fit.reward_net.predict(None, None, x))
    assert back.diagnostics["env_kwargs"] == ENV_KWARGS


def test_diagnostics_name_the_curve_method_and_the_degrader_selection(tiny_fit, tmp_path):
    result = tiny_fit.result
    curve, diag = result.curve, result.diagnostics
    entry = diag["curve"]
    assert entry["method"] == curve.method and entry["method"] in ("sigmoid", "isotonic", "interpolation", "flat")
    assert entry["monotone"] is curve.monotone and isinstance(entry["monotone"], bool)
    assert entry["spearman"] == pytest.approx(curve.spearman, nan_ok=True)
    assert (entry["degenerate"], entry["reason"], entry["r2"]) == (curve.degenerate, curve.reason, curve.r2)
    assert "degrader_selection" in diag and diag["degrader_selection"] is None  # the noise degrader: no choice made
    back = S3RRResult.load(result.save(tmp_path / "run", report=False)).diagnostics  # kept in diagnostics.json
    assert back["curve"]["method"] == curve.method and back["curve"]["monotone"] == curve.monotone
    assert "degrader_selection" in back and back["degrader_selection"] is None


def test_terminal_flags_survive_save_and_load(tiny_fit, tmp_path):
    items = [dataclasses.replace(d, trajectory=dataclasses.replace(d.trajectory, terminal=i % 2 == 0))
             for i, d in enumerate(tiny_fit.result.dataset)]
    result = dataclasses.replace(tiny_fit.result, dataset=DegradationDataset(items))
    folder = result.save(tmp_path / "run", report=False)
    flags = [d.trajectory.terminal for d in items]
    assert True in flags and False in flags
    assert [d.trajectory.terminal for d in S3RRResult.load(folder).dataset] == flags
    with np.load(folder / "dataset.npz") as z:
        assert [bool(z[f"terminal_{i}"]) for i in range(len(items))] == flags


# -- overwriting -------------------------------------------------------------------------------
def test_save_refuses_an_existing_run_and_overwrite_replaces_all_of_it(tiny_fit, tmp_path):
    run = tiny_fit.result.save(tmp_path / "run", report=False)
    before = _tree_digest(run)
    with pytest.raises(ArtifactError, match="overwrite=True"):
        tiny_fit.result.save(run, report=False)
    assert _tree_digest(run) == before
    # stale extras of the old run must not survive a replacement
    (run / "plots").mkdir()
    (run / "plots" / "old.png").write_bytes(b"old")
    (run / "evaluation").mkdir()
    (run / "evaluation" / "x.json").write_text("{}")
    tiny_fit.result.save(run, report=False, overwrite=True)
    names = {p.name for p in run.iterdir()}
    assert "plots" not in names and "evaluation" not in names and "run.json" in names
    assert _temporaries(run) == []
    # never replaced, even with overwrite: a file, a folder that is not a run
    (tmp_path / "file").write_text("mine")
    (tmp_path / "notes").mkdir()
    (tmp_path / "notes" / "a.txt").write_text("mine")
    for target in (tmp_path / "file", tmp_path / "notes"):
        with pytest.raises(ArtifactError, match="refusing to replace"):
            tiny_fit.result.save(target, overwrite=True)
    assert (tmp_path / "file").read_text() == "mine" and (tmp_path / "notes" / "a.txt").read_text() == "mine"
    (tmp_path / "empty").mkdir()  # an empty folder is fine
    rf.read_run(tiny_fit.result.save(tmp_path / "empty", report=False))


def test_cli_writers_refuse_existing_outputs_before_any_work(folders, capsys, tmp_path):
    root, py, _ = folders
    before = _tree_digest(py)
    started = time.perf_counter()
    # the demos file does not exist either: the overwrite check comes first
    code = cli.main(["fit", str(tmp_path / "missing.npz"), TINY_ENV, "-o", str(py)])
    took = time.perf_counter() - started
    err = capsys.readouterr().err
    assert code == 1 and "--overwrite" in err and "missing.npz" not in err
    assert took < 1.0 and _tree_digest(py) == before
    (tmp_path / "d.npz").write_bytes(b"mine")
    (tmp_path / "a.zip").write_bytes(b"mine")
    for argv in (["demos", TINY_ENV, "--target-return=-1e9", "-o", str(tmp_path / "d.npz")],
                 ["demos", TINY_ENV, "--target-return=-1e9", "-o", str(tmp_path / "new.npz"),
                  "--save-agent", str(tmp_path / "a.zip")],
                 ["train", str(py), "--timesteps", "10", "-o", str(tmp_path / "a.zip")]):
        started = time.perf_counter()
        code = cli.main(argv)
        err = capsys.readouterr().err
        assert code == 1 and "--overwrite" in err, (argv, err)
        assert time.perf_counter() - started < 1.0, argv
    assert (tmp_path / "d.npz").read_bytes() == b"mine" and (tmp_path / "a.zip").read_bytes() == b"mine"
    assert not (tmp_path / "new.npz").exists()


# -- interrupted saves -----------------------------------------------------------------------------
def test_a_save_that_fails_midway_leaves_the_old_run_intact(tiny_fit, tmp_path, monkeypatch):
    run = tiny_fit.result.save(tmp_path / "run", report=False)
    before = _tree_digest(run)
    seen = {}

    def killed(*args, **kwargs):  # by now reward/, curve, diagnostics, dataset and config are staged
        (staging,) = [p for p in tmp_path.iterdir() if ".tmp-" in p.name]
        seen["staged"] = sorted(p.name for p in staging.iterdir())
        raise KeyboardInterrupt

    monkeypatch.setattr(rf, "build_report", killed)
    with pytest.raises(KeyboardInterrupt):  # a new run: nothing appears
        tiny_fit.result.save(tmp_path / "new")
    assert not (tmp_path / "new").exists() and _temporaries(tmp_path / "new") == []
    with pytest.raises(KeyboardInterrupt):  # replacing a run: the old one stays, whole
        tiny_fit.result.save(run, overwrite=True)
    assert seen["staged"] == ["config.json", "curve.json", "dataset.npz", "diagnostics.json", "reward"]
    assert _tree_digest(run) == before and _temporaries(run) == []
    rf.read_run(run).reward()


KILL_SCRIPT = """
import os, sys
from s3rr_gym import S3RRResult
from s3rr_gym import run_folder as rf
result = S3RRResult.load(sys.argv[1])
def killed(*args, **kwargs):
    os._exit(9)  # like SIGKILL: no cleanup runs
rf.build_report = killed
result.save(sys.argv[1], overwrite=True)
"""


def test_a_killed_save_leaves_the_old_run_readable_and_its_temporary_is_cleaned(tiny_fit, tmp_path):
    run = tiny_fit.result.save(tmp_path / "run", report=False)
    before = _tree_digest(run)
    proc = subprocess.run([sys.executable, "-c", KILL_SCRIPT, str(run)], capture_output=True, text=True,
                          timeout=120, cwd=Path(__file__).resolve().parent.parent)
    assert proc.returncode == 9, proc.stderr
    left = _temporaries(run)
    assert len(left) == 1 and left[0].startswith(".run.tmp-")  # the killed save's half-written folder
    assert (tmp_path / left[0] / "dataset.npz").is_file()
    assert _tree_digest(run) == before
    reward = rf.read_run(run).reward()
    # a stale temporary made by hand (a process that no longer exists) is cleaned too
    stale = tmp_path / ".run.tmp-999999999-deadbeef"
    (stale / "reward").mkdir(parents=True)
    tiny_fit.result.save(run, report=False, overwrite=True)
    assert _temporaries(run) == []
    x = np.concatenate([d.trajectory.obs for d in tiny_fit.result.dataset])
    np.testing.assert_array_equal(rf.read_run(run).reward().predict(None, None, x), reward.predict(None, None, x))


def test_an_incomplete_folder_is_refused_with_what_is_missing(tiny_fit, tmp_path, capsys):
    run = tiny_fit.result.save(tmp_path / "run")
    (run / "run.json").unlink()
    (run / "report.json").unlink()
    with pytest.raises(ArtifactError, match="run.json"):
        rf.read_run(run)
    with pytest.raises(ArtifactError, match="run.json"):
        LearnedReward.load(run)
    LearnedReward.load(run / "reward")  # the reward alone still loads, as the message says
    for argv in (["evaluate", str(run)], ["train", str(run), "--timesteps", "10", "-o", str(tmp_path / "a.zip")]):
        assert cli.main(argv) == 1
        err = capsys.readouterr().err
        assert "run.json" in err and "Traceback" not in err
    # a folder whose manifest lists a file that is gone
    good = tiny_fit.result.save(tmp_path / "good", report=False)
    (good / "curve.json").unlink()
    with pytest.raises(ArtifactError, match="curve.json"):
        rf.read_run(good)


def test_saved_files_are_as_readable_as_any_file_the_user_writes(tiny_fit, tmp_path):
    """Files renamed into place from a temporary file get the permissions ``open`` gives
    (umask applied), not tempfile's owner-only 0600: a run folder shared on a
    group-readable disk stays readable."""
    import os
    import stat

    from s3rr_gym._util import atomic_write
    from s3rr_gym.phase1.checkpoint import Checkpoint
    from s3rr_gym.phase1.serialize import pack

    old = os.umask(0o022)
    try:
        run = tiny_fit.result.save(tmp_path / "run", report=False)
        atomic_write(tmp_path / "by_function.bin", lambda p: p.write_bytes(b"x"))
        ck = Checkpoint(tmp_path / "ck", {"seed": 0})
        ck.save("unit", pack({"x": np.zeros(2)}))
    finally:
        os.umask(old)
    files = [p for p in [*run.rglob("*"), tmp_path / "by_function.bin", *(tmp_path / "ck").rglob("*")]]
    assert len([p for p in files if p.is_file()]) >= 4
    for p in files:
        mode = stat.S_IMODE(p.stat().st_mode)
        assert mode == (0o755 if p.is_dir() else 0o644), (p.relative_to(tmp_path), oct(mode))
