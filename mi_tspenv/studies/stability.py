"""The stability study: where each method degrades on the stress sequences.

For every stress sequence (:mod:`mi_tspenv.generators.stress`) and every method, two levels of
checks:

Light sets (every frame, all methods but ``envmap``)
    ``crash`` (the exception, if any), ``nonfinite`` (NaN or infinite light data), the worst
    relative ``energy_err`` (lights' power against the frame's integral; ``hsw``: in luminance,
    its documented estimator), ``cap_ok`` (a run with ``n_lights=CAP`` never exceeds it),
    ``black_ok`` (a black frame has no light), ``bad_pixels_ok`` (the cleaned pixel count is
    reported), ``ids_kept`` (mean fraction of a frame's lights whose id the previous frame had)
    and, for ``tsp``, the frames where it re-seeded.

Renders (the small ``spheres.xml`` scene, in memory through
:func:`mi_tspenv.render.loop.render_frames`)
    ``rmse`` (mean over frames, against the reference) and ``E(t)`` (Eq. 9, mean over the frame
    pairs, :func:`mi_tspenv.metrics.temporal_inconsistency`), ``render_nonfinite`` and
    ``black_render_ok`` (a black frame renders all zero). Light sets are rendered by
    ``manylights`` with ``light_set_only`` (the light set alone, as in the study of
    ``results/``). The reference is the ``manylights`` render of one light per pixel of the
    (reduced-resolution) frame -- median cut with a budget equal to the pixel count, whose
    regions are then single pixels -- so it is exact for that frame; ``envmap`` (Mitsuba's own
    plugin, Monte Carlo) is rendered with ``direct`` at ``envmap_spp`` samples per pixel.

:func:`study` computes the rows, :func:`write` writes ``stability.csv`` and ``stability.md``.
"""

from __future__ import annotations

import csv
import io
import math
import string
import time
import traceback
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from ..methods import names
from ..resources import scenes_dir

#: The stress sequences, in table order.
SEQUENCES = ("sun", "switch", "pan_fast", "cut", "black", "constant", "broken", "tiny")
#: The methods, in table order.
METHODS = names()
#: The light cap of the ``cap_ok`` check.
CAP = 24
#: Tolerance of the energy check (relative).
ENERGY_TOL = 1e-6
#: Columns of ``stability.csv``.
COLUMNS = ("sequence", "method", "frames", "crash", "nonfinite", "energy_err", "cap_ok",
           "black_ok", "bad_pixels_ok", "ids_kept", "reseeds", "lights_mean", "rmse", "et",
           "render_nonfinite", "black_render_ok", "render_error", "seconds")
#: What the study found before it passed, and where it was fixed (kept in the report).
FOUND = (
    "tiny (8x4): every method crashed: OpenCV's DIS flow needs 8 rows (tsp, and the others "
    "through tsp's light count); tsp/flow.py now enlarges such frames for the flow.",
    "black, broken (an all-NaN frame): mediancut, sis, hsw and q2tree raised ValueError "
    "(budget 0 = tsp's count on a black frame); methods.py and cache.py give them 1.",
    "q2tree reused the ids of the frame before a black frame (found by the property tests); "
    "baselines/q2tree.py forgets its tree on a black frame.",
    "sts did not report bad_pixels; methods.py adds it for offline methods.",
    "tsp kept tracking across cuts and fast turns (ids carried to unrelated content); it now "
    "re-seeds when the flow explains less than 80 % of the sphere (reseed_threshold = 0.2).",
)
#: The project's scenes folder.
SCENES = scenes_dir()


def _lum(x: np.ndarray) -> np.ndarray:
    from ..sphere import LUMINANCE

    return np.asarray(x, dtype=np.float64) @ LUMINANCE


