"""``render_seq``: render an environment sequence on a scene, one image per frame.

::

    python scripts/render_seq.py [-q]         # the default demo: flame on grace_flame.xml
    python scripts/render_seq.py --scene XML --sequence SPEC --method M --mode lights|strata \\
        --integrator manylights|direct|path --frames A:B --res WxH --spp N --env-res WxH \\
        --seed N|frame --out DIR --variant V [--n-lights N] [--params k=v,...] [--mp4] ...

Flags override the scene's ``tspenvmap`` emitter, integrator, film and sampler; what is not
given comes from the scene file. See ``docs/interface.md`` and :mod:`mi_tspenv.render.loop`.
"""

from __future__ import annotations

import logging
import sys
from collections.abc import Sequence
from pathlib import Path

from ..resources import scenes_dir
from .args import (
    Parser,
    UsageError,
    only_output_flags,
    parse_env_res,
    parse_frames,
    parse_params,
    parse_seed,
    parse_wxh,
    positive_int,
    program,
    run_main,
    typed,
)

PROG = "render_seq"
#: The scenes shipped with the project (a source checkout's ``scenes/``).
SCENES = scenes_dir()
#: The demo rendered when no argument is given (its scene, and the flags it runs with).
DEMO_SCENE = "grace_flame.xml"
DEMO = ("--out", "out/demo", "--frames", "0:120", "--res", "160x160", "--spp", "4",
        "--env-res", "256x128", "--mp4")

log = logging.getLogger("mi_tspenv.cli.render_seq")


