"""``experiment``: the whole study in one command (see :mod:`mi_tspenv.studies.experiment`).

::

    python scripts/experiment.py --quick                 # CI: one scene, tiny images (seconds)
    python scripts/experiment.py --full --results results  # the study of results/ (~20 min)
    python scripts/experiment.py --full --frames 12 --combos flame:grace_flame.xml ...

Renders go to ``--out`` (default ``out/study-<name>``), all of them, whatever the sequences'
paths; resumable: a rerun skips the frames already rendered from the same light sets and
frames with the same parameters, and refuses (exit 2) a folder that holds a run of other
parameters or a frame made from other input: nothing rendered before is deleted. The results
(CSV, JSON, charts, figures, README, dashboard) go to ``--results`` (default
``<out>/results``).
"""

from __future__ import annotations

import shlex
import sys
from collections.abc import Sequence
from dataclasses import replace

from .args import (
    Parser,
    UsageError,
    info_lines,
    parse_env_res,
    parse_wxh,
    positive_int,
    run_main,
)

PROG = "experiment"


def build_parser() -> Parser:
    """The argument parser."""
    p = Parser(prog=PROG, description="Run the study: every built-in sequence on the scenes, "
               "every method at several budgets, against a converged reference; CSV/JSON, "
               "charts and a dashboard.")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--quick", action="store_true", help="the CI configuration (default)")
    g.add_argument("--full", action="store_true", help="the configuration of results/")
    p.add_argument("--out", help="work folder for the renders (default out/study-<name>)")
    p.add_argument("--results", help="results folder (default <out>/results)")
    p.add_argument("--combos", nargs="+", metavar="SEQ:SCENE",
                   help="sequence:scene pairs instead of the configuration's")
    p.add_argument("--frames", help="frames per sequence")
    p.add_argument("--res", help="film WxH")
    p.add_argument("--env-res", help="environment WxH (W = 2H)")
    p.add_argument("--budgets", help="comma-separated budget factors, e.g. 0.5,1,2,4")
    p.add_argument("--ref-spp", help="reference samples per pixel")
    return p


def config_from_args(args):
    """The :class:`~mi_tspenv.studies.experiment.StudyConfig` the arguments ask for."""
    from ..studies.experiment import FULL, QUICK

    cfg = FULL if args.full else QUICK
    if args.combos:
        pairs = []
        for item in args.combos:
            seq, sep, scene = item.partition(":")
            if not sep or not seq or not scene:
                raise UsageError(f"--combos: expected SEQUENCE:SCENE, got {item!r}")
            pairs.append((seq, scene))
        cfg = replace(cfg, combos=tuple(pairs))
    if args.frames:
        cfg = replace(cfg, n_frames=positive_int(args.frames, "--frames"))
    if args.res:
        cfg = replace(cfg, film=parse_wxh(args.res, "--res"))
    if args.env_res:
        cfg = replace(cfg, env_res=parse_env_res(args.env_res))
    if args.budgets:
        try:
            budgets = tuple(float(x) for x in args.budgets.split(","))
        except ValueError:
            raise UsageError(f"--budgets: expected numbers like 0.5,1,2, got "
                             f"{args.budgets!r}") from None
        if not budgets or min(budgets) <= 0:
            raise UsageError("--budgets: factors must be > 0")
        cfg = replace(cfg, budgets=budgets)
    if args.ref_spp:
        cfg = replace(cfg, ref_spp=positive_int(args.ref_spp, "--ref-spp"))
    for _, scene in cfg.combos:
        from ..studies.experiment import scene_path

        try:
            scene_path(scene)
        except FileNotFoundError as e:
            raise UsageError(f"--combos: {e}") from None
    return cfg


def _main(argv: list[str]) -> int:
    import mi_tspenv  # noqa: F401 - variant and plugins

    from ..studies.experiment import run_study

    args = build_parser().parse_args(argv)
    cfg = config_from_args(args)
    out = args.out or f"out/study-{cfg.name}"
    command = "python scripts/experiment.py " + " ".join(shlex.quote(a) for a in argv)
    summary = run_study(cfg, out, args.results, command=command.strip(), log=info_lines(PROG))
    results = args.results or f"{out}/results"
    print(f"{PROG}: {len(summary['combos'])} scenes in {summary['wall_s']:.0f} s -> {results} "
          f"(dashboard: {results}/dashboard.html)")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point: exit status 0, or 2 with one line on stderr for bad input."""
    return run_main(PROG, _main, argv)


if __name__ == "__main__":
    sys.exit(main())