def light_checks(frames: list[np.ndarray], method: str) -> dict:
    """The light-set checks of one method on one sequence (see the module docstring).

    Parameters
    ----------
    frames
        The raw frames (uncleaned: NaN, infinite and negative pixels are the samplers' job).
    method
        A method with light sets.

    Returns
    -------
    dict
        ``crash``, ``nonfinite``, ``energy_err``, ``cap_ok``, ``black_ok``, ``bad_pixels_ok``,
        ``ids_kept``, ``reseeds`` (a space-separated list of frames, tsp only) and
        ``lights_mean``.
    """
    import mi_tspenv

    from ..sequence import clean_frame
    from ..sphere import frame_power

    row: dict = {"crash": "", "nonfinite": False, "energy_err": float("nan"), "cap_ok": True,
                 "black_ok": True, "bad_pixels_ok": True, "ids_kept": float("nan"),
                 "reseeds": "", "lights_mean": float("nan")}
    try:
        results = mi_tspenv.sample_sequence(frames, method)
        capped = mi_tspenv.sample_sequence(frames, method, n_lights=CAP)
    except Exception as e:  # noqa: BLE001 - a crash is a result of the study
        row["crash"] = f"{type(e).__name__}: {e}".splitlines()[0][:120]
        return row
    errs, kept = [], []
    prev = None
    for raw, res in zip(frames, results, strict=True):
        frame, n_bad = clean_frame(raw)
        ls = res.lights
        if not all(np.isfinite(a).all() for a in (ls.directions, ls.power, ls.solid_angle)):
            row["nonfinite"] = True
        total = frame_power(frame)
        if total.max() > 0:
            if method == "hsw":
                err = abs(_lum(ls.total_power()) - _lum(total)) / _lum(total)
            else:
                err = float(np.max(np.abs(ls.total_power() - total)) / total.max())
            errs.append(float(err))
        elif len(ls):
            row["black_ok"] = False
        if res.stats.get("bad_pixels") != n_bad:
            row["bad_pixels_ok"] = False
        if prev is not None and len(ls):
            kept.append(float(np.isin(ls.ids, prev).mean()))
        prev = ls.ids
    row["energy_err"] = max(errs) if errs else 0.0
    row["cap_ok"] = all(len(r.lights) <= CAP for r in capped)
    row["ids_kept"] = float(np.mean(kept)) if kept else float("nan")
    row["lights_mean"] = float(np.mean([len(r.lights) for r in results]))
    if method == "tsp":
        row["reseeds"] = " ".join(str(t) for t, r in enumerate(results)
                                  if r.stats.get("reseeded"))
    return row


def render_frames(sequence: str, method: str, n_frames: int, env_res: tuple[int, int],
                  film: tuple[int, int], spp: int, n_lights: int | None = None,
                  scene: Path | None = None) -> list[np.ndarray]:
    """Render every frame of a built-in sequence with one method, in memory
    (:func:`~mi_tspenv.render.loop.render_frames`).

    ``method="envmap"`` renders Mitsuba's own ``envmap`` with ``direct``; the others use
    ``manylights`` with ``light_set_only`` (every light, one shadow ray each, no BSDF sampling:
    the light set alone, as the study of ``results/`` compares them). Returns the linear
    images, frame by frame.
    """
    from ..render import loop

    envmap = method == "envmap"
    cfg = loop.RenderConfig(
        scene=str(scene or SCENES / "spheres.xml"), out=None, sequence=sequence,
        method=method, mode="lights", integrator="direct" if envmap else "manylights",
        integrator_props={} if envmap else {"light_set_only": True},
        frames=(0, n_frames), resolution=film, spp=spp, env_resolution=env_res, seed=0,
        n_lights=n_lights, n_frames=n_frames, cache_dir="none")
    return [image for _, image, _ in loop.render_frames(cfg)]


def render_checks(images: list[np.ndarray], reference: list[np.ndarray],
                  black: list[bool]) -> dict:
    """RMSE and E(t) against the reference, and the render sanity checks."""
    from ..metrics import rmse, temporal_inconsistency

    finite = all(np.isfinite(im).all() for im in images)
    row = {"render_nonfinite": not finite,
           "black_render_ok": all(float(np.abs(im).max()) == 0.0
                                  for im, b in zip(images, black, strict=True) if b)}
    if finite:
        row["rmse"] = float(np.mean([rmse(a, b) for a, b in zip(images, reference,
                                                                  strict=True)]))
        row["et"] = float(np.mean(temporal_inconsistency(images, reference)))
    else:
        row["rmse"] = row["et"] = float("nan")
    return row


