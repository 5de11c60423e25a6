"""``resolution_study``: ``tsp``'s strata and light count for the same content at several
resolutions.

::

    python scripts/resolution_study.py [--frames 10] [--res 256x128,...,2048x1024] [--out results]

Writes ``OUT/resolution_study.json`` and ``OUT/RESOLUTION.md`` (see
:mod:`mi_tspenv.studies.resolution_study`).
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from pathlib import Path

from .args import Parser, UsageError, info_lines, parse_wxh, positive_int, run_main

PROG = "resolution_study"


def main_impl(argv: list[str]) -> int:
    """Parse ``argv`` and run the study."""
    from ..studies.resolution_study import SEQUENCES, study, write

    p = Parser(prog=PROG, description="tsp's strata and light count for the same content "
               "at several resolutions (generated at each, and stored: area averages).")
    p.add_argument("--frames", default="10", help="frames per sequence (default 10)")
    p.add_argument("--res", default="256x128,512x256,1024x512,2048x1024",
                   help="comma-separated WxH list, 512x256 included (the reference)")
    p.add_argument("--sequences", default=",".join(SEQUENCES), help="built-in sequences")
    p.add_argument("--out", default="results", help="output folder (default results)")
    args = p.parse_args(argv)
    n = positive_int(args.frames, "--frames")
    res = [parse_wxh(r, "--res") for r in args.res.split(",") if r.strip()]
    if any(w != 2 * h for w, h in res):
        raise UsageError("--res: lat-long resolutions must be 2:1 (W = 2H)")
    if (512, 256) not in res:
        raise UsageError("--res: must include 512x256, the reference resolution")
    seqs = [s.strip() for s in args.sequences.split(",") if s.strip()]
    result = study(seqs, [h for _, h in res], n, progress=info_lines(PROG))
    command = "python scripts/resolution_study.py " + " ".join(argv)
    write(result, Path(args.out), command.strip())
    print(f"{PROG}: wrote {Path(args.out) / 'RESOLUTION.md'}", file=sys.stderr)
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point: exit status 0, or 2 with one line on stderr for bad input."""
    return run_main(PROG, main_impl, argv)
