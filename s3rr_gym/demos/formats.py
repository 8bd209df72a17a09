"""Demonstrations in (mappings, files, Minari) and out (``.npz``).

:func:`trajectories_from_items` turns demos in memory (imitation trajectories or
mappings with ``obs`` / ``acts`` / ``rews``) into trajectories, lengths checked.
:func:`load_demos` reads a path (or a Minari dataset id / object) into imitation
``TrajectoryWithRew`` / ``Trajectory`` objects; :func:`s3rr_gym.as_trajectories` calls
it for any ``str`` / ``os.PathLike`` it is given, so ``learner.fit("demos.npz", ...)``
and ``s3rr-gym fit demos.npz ...`` work directly. Every reader validates what it
read and fails with :class:`~s3rr_gym.InvalidDemonstrationsError` naming the file and
the problem. Nothing is ever unpickled (``np.load(allow_pickle=False)``).

Formats:

**s3rr-gym ``.npz``** (what :func:`save_npz` and ``s3rr-gym demos`` write, and the
``dataset.npz`` of a run folder): one group of arrays per episode ``i = 0 … N-1``,
numbered without gaps:

============== ============== ===========================================
key            shape          meaning
============== ============== ===========================================
``obs_i``      (T_i + 1, …)   observations, including the final one
``acts_i``     (T_i, …)       actions
``rews_i``     (T_i,)         rewards (optional; needed for true returns)
``terminal_i`` ()             bool, the episode ended in a terminal state
                              (optional, default ``True``)
============== ============== ===========================================

Other keys are ignored (a run's ``dataset.npz`` adds ``eta``, ``reference_return``,
…). Object arrays (``np.array(list_of_episodes, dtype=object)``) need pickle and are
refused; save one key per episode instead.

**imitation's flat ``.npz``** (``imitation.data.serialize`` before 1.0): ``obs`` (all
episodes' observations concatenated, T_i + 1 rows each), ``acts`` (concatenated),
``indices`` (the N − 1 split points of ``acts``), optional ``rews`` and ``terminal``.

**imitation's trajectory folder** (``imitation.data.serialize.save``, a HuggingFace
``datasets`` folder): read with ``imitation.data.serialize.load``.

**Minari** (optional: ``pip install s3rr-gym[minari]``): a dataset id known locally
(``minari:ID`` or a bare ID, never downloaded), a dataset folder (the one holding
``data/``), or a ``minari.MinariDataset``. Observations and actions must be ``Box``.
"""

from __future__ import annotations

import json
import os
import re
import zipfile
import zlib
from pathlib import Path
from typing import Any, Dict, List, Mapping, Optional, Sequence, Union

import numpy as np
from imitation.data.types import Trajectory, TrajectoryWithRew

from s3rr_gym.errors import InvalidDemonstrationsError, MissingDependencyError

DemoLike = Union[Trajectory, Mapping[str, Any]]

PathLike = Union[str, os.PathLike]

_EPISODE_KEY = re.compile(r"^(obs|acts|rews|terminal)_(\d+)$")
MINARI_PREFIX = "minari:"


