"""The checks of every setting and argument a user passes, one set for the package.

Each check raises :class:`~s3rr_gym.errors.ConfigError` with one line naming the
setting, what it accepts and what it got (``'256' (a str)``); the configs
(:mod:`s3rr_gym.config`), the learner, the agents, the demos and the degraders all use
these, so a bad value reads the same wherever it is caught.

Example:
    >>> positive_int("n_envs", 4)
    4
    >>> positive_int("n_envs", "4")
    Traceback (most recent call last):
    ...
    s3rr_gym.errors.ConfigError: n_envs must be a positive int, got '4' (a str)
"""

from __future__ import annotations

import math
import numbers
import os
from pathlib import Path
from typing import Any, Iterable, Mapping, Optional, Tuple

import numpy as np
import torch as th

from s3rr_gym.errors import ConfigError, OutputExistsError


def kind_of(value: Any) -> str:
    """A bad value and its type for error messages: ``'256' (a str)``."""
    kind = type(value).__name__
    return f"{value!r} ({'an' if kind[:1].lower() in 'aeiou' else 'a'} {kind})"


def number(
    name: str,
    value: Any,
    *,
    low: Optional[float] = None,
    high: Optional[float] = None,
    low_open: bool = True,
    high_open: bool = False,
) -> None:
    """A finite real number (not a bool) within [low, high] (ends open as asked)."""
    lo = "" if low is None else (f"> {low:g}" if low_open else f">= {low:g}")
    hi = "" if high is None else (f"< {high:g}" if high_open else f"<= {high:g}")
    accepted = "a finite number" + (f" {lo}" if lo else "") + (" and" if lo and hi else "") + (f" {hi}" if hi else "")
    if not isinstance(value, numbers.Real) or isinstance(value, (bool, np.bool_)):
        raise ConfigError(f"{name} must be {accepted}, got {kind_of(value)}")
    try:
        v = float(value)
    except OverflowError:  # an int too large for a float (a hostile file's 400-digit number)
        raise ConfigError(f"{name} must be {accepted}, got an integer of {len(str(value))} digits") from None
    if not math.isfinite(v):
        raise ConfigError(f"{name} must be {accepted}, got {value!r} (inf and nan are refused)")
    if low is not None and (v <= low if low_open else v < low):
        raise ConfigError(f"{name} must be {accepted}, got {value!r}")
    if high is not None and (v >= high if high_open else v > high):
        raise ConfigError(f"{name} must be {accepted}, got {value!r}")


def positive(name: str, value: Any, *, allow_zero: bool = False) -> None:
    """A finite number > 0 (>= 0 with ``allow_zero``)."""
    number(name, value, low=0.0, low_open=not allow_zero)


def positive_int(name: str, value: Any, *, maximum: Optional[int] = None, allow_zero: bool = False) -> int:
    """A positive int (>= 0 with ``allow_zero``; numpy ints pass, bools and floats do
    not), at most ``maximum`` (a memory cap, see :mod:`s3rr_gym.config`'s ``MAX_*``);
    returned as a Python int."""
    what = "non-negative" if allow_zero else "positive"
    upto = "" if maximum is None else f" <= {maximum:,}"
    if not isinstance(value, numbers.Integral) or isinstance(value, (bool, np.bool_)) \
            or value < 0 or (value == 0 and not allow_zero):
        raise ConfigError(f"{name} must be a {what} int{upto}, got {kind_of(value)}")
    if maximum is not None and value > maximum:
        raise ConfigError(
            f"{name} must be a {what} int{upto}, got {value:,}: larger values would exhaust "
            "memory before the fit gets anywhere (caps: s3rr_gym.config.MAX_*)"
        )
    return int(value)


def boolean(name: str, value: Any) -> None:
    """``True`` or ``False`` (a string such as ``"no"`` would be silently truthy)."""
    if not isinstance(value, (bool, np.bool_)):
        raise ConfigError(f"{name} must be True or False, got {kind_of(value)}")


def choice(name: str, value: Any, choices: Tuple[str, ...]) -> None:
    """One of the strings in ``choices``."""
    if not isinstance(value, str) or value not in choices:
        raise ConfigError(f"{name} must be one of {', '.join(map(repr, choices))}; got {value!r}")


def torch_device(name: str, value: Any) -> None:
    """A torch device string such as ``"cpu"``, ``"cuda"``, ``"cuda:1"`` or ``"auto"``
    (syntax only: whether it is available is checked where a fit starts, see
    :func:`check_device_available`, so a config can be written on another machine)."""
    accepted = "a torch device string such as 'cpu', 'cuda', 'cuda:0', 'mps' or 'auto'"
    if isinstance(value, th.device):
        return
    if not isinstance(value, str):
        raise ConfigError(f"{name} must be {accepted}, got {kind_of(value)}")
    if value == "auto":
        return
    try:
        th.device(value)
    except (RuntimeError, ValueError, TypeError) as exc:
        raise ConfigError(f"{name} must be {accepted}, got {value!r}") from exc


