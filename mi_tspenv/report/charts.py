"""Charts as SVG text, drawn with matplotlib (the ``report`` extra: ``pip install
'mi-tspenv[report]'``).

Two kinds: :func:`line_chart` (a metric per frame, one line per method: the paper's Figures
7-9, and the E(t) curves of the flicker studies) and :func:`scatter_chart` (error against time
per frame, one point per method and budget, each point labelled with its budget, the points of
a method joined in budget order, the Pareto front drawn as a staircase with its points circled,
the reference's noise floor as a dotted line). ``tsp`` is drawn emphasised (thicker, stars,
on top). The SVG keeps its text as ``<text>`` (``svg.fonttype: none``), so labels can be
searched and the charts inlined in the dashboard; the output is deterministic (no date, a fixed
hash salt).

The speed-accuracy charts of a study give each run's time per frame at :data:`REALISTIC_FILM`
(1280x720): its sampling time, plus its render time measured at the study's small film scaled
by the ratio of pixel counts, the fixed cost of a render call set apart first
(:func:`fixed_render_ms`: the intercept of render time against light count over the study's
``manylights`` runs of the scene, at four budgets each; a render's cost is otherwise linear in
pixels, samples and lights). The studies render small films so that the quality comparison
runs in minutes; at those sizes sampling and the fixed cost dominate, which no user sees at a
real film size. An evaluation's runs (a user's own, at their film) keep their measured times.
"""

from __future__ import annotations

import io
import math
from collections.abc import Iterator, Sequence
from contextlib import contextmanager

from ..methods import METHODS, RENDER_KIND

#: Runs that are not one method's light sets: a mode of a method, a seed rule, references
#: (label, colour); the methods' own come from :data:`mi_tspenv.methods.METHODS`.
_OTHER_FAMILIES = {
    "tsp-strata": ("tsp (strata)", "#ff7f0e"),
    "envmap-fixed": ("envmap, fixed seed", "#17becf"),
    "envmap-frame": ("envmap, seed per frame", "#7f7f7f"),
    "pixels": ("one light per pixel", "#000000"),
    "reference2": ("reference, 2nd seed", "#000000"),
}
_FAMILIES = [(m.name, m.label, m.colour) for m in METHODS.values() if m.kind != RENDER_KIND]
_FAMILIES.insert(1, ("tsp-strata", *_OTHER_FAMILIES["tsp-strata"]))
_FAMILIES += [(k, *v) for k, v in _OTHER_FAMILIES.items() if k != "tsp-strata"]


def _lighter(colour: str) -> str:
    """``#rrggbb`` halfway to white."""
    return "#" + "".join(f"{(int(colour[i:i + 2], 16) + 255) // 2:02x}" for i in (1, 3, 5))


# a baseline at a constant budget (``<name>-const``), right after the baseline
for _m in [m for m in METHODS.values() if m.kind != RENDER_KIND and not m.self_sized]:
    _i = next(i for i, f in enumerate(_FAMILIES) if f[0] == _m.name)
    _FAMILIES.insert(_i + 1, (f"{_m.name}-const", f"{_m.label}, constant budget",
                              _lighter(_m.colour)))
#: Colour of each method family (see :func:`family`).
COLOURS = {name: colour for name, _, colour in _FAMILIES}
#: Display names.
LABELS = {name: label for name, label, _ in _FAMILIES}
#: Order of the families in legends and tables.
ORDER = tuple(COLOURS)
#: Axis titles of the metrics.
METRIC_TITLES = {
    "rmse": "RMSE",
    "ssim": "SSIM",
    "pu_psnr": "PU21-PSNR (dB)",
    "pu_ssim": "PU21-SSIM",
    "E": "E(t) (Eq. 9)",
}


def family(run: dict | str) -> str:
    """The method family of a run (summary entry or run name): ``tsp``, ``tsp-strata``, a
    baseline's name (``<name>-const`` at a constant budget: run ``<name>-lights-const-x<k>``),
    ``envmap-fixed`` or ``envmap-frame``."""
    name = run if isinstance(run, str) else run.get("run", "")
    if name in ("reference", "reference2", "pixels", "pixels2"):
        return name
    parts = name.split("-")
    if "const" in parts[1:]:
        return parts[0] + "-const"
    if parts[0] == "envmap":
        return "envmap-" + (parts[1] if len(parts) > 1 else "fixed")
    if parts[0] == "tsp" and len(parts) > 1 and parts[1] == "strata":
        return "tsp-strata"
    return parts[0]


