"""The S3RR degraders pinned to the paper's procedure (a fresh AIRL run per level, no
random level, no ε-greedy sublevels), for the tests of that procedure; the package's default (the fine-tune
procedure with a random level, and every S3RR degrader's ``cross_noise=True`` with
``cross_order="auto"``) is tested in tests/test_finetune.py."""

from __future__ import annotations

from s3rr_gym.degraders import demo_reduction, model_capacity, weight_sparsity


def _paper(cls):
    class Paper(cls):
        def __init__(self, **kwargs):
            kwargs.setdefault("procedure", "scratch")
            kwargs.setdefault("random_level", False)
            kwargs.setdefault("cross_noise", False)
            super().__init__(**kwargs)

    Paper.__name__ = Paper.__qualname__ = cls.__name__
    return Paper


DemoReductionDegrader = _paper(demo_reduction.DemoReductionDegrader)
ModelCapacityDegrader = _paper(model_capacity.ModelCapacityDegrader)
WeightSparsityDegrader = _paper(weight_sparsity.WeightSparsityDegrader)
