"""Phase 1's product: the degraded trajectories, each with its level, true return and
return under the reference reward (what phase 2 fits and phase 3 regresses on), and
its file, ``dataset.npz`` (:func:`save_dataset` / :func:`load_dataset`): the demo
layout of :mod:`s3rr_gym.demos.formats` plus one ``eta``, ``reference_return``,
``true_return`` and ``source`` entry per trajectory."""

from __future__ import annotations

import dataclasses
import os
import zipfile
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator, Sequence, Tuple, Union, overload

import numpy as np
from imitation.data.types import TrajectoryWithRew

from s3rr_gym.demos.formats import load_npz, save_npz
from s3rr_gym.errors import ArtifactError
from s3rr_gym.trust import damaged

__all__ = ["DegradationDataset", "DegradedTrajectory", "load_dataset", "save_dataset"]

PathLike = Union[str, os.PathLike]


@dataclass(frozen=True)
class DegradedTrajectory:
    """One rollout of a degraded policy.

    Attributes:
        eta: degradation level in [0, 1] (0 = best, 1 = most degraded).
        trajectory: the rollout, with the env's true reward in ``rews``.
        reference_return: the return under the reference (initial AIRL) reward.
        source: the degrader that made it (e.g. ``"noise"``).
    """

    eta: float
    trajectory: TrajectoryWithRew
    reference_return: float
    source: str = ""

    @property
    def true_return(self) -> float:
        """The env's ground-truth return of the trajectory."""
        return float(np.sum(self.trajectory.rews))


class DegradationDataset(Sequence[DegradedTrajectory]):
    """An immutable sequence of :class:`DegradedTrajectory` with level helpers.

    Example:
        >>> ds = DegradationDataset([])
        >>> len(ds), ds.levels
        (0, ())
    """

    def __init__(self, items: Sequence[DegradedTrajectory]):
        self._items: Tuple[DegradedTrajectory, ...] = tuple(items)

    @overload
    def __getitem__(self, i: int) -> DegradedTrajectory: ...
    @overload
    def __getitem__(self, i: slice) -> "DegradationDataset": ...

    def __getitem__(self, i):
        if isinstance(i, slice):
            return DegradationDataset(self._items[i])
        return self._items[i]

    def __len__(self) -> int:
        return len(self._items)

    def __iter__(self) -> Iterator[DegradedTrajectory]:
        return iter(self._items)

    def __repr__(self) -> str:
        return f"DegradationDataset({len(self)} trajectories, {len(self.levels)} levels)"

    @property
    def levels(self) -> Tuple[float, ...]:
        """The distinct degradation levels, ascending."""
        return tuple(sorted({d.eta for d in self._items}))

    def at(self, eta: float) -> "DegradationDataset":
        """The trajectories at level ``eta``."""
        return DegradationDataset([d for d in self._items if d.eta == eta])

    def level_means(self, which: str = "reference") -> Tuple[np.ndarray, np.ndarray]:
        """(levels, mean return per level) for ``which`` in {"reference", "true"}."""
        if which not in ("reference", "true"):
            raise ValueError(f"which must be 'reference' or 'true', got {which!r}")
        levels = np.array(self.levels, dtype=np.float64)
        key = (lambda d: d.reference_return) if which == "reference" else (lambda d: d.true_return)
        means = np.array([np.mean([key(d) for d in self.at(e)]) for e in levels])
        return levels, means

    def with_source(self, source: str) -> "DegradationDataset":
        """A copy whose items carry ``source``."""
        return DegradationDataset([dataclasses.replace(d, source=source) for d in self._items])


def save_dataset(path: PathLike, dataset: Sequence[DegradedTrajectory]) -> Path:
    """``dataset.npz``: the trajectories in the demo layout (``obs_i``, ``acts_i``,
    ``rews_i``, ``terminal_i``) plus one entry per trajectory in ``eta``,
    ``reference_return``, ``true_return`` and ``source``."""
    items = list(dataset)
    return save_npz(
        path, [d.trajectory for d in items],
        eta=np.array([d.eta for d in items], dtype=np.float64),
        reference_return=np.array([d.reference_return for d in items], dtype=np.float64),
        true_return=np.array([d.true_return for d in items], dtype=np.float64),
        source=np.array([str(d.source) for d in items]),
    )


def load_dataset(path: PathLike) -> DegradationDataset:
    """Read a file written by :func:`save_dataset` back into a dataset (values checked:
    nothing is unpickled and every number is bounded).

    Raises:
        ArtifactError: missing, non-finite or out-of-range per-trajectory entries
            (η outside [0, 1]).
        InvalidDemonstrationsError: malformed or damaged trajectories.
    """
    p = Path(path)
    trajs = load_npz(p)
    try:
        with np.load(p, allow_pickle=False) as z:
            missing = [k for k in ("eta", "reference_return") if k not in z.files]
            if missing:
                raise ArtifactError(f"{p} is not a run's dataset: it lacks {', '.join(missing)}")
            eta = np.asarray(z["eta"])
            ref = np.asarray(z["reference_return"])
            source = np.asarray(z["source"]) if "source" in z.files else np.array([""] * len(trajs))
    except (OSError, ValueError, EOFError, zipfile.BadZipFile, zlib.error, MemoryError) as exc:
        if isinstance(exc, ArtifactError):
            raise
        raise damaged(p, exc, ".npz file") from exc
    if eta.ndim != 1 or ref.ndim != 1 or source.ndim != 1 or eta.dtype.kind not in "fiu" \
            or ref.dtype.kind not in "fiu" or source.dtype.kind != "U":
        raise ArtifactError(f"{p}: eta and reference_return must be 1-d numbers and source 1-d strings")
    if not (len(eta) == len(ref) == len(source) == len(trajs)):
        raise ArtifactError(f"{p}: {len(trajs)} trajectories but {len(eta)} eta / {len(ref)} reference returns")
    if not (np.all(np.isfinite(eta)) and np.all((eta >= 0) & (eta <= 1)) and np.all(np.isfinite(ref))):
        raise ArtifactError(f"{p}: eta must be finite and within [0, 1] and reference_return finite "
                            "(a NaN / inf / out-of-range value was read)")
    return DegradationDataset([
        DegradedTrajectory(eta=float(e), trajectory=t, reference_return=float(r), source=str(s))
        for t, e, r, s in zip(trajs, eta, ref, source)
    ])