def budget_of(name: str) -> float | None:
    """The budget factor of a run name (``...-x0.5`` -> 0.5), or None."""
    tail = name.rsplit("-", 1)[-1]
    if tail.startswith("x"):
        try:
            return float(tail[1:])
        except ValueError:
            return None
    return None


#: The film size the speed-accuracy charts of a study give times at (720p).
REALISTIC_FILM = (1280, 720)
#: Families drawn emphasised.
EMPHASISED = ("tsp",)

#: matplotlib settings of every chart: text kept as text, deterministic ids, small fonts.
_RC = {
    "svg.fonttype": "none",
    "svg.hashsalt": "mi-tspenv",
    "font.family": "sans-serif",
    "font.sans-serif": ["Helvetica", "Arial", "DejaVu Sans"],
    "font.size": 8.5,
    "axes.titlesize": 9.5,
    "axes.titleweight": "bold",
    "axes.grid": True,
    "grid.color": "#e6e6e6",
    "grid.linewidth": 0.6,
    "legend.fontsize": 7.5,
    "legend.frameon": False,
}


class MissingExtra(ImportError):
    """matplotlib (the ``report`` extra) is not installed."""


@contextmanager
def _style() -> Iterator[None]:
    """matplotlib with :data:`_RC` (no global state changed, no pyplot, no backend chosen).

    Raises
    ------
    MissingExtra
        Without matplotlib.
    """
    try:
        import matplotlib
    except ImportError as e:
        raise MissingExtra(f"charts need matplotlib ({e}): pip install 'mi-tspenv[report]'"
                           ) from None
    with matplotlib.rc_context(_RC):
        yield


