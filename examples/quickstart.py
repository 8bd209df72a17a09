"""Quickstart: suboptimal demos -> fit -> held-out correlation -> PPO on the learned
reward beside PPO on the true reward (same settings, seed and steps).

    python examples/quickstart.py          # the quickstart's small budget (HalfCheetah-v5; -v4 on gymnasium 0.29)
    python examples/quickstart.py --full   # the fit at the package's defaults (benchmarks/results/quickstart_seeds.json)
    python examples/quickstart.py --tiny   # a seconds-long smoke run
"""

from s3rr_gym.quickstart import main

if __name__ == "__main__":
    raise SystemExit(main())
