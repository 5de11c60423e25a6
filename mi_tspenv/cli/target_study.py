"""``target_study``: the light count ``tsp`` needs for each irradiance error.

::

    python scripts/target_study.py [--frames 30] [--res 512x256] [--out results]

Writes ``OUT/TARGET.md``, ``OUT/target_study.csv`` and ``OUT/target_study.json`` (see
:mod:`mi_tspenv.studies.target_study`).
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from pathlib import Path

from .args import Parser, UsageError, info_lines, parse_wxh, positive_int, run_main

PROG = "target_study"


def main_impl(argv: list[str]) -> int:
    """Parse ``argv`` and run the study."""
    from ..studies.target_study import SEQUENCES, TARGETS, study, write

    p = Parser(prog=PROG, description="Light count against irradiance error: tsp with "
               "target_error over a range of targets.")
    p.add_argument("--frames", default="30", help="frames per sequence (default 30)")
    p.add_argument("--res", default="512x256", help="frame resolution WxH (default 512x256)")
    p.add_argument("--sequences", default=",".join(SEQUENCES), help="built-in sequences")
    p.add_argument("--targets", default=",".join(f"{t:g}" for t in TARGETS),
                   help="comma-separated target errors")
    p.add_argument("--out", default="results", help="output folder (default results)")
    args = p.parse_args(argv)
    n = positive_int(args.frames, "--frames")
    w, h = parse_wxh(args.res, "--res")
    if w != 2 * h:
        raise UsageError("--res: a lat-long resolution must be 2:1 (W = 2H)")
    try:
        targets = [float(t) for t in args.targets.split(",") if t.strip()]
    except ValueError:
        raise UsageError(f"--targets: expected numbers, got {args.targets!r}") from None
    if not targets or min(targets) <= 0:
        raise UsageError("--targets: every target must be > 0")
    seqs = [s.strip() for s in args.sequences.split(",") if s.strip()]
    result = study(seqs, (w, h), n, targets, progress=info_lines(PROG))
    command = "python scripts/target_study.py " + " ".join(argv)
    write(result, Path(args.out), command.strip())
    print(f"{PROG}: wrote {Path(args.out) / 'TARGET.md'}", file=sys.stderr)
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point: exit status 0, or 2 with one line on stderr for bad input."""
    return run_main(PROG, main_impl, argv)