# -- demos in memory ------------------------------------------------------------------
def _numeric_array(value: Any, index: int, key: str, dtype: Any = None) -> np.ndarray:
    """``value`` as a numeric array, or a clear error for strings, ragged rows, objects.

    ``np.asarray`` alone turns strings into a ``<U`` array (or fails with "could not
    convert string to float") and ragged rows into an object array (or fails with
    "setting an array element with a sequence"); neither says which demo is wrong.
    """
    expected = {
        "obs": "a (T+1, *obs_shape) array of numbers",
        "acts": "a (T, *act_shape) array of numbers",
        "rews": "a (T,) array of numbers",
    }[key]
    if isinstance(value, (str, bytes)):
        raise InvalidDemonstrationsError(
            f"demo {index}: {key} is a {type(value).__name__}, expected {expected}"
        )
    if isinstance(value, Mapping) or type(value).__name__ == "DictObs":
        raise InvalidDemonstrationsError(
            f"demo {index}: {key} is a dict of arrays; s3rr_gym supports Box spaces only, "
            f"expected {expected} (flatten the env with gymnasium.wrappers.FlattenObservation)"
        )
    try:
        arr = np.asarray(value)
    except ValueError as exc:  # numpy >= 1.24 refuses ragged nested lists outright
        raise InvalidDemonstrationsError(
            f"demo {index}: {key} is ragged (rows of different lengths), expected {expected}"
        ) from exc
    if arr.dtype == object:
        raise InvalidDemonstrationsError(
            f"demo {index}: {key} is an object array (ragged rows or mixed types), expected "
            f"{expected}"
        )
    if not (np.issubdtype(arr.dtype, np.number) or arr.dtype == np.bool_):
        raise InvalidDemonstrationsError(
            f"demo {index}: {key} has dtype {arr.dtype} ({'strings' if arr.dtype.kind in 'US' else 'not numbers'}), "
            f"expected {expected}"
        )
    if np.issubdtype(arr.dtype, np.complexfloating):
        raise InvalidDemonstrationsError(f"demo {index}: {key} holds complex numbers, expected {expected}")
    return arr if dtype is None else arr.astype(dtype, copy=False)


def _terminal(value: Any, index: int) -> bool:
    # bool("False") is True: refuse anything that is not a bool or 0/1
    if isinstance(value, (bool, np.bool_)) or (isinstance(value, (int, np.integer)) and value in (0, 1)):
        return bool(value)
    raise InvalidDemonstrationsError(f"demo {index}: terminal must be True or False, got {value!r}")


def _from_mapping(item: Mapping[str, Any], index: int) -> Trajectory:
    missing = [k for k in ("obs", "acts") if k not in item]
    if missing:
        raise InvalidDemonstrationsError(
            f"demo {index} is a mapping without key(s) {missing}; expected 'obs' "
            "(T+1 observations), 'acts' (T actions) and optionally 'rews' (T rewards)"
        )
    obs = _numeric_array(item["obs"], index, "obs", np.float32)
    acts = _numeric_array(item["acts"], index, "acts", np.float32)
    terminal = _terminal(item.get("terminal", True), index)
    if item.get("rews") is not None:
        rews = _numeric_array(item["rews"], index, "rews", np.float32)
        _check_lengths(obs, acts, index, rews)
        return TrajectoryWithRew(obs=obs, acts=acts, infos=None, terminal=terminal, rews=rews)
    _check_lengths(obs, acts, index)
    return Trajectory(obs=obs, acts=acts, infos=None, terminal=terminal)


def _check_lengths(obs: np.ndarray, acts: np.ndarray, index: int, rews=None) -> None:
    if obs.ndim < 1 or acts.ndim < 1 or len(obs) != len(acts) + 1:
        raise InvalidDemonstrationsError(
            f"demo {index}: needs len(obs) == len(acts) + 1, got obs shape {obs.shape} "
            f"and acts shape {acts.shape}"
        )
    if len(acts) == 0:
        raise InvalidDemonstrationsError(f"demo {index} has no transitions")
    if rews is not None and rews.shape != (len(acts),):
        raise InvalidDemonstrationsError(
            f"demo {index}: rews shape {rews.shape} does not match {len(acts)} actions"
        )


