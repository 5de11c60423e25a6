"""``bench``: the speed benchmark of issue 6 (see :mod:`mi_tspenv.studies.bench`).

::

    python scripts/bench.py                 # full: 4 resolutions x flame, room, sunsky
                                            #   -> results/bench.json, results/bench.svg
    python scripts/bench.py --quick         # CI: 128x64 and 256x128, a few frames (< 60 s),
                                            #   -> a temporary folder unless --out is given
    python scripts/bench.py --resolutions 256x128,512x256 --sequences flame --frames 20 \\
        --memory tsp --no-render --out DIR/bench.json
    python scripts/bench.py --manylights    # manylights ns per light per sample, envmap at
                                            #   equal error -> results/bench_manylights.json
    python scripts/bench.py --resolutions 128x64 --methods tsp,q2tree --memory none \\
        --no-render --tsp-variant spread_split=1.2   # what a parameter costs, same frames
    python scripts/bench.py --cold-start    # tsp's first frames in a fresh process, numba's
                                            #   kernel cache empty, then filled
                                            #   -> results/bench_cold_start.json

Prints a table (ms per frame per stage and method, ratios against the paper's Table 1 and
between methods, peak memory, growth exponent, the targets) and saves the JSON and the chart.
"""

from __future__ import annotations

import sys
import tempfile
from collections.abc import Sequence
from pathlib import Path

from ..fileio import atomic_write_bytes, write_json
from ..resources import scenes_dir
from ..studies import bench
from .args import (
    Parser,
    UsageError,
    info_lines,
    parse_wxh,
    positive_int,
    run_main,
    tsp_params_arg,
)

PROG = "bench"
SCENE = scenes_dir() / "spheres.xml"


def _parser() -> Parser:
    p = Parser(prog=PROG, description="Speed of tsp per stage and of the baselines.")
    p.add_argument("--quick", action="store_true",
                   help="CI size: 128x64 and 256x128, 4 frames, tsp memory, tiny render")
    p.add_argument("--out", help="JSON file (default results/bench.json; --quick: a temporary "
                                 "folder); the chart is written beside it as .svg")
    p.add_argument("--resolutions", help="comma-separated WxH list")
    p.add_argument("--sequences", help="comma-separated built-in sequence names")
    p.add_argument("--frames", help="frames per sequence (default 30; --quick 4)")
    p.add_argument("--methods", help="comma-separated methods, tsp and any of "
                   f"{','.join(bench.ONLINE + bench.OFFLINE)} (default: all)")
    p.add_argument("--memory", choices=("all", "tsp", "none"),
                   help="peak memory of every method, of tsp only, or none (default all; "
                        "--quick tsp)")
    p.add_argument("--no-render", action="store_true", help="skip the render timings")
    p.add_argument("--flow-rows-change", choices=("on", "off"),
                   help="measure what flow_rows changes in the strata at 512x256 (default "
                        "on; --quick off)")
    p.add_argument("--film", help="render film WxH (default 128x128; --quick 32x32; "
                                  "--manylights 256x256)")
    p.add_argument("--manylights", action="store_true",
                   help="only manylights on reading_room (issue 11): ns per light per sample "
                        "and time against envmap at equal error (default out "
                        "results/bench_manylights.json)")
    p.add_argument("--farm", action="store_true",
                   help="instead: the Dask farm, 1 and 2 local workers against a serial render "
                        "(24 frames, 256x256, 16 spp; --quick 8 frames, 64x64, 4 spp) -> "
                        "results/farm_bench.json")
    p.add_argument("--repeats", default="1", help="--farm: runs per worker count (default 1)")
    p.add_argument("--cold-start", action="store_true",
                   help="instead: tsp's import and first frames in a fresh process with "
                        "numba's kernel cache empty (every kernel compiled, the first run on a "
                        "machine) and then filled; the first of --sequences and --resolutions "
                        "(default flame, 256x128), --frames (default 3) -> "
                        "results/bench_cold_start.json")
    p.add_argument("--tsp-variant", metavar="K=V,...",
                   help="also time tsp with these parameters (k=v,k=v or a JSON object), in "
                        "the same loop on the same frames: what they cost (no memory run)")
    return p