def study(n_frames: int = 8, env_res: tuple[int, int] = (64, 32),
          film: tuple[int, int] = (48, 48), spp: int = 1, envmap_spp: int = 16,
          sequences: Sequence[str] = SEQUENCES, methods: Sequence[str] = METHODS,
          render: bool = True,
          progress: Callable[[str], None] | None = None) -> list[dict]:
    """Run the study; one row (a dict with :data:`COLUMNS`) per sequence and method.

    Parameters
    ----------
    n_frames
        Frames per stress sequence (at least 2, for E(t)).
    env_res
        ``(W, H)`` the stress frames are generated at (``tiny`` is always 8 x 4).
    film
        Render size ``(width, height)``.
    spp
        Samples per pixel of the light-set renders (``manylights`` is deterministic per
        sample: the same camera samples for every method and the reference).
    envmap_spp
        Samples per pixel of the ``envmap`` (Monte Carlo) renders.
    sequences, methods
        What to run.
    render
        False: light-set checks only.
    progress
        Called with a line of text after each row.
    """
    import mi_tspenv


    if n_frames < 2:
        raise ValueError(f"n_frames: the study needs at least 2 frames, got {n_frames}")
    for name in sequences:
        if name not in SEQUENCES:
            raise ValueError(f"sequences: unknown {name!r} (choose from {', '.join(SEQUENCES)})")
    for m in methods:
        if m not in METHODS:
            raise ValueError(f"methods: unknown {m!r} (choose from {', '.join(METHODS)})")
    rows = []
    for name in sequences:
        seq = mi_tspenv.load_sequence(name, resolution=env_res, n_frames=n_frames)
        frames = [np.array(seq.raw(t)) for t in range(n_frames)]  # the samplers clean them
        black = [not float(seq[t].max()) > 0 for t in range(n_frames)]
        reference = None
        ref_error = ""
        if render:
            h, w = frames[0].shape[:2]
            try:
                reference = render_frames(name, "mediancut", n_frames, env_res, film, spp,
                                          n_lights=h * w)
            except Exception as e:  # noqa: BLE001
                ref_error = f"reference: {type(e).__name__}: {e}".splitlines()[0][:120]
        for method in methods:
            t0 = time.perf_counter()
            row = {k: "" for k in COLUMNS}
            row.update(sequence=name, method=method, frames=n_frames)
            if method != "envmap":
                row.update(light_checks(frames, method))
            if render and reference is not None and not row["crash"]:
                try:
                    images = render_frames(name, method, n_frames, env_res, film,
                                           envmap_spp if method == "envmap" else spp)
                    row.update(render_checks(images, reference, black))
                except Exception as e:  # noqa: BLE001 - a crash is a result of the study
                    row["render_error"] = f"{type(e).__name__}: {e}".splitlines()[0][:120]
                    if progress is not None:
                        progress(traceback.format_exc(limit=2))
            elif render and ref_error:
                row["render_error"] = ref_error
            row["seconds"] = round(time.perf_counter() - t0, 2)
            rows.append(row)
            if progress is not None:
                progress(f"{name:9s} {method:9s} {failures(row) or 'ok'} "
                         f"rmse={_fmt(row.get('rmse'))} E(t)={_fmt(row.get('et'))} "
                         f"({row['seconds']} s)")
    return rows


def failures(row: dict) -> str:
    """The failed checks of a row, as short words ('' when none failed)."""
    out = []
    if row.get("crash"):
        out.append("crash")
    if row.get("nonfinite") is True:
        out.append("NaN")
    err = row.get("energy_err")
    if isinstance(err, float) and not math.isnan(err) and err > ENERGY_TOL:
        out.append(f"energy {err:.1e}")
    if row.get("cap_ok") is False:
        out.append("cap")
    if row.get("black_ok") is False:
        out.append("black-lit")
    if row.get("bad_pixels_ok") is False:
        out.append("bad-pixels")
    if row.get("render_nonfinite") is True:
        out.append("render-NaN")
    if row.get("black_render_ok") is False:
        out.append("black-render")
    if row.get("render_error"):
        out.append("render-crash")
    return ", ".join(out)