def trajectories_from_items(demos: Any) -> List[Trajectory]:
    """Demos in memory (a trajectory, a mapping, or a sequence of them) as a list of
    imitation ``Trajectory`` objects, lengths checked (:func:`s3rr_gym.as_trajectories`
    also reads paths).

    Raises:
        InvalidDemonstrationsError: empty input, unknown item type, bad lengths.
    """
    if isinstance(demos, (Trajectory, Mapping)):
        demos = [demos]
    try:
        items = list(demos)
    except TypeError as exc:
        raise InvalidDemonstrationsError(
            f"demos must be a sequence of Trajectory objects or mappings, got "
            f"{type(demos).__name__}"
        ) from exc
    if not items:
        raise InvalidDemonstrationsError("demos is empty; pass at least one trajectory")
    out: List[Trajectory] = []
    for i, item in enumerate(items):
        if isinstance(item, Trajectory):
            obs, acts = _numeric_array(item.obs, i, "obs"), _numeric_array(item.acts, i, "acts")
            rews = getattr(item, "rews", None)
            _check_lengths(obs, acts, i, None if rews is None else _numeric_array(rews, i, "rews"))
            out.append(item)
        elif isinstance(item, Mapping):
            out.append(_from_mapping(item, i))
        else:
            hint = (
                " (demos is a list of trajectories, not one array: pass "
                "[{'obs': obs, 'acts': acts}] for a single episode)"
                if isinstance(item, (np.ndarray, np.generic, list, tuple, float, int, str)) else ""
            )
            raise InvalidDemonstrationsError(
                f"demo {i} is a {type(item).__name__}; expected an imitation Trajectory "
                f"or a mapping with 'obs' and 'acts'{hint}"
            )
    return out


# -- writing ---------------------------------------------------------------------------
def save_npz(path: PathLike, trajectories: Sequence[Any], **extra: Any) -> Path:
    """Write trajectories in the s3rr-gym ``.npz`` layout (see the module docstring).

    Args:
        path: the file; ``.npz`` is appended when missing (as ``numpy`` does).
        trajectories: imitation trajectories or mappings with ``obs``/``acts``[/``rews``].
        extra: more arrays to store (e.g. ``returns``); names must not look like an
            episode key.

    Returns:
        The path written.

    Example:
        >>> import numpy as np, tempfile, os
        >>> f = os.path.join(tempfile.mkdtemp(), "d.npz")
        >>> _ = save_npz(f, [{"obs": np.zeros((3, 2)), "acts": np.zeros((2, 1)), "rews": np.ones(2)}])
        >>> [len(t) for t in load_npz(f)]
        [2]
    """
    trajs = trajectories_from_items(list(trajectories))
    arrays: Dict[str, np.ndarray] = {}
    for k, v in extra.items():
        if _EPISODE_KEY.match(k):
            raise InvalidDemonstrationsError(f"extra array name {k!r} clashes with the episode keys")
        arrays[k] = np.asarray(v)
    for i, t in enumerate(trajs):
        arrays[f"obs_{i}"] = np.asarray(t.obs)
        arrays[f"acts_{i}"] = np.asarray(t.acts)
        if getattr(t, "rews", None) is not None:
            arrays[f"rews_{i}"] = np.asarray(t.rews)
        arrays[f"terminal_{i}"] = np.asarray(bool(t.terminal))
    out = Path(path)
    if out.suffix != ".npz":
        out = out.with_name(out.name + ".npz")
    out.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(out, **arrays)
    return out


# -- reading ---------------------------------------------------------------------------
def load_demos(source: Any) -> List[Trajectory]:
    """Read demonstrations from a file, a folder, a Minari id or a Minari dataset.

    Args:
        source: a path to an ``.npz`` file, an imitation trajectory folder or a Minari
            dataset folder; ``"minari:ID"`` or a bare local Minari id; or a
            ``minari.MinariDataset``.

    Returns:
        A list of ``TrajectoryWithRew`` (``Trajectory`` where a file has no rewards).

    Raises:
        InvalidDemonstrationsError: the source does not exist, cannot be read, or
            holds malformed episodes (the message names the file and the problem).
    """
    if _is_minari_dataset(source):
        return load_minari(source)
    if not isinstance(source, (str, os.PathLike)):
        raise InvalidDemonstrationsError(
            f"cannot read demonstrations from a {type(source).__name__}; pass a path or a "
            "Minari dataset"
        )
    text = os.fspath(source)
    if isinstance(text, bytes):
        text = os.fsdecode(text)
    if text.startswith(MINARI_PREFIX):
        return load_minari(text[len(MINARI_PREFIX):])
    path = Path(text)
    if path.is_dir():
        if (path / "data" / "metadata.json").is_file() or (path / "metadata.json").is_file():
            return load_minari(path)
        if (path / "dataset_info.json").is_file() or (path / "state.json").is_file():
            return load_imitation_folder(path)
        raise InvalidDemonstrationsError(
            f"{path} is a folder but neither a Minari dataset (data/metadata.json) nor an "
            "imitation trajectory folder (dataset_info.json)"
        )
    if path.is_file():
        return load_npz(path)
    if path.suffix == "" and "/" in text and _minari_installed() and _minari_id_exists(text):
        return load_minari(text)
    raise InvalidDemonstrationsError(
        f"demonstrations file {text!r} does not exist"
        + (" (nor is it a local Minari dataset id)" if "/" in text and path.suffix == "" else "")
    )


