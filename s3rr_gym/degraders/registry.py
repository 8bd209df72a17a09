"""The degrader registry: entry-point group ``s3rr_gym.degraders``.

Built-ins are declared in our own ``pyproject.toml`` under the same group, so they
load through the same path as third-party plugins. Entry points are read lazily on
first use and cached; a plugin that fails to load warns and is skipped; a duplicate
name warns and the first one wins.
"""

from __future__ import annotations

import importlib.metadata
import inspect
import warnings
from typing import Any, Dict, Iterable, Mapping, Optional, Tuple, Type

from s3rr_gym.degraders.base import Degrader
from s3rr_gym.errors import ConfigError, UnknownDegraderError

GROUP = "s3rr_gym.degraders"


class DegraderRegistry:
    """Degrader classes by name, loaded from entry points on first use.

    Args:
        entry_points: the entry points to read; ``None`` reads the installed ones
            of group ``s3rr_gym.degraders``.

    Example:
        >>> reg = DegraderRegistry()
        >>> "noise" in reg.available()
        True
    """

    def __init__(self, entry_points: Optional[Iterable[importlib.metadata.EntryPoint]] = None):
        self._entry_points = None if entry_points is None else tuple(entry_points)
        self._classes: Optional[Dict[str, Type[Degrader]]] = None

    def _load(self) -> Dict[str, Type[Degrader]]:
        if self._classes is not None:
            return self._classes
        eps = self._entry_points
        if eps is None:
            eps = tuple(importlib.metadata.entry_points(group=GROUP))
        classes: Dict[str, Type[Degrader]] = {}
        origin: Dict[str, str] = {}
        for ep in eps:
            try:
                cls = ep.load()
            except Exception as exc:  # a broken plugin must not break the package
                warnings.warn(
                    f"s3rr_gym: degrader plugin {ep.name!r} ({ep.value}) failed to load "
                    f"and is skipped: {type(exc).__name__}: {exc}",
                    RuntimeWarning, stacklevel=2,
                )
                continue
            if not (isinstance(cls, type) and issubclass(cls, Degrader)):
                warnings.warn(
                    f"s3rr_gym: degrader plugin {ep.name!r} ({ep.value}) is not a Degrader "
                    "subclass and is skipped", RuntimeWarning, stacklevel=2,
                )
                continue
            if ep.name in classes:
                if classes[ep.name] is not cls:
                    warnings.warn(
                        f"s3rr_gym: degrader name {ep.name!r} is registered twice "
                        f"({origin[ep.name]} and {ep.value}); keeping {origin[ep.name]}",
                        RuntimeWarning, stacklevel=2,
                    )
                continue
            classes[ep.name] = cls
            origin[ep.name] = ep.value
        self._classes = classes
        return classes

    def available(self) -> Tuple[str, ...]:
        """The registered names, sorted."""
        return tuple(sorted(self._load()))

    def describe(self) -> Dict[str, str]:
        """Name → one-line description."""
        return {n: c.description for n, c in sorted(self._load().items())}

    def get_class(self, name: str) -> Type[Degrader]:
        classes = self._load()
        if not isinstance(name, str) or name not in classes:
            raise UnknownDegraderError(
                f"unknown degrader {name!r}; available: {', '.join(sorted(classes)) or 'none'}"
            )
        return classes[name]

    def get(self, name: str, **kwargs: Any) -> Degrader:
        """An instance of the degrader registered as ``name``.

        Raises:
            UnknownDegraderError: no degrader of that name (the message lists them).
            ConfigError: a setting the degrader does not take (the message lists the
                ones it does), or a bad value of one (raised by the degrader).
        """
        cls = self.get_class(name)
        _check_settings(name, cls, kwargs)
        return cls(**kwargs)

    def clear_cache(self) -> None:
        """Forget loaded classes (re-read entry points on next use)."""
        self._classes = None


def _check_settings(name: str, cls: Type[Degrader], kwargs: Mapping[str, Any]) -> None:
    """Refuse settings ``cls.__init__`` does not take, with the ones it does (calling
    it would raise a bare ``TypeError: unexpected keyword argument``)."""
    try:
        params = inspect.signature(cls.__init__).parameters
    except (TypeError, ValueError):  # no introspectable signature: let the class decide
        return
    if any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params.values()):
        return
    valid = [n for n, p in params.items() if n != "self" and p.kind in (
        inspect.Parameter.KEYWORD_ONLY, inspect.Parameter.POSITIONAL_OR_KEYWORD)]
    unknown = sorted(set(kwargs) - set(valid))
    if unknown:
        raise ConfigError(
            f"degrader {name!r} has no setting(s) {', '.join(map(repr, unknown))}; valid: "
            f"{', '.join(valid) or 'none'}"
        )


_default = DegraderRegistry()


def available() -> Tuple[str, ...]:
    """Names of the installed degraders."""
    return _default.available()


def describe() -> Dict[str, str]:
    """Name → one-line description of the installed degraders."""
    return _default.describe()


def get(name: str, **kwargs: Any) -> Degrader:
    """An instance of the installed degrader ``name``; unknown names list the choices."""
    return _default.get(name, **kwargs)


def resolve(degrader: Any) -> Degrader:
    """A name, a :class:`Degrader` instance, or a list of them → a degrader instance
    (a list becomes a :class:`~s3rr_gym.degraders.composite.CompositeDegrader`)."""
    if isinstance(degrader, Degrader):
        return degrader
    if isinstance(degrader, str):
        return get(degrader)
    if isinstance(degrader, (list, tuple)):
        from s3rr_gym.degraders.composite import CompositeDegrader  # loaded on first use only

        return CompositeDegrader(list(degrader))
    raise UnknownDegraderError(
        f"degrader must be a registered name, a Degrader instance or a list of them, got "
        f"{type(degrader).__name__}; available: {', '.join(available())}"
    )
