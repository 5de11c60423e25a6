"""Where a light set's flicker comes from: a render-free E(t) and its per-source decomposition.

The probe
    A small diffuse scene evaluated in closed form (:class:`Probe`): points on a ground plane
    shadowed by three spheres (the layout of ``scenes/spheres.xml``) and points on the spheres
    themselves. A point ``x`` with normal ``n`` lit by a light of direction ``d`` and luminous
    power ``p`` receives ``p max(0, n . d) V(x, d) / pi`` (``V``: 1 unless a sphere blocks the
    ray), so a light set "renders" as ``X = T(d) p`` -- the ``manylights`` integrator on a
    diffuse scene, without Mitsuba. The reference ``X^`` is one light per environment pixel, as
    in :mod:`~mi_tspenv.studies.stability`. ``E(t)`` is Eq. 9 on these values
    (:func:`mi_tspenv.metrics.temporal_inconsistency`'s formula), the RMSE the usual one.
    :func:`validate` compares it with the rendered E(t) of the stability study's scene.

Light models
    ``point`` (default): a light shades the probe from its one direction, as ``manylights``
    renders a light set. ``bilinear`` (:func:`bilinear_transport`, a diagnostic): a light of
    direction ``d`` shades it as the bilinear blend of the four pixel-centre directions of the
    map around ``d`` (a light with the one-pixel extent of an interpolated texel), so a light
    moving by a fraction of a pixel cross-fades between pixel-centre shadows, as the
    one-light-per-pixel reference does when the content under it moves, instead of sweeping
    one hard shadow. A light at a pixel centre (every baseline's but ``hsw``'s, ``tsp`` with
    ``subpixel_directions=False``) shades exactly as the point light, so the model changes
    only the lights placed between pixel centres. The renderer's light of this model is
    ``manylights``' ``light_extent="texel"`` (one of the four taps drawn per sample with these
    weights, :func:`~mi_tspenv.sphere.texel_taps`), which converges to it over a pixel's
    samples.

The decomposition
    Rendering is linear in the lights. Between frames ``t-1`` and ``t``, with ``K`` the lights
    whose id is on both frames, ``S_i`` a light's stratum and ``p'_i`` the power of this frame's
    stratum ``S_i^t`` measured on the previous frame's map,

    ``dX = churn + direction + boundary + map``, exactly, where

    - ``churn = T(d_b) p_b - T(d_r) p_r``: lights born (new at ``t``) and retired (of ``t-1``,
      gone at ``t``; a re-seed retires all of them), changes of the light count included;
    - ``direction = sum_K p_i^{t-1} (T(d_i^t) - T(d_i^{t-1}))``: kept lights moving;
    - ``boundary = sum_K (p'_i - p_i^{t-1}) T(d_i^t)``: power a kept light gained or lost because
      its stratum's pixels changed (on a fixed map), not because the map changed;
    - ``map = sum_K (p_i^t - p'_i) T(d_i^t)``: what the map itself changed over the strata.

    The residual of Eq. 9 is ``R = dX - dX^``; its sources are the first three terms and
    ``representation = map - dX^`` (how well fixed strata with point lights follow the map's
    own change: what a light set that never changed its strata would still get). Since
    ``E = mean(w |R|) = sum_s mean(w sign(R) R_s)``, each source's **share** of ``E(t)`` is
    ``mean(w sign(R) R_s)``: the shares add up to ``E(t)`` exactly (a negative share cancels
    another source). ``alone`` is ``mean(w |R_s|)``, what the source would cause by itself.
    For a method without strata labels the ``boundary`` term is 0 and ``map`` holds it.

:func:`decompose` gives the per-frame rows, :func:`run_case` samples and decomposes a
sequence with several methods, :func:`write` writes ``flicker.csv`` and ``FLICKER.md``.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from ..lights import FrameLights
from ..sphere import LUMINANCE, flat_solid_angles, pixel_directions
from ..tsp.sampler import PRESETS

#: Sources of the decomposition, in table order.
SOURCES = ("churn", "direction", "boundary", "representation")
#: Sphere occluders of the probe: (centre, radius), the spheres of ``scenes/spheres.xml``.
SPHERES = (((-1.7, 0.7, 0.3), 0.7), ((0.0, 0.7, 0.0), 0.7), ((1.7, 0.7, -0.3), 0.7))


@dataclass(frozen=True)
class Probe:
    """Shading points of the render-free scene.

    Attributes
    ----------
    points, normals
        ``(N, 3)`` positions and unit normals (``+y`` up, as the environment's directions).
    spheres
        Occluders ``((centre, radius), ...)``.
    """

    points: np.ndarray
    normals: np.ndarray
    spheres: tuple = SPHERES

    def transport(self, dirs: np.ndarray, chunk: int = 2048) -> np.ndarray:
        """``(N, L)`` float64 ``max(0, n . d) V(x, d) / pi`` for unit directions ``(L, 3)``."""
        dirs = np.asarray(dirs, dtype=np.float64).reshape(-1, 3)
        out = np.empty((self.points.shape[0], dirs.shape[0]))
        for s in range(0, dirs.shape[0], chunk):
            d = dirs[s : s + chunk]
            t = np.maximum(self.normals @ d.T, 0.0) / np.pi
            for c, r in self.spheres:
                oc = self.points - np.asarray(c)  # ray x + s d against |y - c| = r
                b = oc @ d.T
                cc = (oc * oc).sum(axis=1)[:, None] - r * r
                disc = b * b - cc
                hit = (disc > 0) & (-b - np.sqrt(np.maximum(disc, 0.0)) > 1e-6)
                hit |= (disc > 0) & (cc < 0)  # a point inside a sphere is shadowed
                t[hit] = 0.0
            out[:, s : s + chunk] = t
        return out


def default_probe(n_plane: int = 40, n_sphere: int = 12) -> Probe:
    """The probe: an ``n_plane`` squared grid on the plane ``y = 0`` over ``[-3, 3]^2`` and a
    ``n_sphere x 2 n_sphere`` grid on each sphere (points lifted off the surfaces by 1e-4)."""
    g = (np.arange(n_plane) + 0.5) / n_plane * 6.0 - 3.0
    px, pz = np.meshgrid(g, g)
    pts = [np.stack([px.ravel(), np.full(px.size, 1e-4), pz.ravel()], axis=1)]
    nrm = [np.tile([0.0, 1.0, 0.0], (px.size, 1))]
    th = (np.arange(n_sphere) + 0.5) / n_sphere * np.pi
    ph = (np.arange(2 * n_sphere) + 0.5) / (2 * n_sphere) * 2 * np.pi
    tt, pp = np.meshgrid(th, ph, indexing="ij")
    n = np.stack([np.sin(tt) * np.cos(pp), np.cos(tt), np.sin(tt) * np.sin(pp)], -1).reshape(-1, 3)
    for c, r in SPHERES:
        pts.append(np.asarray(c) + n * (r + 1e-4))
        nrm.append(n)
    return Probe(np.concatenate(pts), np.concatenate(nrm))


@lru_cache(maxsize=4)
def _pixel_transport(height: int) -> np.ndarray:
    t = default_probe().transport(pixel_directions(height).reshape(-1, 3))
    t.setflags(write=False)
    return t


#: Light models of the probe (see the module docstring).
LIGHT_MODELS = ("point", "bilinear")


def bilinear_transport(dirs: np.ndarray, height: int) -> np.ndarray:
    """``(N, L)`` the probe's transport of lights under the ``bilinear`` light model.

    Each direction's column is the bilinear blend (in the map's ``u, v``) of the transports of
    the four pixel centres of an ``height x 2 height`` map around it (columns wrap at the
    seam, rows are clamped at the poles), so a direction at a pixel centre gets that pixel's
    transport and one between centres a blend whose weights change linearly with it.

    Parameters
    ----------
    dirs
        ``(L, 3)`` unit directions.
    height
        Rows of the map whose pixel centres the lights blend between.
    """
    from ..sphere import texel_taps

    index, weight = texel_taps(dirs, height)
    table = _pixel_transport(int(height))
    out = np.zeros((table.shape[0], index.shape[0]))
    for k in range(4):
        out += table[:, index[:, k]] * weight[:, k]
    return out


def _transport(probe: Probe, dirs: np.ndarray, light_model: str, height: int) -> np.ndarray:
    """The probe's ``(N, L)`` transport of lights of directions ``dirs`` under a light model."""
    if light_model == "point":
        return probe.transport(dirs)
    if light_model == "bilinear":
        return bilinear_transport(dirs, height)
    raise ValueError(f"light_model: unknown {light_model!r} (choose from "
                     f"{', '.join(LIGHT_MODELS)})")