def recorded_env_id(source: Any) -> Optional[str]:
    """The env id a demonstrations / trajectories file says it was recorded on, if any.

    Reads, without unpickling, an ``.npz`` written by ``s3rr-gym demos`` (its
    ``info_json``), or one with an ``env_id`` / ``meta`` entry; ``None`` for anything
    else (other sources, files that do not record it, unreadable files: reading the
    trajectories themselves reports those).

    Example:
        >>> recorded_env_id("no-such-file.npz") is None
        True
    """
    if not isinstance(source, (str, os.PathLike)):
        return None
    path = Path(os.fsdecode(os.fspath(source)))
    if not path.is_file():
        return None
    try:
        with np.load(path, allow_pickle=False) as npz:
            if "env_id" in npz.files:
                value = np.asarray(npz["env_id"]).reshape(-1)
                return str(value[0]) if value.size else None
            for key in ("info_json", "meta"):
                if key in npz.files:
                    info = json.loads(str(np.asarray(npz[key]).reshape(-1)[0]))
                    env_id = info.get("env_id") if isinstance(info, dict) else None
                    return env_id if isinstance(env_id, str) else None
    except (OSError, ValueError, EOFError, zipfile.BadZipFile, AttributeError, IndexError):
        return None
    return None


#: Caps on an ``.npz`` checked before any array is read (its zip directory and headers).
MAX_NPZ_MEMBERS = 1_000_000
MAX_NPZ_BYTES = 1 << 36


def check_npz_sizes(path: PathLike) -> None:
    """Refuse an ``.npz`` whose zip directory declares more than :data:`MAX_NPZ_BYTES`
    uncompressed or more than :data:`MAX_NPZ_MEMBERS` arrays (read from the directory
    only; an ``.npy`` header that declares more than memory holds is refused when it
    is read, by :func:`load_npz`).

    Raises:
        InvalidDemonstrationsError: the file is damaged or declares too much.
    """
    try:
        with zipfile.ZipFile(path) as z:
            infos = z.infolist()
    except (OSError, ValueError, EOFError, zipfile.BadZipFile, zlib.error) as exc:
        raise InvalidDemonstrationsError(
            f"{path} is damaged: not a readable .npz file ({type(exc).__name__}: {exc})") from exc
    if len(infos) > MAX_NPZ_MEMBERS or sum(i.file_size for i in infos) > MAX_NPZ_BYTES:
        raise InvalidDemonstrationsError(f"{path} declares {len(infos):,} arrays of "
                                         f"{sum(i.file_size for i in infos):,} bytes: refused")


