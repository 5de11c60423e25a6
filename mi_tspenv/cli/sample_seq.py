"""``sample_seq`` (the ``sample`` command): the sample pass that fills the light-set store.

::

    python scripts/sample_seq.py --sequence SPEC [--method M] [--cache-dir DIR] \\
        [--frames A:B[:S]] [--env-res WxH] [--n-frames N] [--n-lights N] [--params k=v,...] \\
        [--checkpoint-every K] [--out DIR [--figures K]]

Runs the online sampler once, in frame order, over frames ``0 .. B - 1`` and stores every
frame's light set in the store that ``render_seq`` (and the ``tspenvmap`` emitter) read, keyed as
they key it; after it, render shards need no sampling (see :mod:`mi_tspenv.sample_pass`). The
pass is resumable: the sampler's state is checkpointed every ``K`` frames and at exit, and a
rerun goes on from there; frames already stored are not recomputed.

With ``--out DIR`` it also writes, for frames ``A .. B - 1`` (every ``S``-th),
``DIR/frame_%04d.json`` (counts, ids kept, timings), every ``K`` frames pictures like the
paper's Figures 1-3 in ``DIR/figures/`` (superpixels in persistent colours, strata after the
merge and after merge-and-split, strata mapped from the previous frame, and an overview) for
the frames this pass computes, ``DIR/summary.json`` and ``DIR/run.json``. Nothing is ever
half-written, and an earlier run's reports in ``DIR`` are replaced only with ``--overwrite``.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ..fileio import write_json
from ..lights import FrameLights
from ..render.outputs import write_png
from ..runfolder import RunMismatch
from .args import (
    Parser,
    UsageError,
    non_negative_int,
    parse_env_res,
    parse_frames,
    parse_params,
    positive_int,
    program,
    run_main,
    typed,
)
from .progress import Progress

PROG = "sample_seq"


def build_parser() -> Parser:
    """The argument parser."""
    p = Parser(prog=PROG, description="Sample an HDR environment sequence once, in order, into "
               "the light-set store that renders read (resumable); optionally reports and "
               "pictures of the strata.")
    p.add_argument("--sequence", required=True, help="a built-in name, a printf pattern, a "
                   "folder of frames or one file")
    from ..methods import names

    p.add_argument("--method", default="tsp", choices=names(("online", "offline")),
                   help="sampling method (default tsp)")
    p.add_argument("--cache-dir", help="the light-set store (default: $MI_TSPENV_CACHE or "
                   "~/.cache/mi_tspenv; render_seq's --cache-dir)")
    p.add_argument("--frames", type=typed(parse_frames), metavar="A:B[:S]",
                   help="frames start:stop:step to report, half-open (default: all); every "
                   "frame before B is sampled (the sampler is online)")
    p.add_argument("--env-res", help="resample the frames to WxH (W = 2H)")
    p.add_argument("--n-frames", help="frame count of a built-in sequence")
    p.add_argument("--n-lights", help="light budget per frame (tsp: a cap)")
    p.add_argument("--params", help="method parameters, k=v,k=v or a JSON object")
    p.add_argument("--checkpoint-every", default="16", help="frames between two checkpoints "
                   "of the sampler state (default 16; one is also written at exit)")
    p.add_argument("--out", help="folder for per-frame reports, pictures and a summary")
    p.add_argument("--figures", default="10", help="with --out: pictures every K frames (0: "
                   "none; default 10)")
    p.add_argument("--overwrite", action="store_true", help="replace an earlier run's reports "
                   "in --out (without it they are never touched)")
    return p


def write_figures(out: Path, t: int, frame: np.ndarray, res: FrameLights, sampler) -> None:
    """Pictures of frame ``t``'s superpixels and strata (the paper's Figures 1-3)."""
    from ..render.outputs import tonemap
    from ..report.figures import auto_exposure, region_picture, stack, upscale

    fig = out / "figures"
    ids = res.lights.ids
    impl = getattr(sampler, "_impl", None)
    strata = getattr(impl, "last_strata", None)
    sp = getattr(impl, "last_superpixels", None)
    if sp is not None:
        superpixels = region_picture(frame, sp.labels, sp.ids)
        write_png(fig / f"superpixels_{t:04d}.png", upscale(superpixels))
        write_png(fig / f"overview_{t:04d}.png", upscale(stack([
            tonemap(frame, auto_exposure(frame)), superpixels,
            region_picture(frame, res.labels, ids)])))
    if strata is not None:
        merged = region_picture(frame, strata.merged_labels,
                                np.arange(strata.merged_labels.max() + 1) + 7919 * t)
        write_png(fig / f"merge_split_{t:04d}.png",
                  upscale(stack([merged, region_picture(frame, res.labels, ids)])))
        write_png(fig / f"mapped_{t:04d}.png",
                  upscale(stack([region_picture(frame, strata.mapped_labels,
                                                np.arange(strata.mapped_labels.max() + 1)),
                                 region_picture(frame, res.labels, ids)])))
    elif res.labels is not None:
        write_png(fig / f"strata_{t:04d}.png", upscale(region_picture(frame, res.labels, ids)))


def _frame_info(t: int, res: FrameLights, prev_ids: np.ndarray | None) -> dict:
    kept = None if prev_ids is None or len(res.lights) == 0 else float(
        np.isin(res.lights.ids, prev_ids).mean())
    return {"frame": t, "lights": len(res.lights), "sample_ms": res.timings_ms.get("total"),
            "ids_kept": kept, "stats": res.stats, "timings_ms": res.timings_ms}


def config_from_args(argv: Sequence[str]):
    """Parse and check the arguments; returns ``(SampleConfig, start, args)``."""
    from ..sample_pass import SampleConfig

    args = build_parser().parse_args(list(argv))
    env_res = parse_env_res(args.env_res) if args.env_res else None
    start, stop, step = args.frames or (0, None, 1)
    cfg = SampleConfig(
        sequence=args.sequence,
        method=args.method,
        params=parse_params(args.params, "--params"),
        n_lights=positive_int(args.n_lights, "--n-lights") if args.n_lights else None,
        env_resolution=env_res,
        n_frames=positive_int(args.n_frames, "--n-frames") if args.n_frames else None,
        store=args.cache_dir,
        stop=stop,
        checkpoint_every=positive_int(args.checkpoint_every, "--checkpoint-every"),
    )
    if args.cache_dir is not None and args.cache_dir.lower() == "none":
        raise UsageError("--cache-dir: the sample pass fills a store on disk; 'none' has none")
    return cfg, (start, step), args


def main_impl(argv: list[str]) -> int:
    """Parse ``argv``, run the sample pass and write the reports."""
    from ..sample_pass import sample_pass

    cfg, (start, step), args = config_from_args(argv)
    out = Path(args.out) if args.out else None
    every = non_negative_int(args.figures, "--figures") if out is not None else 0
    folder = _report_folder(out, cfg, start, args.overwrite) if out is not None else None

    def on_frame(t: int, frame, res: FrameLights, sampler, ms: float) -> None:
        if every > 0 and t >= start and (t - start) % step == 0 and t % every == 0:
            write_figures(out, t, frame, res, sampler)

    try:
        res = sample_pass(cfg, on_frame, None if args.quiet else Progress())
    except ValueError as e:
        msg = str(e)
        raise UsageError(f"--{msg}" if msg.split(":")[0] in ("method", "params", "frames")
                         else msg) from None
    print(f"{program(PROG)}: {res.written} frames sampled into the store, "
          f"{res.frames - res.written} already there ({res.computed} sampler steps from frame "
          f"{res.resumed_from}) in {res.wall_s:.1f} s -> {res.store}", file=sys.stderr)
    if folder is not None:
        _reports(folder, cfg, start, step, res)
    return 0


#: What a rerun into the same ``--out`` must share with the run that made its reports.
RUN_KEY = ("sequence", "method", "params", "n_lights", "env_resolution", "n_frames")


def _report_folder(out: Path, cfg, start: int, overwrite: bool = False):
    """The ``--out`` folder, checked before the pass (which may take hours): not a folder of the
    input frames, writable, not holding reports of another run or of other input (with
    ``overwrite`` an earlier run's reports are removed instead: :func:`clear_reports`)."""
    from dataclasses import asdict

    from ..runfolder import RunFolder
    from ..sample_pass import load_config_sequence, open_store

    seq = load_config_sequence(cfg)
    folder = RunFolder(out, asdict(cfg), RUN_KEY)
    folder.check_place(seq.files)
    if overwrite:
        clear_reports(out)
    try:
        folder.check_record()
    except RunMismatch as e:
        raise UsageError(f"{e} (or --overwrite to replace it)") from None
    stop = len(seq) if cfg.stop is None else min(int(cfg.stop), len(seq))
    done = [t for t in range(start, stop) if folder.marker(t).is_file()]
    if done:
        store = open_store(cfg, seq)
        try:
            for t in done:
                folder.done(t, store.provider.key(t))  # RunMismatch: made from other input
        except RunMismatch as e:
            raise UsageError(f"{e} (or --overwrite to replace it)") from None
    return folder


def clear_reports(out: Path) -> int:
    """Remove an earlier run's reports from ``out`` (``--overwrite``): ``run.json``,
    ``summary.json``, ``frame_NNNN.json`` and the pictures of ``figures/``; any other file
    stays. Their count."""
    import re

    ours = re.compile(r"(run|summary)\.json|frame_\d{4,}\.json")
    pictures = re.compile(r"(superpixels|overview|merge_split|mapped|strata)_\d{4,}\.png")
    removed = 0
    for folder, pattern in ((out, ours), (out / "figures", pictures)):
        if folder.is_dir():
            for f in sorted(folder.iterdir()):
                if f.is_file() and pattern.fullmatch(f.name):
                    f.unlink()
                    removed += 1
    return removed


def _reports(folder, cfg, start: int, step: int, res) -> None:
    from dataclasses import asdict

    from ..sample_pass import open_store

    store = open_store(cfg)
    folder.record = {**asdict(cfg), "frames": [start, res.frames, step], "store": res.store}
    folder.open()
    infos = []
    for t in range(start, res.frames, step):
        fl = store.load(t)
        prev = store.load(t - 1).lights.ids if t > 0 else None
        info = {**_frame_info(t, fl, prev), "key": store.provider.key(t)}
        write_json(folder.marker(t), info)
        infos.append(info)
    _summary(folder.path, infos)


def _summary(out: Path, infos: list[dict]) -> None:
    kept = [i["ids_kept"] for i in infos if i["ids_kept"] is not None]
    counts = [i["lights"] for i in infos]
    ms = [i["sample_ms"] for i in infos if i["sample_ms"] is not None]
    summary = {
        "frames": len(infos),
        "lights_median": float(np.median(counts)),
        "lights_min": int(min(counts)),
        "lights_max": int(max(counts)),
        "ids_kept_mean": float(np.mean(kept)) if kept else None,
        "sample_ms_median": float(np.median(ms)) if ms else None,
    }
    write_json(out / "summary.json", summary)
    print(f"{program(PROG)}: {len(infos)} frames, {summary['lights_median']:.0f} lights "
          f"(median), ids kept {summary['ids_kept_mean'] or 0:.3f} -> {out}", file=sys.stderr)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point: exit status 0, or 2 with one line on stderr for bad input."""
    return run_main(PROG, main_impl, argv)


if __name__ == "__main__":
    sys.exit(main())
