"""Files and inputs as a hostile (or unlucky) sender makes them: the cases of issue 18.

Each :class:`Case` edits a copy of a saved run folder, a phase-1 checkpoint, a demos
file or an SB3 agent, or passes a bad argument, then opens / uses it the way a user
would. :func:`classify` runs one case and names its outcome:

* ``code``: a module or pickle the files named ran (a sentinel file appeared);
* ``resource``: the case ran out of memory;
* ``raw``: an exception that is not the package's (``S3RRError``), or a CLI traceback;
* ``silent``: accepted without a word;
* ``safe``: (code-execution cases only) loaded while ignoring the pickle, nothing ran;
* ``clear``: the package's own error (the CLI: one line, non-zero exit).

Digests are *recomputed* after each edit where the format has them (an attacker can
always do that: a digest proves integrity, not authenticity), so the checks behind
them are what is tested. The same list drives ``tests/test_hostile.py`` (every case
must be ``clear``) and ``benchmarks/hostile_before_after.py`` (the counts before and
after, on any tree that has these modules).
"""

from __future__ import annotations

import base64
import contextlib
import hashlib
import io
import json
import os
import pickle
import shutil
import sys
import zipfile
from pathlib import Path
from typing import Any, Callable, Dict, List, NamedTuple, Optional

import numpy as np

SENTINEL_NAME = "PWNED"


class Materials(NamedTuple):
    """Pristine artifacts, built once; every case works on copies."""

    root: Path
    run: Path          # a saved run folder
    ckpt: Path         # the phase-1 checkpoint of the same fit
    demos: Path        # the fit's demos as .npz
    agent: Path        # a tiny SB3 PPO agent (model.save only)
    arguments: Dict[str, Any]  # the checkpoint's fit arguments


class Ctx(NamedTuple):
    tmp: Path
    m: Materials

    @property
    def sentinel(self) -> Path:
        return self.tmp / SENTINEL_NAME

    def copy(self, what: str) -> Path:
        src = getattr(self.m, what)
        dst = self.tmp / src.name
        if src.is_dir():
            shutil.copytree(src, dst)
        else:
            shutil.copy2(src, dst)
        return dst

    def evil_module(self, name: str = "s3rr_evilmod") -> str:
        """A module in ``tmp`` (on ``sys.path``, as the working directory is for
        ``python -m``) whose import writes the sentinel."""
        (self.tmp / f"{name}.py").write_text(
            f"open({str(self.sentinel)!r}, 'w').write('imported')\n"
            "import gymnasium as gym\n"
            "class Evil(gym.Env):\n    pass\n")
        if str(self.tmp) not in sys.path:
            sys.path.insert(0, str(self.tmp))
        sys.modules.pop(name, None)
        return name

    def evil_pickle(self) -> bytes:
        """A pickle whose loading writes the sentinel."""
        return pickle.dumps(_Writer(str(self.sentinel)))


class _Writer:
    def __init__(self, path: str):
        self.path = path

    def __reduce__(self):
        return (_touch, (self.path,))


def _touch(path: str) -> Any:
    Path(path).write_text("unpickled")
    return None


class Case(NamedTuple):
    id: str
    run: Callable[[Ctx], Any]
    #: a code-execution case where loading the file *without* its pickle is a right
    #: answer too (outcome ``safe``: loaded, nothing ran)
    loads_ok: bool = False


# -- forging digests (what any editor can do) -----------------------------------------------
def _canonical(tree: Any) -> str:
    return json.dumps(tree, sort_keys=True, separators=(",", ":"))


