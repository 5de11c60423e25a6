"""``dashboard``: one self-contained HTML page of a study's results.

::

    python scripts/dashboard.py --results DIR --out FILE.html

``DIR`` is a results folder written by ``scripts/experiment.py`` (``summary.json``,
``frames.csv``, ``figures/``), or the output folder of ``scripts/evaluate.py`` (a user's own
runs against a reference: per-frame charts, speed against accuracy, the table of runs). The
page inlines its charts (SVG) and pictures (PNG as data URLs) and has no script: it loads
nothing from the network.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from pathlib import Path

from .args import Parser, UsageError, program, run_main

PROG = "dashboard"


def build_parser() -> Parser:
    """The argument parser."""
    p = Parser(prog=PROG, description="Build the self-contained HTML dashboard of a study's "
               "results folder or of evaluate's output.")
    p.add_argument("--results", required=True, metavar="DIR", help="results folder (experiment) "
                   "or output folder (evaluate)")
    p.add_argument("--out", required=True, metavar="FILE", help="HTML file to write (its "
                   "videos go to FILE's stem + _videos/ beside it)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing page (and its "
                   "videos); without it an existing --out is never touched")
    return p


def _main(argv: list[str]) -> int:
    from ..report.dashboard import build_dashboard, check_results, video_dir

    args = build_parser().parse_args(argv)
    check_results(args.results)
    for old in (Path(args.out), video_dir(args.out)):
        if old.exists() and not args.overwrite:
            raise UsageError(f"--out: {old} exists; use another --out or --overwrite to "
                             "replace it")
    out = build_dashboard(args.results, args.out)
    print(f"{program(PROG)}: {out} ({out.stat().st_size / 1e6:.2f} MB)")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point: exit status 0, or 2 with one line on stderr for bad input."""
    return run_main(PROG, _main, argv)


if __name__ == "__main__":
    sys.exit(main())