def load_npz(path: PathLike) -> List[Trajectory]:
    """Read an ``.npz`` in the s3rr-gym per-episode layout or imitation's flat layout.

    Raises:
        InvalidDemonstrationsError: unreadable file, pickled (object) arrays, missing or
            inconsistent keys, bad lengths.
    """
    path = Path(path)
    try:
        with open(path, "rb") as fh:
            magic = fh.read(6)
    except FileNotFoundError as exc:
        raise InvalidDemonstrationsError(f"demonstrations file {str(path)!r} does not exist") from exc
    except OSError as exc:
        raise InvalidDemonstrationsError(f"cannot read {path} ({type(exc).__name__}: {exc})") from exc
    # np.load treats anything that is neither a zip nor a .npy as a pickle and says
    # "contains pickled data", which misleads for a truncated or random file
    if not (magic.startswith(b"PK\x03\x04") or magic.startswith(b"PK\x05\x06") or magic == b"\x93NUMPY"):
        raise InvalidDemonstrationsError(
            f"{path} is not a valid .npz file (it does not start with a zip header); "
            "write demos with s3rr_gym.demos.formats.save_npz or numpy.savez"
        )
    if magic.startswith(b"PK"):
        check_npz_sizes(path)
    try:
        npz = np.load(path, allow_pickle=False)
    except FileNotFoundError as exc:
        raise InvalidDemonstrationsError(f"demonstrations file {str(path)!r} does not exist") from exc
    except (OSError, ValueError, EOFError, zipfile.BadZipFile, zlib.error) as exc:
        raise InvalidDemonstrationsError(
            f"{path} is damaged: cannot read it as an .npz file ({type(exc).__name__}: {exc})"
        ) from exc
    if not isinstance(npz, np.lib.npyio.NpzFile):
        raise InvalidDemonstrationsError(
            f"{path} holds a single array, not an .npz archive of episodes (expected keys "
            "obs_0, acts_0, ...)"
        )
    with npz:
        keys = set(npz.files)
        try:
            if any(_EPISODE_KEY.match(k) for k in keys):
                return _episodes_from_keys(npz, keys, path)
            if {"obs", "acts", "indices"} <= keys:
                return _episodes_from_flat(npz, keys, path)
        except ValueError as exc:
            if isinstance(exc, InvalidDemonstrationsError):
                raise
            if "allow_pickle" in str(exc) or "Object arrays" in str(exc):
                raise InvalidDemonstrationsError(
                    f"{path} stores object (pickled) arrays, which s3rr_gym never loads; "
                    "save one array per episode as obs_0, acts_0, rews_0, ... instead"
                ) from exc
            raise InvalidDemonstrationsError(f"cannot read {path}: {exc}") from exc
        except (OSError, EOFError, zipfile.BadZipFile, zlib.error) as exc:
            raise InvalidDemonstrationsError(
                f"{path} is damaged: not a readable .npz file ({type(exc).__name__}: {exc})"
            ) from exc
        except MemoryError as exc:  # a header declaring more than memory holds (forged or damaged)
            raise InvalidDemonstrationsError(
                f"{path} is damaged: an array header declares more data than memory holds") from exc
        if {"obs", "acts"} <= keys:
            raise InvalidDemonstrationsError(
                f"{path} has 'obs' and 'acts' but no per-episode keys (obs_0, acts_0, ...) "
                "and no 'indices' to split them into episodes; if they are object arrays "
                "of episodes, save one key per episode instead"
            )
        raise InvalidDemonstrationsError(
            f"{path} holds no episodes: expected keys obs_0, acts_0[, rews_0] ... (one per "
            f"episode); found {sorted(keys)[:10]}"
        )


def _episode(obs: np.ndarray, acts: np.ndarray, rews: Optional[np.ndarray], terminal: bool,
             where: str) -> Trajectory:
    item: Dict[str, Any] = {"obs": obs, "acts": acts, "terminal": terminal}
    if rews is not None:
        rews = np.asarray(rews)
        item["rews"] = rews.reshape(-1) if rews.ndim == 2 and rews.shape[1] == 1 else rews
    try:
        return trajectories_from_items([item])[0]
    except InvalidDemonstrationsError as exc:
        raise InvalidDemonstrationsError(f"{where}: {re.sub(r'^demo 0:? ?', '', str(exc))}") from exc