def pixel_power(frame: np.ndarray) -> np.ndarray:
    """``(P,)`` luminance times solid angle of every pixel of a frame."""
    h = frame.shape[0]
    return (frame.reshape(-1, 3).astype(np.float64) @ LUMINANCE) * flat_solid_angles(h)


def reference_values(frames: Sequence[np.ndarray]) -> list[np.ndarray]:
    """The probe's values lit by one light per pixel of each frame (the reference)."""
    t = _pixel_transport(frames[0].shape[0])
    return [t @ pixel_power(f) for f in frames]


def light_values(res: FrameLights, probe: Probe | None = None, light_model: str = "point",
                 height: int | None = None) -> np.ndarray:
    """The probe's values lit by a light set (``height``: the map's rows, needed by the
    ``bilinear`` light model)."""
    probe = probe or default_probe()
    ls = res.lights
    if not len(ls):
        return np.zeros(probe.points.shape[0])
    if light_model == "bilinear" and height is None:
        raise ValueError("light_values: the bilinear light model needs the map's height")
    return _transport(probe, ls.directions, light_model, height or 0) @ (ls.power @ LUMINANCE)


def inconsistency(x: Sequence[np.ndarray], xr: Sequence[np.ndarray]) -> np.ndarray:
    """Eq. 9 on probe values: ``(T-1,)``."""
    x, xr = np.asarray(x), np.asarray(xr)
    w = np.abs(x[1:] - xr[1:]) + 1.0
    return np.mean(w * np.abs((x[1:] - x[:-1]) - (xr[1:] - xr[:-1])), axis=1)


