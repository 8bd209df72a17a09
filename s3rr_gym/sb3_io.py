"""Stable-Baselines3 model zips read without unpickling anything.

An SB3 ``.zip`` holds a JSON ``data`` file whose non-JSON entries (the policy class,
the spaces, the schedules, ``policy_kwargs`` with classes in it, buffers) are
*cloudpickled*, plus ``.pth`` files for ``torch.load``. ``BaseAlgorithm.load`` would
unpickle them: a crafted file runs code. :func:`load_model` instead

1. checks the zip (member count and sizes bounded; damaged → :class:`ArtifactError`
   saying "damaged" and naming the file);
2. loads every ``.pth`` member with ``torch.load(weights_only=True)`` first (tensors
   and plain containers only; once that succeeds the same bytes hold nothing else);
3. hands SB3's public ``custom_objects`` hook a replacement for **every** pickled
   entry, so SB3's loader never calls cloudpickle: the algorithm and the policy class
   come from fixed tables (:data:`ALGORITHMS`, the algorithm's ``policy_aliases``), the
   spaces and ``policy_kwargs`` from the caller (who read them from JSON or from the
   env), schedules become constants, run-time state (``_last_obs``, episode buffers)
   is dropped; sizes the JSON gives (``n_steps`` × ``n_envs``, layer widths) are
   bounded first, and an off-policy model gets a one-step replay buffer (a loaded
   model acts; it is not meant to continue training).

``policy_kwargs`` holding classes are written as plain JSON by :func:`plain_kwargs`
(``{"$class": "torch.nn.modules.activation.ReLU"}``) and read back by
:func:`kwargs_from_plain` through the table :func:`known_classes`; anything else is
refused. ``trust_pickle=True`` (what ``--trust-pickle`` passes) falls back to SB3's own
loader for files you made or trust, e.g. an rl-zoo agent whose ``policy_kwargs`` only
exist pickled.

Example:
    >>> sorted(ALGORITHMS)
    ['A2C', 'DDPG', 'PPO', 'SAC', 'TD3']
    >>> kwargs_from_plain(plain_kwargs({"activation_fn": th.nn.Tanh, "net_arch": [8]}), "x")
    {'activation_fn': <class 'torch.nn.modules.activation.Tanh'>, 'net_arch': [8]}
"""

from __future__ import annotations

import functools
import importlib
import io
import json
import re
import zipfile
import zlib
from typing import Any, Dict, Mapping, Optional, Type

import gymnasium as gym
import numpy as np
import torch as th
from stable_baselines3 import A2C, DDPG, PPO, SAC, TD3
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.type_aliases import TrainFreq, TrainFrequencyUnit
from stable_baselines3.common.utils import get_schedule_fn

from s3rr_gym._util import preserved_global_rng
from s3rr_gym.errors import ArtifactError, SerializationError, SpaceMismatchError

#: The algorithms a stored model may name (nothing else is ever imported from a file).
ALGORITHMS: Dict[str, Type[BaseAlgorithm]] = {"PPO": PPO, "SAC": SAC, "TD3": TD3, "A2C": A2C, "DDPG": DDPG}
#: Names checkpoints of s3rr-gym 0.1 wrote ("module:qualname") → the table's key.
_LEGACY_NAMES = {f"{c.__module__}:{c.__qualname__}": n for n, c in ALGORITHMS.items()}
#: Caps checked before anything is decompressed.
MAX_ZIP_MEMBERS = 64
MAX_ZIP_BYTES = 1 << 31
_MISSING: Any = object()
_L1ADAM_MODULE = "s3rr_gym.degraders.weight_sparsity"
_SCHEDULES = ("lr_schedule", "clip_range", "clip_range_vf")


def _qualified(cls: type) -> str:
    return f"{cls.__module__}.{cls.__qualname__}"


@functools.lru_cache(maxsize=1)
def known_classes() -> Dict[str, type]:
    """The classes ``policy_kwargs`` may name in a stored model (activations,
    optimisers, SB3's feature extractors, imitation's normalising extractor, the
    package's ``L1Adam``)."""
    from imitation.policies.base import NormalizeFeaturesExtractor
    from imitation.util import networks
    from stable_baselines3.common import torch_layers

    # the package's own optimiser lives in a higher layer: looked up by this fixed name
    # (never by a name read from a file), when a stored model names it
    l1adam = importlib.import_module(_L1ADAM_MODULE).L1Adam
    nn, optim = th.nn, th.optim
    classes = [
        nn.ReLU, nn.Tanh, nn.ELU, nn.LeakyReLU, nn.GELU, nn.SiLU, nn.Sigmoid, nn.Identity, nn.Softplus,
        optim.Adam, optim.AdamW, optim.SGD, optim.RMSprop, l1adam,
        torch_layers.FlattenExtractor, torch_layers.NatureCNN, torch_layers.CombinedExtractor,
        NormalizeFeaturesExtractor, networks.RunningNorm, nn.BatchNorm1d, nn.LayerNorm,
    ]
    return {_qualified(c): c for c in classes}



