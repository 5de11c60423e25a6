"""``render_seq``: render an environment sequence on a scene, one image per frame.

::

    python scripts/render_seq.py              # the default demo: flame on grace_flame.xml
    python scripts/render_seq.py --scene XML --sequence SPEC --method M --mode lights|strata \\
        --integrator manylights|direct|path --frames A:B --res WxH --spp N --env-res WxH \\
        --seed N|frame --out DIR --variant V [--n-lights N] [--params k=v,...] [--mp4] ...

Flags override the scene's ``tspenvmap`` emitter, integrator, film and sampler; what is not
given comes from the scene file. See ``docs/interface.md`` and :mod:`mi_tspenv.render.loop`.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from pathlib import Path

from ..resources import scenes_dir
from .args import (
    Parser,
    UsageError,
    parse_env_res,
    parse_frames,
    parse_params,
    parse_seed,
    parse_wxh,
    positive_int,
    run_main,
)

PROG = "render_seq"
#: The scenes shipped with the project (a source checkout's ``scenes/``).
SCENES = scenes_dir()
#: The demo rendered when no argument is given.
DEMO = {"scene": "grace_flame.xml", "out": "out/demo", "frames": "0:120", "res": "160x160",
        "spp": "4", "env_res": "256x128", "mp4": True}


def build_parser() -> Parser:
    """The argument parser."""
    p = Parser(prog=PROG, description="Render an HDR environment sequence on a scene: one "
               "EXR, PNG and JSON per frame (resumable). No arguments: the default demo.")
    p.add_argument("--scene", help="scene XML with a tspenvmap emitter "
                   f"(default: {DEMO['scene']} of the project's scenes/)")
    p.add_argument("--sequence", help="sequence spec: a built-in name, a printf pattern, a "
                   "folder of frames or one file (default: the scene's)")
    p.add_argument("--method", help="light-set method, or envmap for Mitsuba's own envmap "
                   "(default: the scene's)")
    p.add_argument("--mode", help="lights (one directional light per stratum) or strata "
                   "(continuous, unbiased)")
    p.add_argument("--integrator", help="manylights, direct, path or volpath (default: the "
                   "scene's in lights mode, direct in strata mode and for envmap)")
    p.add_argument("--frames", help="half-open frame range A:B (default: all)")
    p.add_argument("--res", help="film resolution WxH (default: the scene's)")
    p.add_argument("--spp", help="samples per pixel (default: the scene's)")
    p.add_argument("--env-res", help="resample the environment frames to WxH (W = 2H)")
    p.add_argument("--seed", default="0", help="render seed: an integer for every frame "
                   "(default 0) or 'frame' for the frame index")
    p.add_argument("--out", help="output folder (default: out/demo for the demo, else "
                   "out/<scene>-<method>-<mode>)")
    p.add_argument("--variant", help="Mitsuba variant (default: llvm_ad_rgb when a usable "
                   "LLVM is present, else scalar_rgb)")
    p.add_argument("--n-lights", help="light budget per frame (default: the method's choice; "
                   "methods other than tsp follow tsp's count)")
    p.add_argument("--params", help="method parameters, k=v,k=v or a JSON object")
    p.add_argument("--n-frames", help="frame count of a built-in sequence")
    p.add_argument("--cache-dir", help="light-set cache folder ('none': no disk cache; "
                   "default: $MI_TSPENV_CACHE or ~/.cache/mi_tspenv)")
    p.add_argument("--max-depth", help="max_depth of path/volpath/manylights")
    p.add_argument("--exposure", default="0", help="PNG exposure in stops (default 0)")
    p.add_argument("--tonemap", default="reinhard", help="PNG tone mapping: reinhard or clip")
    p.add_argument("--mp4", action="store_true", help="also write DIR/sequence.mp4 of the PNGs")
    p.add_argument("--fps", default="24", help="MP4 frame rate (default 24)")
    p.add_argument("--workers", help="render on a local Dask cluster of N worker processes "
                   "(the sample pass runs first; needs the 'farm' extra)")
    p.add_argument("--scheduler", help="render on an existing Dask scheduler, e.g. "
                   "tcp://host:8786 (instead of --workers)")
    p.add_argument("--threads-per-worker", help="Dr.Jit threads of each Dask worker "
                   "(default: the cores divided among the local workers)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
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

    tpw = args.threads_per_worker
    return FarmConfig(workers=positive_int(args.workers, "--workers") if args.workers else None,
                      scheduler=args.scheduler,
                      threads_per_worker=positive_int(tpw, "--threads-per-worker") if tpw
                      else None)


def _float(text: str, name: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise UsageError(f"{name}: expected a number, got {text!r}") from None


def config_from_args(argv: Sequence[str]):
    """Parse and check the arguments; returns ``(RenderConfig, args, is_demo)``."""
    from ..render.loop import INTEGRATORS, RenderConfig

    args = build_parser().parse_args(list(argv))
    demo = len(argv) == 0
    if demo:
        for k, v in DEMO.items():
            if k != "scene" and getattr(args, k) in (None, False):
                setattr(args, k, v)
    scene = Path(args.scene) if args.scene else SCENES / DEMO["scene"]
    if not args.scene and not scene.is_file():
        raise UsageError(f"--scene: the default scene {scene} is missing (pass --scene)")
    if not scene.is_file():
        raise UsageError(f"--scene: {scene}: no such file")
    if args.variant:
        _select_variant(args.variant)
    _check_names(args, INTEGRATORS)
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
        frames=parse_frames(args.frames) if args.frames else (0, None),
        resolution=parse_wxh(args.res, "--res") if args.res else None,
        spp=positive_int(args.spp, "--spp") if args.spp else None,
        env_resolution=parse_env_res(args.env_res) if args.env_res else None,
        seed=parse_seed(args.seed),
        n_lights=positive_int(args.n_lights, "--n-lights") if args.n_lights else None,
        params=params,
        n_frames=positive_int(args.n_frames, "--n-frames") if args.n_frames else None,
        cache_dir=args.cache_dir,
        max_depth=int(_float(args.max_depth, "--max-depth")) if args.max_depth else None,
        exposure=_float(args.exposure, "--exposure"),
        tonemap=args.tonemap,
        mp4=bool(args.mp4),
        fps=_float(args.fps, "--fps"),
        variant=args.variant,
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


def _check_names(args, integrators: Sequence[str]) -> None:
    from ..methods import method_names
    from ..render.emitter import MODES
    from ..render.outputs import TONEMAPS

    names = method_names()
    if args.method is not None and args.method not in names:
        raise UsageError(f"--method: unknown {args.method!r} (choose from {', '.join(names)})")
    if args.mode is not None and args.mode not in MODES:
        raise UsageError(f"--mode: unknown {args.mode!r} (choose from {', '.join(MODES)})")
    if args.integrator is not None and args.integrator not in integrators:
        raise UsageError(f"--integrator: unknown {args.integrator!r} "
                         f"(choose from {', '.join(integrators)})")
    if args.tonemap not in TONEMAPS:
        raise UsageError(f"--tonemap: unknown {args.tonemap!r} (choose from {', '.join(TONEMAPS)})")


def _main(argv: list[str]) -> int:
    import mi_tspenv  # noqa: F401 - selects the variant and registers the plugins

    from ..render.loop import render_sequence
    from .progress import Progress

    cfg, args, demo = config_from_args(argv)
    if demo:
        print(f"{PROG}: no arguments: rendering the demo ({Path(cfg.scene).name}, frames "
              f"{DEMO['frames']}, {DEMO['res']} px, {DEMO['spp']} spp) into {cfg.out}",
              file=sys.stderr)
    farm = farm_from_args(args)
    if farm is None:
        res = render_sequence(cfg, progress=None if args.quiet else Progress())
    else:
        from ..render.farm import render_farm

        res = render_farm(cfg, farm, progress=None if args.quiet else Progress(),
                          sample_progress=None if args.quiet else Progress())
    line = (f"{PROG}: {res['rendered']} frames rendered, {res['skipped']} already complete, "
            f"in {res['wall_s']:.1f} s -> {Path(res['out']).resolve()}")
    if res["mp4"]:
        line += f" (video: {Path(res['mp4']).resolve()})"
    print(line)
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point: returns the exit status (0, or 2 on bad input)."""
    return run_main(PROG, _main, argv)


if __name__ == "__main__":
    sys.exit(main())
