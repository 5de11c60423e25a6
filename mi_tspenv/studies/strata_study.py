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

``--bounds`` writes ``strata_bounds.md`` and ``.json`` instead (:func:`run_bounds`, 4.2 minutes
at load 22): what limits the flicker of any warp on each combination. Per combination, the
reference's own floor (a second reference, another seed, against the first), the share of the
light that has to move from frame to frame whatever the warp (:func:`moved_share`), and, for
``envmap`` and the default warp, ``E(t)`` with a new seed every frame (errors renewed each
frame) and, on a sequence that turns rigidly (:func:`turn_per_frame`), with frame 0 turned by
``to_world`` instead: the samples then turn exactly with the light, the ideal of a warp that
follows it.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from .experiment import FULL

if TYPE_CHECKING:
    import mitsuba as mi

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


#: Built-in sequences that turn rigidly about the vertical axis by their generator's
#: ``turn_deg`` a frame (``room``: its daylight drifts by a few per cent besides).
TURNING = ("room",)
#: Seed of the second reference of :func:`run_bounds` (the reference's own floor).
SECOND_REFERENCE_SEED = 7919


def turn_per_frame(sequence: str) -> float | None:
    """Degrees a frame by which a built-in sequence of :data:`TURNING` turns (content towards
    larger ``u``), None for any other sequence."""
    import inspect

    from ..generators import GENERATORS

    if sequence not in TURNING:
        return None
    return float(inspect.signature(GENERATORS[sequence]).parameters["turn_deg"].default)


def moved_share(frames: Sequence[np.ndarray]) -> np.ndarray:
    """Per pair of consecutive frames, the total-variation distance ``0.5 sum |p_t - p_{t-1}|``
    between their normalised ``strata`` densities (patch masses): the least share of the
    samples that any warp must move to a different place."""
    from ..render.envtexture import patch_tables

    masses = [patch_tables(np.asarray(f)).mass.ravel() for f in frames]
    masses = [m / m.sum() if m.sum() > 0 else m for m in masses]
    pairs = zip(masses[:-1], masses[1:], strict=True)
    return np.array([0.5 * np.abs(b - a).sum() for a, b in pairs])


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


def _combo_scenes(sequence: str, scene: str, cfg: StrataStudyConfig, tmp: Path,
                  kinds: Sequence[str]) -> tuple[list[np.ndarray], dict]:
    """The frames of one (sequence, scene) and its scene loaded once per kind.

    ``envmap`` is Mitsuba's emitter on frame 0 (written into ``tmp``), any other kind the
    strata mode with that warp; each entry is ``(scene, parameters, emitter id)``.
    """
    from ..frameio import write_exr
    from .experiment import StudyConfig, load_frames, scene_path

    study = StudyConfig(name="strata", combos=((sequence, scene),), n_frames=cfg.n_frames,
                        film=cfg.film, env_res=cfg.env_res)
    frames = load_frames(sequence, study)[: cfg.frames]
    first = str(tmp / f"{sequence}_first.exr")
    write_exr(first, frames[0])
    xml = scene_path(scene)
    return frames, {k: _load(xml, sequence, cfg, k, first) for k in kinds}


def study_combo(sequence: str, scene: str, cfg: StrataStudyConfig, tmp: Path,
                log: Callable[[str], None] = print) -> list[dict]:
    """The rows of one (sequence, scene): one per (method, sampler)."""
    from ..metrics import rmse, temporal_inconsistency
    from ..report.pixelcentres import render_centres

    frames, loaded = _combo_scenes(sequence, scene, cfg, tmp, ("envmap", *cfg.warps))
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


def turned(degrees: float) -> mi.Transform4f:
    """The local rotation (``mi.Transform4f``) that turns a frame's content by ``degrees``
    towards larger ``u``, as :data:`TURNING` sequences turn."""
    import mitsuba as mi

    return mi.Transform4f().rotate([0, 1, 0], -degrees)


def per_frame_seed(seed: int, t: int) -> int:
    """The seed of frame ``t`` of run ``seed`` when every frame has its own (never one of the
    fixed seeds ``SEED + k`` of a run of fewer than 1000 seeds)."""
    return SEED + seed + 1000 * (t + 1)


