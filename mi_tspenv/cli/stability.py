"""``stability``: the stability study of every method on the stress sequences.

::

    python scripts/stability.py [--frames 8] [--env-res 64x32] [--res 48x48] [--spp 1]
        [--envmap-spp 16] [--sequences sun,cut,...] [--methods tsp,sis,...] [--no-render]
        [--out results]

Writes ``OUT/stability.csv`` and ``OUT/stability.md`` (see :mod:`mi_tspenv.studies.stability`).
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from pathlib import Path

from .args import (
    Parser,
    UsageError,
    info_lines,
    name_list,
    parse_env_res,
    parse_wxh,
    positive_int,
    run_main,
)

PROG = "stability"


def main_impl(argv: list[str]) -> int:
    """Parse ``argv``, run the study and write the tables."""
    from ..studies.stability import METHODS, SEQUENCES, study, write

    p = Parser(prog=PROG, description="Stability study: every method on every stress "
               "sequence (crash, NaN, energy, caps, black frames, bad pixels, E(t), RMSE).")
    p.add_argument("--frames", default="8", help="frames per sequence (default 8, >= 2)")
    p.add_argument("--env-res", default="64x32", help="environment frames WxH (default 64x32)")
    p.add_argument("--res", default="48x48", help="render size WxH (default 48x48)")
    p.add_argument("--spp", default="1", help="samples per pixel, light sets (default 1)")
    p.add_argument("--envmap-spp", default="16", help="samples per pixel, envmap (default 16)")
    p.add_argument("--sequences", help=f"comma-separated subset of {','.join(SEQUENCES)}")
    p.add_argument("--methods", help=f"comma-separated subset of {','.join(METHODS)}")
    p.add_argument("--no-render", action="store_true", help="light-set checks only")
    p.add_argument("--out", default="results", help="output folder (default results)")
    args = p.parse_args(argv)
    n = positive_int(args.frames, "--frames")
    if n < 2:
        raise UsageError(f"--frames: the study needs at least 2 frames, got {n}")
    env_res = parse_env_res(args.env_res)
    rows = study(n, env_res, parse_wxh(args.res, "--res"), positive_int(args.spp, "--spp"),
                 positive_int(args.envmap_spp, "--envmap-spp"),
                 name_list(args.sequences, SEQUENCES, "--sequences"),
                 name_list(args.methods, METHODS, "--methods"), render=not args.no_render,
                 progress=info_lines(PROG))
    command = ("python scripts/stability.py " + " ".join(argv)).strip()
    _, md = write(rows, Path(args.out), command)
    print(f"{PROG}: wrote {md}", file=sys.stderr)
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point: exit status 0, or 2 with one line on stderr for bad input."""
    return run_main(PROG, main_impl, argv)


if __name__ == "__main__":
    sys.exit(main())
