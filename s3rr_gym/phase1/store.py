"""Units of work as plain data, and the on-disk checkpoint of a fit's phase 1.

A fit's phase 1 is a set of *units of work*: the degrader's shared step
(``prepare()``, e.g. the single AIRL run of ``noise``) and one unit per level. Every
unit's output is turned into a :class:`Packed` value — a JSON tree, numeric arrays
and byte blobs — by :func:`pack`, and rebuilt by :func:`unpack`:

* trajectories → their ``obs`` / ``acts`` / ``rews`` arrays and ``terminal`` flag
  (``infos`` are not kept);
* an :class:`~s3rr_gym.airl.AIRLRun` → the SB3 generator as SB3's own model zip
  (``model.save`` / ``Algorithm.load``), the discriminator's state dict as arrays plus
  the plain spec it was built from, and its stats as JSON;
* :class:`~s3rr_gym.degraders.base.LevelSpec` / ``LevelResult``, tuples, lists,
  str-keyed dicts, numbers, strings, ``None``, numpy arrays and torch tensors.

The same packed form crosses process boundaries (worker processes, Ray tasks) and is
what a :class:`Checkpoint` writes: one folder per finished unit holding ``unit.json``
(the tree and the SHA-256 of every file), ``arrays.safetensors`` and the blobs,
written to a temporary folder and moved into place with one ``os.replace``, so a
killed fit leaves either a complete unit or none. ``manifest.json`` holds the
fingerprint of the fit's arguments; a directory written for other arguments is
refused with :class:`~s3rr_gym.errors.CheckpointMismatchError` naming what differs.

Trust: arrays and JSON are read without pickle; an SB3 model zip is loaded with SB3's
own ``load``, which unpickles the policy class and its settings, so open checkpoint
directories only from sources you trust, as with any SB3 model file.
"""

from __future__ import annotations

import dataclasses
import hashlib
import importlib
import io
import json
import os
import random
import re
import shutil
import tempfile
import time
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Dict, Iterator, List, Mapping, Optional, Sequence, Tuple, Union

import gymnasium as gym
import numpy as np
import torch as th
from imitation.data.types import Trajectory, TrajectoryWithRew
from safetensors import SafetensorError
from safetensors.numpy import load as st_load_bytes
from safetensors.numpy import save as st_save_bytes

from s3rr_gym._io import atomic_write as _atomic_write
from s3rr_gym._io import fsync_dir as _fsync_dir
from s3rr_gym.errors import ArtifactError, CheckpointMismatchError, SerializationError

FORMAT = "s3rr_gym.checkpoint"
UNIT_FORMAT = "s3rr_gym.checkpoint.unit"
FORMAT_VERSION = 1
MANIFEST_FILE = "manifest.json"
UNIT_FILE = "unit.json"
ARRAYS_FILE = "arrays.safetensors"
UNITS_DIR = "units"
_SAFE_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]*")


def _package_version() -> str:
    from s3rr_gym import __version__

    return __version__


# --------------------------------------------------------------------------------------
# The packed form.


@dataclass(frozen=True)
class Packed:
    """A unit's output as plain parts (picklable, and what a checkpoint stores).

    Attributes:
        tree: a JSON-able tree; arrays and blobs are referenced by key.
        arrays: numeric numpy arrays by key.
        blobs: byte strings by key (SB3 model zips).

    Example:
        >>> p = pack({"x": np.arange(3), "name": "a"})
        >>> unpack(p)["x"].tolist(), sorted(p.arrays)
        ([0, 1, 2], ['a0'])
    """

    tree: Any
    arrays: Mapping[str, np.ndarray]
    blobs: Mapping[str, bytes]

    def digest(self) -> str:
        """SHA-256 of the content (tree, arrays, blobs)."""
        h = hashlib.sha256(_canonical(self.tree).encode())
        for k in sorted(self.arrays):
            a = np.ascontiguousarray(self.arrays[k])
            h.update(f"{k}:{a.dtype.str}:{a.shape}".encode())
            h.update(a.tobytes())
        for k in sorted(self.blobs):
            h.update(f"{k}:{len(self.blobs[k])}".encode())
            h.update(self.blobs[k])
        return h.hexdigest()


def _canonical(tree: Any) -> str:
    return json.dumps(tree, sort_keys=True, separators=(",", ":"))


