"""What identifies a fit's phase 1: the fingerprint a checkpoint is keyed by.

:func:`fit_arguments` renders the arguments that decide phase 1's result (demos, env,
degrader and its levels, AIRL and rollout settings, seed, package version) as JSON;
:func:`fingerprint` hashes them; :func:`diff_arguments` says what changed between two
fits, for the error that refuses a checkpoint of other arguments.
"""

from __future__ import annotations

import hashlib
import json
from typing import Any, Dict, List, Mapping, Sequence

import numpy as np
from imitation.data.types import Trajectory

from s3rr_gym._util import canonical_json, jsonable, package_version
from s3rr_gym.phase1.levels import DegradationContext, LevelSpec, LevelWork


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
        "degrader": {"name": degrader.name, "class": f"{cls.__module__}.{cls.__qualname__}", "config": degrader.config()},
        "levels": [{"eta": s.eta, "params": dict(s.params)} for s in specs],
        "airl": ctx.airl,
        "rollout": ctx.rollout,
        "seed": ctx.seed,
    })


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