def check_device_available(device: Any, name: str = "device") -> None:
    """Raise :class:`ConfigError` unless torch can use ``device`` on this machine.

    Args:
        device: a torch device (string or ``torch.device``); ``"auto"`` always passes.
        name: the setting's name for the message.

    Example:
        >>> check_device_available("cpu")
    """
    torch_device(name, device)
    if isinstance(device, str) and device == "auto":
        return
    dev = th.device(device)
    if dev.type == "cuda":
        if not th.cuda.is_available():
            raise ConfigError(
                f"{name}={str(device)!r} but CUDA is not available on this machine "
                "(torch.cuda.is_available() is False); use device='cpu' or 'auto'"
            )
        if dev.index is not None and dev.index >= th.cuda.device_count():
            raise ConfigError(
                f"{name}={str(device)!r} but this machine has {th.cuda.device_count()} CUDA "
                f"device(s) (cuda:0..cuda:{th.cuda.device_count() - 1}); use one of those or 'cpu'"
            )
    elif dev.type == "mps":
        if not (hasattr(th.backends, "mps") and th.backends.mps.is_available()):
            raise ConfigError(f"{name}={str(device)!r} but MPS is not available here; use 'cpu' or 'auto'")
    elif dev.type != "cpu":
        raise ConfigError(f"{name}={str(device)!r}: s3rr_gym runs on 'cpu', 'cuda' or 'mps' devices")


MAX_SEED = 2**63 - 1
"""Largest seed: torch's ``manual_seed`` and numpy's generators take 0 .. 2**63 - 1."""


def check_seed(seed: Any, name: str = "seed") -> int:
    """A seed as a Python int in 0 .. 2**63 - 1 (bools and floats refused).

    Raises:
        ConfigError: anything else, naming the accepted range.

    Example:
        >>> check_seed(3)
        3
    """
    accepted = "an int between 0 and 2**63 - 1"
    if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer)):
        raise ConfigError(f"{name} must be {accepted}, got {kind_of(seed)}")
    if not 0 <= int(seed) <= MAX_SEED:
        raise ConfigError(f"{name} must be {accepted}, got {int(seed)}")
    return int(seed)


def check_env_kwargs(env_kwargs: Any, name: str = "env_kwargs") -> dict:
    """``env_kwargs`` as a plain dict with string keys (``None`` gives ``{}``).

    Raises:
        ConfigError: not a mapping, or a key that is not a string.
    """
    if env_kwargs is None:
        return {}
    if not isinstance(env_kwargs, Mapping):
        raise ConfigError(
            f"{name} must be a mapping of gymnasium.make keyword arguments, e.g. "
            f"{{'max_episode_steps': 500}}, or None; got {kind_of(env_kwargs)}"
        )
    bad = [k for k in env_kwargs if not isinstance(k, str)]
    if bad:
        raise ConfigError(f"{name} keys must be strings (keyword names), got {bad!r}")

    def check(value: Any, where: str, depth: int = 0) -> None:
        if depth > 16:
            raise ConfigError(f"{where} is nested too deeply")
        if isinstance(value, (float, np.floating)) and not math.isfinite(float(value)):
            raise ConfigError(f"{where} must be a finite number, got {value!r} (inf and nan are refused)")
        if isinstance(value, Mapping):
            for k, v in value.items():
                check(v, f"{where}[{k!r}]", depth + 1)
        elif isinstance(value, (list, tuple)):
            for i, v in enumerate(value):
                check(v, f"{where}[{i}]", depth + 1)

    for key, value in env_kwargs.items():
        check(value, f"{name}[{key!r}]")
    if "max_episode_steps" in env_kwargs and env_kwargs["max_episode_steps"] is not None:
        steps = env_kwargs["max_episode_steps"]
        if isinstance(steps, bool) or not isinstance(steps, (int, np.integer)) or steps <= 0:
            raise ConfigError(f"{name}['max_episode_steps'] must be a positive int (or None for the env's own "
                              f"limit), got {steps!r}")
    return dict(env_kwargs)


def check_folder_path(path: Any, name: str) -> Path:
    """A folder path that is or can become a writable folder (nothing is created).

    Raises:
        ConfigError: not a ``str`` / ``os.PathLike``, an empty string, an existing
            file, a path under a file, or an unwritable parent.
    """
    if isinstance(path, bytes) or not isinstance(path, (str, os.PathLike)):
        raise ConfigError(f"{name} must be a folder path (str or os.PathLike) or None, got {kind_of(path)}")
    text = os.fspath(path)
    if isinstance(text, bytes) or not text.strip():
        raise ConfigError(f"{name} is an empty path; pass None for none, or a folder such as 'runs/ckpt'")
    folder = Path(text).expanduser()
    if folder.exists() and not folder.is_dir():
        raise ConfigError(f"{name}={text!r} is an existing file, not a folder; choose a folder path")
    parent = folder
    while not parent.exists():
        if parent.parent == parent:
            break
        parent = parent.parent
    if parent.exists() and not parent.is_dir():
        raise ConfigError(
            f"{name}={text!r} lies under {str(parent)!r}, which is a file, so the folder cannot "
            "be created; choose another path"
        )
    if parent.exists() and not os.access(parent, os.W_OK | os.X_OK):
        raise ConfigError(f"{name}={text!r}: {str(parent)!r} is not writable; choose another folder")
    return folder


def check_output_folder(path: Any) -> Path:
    """``path`` (a file to be written) as a ``Path``; raises :class:`ConfigError` when the
    folder that would hold it cannot exist because one of its parents is a file (checked
    before the work, so a long run never ends in ``File exists``)."""
    out = Path(path)
    for parent in out.parents:
        if parent.exists():
            if not parent.is_dir():
                raise ConfigError(f"{out} lies under {parent}, which is a file; choose another path")
            break
    return out


def refuse_existing(paths: Iterable[Path], *, overwrite: bool, hint: str = "pass overwrite=True") -> None:
    """The one overwrite check of the package's writers: raise
    :class:`~s3rr_gym.errors.OutputExistsError` for the first of ``paths`` that exists,
    unless ``overwrite``."""
    if overwrite:
        return
    for p in paths:
        if Path(p).exists():
            raise OutputExistsError(f"{p} already exists; {hint} to replace it, or choose another path")
