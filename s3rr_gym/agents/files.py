"""Agent files: the SB3 ``.zip`` with ``<name>.policy.json`` and the ``VecNormalize``
statistics as ``<name>.vecnormalize.npz`` beside it, written atomically and read back
without unpickling (:mod:`s3rr_gym.sb3_io`); rl-zoo's pickled layout only with
``trust_pickle=True``. Also the one JSON writer of the agents' reports.
"""

from __future__ import annotations

import json
import os
import pickle
import zipfile
import zlib
from pathlib import Path
from typing import Any, Dict, Mapping, Optional, Tuple, Union

import gymnasium as gym
import numpy as np
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.running_mean_std import RunningMeanStd
from stable_baselines3.common.vec_env import VecNormalize

from s3rr_gym import sb3_io
from s3rr_gym._compat import make_env
from s3rr_gym._util import atomic_write, jsonable
from s3rr_gym._validate import check_output_folder, refuse_existing
from s3rr_gym.agents.settings import ALGOS
from s3rr_gym.errors import ArtifactError, ConfigError, S3RRError, SpaceMismatchError
from s3rr_gym.logs import get_logger

log = get_logger("agents")

PathLike = Union[str, os.PathLike]

def check_agent_spaces(model: BaseAlgorithm, env_id: str, env_kwargs: Optional[Mapping[str, Any]] = None,
                       *, where: Any = "the agent") -> None:
    """Raise :class:`SpaceMismatchError` unless ``model`` fits the env's spaces."""
    env = make_env(env_id, **dict(env_kwargs or {}))
    try:
        for what, mine, theirs in (("observation", env.observation_space, model.observation_space),
                                   ("action", env.action_space, model.action_space)):
            if getattr(mine, "shape", None) != getattr(theirs, "shape", None):
                raise SpaceMismatchError(
                    f"{where} expects {what}s of shape {theirs.shape} but the env's "
                    f"{what} space has shape {mine.shape}"
                )
    finally:
        env.close()


_POLICY_MODULES = {
    "stable_baselines3.sac.policies": "sac",
    "stable_baselines3.td3.policies": "td3",
    "stable_baselines3.common.policies": "ppo",
    "stable_baselines3.ppo.policies": "ppo",
}


def agent_files(path: PathLike) -> Tuple[Path, Path, Path]:
    """(agent ``.zip``, ``<name>.vecnormalize.npz``, ``<name>.eval.json``) of ``path``
    (``.zip`` appended when missing)."""
    out = Path(path)
    if out.suffix != ".zip":
        out = out.with_name(out.name + ".zip")
    stem = out.name[:-4]
    return out, out.with_name(stem + ".vecnormalize.npz"), out.with_name(stem + ".eval.json")


def _settings_file(agent: Path) -> Path:
    """``<name>.policy.json``: the algorithm and policy settings as plain JSON, so the
    zip loads without unpickling (:mod:`s3rr_gym.sb3_io`)."""
    return agent.with_name(agent.name[:-4] + ".policy.json") if agent.name.endswith(".zip") else \
        agent.with_name(agent.name + ".policy.json")


def _read_zip(path: PathLike) -> bytes:
    p = Path(path)
    if not p.is_file():
        raise ArtifactError(f"no agent checkpoint at {p}")
    if p.stat().st_size > sb3_io.MAX_ZIP_BYTES:
        raise ArtifactError(f"{p} is {p.stat().st_size:,} bytes: more than an SB3 agent (refused)")
    return p.read_bytes()


def detect_algo(path: PathLike) -> str:
    """The algorithm of an SB3 ``.zip`` from its policy class (PPO for A2C files too:
    they share the policy, which is all a rollout needs).

    Raises:
        ArtifactError: a missing, damaged or foreign file, an unknown policy class.
    """
    data = sb3_io.read_zip_data(_read_zip(path), str(path))
    module = str((data.get("policy_class") or {}).get("__module__", ""))
    if module not in _POLICY_MODULES:
        raise ArtifactError(
            f"cannot tell the algorithm of {path} (policy module {module[:80] or 'unknown'!r}); "
            f"pass algo= one of {sorted(ALGOS)}"
        )
    return _POLICY_MODULES[module]


def vecnormalize_path(agent: PathLike, *, trust_pickle: bool = False) -> Optional[Path]:
    """The VecNormalize statistics saved with an agent, if any: ``<name>.vecnormalize.npz``
    beside it (what s3rr-gym writes); with ``trust_pickle`` also SB3 / rl-zoo pickles
    (``<name>.vecnormalize.pkl``, ``vecnormalize.pkl`` beside it or in ``<name>/``)."""
    p = Path(agent)
    stem = p.name[:-4] if p.name.endswith(".zip") else p.name
    cands = [p.with_name(stem + ".vecnormalize.npz")]
    if trust_pickle:
        cands += [p.with_name(stem + ".vecnormalize.pkl"), p.parent / "vecnormalize.pkl",
                  p.parent / stem / "vecnormalize.pkl"]
    for cand in cands:
        if cand.is_file():
            return cand
    return None


