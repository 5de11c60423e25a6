"""``flicker``: where each light set's E(t) comes from, on a render-free probe.

::

    python scripts/flicker.py [--cases flame,room,...] [--runs tsp,q2tree,...]
        [--env-res 128x64] [--data ../shared/data] [--light-models point,bilinear]
        [--tsp-params k=v,...] [--validate] [--out results]

Writes ``OUT/flicker.csv`` and ``OUT/FLICKER.md`` (see :mod:`mi_tspenv.studies.flicker`).
"""

from __future__ import annotations

import dataclasses
import sys
from collections.abc import Sequence
from pathlib import Path

from .args import Parser, UsageError, name_list, parse_env_res, run_main, tsp_params_arg

PROG = "flicker"


def main_impl(argv: list[str]) -> int:
    """Parse ``argv``, sample and decompose every case, write the report."""
    from ..studies.flicker import (
        LIGHT_MODELS,
        RUNS,
        default_cases,
        run_case,
        validate,
        write,
    )

    p = Parser(prog=PROG, description="Flicker study: E(t) of tsp and the coherent baselines "
               "on a closed-form diffuse probe, and tsp's E(t) by source.")
    p.add_argument("--cases", help="comma-separated case names (default: all)")
    p.add_argument("--runs", help=f"comma-separated subset of {','.join(RUNS)}")
    p.add_argument("--light-models", default="point",
                   help=f"comma-separated subset of {','.join(LIGHT_MODELS)}: how a light shades "
                   "the probe (default point; bilinear: a diagnostic, see the study's docstring)")
    p.add_argument("--env-res", default="128x64",
                   help="environment WxH of every case (default 128x64)")
    p.add_argument("--data", help="folder with museum.exr / hall.hdr (default ../shared/data)")
    p.add_argument("--tsp-params", help="added to the tsp run's parameters, k=v,k=v or a JSON "
                   "object (the baselines then get that tsp's light counts)")
    p.add_argument("--validate", action="store_true",
                   help="also compare the probe's E(t) with rendered E(t) (needs Mitsuba)")
    p.add_argument("--out", default="results", help="output folder (default results)")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    args = p.parse_args(argv)
    data = None
    if args.data:
        data = Path(args.data)
        if not data.is_dir():
            raise UsageError(f"--data: {data} is not a folder")
    env_res = parse_env_res(args.env_res)
    cases = {c.name: dataclasses.replace(c, res=env_res) for c in default_cases(data)}
    picked = name_list(args.cases, list(cases), "--cases")
    runs = {k: RUNS[k] for k in name_list(args.runs, list(RUNS), "--runs")}
    models = name_list(args.light_models, list(LIGHT_MODELS), "--light-models")
    tsp_params = tsp_params_arg(args.tsp_params, "--tsp-params")
    say = None if args.quiet else (lambda s: print(s, file=sys.stderr))
    results = {name: run_case(cases[name], runs, progress=say, light_models=models,
                              tsp_params=tsp_params)
               for name in picked}
    check = validate() if args.validate else None
    command = ("python scripts/flicker.py " + " ".join(argv)).strip()
    _, md = write(results, Path(args.out), command, check, env_res, tsp_params)
    print(f"{PROG}: wrote {md}", file=sys.stderr)
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point: exit status 0, or 2 with one line on stderr for bad input."""
    return run_main(PROG, main_impl, argv)


if __name__ == "__main__":
    sys.exit(main())
