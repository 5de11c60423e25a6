"""``evaluate``: compare rendered runs with a reference (see :mod:`mi_tspenv.report.evaluate`).

::

    python scripts/evaluate.py --runs DIR [DIR ...] --reference DIR --out DIR [--reference2 DIR]

Writes ``OUT/frames.csv`` (one row per frame per run: RMSE, SSIM, PU21-PSNR, PU21-SSIM, E(t),
light count, sampling / render / total milliseconds), ``OUT/runs/<run>.csv`` (the same, one file
per run) and ``OUT/summary.json`` (per run the means and median times, the Pareto fronts of time
against RMSE, PU-SSIM and E(t), and with ``--reference2`` the reference's noise floor).
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from pathlib import Path

from .args import Parser, UsageError, program, run_main

PROG = "evaluate"


def build_parser() -> Parser:
    """The argument parser."""
    p = Parser(prog=PROG, description="Compare rendered runs (folders of frame_%%04d.exr + "
               ".json) with a reference: a CSV row per frame per run and a summary JSON.")
    p.add_argument("--runs", nargs="+", required=True, metavar="DIR", help="run folders")
    p.add_argument("--reference", required=True, metavar="DIR", help="the reference run")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder")
    p.add_argument("--reference2", metavar="DIR", help="a second reference (another seed): "
                   "its difference to the first is reported as the noise floor")
    p.add_argument("--overwrite", action="store_true", help="replace an earlier evaluation in "
                   "--out (without it, it is never touched)")
    return p


#: What evaluate writes into ``--out`` (an earlier evaluation is replaced only with
#: ``--overwrite``).
OUTPUTS = ("summary.json", "frames.csv", "runs")


def _main(argv: list[str]) -> int:
    from ..report.evaluate import evaluate_runs

    args = build_parser().parse_args(argv)
    earlier = [n for n in OUTPUTS if (Path(args.out) / n).exists()]
    if earlier and not args.overwrite:
        raise UsageError(f"--out: {args.out} holds an earlier evaluation ({', '.join(earlier)}); "
                         "use another folder or --overwrite to replace it")
    res = evaluate_runs(args.runs, args.reference, args.reference2, args.out)
    for e in res["runs"]:
        print(f"{e['run']}: {e['frames']} frames, RMSE {e['rmse']:.5g}, SSIM {e['ssim']:.4f}, "
              f"PU-SSIM {e['pu_ssim']:.4f}, E {e['E'] if e['E'] is not None else float('nan'):.4g}"
              f", {e['time_ms'] if e['time_ms'] is not None else float('nan'):.1f} ms/frame")
    if res["floor"]:
        f = res["floor"]
        print(f"noise floor (reference2): RMSE {f['rmse']:.5g}, SSIM {f['ssim']:.4f}, "
              f"PU-SSIM {f['pu_ssim']:.4f}")
    print(f"{program(PROG)}: {len(res['runs'])} runs -> {args.out}/summary.json, "
          f"{args.out}/frames.csv")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point: exit status 0, or 2 with one line on stderr for bad input."""
    return run_main(PROG, _main, argv)


if __name__ == "__main__":
    sys.exit(main())
