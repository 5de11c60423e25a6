"""Flicker and error of ``tspenvmap`` in ``strata`` mode against Mitsuba's ``envmap`` (issue 11).

Issue 11's target, at equal samples per pixel with ``direct`` on every scene of the study: the
temporal inconsistency ``E(t)`` of ``strata`` mode at most half that of ``envmap`` with a fixed
seed, and its RMSE at most ``envmap``'s. For each (sequence, scene) of
:data:`~mi_tspenv.studies.experiment.FULL` this renders the first frames with

- ``envmap`` and ``tspenvmap`` (``strata`` mode, each setting of the configuration: a warp of
  :data:`~mi_tspenv.render.stratawarp.WARPS` with its options), ``direct``, ``spp`` samples per
  pixel, one seed for every frame, with each sampler of the configuration;
- the reference: ``envmap``, ``direct``, ``ref_spp`` samples per pixel of a ``multijitter``
  sampler, another seed;

every camera ray through a pixel centre (:func:`~mi_tspenv.report.pixelcentres.render_centres`,
as the study does), and reports the mean ``E(t)`` and RMSE of each against the reference and
their ratios to ``envmap`` with the same sampler and with ``independent`` (the study's), and
the render time of each setting against ``envmap``'s (:func:`render_times`).

``python -m mi_tspenv.studies.strata_study --out results`` writes ``results/strata_study.md``
and ``.json`` (the default configuration: 4.6 minutes on the shared 2-core machine at load 11,
13 at load 25-30); ``--timing-only`` prints the render times alone (about a minute).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from .experiment import FULL

#: Seeds of the renders under test and of the reference.
SEED, REFERENCE_SEED = 0, 104729


@dataclass(frozen=True)
class StrataStudyConfig:
    """What :func:`run_strata_study` renders.

    Attributes
    ----------
    combos
        ``(sequence, scene file in scenes/)`` pairs.
    n_frames
        Frame count of the built-in sequences (their time scale, as in the study).
    frames
        How many of the first frames are rendered.
    film, env_res
        Film and environment resolutions ``(W, H)``.
    spp, ref_spp
        Samples per pixel of the renders under test and of the reference.
    samplers
        Mitsuba samplers the renders under test are made with.
    warps
        ``tspenvmap`` settings compared, as ``warp[:order][:hold][:wN]`` (``wN``: ``window``
        N).
    seeds
        Seeds ``0 .. seeds - 1``, each the one seed of every frame of a run; E(t) and RMSE
        are their means (a fixed seed's luck persists over the frames, so one is not enough).
    """

    combos: tuple[tuple[str, str], ...] = FULL.combos
    n_frames: int = FULL.n_frames
    frames: int = 8
    film: tuple[int, int] = (32, 32)
    env_res: tuple[int, int] = FULL.env_res
    spp: int = 16
    ref_spp: int = 1024
    samplers: tuple[str, ...] = ("independent",)
    warps: tuple[str, ...] = ("conditional", "hierarchical", "nested:rows", "patches:id",
                              "conditional:w2")
    seeds: int = 2


#: A small configuration for a check (about a minute).
QUICK = StrataStudyConfig(combos=(("flame", "spheres.xml"),), frames=4, film=(24, 24),
                          env_res=(64, 32), ref_spp=256, warps=("conditional", "nested:rows"))


def _load(xml: Path, sequence: str, cfg: StrataStudyConfig, kind: str, first: str):
    import mitsuba as mi

    from ..render.scene import SceneOverrides, load_scene

    w, h = cfg.env_res
    emitter = {"filename": sequence, "resolution": f"{w}x{h}", "n_frames": cfg.n_frames,
               "method": "tsp", "cache_dir": "none", "frame": 0, "mode": "strata",
               **_warp(kind)}
    ov = SceneOverrides(emitter=emitter, integrator="direct", resolution=tuple(cfg.film), spp=1,
                        envmap=first if kind == "envmap" else None)
    scene, eid = load_scene(xml, ov)
    return scene, mi.traverse(scene), eid


def _warp(kind: str) -> dict:
    """``tspenvmap`` properties of a setting ``warp[:order][:hold][:wN]`` (``wN``: window N)."""
    if kind == "envmap":
        return {}
    from ..render.stratawarp import ORDERS, WARPS

    warp, *rest = kind.split(":")
    out = {"warp": warp, "order": "id", "hold": 0.0, "window": 1}
    try:
        for i, part in enumerate(rest):
            if part.startswith("w") and part[1:].isdigit():
                out["window"] = int(part[1:])
            elif i == 0 and part:
                out["order"] = part
            elif part:
                out["hold"] = float(part)
    except ValueError:
        raise ValueError(f"warps: {kind!r} is not warp[:order][:hold][:wN]") from None
    if warp not in WARPS or out["order"] not in ORDERS:
        raise ValueError(f"warps: {kind!r}: the warp is one of {', '.join(WARPS)}, the order "
                         f"one of {', '.join(ORDERS)}")
    return out


def _show(params, eid: str, kind: str, t: int, frame: np.ndarray) -> None:
    from ..render.scene import envmap_data

    if kind == "envmap":
        params[f"{eid}.data"] = envmap_data(frame)
    else:
        params[f"{eid}.frame"] = t
    params.update()


def study_combo(sequence: str, scene: str, cfg: StrataStudyConfig, tmp: Path,
                log: Callable[[str], None] = print) -> list[dict]:
    """The rows of one (sequence, scene): one per (method, sampler)."""
    from ..frameio import write_exr
    from ..metrics import rmse, temporal_inconsistency
    from ..report.pixelcentres import render_centres
    from .experiment import StudyConfig, load_frames, scene_path

    study = StudyConfig(name="strata", combos=((sequence, scene),), n_frames=cfg.n_frames,
                        film=cfg.film, env_res=cfg.env_res)
    frames = load_frames(sequence, study)[: cfg.frames]
    first = str(tmp / f"{sequence}_first.exr")
    write_exr(first, frames[0])
    xml = scene_path(scene)
    loaded = {k: _load(xml, sequence, cfg, k, first) for k in ("envmap", *cfg.warps)}
    renders: dict[tuple[str, str], list[np.ndarray]] = {}
    for t, frame in enumerate(frames):
        for kind, (sc, params, eid) in loaded.items():
            _show(params, eid, kind, t, frame)
            if kind == "envmap":
                renders.setdefault(("reference", "multijitter"), []).append(
                    render_centres(sc, cfg.ref_spp, REFERENCE_SEED, sampler="multijitter"))
            for sampler in cfg.samplers:
                for seed in range(cfg.seeds):
                    renders.setdefault((kind, sampler, seed), []).append(
                        render_centres(sc, cfg.spp, SEED + seed, sampler=sampler))
        log(f"  {sequence}/{scene}: frame {t + 1}/{len(frames)}")
    ref = renders.pop(("reference", "multijitter"))
    rows = []
    for kind in loaded:
        for sampler in cfg.samplers:
            runs = [renders[kind, sampler, seed] for seed in range(cfg.seeds)]
            e_t = [float(np.mean(temporal_inconsistency(imgs, ref))) for imgs in runs]
            err = [float(np.mean([rmse(a, b) for a, b in zip(imgs, ref, strict=True)]))
                   for imgs in runs]
            rows.append({"sequence": sequence, "scene": scene,
                         "method": "envmap" if kind == "envmap" else f"strata-{kind}",
                         "sampler": sampler, "e_t": float(np.mean(e_t)),
                         "rmse": float(np.mean(err)), "e_t_seeds": e_t, "rmse_seeds": err})
    for row in rows:
        same = next(r for r in rows if r["method"] == "envmap" and r["sampler"] == row["sampler"])
        base = next(r for r in rows if r["method"] == "envmap" and r["sampler"] == "independent")
        row["e_t_vs_envmap_same_sampler"] = row["e_t"] / same["e_t"]
        row["rmse_vs_envmap_same_sampler"] = row["rmse"] / same["rmse"]
        row["e_t_vs_envmap_independent"] = row["e_t"] / base["e_t"]
        row["rmse_vs_envmap_independent"] = row["rmse"] / base["rmse"]
        row["target_met"] = bool(row["e_t_vs_envmap_independent"] <= 0.5
                                 and row["rmse_vs_envmap_independent"] <= 1.0)
    return rows


def run_strata_study(cfg: StrataStudyConfig = StrataStudyConfig(), out: str | Path | None = None,
                     log: Callable[[str], None] = print, timing: bool = False) -> list[dict]:
    """Every combination of ``cfg``; with ``out``, also ``strata_study.json`` and ``.md`` there
    (with ``timing``, also the render times of :func:`render_times`).

    Returns
    -------
    list of dict
        One row per (sequence, scene, method, sampler): ``e_t``, ``rmse``, their ratios to
        ``envmap`` (same sampler; ``independent``) and ``target_met``.
    """
    import tempfile

    for kind in cfg.warps:
        _warp(kind)
    rows: list[dict] = []
    with tempfile.TemporaryDirectory() as tmp:
        for sequence, scene in cfg.combos:
            rows += study_combo(sequence, scene, cfg, Path(tmp), log)
    times = render_times(cfg, log=log) if timing else None
    if out is not None:
        from ..fileio import atomic_write_bytes, write_json

        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        write_json(out / "strata_study.json", {"config": asdict(cfg), "rows": rows,
                                                "render_ms": times})
        atomic_write_bytes(out / "strata_study.md", markdown(rows, cfg, times).encode())
    return rows


def render_times(cfg: StrataStudyConfig, combo: tuple[str, str] = ("flame", "grace_flame.xml"),
                 film: tuple[int, int] = (64, 64), frame: int = 1, repeats: int = 7,
                 log: Callable[[str], None] = print) -> dict[str, float]:
    """Median wall time (ms) of ``mi.render`` at ``cfg.spp`` with ``direct`` for ``envmap`` and
    each setting of ``cfg.warps`` on one frame of ``combo``; the settings take turns in each
    repeat (a compiling render first), so load on the machine falls on all alike."""
    import tempfile
    import time
    from dataclasses import replace

    import drjit as dr
    import mitsuba as mi

    from ..frameio import write_exr
    from .experiment import StudyConfig, load_frames, scene_path

    sequence, scene = combo
    cfg = replace(cfg, film=film)
    study = StudyConfig(name="strata", combos=(combo,), n_frames=cfg.n_frames, film=film,
                        env_res=cfg.env_res)
    frames = load_frames(sequence, study)[: frame + 1]
    times: dict[str, list[float]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        first = str(Path(tmp) / "first.exr")
        write_exr(first, frames[0])
        loaded = {k: _load(scene_path(scene), sequence, cfg, k, first)
                  for k in ("envmap", *cfg.warps)}
        for kind, (sc, params, eid) in loaded.items():
            _show(params, eid, kind, frame, frames[frame])
            np.asarray(mi.render(sc, spp=cfg.spp, seed=0))
        for r in range(repeats):
            for kind, (sc, _, _) in loaded.items():
                t0 = time.perf_counter()
                img = mi.render(sc, spp=cfg.spp, seed=r)
                dr.eval(img)
                np.asarray(img)
                times.setdefault(kind, []).append((time.perf_counter() - t0) * 1e3)
            log(f"  timing: repeat {r + 1}/{repeats}")
    return {k: float(np.median(v)) for k, v in times.items()}


def markdown(rows: Sequence[dict], cfg: StrataStudyConfig,
             times: dict[str, float] | None = None) -> str:
    """The rows as Markdown: a summary of the ratios per combination, the full table, the
    render times (when given)."""
    head = (f"Strata mode against envmap: `direct`, {cfg.spp} spp, means over {cfg.seeds} "
            f"seeds (one per run), {cfg.frames} frames of "
            f"{cfg.n_frames}, film {cfg.film[0]}x{cfg.film[1]}, environment "
            f"{cfg.env_res[0]}x{cfg.env_res[1]}, reference envmap {cfg.ref_spp} spp "
            "multijitter. Target: E(t) ratio <= 0.5 and RMSE ratio <= 1 against envmap "
            "`independent` with the same fixed seed.\n\n")
    methods = list(dict.fromkeys(r["method"] for r in rows if r["method"] != "envmap"))
    combos = list(dict.fromkeys((r["sequence"], r["scene"]) for r in rows))
    summary = ("E(t) / RMSE ratios to envmap (`independent`):\n\n| sequence | scene | "
               + " | ".join(methods) + " |\n|---|---|" + "---|" * len(methods) + "\n")
    for seq, scene in combos:
        cells = []
        for m in methods:
            r = next((r for r in rows if (r["sequence"], r["scene"], r["method"]) == (seq, scene, m)
                      and r["sampler"] == "independent"), None)
            cells.append("" if r is None else f"{r['e_t_vs_envmap_independent']:.2f} / "
                         f"{r['rmse_vs_envmap_independent']:.2f}")
        summary += f"| {seq} | {scene} | " + " | ".join(cells) + " |\n"
    table = ("\nEvery row (ratios to envmap with the same sampler / with `independent`):\n\n"
             "| sequence | scene | method | sampler | E(t) | RMSE | E(t)/envmap | RMSE/envmap "
             "| target |\n|---|---|---|---|---|---|---|---|---|\n")
    lines = [f"| {r['sequence']} | {r['scene']} | {r['method']} | {r['sampler']} | "
             f"{r['e_t']:.5f} | {r['rmse']:.5f} | {r['e_t_vs_envmap_same_sampler']:.2f} / "
             f"{r['e_t_vs_envmap_independent']:.2f} | {r['rmse_vs_envmap_same_sampler']:.2f} / "
             f"{r['rmse_vs_envmap_independent']:.2f} | {'met' if r['target_met'] else 'missed'} |"
             for r in rows]
    text = head + summary + table + "\n".join(lines) + "\n"
    if times:
        base = times["envmap"]
        text += ("\nRender time (`mi.render`, flame frame 1 on grace_flame.xml, 64x64, "
                 f"{cfg.spp} spp, `direct`, median of 7, the settings taking turns):\n\n"
                 "| method | ms | / envmap |\n|---|---|---|\n"
                 + "".join(f"| {'envmap' if k == 'envmap' else 'strata-' + k} | {v:.1f} | "
                           f"{v / base:.2f} |\n" for k, v in times.items()))
    return text


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m mi_tspenv.studies.strata_study [--quick] [--frames N] [--spp N] [--seeds N]
    [--warps A,B] [--no-timing | --timing-only] [--out DIR]``."""
    import argparse
    from dataclasses import replace

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="one small combination")
    ap.add_argument("--frames", type=int, help="frames rendered per combination")
    ap.add_argument("--spp", type=int, help="samples per pixel under test")
    ap.add_argument("--seeds", type=int, help="fixed seeds per setting (means over them)")
    ap.add_argument("--warps", help="comma-separated settings warp[:order][:hold][:wN]")
    ap.add_argument("--no-timing", action="store_true", help="skip the render-time table")
    ap.add_argument("--timing-only", action="store_true",
                    help="only the render times (printed; nothing written)")
    ap.add_argument("--out", default="out/strata_study", help="folder for the json and md")
    args = ap.parse_args(argv)
    cfg = QUICK if args.quick else StrataStudyConfig()
    for key in ("frames", "spp", "seeds"):
        value = getattr(args, key)
        if value is not None:
            if value < 1 or (key == "frames" and value < 2):
                print(f"--{key}: must be at least {2 if key == 'frames' else 1}, got {value}")
                return 2
            cfg = replace(cfg, **{key: value})
    if args.warps:
        cfg = replace(cfg, warps=tuple(w for w in args.warps.split(",") if w))
    try:
        for kind in cfg.warps:
            _warp(kind)
    except ValueError as e:
        print(e)
        return 2
    if args.timing_only:
        times = render_times(cfg)
        print("\n".join(f"{k}: {v:.1f} ms ({v / times['envmap']:.2f} x envmap)"
                        for k, v in times.items()))
        return 0
    rows = run_strata_study(cfg, args.out, timing=not args.no_timing)
    print(markdown(rows, cfg))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
