"""``sampler_study``: strata counts, id persistence, balance and speed of ``tsp``.

::

    python scripts/sampler_study.py [--frames 120] [--res 256x128,512x256] [--out results]
        [--data ../shared/data]

Writes ``OUT/sampler_study.json`` and ``OUT/SAMPLER.md`` (see
:mod:`mi_tspenv.studies.sampler_study`).
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from pathlib import Path

from .args import Parser, info_lines, parse_wxh, positive_int, run_main

PROG = "sampler_study"


def main_impl(argv: list[str]) -> int:
    """Parse ``argv`` and run the study."""
    from ..studies.sampler_study import DATA, study, write

    p = Parser(prog=PROG, description="Figures of the tsp sampler: strata counts, id "
               "persistence, balance of importance and ms per frame.")
    p.add_argument("--frames", default="120", help="frames per sequence (default 120)")
    p.add_argument("--res", default="256x128,512x256", help="comma-separated WxH list")
    p.add_argument("--out", default="results", help="output folder (default results)")
    p.add_argument("--data", default=str(DATA),
                   help="folder with museum.exr and hall.hdr (turntables skipped when absent)")
    args = p.parse_args(argv)
    n = positive_int(args.frames, "--frames")
    resolutions = [parse_wxh(r, "--res") for r in args.res.split(",") if r.strip()]
    result = study(n, resolutions, progress=info_lines(PROG),
                   data=Path(args.data))
    command = "python scripts/sampler_study.py " + " ".join(argv)
    write(result, Path(args.out), command.strip())
    print(f"{PROG}: wrote {Path(args.out) / 'SAMPLER.md'}", file=sys.stderr)
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point: exit status 0, or 2 with one line on stderr for bad input."""
    return run_main(PROG, main_impl, argv)


if __name__ == "__main__":
    sys.exit(main())
