"""The two stacks s3rr_gym supports, and the few places where they differ.

* gymnasium 0.29 / Stable-Baselines3 2.2.1 (what imitation 1.0.1 pins; a plain ``pip install``),
* gymnasium 1.x / Stable-Baselines3 2.3+ / numpy 2 (``uv pip install --override overrides.txt``,
  docs/install.md).

Both run in CI (``.ci/run``, lanes ``stable`` and ``modern``). On gymnasium >= 1.0 the MuJoCo
envs' newest version is ``-v5`` (``-v4`` still works); on 0.29 it is ``-v4``. Defaults that name
an env use :func:`default_env_id`.

Example:
    >>> default_env_id("HalfCheetah") in ("HalfCheetah-v4", "HalfCheetah-v5")
    True
    >>> env = make_env("Pendulum-v1")
    >>> env_attr(env, "spec").id
    'Pendulum-v1'
"""

from __future__ import annotations

import contextlib
import re
import sys
import threading
from typing import Any, Iterator

import gymnasium as gym

__all__ = ["GYMNASIUM_1", "MUJOCO_VERSION", "default_env_id", "env_attr", "make_env", "quiet_mujoco_compile",
           "wrapper_attr"]


def _version(text: str) -> tuple:
    return tuple(int(p) for p in re.findall(r"\d+", text)[:2])


#: True on gymnasium >= 1.0 (wrappers no longer forward attributes, -v5 MuJoCo envs exist).
GYMNASIUM_1: bool = _version(gym.__version__) >= (1, 0)
#: The MuJoCo env version the package's defaults use on the installed gymnasium.
MUJOCO_VERSION: str = "v5" if GYMNASIUM_1 else "v4"


def default_env_id(name: str = "HalfCheetah") -> str:
    """``f"{name}-v5"`` on gymnasium >= 1.0, ``f"{name}-v4"`` before (both versions of a
    MuJoCo env are accepted everywhere; this only picks defaults)."""
    return f"{name}-{MUJOCO_VERSION}"


def env_attr(env: Any, name: str, default: Any = None) -> Any:
    """Attribute ``name`` of ``env`` or of the env inside its wrappers.

    gymnasium 1.x removed the wrappers' forwarding of unknown attributes (``wrapper.foo``
    raises instead of reaching the inner env); ``get_wrapper_attr`` (gymnasium >= 0.29)
    searches the wrapper stack on both stacks."""
    getter = getattr(env, "get_wrapper_attr", None)
    if getter is not None:
        try:
            return getter(name)
        except AttributeError:
            return default
    return getattr(env, name, default)


def wrapper_attr(env: Any, name: str) -> Any:
    """Like :func:`env_attr` but raises ``AttributeError`` when no env in the stack has ``name``
    (SB3 2.9's ``DummyVecEnv.get_attr`` behaviour)."""
    getter = getattr(env, "get_wrapper_attr", None)
    return getter(name) if getter is not None else getattr(env, name)


# MuJoCo >= 3.16 prints "WARNING: compiler attribute 'settotalmass' is deprecated ..." each time
# a model that sets it is compiled, i.e. once per HalfCheetah env gymnasium makes (its
# half_cheetah.xml sets settotalmass in both -v4 and -v5). The masses are still scaled as
# before, so the physics does not change; the warning is gymnasium's to fix in its XML, and a
# quickstart makes dozens of envs. The filter drops exactly that message, and only while the
# package makes an env; any other MuJoCo warning is printed as MuJoCo prints it.
_SETTOTALMASS = "compiler attribute 'settotalmass' is deprecated"
_lock = threading.RLock()


def _forward_warning(previous: Any, message: str) -> None:
    if previous is not None:
        previous(message)
    else:  # MuJoCo's default handler prints to stderr
        print(f"WARNING: {message}", file=sys.stderr)


@contextlib.contextmanager
def quiet_mujoco_compile() -> Iterator[None]:
    """Drop MuJoCo's 'settotalmass is deprecated' warning while the block makes envs."""
    try:
        import mujoco
    except ImportError:  # no MuJoCo: nothing to filter
        yield
        return
    setter, getter = getattr(mujoco, "set_mju_user_warning", None), getattr(mujoco, "get_mju_user_warning", None)
    if setter is None or getter is None:
        yield
        return
    with _lock:
        previous = getter()

        def handler(message: str) -> None:
            if _SETTOTALMASS not in str(message):
                _forward_warning(previous, str(message))

        setter(handler)
        try:
            yield
        finally:
            setter(previous)


def make_env(env_id: str, **kwargs: Any) -> gym.Env:
    """``gymnasium.make(env_id, **kwargs)`` without MuJoCo's settotalmass warning."""
    with quiet_mujoco_compile():
        return gym.make(env_id, **kwargs)
