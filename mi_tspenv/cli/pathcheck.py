"""``pathcheck``: ``manylights`` against ``path`` + ``envmap`` on the mirror-and-glass scene.

::

    python -m mi_tspenv.cli.pathcheck                     # 160x120, 64 spp against 4096 spp
    python -m mi_tspenv.cli.pathcheck --film 80x60 --spp 32 --reference-spp 1024

Prints the relative difference of the image means and of the mirror's and the glass's pixels
(see :mod:`mi_tspenv.studies.pathcheck`).
"""

from __future__ import annotations

from collections.abc import Sequence

from ..studies import pathcheck
from .args import Parser, parse_wxh, positive_int, run_main

PROG = "pathcheck"


def _main(argv: list[str]) -> int:
    p = Parser(prog=PROG, description="manylights against path + envmap (mirror and glass).")
    p.add_argument("--film", help="film WxH (default 160x120)")
    p.add_argument("--spp", help="manylights samples per pixel (default 64)")
    p.add_argument("--reference-spp", help="path + envmap samples per pixel (default 4096)")
    p.add_argument("--max-depth", help="max_depth of both integrators (default 8)")
    args = p.parse_args(argv)
    res = pathcheck.compare_with_path(
        film=parse_wxh(args.film, "--film") if args.film else (160, 120),
        spp=positive_int(args.spp, "--spp") if args.spp else 64,
        reference_spp=(positive_int(args.reference_spp, "--reference-spp")
                       if args.reference_spp else 4096),
        max_depth=positive_int(args.max_depth, "--max-depth") if args.max_depth else 8)
    print(f"{res['scene']} {res['film'][0]}x{res['film'][1]}, {res['lights']} lights, "
          f"max_depth {res['max_depth']}: manylights {res['spp']} spp against path + envmap "
          f"{res['reference_spp']} spp")
    print(f"image mean: {res['mean']:+.2%}")
    for name, b in res["balls"].items():
        rel = f"{b['relative']:+.2%}" if b["relative"] is not None else "-"
        print(f"{name} ({b['pixels']} pixels): {rel}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point; returns the exit status."""
    return run_main(PROG, _main, argv)


if __name__ == "__main__":
    raise SystemExit(main())