class _Packer:
    def __init__(self) -> None:
        self.arrays: Dict[str, np.ndarray] = {}
        self.blobs: Dict[str, bytes] = {}

    def array(self, a: np.ndarray, where: str) -> Dict[str, Any]:
        a = np.asarray(a)
        if a.dtype.kind not in "biuf":
            raise SerializationError(
                f"{where}: numpy array of dtype {a.dtype} cannot be stored; only bool, "
                "int and float arrays can"
            )
        key = f"a{len(self.arrays)}"
        self.arrays[key] = np.ascontiguousarray(a)
        return {"$type": "array", "key": key}

    def blob(self, data: bytes, suffix: str) -> str:
        key = f"b{len(self.blobs)}{suffix}"
        self.blobs[key] = bytes(data)
        return key

    def space(self, space: gym.Space, where: str) -> Dict[str, Any]:
        if not isinstance(space, gym.spaces.Box):
            raise SerializationError(f"{where}: only Box spaces can be stored, got {space}")
        return {
            "$type": "box", "low": self.array(space.low, where), "high": self.array(space.high, where),
            "dtype": str(space.dtype),
        }

    def pack(self, obj: Any, where: str) -> Any:
        # local imports: degraders.base imports this module's users
        from s3rr_gym.airl import AIRLRun
        from s3rr_gym.degraders.base import LevelResult, LevelSpec

        if obj is None or isinstance(obj, (bool, str)):
            return obj
        if isinstance(obj, (int, float)):
            return obj
        if isinstance(obj, np.generic) and obj.dtype.kind in "biuf":
            return obj.item()
        if isinstance(obj, np.ndarray):
            return self.array(obj, where)
        if isinstance(obj, th.Tensor):
            return {"$type": "tensor", "array": self.array(obj.detach().cpu().numpy(), where)}
        if isinstance(obj, LevelSpec):
            return {"$type": "level_spec", "eta": obj.eta, "params": self.pack(dict(obj.params), f"{where}.params")}
        if isinstance(obj, LevelResult):
            return {
                "$type": "level_result",
                "spec": self.pack(obj.spec, f"{where}.spec"),
                "trajectories": [self.pack(t, f"{where}.trajectories[{i}]") for i, t in enumerate(obj.trajectories)],
                "airl": self.pack(obj.airl, f"{where}.airl"),
                "stats": self.pack(dict(obj.stats), f"{where}.stats"),
            }
        if isinstance(obj, Trajectory):
            rews = getattr(obj, "rews", None)
            return {
                "$type": "trajectory",
                "obs": self.array(obj.obs, f"{where}.obs"),
                "acts": self.array(obj.acts, f"{where}.acts"),
                "rews": None if rews is None else self.array(rews, f"{where}.rews"),
                "terminal": bool(obj.terminal),
            }
        if isinstance(obj, AIRLRun):
            return self.airl_run(obj, where)
        if isinstance(obj, gym.spaces.Box):
            return self.space(obj, where)
        if isinstance(obj, tuple):
            return {"$type": "tuple", "items": [self.pack(v, f"{where}[{i}]") for i, v in enumerate(obj)]}
        if isinstance(obj, list):
            return [self.pack(v, f"{where}[{i}]") for i, v in enumerate(obj)]
        if isinstance(obj, Mapping):
            bad = [k for k in obj if not isinstance(k, str)]
            if bad:
                raise SerializationError(f"{where}: dict keys must be str, got {bad[0]!r}")
            items = {k: self.pack(v, f"{where}[{k!r}]") for k, v in obj.items()}
            return {"$type": "dict", "items": items} if "$type" in items else items
        raise SerializationError(
            f"{where} is a {type(obj).__module__}.{type(obj).__qualname__}, which cannot be sent to "
            "a worker or checkpointed; units of work may return LevelResult, AIRLRun (from "
            "train_airl), trajectories, LevelSpec, numpy arrays, torch tensors, Box spaces, "
            "numbers, strings, None and lists / tuples / str-keyed dicts of those"
        )

    def airl_run(self, run: Any, where: str) -> Dict[str, Any]:
        from stable_baselines3.common.base_class import BaseAlgorithm

        from s3rr_gym.airl import base_reward_term

        if run.reward_net_spec is None:
            raise SerializationError(
                f"{where}: this AIRLRun has no reward_net_spec, so its reward net cannot be "
                "rebuilt in another process; build AIRL runs with s3rr_gym.airl.train_airl "
                "(or Degrader.train_airl)"
            )
        if run.reference_reward.net is not base_reward_term(run.reward_net):
            raise SerializationError(
                f"{where}: the AIRLRun's reference_reward is not the g(s) term of its own "
                "reward_net; pick another reference in Degrader.reference_reward instead of "
                "changing a run's reference_reward"
            )
        if not isinstance(run.policy, BaseAlgorithm):
            raise SerializationError(f"{where}: the AIRLRun's policy must be an SB3 algorithm")
        buf = io.BytesIO()
        run.policy.save(buf)
        algo = type(run.policy)
        net = run.reward_net
        return {
            "$type": "airl_run",
            "algorithm": f"{algo.__module__}:{algo.__qualname__}",
            "policy": self.blob(buf.getvalue(), ".zip"),
            "observation_space": self.space(net.observation_space, f"{where}.observation_space"),
            "action_space": self.space(net.action_space, f"{where}.action_space"),
            "reward_net_spec": self.pack(dict(run.reward_net_spec), f"{where}.reward_net_spec"),
            "reward_net_state": {
                k: self.array(v.detach().cpu().numpy(), f"{where}.reward_net[{k}]")
                for k, v in net.state_dict().items()
            },
            "reward_net_training": bool(net.training),
            "stats": self.pack(dict(run.stats), f"{where}.stats"),
        }