def _cold_start(args) -> int:
    sequence = args.sequences.split(",")[0].strip() if args.sequences else "flame"
    if sequence not in bench.SEQUENCES:
        raise UsageError(f"--sequences: {sequence!r} is not one of {', '.join(bench.SEQUENCES)}")
    resolution = (parse_wxh(args.resolutions.split(",")[0].strip(), "--resolutions")
                  if args.resolutions else (256, 128))
    n_frames = positive_int(args.frames, "--frames") if args.frames else 3
    out = Path(args.out) if args.out else Path("results") / "bench_cold_start.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    result = bench.cold_start(sequence, resolution, n_frames)
    write_json(out, bench.to_plain(result))
    print(bench.format_cold_start(result))
    print(f"\nwrote {out}")
    return 0


def _manylights(args) -> int:
    film = parse_wxh(args.film, "--film") if args.film else (256, 256)
    out = Path(args.out) if args.out else Path("results") / "bench_manylights.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    result = bench.manylights_speed(film=film, progress=info_lines(PROG))
    write_json(out, bench.to_plain(result))
    print(bench.format_manylights(result))
    print(f"\nwrote {out}")
    return 0


def _main(argv: list[str]) -> int:
    args = _parser().parse_args(argv)
    if args.manylights:
        return _manylights(args)
    if args.cold_start:
        return _cold_start(args)
    quick = args.quick
    if args.farm:
        from ..studies import farm_bench

        return farm_bench.run_cli(quick, args.out,
                                  positive_int(args.frames, "--frames") if args.frames else None,
                                  positive_int(args.repeats, "--repeats"),
                                  info_lines(PROG))
    resolutions = (tuple(parse_wxh(r.strip(), "--resolutions")
                         for r in args.resolutions.split(",")) if args.resolutions
                   else bench.QUICK_RESOLUTIONS if quick else bench.RESOLUTIONS)
    sequences = (tuple(s.strip() for s in args.sequences.split(",")) if args.sequences
                 else bench.SEQUENCES)
    n_frames = positive_int(args.frames, "--frames") if args.frames else 4 if quick else 30
    methods = (tuple(m.strip() for m in args.methods.split(",")) if args.methods
               else bench.ONLINE + bench.OFFLINE)
    unknown = set(methods) - set(bench.ONLINE + bench.OFFLINE)
    if unknown or "tsp" not in methods:
        raise UsageError(f"--methods: need tsp and known methods "
                         f"({', '.join(bench.ONLINE + bench.OFFLINE)}), got {args.methods!r}")
    variant = (tsp_params_arg(args.tsp_variant, "--tsp-variant")
               if args.tsp_variant is not None else None)
    mem = args.memory or ("tsp" if quick else "all")
    memory = methods if mem == "all" else ("tsp",) if mem == "tsp" else ()
    render = None
    if not args.no_render:
        film = parse_wxh(args.film, "--film") if args.film else (32, 32) if quick else (128, 128)
        env = (128, 64) if quick else (256, 128)
        render = {"sequence": sequences[0], "env_resolution": list(env),
                  "film": list(film), "frames": 3 if quick else 6, "scene": str(SCENE)}
    flow_rows = None
    if (args.flow_rows_change or ("off" if quick else "on")) == "on":
        flow_rows = {"sequences": list(sequences), "resolution": [512, 256],
                     "frames": n_frames}
    if args.out:
        out = Path(args.out)
    elif quick:
        out = Path(tempfile.gettempdir()) / "mi_tspenv_bench" / "bench.json"
    else:
        out = Path("results") / "bench.json"
    out.parent.mkdir(parents=True, exist_ok=True)

    progress = info_lines(PROG)

    result = bench.run_bench(resolutions, sequences, n_frames, methods, memory, render,
                             flow_rows, progress, tsp_variant=variant)
    write_json(out, bench.to_plain(result))
    chart = out.with_suffix(".svg")
    atomic_write_bytes(chart, bench.chart_svg(result).encode())
    print(bench.format_table(result))
    print(f"\nwrote {out} and {chart}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``scripts/bench.py``; returns the exit status."""
    return run_main(PROG, _main, argv)


if __name__ == "__main__":
    sys.exit(main())