def _episodes_from_keys(npz: Any, keys: set, path: Path) -> List[Trajectory]:
    found: Dict[str, set] = {"obs": set(), "acts": set(), "rews": set(), "terminal": set()}
    for k in keys:
        m = _EPISODE_KEY.match(k)
        if m:
            found[m.group(1)].add(int(m.group(2)))
    n = len(found["obs"])
    expected = set(range(n))
    if found["obs"] != expected:
        gaps = sorted(expected - found["obs"])[:5]
        raise InvalidDemonstrationsError(
            f"{path}: episode keys must be numbered 0..N-1 without gaps; obs_{gaps[0] if gaps else '?'} "
            f"is missing (found obs_ indices {sorted(found['obs'])[:10]})"
        )
    for name in ("acts", "rews", "terminal"):
        extra = sorted(found[name] - expected)
        if extra:
            raise InvalidDemonstrationsError(f"{path}: {name}_{extra[0]} has no matching obs_{extra[0]}")
    missing = sorted(expected - found["acts"])
    if missing:
        i = missing[0]
        raise InvalidDemonstrationsError(f"{path}: episode {i} has obs_{i} but no acts_{i}")
    if found["rews"] and found["rews"] != expected:
        i = sorted(expected - found["rews"])[0]
        raise InvalidDemonstrationsError(
            f"{path}: rews_ is given for some episodes but not for episode {i}; give it for all or none"
        )
    out = []
    for i in range(n):
        rews = npz[f"rews_{i}"] if i in found["rews"] else None
        terminal = bool(np.asarray(npz[f"terminal_{i}"]).reshape(-1)[0]) if i in found["terminal"] else True
        out.append(_episode(npz[f"obs_{i}"], npz[f"acts_{i}"], rews, terminal, f"{path}, episode {i}"))
    return out


def _episodes_from_flat(npz: Any, keys: set, path: Path) -> List[Trajectory]:
    obs, acts = np.asarray(npz["obs"]), np.asarray(npz["acts"])
    indices = np.asarray(npz["indices"]).astype(np.int64).reshape(-1)
    n = len(indices) + 1
    if np.any(np.diff(indices) < 0) or (len(indices) and (indices[0] < 0 or indices[-1] > len(acts))):
        raise InvalidDemonstrationsError(f"{path}: 'indices' must be ascending split points within acts")
    if len(obs) != len(acts) + n:
        raise InvalidDemonstrationsError(
            f"{path}: imitation's flat layout needs len(obs) == len(acts) + episodes "
            f"({len(acts)} + {n}), got {len(obs)}"
        )
    obs_parts = np.split(obs, indices + np.arange(1, n))
    act_parts = np.split(acts, indices)
    rew_parts = np.split(np.asarray(npz["rews"]), indices) if "rews" in keys else [None] * n
    terminal = np.asarray(npz["terminal"]).reshape(-1) if "terminal" in keys else np.ones(n, dtype=bool)
    if len(terminal) != n:
        raise InvalidDemonstrationsError(f"{path}: 'terminal' has {len(terminal)} entries for {n} episodes")
    return [
        _episode(o, a, r, bool(t), f"{path}, episode {i}")
        for i, (o, a, r, t) in enumerate(zip(obs_parts, act_parts, rew_parts, terminal))
    ]


def load_imitation_folder(path: PathLike) -> List[Trajectory]:
    """Read a folder written by ``imitation.data.serialize.save`` (a Hugging Face
    ``datasets`` folder).

    Only the array columns (``obs``, ``acts``, ``rews``, ``terminal``) are read, straight
    from the Arrow files with ``datasets``; ``imitation.data.serialize.load`` is not used,
    because its ``infos`` column is decoded with jsonpickle, which can run code from the
    file. The infos are dropped."""
    try:
        import datasets
    except ImportError as exc:
        raise InvalidDemonstrationsError(
            f"{path} is an imitation trajectory folder; reading it needs the 'datasets' package "
            "(pip install datasets), or save the demos as .npz (s3rr_gym.save_demos)"
        ) from exc
    try:
        ds = datasets.load_from_disk(str(path))
        if not isinstance(ds, datasets.Dataset):
            raise TypeError(f"expected one datasets.Dataset, got {type(ds).__name__}")
        missing = {"obs", "acts"} - set(ds.column_names)
        if missing:
            raise KeyError(f"no column(s) {sorted(missing)}; columns: {ds.column_names}")
        ds = ds.remove_columns([c for c in ds.column_names if c not in ("obs", "acts", "rews", "terminal")])
        rows = [ds[i] for i in range(len(ds))]
    except Exception as exc:  # datasets raises many kinds on a damaged folder
        raise InvalidDemonstrationsError(
            f"cannot read {path} as an imitation trajectory folder ({type(exc).__name__}: {exc})"
        ) from exc
    if not rows:
        raise InvalidDemonstrationsError(f"{path} holds no trajectories")
    return [
        _episode(np.asarray(row["obs"]), np.asarray(row["acts"]),
                 None if row.get("rews") is None else np.asarray(row["rews"]),
                 bool(row.get("terminal", True)), f"{path}, episode {i}")
        for i, row in enumerate(rows)
    ]


