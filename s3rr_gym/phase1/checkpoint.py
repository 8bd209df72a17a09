"""The on-disk checkpoint of a fit's phase 1: one folder per finished unit of work.

A :class:`Checkpoint` stores each finished unit's :class:`~s3rr_gym.phase1.serialize.Packed`
output in its own folder holding ``unit.json`` (the tree and the SHA-256 of every
file), ``arrays.safetensors`` and the blobs, written to a temporary folder and moved
into place with one ``os.replace``, so a killed fit leaves either a complete unit or
none. ``manifest.json`` holds the fingerprint of the fit's arguments
(:func:`fit_arguments`: demos, env, degrader and its levels, AIRL and rollout
settings, seed, package version; :func:`fingerprint` hashes them and
:func:`diff_arguments` says what changed); a directory written for other arguments is
refused with :class:`~s3rr_gym.errors.CheckpointMismatchError` naming what differs.

Trust: nothing is unpickled and nothing a file names is imported (arrays through
safetensors, JSON, SB3 zips through :mod:`s3rr_gym.sb3_io`). ``manifest.json`` and each
``unit.json`` carry their own SHA-256 and each unit's files theirs, so any edit or
damage is refused naming the file; the manifest is created exclusively (a second fit
with other arguments started at the same moment on the same directory is refused at
its start). A digest proves integrity, not authenticity: values are still checked
when unpacked (``docs/security.md``).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import re
import shutil
import tempfile
import time
from pathlib import Path
from typing import Any, Dict, List, Mapping, Optional, Sequence, Tuple, Union

import numpy as np
from imitation.data.types import Trajectory
from safetensors import SafetensorError
from safetensors.numpy import load as st_load_bytes
from safetensors.numpy import save as st_save_bytes

from s3rr_gym._util import canonical_json, default_mode, jsonable, package_version, write_temp
from s3rr_gym._util import fsync_dir as _fsync_dir
from s3rr_gym.errors import ArtifactError, CheckpointMismatchError
from s3rr_gym.phase1.levels import DegradationContext, LevelSpec, LevelWork
from s3rr_gym.phase1.serialize import Packed

FORMAT = "s3rr_gym.checkpoint"
UNIT_FORMAT = "s3rr_gym.checkpoint.unit"
FORMAT_VERSION = 1
MANIFEST_FILE = "manifest.json"
UNIT_FILE = "unit.json"
ARRAYS_FILE = "arrays.safetensors"
UNITS_DIR = "units"
_SAFE_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]*")


# -- what identifies a fit's phase 1: the fingerprint the checkpoint is keyed by ------
def demos_digest(demos: Sequence[Trajectory]) -> str:
    """SHA-256 over the demos' arrays (obs, acts, rews if any), terminal flags and order."""
    h = hashlib.sha256()
    for traj in demos:
        arrays = [("obs", traj.obs), ("acts", traj.acts)]
        rews = getattr(traj, "rews", None)
        if rews is not None:
            arrays.append(("rews", rews))
        for name, a in arrays:
            a = np.ascontiguousarray(a)
            h.update(f"{name}:{a.dtype.str}:{a.shape};".encode())
            h.update(a.tobytes())
        h.update(b"T" if traj.terminal else b"F")
    return h.hexdigest()


def fit_arguments(
    degrader: LevelWork, demos: Sequence[Trajectory], ctx: DegradationContext, specs: Sequence[LevelSpec]
) -> Dict[str, Any]:
    """What identifies a fit's phase 1: demos, env, degrader and its levels, AIRL and
    rollout settings, seed and package version (execution options such as ``n_jobs``
    do not change the result and are not part of it)."""
    cls = type(degrader)
    return jsonable({
        "package_version": package_version(),
        "demos": {
            "count": len(demos), "transitions": int(sum(len(t) for t in demos)),
            "sha256": demos_digest(demos),
        },
        "env": {"id": ctx.env_id, "kwargs": dict(ctx.env_kwargs)},
        "degrader": {"name": degrader.name, "class": f"{cls.__module__}.{cls.__qualname__}", "config": _fingerprint_config(degrader)},
        "levels": [{"eta": s.eta, "params": dict(s.params)} for s in specs],
        "airl": ctx.airl,
        # without env_kwargs / warmup_steps when unset, so checkpoints written before those settings still match
        "rollout": {k: v for k, v in dataclasses.asdict(ctx.rollout).items()
                    if k not in ("env_kwargs", "warmup_steps") or v},
        "seed": ctx.seed,
    })