def algorithm_name(model: Any) -> str:
    """The :data:`ALGORITHMS` key of ``model``'s class.

    Raises:
        SerializationError: an algorithm outside the table (it could not be read back
            without importing code named by a file).
    """
    for name, cls in ALGORITHMS.items():
        if type(model) is cls:
            return name
    raise SerializationError(
        f"a {type(model).__qualname__} model cannot be stored: stored models are read back only as one "
        f"of {', '.join(ALGORITHMS)}"
    )


def algorithm(name: Any, where: str) -> Type[BaseAlgorithm]:
    """The algorithm class a file names (a key of :data:`ALGORITHMS`; never imported).

    Raises:
        ArtifactError: any other name.
    """
    key = _LEGACY_NAMES.get(name, name) if isinstance(name, str) else None
    if key not in ALGORITHMS:
        raise ArtifactError(f"{where} names the algorithm {str(name)[:80]!r}; stored models may only be one of "
                            f"{', '.join(ALGORITHMS)} (nothing named by a file is imported)")
    return ALGORITHMS[key]


def plain_kwargs(value: Any, where: str = "policy_kwargs") -> Any:
    """``value`` as plain JSON, classes as ``{"$class": name}`` from :func:`known_classes`.

    Raises:
        SerializationError: a class outside the table or an object JSON cannot hold.
    """
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    if isinstance(value, type):
        name = _qualified(value)
        if name not in known_classes():
            raise SerializationError(f"{where} holds the class {name}, which a stored model cannot name; "
                                     f"known: {', '.join(sorted(known_classes()))}")
        return {"$class": name}
    if isinstance(value, Mapping):
        bad = [k for k in value if not isinstance(k, str)]
        if bad or "$class" in value:
            raise SerializationError(f"{where} has a key {(bad or ['$class'])[0]!r} a stored model cannot hold")
        return {k: plain_kwargs(v, f"{where}[{k!r}]") for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return {"$tuple": [plain_kwargs(v, where) for v in value]} if isinstance(value, tuple) else \
            [plain_kwargs(v, where) for v in value]
    raise SerializationError(f"{where} holds a {type(value).__qualname__}, which a stored model cannot hold")


def kwargs_from_plain(tree: Any, where: str, _depth: int = 0) -> Any:
    """Undo :func:`plain_kwargs` (classes only from the table).

    Raises:
        ArtifactError: an unknown class name or a tree nested deeper than 32 levels.
    """
    if _depth > 32:
        raise ArtifactError(f"{where}: policy settings nested too deeply")
    if isinstance(tree, list):
        return [kwargs_from_plain(v, where, _depth + 1) for v in tree]
    if isinstance(tree, dict):
        if set(tree) == {"$class"}:
            cls = known_classes().get(tree["$class"]) if isinstance(tree["$class"], str) else None
            if cls is None:
                raise ArtifactError(f"{where} names the class {str(tree['$class'])[:80]!r}, which is not one "
                                    f"s3rr_gym restores; known: {', '.join(sorted(known_classes()))}")
            return cls
        if set(tree) == {"$tuple"} and isinstance(tree["$tuple"], list):
            return tuple(kwargs_from_plain(v, where, _depth + 1) for v in tree["$tuple"])
        return {str(k): kwargs_from_plain(v, where, _depth + 1) for k, v in tree.items()}
    if tree is None or isinstance(tree, (bool, int, float, str)):
        return tree
    raise ArtifactError(f"{where}: unexpected {type(tree).__name__} in policy settings")


def _damaged(where: str, exc: BaseException) -> ArtifactError:
    return ArtifactError(f"{where} is damaged: it is not a readable SB3 model zip ({type(exc).__name__}: "
                         f"{str(exc)[:120]})")


def read_zip_data(blob: bytes, where: str) -> Dict[str, Any]:
    """The JSON ``data`` of an SB3 zip (members bounded, nothing unpickled).

    Raises:
        ArtifactError: damaged, oversized or not an SB3 zip.
    """
    try:
        with zipfile.ZipFile(io.BytesIO(blob)) as z:
            infos = z.infolist()
            if len(infos) > MAX_ZIP_MEMBERS or sum(i.file_size for i in infos) > MAX_ZIP_BYTES:
                raise ArtifactError(f"{where} holds {len(infos)} members of "
                                    f"{sum(i.file_size for i in infos):,} bytes: more than an SB3 model (refused)")
            data = json.loads(z.read("data"))
            pths = {i.filename: z.read(i.filename) for i in infos if i.filename.endswith(".pth")}
    except ArtifactError:
        raise
    except KeyError as exc:
        raise ArtifactError(f"{where} is not a Stable-Baselines3 model zip: it has no 'data' member") from exc
    except (zipfile.BadZipFile, zlib.error, EOFError, OSError, ValueError, UnicodeDecodeError,
            NotImplementedError, RuntimeError) as exc:
        raise _damaged(where, exc) from exc
    if not isinstance(data, dict):
        raise ArtifactError(f"{where} is damaged: its 'data' member is not a JSON object")
    for name, raw in pths.items():
        try:
            th.load(io.BytesIO(raw), map_location="cpu", weights_only=True)
        except Exception as exc:  # torch raises UnpicklingError, RuntimeError, ... on foreign content
            raise ArtifactError(f"{where}: its member {name} holds more than tensors ({type(exc).__name__}); "
                                "refused, since loading it would unpickle arbitrary objects") from exc
    return data


_NUMBER = re.compile(r"[-+]?(?:inf|nan|\d+\.?\d*(?:e[-+]?\d+)?|\.\d+(?:e[-+]?\d+)?)", re.IGNORECASE)
MAX_SPACE_SIZE = 1 << 20


def _box_from_entry(entry: Mapping[str, Any], key: str, where: str) -> gym.spaces.Box:
    """A Box rebuilt from the plain text SB3 writes beside a pickled space (shape,
    dtype, low, high); refused when that text is not a complete Box."""
    shape, dtype = entry.get("_shape"), entry.get("dtype")
    ok = ("gymnasium.spaces.box.Box" in str(entry.get(":type:", "")) and isinstance(shape, list)
          and all(isinstance(n, int) and not isinstance(n, bool) and n > 0 for n in shape)
          and dtype in ("float32", "float64") and int(np.prod(shape)) <= MAX_SPACE_SIZE)
    if ok:
        bounds = []
        for side in ("low", "high"):
            text = str(entry.get(side, ""))
            values = [float(v) for v in _NUMBER.findall(text)] if "..." not in text else []
            if len(values) == 1:
                values = values * int(np.prod(shape))
            bounds.append(values)
        if all(len(b) == int(np.prod(shape)) for b in bounds):
            low, high = (np.array(b, dtype=dtype).reshape(shape) for b in bounds)
            if np.all(low <= high):
                return gym.spaces.Box(low, high, dtype=np.dtype(dtype))
    raise ArtifactError(f"{where}: its {key} is stored only as a pickle (no plain Box text); pass the env's "
                        "spaces, or trust_pickle=True for a file you trust")


def _policy_class(algo: Type[BaseAlgorithm], entry: Mapping[str, Any], where: str) -> type:
    module, init = str(entry.get("__module__", "")), str(entry.get("__init__", ""))
    for cls in dict(algo.policy_aliases).values():
        if cls.__module__ == module and init.startswith(f"<function {cls.__qualname__}.__init__ "):
            return cls
    for alias in ("MlpPolicy",):  # a class defined without its own __init__ (SB3 aliases)
        cls = algo.policy_aliases.get(alias)
        if cls is not None and cls.__module__ == module and not init:
            return cls
    raise ArtifactError(f"{where} names a policy class of module {module[:80]!r} that is not one of "
                        f"{algo.__name__}'s policies ({', '.join(sorted(algo.policy_aliases))})")


#: Bounds on the settings a stored model's JSON may give (checked before SB3 builds it).
MAX_WIDTH = 16_384
MAX_ROLLOUT = 1 << 22
MAX_ENVS = 1024


def _check_sizes(tree: Any, where: str, depth: int = 0) -> None:
    """Every int in ``policy_kwargs`` within [-MAX_WIDTH, MAX_WIDTH], lists short."""
    if depth > 32:
        raise ArtifactError(f"{where}: policy settings nested too deeply")
    if isinstance(tree, bool) or tree is None:
        return
    if isinstance(tree, int) and abs(tree) > MAX_WIDTH:
        raise ArtifactError(f"{where}: the policy setting {tree} exceeds {MAX_WIDTH:,} (a layer that wide would "
                            "exhaust memory); refused")
    if isinstance(tree, (list, tuple)):
        if len(tree) > 64:
            raise ArtifactError(f"{where}: a policy setting lists {len(tree)} items (at most 64)")
        for v in tree:
            _check_sizes(v, where, depth + 1)
    elif isinstance(tree, Mapping):
        for v in tree.values():
            _check_sizes(v, where, depth + 1)


def _check_buffers(data: Mapping[str, Any], where: str) -> None:
    def number(key: str, default: int) -> int:
        v = data.get(key, default)
        if isinstance(v, bool) or not isinstance(v, int) or v < 0:
            raise ArtifactError(f"{where}: {key} must be a non-negative int, got {str(v)[:40]}")
        return v

    n_envs = number("n_envs", 1)
    if n_envs > MAX_ENVS:
        raise ArtifactError(f"{where}: n_envs {n_envs:,} exceeds {MAX_ENVS:,}; refused")
    if number("n_steps", 1) * max(n_envs, 1) > MAX_ROLLOUT:
        raise ArtifactError(f"{where}: a rollout of n_steps x n_envs = {data.get('n_steps')} x {n_envs} exceeds "
                            f"{MAX_ROLLOUT:,} steps (it would be allocated on loading); refused")


def load_model(blob: bytes, algo: Type[BaseAlgorithm], *, where: str,
               observation_space: Optional[gym.Space], action_space: Optional[gym.Space],
               policy_kwargs: Any = _MISSING, schedules: Optional[Mapping[str, float]] = None,
               trust_pickle: bool = False) -> BaseAlgorithm:
    """An SB3 model from its zip bytes, on the CPU, without unpickling (module docstring).

    Args:
        blob: the zip's bytes.
        algo: its algorithm (from :func:`algorithm`).
        where: the file, for messages.
        observation_space, action_space: the model's spaces (from JSON or the env).
        policy_kwargs: the policy settings (classes already resolved); needed when the
            zip holds them pickled.
        schedules: constants for ``lr_schedule`` / ``clip_range`` / ``clip_range_vf``
            (missing: the zip's ``learning_rate`` / SB3's default 0.2 / off).
        trust_pickle: use SB3's own loader (unpickles; only for files you trust).

    Raises:
        ArtifactError: a damaged or foreign zip, or one that needs settings only a
            pickle holds (the message names ``trust_pickle``).
    """
    data = read_zip_data(blob, where)
    custom: Dict[str, Any] = {}
    if not trust_pickle:
        _check_buffers(data, where)
        _check_sizes(policy_kwargs if policy_kwargs is not _MISSING else data.get("policy_kwargs"), where)
        if "buffer_size" in data:  # a loaded model acts: no replay buffer of its training size
            custom["buffer_size"] = 1
        schedules = dict(schedules or {})
        lr = data.get("learning_rate")
        defaults = {"lr_schedule": lr if isinstance(lr, (int, float)) and not isinstance(lr, bool) else 0.0,
                    "clip_range": 0.2}
        for key, entry in data.items():
            if not (isinstance(entry, dict) and ":serialized:" in entry):
                continue
            if key == "policy_class":
                custom[key] = _policy_class(algo, entry, where)
            elif key in ("observation_space", "action_space"):
                space = observation_space if key == "observation_space" else action_space
                if space is None:
                    space = _box_from_entry(entry, key, where)
                stored = entry.get("_shape")
                if isinstance(stored, list) and tuple(stored) != tuple(getattr(space, "shape", ()) or ()):
                    what = key.split("_")[0]
                    raise SpaceMismatchError(f"{where} expects {what}s of shape {tuple(stored)} but the env's "
                                             f"{what} space has shape {getattr(space, 'shape', None)}")
                custom[key] = space
            elif key == "policy_kwargs":
                if policy_kwargs is _MISSING:
                    raise ArtifactError(
                        f"{where} holds its policy settings (policy_kwargs) only as a pickle, which s3rr_gym does "
                        "not unpickle; if you made this file or trust its source, pass trust_pickle=True "
                        "(--trust-pickle on the command line)")
                custom[key] = dict(policy_kwargs or {})
            elif key in _SCHEDULES:
                value = schedules.get(key, defaults.get(key))
                custom[key] = None if value is None else get_schedule_fn(float(value))
            elif key == "train_freq":  # off-policy: a loaded agent acts; training settings are SB3's defaults
                custom[key] = TrainFreq(1, TrainFrequencyUnit.STEP)
            elif key == "target_entropy":
                custom[key] = "auto"
            else:  # run-time state and buffer classes: SB3 rebuilds them (None = its default)
                custom[key] = None
        if policy_kwargs is not _MISSING and "policy_kwargs" not in custom:
            custom["policy_kwargs"] = dict(policy_kwargs or {})
    try:
        with preserved_global_rng():  # SB3's load reseeds the global RNGs
            model = algo.load(io.BytesIO(blob), device="cpu", custom_objects=custom)
    except Exception as exc:  # SB3 raises many kinds on a damaged or foreign file
        raise ArtifactError(f"cannot load {where} as an SB3 {algo.__name__} model "
                            f"({type(exc).__name__}: {str(exc)[:160]})") from exc
    return model
