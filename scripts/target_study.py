#!/usr/bin/env python3
"""Light count against irradiance error; see ``mi_tspenv.cli.target_study``."""

import sys

from mi_tspenv.cli.target_study import main

if __name__ == "__main__":
    sys.exit(main())
