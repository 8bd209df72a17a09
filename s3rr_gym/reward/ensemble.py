"""LearnedReward: the regressed ensemble, its batched prediction and safe save/load.

Saved as two files in a folder: ``reward.safetensors`` (weights, normalisation stats
and space bounds as tensors) and ``reward.json`` (a manifest: format version, package
version, env id, spaces, architecture, and the SHA-256 of the tensor file). Loading
parses JSON and safetensors only, so it never runs code from the artifact.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path
from typing import Any, Dict, List, Mapping, Optional, Sequence, Union

import gymnasium as gym
import numpy as np
import torch as th
from safetensors import SafetensorError
from safetensors.numpy import load as st_load_bytes
from safetensors.numpy import save as st_save_bytes
from torch import nn

from s3rr_gym._util import atomic_write as _atomic_write
from s3rr_gym._util import package_version
from s3rr_gym.data import check_box_space
from s3rr_gym.errors import ArtifactError, SpaceMismatchError
from s3rr_gym.reward.predictor import NumpyRewardPredictor

FORMAT_VERSION = 1
WEIGHTS_FILE = "reward.safetensors"
MANIFEST_FILE = "reward.json"


def _mlp(in_size: int, hidden: Sequence[int]) -> nn.Sequential:
    layers: List[nn.Module] = []
    size = in_size
    for h in hidden:
        layers += [nn.Linear(size, h), nn.ReLU()]
        size = h
    layers.append(nn.Linear(size, 1))
    return nn.Sequential(*layers)


class LearnedReward(nn.Module):
    """An ensemble of reward MLPs; the reward is the members' mean.

    State-only by default: the reward of a transition (s, a, s') is r(s'), the
    observation ``env.step`` returns. With ``use_actions=True`` it is r(s, a).

    Args:
        observation_space: the env's ``Box`` observation space.
        action_space: the env's ``Box`` action space.
        hidden_sizes: hidden ReLU widths of each member.
        ensemble_size: number of members.
        use_actions: whether the reward takes (s, a) instead of s'.
        input_mean, input_std: fixed input standardisation (``None``: identity).
        env_id: recorded in the manifest.

    Example:
        >>> import gymnasium as gym, numpy as np
        >>> obs_space = gym.spaces.Box(-1, 1, (3,)); act_space = gym.spaces.Box(-1, 1, (2,))
        >>> r = LearnedReward(obs_space, act_space, hidden_sizes=(8,), ensemble_size=2)
        >>> r.predict(np.zeros((4, 3)), np.zeros((4, 2)), np.zeros((4, 3))).shape
        (4,)
    """

    def __init__(
        self,
        observation_space: gym.Space,
        action_space: gym.Space,
        *,
        hidden_sizes: Sequence[int] = (256, 256),
        ensemble_size: int = 3,
        use_actions: bool = False,
        input_mean: Optional[np.ndarray] = None,
        input_std: Optional[np.ndarray] = None,
        env_id: Optional[str] = None,
    ):
        super().__init__()
        self.observation_space = check_box_space(observation_space, "observation")
        self.action_space = check_box_space(action_space, "action")
        self.hidden_sizes = tuple(int(h) for h in hidden_sizes)
        self.use_actions = bool(use_actions)
        self.env_id = env_id
        self.obs_dim = int(np.prod(self.observation_space.shape))
        self.act_dim = int(np.prod(self.action_space.shape))
        self.in_size = self.obs_dim + (self.act_dim if self.use_actions else 0)
        self.members = nn.ModuleList(_mlp(self.in_size, self.hidden_sizes) for _ in range(int(ensemble_size)))
        mean = np.zeros(self.in_size) if input_mean is None else np.asarray(input_mean)
        std = np.ones(self.in_size) if input_std is None else np.asarray(input_std)
        self.register_buffer("input_mean", th.as_tensor(mean, dtype=th.float32).reshape(self.in_size).clone())
        self.register_buffer("input_std", th.as_tensor(std, dtype=th.float32).reshape(self.in_size).clone())

    @property
    def ensemble_size(self) -> int:
        return len(self.members)

    # -- inputs -----------------------------------------------------------------
    def inputs(self, obs: Any, acts: Any, next_obs: Any) -> np.ndarray:
        """The net's input rows for a batch of transitions, ``(n, in_size)`` float32."""
        if self.use_actions:
            o = np.asarray(obs, dtype=np.float32).reshape(-1, self.obs_dim)
            a = np.asarray(acts, dtype=np.float32).reshape(len(o), self.act_dim)
            return np.concatenate([o, a], axis=1)
        return np.asarray(next_obs, dtype=np.float32).reshape(-1, self.obs_dim)

    def trajectory_inputs(self, traj: Any) -> np.ndarray:
        """Input rows of every transition of a trajectory."""
        obs = np.asarray(traj.obs)
        return self.inputs(obs[:-1], traj.acts, obs[1:])

    # -- torch --------------------------------------------------------------------
    def forward_members(self, x: th.Tensor) -> th.Tensor:
        """Per-member rewards ``(ensemble, n)`` for raw input rows ``x``."""
        z = (x - self.input_mean) / self.input_std
        return th.stack([m(z).squeeze(-1) for m in self.members])

    def forward(self, x: th.Tensor) -> th.Tensor:
        """Ensemble-mean reward ``(n,)`` for raw input rows ``x``."""
        return self.forward_members(x).mean(0)

    def predict(self, obs: Any, acts: Any, next_obs: Any) -> np.ndarray:
        """Batched rewards of transitions (s, a, s') as a float64 array ``(n,)``."""
        x = th.as_tensor(self.inputs(obs, acts, next_obs))
        with th.no_grad():
            return self.forward(x).double().numpy()

    def trajectory_return(self, traj: Any) -> float:
        """Sum of the learned reward over a trajectory's transitions."""
        with th.no_grad():
            return float(self.forward(th.as_tensor(self.trajectory_inputs(traj))).sum())

    def numpy_predictor(self) -> NumpyRewardPredictor:
        """A fast numpy snapshot of the current weights (used by the wrappers)."""
        return NumpyRewardPredictor(self)

    # -- save / load ----------------------------------------------------------------
    def manifest(self) -> Dict[str, Any]:
        return {
            "format": "s3rr_gym.LearnedReward",
            "format_version": FORMAT_VERSION,
            "package_version": package_version(),
            "env_id": self.env_id,
            "observation_space": {"shape": list(self.observation_space.shape), "dtype": str(self.observation_space.dtype)},
            "action_space": {"shape": list(self.action_space.shape), "dtype": str(self.action_space.dtype)},
            "architecture": {
                "hidden_sizes": list(self.hidden_sizes),
                "ensemble_size": self.ensemble_size,
                "use_actions": self.use_actions,
                "activation": "relu",
            },
        }

    def _tensors(self) -> Dict[str, np.ndarray]:
        t = {k: v.detach().cpu().numpy().copy() for k, v in self.state_dict().items()}
        for name, space in (("observation_space", self.observation_space), ("action_space", self.action_space)):
            t[f"{name}.low"] = np.asarray(space.low, dtype=np.float64)
            t[f"{name}.high"] = np.asarray(space.high, dtype=np.float64)
        return t

    def save(self, path: Union[str, os.PathLike]) -> Path:
        """Write ``reward.safetensors`` and ``reward.json`` into folder ``path``."""
        folder = Path(path)
        folder.mkdir(parents=True, exist_ok=True)
        blob = st_save_bytes(self._tensors())
        manifest = self.manifest()
        manifest["weights_sha256"] = hashlib.sha256(blob).hexdigest()
        manifest["manifest_sha256"] = _manifest_digest(manifest)
        _atomic_write(folder / WEIGHTS_FILE, blob)
        _atomic_write(folder / MANIFEST_FILE, json.dumps(manifest, indent=2).encode())
        return folder

    @classmethod
    def load(cls, path: Union[str, os.PathLike]) -> "LearnedReward":
        """Load a reward saved by :meth:`save` (or a run folder holding one).

        Raises:
            ArtifactError: missing files, bad JSON, wrong format version, a weights
                file whose hash does not match the manifest, or unexpected tensors.
        """
        folder = Path(path)
        if (folder / "reward" / MANIFEST_FILE).exists():
            folder = folder / "reward"
        mpath, wpath = folder / MANIFEST_FILE, folder / WEIGHTS_FILE
        for p in (mpath, wpath):
            if not p.is_file():
                raise ArtifactError(f"no saved reward at {folder}: {p.name} is missing")
        try:
            manifest = json.loads(mpath.read_text())
        except (UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise ArtifactError(f"{mpath} is not valid JSON: {exc}") from exc
        if not isinstance(manifest, dict) or manifest.get("format") != "s3rr_gym.LearnedReward":
            raise ArtifactError(f"{mpath} is not an s3rr_gym reward manifest")
        if manifest.get("format_version") != FORMAT_VERSION:
            raise ArtifactError(
                f"{mpath} has format_version {manifest.get('format_version')!r}; this "
                f"s3rr_gym reads version {FORMAT_VERSION}"
            )
        if manifest.get("manifest_sha256") != _manifest_digest(manifest):
            raise ArtifactError(
                f"{mpath} does not match its own SHA-256: the manifest was edited after "
                "saving; refusing to load it"
            )
        blob = wpath.read_bytes()
        if hashlib.sha256(blob).hexdigest() != manifest.get("weights_sha256"):
            raise ArtifactError(
                f"{wpath} does not match the SHA-256 in {mpath.name}: the file is corrupted "
                "or was modified after saving; refusing to load it"
            )
        try:
            tensors = st_load_bytes(blob)
            arch = manifest["architecture"]
            if arch.get("activation") != "relu":
                raise ArtifactError(
                    f"{mpath} asks for activation {arch.get('activation')!r}; this s3rr_gym "
                    "builds 'relu' nets only"
                )
            spaces = {}
            for name in ("observation_space", "action_space"):
                shape = tuple(manifest[name]["shape"])
                low, high = tensors.pop(f"{name}.low"), tensors.pop(f"{name}.high")
                if low.shape != shape or high.shape != shape:
                    raise ArtifactError(
                        f"{mpath} gives the {name} shape {shape}, but the saved bounds in "
                        f"{wpath.name} have shape {low.shape}"
                    )
                spaces[name] = gym.spaces.Box(
                    low.reshape(shape), high.reshape(shape), dtype=np.dtype(manifest[name]["dtype"])
                )
            _check_tensor_shapes(tensors, manifest, wpath)
            reward = cls(
                spaces["observation_space"], spaces["action_space"],
                hidden_sizes=arch["hidden_sizes"], ensemble_size=arch["ensemble_size"],
                use_actions=arch["use_actions"], env_id=manifest.get("env_id"),
            )
            expected = reward.state_dict()
            if set(tensors) != set(expected) or any(
                tuple(tensors[k].shape) != tuple(v.shape) for k, v in expected.items()
            ):
                raise ArtifactError(f"{wpath} holds tensors that do not match the manifest's architecture")
            reward.load_state_dict({k: th.from_numpy(np.ascontiguousarray(v)) for k, v in tensors.items()})
        except ArtifactError:
            raise
        except (SafetensorError, KeyError, TypeError, ValueError) as exc:
            raise ArtifactError(f"{folder} is not a valid saved reward: {type(exc).__name__}: {exc}") from exc
        return reward.eval()

    def check_spaces(self, observation_space: gym.Space, action_space: gym.Space) -> None:
        """Raise :class:`SpaceMismatchError` unless the env's spaces match this reward's."""
        obs = check_box_space(observation_space, "observation")
        act = check_box_space(action_space, "action")
        if obs.shape != self.observation_space.shape:
            raise SpaceMismatchError(
                f"the reward expects observations of shape {self.observation_space.shape} "
                f"but the env's observation space has shape {obs.shape}"
            )
        if act.shape != self.action_space.shape:
            raise SpaceMismatchError(
                f"the reward expects actions of shape {self.action_space.shape} but the "
                f"env's action space has shape {act.shape}"
            )


def _manifest_digest(manifest: Mapping[str, Any]) -> str:
    """SHA-256 of the manifest's canonical JSON, without the digest itself."""
    body = {k: v for k, v in manifest.items() if k != "manifest_sha256"}
    return hashlib.sha256(json.dumps(body, sort_keys=True).encode()).hexdigest()


def _check_tensor_shapes(tensors: Mapping[str, np.ndarray], manifest: Mapping[str, Any], wpath: Path) -> None:
    """Compare the saved tensors with the manifest's architecture before building it,
    so a manifest asking for a huge net fails without allocating one."""
    arch = manifest["architecture"]
    obs_dim = int(np.prod(manifest["observation_space"]["shape"]))
    act_dim = int(np.prod(manifest["action_space"]["shape"]))
    in_size = obs_dim + (act_dim if arch["use_actions"] else 0)
    sizes = [in_size, *[int(h) for h in arch["hidden_sizes"]], 1]
    expected = {"input_mean": (in_size,), "input_std": (in_size,)}
    for m in range(int(arch["ensemble_size"])):
        for i, (a, b) in enumerate(zip(sizes[:-1], sizes[1:])):
            expected[f"members.{m}.{2 * i}.weight"] = (b, a)
            expected[f"members.{m}.{2 * i}.bias"] = (b,)
    got = {k: tuple(v.shape) for k, v in tensors.items()}
    if got != expected:
        missing = sorted(set(expected) - set(got))[:3]
        extra = sorted(set(got) - set(expected))[:3]
        wrong = sorted(k for k in set(got) & set(expected) if got[k] != expected[k])[:3]
        raise ArtifactError(
            f"{wpath} holds tensors that do not match the manifest's architecture "
            f"(missing {missing}, unexpected {extra}, wrong shape {wrong})"
        )