def _figure(width: int, height: int):
    """A figure of ``width`` x ``height`` CSS pixels (96 a inch) with one axes."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width / 96, height / 96), layout="constrained")
    return fig, fig.add_subplot()


def _svg(fig) -> str:
    """The figure as an SVG document without the XML prologue (ready to inline in HTML)."""
    buf = io.StringIO()
    fig.savefig(buf, format="svg", metadata={"Date": None})
    text = buf.getvalue()
    return text[text.index("<svg"):]


def _finite(v, log: bool) -> bool:
    return v is not None and math.isfinite(v) and (v > 0 or not log)


def _legend(ax) -> None:
    if ax.get_legend_handles_labels()[0]:
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)


def line_figure(series: Sequence[dict], title: str, xlabel: str, ylabel: str,
               width: int = 560, height: int = 300, log_y: bool = False) -> str:
    """Lines over a shared x axis.

    Parameters
    ----------
    series
        Dicts with ``name``, ``colour``, ``xs``, ``ys`` (NaN or None: a gap) and optionally
        ``dashed`` and ``emphasis`` (drawn thicker, on top).
    title, xlabel, ylabel
        Texts.
    width, height
        Size in CSS pixels.
    log_y
        Logarithmic y axis (values <= 0 are gaps).

    Returns
    -------
    matplotlib.figure.Figure
        The figure (:func:`line_chart`: as SVG).
    """
    with _style():
        fig, ax = _figure(width, height)
        any_y = False
        for s in series:
            ys = [float(y) if _finite(y, log_y) else math.nan for y in s["ys"]]
            any_y |= any(math.isfinite(y) for y in ys)
            emph = bool(s.get("emphasis"))
            ax.plot(s["xs"], ys, color=s["colour"], label=s["name"],
                    linestyle="--" if s.get("dashed") else "-",
                    linewidth=2.4 if emph else 1.2, marker="o", markersize=2.6 if emph else 1.8,
                    zorder=4 if emph else 2)
        if log_y and any_y:
            ax.set_yscale("log")
        ax.set(title=title, xlabel=xlabel, ylabel=ylabel)
        _legend(ax)
        return fig


def line_chart(series: Sequence[dict], title: str, xlabel: str, ylabel: str,
               width: int = 560, height: int = 300, log_y: bool = False) -> str:
    """:func:`line_figure` as an SVG document."""
    fig = line_figure(series, title, xlabel, ylabel, width, height, log_y)
    with _style():
        return _svg(fig)


def scatter_figure(groups: Sequence[dict], front: Sequence[tuple[float, float]], title: str,
                  xlabel: str, ylabel: str, floor: float | None = None, width: int = 600,
                  height: int = 360, log_x: bool = True, log_y: bool = True) -> str:
    """Points per group (joined in order, each labelled), a Pareto staircase and a noise floor.

    Parameters
    ----------
    groups
        Dicts with ``name``, ``colour``, ``points`` (a list of ``(x, y, label)``; the label,
        e.g. the budget ``x0.5``, is written beside the point) and optionally ``emphasis``.
    front
        ``(x, y)`` of the Pareto-optimal points, by increasing ``x``.
    title, xlabel, ylabel
        Texts.
    floor
        The reference's noise floor of the metric (a dotted horizontal line), or None.
    width, height
        Size in CSS pixels.
    log_x, log_y
        Logarithmic axes (points with a coordinate <= 0 are left out there).

    Returns
    -------
    matplotlib.figure.Figure
        The figure (:func:`scatter_chart`: as SVG).
    """
    with _style():
        fig, ax = _figure(width, height)
        drawn = 0
        for g in groups:
            good = [p for p in g["points"] if _finite(p[0], log_x) and _finite(p[1], log_y)]
            if not good:
                continue
            drawn += len(good)
            emph = bool(g.get("emphasis"))
            ax.plot([p[0] for p in good], [p[1] for p in good], color=g["colour"],
                    label=g["name"], linewidth=2.0 if emph else 0.9, alpha=1.0 if emph else 0.75,
                    marker="*" if emph else "o", markersize=10 if emph else 4.5,
                    zorder=5 if emph else 3)
            for x, y, label in good:
                if label:
                    ax.annotate(label, (x, y), xytext=(4, 3), textcoords="offset points",
                                color=g["colour"], fontsize=7.5 if emph else 6.5,
                                fontweight="bold" if emph else "normal", zorder=6)
        pts = [(x, y) for x, y in front if _finite(x, log_x) and _finite(y, log_y)]
        if pts:
            ax.step([p[0] for p in pts], [p[1] for p in pts], where="post", color="#000000",
                    linewidth=0.8, alpha=0.6, label="Pareto front", zorder=2)
            ax.scatter([p[0] for p in pts], [p[1] for p in pts], s=130, facecolors="none",
                       edgecolors="#000000", linewidths=1.0, zorder=6)
        if floor is not None and _finite(floor, log_y):
            ax.axhline(floor, color="#000000", linestyle=":", linewidth=1.0,
                       label="noise floor")
        if drawn:
            ax.margins(x=0.12, y=0.1)  # room for the labels of the outermost points
            if log_x:
                ax.set_xscale("log")
            if log_y:
                ax.set_yscale("log")
        ax.set(title=title, xlabel=xlabel, ylabel=ylabel)
        _legend(ax)
        return fig


def scatter_chart(groups: Sequence[dict], front: Sequence[tuple[float, float]], title: str,
                  xlabel: str, ylabel: str, floor: float | None = None, width: int = 600,
                  height: int = 360, log_x: bool = True, log_y: bool = True) -> str:
    """:func:`scatter_figure` as an SVG document."""
    fig = scatter_figure(groups, front, title, xlabel, ylabel, floor, width, height, log_x,
                         log_y)
    with _style():
        return _svg(fig)


# --------------------------------------------------------------------------------------------
# The charts of a study
# --------------------------------------------------------------------------------------------


def _sorted_families(names: Sequence[str]) -> list[str]:
    fams = list(dict.fromkeys(family(n) for n in names))
    return sorted(fams, key=lambda f: ORDER.index(f) if f in ORDER else len(ORDER))


def frame_series(rows: Sequence[dict], metric: str, budget: float = 1.0) -> list[dict]:
    """Line-chart series of one scene's rows: ``metric`` per frame for every run at ``budget``."""
    runs = [r for r in dict.fromkeys(row["run"] for row in rows) if budget_of(r) == budget]
    out = []
    for fam in _sorted_families(runs):
        name = next(r for r in runs if family(r) == fam)
        pts = sorted((row["frame"], row[metric]) for row in rows if row["run"] == name)
        out.append({"name": LABELS.get(fam, fam), "colour": COLOURS.get(fam, "#333333"),
                    "xs": [p[0] for p in pts], "ys": [p[1] for p in pts],
                    "dashed": fam.startswith("envmap"), "emphasis": fam in EMPHASISED})
    return out


def film_scale(film: Sequence[int] | None, to: Sequence[int] = REALISTIC_FILM) -> float:
    """Ratio of the pixel counts of ``to`` and ``film`` (1 when ``film`` is None)."""
    if not film:
        return 1.0
    return (to[0] * to[1]) / max(1, int(film[0]) * int(film[1]))


