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
from s3rr_gym.config import MAX_ENSEMBLE_SIZE
from s3rr_gym.config import _sizes as _config_sizes
from s3rr_gym.config import _slope as _config_slope
from s3rr_gym.demos.convert import check_box_space
from s3rr_gym.errors import ArtifactError, ConfigError, NonFiniteWeightsError, SpaceMismatchError
from s3rr_gym.reward.predictor import NumpyRewardPredictor
from s3rr_gym.trust import file_env_id

FORMAT_VERSION = 1
WEIGHTS_FILE = "reward.safetensors"
MANIFEST_FILE = "reward.json"
#: The file a finished run-folder save writes last (:mod:`s3rr_gym.run_folder`): a folder
#: holding ``reward/`` and the run's other files without it (nor, from s3rr-gym 0.1,
#: ``report.json``) is an interrupted save, and its reward is not loaded from it.
RUN_MARKER = "run.json"
#: The other files of a run folder: beside ``reward/`` without the marker, a sign of an
#: interrupted save (a folder holding only ``reward/`` is just a reward in a folder).
RUN_FILES = ("dataset.npz", "curve.json", "diagnostics.json", "config.json")


def _mlp(in_size: int, hidden: Sequence[int], negative_slope: float = 0.0) -> nn.Sequential:
    layers: List[nn.Module] = []
    size = in_size
    for h in hidden:
        layers += [nn.Linear(size, h), nn.LeakyReLU(negative_slope) if negative_slope else nn.ReLU()]
        size = h
    layers.append(nn.Linear(size, 1))
    return nn.Sequential(*layers)


def _layer_sizes(name: str, value: Any) -> tuple:
    """Hidden widths, validated like the configs' (``()``: a linear reward)."""
    return _config_sizes(name, value)


def _slope(value: Any, hidden_sizes: Sequence[int]) -> float:
    """The hidden units' slope below zero, validated like the config's (0: ReLU)."""
    return _config_slope("negative_slope", value, hidden_sizes)


