"""Quickstart: suboptimal demos -> fit -> held-out correlation -> SB3 agent.

    python examples/quickstart.py          # a few minutes on 2 cores
    python examples/quickstart.py --tiny   # a seconds-long smoke run
"""

from s3rr_gym.quickstart import main

if __name__ == "__main__":
    raise SystemExit(main())
