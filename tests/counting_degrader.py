"""A small test degrader with one tiny AIRL run per level that records each run.

It lives in its own module (not in a test file) so that spawned worker processes and
the subprocesses of the checkpoint tests can import it by name.
"""

from __future__ import annotations

import os
import time
from typing import Any, Dict, List, Optional, Sequence

from s3rr_gym.degraders.base import DegradationContext, Degrader, LevelResult, LevelSpec


class CountingDegrader(Degrader):
    """Level i: an AIRL run seeded by ``ctx.level_seed(i, salt=1)`` and ε = η rollouts.

    Args:
        etas: the levels.
        counter: a file that gets one line ``"<index>"`` each time a level starts.
        gate: levels with index >= 1 wait until this file exists (lets a test kill the
            fit while level 1 runs).
        order_dir: each level writes ``done-<index>`` there when it ends, and level 0
            waits for ``done-1`` before training (so, run in parallel, level 1 runs in
            another worker and finishes first).

    ``counter``, ``gate`` and ``order_dir`` only change timing and bookkeeping, so they
    are not part of :meth:`config` (a resumed fit may pass other values).
    """

    name = "counting_test"
    description = "test degrader: one tiny AIRL run per level, counted"

    def __init__(
        self,
        etas: Sequence[float] = (0.0, 0.5, 1.0),
        *,
        counter: Optional[str] = None,
        gate: Optional[str] = None,
        order_dir: Optional[str] = None,
    ):
        self._etas = tuple(float(e) for e in etas)
        self.counter, self.gate, self.order_dir = counter, gate, order_dir

    def levels(self, demos: Sequence[Any]) -> List[LevelSpec]:
        return [LevelSpec(eta=e, params={"index": i}) for i, e in enumerate(self._etas)]

    def run_level(self, spec: LevelSpec, demos: Sequence[Any], ctx: DegradationContext, shared: Any) -> LevelResult:
        index = int(spec.params["index"])
        if self.counter is not None:
            with open(self.counter, "a") as f:
                f.write(f"{index}\n")
        if self.gate is not None and index >= 1:
            _wait_for(self.gate)
        if self.order_dir is not None and index == 0:
            _wait_for(os.path.join(self.order_dir, "done-1"))
        run = self.train_airl(demos, ctx, f"counting: AIRL eta={spec.eta:g}", seed=ctx.level_seed(index, salt=1))
        trajs = self.rollouts(run, ctx, ctx.level_seed(index), epsilon=spec.eta)
        if self.order_dir is not None:
            open(os.path.join(self.order_dir, f"done-{index}"), "w").close()
        return LevelResult(spec, trajs, run, {"index": index, "pid": os.getpid()})

    def config(self) -> Dict[str, Any]:
        return {"etas": list(self._etas)}


def _wait_for(path: str, timeout: float = 300.0) -> None:
    deadline = time.monotonic() + timeout
    while not os.path.exists(path) and time.monotonic() < deadline:
        time.sleep(0.05)


def read_counts(path: str) -> Dict[int, int]:
    """How many times each level index started, from a ``counter`` file."""
    counts: Dict[int, int] = {}
    if os.path.exists(path):
        with open(path) as f:
            for line in f:
                if line.strip():
                    counts[int(line)] = counts.get(int(line), 0) + 1
    return counts
