"""Quickstart: suboptimal demos -> fit -> held-out correlation -> PPO on the learned
reward beside PPO on the true reward (same settings, seed and steps).

    python examples/quickstart.py          # aimed at 5 minutes on 2 idle cores (HalfCheetah-v4)
    python examples/quickstart.py --full   # the fit at the package's defaults (20-35 minutes)
    python examples/quickstart.py --tiny   # a seconds-long smoke run
"""

from s3rr_gym.quickstart import main

if __name__ == "__main__":
    raise SystemExit(main())
