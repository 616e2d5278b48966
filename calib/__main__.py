"""`python -m calib ...`: the calibration command line (see calib.cli.main)."""

from __future__ import annotations

import sys

from calib.cli.main import main

if __name__ == "__main__":
    sys.exit(main())
