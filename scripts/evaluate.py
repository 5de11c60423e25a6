#!/usr/bin/env python3
"""Compare rendered runs with a reference (docs/interface.md): CSV per frame per run, summary JSON.

A thin wrapper of :func:`mi_tspenv.cli.evaluate.main`.
"""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # a checkout works uninstalled

from mi_tspenv.cli.evaluate import main  # noqa: E402

if __name__ == "__main__":
    sys.exit(main())