def decompose(frames: Sequence[np.ndarray], results: Sequence[FrameLights],
              reference: Sequence[np.ndarray] | None = None,
              light_model: str = "point") -> list[dict]:
    """Per-frame E(t) of a light-set sequence on the probe, and its sources.

    Parameters
    ----------
    frames
        The (cleaned) frames the light sets were made from.
    results
        One :class:`~mi_tspenv.lights.FrameLights` per frame.
    reference
        :func:`reference_values` of the frames, when already computed.
    light_model
        How a light shades the probe: ``"point"`` or ``"bilinear"`` (:data:`LIGHT_MODELS`).

    Returns
    -------
    list of dict
        One per frame ``t >= 1``: ``t``, ``E``, ``rmse`` (of frame ``t`` against the reference),
        ``share_<source>`` and ``alone_<source>`` for every source of :data:`SOURCES` (see the
        module docstring; the shares add up to ``E``), ``n`` (lights), ``born``, ``retired``,
        ``kept`` (fraction of this frame's lights kept) and ``dn`` (change of the count).
    """
    if light_model not in LIGHT_MODELS:
        raise ValueError(f"light_model: unknown {light_model!r} (choose from "
                         f"{', '.join(LIGHT_MODELS)})")
    probe = default_probe()
    ref = list(reference) if reference is not None else reference_values(frames)
    rows = []
    prev = None
    for t, (frame, res) in enumerate(zip(frames, results, strict=True)):
        ls = res.lights
        tr = (_transport(probe, ls.directions, light_model, frame.shape[0]) if len(ls)
              else np.zeros((probe.points.shape[0], 0)))
        p = ls.power @ LUMINANCE
        x = tr @ p
        cur = {"ids": ls.ids, "tr": tr, "p": p, "x": x, "labels": res.labels,
               "pix": pixel_power(frame)}
        if prev is not None:
            rows.append(_frame_terms(t, prev, cur, ref[t - 1], ref[t]))
        prev = cur
    return rows


def _frame_terms(t: int, prev: dict, cur: dict, xr0: np.ndarray, xr1: np.ndarray) -> dict:
    ids0, ids1 = prev["ids"], cur["ids"]
    common, i0, i1 = np.intersect1d(ids0, ids1, return_indices=True)
    born = np.setdiff1d(np.arange(ids1.size), i1)
    gone = np.setdiff1d(np.arange(ids0.size), i0)
    tr0, tr1, p0, p1 = prev["tr"], cur["tr"], prev["p"], cur["p"]
    p_prev_map = p1[i1].copy()
    if cur["labels"] is not None and i1.size:
        # this frame's strata measured on the previous frame's map
        lab = cur["labels"].ravel()
        on_prev = np.bincount(lab[lab >= 0], prev["pix"][lab >= 0], minlength=ids1.size)
        p_prev_map = on_prev[i1]
    terms = {
        "churn": tr1[:, born] @ p1[born] - tr0[:, gone] @ p0[gone],
        "direction": (tr1[:, i1] - tr0[:, i0]) @ p0[i0],
        "boundary": tr1[:, i1] @ (p_prev_map - p0[i0]),
    }
    dxr = xr1 - xr0
    terms["representation"] = tr1[:, i1] @ (p1[i1] - p_prev_map) - dxr
    resid = (cur["x"] - prev["x"]) - dxr
    w = np.abs(cur["x"] - xr1) + 1.0
    sign = np.sign(resid)
    row = {"t": t, "E": float(np.mean(w * np.abs(resid))),
           "rmse": float(np.sqrt(np.mean((cur["x"] - xr1) ** 2)))}
    for s in SOURCES:
        row[f"share_{s}"] = float(np.mean(w * sign * terms[s]))
        row[f"alone_{s}"] = float(np.mean(w * np.abs(terms[s])))
    row.update(n=int(ids1.size), born=int(born.size), retired=int(gone.size),
               kept=float(common.size / ids1.size) if ids1.size else 1.0,
               dn=int(ids1.size) - int(ids0.size))
    return row