def _pickled_vecnormalize(agent: Path) -> Optional[Path]:
    stem = agent.name[:-4] if agent.name.endswith(".zip") else agent.name
    for cand in (agent.with_name(stem + ".vecnormalize.pkl"), agent.parent / "vecnormalize.pkl",
                 agent.parent / stem / "vecnormalize.pkl"):
        if cand.is_file():
            return cand
    return None


def load_agent(path: PathLike, *, algo: Optional[str] = None, observation_space: Optional[gym.Space] = None,
               action_space: Optional[gym.Space] = None, trust_pickle: bool = False,
               ) -> Tuple[BaseAlgorithm, Optional[Any]]:
    """Load an SB3 agent (and its VecNormalize statistics, when saved beside it).

    Nothing is unpickled by default (:mod:`s3rr_gym.sb3_io`): the policy settings come
    from ``<name>.policy.json`` (written by :func:`save_agent`) or from the zip's own
    JSON, the spaces from the arguments (the env's), the statistics from
    ``<name>.vecnormalize.npz``. An agent saved elsewhere whose settings exist only
    pickled (rl-zoo's, with a ``vecnormalize.pkl``) needs ``trust_pickle=True``: use it
    only for files you made or trust.

    Raises:
        ArtifactError: missing, damaged or foreign file, or one that needs
            ``trust_pickle`` (the message says so).
        ConfigError: an unknown ``algo``.
    """
    path = Path(path)
    blob = _read_zip(path)
    name = (algo or detect_algo(path)).lower()
    if name not in ALGOS:
        raise ConfigError(f"unknown algo {algo!r}; choose from {sorted(ALGOS)}")
    policy_kwargs: Any = sb3_io._MISSING
    schedules = None
    settings = _settings_file(path)
    if settings.is_file() and not trust_pickle:
        try:
            doc = json.loads(settings.read_text())
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise ArtifactError(f"{settings} is damaged: not valid JSON ({exc})") from exc
        if not isinstance(doc, dict):
            raise ArtifactError(f"{settings} must hold a JSON object")
        if doc.get("policy_kwargs") is not None:
            policy_kwargs = sb3_io.kwargs_from_plain(doc["policy_kwargs"], str(settings))
        schedules = doc.get("schedules") if isinstance(doc.get("schedules"), dict) else None
    model = sb3_io.load_model(blob, ALGOS[name], where=str(path), observation_space=observation_space,
                              action_space=action_space, policy_kwargs=policy_kwargs, schedules=schedules,
                              trust_pickle=trust_pickle)
    vecnorm = None
    stats = vecnormalize_path(path, trust_pickle=trust_pickle)
    if stats is None and not trust_pickle and _pickled_vecnormalize(path) is not None:
        raise ArtifactError(
            f"{_pickled_vecnormalize(path)} lies beside {path}: VecNormalize statistics stored as a pickle, which "
            "s3rr_gym does not unpickle; if you trust the file pass trust_pickle=True (--trust-pickle), or save "
            "the statistics as <name>.vecnormalize.npz (obs_mean, obs_var)")
    if stats is not None:
        vecnorm = _read_vecnormalize(stats)
        log.info("using observation normalisation from %s", stats)
    return model, vecnorm


class SavedNormalization:
    """VecNormalize's statistics without its env (what ``.vecnormalize.npz`` holds):
    ``obs_rms`` / ``ret_rms`` (SB3 ``RunningMeanStd``), ``clip_obs``, ``clip_reward``,
    ``epsilon``, ``gamma``, ``norm_obs``, ``norm_reward``."""

    def __init__(self, **fields: Any):
        self.__dict__.update(fields)


_VECNORM_SCALARS = ("clip_obs", "clip_reward", "epsilon", "gamma")


def _write_vecnormalize(vecnorm: Any, path: Path) -> None:
    arrays = {
        "obs_mean": np.asarray(vecnorm.obs_rms.mean, np.float64), "obs_var": np.asarray(vecnorm.obs_rms.var, np.float64),
        "obs_count": np.float64(vecnorm.obs_rms.count), "ret_mean": np.asarray(vecnorm.ret_rms.mean, np.float64),
        "ret_var": np.asarray(vecnorm.ret_rms.var, np.float64), "ret_count": np.float64(vecnorm.ret_rms.count),
        "norm_obs": np.bool_(vecnorm.norm_obs), "norm_reward": np.bool_(vecnorm.norm_reward),
        **{k: np.float64(getattr(vecnorm, k)) for k in _VECNORM_SCALARS},
    }
    with open(path, "wb") as f:
        np.savez(f, **arrays)


