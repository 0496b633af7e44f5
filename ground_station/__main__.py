"""`python -m ground_station` and the `asmc-gcs` console script (see ground_station.cli)."""

import sys

from ground_station.cli import main

__all__ = ["main"]

if __name__ == "__main__":
    sys.exit(main())