def fixed_render_ms(runs: Sequence[dict]) -> float:
    """The fixed cost of one render call at a study's film: the intercept of a least-squares
    line of ``render_ms`` against ``lights`` over the ``manylights`` runs (whose cost is that
    intercept plus a cost per light), clamped to ``[0, the smallest render_ms]``; 0 with fewer
    than two light counts."""
    pts = [(float(r["lights"]), float(r["render_ms"])) for r in runs
           if r.get("integrator") == "manylights" and r.get("lights") is not None
           and r.get("render_ms") is not None and math.isfinite(float(r["render_ms"]))]
    if len({x for x, _ in pts}) < 2:
        return 0.0
    mx = sum(x for x, _ in pts) / len(pts)
    my = sum(y for _, y in pts) / len(pts)
    slope = sum((x - mx) * (y - my) for x, y in pts) / sum((x - mx) ** 2 for x, _ in pts)
    return min(max(my - slope * mx, 0.0), min(y for _, y in pts))


def frame_time_ms(run: dict, scale: float = 1.0, fixed_ms: float = 0.0) -> float:
    """A run's time per frame: its ``time_ms`` at ``scale`` 1, else its sampling time plus
    ``fixed_ms`` plus ``scale`` times the rest of its render time (NaN when missing)."""
    s, r, t = run.get("sample_ms"), run.get("render_ms"), run.get("time_ms")
    if scale == 1.0 and t is not None:
        return float(t)
    if s is None or r is None:
        return math.nan
    fixed = min(float(fixed_ms), float(r))
    return float(s) + fixed + scale * (float(r) - fixed)


def pareto_groups(runs: Sequence[dict], metric: str, scale: float = 1.0,
                  fixed_ms: float = 0.0) -> tuple[list[dict], list[tuple]]:
    """Scatter groups (one per family, points in budget order, labelled ``x<budget>``) and the
    Pareto points, with times from :func:`frame_time_ms` at ``scale`` and ``fixed_ms``."""
    from .evaluate import error_of, pareto_front

    groups = []
    for fam in _sorted_families([r["run"] for r in runs]):
        mine = sorted((r for r in runs if family(r) == fam),
                      key=lambda r: budget_of(r["run"]) or 0.0)
        pts = [(frame_time_ms(r, scale, fixed_ms), error_of(metric, r[metric]),
                f"x{budget_of(r['run']):g}" if budget_of(r["run"]) is not None else "")
               for r in mine if r.get(metric) is not None]
        groups.append({"name": LABELS.get(fam, fam), "colour": COLOURS.get(fam, "#333333"),
                       "points": pts, "emphasis": fam in EMPHASISED})
    pts = [(frame_time_ms(r, scale, fixed_ms),
            error_of(metric, r[metric]) if r.get(metric) is not None else math.nan)
           for r in runs]
    front = [pts[i] for i in pareto_front(pts)]
    return groups, front


#: y axis titles of the speed-accuracy charts.
ERROR_TITLES = {"rmse": "RMSE", "pu_ssim": "1 - PU21-SSIM", "E": "E(t) (Eq. 9)"}


def time_title(film: Sequence[int] | None) -> str:
    """The x axis title of a study's speed-accuracy chart rendered at ``film``."""
    if not film:
        return "time per frame, sampling + render (ms, log)"
    w, h = REALISTIC_FILM
    return f"ms per frame at {w}x{h}, log (renders scaled from {film[0]}x{film[1]})"


def pareto_chart(combo: dict, metric: str, pixels: bool = False,
                 film: Sequence[int] | None = None) -> str:
    """Error against time per frame for one scene of a study summary (``pixels``: the light
    sets against the one-light-per-pixel reference, whose floor is the 2 x 2 one); with
    ``film`` (the study's film), times at :data:`REALISTIC_FILM`."""
    from .evaluate import error_of

    part = combo["pixels"] if pixels else combo
    fixed = fixed_render_ms(combo["runs"]) if film else 0.0
    groups, front = pareto_groups(part["runs"], metric, film_scale(film), fixed)
    floor = part.get("floor") or {}
    fv = floor.get(metric)
    fv = error_of(metric, fv) if fv is not None else None
    against = " (vs one light per pixel)" if pixels else ""
    return scatter_chart(groups, front,
                         f"{combo['combo']}: {ERROR_TITLES[metric]} vs time{against}",
                         time_title(film), f"{ERROR_TITLES[metric]} (log)",
                         floor=None if pixels else fv)