def summarise(rows: Sequence[dict]) -> dict:
    """Means over the frames of :func:`decompose`'s rows (``kept``: mean fraction)."""
    keys = ["E", "rmse"] + [f"share_{s}" for s in SOURCES] + [f"alone_{s}" for s in SOURCES]
    out = {k: float(np.mean([r[k] for r in rows])) for k in keys}
    out.update(n=float(np.mean([r["n"] for r in rows])),
               kept=float(np.mean([r["kept"] for r in rows])),
               abs_dn=float(np.mean([abs(r["dn"]) for r in rows])))
    return out


# --------------------------------------------------------------------------------------------
# Cases: a sequence sampled by several methods, decomposed
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Case:
    """One sequence of the flicker study.

    ``spec`` is a built-in name (``turntable`` with ``source``/``degrees`` set), ``res`` the
    environment ``(W, H)``, ``frames`` the frame count."""

    name: str
    spec: str
    res: tuple[int, int] = (128, 64)
    frames: int = 30
    source: str | None = None
    degrees: float = 0.5

    def load(self) -> list[np.ndarray]:
        """The cleaned frames."""
        import mi_tspenv

        kw = {"n_frames": self.frames}
        if self.source is not None:
            kw.update(source=self.source, degrees_per_frame=self.degrees)
        seq = mi_tspenv.load_sequence(self.spec, resolution=self.res, **kw)
        return [np.asarray(seq[t], dtype=np.float32) for t in range(len(seq))]


#: Built-in cases (the real maps are added by :func:`default_cases` when present).
BUILTIN_CASES = (Case("flame", "flame"), Case("room", "room"), Case("sunsky", "sunsky"),
                 Case("sun", "sun", frames=16), Case("switch", "switch", frames=16))
#: Run name -> (method, parameters, budget mode): what :func:`run_case` compares. Budget
#: ``own``: the method's own count (tsp); ``tsp``: tsp's per-frame count; ``mean``: its mean.
#: ``preset="paper"``'s settings that read the paper literally rather than turn a flicker
#: remedy off (``tsp-before`` keeps them at the default): ``flow_still`` saves time, a flow
#: on every frame is the paper's reading.
PAPER_READING = ("track_splits", "steady_split", "weighted_split", "eq8_whole_set",
                 "flow_still")
#: ``tsp-before``: the default ``tsp`` with every flicker remedy off (all that
#: ``preset="paper"`` sets but :data:`PAPER_READING`).
RUNS: dict[str, tuple[str, dict, str]] = {
    "tsp": ("tsp", {}, "own"),
    "tsp-before": ("tsp", {k: v for k, v in PRESETS["paper"].items()
                           if k not in PAPER_READING}, "own"),
    "tsp-paper": ("tsp", {"preset": "paper"}, "own"),
    "q2tree": ("q2tree", {}, "tsp"),
    "q2tree-const": ("q2tree", {}, "mean"),
    "sts": ("sts", {}, "tsp"),
    "sts-const": ("sts", {}, "mean"),
}


def default_cases(data: Path | None = None) -> list[Case]:
    """:data:`BUILTIN_CASES` plus ``museum.exr`` and ``hall.hdr`` turning 0.5 and 2 degrees a
    frame, when found in ``data`` (default ``../shared/data`` next to the checkout)."""
    data = data or Path(__file__).resolve().parents[3] / "shared" / "data"
    cases = list(BUILTIN_CASES)
    for f in ("museum.exr", "hall.hdr"):
        if (data / f).is_file():
            for deg in (0.5, 2.0):
                cases.append(Case(f"{f.split('.')[0]}-{deg:g}deg", "turntable",
                                  source=str(data / f), degrees=deg))
    return cases


