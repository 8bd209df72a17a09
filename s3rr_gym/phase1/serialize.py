"""A unit of work's output as plain data: :func:`pack` and :func:`unpack`.

A fit's phase 1 is a set of *units of work*: the degrader's shared step
(``prepare()``, e.g. the single AIRL run of ``noise``) and one unit per level. Every
unit's output is turned into a :class:`Packed` value — a JSON tree, numeric arrays
and byte blobs — by :func:`pack`, and rebuilt by :func:`unpack`:

* trajectories → their ``obs`` / ``acts`` / ``rews`` arrays and ``terminal`` flag
  (``infos`` are not kept);
* an :class:`~s3rr_gym.phase1.airl.AIRLRun` → the SB3 generator as SB3's own model zip
  (``model.save`` / ``Algorithm.load``), the discriminator's state dict as arrays plus
  the plain spec it was built from, and its stats as JSON;
* :class:`~s3rr_gym.phase1.levels.LevelSpec` / ``LevelResult``, tuples, lists,
  str-keyed dicts, numbers, strings, ``None``, numpy arrays and torch tensors.

The same packed form crosses process boundaries (worker processes, Ray tasks) and is
what a :class:`~s3rr_gym.phase1.checkpoint.Checkpoint` writes.

Trust: nothing is unpickled and nothing named by the data is imported. The algorithm
comes from a fixed table and the SB3 zip is read by :func:`s3rr_gym.sb3_io.load_model`
(every pickled entry replaced by the tree's own JSON: spaces, ``policy_kwargs`` with
classes from a table, schedules). A generator whose ``policy_kwargs`` hold a class
outside the table is packed with ``policy_kwargs: null``: it can cross to and from the
package's own worker processes (``Packed.trusted``) but is refused when read back
from a checkpoint.
"""

from __future__ import annotations

import hashlib
import io
from dataclasses import dataclass
from typing import Any, Dict, Mapping

import gymnasium as gym
import numpy as np
import torch as th
from imitation.data.types import Trajectory, TrajectoryWithRew
from stable_baselines3.common.base_class import BaseAlgorithm