def _fingerprint_config(degrader: LevelWork) -> Dict[str, Any]:
    """The degrader's settings that change its units' results (``fingerprint_config``,
    else all of ``config``)."""
    fn = getattr(degrader, "fingerprint_config", None)
    return fn() if fn is not None else degrader.config()


def fingerprint(arguments: Mapping[str, Any]) -> str:
    """SHA-256 of the canonical JSON of :func:`fit_arguments`."""
    return hashlib.sha256(canonical_json(arguments).encode()).hexdigest()


def _short(x: Any, limit: int = 80) -> str:
    text = json.dumps(x, sort_keys=True) if not isinstance(x, str) else repr(x)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def diff_arguments(stored: Any, current: Any, prefix: str = "") -> List[str]:
    """Human-readable differences, one per changed leaf (``airl.n_envs: 8 -> 2``)."""
    if isinstance(stored, dict) and isinstance(current, dict):
        out: List[str] = []
        for k in sorted(set(stored) | set(current)):
            name = f"{prefix}.{k}" if prefix else str(k)
            if k not in stored:
                out.append(f"{name}: (absent) -> {_short(current[k])}")
            elif k not in current:
                out.append(f"{name}: {_short(stored[k])} -> (absent)")
            else:
                out.extend(diff_arguments(stored[k], current[k], name))
        return out
    if stored != current:
        return [f"{prefix or 'arguments'}: {_short(stored)} -> {_short(current)}"]
    return []


# -- the checkpoint -------------------------------------------------------------------
def _sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def _self_digest(doc: Mapping[str, Any], key: str = "manifest_sha256") -> str:
    return _sha256(canonical_json({k: v for k, v in doc.items() if k != key}).encode())


def _create_exclusive(path: Path, data: bytes) -> bool:
    """Write ``path`` whole (a temporary file, then a hard link, which fails when the
    name exists); False when another writer created it first."""
    tmp = write_temp(path, data)
    try:
        try:
            os.link(tmp, path)
        except FileExistsError:
            return False
        _fsync_dir(path.parent)
        return True
    finally:
        os.unlink(tmp)


def _write_file(path: Path, data: bytes) -> None:
    with open(path, "wb") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())