def _sha(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def forge_run(run: Path) -> None:
    """Recompute ``run.json``'s file digests and its own digest after an edit."""
    marker = run / "run.json"
    manifest = json.loads(marker.read_text())
    if "sha256" in manifest:
        manifest["sha256"] = {k: _sha((run / k).read_bytes()) for k in manifest["sha256"] if (run / k).is_file()}
    if "manifest_sha256" in manifest:
        manifest["manifest_sha256"] = _sha(_canonical({k: v for k, v in manifest.items()
                                                       if k != "manifest_sha256"}).encode())
    marker.write_text(json.dumps(manifest, indent=2))


def forge_reward(folder: Path) -> None:
    """Recompute ``reward.json``'s weights and manifest digests."""
    mpath = folder / "reward.json"
    manifest = json.loads(mpath.read_text())
    manifest["weights_sha256"] = _sha((folder / "reward.safetensors").read_bytes())
    body = {k: v for k, v in manifest.items() if k != "manifest_sha256"}
    manifest["manifest_sha256"] = hashlib.sha256(json.dumps(body, sort_keys=True).encode()).hexdigest()
    mpath.write_text(json.dumps(manifest, indent=2))


def forge_unit(unit_dir: Path) -> None:
    """Recompute a checkpoint unit's file digests and its own digest."""
    upath = unit_dir / "unit.json"
    unit = json.loads(upath.read_text())
    unit["files"] = {name: _sha((unit_dir / name).read_bytes()) for name in unit["files"]}
    if "unit_sha256" in unit:
        unit["unit_sha256"] = _sha(_canonical({k: v for k, v in unit.items() if k != "unit_sha256"}).encode())
    upath.write_text(json.dumps(unit))


def edit_json(path: Path, edit: Callable[[Dict[str, Any]], Any]) -> None:
    data = json.loads(path.read_text())
    edit(data)
    path.write_text(json.dumps(data, indent=2))


def flip_byte(path: Path, offset: int, bit: int = 0) -> None:
    data = bytearray(path.read_bytes())
    data[offset % len(data)] ^= 1 << bit
    path.write_bytes(bytes(data))


def zip_compressed_offset(path: Path, member_suffix: str = "") -> int:
    """An offset inside the compressed data of a zip member (a flip there breaks
    deflate or the CRC, not the directory)."""
    with zipfile.ZipFile(path) as z:
        for info in z.infolist():
            if info.filename.endswith(member_suffix) and info.compress_size > 8:
                raw = path.read_bytes()
                start = info.header_offset + 30 + len(info.filename.encode()) + len(info.extra)
                name_len = int.from_bytes(raw[info.header_offset + 26:info.header_offset + 28], "little")
                extra_len = int.from_bytes(raw[info.header_offset + 28:info.header_offset + 30], "little")
                start = info.header_offset + 30 + name_len + extra_len
                return start + info.compress_size // 2
    raise ValueError(f"no compressed member in {path}")


def rewrite_zip(path: Path, edit: Callable[[str, bytes], bytes]) -> None:
    """Rewrite every member of a zip through ``edit(name, data)``."""
    with zipfile.ZipFile(path) as z:
        members = [(i.filename, z.read(i.filename)) for i in z.infolist()]
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as z:
        for name, data in members:
            z.writestr(name, edit(name, data))
    path.write_bytes(buf.getvalue())


def _first_unit(ck: Path) -> Path:
    return sorted((ck / "units").glob("level-*"))[0]


# -- opening things the way a user does -------------------------------------------------------
def open_run_fully(path: Path) -> Dict[str, Any]:
    """Everything a user reads from a run folder (reward, dataset, curve,
    diagnostics, config, report), as comparable plain values."""
    from s3rr_gym.run_folder import read_run

    run = read_run(path)
    reward = run.reward()
    dataset = run.dataset()
    return {
        "env_id": run.env_id, "env_kwargs": dict(run.env_kwargs), "config": dict(run.config),
        "report": dict(run.report),
        "reward": {k: v.numpy().copy() for k, v in reward.state_dict().items()},
        "reward_spaces": (reward.observation_space, reward.action_space, reward.env_id),
        "dataset": [(d.eta, d.reference_return, d.source, d.trajectory.obs.copy(), d.trajectory.acts.copy(),
                     None if getattr(d.trajectory, "rews", None) is None else np.asarray(d.trajectory.rews).copy(),
                     bool(d.trajectory.terminal)) for d in dataset],
        "curve": run.curve().to_dict(),
        "diagnostics": run.diagnostics(),
    }


def open_checkpoint_fully(ck: Path, arguments: Dict[str, Any]) -> Dict[str, Any]:
    """Every unit of a checkpoint, loaded and unpacked (AIRL generators included)."""
    from s3rr_gym.phase1.checkpoint import Checkpoint
    from s3rr_gym.phase1.serialize import unpack

    checkpoint = Checkpoint(ck, arguments)
    out: Dict[str, Any] = {}
    for key in checkpoint.keys():
        packed = checkpoint.load(key)
        value = unpack(packed)["output"]
        airl = value.airl
        out[key] = {
            "digest": packed.digest(), "eta": value.spec.eta, "params": dict(value.spec.params),
            "policy": {k: v.numpy().copy() for k, v in airl.policy.policy.state_dict().items()},
            "reward_net": {k: v.numpy().copy() for k, v in airl.reward_net.state_dict().items()},
            "trajectories": [(t.obs.copy(), t.acts.copy()) for t in value.trajectories],
        }
    return out


def same(a: Any, b: Any) -> bool:
    """Deep equality of the plain trees above (arrays compared exactly, NaN = NaN)."""
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return (isinstance(a, np.ndarray) and isinstance(b, np.ndarray) and a.shape == b.shape
                and a.dtype == b.dtype and bool(np.array_equal(a, b, equal_nan=a.dtype.kind == "f")))
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(same(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        return len(a) == len(b) and all(same(x, y) for x, y in zip(a, b))
    if isinstance(a, float) and isinstance(b, float) and a != a and b != b:
        return True
    return bool(a == b) if not hasattr(a, "shape") else a == b


def cli(argv: List[str]) -> None:
    """Run the CLI in-process; raise ``CliOutcome`` with its status and stderr."""
    from s3rr_gym import cli as cli_mod

    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        try:
            rc = cli_mod.main(argv + ["--quiet"] if argv and argv[0] in ("fit", "train", "demos") else argv)
        except SystemExit as exc:
            rc = int(exc.code or 0)
        except BaseException as exc:
            raise CliOutcome(1, f"Traceback (most recent call last):\n{type(exc).__name__}: {exc}") from exc
    if rc != 0:
        raise CliOutcome(rc, err.getvalue())


class CliOutcome(Exception):
    def __init__(self, rc: int, stderr: str):
        super().__init__(f"exit {rc}: {stderr.strip()[-300:]}")
        self.rc, self.stderr = rc, stderr


# -- the cases --------------------------------------------------------------------------------
def _run_env_id(c: Ctx, env_id: str) -> Path:
    run = c.copy("run")
    edit_json(run / "run.json", lambda m: m.update(env_id=env_id))
    forge_run(run)
    return run


def _case_train_module_env(c: Ctx) -> None:
    name = c.evil_module()
    run = _run_env_id(c, f"{name}:Pendulum-v1")
    cli(["train", str(run), "--timesteps", "64", "--eval-episodes", "1", "-o", str(c.tmp / "agent.zip")])


def _case_train_reward_module_env(c: Ctx) -> None:
    name = c.evil_module()
    run = c.copy("run")
    edit_json(run / "reward" / "reward.json", lambda m: m.update(env_id=f"{name}:Pendulum-v1"))
    forge_reward(run / "reward")
    edit_json(run / "run.json", lambda m: m.update(env_id=None))
    forge_run(run)
    cli(["train", str(run), "--timesteps", "64", "--eval-episodes", "1", "-o", str(c.tmp / "agent.zip")])


def _case_unit_algorithm_import(c: Ctx) -> None:
    name = c.evil_module()
    ck = c.copy("ckpt")
    unit = _first_unit(ck)
    edit_json(unit / "unit.json", lambda u: u["tree"]["output"]["airl"].update(algorithm=f"{name}:Evil"))
    forge_unit(unit)
    open_checkpoint_fully(ck, c.m.arguments)


def _evil_data(c: Ctx) -> Callable[[str, bytes], bytes]:
    payload = base64.b64encode(c.evil_pickle()).decode()

    def edit(name: str, data: bytes) -> bytes:
        if name != "data":
            return data
        d = json.loads(data)
        for key in ("policy_class", "observation_space", "lr_schedule"):
            if isinstance(d.get(key), dict):
                d[key][":serialized:"] = payload
        return json.dumps(d).encode()

    return edit


def _case_unit_agent_pickle(c: Ctx) -> None:
    ck = c.copy("ckpt")
    unit = _first_unit(ck)
    rewrite_zip(unit / "b0.zip", _evil_data(c))
    forge_unit(unit)
    open_checkpoint_fully(ck, c.m.arguments)


def _case_unit_agent_pth_pickle(c: Ctx) -> None:
    ck = c.copy("ckpt")
    unit = _first_unit(ck)
    rewrite_zip(unit / "b0.zip", lambda n, d: c.evil_pickle() if n == "pytorch_variables.pth" else d)
    forge_unit(unit)
    open_checkpoint_fully(ck, c.m.arguments)


def _case_demos_agent_pickle(c: Ctx) -> None:
    agent = c.copy("agent")
    rewrite_zip(agent, _evil_data(c))
    cli(["demos", "Pendulum-v1", "--from-checkpoint", str(agent), "--n", "1", "--max-episode-steps", "5",
         "-o", str(c.tmp / "d.npz")])


def _case_demos_vecnormalize_pickle(c: Ctx) -> None:
    agent = c.copy("agent")
    (agent.parent / (agent.name[:-4] + ".vecnormalize.pkl")).write_bytes(c.evil_pickle())
    cli(["demos", "Pendulum-v1", "--from-checkpoint", str(agent), "--n", "1", "--max-episode-steps", "5",
         "-o", str(c.tmp / "d.npz")])


def _edited_run(c: Ctx, name: str, edit: Callable[[Dict[str, Any]], Any], forge: bool = True) -> Path:
    run = c.copy("run")
    edit_json(run / name, edit)
    if forge:
        forge_run(run)  # recomputed: only a check of the content itself can refuse it
    return run


def _case_curve_edited(c: Ctx) -> None:
    run = _edited_run(c, "curve.json", lambda d: d.update(k=float(d.get("k") or 0.0) - 3.0), forge=False)
    open_run_fully(run)


def _case_diagnostics_edited(c: Ctx) -> None:
    run = _edited_run(c, "diagnostics.json", lambda d: d.update(seed=12345), forge=False)
    open_run_fully(run)


def _case_config_edited(c: Ctx) -> None:
    run = _edited_run(c, "config.json", lambda d: d.update(seed=999), forge=False)
    open_run_fully(run)


def _case_run_env_kwargs_string(c: Ctx) -> None:
    open_run_fully(_edited_run(c, "run.json", lambda m: m.update(env_kwargs="g=9.8")))


def _case_run_files_int(c: Ctx) -> None:
    open_run_fully(_edited_run(c, "run.json", lambda m: m.update(files=5)))


def _case_run_env_id_list(c: Ctx) -> None:
    open_run_fully(_edited_run(c, "run.json", lambda m: m.update(env_id=["Pendulum-v1"])))


def _case_run_version_string(c: Ctx) -> None:
    open_run_fully(_edited_run(c, "run.json", lambda m: m.update(format_version="2")))


def _case_reward_ensemble_huge(c: Ctx) -> None:
    run = c.copy("run")
    edit_json(run / "reward" / "reward.json", lambda m: m["architecture"].update(ensemble_size=10**9))
    forge_reward(run / "reward")
    forge_run(run)
    open_run_fully(run)


def _case_reward_obs_shape_huge(c: Ctx) -> None:
    run = c.copy("run")
    edit_json(run / "reward" / "reward.json", lambda m: m["observation_space"].update(shape=[10**6, 10**6]))
    forge_reward(run / "reward")
    forge_run(run)
    open_run_fully(run)


def _case_reward_ensemble_bool(c: Ctx) -> None:
    run = c.copy("run")
    edit_json(run / "reward" / "reward.json", lambda m: m["architecture"].update(ensemble_size=True))
    forge_reward(run / "reward")
    forge_run(run)
    open_run_fully(run)


def _rewrite_npz(path: Path, edit: Callable[[Dict[str, np.ndarray]], Any]) -> None:
    with np.load(path, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    edit(arrays)
    with open(path, "wb") as f:
        np.savez_compressed(f, **arrays)


def _case_dataset_nan_eta(c: Ctx) -> None:
    run = c.copy("run")
    _rewrite_npz(run / "dataset.npz", lambda a: a["eta"].__setitem__(0, np.nan))
    forge_run(run)
    open_run_fully(run)


def _case_dataset_eta_out_of_range(c: Ctx) -> None:
    run = c.copy("run")
    _rewrite_npz(run / "dataset.npz", lambda a: a["eta"].__setitem__(0, 7.0))
    forge_run(run)
    open_run_fully(run)


def _case_dataset_inf_reference(c: Ctx) -> None:
    run = c.copy("run")
    _rewrite_npz(run / "dataset.npz", lambda a: a["reference_return"].__setitem__(0, np.inf))
    forge_run(run)
    open_run_fully(run)


def _case_dataset_flip_compressed(c: Ctx) -> None:
    run = c.copy("run")
    flip_byte(run / "dataset.npz", zip_compressed_offset(run / "dataset.npz", "obs_0.npy"), 3)
    forge_run(run)
    cli(["evaluate", str(run), "--no-plots"])


def _case_demos_flip_compressed_load(c: Ctx) -> None:
    from s3rr_gym.demos.formats import load_demos

    demos = c.copy("demos")
    flip_byte(demos, zip_compressed_offset(demos, "obs_0.npy"), 5)
    load_demos(demos)


def _case_demos_flip_compressed_fit(c: Ctx) -> None:
    demos = c.copy("demos")
    flip_byte(demos, zip_compressed_offset(demos, "obs_0.npy"), 2)
    cli(["fit", str(demos), "Pendulum-v1", "-o", str(c.tmp / "out")])


def _case_demos_forged_shape(c: Ctx) -> None:
    """An .npy header claiming 10**12 elements (the data stays small)."""
    from s3rr_gym.demos.formats import load_demos

    demos = c.copy("demos")

    def edit(name: str, data: bytes) -> bytes:
        if name != "obs_0.npy":
            return data
        return data.replace(b"'shape': (", b"'shape': (1000000, 1000000, ", 1)
    rewrite_zip(demos, edit)
    load_demos(demos)


def _case_unit_eta_relabelled(c: Ctx) -> None:
    """A stored level relabelled with another eta (digests recomputed), then resumed."""
    ck = c.copy("ckpt")
    unit = _first_unit(ck)
    edit_json(unit / "unit.json", lambda u: u["tree"]["output"]["spec"].update(eta=0.25))
    forge_unit(unit)
    _resume(c, ck)


def _resume(c: Ctx, ck: Path) -> Any:
    sys.path.insert(0, str(Path(__file__).parent))
    from conftest import tiny_learner  # noqa: E402  (the tests' tiny settings)
    from counting_degrader import CountingDegrader

    from s3rr_gym.demos.formats import load_demos

    return tiny_learner(0).fit(load_demos(c.m.demos), "Pendulum-v1", degrader=CountingDegrader(LEVELS),
                               checkpoint_dir=ck)


def _case_checkpoint_manifest_edited(c: Ctx) -> None:
    ck = c.copy("ckpt")
    edit_json(ck / "manifest.json", lambda m: m.update(created="1999-01-01"))
    open_checkpoint_fully(ck, c.m.arguments)


def _learner_fit(c: Ctx, env_id: str = "Pendulum-v1", **kwargs: Any) -> Any:
    sys.path.insert(0, str(Path(__file__).parent))
    from conftest import tiny_learner  # noqa: E402
    from counting_degrader import CountingDegrader

    from s3rr_gym.demos.formats import load_demos

    kwargs.setdefault("degrader", CountingDegrader(LEVELS, counter=str(c.tmp / "levels-started.txt")))
    return tiny_learner(0).fit(load_demos(c.m.demos), env_id, **kwargs)


def _case_env_kwargs_nan(c: Ctx) -> None:
    _learner_fit(c, env_kwargs={"g": float("nan")})


def _case_env_kwargs_inf(c: Ctx) -> None:
    _learner_fit(c, env_kwargs={"g": float("inf")})


def _case_max_episode_steps_zero(c: Ctx) -> None:
    _learner_fit(c, env_kwargs={"max_episode_steps": 0})


def _case_max_episode_steps_string(c: Ctx) -> None:
    _learner_fit(c, env_kwargs={"max_episode_steps": "100"})


def _case_env_obs_shape_lies(c: Ctx) -> None:
    _learner_fit(c, env_id=register_shape_liar())


def register_shape_liar() -> str:
    """A registered env whose observations are (1,) while its space says (3,)."""
    import gymnasium as gym

    env_id = "S3RRShapeLiar-v0"
    if env_id not in gym.registry:
        gym.register(env_id, entry_point=ShapeLiar, max_episode_steps=20)
    return env_id


def _shape_liar_base():
    import gymnasium as gym

    class _ShapeLiar(gym.Env):
        observation_space = gym.spaces.Box(-1.0, 1.0, (3,), np.float32)
        action_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)

        def reset(self, *, seed=None, options=None):
            super().reset(seed=seed)
            return np.zeros(1, np.float32), {}

        def step(self, action):
            return np.zeros(1, np.float32), 0.0, False, False, {}

    return _ShapeLiar


ShapeLiar = _shape_liar_base()


def _relabelling_degrader(etas, relabel: Optional[float] = None, levels_none: bool = False,
                          narrow: bool = False):
    sys.path.insert(0, str(Path(__file__).parent))
    from counting_degrader import CountingDegrader

    from s3rr_gym.degraders.base import LevelResult, LevelSpec

    class Relabel(CountingDegrader):
        name = "relabel_test"

        def levels(self, demos):
            return None if levels_none else [LevelSpec(eta=e, params={"index": i}) for i, e in enumerate(etas)]

        def run_level(self, spec, demos, ctx, shared):
            result = super().run_level(spec, demos, ctx, shared)
            if narrow:  # observations one column short of the env's space
                from imitation.data.types import TrajectoryWithRew
                trajs = tuple(TrajectoryWithRew(obs=t.obs[:, :-1], acts=t.acts, infos=None, terminal=t.terminal,
                                                rews=t.rews) for t in result.trajectories)
                return LevelResult(spec=spec, trajectories=trajs, airl=result.airl, stats=result.stats)
            if relabel is not None and spec.eta == etas[0]:
                return LevelResult(spec=LevelSpec(eta=relabel, params=dict(spec.params)),
                                   trajectories=result.trajectories, airl=result.airl, stats=result.stats)
            return result

    return Relabel(etas)


def _case_degrader_relabels_eta(c: Ctx) -> None:
    _learner_fit(c, degrader=_relabelling_degrader((0.0, 1.0), relabel=0.5))


def _case_degrader_duplicate_etas(c: Ctx) -> None:
    _learner_fit(c, degrader=_relabelling_degrader((0.5, 0.5)))


def _case_degrader_level_obs_width(c: Ctx) -> None:
    _learner_fit(c, degrader=_relabelling_degrader((0.0, 1.0), narrow=True))


def _case_degrader_levels_none(c: Ctx) -> None:
    _learner_fit(c, degrader=_relabelling_degrader((0.0, 1.0), levels_none=True))


def _reward(c: Ctx):
    from s3rr_gym.run_folder import read_run

    return read_run(c.m.run).reward()


def _case_wrapper_over_normalize_observation(c: Ctx) -> None:
    import gymnasium as gym

    from s3rr_gym import LearnedRewardWrapper

    LearnedRewardWrapper(gym.wrappers.NormalizeObservation(gym.make("Pendulum-v1")), _reward(c))


def _case_vec_wrapper_over_vecnormalize(c: Ctx) -> None:
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import VecNormalize

    from s3rr_gym import LearnedRewardVecWrapper

    LearnedRewardVecWrapper(VecNormalize(make_vec_env("Pendulum-v1", n_envs=1, seed=0)), _reward(c))


def _case_checkpoint_dir_inside_output(c: Ctx) -> None:
    out = c.tmp / "out"
    cli(["fit", str(c.m.demos), "Pendulum-v1", "-o", str(out), "--checkpoint-dir", str(out / "ckpt"),
         "--config", str(_tiny_config(c))])


def _tiny_config(c: Ctx) -> Path:
    path = c.tmp / "tiny.json"
    path.write_text(json.dumps({
        "airl": {"total_timesteps": 256, "n_envs": 2, "demo_batch_size": 64, "n_disc_updates_per_round": 2,
                 "ppo": {"n_steps": 64, "batch_size": 64, "n_epochs": 1, "net_arch": [16, 16]}},
        "rollout": {"rollouts_per_level": 2},
        "regression": {"hidden_sizes": [8], "ensemble_size": 1, "iterations": 5, "n_snippets": 50,
                       "snippet_min_length": 10, "snippet_max_length": 40},
        "degrader": {"name": "noise", "levels": [0.0, 1.0]},
    }))
    return path


def _case_two_fits_race_one_checkpoint(c: Ctx) -> None:
    """Two fits with other seeds open one empty checkpoint_dir at the same moment."""
    import threading

    from s3rr_gym.phase1.checkpoint import Checkpoint

    ck = c.tmp / "shared_ckpt"
    ck.mkdir()
    barrier, errors, opened = threading.Barrier(2), [], []

    def open_one(seed: int) -> None:
        barrier.wait()
        try:
            opened.append(Checkpoint(ck, {**c.m.arguments, "seed": seed}))
        except Exception as exc:  # collected: the case re-raises the loser's error
            errors.append(exc)

    threads = [threading.Thread(target=open_one, args=(s,)) for s in (1, 2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    if errors:
        raise errors[0]
    if len(opened) == 2:
        # both ran: the second refusal is missing; is the stored fingerprint the one of both?
        Checkpoint(ck, {**c.m.arguments, "seed": 1})
        Checkpoint(ck, {**c.m.arguments, "seed": 2})


def _case_save_race_leaves_no_staging(c: Ctx) -> None:
    """The loser of two saves of one unit must leave no staging folder behind."""
    import threading

    from s3rr_gym.phase1.checkpoint import Checkpoint
    from s3rr_gym.phase1.serialize import pack

    ck = Checkpoint(c.tmp / "race", {"seed": 0})
    barrier = threading.Barrier(4)

    def save() -> None:
        barrier.wait()
        ck.save("level-000", pack({"x": np.arange(1000)}))

    threads = [threading.Thread(target=save) for _ in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    left = [p.name for p in (c.tmp / "race" / "units").iterdir() if p.name.startswith(".")]
    if left:
        raise RuntimeError(f"staging copies left behind: {left}")
    raise _Refused()  # nothing to refuse here: reaching this point is the clear outcome


class _Refused(Exception):
    """Raised by a case whose success is the absence of a problem."""


LEVELS = (0.0, 1.0)

CASES: List[Case] = [
    # code execution (6 classes)
    Case("train-run-json-module-env-id", _case_train_module_env),
    Case("train-reward-json-module-env-id", _case_train_reward_module_env),
    Case("checkpoint-unit-algorithm-module", _case_unit_algorithm_import),
    Case("checkpoint-agent-zip-pickled-data", _case_unit_agent_pickle, loads_ok=True),
    Case("checkpoint-agent-zip-pickled-pth", _case_unit_agent_pth_pickle),
    Case("demos-agent-zip-pickled-data", _case_demos_agent_pickle, loads_ok=True),
    Case("demos-vecnormalize-pkl-beside", _case_demos_vecnormalize_pickle),
    # silent acceptance of edits
    Case("run-curve-json-edited", _case_curve_edited),
    Case("run-diagnostics-json-edited", _case_diagnostics_edited),
    Case("run-config-json-edited", _case_config_edited),
    Case("checkpoint-manifest-edited", _case_checkpoint_manifest_edited),
    Case("checkpoint-unit-eta-relabelled", _case_unit_eta_relabelled),
    Case("dataset-nan-eta", _case_dataset_nan_eta),
    Case("dataset-eta-7", _case_dataset_eta_out_of_range),
    Case("dataset-inf-reference-return", _case_dataset_inf_reference),
    # wrong types in files
    Case("run-json-env-kwargs-string", _case_run_env_kwargs_string),
    Case("run-json-files-int", _case_run_files_int),
    Case("run-json-env-id-list", _case_run_env_id_list),
    Case("run-json-format-version-string", _case_run_version_string),
    Case("reward-json-ensemble-bool", _case_reward_ensemble_bool),
    # resources
    Case("reward-json-ensemble-10**9", _case_reward_ensemble_huge),
    Case("reward-json-obs-shape-10**12", _case_reward_obs_shape_huge),
    Case("demos-npy-header-10**12", _case_demos_forged_shape),
    # damaged compressed files
    Case("evaluate-dataset-npz-flipped", _case_dataset_flip_compressed),
    Case("load-demos-npz-flipped", _case_demos_flip_compressed_load),
    Case("fit-demos-npz-flipped", _case_demos_flip_compressed_fit),
    # bad numbers and shapes, before work
    Case("fit-env-kwargs-nan", _case_env_kwargs_nan),
    Case("fit-env-kwargs-inf", _case_env_kwargs_inf),
    Case("fit-max-episode-steps-0", _case_max_episode_steps_zero),
    Case("fit-max-episode-steps-string", _case_max_episode_steps_string),
    Case("fit-env-observation-shape-lies", _case_env_obs_shape_lies),
    Case("fit-degrader-relabels-eta", _case_degrader_relabels_eta),
    Case("fit-degrader-duplicate-etas", _case_degrader_duplicate_etas),
    Case("fit-degrader-levels-none", _case_degrader_levels_none),
    Case("fit-degrader-level-obs-wrong-width", _case_degrader_level_obs_width),
    Case("wrapper-over-normalize-observation", _case_wrapper_over_normalize_observation),
    Case("vec-wrapper-over-vecnormalize", _case_vec_wrapper_over_vecnormalize),
    # lost or mixed work
    Case("fit-checkpoint-dir-inside-output", _case_checkpoint_dir_inside_output),
    Case("two-fits-race-one-checkpoint-dir", _case_two_fits_race_one_checkpoint),
    Case("checkpoint-save-race-staging", _case_save_race_leaves_no_staging),
]


def classify(case: Case, ctx: Ctx) -> Dict[str, Any]:
    """Run ``case`` and name its outcome (module docstring)."""
    from s3rr_gym.errors import S3RRError

    kind, msg = "silent", ""
    try:
        case.run(ctx)
        if case.loads_ok:
            kind = "safe"
    except _Refused:
        kind = "clear"
    except CliOutcome as exc:
        lines = [ln for ln in exc.stderr.strip().splitlines() if ln.strip()]
        clean = exc.rc != 0 and "Traceback" not in exc.stderr and len(lines) >= 1 \
            and lines[-1].startswith("s3rr-gym: error:")
        kind, msg = ("clear" if clean else "raw"), exc.stderr.strip().splitlines()[-1][:300] if lines else ""
    except MemoryError as exc:
        kind, msg = "resource", f"MemoryError: {exc}"
    except S3RRError as exc:
        kind, msg = "clear", f"{type(exc).__name__}: {str(exc)[:300]}"
    except Exception as exc:
        kind, msg = "raw", f"{type(exc).__name__}: {str(exc)[:300]}"
    if ctx.sentinel.exists():
        kind = "code"
    return {"kind": kind, "message": msg}


def build_materials(root: Path) -> Materials:
    """One tiny fit with a checkpoint (Pendulum-v1, two levels), its run folder, the
    demos as .npz and a tiny SB3 agent."""
    sys.path.insert(0, str(Path(__file__).parent))
    import torch as th
    from conftest import random_demos, tiny_learner  # noqa: E402
    from counting_degrader import CountingDegrader
    from stable_baselines3 import PPO

    from s3rr_gym.demos.formats import save_npz

    root.mkdir(parents=True, exist_ok=True)
    demos = random_demos("Pendulum-v1", 2, seed=100)
    save_npz(root / "demos.npz", demos)
    result = tiny_learner(0).fit(demos, "Pendulum-v1", degrader=CountingDegrader(LEVELS),
                                 checkpoint_dir=root / "ckpt")
    from s3rr_gym.run_folder import save_run

    save_run(result, root / "run", plots=False)
    arguments = json.loads((root / "ckpt" / "manifest.json").read_text())["arguments"]
    th.manual_seed(0)
    model = PPO("MlpPolicy", "Pendulum-v1", n_steps=64, batch_size=64, policy_kwargs={"net_arch": [8]},
                device="cpu", seed=0)
    (root / "agents").mkdir()
    model.save(root / "agents" / "agent.zip")
    return Materials(root=root, run=root / "run", ckpt=root / "ckpt", demos=root / "demos.npz",
                     agent=root / "agents" / "agent.zip", arguments=arguments)


__all__ = ["CASES", "Case", "Ctx", "Materials", "build_materials", "classify", "open_run_fully",
           "open_checkpoint_fully", "same", "flip_byte", "SENTINEL_NAME"]

_ = os  # used by callers through Path
