#!/usr/bin/env python3
"""Render an environment sequence on a scene (see docs/interface.md); no arguments: the demo.

A thin wrapper of :func:`mi_tspenv.cli.render_seq.main`.
"""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # a checkout works uninstalled

from mi_tspenv.cli.render_seq import main  # noqa: E402

if __name__ == "__main__":
    sys.exit(main())
