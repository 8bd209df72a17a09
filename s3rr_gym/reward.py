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

from s3rr_gym._io import atomic_write as _atomic_write
from s3rr_gym.data import check_box_space
from s3rr_gym.errors import ArtifactError, SpaceMismatchError

FORMAT_VERSION = 1
WEIGHTS_FILE = "reward.safetensors"
MANIFEST_FILE = "reward.json"
#: The file a finished run-folder save writes last (:mod:`s3rr_gym.run_folder`): a folder
#: holding ``reward/`` without it (nor, from s3rr-gym 0.1, ``report.json``) is an
#: interrupted save, and its reward is not loaded from it.
RUN_MARKER = "run.json"


def _package_version() -> str:
    from s3rr_gym import __version__

    return __version__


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

    def numpy_predictor(self) -> "NumpyRewardPredictor":
        """A fast numpy snapshot of the current weights (used by the wrappers)."""
        return NumpyRewardPredictor(self)

    # -- save / load ----------------------------------------------------------------
    def manifest(self) -> Dict[str, Any]:
        return {
            "format": "s3rr_gym.LearnedReward",
            "format_version": FORMAT_VERSION,
            "package_version": _package_version(),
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
        """Load a reward saved by :meth:`save` (or a complete run folder holding one).

        Raises:
            ArtifactError: missing files, bad JSON, wrong format version, a weights
                file whose hash does not match the manifest, unexpected tensors, or a
                run folder whose save did not finish.
        """
        folder = Path(path)
        if (folder / "reward" / MANIFEST_FILE).exists():
            if not (folder / RUN_MARKER).is_file() and not (folder / "report.json").is_file():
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


class _SingleThreadedBlas:
    """Run numpy's OpenBLAS on one thread for the duration of a small product.

    A wrapper's batch (a few envs × 256 units) is far too small to split across
    threads, and when the other cores are busy (the RL update, other envs) OpenBLAS's
    threads wait on each other: measured here with one core busy, 8 × 2×256 rewards
    took 242 µs with 2 BLAS threads and 83 µs with 1. The previous thread count is
    restored on exit, so nothing outlasts the call. A BLAS other than OpenBLAS (or
    none found) is left alone.
    """

    def __init__(self) -> None:
        self._ready = False
        self._get = self._set = None

    def _find(self) -> None:
        self._ready = True
        try:
            import ctypes

            from threadpoolctl import threadpool_info
        except ImportError:
            return
        for lib in threadpool_info():
            if lib.get("internal_api") != "openblas" or "numpy" not in str(lib.get("filepath", "")):
                continue
            try:
                dll = ctypes.CDLL(lib["filepath"])
            except OSError:
                return
            for prefix in ("openblas", "scipy_openblas"):
                for suffix in ("", "64_"):
                    get = getattr(dll, f"{prefix}_get_num_threads{suffix}", None)
                    set_ = getattr(dll, f"{prefix}_set_num_threads{suffix}", None)
                    if get is not None and set_ is not None:
                        self._get, self._set = get, set_
                        return

    def __enter__(self) -> None:
        if not self._ready:
            self._find()
        if self._set is not None:
            self._old = self._get()
            if self._old != 1:
                self._set(1)

    def __exit__(self, *exc: Any) -> None:
        if self._set is not None and self._old != 1:
            self._set(self._old)


_single_threaded_blas = _SingleThreadedBlas()


class NumpyRewardPredictor:
    """A numpy copy of a :class:`LearnedReward`'s weights for per-step use.

    torch's per-call overhead (≈ 190 µs a step at batch 1) dominates a small MLP; the
    same maths in numpy float32 costs a few µs. The input standardisation is folded
    into the first layer, the members' first layers are fused into one matrix and
    their last layers into one vector (the ensemble mean is linear); only the middle
    layers run per member. Batch 1 (one env step) takes a path with preallocated
    buffers.
    """

    def __init__(self, reward: LearnedReward):
        self.use_actions = reward.use_actions
        self.inputs = reward.inputs
        mean = reward.input_mean.detach().cpu().numpy().astype(np.float64)
        std = reward.input_std.detach().cpu().numpy().astype(np.float64)
        layers = [[m for m in member if isinstance(m, nn.Linear)] for member in reward.members]
        m_count = len(layers)
        self.n_members = m_count

        def w(layer):
            return layer.weight.detach().cpu().numpy().astype(np.float64).T

        def b(layer):
            return layer.bias.detach().cpu().numpy().astype(np.float64)

        # (x - m)/s @ W + b  =  x @ (W/s) + (b - (m/s) @ W)
        w0 = np.concatenate([w(ls[0]) for ls in layers], axis=1)
        b0 = np.concatenate([b(ls[0]) for ls in layers])
        self.w0 = np.ascontiguousarray(w0 / std[:, None], dtype=np.float32)
        self.b0 = (b0 - (mean / std) @ w0).astype(np.float32)
        self.widths = [ls[0].out_features for ls in layers[:1]] + [
            layers[0][i].out_features for i in range(1, len(layers[0]) - 1)
        ]
        # middle layers: per member, kept as (W, b) pairs
        self.middle = [
            [(np.ascontiguousarray(w(ls[i]), dtype=np.float32), b(ls[i]).astype(np.float32)) for ls in layers]
            for i in range(1, len(layers[0]) - 1)
        ]
        # last layer: mean_m (h_m . v_m + c_m) = h_flat . (v_flat / M) + mean(c)
        self.w_last = (np.concatenate([w(ls[-1])[:, 0] for ls in layers]) / m_count).astype(np.float32)
        self.b_last = float(np.mean([b(ls[-1])[0] for ls in layers]))
        self._build_single(m_count)

    def _build_single(self, m_count: int) -> None:
        """Batch-1 form: every bias folded into its matrix through a constant unit.

        The input gets a trailing 1 and each member's hidden block a unit that is
        always 1 (zero weights, bias 1, unchanged by ReLU), so a layer is one ``dot``
        and one in-place ReLU: per-call overhead, not arithmetic, dominates here.
        """
        d = self.w0.shape[0]
        self._x1 = np.ones(d + 1, dtype=np.float32)
        blocks = []
        for layer_i, width in enumerate(self.widths):
            if layer_i == 0:
                w = np.zeros((d + 1, m_count * (width + 1)), dtype=np.float32)
                for m in range(m_count):
                    cols = slice(m * (width + 1), m * (width + 1) + width)
                    w[:d, cols] = self.w0[:, m * width:(m + 1) * width]
                    w[d, cols] = self.b0[m * width:(m + 1) * width]
                    w[d, m * (width + 1) + width] = 1.0
                blocks.append([w])
            else:
                width_in = self.widths[layer_i - 1]
                per_member = []
                for wm, bm in self.middle[layer_i - 1]:
                    w = np.zeros((width_in + 1, width + 1), dtype=np.float32)
                    w[:width_in, :width] = wm
                    w[width_in, :width] = bm
                    w[width_in, width] = 1.0
                    per_member.append(w)
                blocks.append(per_member)
        last_width = self.widths[-1]
        w_last = np.zeros(m_count * (last_width + 1), dtype=np.float32)
        for m in range(m_count):
            w_last[m * (last_width + 1):m * (last_width + 1) + last_width] = (
                self.w_last[m * last_width:(m + 1) * last_width]
            )
        # the constant units carry the mean of the last biases
        w_last[last_width::last_width + 1] = self.b_last / m_count
        self._blocks = blocks
        self._w_last1 = w_last
        self._h1 = [np.empty(m_count * (w + 1), dtype=np.float32) for w in self.widths]
        self._zero = np.float32(0.0)

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """Ensemble-mean reward ``(n,)`` (float64) of raw input rows ``x``."""
        x = np.asarray(x, dtype=np.float32)
        if len(x) == 1:
            return np.array([self._one(x[0])])
        if len(x) > 256:  # large batches (offline scoring) may use every BLAS thread
            return self._batch(x)
        with _single_threaded_blas:
            return self._batch(x)

    def _batch(self, x: np.ndarray) -> np.ndarray:
        h = x @ self.w0
        h += self.b0
        np.maximum(h, 0.0, out=h)
        for li, layer in enumerate(self.middle):
            width_in, width_out = self.widths[li], self.widths[li + 1]
            nxt = np.empty((len(x), self.n_members * width_out), dtype=np.float32)
            for m, (wm, bm) in enumerate(layer):
                out = h[:, m * width_in:(m + 1) * width_in] @ wm
                out += bm
                nxt[:, m * width_out:(m + 1) * width_out] = out
            np.maximum(nxt, 0.0, out=nxt)
            h = nxt
        return (h @ self.w_last).astype(np.float64) + self.b_last

    def single(self, x: np.ndarray) -> float:
        """The reward of one raw input row (1-d, any float dtype), as a float."""
        return self._one(x)

    def _one(self, x: np.ndarray) -> float:
        xa = self._x1
        xa[:-1] = x
        h = self._h1[0]
        np.dot(xa, self._blocks[0][0], out=h)
        np.maximum(h, self._zero, out=h)
        for li in range(1, len(self._blocks)):
            nxt = self._h1[li]
            wi, wo = self.widths[li - 1] + 1, self.widths[li] + 1
            for m, wm in enumerate(self._blocks[li]):
                np.dot(h[m * wi:(m + 1) * wi], wm, out=nxt[m * wo:(m + 1) * wo])
            np.maximum(nxt, self._zero, out=nxt)
            h = nxt
        return float(np.dot(h, self._w_last1))

    def predict(self, obs: Any, acts: Any, next_obs: Any) -> np.ndarray:
        return self(self.inputs(obs, acts, next_obs))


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