from s3rr_gym import sb3_io
from s3rr_gym._util import canonical_json
from s3rr_gym.errors import ArtifactError, S3RRError, SerializationError
from s3rr_gym.phase1.airl import AIRLRun, ReferenceReward, base_reward_term, reward_net_from_spec
from s3rr_gym.phase1.levels import LevelResult, LevelSpec
from s3rr_gym.sb3_io import algorithm, algorithm_name, kwargs_from_plain, load_model, plain_kwargs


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
    #: Made by this process or its own workers (``False`` when read from a file): only
    #: a trusted value may restore a generator whose settings exist only pickled.
    trusted: bool = True

    def digest(self) -> str:
        """SHA-256 of the content (tree, arrays, blobs)."""
        h = hashlib.sha256(canonical_json(self.tree).encode())
        for k in sorted(self.arrays):
            a = np.ascontiguousarray(self.arrays[k])
            h.update(f"{k}:{a.dtype.str}:{a.shape}".encode())
            h.update(a.tobytes())
        for k in sorted(self.blobs):
            h.update(f"{k}:{len(self.blobs[k])}".encode())
            h.update(self.blobs[k])
        return h.hexdigest()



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
            node = {
                "$type": "level_result",
                "spec": self.pack(obj.spec, f"{where}.spec"),
                "trajectories": [self.pack(t, f"{where}.trajectories[{i}]") for i, t in enumerate(obj.trajectories)],
                "airl": self.pack(obj.airl, f"{where}.airl"),
                "stats": self.pack(dict(obj.stats), f"{where}.stats"),
            }
            if obj.sublevels:  # absent when none, so a level packs as it did before sublevels
                node["sublevels"] = [self.pack(r, f"{where}.sublevels[{i}]") for i, r in enumerate(obj.sublevels)]
            return node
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

    def airl_run(self, run: AIRLRun, where: str) -> Dict[str, Any]:
        if run.reward_net_spec is None:
            raise SerializationError(
                f"{where}: this AIRLRun has no reward_net_spec, so its reward net cannot be "
                "rebuilt in another process; build AIRL runs with s3rr_gym.phase1.airl.train_airl "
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
        try:
            policy_kwargs = plain_kwargs(dict(run.policy.policy_kwargs), f"{where}.policy_kwargs")
        except SerializationError:
            policy_kwargs = None  # a foreign class: only the package's own workers may restore it
        schedules = {k: float(getattr(run.policy, k)(1.0)) for k in ("lr_schedule", "clip_range")
                     if callable(getattr(run.policy, k, None))}
        net = run.reward_net
        return {
            "$type": "airl_run",
            "algorithm": algorithm_name(run.policy),
            "policy_kwargs": policy_kwargs,
            "schedules": schedules,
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



class _Unpacker:
    def __init__(self, packed: Packed):
        self.p = packed

    def array(self, node: Mapping[str, Any]) -> np.ndarray:
        try:
            return np.array(self.p.arrays[node["key"]], copy=True)
        except KeyError as exc:
            raise ArtifactError(f"packed data refers to a missing array {node.get('key')!r}") from exc

    def space(self, node: Mapping[str, Any]) -> gym.spaces.Box:
        dtype = np.dtype(node["dtype"])  # bounds in the space's dtype: gymnasium 1.x warns when Box casts them
        return gym.spaces.Box(self.array(node["low"]).astype(dtype), self.array(node["high"]).astype(dtype), dtype=dtype)

    def unpack(self, node: Any) -> Any:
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
                sublevels=tuple(self._sublevel(r) for r in node.get("sublevels", ())),
            )
        if kind == "airl_run":
            return self.airl_run(node)
        raise ArtifactError(f"packed data holds an unknown node type {kind!r}")

    def _sublevel(self, node: Any) -> LevelResult:
        out = self.unpack(node)
        if not isinstance(out, LevelResult):
            raise ArtifactError(f"a packed level's sublevels must be levels, got {type(out).__name__}")
        return out

    def airl_run(self, node: Mapping[str, Any]) -> AIRLRun:
        algo = algorithm(node["algorithm"], "a stored AIRL run")
        try:
            blob = self.p.blobs[node["policy"]]
        except (KeyError, TypeError) as exc:
            raise ArtifactError(f"packed AIRL run refers to a missing policy blob {node.get('policy')!r}") from exc
        where = f"the stored AIRL run's {node['policy']}"
        obs_space, act_space = self.space(node["observation_space"]), self.space(node["action_space"])
        plain = node.get("policy_kwargs")
        if plain is None and not self.p.trusted:
            raise ArtifactError(
                f"{where}: its policy settings name a class s3rr_gym does not restore from a file (they were "
                "kept only as SB3's pickle); refused. Delete this unit to recompute it")
        schedules = node.get("schedules") or {}
        if not isinstance(schedules, dict) or not all(
                isinstance(v, (int, float)) and not isinstance(v, bool) for v in schedules.values()):
            raise ArtifactError(f"{where}: its schedules must map names to numbers, got {str(schedules)[:80]}")
        policy = load_model(
            blob, algo, where=where, observation_space=obs_space, action_space=act_space,
            policy_kwargs=kwargs_from_plain(plain, where) if plain is not None else sb3_io._MISSING,
            schedules=schedules, trust_pickle=plain is None and self.p.trusted,
        )
        policy.policy.set_training_mode(False)
        spec = self.unpack(node["reward_net_spec"])
        net = reward_net_from_spec(obs_space, act_space, spec)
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
    """Rebuild the object :func:`pack` was given (AIRL runs on the CPU).

    Raises:
        ArtifactError: the packed data is malformed (a node of the wrong type, a
            missing field): data read from a file is checked, never trusted.
    """
    try:
        return _Unpacker(packed).unpack(packed.tree)
    except (KeyError, TypeError, ValueError, IndexError, AttributeError) as exc:
        if isinstance(exc, S3RRError):
            raise
        raise ArtifactError(f"packed data is malformed ({type(exc).__name__}: {str(exc)[:120]})") from exc
