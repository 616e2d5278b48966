"""`python -m bench`: the bench's command line (see bench.cli)."""

from __future__ import annotations

import sys

from bench.cli import main

if __name__ == "__main__":
    sys.exit(main())
