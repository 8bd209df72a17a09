"""Checks of values read from files others may send (run folders, checkpoints, demos).

A file's digest proves integrity (the bytes are those its writer hashed), not
authenticity (anyone can recompute it), so every value read from a file is also
checked here before anything is built from it (``docs/security.md``):

* :func:`file_env_id`: an env id from a file is a string (and, to be made, a plain
  registered-style id, never ``"module:Env"``, which would make ``gymnasium`` import
  that module);
* :func:`registered_env_id`: an env id from a file that is about to be made must be
  registered already (nothing is imported to find it);
* :func:`file_int`, :func:`file_number`, :func:`file_str`: bounded, typed fields;
* :func:`damaged`: the one message for a file that cannot be parsed;
* :func:`sha256_file`: the digest a manifest records.

This module imports nothing of the package but its errors, so every module may use it.

Example:
    >>> file_env_id("Pendulum-v1", "run.json")
    'Pendulum-v1'
    >>> registered_env_id("evil:Pendulum-v1", "run.json")  # doctest: +IGNORE_EXCEPTION_DETAIL
    Traceback (most recent call last):
    UnknownEnvironmentError: run.json names the env 'evil:Pendulum-v1' ...
"""

from __future__ import annotations

import hashlib
import math
import re
from pathlib import Path
from typing import Any, Optional

from s3rr_gym.errors import ArtifactError, ConfigError, SpaceMismatchError, UnknownEnvironmentError

#: What an env id read from a file may look like: gymnasium's ``[namespace/]name[-vN]``.
_ENV_ID = re.compile(r"^(?:[A-Za-z0-9_.\-]+/)?[A-Za-z0-9_.\-]+$")
MAX_ENV_ID = 200


def file_env_id(value: Any, where: str, *, flag: str = "--env", plain: bool = True) -> Optional[str]:
    """``value`` when it is ``None`` or a plain env id; refuses ``"module:Env"``.

    Args:
        plain: refuse ids with a module part (``False``: only the type and length are
            checked, for an id that is recorded but not made, e.g. when a run is opened).

    Raises:
        ArtifactError: not a string, too long, or (``plain``) an id with a module part
            (opening a file must never import code; the user may pass such an id
            themselves).
    """
    if value is None:
        return None
    if not isinstance(value, str) or len(value) > MAX_ENV_ID:
        raise ArtifactError(f"{where}: env_id must be a string of at most {MAX_ENV_ID} characters, got "
                            f"{type(value).__name__} {str(value)[:60]!r}")
    if plain and not _ENV_ID.fullmatch(value):
        raise ArtifactError(
            f"{where} names the env {value[:80]!r}, which is not a registered-style id ([namespace/]Name-vN): an id "
            f"with a module part would import that module, and ids read from a file never do; pass the env "
            f"yourself ({flag} module:Env-vN) if you trust that module")
    return value


def registered_env_id(env_id: str, where: str, *, flag: str = "--env") -> str:
    """``env_id`` (read from ``where``) when gymnasium has it registered already.

    Raises:
        UnknownEnvironmentError: it is not registered (nothing is imported to find it).
    """
    import gymnasium as gym

    try:
        file_env_id(env_id, where, flag=flag)
    except ArtifactError as exc:
        raise UnknownEnvironmentError(str(exc)) from exc
    if env_id not in gym.registry:
        raise UnknownEnvironmentError(
            f"{where} names the env {env_id!r}, which is not registered in this Python; import the package that "
            f"registers it first, or pass the env yourself ({flag} ...)")
    return env_id


def file_int(value: Any, name: str, where: str, *, low: int, high: int) -> int:
    """An int field of a file within ``[low, high]`` (a bool is not an int)."""
    if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
        raise ArtifactError(f"{where}: {name} must be an int between {low:,} and {high:,}, got {str(value)[:60]}")
    return int(value)


def file_number(value: Any, name: str, where: str, *, allow_none: bool = False) -> Optional[float]:
    """A finite number field of a file (``None`` when allowed)."""
    if value is None and allow_none:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ArtifactError(f"{where}: {name} must be a finite number, got {str(value)[:60]}")
    return float(value)


def file_str(value: Any, name: str, where: str, *, allow_none: bool = False, limit: int = 10_000) -> Optional[str]:
    """A string field of a file of at most ``limit`` characters."""
    if value is None and allow_none:
        return None
    if not isinstance(value, str) or len(value) > limit:
        raise ArtifactError(f"{where}: {name} must be a string of at most {limit:,} characters, got "
                            f"{type(value).__name__}")
    return value


def damaged(path: Any, exc: BaseException, what: str = "file") -> ArtifactError:
    """The error for a file that cannot be parsed: says "damaged" and names it."""
    return ArtifactError(f"{path} is damaged: not a readable {what} ({type(exc).__name__}: {str(exc)[:160]})")


def sha256_bytes(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def sha256_file(path: Path, chunk: int = 1 << 20) -> str:
    """SHA-256 of a file, read in chunks."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(chunk), b""):
            h.update(block)
    return h.hexdigest()


def check_raw_observations(env: Any, *, allow: bool, what: str) -> None:
    """Refuse a learned-reward wrapper over an observation-normalising wrapper
    (gymnasium's ``NormalizeObservation``, SB3's ``VecNormalize`` with ``norm_obs``):
    the reward was fitted on raw observations, and would score normalised ones
    without a word. Put the normaliser outside the reward wrapper.

    Args:
        env: the env or VecEnv about to be wrapped.
        allow: the caller's documented opt-out (``allow_normalized_observations``).
        what: the wrapper's name, for the message.

    Raises:
        SpaceMismatchError: a normaliser sits inside.
    """
    if not isinstance(allow, bool):
        raise ConfigError(f"allow_normalized_observations must be True or False, got {allow!r}")
    if allow:
        return
    import gymnasium as gym
    from stable_baselines3.common.vec_env import VecEnvWrapper, VecNormalize

    seen, layer = 0, env
    while layer is not None and seen < 1000:
        seen += 1
        if isinstance(layer, gym.wrappers.NormalizeObservation) or (
                isinstance(layer, VecNormalize) and getattr(layer, "norm_obs", False)):
            raise SpaceMismatchError(
                f"{what} wraps a {type(layer).__name__}, so the learned reward (fitted on raw observations) "
                "would score normalised ones; put the normaliser outside: e.g. "
                f"VecNormalize({what}(venv, reward)) or NormalizeObservation({what}(env, reward)); "
                "pass allow_normalized_observations=True if the reward was fitted on such observations")
        if isinstance(layer, VecEnvWrapper):
            layer = layer.venv
        elif isinstance(layer, gym.Wrapper):
            layer = layer.env
        else:
            layer = None
