"""The degrader registry: the built-ins listed here, plus entry-point plugins.

* Built-ins are listed in code (:data:`BUILTINS`, ``name -> "module:Class"``), so a
  source checkout finds them without (re)installing the package. They are also
  declared in our own ``pyproject.toml`` (group ``s3rr_gym.degraders``) with the same
  values; that declaration is recognised as the built-in itself, not a clash.
* Plugins are the entry points of group ``s3rr_gym.degraders`` of other packages.
* Nothing is imported until first use (then cached): built-ins and plugins load
  through the same ``EntryPoint.load``. A plugin that fails to load, or is not a
  :class:`~s3rr_gym.degraders.base.Degrader` subclass, warns and is skipped.
* Name clashes: **a built-in name always means the built-in.** A plugin registered
  under a built-in's name is skipped (not even imported) with a ``RuntimeWarning``
  naming the plugin's entry point; pick another name for it. Between two plugins of
  the same name, the first one read wins and a warning names both.
"""

from __future__ import annotations

import importlib.metadata
import inspect
import warnings
from typing import Any, Dict, Iterable, Mapping, Optional, Tuple, Type

from s3rr_gym.degraders.base import Degrader
from s3rr_gym.errors import ConfigError, UnknownDegraderError

GROUP = "s3rr_gym.degraders"

BUILTINS: Mapping[str, str] = {
    "noise": "s3rr_gym.degraders.noise:NoiseDegrader",
    "demo_reduction": "s3rr_gym.degraders.demo_reduction:DemoReductionDegrader",
    "model_capacity": "s3rr_gym.degraders.model_capacity:ModelCapacityDegrader",
    "weight_sparsity": "s3rr_gym.degraders.weight_sparsity:WeightSparsityDegrader",
    "auto": "s3rr_gym.degraders.auto:AutoDegrader",
}
"""The built-in degraders: registered name -> ``"module:Class"`` (loaded on first use)."""

COMPOSITE = "s3rr_gym.degraders.composite:CompositeDegrader"
"""What a list of degraders becomes in :func:`resolve` (loaded on first use)."""


def _entry_point(name: str, value: str) -> importlib.metadata.EntryPoint:
    return importlib.metadata.EntryPoint(name=name, value=value, group=GROUP)


def load_reference(value: str) -> Any:
    """The object a ``"module:attr"`` reference names (as an entry point loads it)."""
    return _entry_point("reference", value).load()


class DegraderRegistry:
    """Degrader classes by name: built-ins and entry-point plugins, loaded on first use.

    Args:
        entry_points: the plugin entry points to read; ``None`` reads the installed
            ones of group ``s3rr_gym.degraders``.
        builtins: the built-ins, ``name -> "module:Class"``; ``None``: :data:`BUILTINS`
            when reading the installed entry points, none when ``entry_points`` is
            given (a registry of exactly those entry points).

    Example:
        >>> reg = DegraderRegistry()
        >>> "noise" in reg.available()
        True
        >>> import warnings
        >>> clash = DegraderRegistry([_entry_point("noise", "my_pkg:MyNoise")],
        ...                          builtins={"noise": BUILTINS["noise"]})
        >>> with warnings.catch_warnings(record=True) as caught:
        ...     warnings.simplefilter("always")
        ...     cls = clash.get_class("noise")
        >>> cls.__name__, "my_pkg:MyNoise" in str(caught[0].message)
        ('NoiseDegrader', True)
    """

    def __init__(
        self,
        entry_points: Optional[Iterable[importlib.metadata.EntryPoint]] = None,
        *,
        builtins: Optional[Mapping[str, str]] = None,
    ):
        self._entry_points = None if entry_points is None else tuple(entry_points)
        if builtins is None:
            builtins = BUILTINS if entry_points is None else {}
        self._builtins = dict(builtins)
        self._classes: Optional[Dict[str, Type[Degrader]]] = None

    def _load(self) -> Dict[str, Type[Degrader]]:
        if self._classes is not None:
            return self._classes
        eps = self._entry_points
        if eps is None:
            eps = tuple(importlib.metadata.entry_points(group=GROUP))
        builtin_eps = tuple(_entry_point(n, v) for n, v in self._builtins.items())
        plugins = []
        for ep in eps:
            if ep.name not in self._builtins:
                plugins.append(ep)
            elif ep.value != self._builtins[ep.name]:  # the same value: our own declaration
                warnings.warn(
                    f"s3rr_gym: degrader plugin {ep.name!r} ({ep.value}) has the name of a "
                    f"built-in degrader ({self._builtins[ep.name]}); the built-in is kept and "
                    "the plugin is skipped: register it under another name",
                    RuntimeWarning, stacklevel=3,
                )
        classes: Dict[str, Type[Degrader]] = {}
        origin: Dict[str, str] = {}
        for ep in builtin_eps + tuple(plugins):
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
    (a list, or names joined by ``+`` such as ``"weight_sparsity+noise"``, becomes a
    :class:`~s3rr_gym.degraders.composite.CompositeDegrader`).

    Example:
        >>> resolve("weight_sparsity+noise").sources
        ('weight_sparsity', 'noise')
    """
    if isinstance(degrader, Degrader):
        return degrader
    if isinstance(degrader, str) and "+" in degrader:
        parts = [p.strip() for p in degrader.split("+")]
        if any(not p for p in parts):
            raise UnknownDegraderError(f"degrader {degrader!r}: join registered names with '+', e.g. "
                                       f"'weight_sparsity+noise'; available: {', '.join(available())}")
        return resolve(parts)
    if isinstance(degrader, str):
        return get(degrader)
    if isinstance(degrader, (list, tuple)):
        # by reference, like the built-ins: importing the registry imports no degrader
        return load_reference(COMPOSITE)(list(degrader))
    raise UnknownDegraderError(
        f"degrader must be a registered name, a Degrader instance or a list of them, got "
        f"{type(degrader).__name__}; available: {', '.join(available())}"
    )
