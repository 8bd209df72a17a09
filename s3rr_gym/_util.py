"""Small helpers shared across the package, each written once.

* :func:`atomic_write` / :func:`fsync_dir`: files a reader sees whole or not at all;
* :func:`jsonable`: settings, diagnostics and reports as plain JSON (one policy:
  NaN / inf become ``None``, numpy values become Python ones, unknown objects their
  ``repr``);
* :data:`ProgressFn`: the progress callback every phase accepts;
* :func:`preserved_global_rng`: restore Python's, numpy's and torch's global RNGs;
* :func:`torch_threads`: run a block with a given number of torch threads;
* :func:`package_version`: the installed version, without importing the package.

This module imports nothing of the package, so every other module may use it.
"""

from __future__ import annotations

import dataclasses
import importlib.metadata
import json
import math
import os
import random
import tempfile
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Callable, Iterator, Mapping, Optional, Union

import numpy as np
import torch as th

DISTRIBUTION = "s3rr-gym"
"""The name of the distribution that installs the package."""

ProgressFn = Callable[[str, int, int], None]
"""``progress(label, done, total)``: reports progress of the running piece of work."""


def package_version() -> str:
    """The installed ``s3rr-gym`` version (``"0+unknown"`` when it is not installed).

    Example:
        >>> package_version() == importlib.metadata.version("s3rr-gym")
        True
    """
    try:
        return importlib.metadata.version(DISTRIBUTION)
    except importlib.metadata.PackageNotFoundError:
        return "0+unknown"


def jsonable(x: Any) -> Any:
    """A plain JSON rendering of settings, diagnostics and reports.

    Mappings get ``str`` keys (order kept), tuples become lists, dataclasses their
    fields, numpy / torch values Python numbers and lists, paths strings; NaN and
    inf become ``None`` (JSON has no NaN) and any other object its ``repr``.

    Example:
        >>> jsonable({"a": np.float32(0.5), 1: (np.int64(2), float("nan")), "p": Path("x")})
        {'a': 0.5, '1': [2, None], 'p': 'x'}
    """
    if dataclasses.is_dataclass(x) and not isinstance(x, type):
        return jsonable(dataclasses.asdict(x))
    if isinstance(x, Mapping):
        return {str(k): jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [jsonable(v) for v in x]
    if isinstance(x, th.Tensor):
        return jsonable(x.detach().cpu().numpy())
    if isinstance(x, np.ndarray):
        return jsonable(x.tolist())
    if isinstance(x, np.generic):
        return jsonable(x.item())
    if isinstance(x, float):
        return x if math.isfinite(x) else None
    if x is None or isinstance(x, (bool, int, str)):
        return x
    if isinstance(x, os.PathLike):
        return os.fspath(x)
    return repr(x)


@contextmanager
def preserved_global_rng() -> Iterator[None]:
    """Restore Python's, numpy's and torch's (CPU) global RNG states afterwards
    (SB3 reseeds all three when it builds or loads a model).

    Example:
        >>> before = np.random.get_state()[1][0]
        >>> with preserved_global_rng():
        ...     np.random.seed(123)
        >>> bool(np.random.get_state()[1][0] == before)
        True
    """
    py_state, np_state = random.getstate(), np.random.get_state()
    with th.random.fork_rng(devices=[]):
        try:
            yield
        finally:
            random.setstate(py_state)
            np.random.set_state(np_state)


@contextmanager
def torch_threads(n: Optional[int]) -> Iterator[None]:
    """Run the block with ``n`` torch threads, then restore the count (``None``: as is).

    Example:
        >>> before = th.get_num_threads()
        >>> with torch_threads(1):
        ...     th.get_num_threads()
        1
        >>> th.get_num_threads() == before
        True
    """
    if n is None:
        yield
        return
    before = th.get_num_threads()
    th.set_num_threads(int(n))
    try:
        yield
    finally:
        th.set_num_threads(before)


def fsync_path(path: Path) -> None:
    """Flush a file or a directory entry to disk (best effort; some filesystems refuse)."""
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def fsync_dir(path: Path) -> None:
    """Flush a directory entry to disk (best effort; some filesystems refuse)."""
    fsync_path(path)


def _umask() -> int:
    """The process's umask: from ``/proc/self/status`` where Linux gives it, else read by
    setting it and putting it back (set to 0o077 meanwhile, so a file another thread
    creates in that instant is private, never more open than the caller asked)."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    mask = os.umask(0o077)
    os.umask(mask)
    return mask


def default_mode(tmp: Union[str, Path], *, folder: bool = False) -> None:
    """Give a temporary file or folder the permissions ``open`` / ``mkdir`` would have
    given it (``tempfile`` makes them private to the owner: 0600 / 0700), so a run
    folder renamed into place is as readable as any other file its user writes (a shared
    run folder on a group-readable disk stays readable)."""
    os.chmod(tmp, (0o777 if folder else 0o666) & ~_umask())


def write_temp(path: Path, data: bytes) -> str:
    """``data`` written and synced to a new hidden temporary file beside ``path``; its name
    (the caller renames or links it into place, and removes it on failure)."""
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.tmp-")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        default_mode(tmp)
    except BaseException:
        os.unlink(tmp)
        raise
    return tmp


def atomic_write(path: Path, data: Union[bytes, Callable[[Path], None]]) -> None:
    """The package's one writer of files a reader sees whole or not at all: ``data``
    (bytes, or a function that writes the temporary path it is given, e.g. an SB3
    ``model.save``) goes to a hidden temporary file beside ``path`` (same suffix), is
    synced and renamed into place; on any failure the temporary file is removed and
    ``path`` is untouched."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if callable(data):
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.tmp-", suffix=path.suffix)
        os.close(fd)
        try:
            data(Path(tmp))
            fsync_path(Path(tmp))
            default_mode(tmp)
        except BaseException:
            if os.path.exists(tmp):
                os.unlink(tmp)
            raise
    else:
        tmp = write_temp(path, data)
    try:
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    fsync_dir(path.parent)


def canonical_json(tree: Any) -> str:
    """The one JSON text of a tree (sorted keys, no spaces), for hashing.

    Example:
        >>> canonical_json({"b": 1, "a": [1, 2]})
        '{"a":[1,2],"b":1}'
    """
    return json.dumps(tree, sort_keys=True, separators=(",", ":"))
