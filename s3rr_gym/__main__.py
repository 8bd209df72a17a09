"""``python -m s3rr_gym``: the ``s3rr-gym`` console script."""

import sys

from s3rr_gym.cli import main

if __name__ == "__main__":
    sys.exit(main())
