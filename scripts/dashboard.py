#!/usr/bin/env python3
"""Build the self-contained HTML dashboard of a study's results (see docs/interface.md).

A thin wrapper of :func:`mi_tspenv.cli.dashboard.main`.
"""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # a checkout works uninstalled

from mi_tspenv.cli.dashboard import main  # noqa: E402

if __name__ == "__main__":
    sys.exit(main())