# -- Minari ------------------------------------------------------------------------------
def _minari_installed() -> bool:
    try:
        import minari  # noqa: F401
    except ImportError:
        return False
    return True


def _is_minari_dataset(obj: Any) -> bool:
    return type(obj).__module__.startswith("minari") and hasattr(obj, "iterate_episodes")


def _minari_id_exists(dataset_id: str) -> bool:
    from minari.storage.datasets_root_dir import get_dataset_path

    try:
        return (Path(get_dataset_path(dataset_id)) / "data").is_dir()
    except Exception:  # an id minari cannot parse
        return False


def _require_minari() -> Any:
    try:
        import minari
    except ImportError as exc:
        raise MissingDependencyError(
            "reading Minari datasets needs the minari package: pip install 's3rr-gym[minari]'"
        ) from exc
    return minari


def load_minari(source: Any) -> List[Trajectory]:
    """Read a Minari dataset (an object, a local id, or a dataset folder); no download.

    Raises:
        MissingDependencyError: minari is not installed.
        InvalidDemonstrationsError: the dataset is unknown or damaged, or its spaces
            are not ``Box``.
    """
    if _is_minari_dataset(source):
        dataset, where = source, "Minari dataset"
    else:
        minari = _require_minari()
        from minari.dataset.minari_dataset import MinariDataset

        text = os.fspath(source)
        path = Path(text)
        try:
            if path.is_dir():
                data = path / "data" if (path / "data").is_dir() else path
                dataset, where = MinariDataset(str(data)), f"Minari dataset at {path}"
            else:
                dataset, where = minari.load_dataset(text, download=False), f"Minari dataset {text!r}"
        except FileNotFoundError as exc:
            raise InvalidDemonstrationsError(
                f"no local Minari dataset {text!r} (s3rr_gym never downloads; see "
                "minari.list_local_datasets())"
            ) from exc
        except Exception as exc:  # h5py / json / pydantic errors on damaged files
            raise InvalidDemonstrationsError(
                f"cannot read Minari dataset {text!r} ({type(exc).__name__}: {exc})"
            ) from exc
    out: List[Trajectory] = []
    try:
        for i, ep in enumerate(dataset.iterate_episodes()):
            obs, acts = ep.observations, ep.actions
            if isinstance(obs, Mapping) or isinstance(acts, Mapping) or isinstance(obs, tuple):
                raise InvalidDemonstrationsError(
                    f"{where}: episode {i} has Dict/Tuple observations or actions; s3rr_gym "
                    "supports Box spaces only (flatten the dataset's env)"
                )
            terms = np.asarray(ep.terminations).reshape(-1)
            terminal = bool(terms[-1]) if len(terms) else False
            out.append(_episode(np.asarray(obs), np.asarray(acts), np.asarray(ep.rewards), terminal,
                                f"{where}, episode {i}"))
    except InvalidDemonstrationsError:
        raise
    except Exception as exc:
        raise InvalidDemonstrationsError(
            f"cannot read the episodes of {where} ({type(exc).__name__}: {exc})"
        ) from exc
    if not out:
        raise InvalidDemonstrationsError(f"{where} holds no episodes")
    return out