def bounds_combo(sequence: str, scene: str, cfg: StrataStudyConfig, tmp: Path,
                 warp: str = "conditional", log: Callable[[str], None] = print) -> list[dict]:
    """The rows of :func:`run_bounds` for one (sequence, scene): ``envmap`` and ``warp``."""
    import mitsuba as mi

    from ..metrics import rmse, temporal_inconsistency
    from ..report.pixelcentres import render_centres

    frames, loaded = _combo_scenes(sequence, scene, cfg, tmp, ("envmap", warp))
    turn = turn_per_frame(sequence)
    r: dict[tuple, list[np.ndarray]] = {}

    def add(key: tuple, scene_, spp: int, seed: int, sampler: str = "independent") -> None:
        r.setdefault(key, []).append(render_centres(scene_, spp, seed, sampler=sampler))

    for t, frame in enumerate(frames):
        for kind, (sc, params, eid) in loaded.items():
            _show(params, eid, kind, t, frame)
            if kind == "envmap":
                add(("reference",), sc, cfg.ref_spp, REFERENCE_SEED, "multijitter")
                add(("second reference",), sc, cfg.ref_spp, SECOND_REFERENCE_SEED, "multijitter")
            for seed in range(cfg.seeds):
                add((kind, "fixed", seed), sc, cfg.spp, SEED + seed)
                add((kind, "per frame", seed), sc, cfg.spp, per_frame_seed(seed, t))
            if turn is not None:  # frame 0, turned as frame t is
                _show(params, eid, kind, 0, frames[0])
                key = f"{eid}.to_world"
                base = mi.Transform4f(params[key])
                params[key] = base @ turned(turn * t)
                params.update()
                if kind == "envmap":
                    add(("rigid reference",), sc, cfg.ref_spp, REFERENCE_SEED, "multijitter")
                for seed in range(cfg.seeds):
                    add((kind, "rigid", seed), sc, cfg.spp, SEED + seed)
                params[key] = base
                params.update()
        log(f"  bounds {sequence}/{scene}: frame {t + 1}/{len(frames)}")

    def e_t(imgs: list[np.ndarray], ref: list[np.ndarray]) -> float:
        return float(np.mean(temporal_inconsistency(imgs, ref)))

    ref = r["reference",]
    common = {"sequence": sequence, "scene": scene,
              "moved_share": float(np.mean(moved_share(frames))),
              "reference_floor": e_t(r["second reference",], ref)}
    rows = []
    for kind in loaded:
        row = {**common, "method": "envmap" if kind == "envmap" else f"strata-{kind}"}
        for run, key in (("fixed", "e_t"), ("per frame", "e_t_per_frame_seed"),
                         ("rigid", "e_t_rigid")):
            if (kind, run, 0) not in r:
                row[key] = None
                continue
            refs = r["rigid reference",] if run == "rigid" else ref
            row[key] = float(np.mean([e_t(r[kind, run, s], refs) for s in range(cfg.seeds)]))
        row["rmse"] = float(np.mean([np.mean([rmse(a, b) for a, b in zip(
            r[kind, "fixed", s], ref, strict=True)]) for s in range(cfg.seeds)]))
        rows.append(row)
    base = rows[0]["e_t"]
    for row in rows:
        for key in ("e_t", "e_t_per_frame_seed", "e_t_rigid"):
            row[f"{key}_vs_envmap"] = None if row[key] is None else row[key] / base
    return rows


def run_bounds(cfg: StrataStudyConfig = StrataStudyConfig(), out: str | Path | None = None,
               warp: str = "conditional", log: Callable[[str], None] = print) -> list[dict]:
    """What limits the flicker of ``strata`` mode on every combination of ``cfg`` (see the
    module documentation); with ``out``, also ``strata_bounds.json`` and ``.md`` there.

    Returns
    -------
    list of dict
        Per (sequence, scene, method): ``moved_share``, ``reference_floor``, ``e_t`` (fixed
        seed), ``e_t_per_frame_seed``, ``e_t_rigid`` (None but on :data:`TURNING`), ``rmse``,
        and each ``E(t)`` over ``envmap``'s fixed-seed one (``*_vs_envmap``).
    """
    import tempfile

    _warp(warp)
    rows: list[dict] = []
    with tempfile.TemporaryDirectory() as tmp:
        for sequence, scene in cfg.combos:
            rows += bounds_combo(sequence, scene, cfg, Path(tmp), warp, log)
    if out is not None:
        from ..fileio import atomic_write_bytes, write_json

        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        write_json(out / "strata_bounds.json", {"config": asdict(cfg), "rows": rows})
        atomic_write_bytes(out / "strata_bounds.md", bounds_markdown(rows, cfg).encode())
    return rows


def bounds_markdown(rows: Sequence[dict], cfg: StrataStudyConfig) -> str:
    """The rows of :func:`run_bounds` as Markdown."""

    def cell(row, key):
        v = row[key]
        return "" if v is None else f"{v:.5f} ({row[key + '_vs_envmap']:.2f})"

    head = (f"What limits the flicker of strata mode: `direct`, {cfg.spp} spp, means over "
            f"{cfg.seeds} seeds, {cfg.frames} frames of {cfg.n_frames}, film "
            f"{cfg.film[0]}x{cfg.film[1]}, environment {cfg.env_res[0]}x{cfg.env_res[1]}, "
            f"reference envmap {cfg.ref_spp} spp multijitter "
            "(`python -m mi_tspenv.studies.strata_study --bounds`).\n\n"
            "- moved: the mean total-variation distance between consecutive frames' normalised "
            "densities, the least share of the samples any warp must move elsewhere;\n"
            "- floor: E(t) of a second reference (another seed) against the reference;\n"
            "- E(t) with one fixed seed (the study's), with a new seed every frame (errors "
            "renewed each frame), and, on a sequence that turns rigidly, of frame 0 turned by "
            "`to_world` as the sequence turns (the samples turn exactly with the light: the "
            "ideal of a warp that follows it); in brackets, over envmap's fixed-seed E(t).\n\n"
            "| sequence | scene | moved | floor | method | E(t) fixed seed | E(t) seed per "
            "frame | E(t) turned frame 0 | RMSE |\n|---|---|---|---|---|---|---|---|---|\n")
    lines = [f"| {r['sequence']} | {r['scene']} | {r['moved_share']:.3f} | "
             f"{r['reference_floor']:.5f} | {r['method']} | {cell(r, 'e_t')} | "
             f"{cell(r, 'e_t_per_frame_seed')} | {cell(r, 'e_t_rigid')} | {r['rmse']:.5f} |"
             for r in rows]
    return head + "\n".join(lines) + "\n"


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
    [--warps A,B] [--no-timing | --timing-only | --bounds] [--out DIR]``."""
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
    ap.add_argument("--bounds", action="store_true",
                    help="what limits the flicker (strata_bounds.md/.json) instead of the study")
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
    if args.bounds:
        print(bounds_markdown(run_bounds(cfg, args.out), cfg))
        return 0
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