def run_case(case: Case, runs: dict[str, tuple[str, dict, str]] | None = None,
             progress: Callable[[str], None] | None = None,
             light_models: Sequence[str] = ("point",),
             tsp_params: dict | None = None) -> dict[str, list[dict]]:
    """Sample one case with every run and decompose it: run name -> per-frame rows (each row
    also holds ``ms``, the run's mean sampling time per frame).

    Every run is decomposed under each of ``light_models`` (:data:`LIGHT_MODELS`): the
    ``point`` rows under the run's name, the others as ``<run>@<model>`` (the same light
    sets, shaded otherwise). ``tsp_params`` are added to the ``tsp`` run's parameters, and
    so set the light counts the baselines get (budgets ``tsp`` and ``mean``)."""
    import mi_tspenv

    for m in light_models:
        if m not in LIGHT_MODELS:
            raise ValueError(f"light_models: unknown {m!r} (choose from "
                             f"{', '.join(LIGHT_MODELS)})")
    runs = dict(runs or RUNS)
    tsp_params = dict(tsp_params or {})
    if "tsp" in runs:
        method, params, budget = runs["tsp"]
        runs["tsp"] = (method, {**params, **tsp_params}, budget)
    frames = case.load()
    ref = reference_values(frames)
    counts = None
    out = {}
    for name, (method, params, budget) in runs.items():
        n_lights = None
        if budget != "own":
            if counts is None:
                counts = [max(1, len(r.lights))
                          for r in mi_tspenv.sample_sequence(frames, "tsp", **tsp_params)]
            n_lights = counts if budget == "tsp" else [max(1, round(np.mean(counts)))] * len(counts)
        t0 = time.perf_counter()
        results = mi_tspenv.sample_sequence(frames, method, n_lights=n_lights, **params)
        ms = (time.perf_counter() - t0) * 1e3 / len(frames)
        if counts is None and method == "tsp" and n_lights is None and params == tsp_params:
            counts = [max(1, len(r.lights)) for r in results]  # the baselines' budgets
        for model in light_models:
            key = name if model == "point" else f"{name}@{model}"
            rows = decompose(frames, results, ref, model)
            for r in rows:
                r["ms"] = ms
            out[key] = rows
            if progress is not None:
                s = summarise(rows)
                progress(f"{case.name:14s} {key:14s} E={s['E']:.4g} rmse={s['rmse']:.4g} "
                         f"n={s['n']:.0f} kept={s['kept']:.3f} ({ms:.1f} ms/frame)")
    return out


# --------------------------------------------------------------------------------------------
# Validation against rendered E(t), and the report
# --------------------------------------------------------------------------------------------


def validate(sequences: Sequence[str] = ("room", "flame"),
             method_names: Sequence[str] | None = None, n_frames: int = 10,
             env_res: tuple[int, int] = (64, 32), film: tuple[int, int] = (48, 48)) -> dict:
    """Probe E(t) against the rendered E(t) of the stability study's ``spheres`` scene.

    Renders each sequence with each method (default: every light-set method) and with the
    one-light-per-pixel reference (:func:`mi_tspenv.studies.stability.render_frames`),
    computes E(t) per frame both ways and returns ``{"pearson": r over all (sequence, method,
    frame) triples, "rows": [(sequence, method, t, probe, rendered), ...]}``.
    """
    import mi_tspenv

    from .. import methods
    from ..metrics import temporal_inconsistency
    from .stability import render_frames

    names = method_names or methods.names(methods.LIGHTSET_KINDS)
    rows = []
    for sequence in sequences:
        seq = mi_tspenv.load_sequence(sequence, resolution=env_res, n_frames=n_frames)
        frames = [np.asarray(seq[t], dtype=np.float32) for t in range(n_frames)]
        h, w = frames[0].shape[:2]
        ref_img = render_frames(sequence, "mediancut", n_frames, env_res, film, 1,
                                n_lights=h * w)
        ref = reference_values(frames)
        for m in names:
            images = render_frames(sequence, m, n_frames, env_res, film, 1)
            e_render = temporal_inconsistency(images, ref_img)
            e_probe = [r["E"] for r in decompose(frames, mi_tspenv.sample_sequence(frames, m),
                                                 ref)]
            rows += [(sequence, m, t + 1, float(a), float(b))
                     for t, (a, b) in enumerate(zip(e_probe, e_render, strict=True))]
    a = np.array([r[3] for r in rows])
    b = np.array([r[4] for r in rows])
    return {"pearson": float(np.corrcoef(a, b)[0, 1]), "rows": rows}


