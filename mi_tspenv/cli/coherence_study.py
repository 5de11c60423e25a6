"""``coherence_study``: flicker and accuracy of every light-set method on a fair comparison.

::

    python scripts/coherence_study.py [--frames 24] [--env-res 128x64] [--res 48x48]
        [--subpixels 4] [--ref-spp 1024] [--cases flame-grace_flame,...] [--data ../shared/data]
        [--sts-sweep] [--light-extent texel|point] [--tap-choice class|weight] [--spp 16]
        [--tsp-params k=v,...] [--turntable-degrees 0.5,2] [--shift-columns=-1,0,1]
        [--out results]

Writes ``OUT/COHERENCE.md``, ``OUT/coherence.json``, ``OUT/coherence.csv`` and
``OUT/coherence_frames.csv`` (see :mod:`mi_tspenv.studies.coherence_study`).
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
    tsp_params_arg,
)

PROG = "coherence_study"


def main_impl(argv: list[str]) -> int:
    """Parse ``argv``, run the study and write its results."""
    from ..lights import LIGHT_EXTENTS, TAP_CHOICES
    from ..studies.coherence_study import (
        DATA,
        DEFAULT_LIGHT_EXTENT,
        DEFAULT_SPP,
        DEFAULT_SUBPIXELS,
        DEFAULT_TAP_CHOICE,
        STS_BEFORE,
        STS_SWEEP,
        TURNTABLE_DEGREES,
        CoherenceConfig,
        default_cases,
        lattice_cases,
        shifted_cases,
        study,
        write,
    )
    from ..studies.error_bands import check_bands, parse_bands

    p = Parser(prog=PROG, description="Coherence study: E(t) (raw and normalised) and RMSE "
               "of every light-set method, baselines at per-frame and constant budgets, "
               "against envmap and one light per pixel; checks tsp's targets.")
    p.add_argument("--frames", default="24", help="frames per case (default 24, >= 2)")
    p.add_argument("--env-res", default="128x64", help="environment WxH (default 128x64)")
    p.add_argument("--res", default="48x48", help="film WxH (default 48x48)")
    p.add_argument("--subpixels", default=str(DEFAULT_SUBPIXELS),
                   help="camera rays of a pixel through the centres of a k x k grid of it, the "
                        f"pixel their mean (default {DEFAULT_SUBPIXELS}; 1: its centre)")
    p.add_argument("--ref-spp", default="1024", help="envmap reference spp (default 1024)")
    p.add_argument("--cases", help="comma-separated subset of the case names")
    p.add_argument("--data", default=str(DATA),
                   help="folder with museum.exr and hall.hdr (cases skipped when absent)")
    p.add_argument("--sts-sweep", action="store_true",
                   help="also run the STS settings of the tuning sweep")
    p.add_argument("--light-extent", default=DEFAULT_LIGHT_EXTENT, choices=LIGHT_EXTENTS,
                   help="manylights' light_extent of the light-set renders (default "
                   f"{DEFAULT_LIGHT_EXTENT})")
    p.add_argument("--tap-choice", default=DEFAULT_TAP_CHOICE, choices=TAP_CHOICES,
                   help="manylights' tap_choice of texel lights (default "
                   f"{DEFAULT_TAP_CHOICE})")
    p.add_argument("--spp", default=str(DEFAULT_SPP),
                   help=f"samples per pixel of the light-set renders (default {DEFAULT_SPP})")
    p.add_argument("--tsp-params", help="parameters of tsp itself, k=v,k=v or a JSON object "
                   "(default: its defaults); the baselines' budgets follow its counts")
    p.add_argument("--turntable-degrees",
                   default=",".join(f"{d:g}" for d in TURNTABLE_DEGREES),
                   help="degrees a frame of the museum and hall turntables, comma-separated "
                   "(default %(default)s): a case <map>-<d>deg for each")
    p.add_argument("--shift-columns", default="0",
                   help="comma-separated distinct integers (default 0): each case once with "
                   "every frame rolled by each many columns (the environment turned about the "
                   "vertical axis), to tell a change of a method from where single lights "
                   "happen to land; a table over the shifts is added (a list starting with a minus "
                   "needs the = form: --shift-columns=-1,0,1)")
    p.add_argument("--lattices",
                   help="comma-separated distinct superpixel counts: each case once with tsp's "
                   "n_superpixels at each (its seed lattice, a lottery of its own), the "
                   "baselines at its counts; with --shift-columns, every pair; the table over "
                   "the shifts covers these draws too")
    p.add_argument("--error-bands",
                   help="comma-separated bands of rows a:b of the map (rows a .. b-1): for "
                   "each, tsp and its RMSE and E(t) rivals against one light per pixel "
                   "rendered again with their own lights only where they lie in the band (with "
                   "their strata) and one light per pixel elsewhere, to show which lights hold "
                   "the error")
    p.add_argument("--out", default="results", help="output folder (default results)")
    args = p.parse_args(argv)
    n = positive_int(args.frames, "--frames")
    if n < 2:
        raise UsageError(f"--frames: E(t) needs at least 2 frames, got {n}")
    env_res = parse_env_res(args.env_res)
    tsp_params = tsp_params_arg(args.tsp_params, "--tsp-params")
    bands = () if args.error_bands is None else parse_bands(args.error_bands)
    check_bands(bands, env_res[1])
    cases = default_cases(Path(args.data), _degrees(args.turntable_degrees))
    if args.cases:
        names = name_list(args.cases, sorted(c.name for c in cases), "--cases")
        cases = tuple(c for c in cases if c.name in names)
    cases = shifted_cases(lattice_cases(cases, _lattices(args.lattices)),
                          _shifts(args.shift_columns))
    cfg = CoherenceConfig(cases=cases, n_frames=n, film=parse_wxh(args.res, "--res"),
                          subpixels=positive_int(args.subpixels, "--subpixels"),
                          env_res=env_res, ref_spp=positive_int(args.ref_spp, "--ref-spp"),
                          sts_variants=dict(STS_SWEEP if args.sts_sweep else STS_BEFORE),
                          light_extent=args.light_extent, tap_choice=args.tap_choice,
                          spp=positive_int(args.spp, "--spp"), tsp_params=tsp_params,
                          error_bands=bands)
    command = ("python scripts/coherence_study.py " + " ".join(argv)).strip()
    log = info_lines(PROG)
    summary, frame_rows = study(cfg, log=log, command=command)
    md = write(summary, frame_rows, Path(args.out))
    print(f"{PROG}: wrote {md}", file=sys.stderr)
    return 0


def _degrees(text: str) -> tuple[float, ...]:
    """``--turntable-degrees``: positive, finite, distinct numbers."""
    try:
        out = tuple(float(t) for t in text.split(","))
    except ValueError:
        raise UsageError(f"--turntable-degrees: not numbers: {text!r}") from None
    if not all(0 < d < float("inf") for d in out) or len(set(out)) < len(out):
        raise UsageError(f"--turntable-degrees: positive, distinct numbers, got {text!r}")
    return out


def _lattices(text: str | None) -> tuple[int, ...]:
    """``--lattices``: distinct positive integers (none: the study's own count)."""
    return () if text is None else _distinct_ints(text, "--lattices", positive=True)


def _shifts(text: str) -> tuple[int, ...]:
    """``--shift-columns``: distinct integers."""
    return _distinct_ints(text, "--shift-columns")


def _distinct_ints(text: str, option: str, positive: bool = False) -> tuple[int, ...]:
    """A comma-separated list of distinct integers (``positive``: each >= 1), or a one-line
    :class:`UsageError` that names ``option``."""
    try:
        out = tuple(int(t) for t in text.split(","))
    except ValueError:
        raise UsageError(f"{option}: integers, got {text!r}") from None
    if (positive and min(out) < 1) or len(set(out)) < len(out):
        kind = "positive integers" if positive else "integers"
        raise UsageError(f"{option}: distinct {kind}, got {text!r}")
    return out


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point: exit status 0, or 2 with one line on stderr for bad input."""
    return run_main(PROG, main_impl, argv)