def _float(text: str, name: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise UsageError(f"{name}: expected a number, got {text!r}") from None


def _integer(text: str, name: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise UsageError(f"{name}: expected an integer, got {text!r}") from None


def build_parser() -> Parser:
    """The argument parser (``--help`` lists the methods, modes, integrators and tone maps)."""
    import mi_tspenv  # noqa: F401 - the variant first: the names below import Mitsuba

    from ..methods import method_names
    from ..render.emitter import MODES
    from ..render.loop import INTEGRATORS
    from ..render.outputs import TONEMAPS

    p = Parser(prog=PROG, description="Render an HDR environment sequence on a scene: one "
               "EXR, PNG and JSON per frame (resumable). No arguments (or only -q / -v): "
               "the default demo.")
    p.add_argument("--scene", help="scene XML with a tspenvmap emitter "
                   f"(default: {DEMO_SCENE} of the project's scenes/)")
    p.add_argument("--sequence", help="sequence spec: a built-in name, a printf pattern, a "
                   "folder of frames or one file (default: the scene's)")
    p.add_argument("--method", choices=method_names(), help="light-set method, or envmap for "
                   "Mitsuba's own envmap (default: the scene's)")
    p.add_argument("--mode", choices=MODES, help="lights (one directional light per stratum) "
                   "or strata (continuous, unbiased)")
    p.add_argument("--integrator", choices=INTEGRATORS, help="default: the scene's in lights "
                   "mode, direct in strata mode and for envmap")
    p.add_argument("--frames", type=typed(parse_frames), metavar="A:B[:S]",
                   help="frames start:stop:step, half-open (default: all)")
    p.add_argument("--res", type=typed(parse_wxh, "--res"), metavar="WxH",
                   help="film resolution (default: the scene's)")
    p.add_argument("--spp", type=typed(positive_int, "--spp"), metavar="N",
                   help="samples per pixel (default: the scene's)")
    p.add_argument("--env-res", type=typed(parse_env_res), metavar="WxH",
                   help="resample the environment frames to WxH (W = 2H)")
    p.add_argument("--seed", default="0", type=typed(parse_seed), metavar="N|frame",
                   help="render seed: an integer for every frame (default 0) or 'frame' for "
                   "the frame index")
    p.add_argument("--out", metavar="DIR", help="output folder (default: out/demo for the "
                   "demo, else out/<scene>-<method>-<mode>)")
    p.add_argument("--overwrite", action="store_true", help="replace the outputs of an earlier "
                   "run in --out (without it they are never touched: a rerun with other "
                   "settings or input is refused)")
    p.add_argument("--variant", help="Mitsuba variant (default: llvm_ad_rgb when a usable "
                   "LLVM is present, else scalar_rgb)")
    p.add_argument("--n-lights", type=typed(positive_int, "--n-lights"), metavar="N",
                   help="light budget per frame (default: the method's choice; methods other "
                   "than tsp follow tsp's count)")
    p.add_argument("--params", help="method parameters, k=v,k=v or a JSON object (an unknown "
                   "key is refused with the list of valid ones)")
    p.add_argument("--n-frames", type=typed(positive_int, "--n-frames"), metavar="N",
                   help="frame count of a built-in sequence")
    p.add_argument("--cache-dir", help="light-set cache folder ('none': no disk cache; "
                   "default: $MI_TSPENV_CACHE or ~/.cache/mi_tspenv)")
    p.add_argument("--max-depth", type=typed(_integer, "--max-depth"), metavar="N",
                   help="max_depth of path/volpath/manylights")
    p.add_argument("--light-extent", metavar="point|texel",
                   help="manylights' light_extent: point (the integrator's default: a light "
                   "shines from its direction) or texel (from one of the four pixel centres "
                   "around it, drawn per sample: flickers less at 16 spp and more, noisier at "
                   "1 spp)")
    p.add_argument("--exposure", default="0", type=typed(_float, "--exposure"),
                   metavar="STOPS", help="PNG exposure in stops (default 0)")
    p.add_argument("--tonemap", default="reinhard", choices=TONEMAPS,
                   help="PNG tone mapping (default reinhard)")
    p.add_argument("--mp4", action="store_true", help="also write DIR/sequence.mp4 of the PNGs "
                   "(H.264)")
    p.add_argument("--fps", default="24", type=typed(_float, "--fps"),
                   help="MP4 frame rate (default 24)")
    p.add_argument("--workers", type=typed(positive_int, "--workers"), metavar="N",
                   help="render on a local Dask cluster of N worker processes (the sample "
                   "pass runs first; needs the 'farm' extra)")
    p.add_argument("--scheduler", help="render on an existing Dask scheduler, e.g. "
                   "tcp://host:8786 (instead of --workers)")
    p.add_argument("--threads-per-worker", type=typed(positive_int, "--threads-per-worker"),
                   metavar="N", help="Dr.Jit threads of each Dask worker (default: the cores "
                   "divided among the local workers)")
    return p


def farm_from_args(args):
    """The :class:`~mi_tspenv.render.farm.FarmConfig` of ``--workers``/``--scheduler``, or None
    for a serial render."""
    if args.workers is None and args.scheduler is None and args.threads_per_worker is None:
        return None
    if args.workers is not None and args.scheduler is not None:
        raise UsageError("--workers: give --workers or --scheduler, not both")
    if args.workers is None and args.scheduler is None:
        raise UsageError("--threads-per-worker: needs --workers or --scheduler")
    try:
        import distributed  # noqa: F401 - the optional 'farm' extra
    except ImportError as e:
        raise UsageError(f"--workers: Dask is not installed ({e}); pip install "
                         "'mi-tspenv[farm]'") from None
    from ..render.farm import FarmConfig

    return FarmConfig(workers=args.workers, scheduler=args.scheduler,
                      threads_per_worker=args.threads_per_worker)


def config_from_args(argv: Sequence[str]):
    """Parse and check the arguments; returns ``(RenderConfig, args, is_demo)``."""
    from ..render.loop import RenderConfig

    demo = only_output_flags(argv)  # -q / -v alone still render the demo
    args = build_parser().parse_args([*DEMO, *argv] if demo else list(argv))
    scene = Path(args.scene) if args.scene else SCENES / DEMO_SCENE
    if not args.scene and not scene.is_file():
        raise UsageError(f"--scene: the default scene {scene} is missing (pass --scene)")
    if not scene.is_file():
        raise UsageError(f"--scene: {scene}: no such file")
    if args.variant:
        _select_variant(args.variant)
    out = args.out or f"out/{scene.stem}-{args.method or 'scene'}-{args.mode or 'scene'}"
    try:
        params = parse_params(args.params, "--params")
    except ValueError as e:
        raise UsageError(str(e)) from None
    cfg = RenderConfig(
        scene=str(scene),
        out=out,
        sequence=args.sequence,
        method=args.method,
        mode=args.mode,
        integrator=args.integrator,
        frames=args.frames or (0, None, 1),
        resolution=args.res,
        spp=args.spp,
        env_resolution=args.env_res,
        seed=args.seed,
        n_lights=args.n_lights,
        params=params,
        n_frames=args.n_frames,
        cache_dir=args.cache_dir,
        max_depth=args.max_depth,
        integrator_props=({"light_extent": args.light_extent}
                          if args.light_extent is not None else {}),
        exposure=args.exposure,
        tonemap=args.tonemap,
        mp4=bool(args.mp4),
        fps=args.fps,
        variant=args.variant,
        overwrite=bool(args.overwrite),
    )
    return cfg, args, demo


def _select_variant(name: str) -> None:
    import mitsuba as mi

    import mi_tspenv

    if name not in mi.variants():
        raise UsageError(f"--variant: unknown {name!r} (available: {', '.join(mi.variants())})")
    try:
        mi_tspenv.set_variant(name)
    except (RuntimeError, ImportError) as e:
        raise UsageError(f"--variant: {name} cannot run here ({e})") from None


def _main(argv: list[str]) -> int:
    import mi_tspenv  # noqa: F401 - selects the variant and registers the plugins

    from ..render.loop import render_sequence
    from ..runfolder import RunMismatch
    from .progress import Progress

    cfg, args, demo = config_from_args(argv)
    if demo:
        log.info("no arguments: rendering the demo (%s, frames 0:120, 160x160 px, 4 spp) into "
                 "%s", Path(cfg.scene).name, cfg.out)
    log.debug("configuration: %s", cfg)
    farm = farm_from_args(args)
    try:
        if farm is None:
            res = render_sequence(cfg, progress=None if args.quiet else Progress())
        else:
            from ..render.farm import render_farm
            from ..render.loop import clear_outputs

            if cfg.overwrite:
                clear_outputs(cfg)
            res = render_farm(cfg, farm, progress=None if args.quiet else Progress(),
                              sample_progress=None if args.quiet else Progress())
    except RunMismatch as e:
        raise UsageError(f"{e} (or --overwrite to replace it)") from None
    line = (f"{program(PROG)}: {res['rendered']} frames rendered, {res['skipped']} already "
            f"complete, in {res['wall_s']:.1f} s -> {Path(res['out']).resolve()}")
    if res["mp4"]:
        line += f" (video: {Path(res['mp4']).resolve()})"
    print(line)
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point: returns the exit status (0, or 2 on bad input)."""
    return run_main(PROG, _main, argv)


if __name__ == "__main__":
    sys.exit(main())