#: Columns of ``flicker.csv``.
COLUMNS = ("case", "run", "t", "E", "rmse", *(f"share_{s}" for s in SOURCES),
           *(f"alone_{s}" for s in SOURCES), "n", "born", "retired", "kept", "dn", "ms")


def write(results: dict[str, dict[str, list[dict]]], out: Path, command: str = "",
          validation: dict | None = None, env_res: tuple[int, int] = (128, 64),
          tsp_params: dict | None = None) -> tuple[Path, Path]:
    """Write ``out/flicker.csv`` (every frame) and ``out/FLICKER.md`` (the tables).

    ``results``: case name -> :func:`run_case`'s output; ``env_res``: the cases' environment
    ``(W, H)``, ``tsp_params``: those given to :func:`run_case`, for the report."""
    from ..fileio import atomic_write_bytes

    out.mkdir(parents=True, exist_ok=True)
    lines_csv = [",".join(COLUMNS)]
    for case, runs in results.items():
        for run, rows in runs.items():
            for r in rows:
                vals = {"case": case, "run": run, **r}
                lines_csv.append(",".join(_cell(vals.get(k, "")) for k in COLUMNS))
    csv_path, md_path = out / "flicker.csv", out / "FLICKER.md"
    atomic_write_bytes(csv_path, ("\n".join(lines_csv) + "\n").encode())
    (out / "charts").mkdir(exist_ok=True)
    for case, runs in results.items():
        atomic_write_bytes(out / "charts" / f"flicker_{case}.svg", frame_chart(case, runs).encode())
    atomic_write_bytes(md_path, markdown(results, command, validation, env_res,
                                         tsp_params).encode())
    return csv_path, md_path


#: Runs drawn in the per-frame charts, and their colours.
CHART_RUNS = {"tsp": "#1f77b4", "tsp-before": "#9ecae1", "tsp-paper": "#ff7f0e",
              "tsp@bilinear": "#9467bd",
              "q2tree": "#2ca02c", "q2tree-const": "#98df8a", "sts": "#d62728",
              "sts-const": "#ff9896"}


def frame_chart(case: str, runs: dict[str, list[dict]]) -> str:
    """SVG of the per-frame E(t) of every run of a case (:func:`run_case`'s output)."""
    from ..report.charts import line_chart

    series = [{"name": name, "colour": CHART_RUNS.get(name, "#7f7f7f"),
               "xs": [r["t"] for r in rows], "ys": [r["E"] for r in rows],
               "dashed": name.endswith("-const") or name == "tsp-before"}
              for name, rows in runs.items()
              if rows and (_model(name) == "point" or name == "tsp@bilinear")]
    return line_chart(series, f"{case}: E(t) per frame (probe)", "frame", "E(t)")


def _model(run: str) -> str:
    """The light model of a result key (``<run>@<model>``; ``point`` without a suffix)."""
    return run.split("@", 1)[1] if "@" in run else "point"


def targets(results: dict[str, dict[str, list[dict]]]) -> list[dict]:
    """Per case and light model: tsp's mean E(t) and RMSE against the lowest of the other runs
    that are not tsp (each baseline in each budget mode, shaded with the same light model),
    and whether tsp is at or below it."""
    out = []
    for case, runs in results.items():
        s = {k: summarise(v) for k, v in runs.items() if v}
        for model in dict.fromkeys(_model(k) for k in s):
            sfx = "" if model == "point" else f"@{model}"
            if "tsp" + sfx not in s:
                continue
            others = {k: v for k, v in s.items()
                      if not k.startswith("tsp") and _model(k) == model}
            if not others:
                continue
            be = min(others, key=lambda k: others[k]["E"])
            br = min(others, key=lambda k: others[k]["rmse"])
            mine = s["tsp" + sfx]
            out.append({"case": case, "model": model, "E": mine["E"],
                        "best_E": others[be]["E"], "by_E": be, "rmse": mine["rmse"],
                        "best_rmse": others[br]["rmse"], "by_rmse": br,
                        "E_met": mine["E"] <= others[be]["E"],
                        "rmse_met": mine["rmse"] <= others[br]["rmse"]})
    return out


def _case_label(t: dict) -> str:
    return t["case"] if t["model"] == "point" else f"{t['case']} ({t['model']})"