class Checkpoint:
    """A directory of finished units of a fit's phase 1, keyed by the fit's arguments.

    Layout::

        manifest.json             format, package version, fingerprint, arguments
        units/prepare/            the degrader's shared step (if it has one)
        units/level-000/ ...      one folder per finished level, in ``levels()`` order
            unit.json             the packed tree, the SHA-256 of each file, wall time
            arrays.safetensors    rollouts, reward-net tensors
            b0.zip                an AIRL run's SB3 model zip

    One directory serves one fit at a time. Phase 2 and 3 settings (curve,
    regression) are not part of the fingerprint: a fit may change them and still
    reuse the stored levels.

    Args:
        path: the directory (created if missing).
        arguments: :func:`fit_arguments` of the fit.

    Raises:
        CheckpointMismatchError: ``path`` holds a checkpoint of other arguments, or a
            non-empty directory that is not a checkpoint.
        ArtifactError: the manifest is unreadable or of another format version.

    Example:
        >>> import tempfile
        >>> from s3rr_gym.phase1.serialize import pack, unpack
        >>> ck = Checkpoint(tempfile.mkdtemp(), {"seed": 0})
        >>> ck.save("level-000", pack({"x": 1}))
        >>> unpack(ck.load("level-000"))
        {'x': 1}
        >>> Checkpoint(ck.path, {"seed": 1})  # doctest: +IGNORE_EXCEPTION_DETAIL
        Traceback (most recent call last):
        CheckpointMismatchError: ... seed: 0 -> 1 ...
    """

    def __init__(self, path: Union[str, os.PathLike], arguments: Mapping[str, Any]):
        self.path = Path(path)
        self.arguments = jsonable(dict(arguments))
        self.fingerprint = fingerprint(self.arguments)
        self._open()

    def _open(self) -> None:
        if self.path.exists() and not self.path.is_dir():
            raise CheckpointMismatchError(f"checkpoint_dir {self.path} exists and is not a directory")
        self.path.mkdir(parents=True, exist_ok=True)
        manifest_path = self.path / MANIFEST_FILE
        if not manifest_path.exists():
            if any(self.path.iterdir()):
                raise CheckpointMismatchError(
                    f"checkpoint_dir {self.path} is not empty and holds no {MANIFEST_FILE}: it is "
                    "not an s3rr_gym checkpoint; refusing to write into it (pass an empty or new "
                    "directory)"
                )
            manifest = {
                "format": FORMAT, "format_version": FORMAT_VERSION,
                "package_version": package_version(), "fingerprint": self.fingerprint,
                "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "arguments": self.arguments,
            }
            manifest["manifest_sha256"] = _self_digest(manifest)
            if _create_exclusive(manifest_path, json.dumps(manifest, indent=2).encode()):
                (self.path / UNITS_DIR).mkdir(exist_ok=True)
                return
            # another fit created it a moment ago: compare with it like any stored manifest
        try:
            manifest = json.loads(manifest_path.read_text())
        except (OSError, UnicodeDecodeError, json.JSONDecodeError, RecursionError) as exc:
            raise ArtifactError(f"{manifest_path} is damaged: not valid JSON ({exc})") from exc
        if not isinstance(manifest, dict) or manifest.get("format") != FORMAT:
            raise ArtifactError(f"{manifest_path} is not an s3rr_gym checkpoint manifest")
        if manifest.get("manifest_sha256") != _self_digest(manifest):
            raise ArtifactError(f"{manifest_path} does not match its own SHA-256 (edited, damaged, or written by "
                                "an older s3rr_gym); delete the checkpoint directory to start over")
        if manifest.get("format_version") != FORMAT_VERSION:
            raise ArtifactError(
                f"{manifest_path} has format_version {manifest.get('format_version')!r}; this "
                f"s3rr_gym reads version {FORMAT_VERSION}"
            )
        if manifest.get("fingerprint") != self.fingerprint:
            diffs = diff_arguments(manifest.get("arguments", {}), self.arguments)
            listed = "; ".join(diffs[:12]) + (f"; and {len(diffs) - 12} more" if len(diffs) > 12 else "")
            raise CheckpointMismatchError(
                f"checkpoint_dir {self.path} was written by a fit with other arguments "
                f"(stored -> now: {listed or 'fingerprint differs'}); refusing to mix its levels "
                "into this fit. Use another directory, or delete this one to start over."
            )
        (self.path / UNITS_DIR).mkdir(exist_ok=True)
        self._remove_stale_temporaries()

    def _remove_stale_temporaries(self) -> None:
        for p in (self.path / UNITS_DIR).glob(".tmp-*"):
            shutil.rmtree(p, ignore_errors=True)

    def unit_path(self, key: str) -> Path:
        return self.path / UNITS_DIR / key

    def keys(self) -> Tuple[str, ...]:
        """The finished units, sorted."""
        return tuple(sorted(p.name for p in (self.path / UNITS_DIR).iterdir() if (p / UNIT_FILE).is_file()))

    def has(self, key: str) -> bool:
        return (self.unit_path(key) / UNIT_FILE).is_file()

    def save(self, key: str, packed: Packed, info: Optional[Mapping[str, Any]] = None) -> None:
        """Write one finished unit atomically (temporary folder, then ``os.replace``)."""
        final = self.unit_path(key)
        tmp = Path(tempfile.mkdtemp(dir=self.path / UNITS_DIR, prefix=f".tmp-{key}-"))
        default_mode(tmp, folder=True)
        try:
            files: Dict[str, str] = {}
            if packed.arrays:
                blob = st_save_bytes({k: np.ascontiguousarray(v) for k, v in packed.arrays.items()})
                _write_file(tmp / ARRAYS_FILE, blob)
                files[ARRAYS_FILE] = _sha256(blob)
            for name, data in packed.blobs.items():
                _write_file(tmp / name, data)
                files[name] = _sha256(data)
            unit = {
                "format": UNIT_FORMAT, "format_version": FORMAT_VERSION, "key": key,
                "fingerprint": self.fingerprint, "files": files, "blobs": sorted(packed.blobs),
                "info": jsonable(dict(info or {})), "tree": packed.tree,
            }
            unit["unit_sha256"] = _self_digest(unit, "unit_sha256")
            _write_file(tmp / UNIT_FILE, json.dumps(unit).encode())
            _fsync_dir(tmp)
            try:
                os.replace(tmp, final)
            except OSError:
                if self.has(key):  # another writer finished the same unit first
                    shutil.rmtree(tmp, ignore_errors=True)
                    return
                raise
            _fsync_dir(final.parent)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise

    def load(self, key: str) -> Optional[Packed]:
        """The stored unit ``key``, or ``None`` when it has not finished.

        Raises:
            ArtifactError: the unit is corrupted (bad JSON, a file whose SHA-256 does
                not match, another fit's unit); the message names the folder to delete.
        """
        folder = self.unit_path(key)
        if not (folder / UNIT_FILE).is_file():
            return None
        hint = f"delete {folder} to recompute it"
        try:
            unit = json.loads((folder / UNIT_FILE).read_text())
        except (OSError, UnicodeDecodeError, json.JSONDecodeError, RecursionError) as exc:
            raise ArtifactError(f"{folder / UNIT_FILE} is damaged: not valid JSON ({exc}); {hint}") from exc
        if not isinstance(unit, dict) or unit.get("format") != UNIT_FORMAT or unit.get("fingerprint") != self.fingerprint:
            raise ArtifactError(f"{folder} is not a unit of this checkpoint; {hint}")
        if unit.get("unit_sha256") != _self_digest(unit, "unit_sha256"):
            raise ArtifactError(f"{folder / UNIT_FILE} does not match its own SHA-256 (edited, damaged, or written "
                                f"by an older s3rr_gym); {hint}")
        if unit.get("key") != key or not isinstance(unit.get("files"), dict) or not isinstance(unit.get("blobs"), list) \
                or not isinstance(unit.get("tree"), dict):
            raise ArtifactError(f"{folder / UNIT_FILE} is malformed (key, files, blobs, tree); {hint}")
        contents: Dict[str, bytes] = {}
        for name, digest in unit.get("files", {}).items():
            if not _SAFE_NAME.fullmatch(str(name)):
                raise ArtifactError(f"{folder / UNIT_FILE} names an unexpected file {name!r}; {hint}")
            p = folder / name
            if not p.is_file():
                raise ArtifactError(f"{p} is missing; {hint}")
            data = p.read_bytes()
            if _sha256(data) != digest:
                raise ArtifactError(f"{p} does not match the SHA-256 in {UNIT_FILE} (corrupted or modified); {hint}")
            contents[name] = data
        arrays: Dict[str, np.ndarray] = {}
        if ARRAYS_FILE in contents:
            try:
                arrays = dict(st_load_bytes(contents[ARRAYS_FILE]))
            except (SafetensorError, ValueError, TypeError) as exc:
                raise ArtifactError(f"{folder / ARRAYS_FILE} is not a valid safetensors file; {hint}") from exc
        missing = [name for name in unit.get("blobs", []) if not isinstance(name, str) or name not in contents]
        if missing:
            raise ArtifactError(f"{folder / UNIT_FILE} lists blob(s) {missing} without a checksum; {hint}")
        blobs = {name: contents[name] for name in unit.get("blobs", [])}
        return Packed(tree=unit["tree"], arrays=arrays, blobs=blobs, trusted=False)

    def info(self, key: str) -> Dict[str, Any]:
        """The ``info`` stored with a finished unit (e.g. its wall time)."""
        try:
            unit = json.loads((self.unit_path(key) / UNIT_FILE).read_text())
        except (OSError, UnicodeDecodeError, json.JSONDecodeError, RecursionError) as exc:
            raise ArtifactError(f"{self.unit_path(key) / UNIT_FILE} is damaged: not valid JSON ({exc})") from exc
        info = unit.get("info") if isinstance(unit, dict) else None
        return dict(info) if isinstance(info, dict) else {}