def _fmt(x, digits: int = 3) -> str:
    if x is None or x == "" or (isinstance(x, float) and math.isnan(x)):
        return "-"
    return f"{x:.{digits}g}"


#: The prose of ``stability.md``; :func:`write` fills in the tables and lists.
REPORT = string.Template("""\
# Stability study: the stress sequences

Generated by `$command` ($n_frames frames a sequence); see `mi_tspenv/studies/stability.py` \
for what each check means. Do not edit: rerun the script.

## E(t) / RMSE against the reference (mean over frames)

Each cell: temporal inconsistency E(t) (Eq. 9) / RMSE of the spheres render against the \
one-light-per-pixel reference; lower is better. A failed check is named in brackets.

$render_table

## Light-set checks

ids kept: mean fraction of a frame's lights that keep an id of the previous frame (coherence \
of the light set; 1 for a static set). Energy: worst relative error of the lights' total \
power (hsw: luminance). Cap: never more than $cap lights when capped.

$light_table

## Failures

$failures

## Found by this study and fixed

$found
""")
#: The failures section when nothing failed.
NO_FAILURE = ("None: no crash, no NaN or infinite value, energy conserved, caps held, black "
              "frames unlit and rendered black, bad pixels counted, everywhere.")


def write(rows: list[dict], out: Path, command: str = "") -> tuple[Path, Path]:
    """Write ``out/stability.csv`` (every column) and ``out/stability.md`` (:data:`REPORT`
    with the tables), each atomically."""
    from ..fileio import atomic_write_bytes

    out.mkdir(parents=True, exist_ok=True)
    csv_path, md_path = out / "stability.csv", out / "stability.md"
    buf = io.StringIO(newline="")
    wr = csv.DictWriter(buf, fieldnames=list(COLUMNS))
    wr.writeheader()
    for r in rows:
        wr.writerow({k: r.get(k, "") for k in COLUMNS})
    atomic_write_bytes(csv_path, buf.getvalue().encode())
    seqs = list(dict.fromkeys(r["sequence"] for r in rows))
    meths = list(dict.fromkeys(r["method"] for r in rows))
    cell = {(r["sequence"], r["method"]): r for r in rows}
    lines = ["| method | " + " | ".join(seqs) + " |", "|---" * (len(seqs) + 1) + "|"]
    for m in meths:
        cells = []
        for s in seqs:
            r = cell.get((s, m))
            if r is None:
                cells.append("")
                continue
            fail = failures(r)
            txt = f"{_fmt(r.get('et'))} / {_fmt(r.get('rmse'))}"
            cells.append(txt + (f" **[{fail}]**" if fail else ""))
        lines.append(f"| {m} | " + " | ".join(cells) + " |")
    render_table = "\n".join(lines)
    lines = ["| sequence | method | lights | ids kept | energy err | cap | black: no light | "
             "bad pixels counted | tsp re-seeds at | failures |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        if r["method"] == "envmap":
            continue
        lines.append(
            f"| {r['sequence']} | {r['method']} | {_fmt(r.get('lights_mean'))} | "
            f"{_fmt(r.get('ids_kept'), 2)} | {_fmt(r.get('energy_err'), 2)} | "
            f"{'ok' if r.get('cap_ok') is True else 'FAIL'} | "
            f"{'ok' if r.get('black_ok') is True else 'FAIL'} | "
            f"{'ok' if r.get('bad_pixels_ok') is True else 'FAIL'} | "
            f"{r.get('reseeds') or ('-' if r['method'] != 'tsp' else 'none')} | "
            f"{failures(r) or 'none'} |")
    fails = [(r["sequence"], r["method"], failures(r), r.get("crash") or r.get("render_error"))
             for r in rows if failures(r)]
    text = REPORT.substitute(
        command=command or "python scripts/stability.py",
        n_frames=rows[0]["frames"] if rows else 0, cap=CAP, render_table=render_table,
        light_table="\n".join(lines),
        failures="\n".join(f"- {s} / {m}: {f}" + (f" ({why})" if why else "")
                           for s, m, f, why in fails) or NO_FAILURE,
        found="\n".join(f"- {x}" for x in FOUND))
    atomic_write_bytes(md_path, text.encode())
    return csv_path, md_path
