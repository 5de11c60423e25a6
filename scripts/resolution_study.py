#!/usr/bin/env python3
"""tsp's strata and light count at several resolutions; see ``mi_tspenv.cli.resolution_study``."""

import sys

from mi_tspenv.cli.resolution_study import main

if __name__ == "__main__":
    sys.exit(main())
