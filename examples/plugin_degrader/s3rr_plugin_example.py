"""An s3rr_gym degrader plugin in one file: ``action_scale``.

One AIRL run on all demos (shared by the levels); level η rolls out that policy with
its actions shrunk towards the centre of the action box: a' = c + (1 − η)(a − c).
η = 0 is the AIRL policy itself, η = 1 always plays the box centre.
"""

from __future__ import annotations

from typing import Any, Dict, List, Sequence

import numpy as np

from s3rr_gym.degraders import Degrader, LevelResult, LevelSpec


class ActionScaleDegrader(Degrader):
    """Scale the AIRL policy's actions by (1 − η) around the action box's centre.

    Args:
        levels: the η values, each in [0, 1].

    Example:
        >>> [s.eta for s in ActionScaleDegrader(levels=(0.0, 1.0)).levels([])]
        [0.0, 1.0]
    """

    name = "action_scale"
    description = "example plugin: AIRL policy with actions shrunk by (1 - eta) towards the box centre"

    def __init__(self, *, levels: Sequence[float] = (0.0, 0.25, 0.5, 0.75, 1.0)):
        self._levels = tuple(sorted(float(e) for e in levels))

    def levels(self, demos) -> List[LevelSpec]:
        return [LevelSpec(eta=e, params={"index": i, "scale": 1.0 - e}) for i, e in enumerate(self._levels)]

    def prepare(self, demos, ctx):
        return self.train_airl(demos, ctx, "action_scale: AIRL", seed=ctx.level_seed(0, salt=1))

    def run_level(self, spec, demos, ctx, shared) -> LevelResult:
        probe = ctx.env_fn()()
        centre = (probe.action_space.low + probe.action_space.high) / 2.0
        probe.close()
        scale = float(spec.params["scale"])
        trajs = self.rollouts(
            shared, ctx, ctx.level_seed(int(spec.params["index"])),
            action_transform=lambda acts, rng: centre + scale * (acts - centre),
        )
        return LevelResult(spec, tuple(trajs), None, {"true_return_mean": float(np.mean([t.rews.sum() for t in trajs]))})

    def config(self) -> Dict[str, Any]:
        return {"levels": list(self._levels)}
