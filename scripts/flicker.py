#!/usr/bin/env python3
"""The flicker study (E(t) by source); see ``mi_tspenv.cli.flicker``."""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # a checkout works uninstalled

from mi_tspenv.cli.flicker import main  # noqa: E402

if __name__ == "__main__":
    sys.exit(main())
