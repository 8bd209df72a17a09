"""The command line's settings: ``--config`` files (JSON / TOML) and ``key:value`` pairs."""

from __future__ import annotations

import ast
import dataclasses
import json
from pathlib import Path
from typing import Any, Dict, Mapping, Optional, Sequence

from s3rr_gym.errors import ConfigError

#: Top-level keys of a ``--config`` file.
CONFIG_KEYS = (
    "seed", "airl", "rollout", "curve", "regression", "degrader", "env_kwargs", "n_jobs",
    "executor", "torch_threads",
)



# -- small parsers -------------------------------------------------------------------------
def _literal(text: str) -> Any:
    try:
        return ast.literal_eval(text)
    except (ValueError, SyntaxError):
        low = text.lower()
        if low in ("true", "false"):
            return low == "true"
        if low in ("none", "null"):
            return None
        return text


def parse_pairs(pairs: Optional[Sequence[str]], what: str) -> Dict[str, Any]:
    """rl-zoo style ``key:value`` pairs → dict (values as Python literals when they parse).

    Example:
        >>> parse_pairs(["n_steps:256", "use_sde:True", "policy_kwargs:dict(log_std_init=-2)"], "x")
        {'n_steps': 256, 'use_sde': True, 'policy_kwargs': {'log_std_init': -2}}
    """
    out: Dict[str, Any] = {}
    for pair in pairs or ():
        key, sep, value = pair.partition(":")
        if not sep or not key:
            raise ConfigError(f"{what} must be key:value pairs, got {pair!r}")
        if value.startswith("dict(") and value.endswith(")"):
            try:
                tree = ast.parse(value, mode="eval").body
                out[key] = {kw.arg: ast.literal_eval(kw.value) for kw in tree.keywords}  # type: ignore[attr-defined]
                continue
            except (ValueError, SyntaxError, AttributeError) as exc:
                raise ConfigError(f"cannot parse {what} {pair!r}: {exc}") from exc
        out[key] = _literal(value)
    return out


def _read_structured(path: Path) -> Dict[str, Any]:
    if not path.is_file():
        raise ConfigError(f"config file {str(path)!r} does not exist")
    text = path.read_text()
    if path.suffix.lower() == ".toml":
        try:
            import tomllib  # Python >= 3.11
        except ImportError:  # pragma: no cover - Python 3.10
            try:
                import tomli as tomllib  # type: ignore[no-redef]
            except ImportError as exc:
                raise ConfigError("TOML config files need Python >= 3.11 or `pip install tomli`") from exc
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise ConfigError(f"{path} is not valid TOML: {exc}") from exc
    else:
        try:
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            raise ConfigError(f"{path} is not valid JSON: {exc}") from exc
    if not isinstance(data, dict):
        raise ConfigError(f"{path} must hold a table/object of settings, got {type(data).__name__}")
    return data


def build_config(cls: type, values: Any, where: str) -> Any:
    """A config dataclass from a mapping; unknown keys name the valid ones."""
    from s3rr_gym.config import AIRLConfig, PPOConfig

    if isinstance(values, cls):
        return values
    if not isinstance(values, Mapping):
        raise ConfigError(f"{where} must be a table/object, got {type(values).__name__}")
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(values) - names)
    if unknown:
        raise ConfigError(f"unknown setting(s) {unknown} in {where}; valid: {', '.join(sorted(names))}")
    kwargs = dict(values)
    if cls is AIRLConfig and "ppo" in kwargs:
        kwargs["ppo"] = build_config(PPOConfig, kwargs["ppo"], f"{where}.ppo")
    try:
        return cls(**kwargs)
    except TypeError as exc:
        raise ConfigError(f"bad {where} settings: {exc}") from exc


def load_config(path: Optional[str]) -> Dict[str, Any]:
    """Read a ``--config`` file (JSON, or TOML by extension) into plain sections.

    Top-level keys: ``seed``, ``airl`` (with a nested ``ppo``), ``rollout``,
    ``curve``, ``regression`` (each holding fields of the config class of the same
    name), ``degrader`` (a name, or ``{"name": ..., <constructor arguments>}``),
    ``env_kwargs``, ``n_jobs``, ``executor``, ``torch_threads``.

    Raises:
        ConfigError: missing / unparsable file, unknown keys.
    """
    if path is None:
        return {}
    data = _read_structured(Path(path))
    unknown = sorted(set(data) - set(CONFIG_KEYS))
    if unknown:
        raise ConfigError(f"unknown key(s) {unknown} in {path}; valid: {', '.join(CONFIG_KEYS)}")
    return data