#: What the ``bilinear`` rows of the report mean (see the module docstring).
BILINEAR_NOTE = (
    "Rows marked `(bilinear)` (and runs `<run>@bilinear`) shade the same light sets with the "
    "`bilinear` light model: a light blends the four pixel-centre directions around its "
    "direction (a one-pixel extent, as an interpolated texel). Every baseline's lights but "
    "hsw's sit at pixel centres, where the model is the point light, so only tsp's sub-pixel "
    "directions and hsw's shade differently; the count of lights is the same. The renderer's "
    "light of that extent is `manylights`' `light_extent=\"texel\"` (one of the four "
    "pixel centres drawn per sample with these weights): these rows are what its pixels "
    "converge to over their samples.")

#: The direction term of tsp's E(t): what was measured (issue 10), part of the report.
DIRECTION_NOTE = (
    "Where tsp's `direction` term comes from (issue 10; measured on main e17c2b9, 128x64, 30 "
    "frames, with tsp's own strata, labels and powers kept and only the rule placing each kept "
    "light changed): on `room` 66 % "
    "of it (0.00177 of 0.00267) is carried by tracked split parts (55 % of the power), and "
    "50 % by 0.6 % of the (light, frame) pairs, 1-4 pixel window parts whose pixels jump "
    "2-6 pixels under one id when the part is cut again (`tsp/strata.py`'s re-cut of tracked "
    "parts); on `museum` 2 deg split parts 0.00104, merged regions 0.00094, whole "
    "superpixels 0.00026 of 0.00225, lights moving 0.5-1 px a frame carrying most of it. "
    "Holding a kept light's direction while it moves less than 0.5 / 1 / 2 pixels (and stays "
    "in its stratum): `room` E(t) 0.00502 -> 0.00517 / 0.00603 / 0.00637, `museum` 2 deg "
    "0.00292 -> 0.00296 / 0.00328 / 0.00354; smoothing it over time (EMA 0.5) 0.0105 and "
    "0.0037; the unclamped mean 0.00495 and 0.00289. A held light's share moves from "
    "`direction` to `representation`: the light must follow its content, and a point light "
    "that does sweeps one hard shadow where the one-light-per-pixel reference cross-fades "
    "pixel-centre shadows. The same light sets with the `bilinear` light model "
    "(`--light-models point,bilinear`): E(t) met on 5 of 9 cases (`room` "
    "0.00306 against sts-const's 0.00313, `switch` 0.00347 against 0.00484), tied on "
    "`museum` 2 deg (0.00201 / 0.00201), still missed on `museum` 0.5 deg (0.00122 / "
    "0.00096) and `hall.hdr` (0.00114 / 0.00090, 0.00256 / 0.00219); RMSE lower on all 9. "
    "Rendered (`room`, env 64x32, 10 frames, `spheres.xml` 48x48, `manylights` "
    "light_set_only, one-light-per-pixel reference), tsp's lights each replaced by its four "
    "weighted pixel-centre lights: E(t) 0.00650 -> 0.00495 (q2tree-const 0.00500, sts-const "
    "0.00444), RMSE 0.072 -> 0.054, at four times the point lights (a light drawing one of its "
    "four taps per sample would cost one shadow ray). On `museum` 0.5 deg, `tsp-paper`'s E(t) "
    "(0.00181 at 444 lights) comes from its count: capped to tsp's count (211) it is 0.00331.")


def _cell(v) -> str:
    return f"{v:.6g}" if isinstance(v, float) else str(v)