def study_charts(summary: dict, rows: Sequence[dict]) -> dict[str, str]:
    """Every chart of a study: ``<scene>_frames_<metric>``, ``<scene>_pareto_<metric>``, and
    ``<scene>_frames_pixels_<metric>`` and ``<scene>_pareto_pixels_<metric>`` (the light sets
    against one light per pixel). The speed-accuracy charts give times at
    :data:`REALISTIC_FILM` (see the module docstring)."""
    film = (summary.get("config") or {}).get("film")
    out = {}
    for c in summary["combos"]:
        mine = [r for r in rows if r.get("combo") == c["combo"]
                and r.get("reference", "envmap") in ("envmap", "", None)]
        for m in ("ssim", "rmse", "pu_ssim", "E"):
            out[f"{c['combo']}_frames_{m}"] = line_chart(
                frame_series(mine, m), f"{c['combo']}: {METRIC_TITLES[m]} per frame (x1)",
                "frame", METRIC_TITLES[m], log_y=m in ("rmse", "E"))
        px = [r for r in rows if r.get("combo") == c["combo"] and r.get("reference") == "pixels"]
        if px:
            for m in ("ssim", "rmse", "pu_ssim", "E"):
                out[f"{c['combo']}_frames_pixels_{m}"] = line_chart(
                    frame_series(px, m),
                    f"{c['combo']}: {METRIC_TITLES[m]} per frame (x1, vs 1 light/pixel)",
                    "frame", METRIC_TITLES[m], log_y=m in ("rmse", "E"))
        for m in ("rmse", "pu_ssim", "E"):
            out[f"{c['combo']}_pareto_{m}"] = pareto_chart(c, m, film=film)
            if c.get("pixels"):
                out[f"{c['combo']}_pareto_pixels_{m}"] = pareto_chart(c, m, pixels=True,
                                                                      film=film)
    return out


#: Colours of a user's own runs (:func:`runs_charts`), one per run in order (tab10).
RUN_COLOURS = ("#d62728", "#1f77b4", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b", "#e377c2",
               "#7f7f7f", "#bcbd22", "#17becf")


def run_colour(i: int) -> str:
    """Colour of the ``i``-th run of :func:`runs_charts` (the palette repeats)."""
    return RUN_COLOURS[i % len(RUN_COLOURS)]


def run_label(run: dict) -> str:
    """The budget label of one of a user's runs: ``x<budget>`` when its ``run.json`` has a
    budget factor, else its mean light count (samples per pixel for ``envmap``)."""
    if run.get("budget") is not None:
        return f"x{float(run['budget']):g}"
    if run.get("lights") is not None and math.isfinite(run["lights"]) and run["lights"] > 0:
        unit = "spp" if run.get("method") == "envmap" else "lights"
        return f"{run['lights']:.0f} {unit}"
    return ""


def runs_charts(summary: dict, rows: Sequence[dict]) -> dict[str, str]:
    """The charts of ``evaluate``'s output (any run names, one reference): ``frames_<metric>``
    (one line per run) and ``pareto_<metric>`` (one point per run, labelled with its budget,
    times as measured at the runs' own film); runs of ``tsp`` are emphasised."""
    from .evaluate import error_of, pareto_front

    runs = summary["runs"]
    out = {}
    for m in ("ssim", "rmse", "pu_ssim", "E"):
        series = []
        for i, r in enumerate(runs):
            pts = sorted((row["frame"], row[m]) for row in rows if row["run"] == r["run"])
            series.append({"name": r["run"], "colour": run_colour(i),
                           "xs": [p[0] for p in pts], "ys": [p[1] for p in pts],
                           "emphasis": r.get("method") == "tsp"})
        out[f"frames_{m}"] = line_chart(series, f"{METRIC_TITLES[m]} per frame", "frame",
                                        METRIC_TITLES[m], log_y=m in ("rmse", "E"))
    floor = summary.get("floor") or {}
    for m in ("rmse", "pu_ssim", "E"):
        pts = [(frame_time_ms(r), error_of(m, r[m]) if r.get(m) is not None else math.nan)
               for r in runs]
        groups = [{"name": r["run"], "colour": run_colour(i), "points": [(*p, run_label(r))],
                   "emphasis": r.get("method") == "tsp"}
                  for i, (r, p) in enumerate(zip(runs, pts, strict=True))]
        fv = floor.get(m)
        out[f"pareto_{m}"] = scatter_chart(
            groups, [pts[i] for i in pareto_front(pts)], f"{ERROR_TITLES[m]} vs time",
            "time per frame, sampling + render, at the runs' film (ms, log)",
            f"{ERROR_TITLES[m]} (log)", floor=error_of(m, fv) if fv is not None else None)
    return out