def _read_vecnormalize(path: Path) -> Any:
    """The statistics of ``path``: an ``.npz`` (no pickle), or, only where the caller
    opted in with ``trust_pickle``, SB3's own pickle."""
    if path.suffix == ".pkl":  # reached only with trust_pickle
        try:
            with open(path, "rb") as f:
                obj = pickle.load(f)
        except Exception as exc:
            raise ArtifactError(f"cannot read VecNormalize statistics {path}: {exc}") from exc
        if not isinstance(obj, VecNormalize):
            raise ArtifactError(f"{path}: expected a VecNormalize object, got {type(obj).__name__}")
        return obj
    try:
        with np.load(path, allow_pickle=False) as z:
            a = {k: z[k] for k in z.files}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile, zlib.error) as exc:
        raise ArtifactError(f"{path} is damaged: not a readable .npz ({type(exc).__name__}: {exc})") from exc
    try:
        mean, var = np.asarray(a["obs_mean"], np.float64), np.asarray(a["obs_var"], np.float64)
        fields: Dict[str, Any] = {k: float(a[k]) for k in _VECNORM_SCALARS if k in a}
        fields.setdefault("clip_obs", 10.0), fields.setdefault("clip_reward", 10.0)
        fields.setdefault("epsilon", 1e-8), fields.setdefault("gamma", 0.99)
        obs_rms = RunningMeanStd(shape=mean.shape)
        obs_rms.mean, obs_rms.var, obs_rms.count = mean, var, float(a.get("obs_count", 1.0))
        ret_rms = RunningMeanStd(shape=())
        if "ret_mean" in a:
            ret_rms.mean, ret_rms.var = np.asarray(a["ret_mean"], np.float64), np.asarray(a["ret_var"], np.float64)
            ret_rms.count = float(a["ret_count"])
    except (KeyError, TypeError, ValueError) as exc:
        raise ArtifactError(f"{path} is not VecNormalize statistics (needs obs_mean, obs_var): {exc}") from exc
    if mean.shape != var.shape or not (np.all(np.isfinite(mean)) and np.all(np.isfinite(var)) and np.all(var >= 0)) \
            or not all(np.isfinite(v) for v in fields.values()):
        raise ArtifactError(f"{path}: the statistics must be finite, obs_var >= 0 and of one shape "
                            f"(obs_mean {mean.shape}, obs_var {var.shape})")
    return SavedNormalization(obs_rms=obs_rms, ret_rms=ret_rms, norm_obs=bool(a.get("norm_obs", True)),
                              norm_reward=bool(a.get("norm_reward", False)), **fields)


def check_agent_target(path: PathLike, *, overwrite: bool, hint: str = "pass overwrite=True") -> Path:
    """The ``.zip`` path :func:`save_agent` would write; raises :class:`OutputExistsError`
    when it (or its statistics / evaluation file) exists and ``overwrite`` is False, and
    :class:`ConfigError` when its folder lies under a file. Call it before training so a
    long run never ends in a refusal."""
    out, stats, evaluation = agent_files(check_output_folder(path))
    refuse_existing((out, stats, evaluation), overwrite=overwrite, hint=hint)
    return out


def save_agent(model: BaseAlgorithm, vecnorm: Optional[VecNormalize], path: PathLike, *,
               overwrite: bool = False) -> Path:
    """Save ``model`` as ``path`` (``.zip``), its algorithm and policy settings as
    ``<name>.policy.json`` and its VecNormalize statistics as ``<name>.vecnormalize.npz``
    beside it (so :func:`load_agent` unpickles nothing), each file through a temporary
    one and a rename.

    Raises:
        OutputExistsError: a file exists and ``overwrite`` is False.
    """
    out = check_agent_target(path, overwrite=overwrite)
    _, stats, _ = agent_files(out)
    try:
        plain_kwargs = sb3_io.plain_kwargs(dict(model.policy_kwargs))
    except S3RRError as exc:  # a class outside the table: loading it back will need trust_pickle
        log.warning("%s: %s; loading this agent will need trust_pickle=True", out, exc)
        plain_kwargs = None
    try:
        algorithm = sb3_io.algorithm_name(model)
    except S3RRError:
        algorithm = None
    settings = {
        "algorithm": algorithm,
        "policy_kwargs": plain_kwargs,
        "schedules": {k: float(getattr(model, k)(1.0)) for k in ("lr_schedule", "clip_range")
                      if callable(getattr(model, k, None))},
    }
    atomic_write(out, lambda p: model.save(str(p)))
    atomic_write(_settings_file(out), lambda p: p.write_text(json.dumps(settings, indent=2)))
    if vecnorm is not None:
        atomic_write(stats, lambda p: _write_vecnormalize(vecnorm, p))
    elif stats.exists():  # overwrite: statistics of an earlier agent must not stay beside this one
        stats.unlink()
    return out


def write_json(path: PathLike, data: Any, *, overwrite: bool = True) -> Path:
    """Write JSON (NaN / inf as ``null``) through a temporary file and a rename."""
    out = check_output_folder(path)
    refuse_existing((out,), overwrite=overwrite)
    atomic_write(out, json.dumps(jsonable(data), indent=2).encode())
    return out