def _stats(name: str, value: Any, size: int) -> np.ndarray:
    arr = np.asarray(value, dtype=np.float64)
    if arr.size != size:
        raise ConfigError(f"{name} must hold {size} values (one per input), got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ConfigError(f"{name} must be finite, got NaN/inf values")
    return arr.reshape(size)


def _rows(value: Any, shape: tuple, flat: int, name: str, what: str) -> np.ndarray:
    """``value`` as ``(n, flat)`` float32 rows: one row of ``shape`` or a batch of them."""
    if value is None:
        raise SpaceMismatchError(f"{name} is None; this reward needs {what}")
    arr = np.asarray(value, dtype=np.float32)
    if arr.shape == tuple(shape) or (arr.ndim <= 1 and arr.size == flat):
        return arr.reshape(1, flat)
    if flat == 1 and arr.ndim == 1:  # a batch of scalars for a one-dimensional space
        return arr.reshape(len(arr), 1)
    if arr.ndim >= 1 and arr.shape[1:] == tuple(shape):
        return arr.reshape(len(arr), flat)
    if arr.ndim == 2 and arr.shape[1] == flat:
        return arr
    raise SpaceMismatchError(
        f"{name} has shape {arr.shape}, but the reward expects {what} of shape {tuple(shape)} "
        f"(one row) or (n, {', '.join(map(str, shape)) or flat}) (a batch)"
    )


class LearnedReward(nn.Module):
    """An ensemble of reward MLPs; the reward is the members' mean.

    State-only by default: the reward of a transition (s, a, s') is r(s'), the
    observation ``env.step`` returns. With ``use_actions=True`` it is r(s, a).

    Args:
        observation_space: the env's ``Box`` observation space.
        action_space: the env's ``Box`` action space.
        hidden_sizes: hidden layer widths of each member.
        negative_slope: the hidden units' slope below zero (0: ReLU; in [1e-4, 1): leaky
            ReLU; needs hidden layers).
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
        negative_slope: float = 0.0,
    ):
        super().__init__()
        self.observation_space = check_box_space(observation_space, "observation")
        self.action_space = check_box_space(action_space, "action")
        self.hidden_sizes = _layer_sizes("hidden_sizes", hidden_sizes)
        self.negative_slope = _slope(negative_slope, self.hidden_sizes)
        if isinstance(ensemble_size, bool) or not isinstance(ensemble_size, (int, np.integer)) or not (
            1 <= ensemble_size <= MAX_ENSEMBLE_SIZE
        ):
            raise ConfigError(f"ensemble_size must be an int between 1 and {MAX_ENSEMBLE_SIZE}, got {ensemble_size!r}")
        if not isinstance(use_actions, (bool, np.bool_)):
            raise ConfigError(f"use_actions must be True or False, got {use_actions!r}")
        self.use_actions = bool(use_actions)
        self.env_id = env_id
        self.obs_dim = int(np.prod(self.observation_space.shape))
        self.act_dim = int(np.prod(self.action_space.shape))
        self.in_size = self.obs_dim + (self.act_dim if self.use_actions else 0)
        self.members = nn.ModuleList(
            _mlp(self.in_size, self.hidden_sizes, self.negative_slope) for _ in range(int(ensemble_size))
        )
        mean = np.zeros(self.in_size) if input_mean is None else _stats("input_mean", input_mean, self.in_size)
        std = np.ones(self.in_size) if input_std is None else _stats("input_std", input_std, self.in_size)
        if np.any(std <= 0):
            raise ConfigError(f"input_std must be > 0 everywhere, got {std.min():g}")
        self.register_buffer("input_mean", th.as_tensor(mean, dtype=th.float32).reshape(self.in_size).clone())
        self.register_buffer("input_std", th.as_tensor(std, dtype=th.float32).reshape(self.in_size).clone())

    @property
    def ensemble_size(self) -> int:
        return len(self.members)

    # -- inputs -----------------------------------------------------------------
    def inputs(self, obs: Any, acts: Any, next_obs: Any) -> np.ndarray:
        """The net's input rows for a batch of transitions, ``(n, in_size)`` float32.

        Each argument is one row (the space's shape) or a batch of them
        (``(n, *shape)`` or ``(n, flat size)``); anything else is refused rather than
        reshaped into rows of another transition.

        Raises:
            SpaceMismatchError: an argument of the wrong width, or obs and acts of
                different lengths.
        """
        if self.use_actions:
            o = _rows(obs, self.observation_space.shape, self.obs_dim, "obs", "observations")
            a = _rows(acts, self.action_space.shape, self.act_dim, "acts", "actions")
            if len(o) != len(a):
                raise SpaceMismatchError(f"obs has {len(o)} rows but acts has {len(a)}; pass one action per observation")
            return np.concatenate([o, a], axis=1)
        return _rows(next_obs, self.observation_space.shape, self.obs_dim, "next_obs", "observations")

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

    def check_finite(self, when: str = "") -> None:
        """Raise :class:`NonFiniteWeightsError` if a weight or a normalisation statistic
        is NaN or inf (such a reward predicts NaN for every input).

        Args:
            when: where the check runs, for the message (e.g. ``"after phase 3"``).
        """
        bad = [k for k, v in self.state_dict().items() if not bool(th.isfinite(v).all())]
        if bad:
            raise NonFiniteWeightsError(
                f"the reward's {', '.join(bad[:4])}{' ...' if len(bad) > 4 else ''} hold NaN/inf "
                f"values{' ' + when if when else ''}: it would predict NaN everywhere; a regression "
                "that diverged needs a smaller regression learning_rate / init_std"
            )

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
                # a ReLU reward's manifest is what it was before leaky units existed
                **({"activation": "leaky_relu", "negative_slope": self.negative_slope}
                   if self.negative_slope else {"activation": "relu"}),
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
        self.check_finite("(refusing to save it)")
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
        """Load a reward saved by :meth:`save` (or a complete run folder holding one).

        Raises:
            ArtifactError: missing files, bad JSON, wrong format version, a weights
                file whose hash does not match the manifest, unexpected tensors, or a
                run folder whose save did not finish.
        """
        folder = Path(path)
        if (folder / "reward" / MANIFEST_FILE).exists():
            partial = any((folder / n).exists() for n in RUN_FILES)
            if partial and not (folder / RUN_MARKER).is_file() and not (folder / "report.json").is_file():
                raise ArtifactError(
                    f"{folder} is not a complete run folder: {RUN_MARKER} is missing, so its save "
                    f"was interrupted; fit again, or load the reward alone with "
                    f"LearnedReward.load('{folder / 'reward'}')"
                )
            folder = folder / "reward"
        mpath, wpath = folder / MANIFEST_FILE, folder / WEIGHTS_FILE
        for p in (mpath, wpath):
            if not p.is_file():
                raise ArtifactError(f"no saved reward at {folder}: {p.name} is missing")
        try:
            manifest = json.loads(mpath.read_text())
        except (UnicodeDecodeError, ValueError) as exc:  # JSONDecodeError, or an int past Python's digit limit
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
            try:
                _check_manifest_values(manifest, mpath)
            except ArtifactError as exc:
                raise ArtifactError(f"{folder} is not a valid saved reward: {exc}") from exc
            tensors = st_load_bytes(blob)
            arch = manifest["architecture"]
            spaces = {}
            for name in ("observation_space", "action_space"):
                shape = tuple(manifest[name]["shape"])
                low, high = tensors.pop(f"{name}.low"), tensors.pop(f"{name}.high")
                if low.shape != shape or high.shape != shape:
                    raise ArtifactError(
                        f"{mpath} gives the {name} shape {shape}, but the saved bounds in "
                        f"{wpath.name} have shape {low.shape}"
                    )
                dtype = np.dtype(manifest[name]["dtype"])
                # bounds in the space's own dtype: gymnasium 1.x warns when Box casts them
                spaces[name] = gym.spaces.Box(
                    low.reshape(shape).astype(dtype), high.reshape(shape).astype(dtype), dtype=dtype
                )
            _check_tensor_shapes(tensors, manifest, wpath)
            reward = cls(
                spaces["observation_space"], spaces["action_space"],
                hidden_sizes=arch["hidden_sizes"], ensemble_size=arch["ensemble_size"],
                use_actions=arch["use_actions"], env_id=manifest.get("env_id"),
                negative_slope=arch.get("negative_slope", 0.0),
            )
            expected = reward.state_dict()
            if set(tensors) != set(expected) or any(
                tuple(tensors[k].shape) != tuple(v.shape) for k, v in expected.items()
            ):
                raise ArtifactError(f"{wpath} holds tensors that do not match the manifest's architecture")
            reward.load_state_dict({k: th.from_numpy(np.ascontiguousarray(v)) for k, v in tensors.items()})
            try:
                reward.check_finite()
            except NonFiniteWeightsError as exc:
                raise ArtifactError(f"{wpath} holds a reward that cannot be used: {exc}") from exc
        except ArtifactError:
            raise
        except (SafetensorError, KeyError, TypeError, ValueError) as exc:
            raise ArtifactError(f"{folder} is not a valid saved reward: {type(exc).__name__}: {exc}") from exc
        except ConfigError as exc:  # a manifest asking for an architecture the class refuses
            raise ArtifactError(f"{mpath} describes an invalid reward: {exc}") from exc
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


#: The keys a manifest's ``architecture`` may hold.
ARCHITECTURE_KEYS = frozenset({"hidden_sizes", "ensemble_size", "use_actions", "activation", "negative_slope"})
#: The most elements a saved space may have (checked before anything is built).
MAX_SPACE_ELEMENTS = 1 << 20
_DTYPES = ("float16", "float32", "float64")


def _check_manifest_values(manifest: Mapping[str, Any], mpath: Path) -> None:
    """Types and bounds of every manifest value used to build the reward, checked
    before anything is allocated (a digest proves integrity, not authenticity)."""
    file_env_id(manifest.get("env_id"), str(mpath), plain=False)
    arch = manifest.get("architecture")
    if not isinstance(arch, dict):
        raise ArtifactError(f"{mpath}: architecture must be a JSON object")
    unknown = sorted(map(str, set(arch) - ARCHITECTURE_KEYS))
    if unknown:  # a typo, or a setting this version would ignore and build the wrong net
        raise ArtifactError(f"{mpath}: architecture has unknown key(s) {', '.join(unknown)[:80]}; this s3rr_gym "
                            f"reads {', '.join(sorted(ARCHITECTURE_KEYS))}")
    size = arch.get("ensemble_size")
    if isinstance(size, bool) or not isinstance(size, int) or not 1 <= size <= MAX_ENSEMBLE_SIZE:
        raise ArtifactError(f"{mpath}: ensemble_size must be an int between 1 and {MAX_ENSEMBLE_SIZE}, got "
                            f"{str(size)[:40]}")
    if not isinstance(arch.get("use_actions"), bool):
        raise ArtifactError(f"{mpath}: use_actions must be true or false, got {str(arch.get('use_actions'))[:40]}")
    try:
        _layer_sizes("hidden_sizes", arch.get("hidden_sizes"))
    except ConfigError as exc:
        raise ArtifactError(f"{mpath}: {exc}") from exc
    activation = arch.get("activation")
    if activation == "relu":
        if "negative_slope" in arch:
            raise ArtifactError(f"{mpath}: a 'relu' reward has no negative_slope")
    elif activation == "leaky_relu":
        try:
            if _slope(arch.get("negative_slope"), arch["hidden_sizes"]) == 0.0:
                raise ConfigError("negative_slope must be above 0 for a 'leaky_relu' reward, got 0")
        except ConfigError as exc:
            raise ArtifactError(f"{mpath}: {exc}") from exc
    else:
        raise ArtifactError(f"{mpath} asks for activation {str(activation)[:40]!r}; this s3rr_gym builds "
                            "'relu' and 'leaky_relu' nets only")
    for name in ("observation_space", "action_space"):
        space = manifest.get(name)
        shape = space.get("shape") if isinstance(space, dict) else None
        if not (isinstance(shape, list) and len(shape) <= 8 and all(
                isinstance(n, int) and not isinstance(n, bool) and 0 < n <= MAX_SPACE_ELEMENTS for n in shape)
                and int(np.prod(shape, dtype=object)) <= MAX_SPACE_ELEMENTS):
            raise ArtifactError(f"{mpath}: {name}.shape must be a list of at most 8 positive ints with at most "
                                f"{MAX_SPACE_ELEMENTS:,} elements in all, got {str(shape)[:60]}")
        if space.get("dtype") not in _DTYPES:
            raise ArtifactError(f"{mpath}: {name}.dtype must be one of {', '.join(_DTYPES)}, got "
                                f"{str(space.get('dtype'))[:40]!r}")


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
