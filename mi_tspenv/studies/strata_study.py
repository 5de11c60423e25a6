"""Flicker and error of ``tspenvmap`` in ``strata`` mode against Mitsuba's ``envmap`` (issue 11).

Issue 11's target, at equal samples per pixel with ``direct`` on every scene of the study: the
temporal inconsistency ``E(t)`` of ``strata`` mode at most half that of ``envmap`` with a fixed
seed, and its RMSE at most ``envmap``'s. For each (sequence, scene) of
:data:`~mi_tspenv.studies.experiment.FULL` this renders the first frames with

- ``envmap`` and ``tspenvmap`` (``strata`` mode, each warp of
  :data:`~mi_tspenv.render.emitter.WARPS`), ``direct``, ``spp`` samples per pixel, one seed for
  every frame, with each sampler of the configuration;
- the reference: ``envmap``, ``direct``, ``ref_spp`` samples per pixel of a ``multijitter``
  sampler, another seed;

every camera ray through a pixel centre (:func:`~mi_tspenv.report.pixelcentres.render_centres`,
as the study does), and reports the mean ``E(t)`` and RMSE of each against the reference and
their ratios to ``envmap`` with the same sampler and with ``independent`` (the study's).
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
        ``tspenvmap`` settings compared, as ``warp[:order[:hold]]``.
    seeds
        Seeds ``0 .. seeds - 1``, each the one seed of every frame of a run; E(t) and RMSE
        are their means (a fixed seed's luck persists over the frames, so one is not enough).
    """

    combos: tuple[tuple[str, str], ...] = FULL.combos
    n_frames: int = FULL.n_frames
    frames: int = 12
    film: tuple[int, int] = (48, 48)
    env_res: tuple[int, int] = FULL.env_res
    spp: int = 16
    ref_spp: int = 1024
    samplers: tuple[str, ...] = ("independent", "multijitter")
    warps: tuple[str, ...] = ("nested:rows", "patches:id", "nested:id", "patches:morton",
                              "nested:rows:0.1")
    seeds: int = 3


#: A small configuration for a check (about a minute).
QUICK = StrataStudyConfig(combos=(("flame", "spheres.xml"),), frames=4, film=(24, 24),
                          env_res=(64, 32), ref_spp=256, seeds=2)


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
    if kind == "envmap":
        return {}
    warp, order, hold = ([*kind.split(":"), "", ""])[:3]
    return {"warp": warp, "order": order or "id", "hold": float(hold or 0.0)}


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
                     log: Callable[[str], None] = print) -> list[dict]:
    """Every combination of ``cfg``; with ``out``, also ``strata_study.json`` and ``.md`` there.

    Returns
    -------
    list of dict
        One row per (sequence, scene, method, sampler): ``e_t``, ``rmse``, their ratios to
        ``envmap`` (same sampler; ``independent``) and ``target_met``.
    """
    import tempfile

    rows: list[dict] = []
    with tempfile.TemporaryDirectory() as tmp:
        for sequence, scene in cfg.combos:
            rows += study_combo(sequence, scene, cfg, Path(tmp), log)
    if out is not None:
        from ..fileio import atomic_write_bytes, write_json

        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        write_json(out / "strata_study.json", {"config": asdict(cfg), "rows": rows})
        atomic_write_bytes(out / "strata_study.md", markdown(rows, cfg).encode())
    return rows


def markdown(rows: Sequence[dict], cfg: StrataStudyConfig) -> str:
    """The rows as a Markdown table."""
    head = (f"Strata mode against envmap: `direct`, {cfg.spp} spp, means over {cfg.seeds} "
            f"seeds (one per run), {cfg.frames} frames of "
            f"{cfg.n_frames}, film {cfg.film[0]}x{cfg.film[1]}, environment "
            f"{cfg.env_res[0]}x{cfg.env_res[1]}, reference envmap {cfg.ref_spp} spp "
            "multijitter. Ratios to envmap with the same sampler / with `independent`; target "
            "E(t) ratio <= 0.5 and RMSE ratio <= 1 against envmap `independent`.\n\n"
            "| sequence | scene | method | sampler | E(t) | RMSE | E(t)/envmap | RMSE/envmap "
            "| target |\n|---|---|---|---|---|---|---|---|---|\n")
    lines = [f"| {r['sequence']} | {r['scene']} | {r['method']} | {r['sampler']} | "
             f"{r['e_t']:.5f} | {r['rmse']:.5f} | {r['e_t_vs_envmap_same_sampler']:.2f} / "
             f"{r['e_t_vs_envmap_independent']:.2f} | {r['rmse_vs_envmap_same_sampler']:.2f} / "
             f"{r['rmse_vs_envmap_independent']:.2f} | {'met' if r['target_met'] else 'missed'} |"
             for r in rows]
    return head + "\n".join(lines) + "\n"


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m mi_tspenv.studies.strata_study [--quick] [--frames N] [--out DIR]``."""
    import argparse
    from dataclasses import replace

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="one small combination")
    ap.add_argument("--frames", type=int, help="frames rendered per combination")
    ap.add_argument("--spp", type=int, help="samples per pixel under test")
    ap.add_argument("--out", default="out/strata_study", help="folder for the json and md")
    args = ap.parse_args(argv)
    cfg = QUICK if args.quick else StrataStudyConfig()
    if args.frames is not None:
        cfg = replace(cfg, frames=args.frames)
    if args.spp is not None:
        cfg = replace(cfg, spp=args.spp)
    rows = run_strata_study(cfg, args.out)
    print(markdown(rows, cfg))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