def pack(obj: Any, *, what: str = "value") -> Packed:
    """The plain form of ``obj`` (see the module docstring for what is supported).

    Raises:
        SerializationError: ``obj`` holds something that cannot be made plain; the
            message names where (e.g. ``level 3 output.stats['x']``).
    """
    packer = _Packer()
    tree = packer.pack(obj, what)
    return Packed(tree=tree, arrays=packer.arrays, blobs=packer.blobs)


@contextmanager
def preserved_global_rng() -> Iterator[None]:
    """Restore Python's, numpy's and torch's global RNG states afterwards (SB3's
    ``load`` reseeds all three)."""
    py_state, np_state = random.getstate(), np.random.get_state()
    with th.random.fork_rng(devices=[]):
        try:
            yield
        finally:
            random.setstate(py_state)
            np.random.set_state(np_state)


def _import_algorithm(path: str) -> type:
    from stable_baselines3.common.base_class import BaseAlgorithm

    module, _, name = str(path).partition(":")
    try:
        obj: Any = importlib.import_module(module)
        for part in name.split("."):
            obj = getattr(obj, part)
    except (ImportError, AttributeError) as exc:
        raise ArtifactError(f"cannot import the SB3 algorithm {path!r} of a stored AIRL run: {exc}") from exc
    if not (isinstance(obj, type) and issubclass(obj, BaseAlgorithm)):
        raise ArtifactError(f"{path!r} of a stored AIRL run is not an SB3 algorithm class")
    return obj


class _Unpacker:
    def __init__(self, packed: Packed):
        self.p = packed

    def array(self, node: Mapping[str, Any]) -> np.ndarray:
        try:
            return np.array(self.p.arrays[node["key"]], copy=True)
        except KeyError as exc:
            raise ArtifactError(f"packed data refers to a missing array {node.get('key')!r}") from exc

    def space(self, node: Mapping[str, Any]) -> gym.spaces.Box:
        return gym.spaces.Box(self.array(node["low"]), self.array(node["high"]), dtype=np.dtype(node["dtype"]))

    def unpack(self, node: Any) -> Any:
        from s3rr_gym.degraders.base import LevelResult, LevelSpec

        if isinstance(node, list):
            return [self.unpack(v) for v in node]
        if not isinstance(node, dict):
            return node
        kind = node.get("$type")
        if kind is None:
            return {k: self.unpack(v) for k, v in node.items()}
        if kind == "dict":
            return {k: self.unpack(v) for k, v in node["items"].items()}
        if kind == "tuple":
            return tuple(self.unpack(v) for v in node["items"])
        if kind == "array":
            return self.array(node)
        if kind == "tensor":
            return th.from_numpy(self.array(node["array"]))
        if kind == "box":
            return self.space(node)
        if kind == "level_spec":
            return LevelSpec(eta=node["eta"], params=self.unpack(node["params"]))
        if kind == "trajectory":
            obs, acts = self.array(node["obs"]), self.array(node["acts"])
            if node["rews"] is None:
                return Trajectory(obs=obs, acts=acts, infos=None, terminal=bool(node["terminal"]))
            return TrajectoryWithRew(
                obs=obs, acts=acts, infos=None, terminal=bool(node["terminal"]), rews=self.array(node["rews"])
            )
        if kind == "level_result":
            return LevelResult(
                spec=self.unpack(node["spec"]),
                trajectories=tuple(self.unpack(t) for t in node["trajectories"]),
                airl=self.unpack(node["airl"]),
                stats=self.unpack(node["stats"]),
            )
        if kind == "airl_run":
            return self.airl_run(node)
        raise ArtifactError(f"packed data holds an unknown node type {kind!r}")

    def airl_run(self, node: Mapping[str, Any]) -> Any:
        from s3rr_gym.airl import AIRLRun, ReferenceReward, base_reward_term, reward_net_from_spec

        algo = _import_algorithm(node["algorithm"])
        try:
            blob = self.p.blobs[node["policy"]]
        except KeyError as exc:
            raise ArtifactError(f"packed AIRL run refers to a missing policy blob {node['policy']!r}") from exc
        with preserved_global_rng():  # SB3's load reseeds the global RNGs
            policy = algo.load(io.BytesIO(blob), device="cpu")
        policy.policy.set_training_mode(False)
        spec = self.unpack(node["reward_net_spec"])
        net = reward_net_from_spec(self.space(node["observation_space"]), self.space(node["action_space"]), spec)
        state = {k: th.from_numpy(self.array(v)) for k, v in node["reward_net_state"].items()}
        try:
            net.load_state_dict(state)
        except RuntimeError as exc:
            raise ArtifactError(f"a stored AIRL reward net does not match its spec {spec}: {exc}") from exc
        net.train(bool(node.get("reward_net_training", False)))
        return AIRLRun(
            policy=policy, reward_net=net, reference_reward=ReferenceReward(base_reward_term(net)),
            stats=self.unpack(node["stats"]), reward_net_spec=spec,
        )


