"""``pathcheck``: ``manylights`` against ``path`` + ``envmap`` on the mirror-and-glass scene.

::

    python -m mi_tspenv.cli.pathcheck                     # 160x120, 64 spp against 4096 spp
    python -m mi_tspenv.cli.pathcheck --film 80x60 --spp 32 --reference-spp 1024
    python -m mi_tspenv.cli.pathcheck --glossy            # glossy lobes at 1 spp: MIS vs light set

Prints the relative difference of the image means and of the mirror's and the glass's pixels
(see :mod:`mi_tspenv.studies.pathcheck`); with ``--glossy`` the RMSE and E(t) of the default
``manylights`` and of the light set alone at low spp instead.
"""

from __future__ import annotations

from collections.abc import Sequence

from ..studies import pathcheck
from .args import Parser, parse_wxh, positive_int, run_main

PROG = "pathcheck"


def _main(argv: list[str]) -> int:
    p = Parser(prog=PROG, description="manylights against path + envmap (mirror and glass).")
    p.add_argument("--film", help="film WxH (default 160x120; 48x48 with --glossy)")
    p.add_argument("--spp", help="manylights samples per pixel (default 64; 1 with --glossy)")
    p.add_argument("--reference-spp", help="path + envmap samples per pixel (default 4096)")
    p.add_argument("--max-depth", help="max_depth of both integrators (default 8)")
    p.add_argument("--glossy", action="store_true",
                   help="the low-spp glossy check on scenes/spheres.xml (flame, env 64x32)")
    p.add_argument("--frames", help="frames of the --glossy check (default 10)")
    args = p.parse_args(argv)
    if args.glossy:
        return _glossy(args)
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


def _glossy(args) -> int:
    res = pathcheck.glossy_noise(
        film=parse_wxh(args.film, "--film") if args.film else (48, 48),
        spp=positive_int(args.spp, "--spp") if args.spp else 1,
        frames=positive_int(args.frames, "--frames") if args.frames else 10)
    print(f"{res['scene']} {res['film'][0]}x{res['film'][1]}, {res['sequence']} at "
          f"{res['env_res']}, {res['method']}, {res['frames']} frames, {res['spp']} spp, "
          "against one light per environment pixel:")
    for name in ("default", "light_set_only"):
        print(f"{name}: RMSE {res[name]['rmse']:.4f}, E(t) {res[name]['et']:.4f}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point; returns the exit status."""
    return run_main(PROG, _main, argv)


if __name__ == "__main__":
    raise SystemExit(main())