def markdown(results: dict[str, dict[str, list[dict]]], command: str = "",
             validation: dict | None = None, env_res: tuple[int, int] = (128, 64),
             tsp_params: dict | None = None) -> str:
    """The report: E(t) and RMSE per case and run, and tsp's sources of E(t); ``env_res``:
    the cases' environment ``(W, H)``, ``tsp_params``: those added to the ``tsp`` run."""
    given = ", ".join(f"{k}={v}" for k, v in (tsp_params or {}).items())
    runs = list(dict.fromkeys(r for v in results.values() for r in v))
    lines = ["# Flicker: where tsp's E(t) comes from", "",
             f"Generated by `{command or 'python scripts/flicker.py'}`; "
             "see `mi_tspenv/studies/flicker.py` for the probe (a closed-form diffuse scene with "
             "shadows, one light per pixel as the reference) and the decomposition. Per-frame "
             "values: `flicker.csv`.", "",
             "Runs: `tsp` is the default sampler (every measured flicker remedy on"
             + (f"; here with `{given}`" if given else "") + "), "
             "`tsp-before` the same with the flicker remedies off (`"
             + ", ".join(f"{k}={v}" for k, v in RUNS["tsp-before"][1].items())
             + "`), `tsp-paper` is `preset=\"paper\"`; `q2tree` and `sts` "
             "get tsp's light count of each frame, `-const` its mean over the sequence (both "
             f"budget modes of the fair comparison). Cases: {env_res[0]}x{env_res[1]} "
             "environment, 30 frames "
             "(`sun`, `switch`: 16); `museum`/`hall`: the real maps turning 0.5 or 2 degrees a "
             "frame.", ""]
    if validation is not None:
        lines += [f"Probe against rendered E(t) (`spheres.xml`, 48x48, one light per pixel, "
                  f"env 64x32): Pearson r = {validation['pearson']:.3f} over "
                  f"{len(validation['rows'])} (sequence, method, frame) triples; mean E(t) "
                  "probe / rendered below. The probe models the light-set estimate (every "
                  "light, one shadow ray each, diffuse); the render uses the default "
                  "`manylights` (since its path-tracer change, MIS with BSDF sampling on the "
                  "glossy spheres), so a method whose render departs from its light-set "
                  "estimate shows up as a mismatch here.", "",
                  "| sequence | method | probe | rendered |", "|---|---|---|---|"]
        pairs = dict.fromkeys((r[0], r[1]) for r in validation["rows"])
        for sq, m in pairs:
            sel = [r for r in validation["rows"] if (r[0], r[1]) == (sq, m)]
            lines.append(f"| {sq} | {m} | {np.mean([r[3] for r in sel]):.4g} | "
                         f"{np.mean([r[4] for r in sel]):.4g} |")
        lines.append("")
    lines += ["## E(t) / RMSE on the probe (mean over frames)", "",
              "| case | " + " | ".join(runs) + " |", "|---" * (len(runs) + 1) + "|"]
    for case, v in results.items():
        cells = []
        for r in runs:
            if r in v and v[r]:
                s = summarise(v[r])
                cells.append(f"{s['E']:.4g} / {s['rmse']:.4g}")
            else:
                cells.append("")
        lines.append(f"| {case} | " + " | ".join(cells) + " |")
    tg = targets(results)
    if tg:
        lines += ["", "## Targets on the probe (tsp against the lowest baseline run)", "",
                  "| case | tsp E(t) | lowest baseline E(t) | met | tsp RMSE | lowest baseline "
                  "RMSE | met |", "|---|---|---|---|---|---|---|"]
        lines += [f"| {_case_label(t)} | {t['E']:.4g} | {t['best_E']:.4g} ({t['by_E']}) | "
                  f"{'yes' if t['E_met'] else 'no'} | {t['rmse']:.4g} | {t['best_rmse']:.4g} "
                  f"({t['by_rmse']}) | {'yes' if t['rmse_met'] else 'no'} |" for t in tg]
        lines.append("")
        for model in dict.fromkeys(t["model"] for t in tg):
            sel = [t for t in tg if t["model"] == model]
            lines.append(f"E(t) met on {sum(t['E_met'] for t in sel)} of {len(sel)} cases, "
                         f"RMSE on {sum(t['rmse_met'] for t in sel)} of {len(sel)}"
                         + ("." if model == "point" else f" (light model `{model}`)."))
        if any(t["model"] == "bilinear" for t in tg):
            lines += ["", BILINEAR_NOTE]
    lines += ["", DIRECTION_NOTE]
    lines += ["", "Per-frame charts: " + ", ".join(
        f"[{c}](charts/flicker_{c}.svg)" for c in results) + "."]
    lines += ["", "## Sources of E(t), per run of tsp", "",
              "Share of each source in E(t) (they add up to E; negative: it cancels another), "
              "then the mean light count, ids kept and mean |change of count|. `churn`: lights "
              "born or retired (count changes included); `direction`: kept lights moving; "
              "`boundary`: power a kept light gained or lost because its stratum's pixels "
              "changed; `representation`: the rest (fixed strata following the map's own "
              "change). Where content moves (turntables, `sun`), strata that follow it show up "
              "as `boundary` and cancel against `representation`.", "",
              "| case | run | E | " + " | ".join(SOURCES) + " | lights | kept | abs dn |",
              "|---" * (len(SOURCES) + 6) + "|"]
    for case, v in results.items():
        for r, rows in v.items():
            if not r.startswith("tsp") or not rows:
                continue
            s = summarise(rows)
            lines.append(f"| {case} | {r} | {s['E']:.4g} | "
                         + " | ".join(f"{s['share_' + k]:.3g}" for k in SOURCES)
                         + f" | {s['n']:.0f} | {s['kept']:.3f} | {s['abs_dn']:.1f} |")
    return "\n".join(lines) + "\n"