def unpack(packed: Packed) -> Any:
    """Rebuild the object :func:`pack` was given (AIRL runs on the CPU)."""
    return _Unpacker(packed).unpack(packed.tree)


# --------------------------------------------------------------------------------------
# The fingerprint of a fit's phase-1 arguments.


def _jsonable(x: Any) -> Any:
    """A JSON-able rendering of settings (unknown objects by ``repr``)."""
    if dataclasses.is_dataclass(x) and not isinstance(x, type):
        return _jsonable(dataclasses.asdict(x))
    if isinstance(x, Mapping):
        return {str(k): _jsonable(v) for k, v in sorted(x.items(), key=lambda kv: str(kv[0]))}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    if x is None or isinstance(x, (bool, int, float, str)):
        return x
    return repr(x)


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


def fit_arguments(degrader: Any, demos: Sequence[Trajectory], ctx: Any, specs: Sequence[Any]) -> Dict[str, Any]:
    """What identifies a fit's phase 1: demos, env, degrader and its levels, AIRL and
    rollout settings, seed and package version (execution options such as ``n_jobs``
    do not change the result and are not part of it)."""
    cls = type(degrader)
    return _jsonable({
        "package_version": _package_version(),
        "demos": {
            "count": len(demos), "transitions": int(sum(len(t) for t in demos)),
            "sha256": demos_digest(demos),
        },
        "env": {"id": ctx.env_id, "kwargs": dict(ctx.env_kwargs)},
        "degrader": {"name": degrader.name, "class": f"{cls.__module__}.{cls.__qualname__}", "config": degrader.config()},
        "levels": [{"eta": s.eta, "params": dict(s.params)} for s in specs],
        "airl": ctx.airl,
        "rollout": ctx.rollout,
        "seed": ctx.seed,
    })


def fingerprint(arguments: Mapping[str, Any]) -> str:
    """SHA-256 of the canonical JSON of :func:`fit_arguments`."""
    return hashlib.sha256(_canonical(arguments).encode()).hexdigest()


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


# --------------------------------------------------------------------------------------
# The checkpoint directory.


def _sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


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
        self.arguments = _jsonable(dict(arguments))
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
                "package_version": _package_version(), "fingerprint": self.fingerprint,
                "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "arguments": self.arguments,
            }
            (self.path / UNITS_DIR).mkdir(exist_ok=True)
            _atomic_write(manifest_path, json.dumps(manifest, indent=2).encode())
            return
        try:
            manifest = json.loads(manifest_path.read_text())
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise ArtifactError(f"{manifest_path} is not valid JSON: {exc}") from exc
        if not isinstance(manifest, dict) or manifest.get("format") != FORMAT:
            raise ArtifactError(f"{manifest_path} is not an s3rr_gym checkpoint manifest")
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
                "info": _jsonable(dict(info or {})), "tree": packed.tree,
            }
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
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise ArtifactError(f"{folder / UNIT_FILE} is not valid JSON ({exc}); {hint}") from exc
        if unit.get("format") != UNIT_FORMAT or unit.get("fingerprint") != self.fingerprint:
            raise ArtifactError(f"{folder} is not a unit of this checkpoint; {hint}")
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
            except SafetensorError as exc:
                raise ArtifactError(f"{folder / ARRAYS_FILE} is not a valid safetensors file; {hint}") from exc
        missing = [name for name in unit.get("blobs", []) if name not in contents]
        if missing:
            raise ArtifactError(f"{folder / UNIT_FILE} lists blob(s) {missing} without a checksum; {hint}")
        blobs = {name: contents[name] for name in unit.get("blobs", [])}
        return Packed(tree=unit["tree"], arrays=arrays, blobs=blobs)

    def info(self, key: str) -> Dict[str, Any]:
        """The ``info`` stored with a finished unit (e.g. its wall time)."""
        unit = json.loads((self.unit_path(key) / UNIT_FILE).read_text())
        return dict(unit.get("info", {}))
