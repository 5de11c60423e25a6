"""Charts as self-contained SVG text, written by hand (no plotting dependency, no script).

Two kinds: :func:`line_chart` (a metric per frame, one line per method: the paper's Figures
7-9) and :func:`scatter_chart` (error against time per frame, one point per method and budget,
the points of a method joined in budget order, the Pareto front drawn as a staircase, the
reference's noise floor as a dashed line). Every mark has an SVG ``<title>``, which a browser
shows as a tooltip.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from html import escape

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
FONT = "font-family:Helvetica,Arial,sans-serif"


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


def _nice(x: float, round_: bool) -> float:
    if x <= 0 or not math.isfinite(x):
        return 1.0
    e = math.floor(math.log10(x))
    f = x / 10**e
    if round_:
        nf = 1 if f < 1.5 else 2 if f < 3 else 5 if f < 7 else 10
    else:
        nf = 1 if f <= 1 else 2 if f <= 2 else 5 if f <= 5 else 10
    return nf * 10**e


def linear_ticks(lo: float, hi: float, n: int = 5) -> list[float]:
    """About ``n`` round tick values covering ``[lo, hi]``."""
    if not (math.isfinite(lo) and math.isfinite(hi)):
        return [0.0, 1.0]
    if hi <= lo:
        hi = lo + (abs(lo) * 0.1 or 1.0)
    step = _nice(_nice(hi - lo, False) / max(n - 1, 1), True)
    start = math.floor(lo / step) * step
    ticks = []
    v = start
    while v <= hi + step * 1e-9:
        ticks.append(round(v, 12))
        v += step
    if ticks[-1] < hi:
        ticks.append(ticks[-1] + step)
    return ticks


def log_ticks(lo: float, hi: float) -> list[float]:
    """1-2-5 ticks covering ``[lo, hi]`` (both > 0), at most about 8."""
    lo, hi = max(lo, 1e-12), max(hi, lo * 1.0001)
    e0, e1 = math.floor(math.log10(lo)), math.ceil(math.log10(hi))
    for mult in ((1, 2, 5), (1, 3), (1,)):
        ticks = [m * 10**e for e in range(e0, e1 + 1) for m in mult]
        inside = [t for t in ticks if lo <= t <= hi]
        if len(inside) <= 8:
            break
    below = [t for t in ticks if t < lo]
    above = [t for t in ticks if t > hi]
    return ([below[-1]] if below else []) + inside + ([above[0]] if above else [])


def fmt(v: float) -> str:
    """Short tick label."""
    if v == 0:
        return "0"
    a = abs(v)
    if a >= 1000:
        return f"{v:.0f}"
    if a >= 1:
        return f"{v:g}"
    if a >= 0.01:
        return f"{v:.3g}"
    return f"{v:.1e}".replace("e-0", "e-")


class _Axes:
    """Data -> pixel mapping of one plot area."""

    def __init__(self, x0: float, x1: float, y0: float, y1: float, box: tuple[float, ...],
                 log_x: bool, log_y: bool) -> None:
        self.log_x, self.log_y = log_x, log_y
        self.x0, self.x1 = self._t(x0, log_x), self._t(x1, log_x)
        self.y0, self.y1 = self._t(y0, log_y), self._t(y1, log_y)
        self.left, self.top, self.right, self.bottom = box

    @staticmethod
    def _t(v: float, log: bool) -> float:
        return math.log10(max(v, 1e-300)) if log else v

    def x(self, v: float) -> float:
        f = (self._t(v, self.log_x) - self.x0) / ((self.x1 - self.x0) or 1.0)
        return self.left + f * (self.right - self.left)

    def y(self, v: float) -> float:
        f = (self._t(v, self.log_y) - self.y0) / ((self.y1 - self.y0) or 1.0)
        return self.bottom - f * (self.bottom - self.top)


def _frame(ax: _Axes, xt: Sequence[float], yt: Sequence[float], title: str, xlabel: str,
           ylabel: str, width: int, height: int) -> list[str]:
    s = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{width}" height="{height}" '
         f'viewBox="0 0 {width} {height}" style="{FONT};font-size:11px">',
         f'<rect x="0" y="0" width="{width}" height="{height}" fill="#ffffff"/>',
         f'<text x="{width / 2:.1f}" y="16" text-anchor="middle" '
         f'style="font-size:13px;font-weight:bold">{escape(title)}</text>']
    for v in xt:
        px = ax.x(v)
        s.append(f'<line x1="{px:.1f}" y1="{ax.top}" x2="{px:.1f}" y2="{ax.bottom}" '
                 'stroke="#e6e6e6"/>')
        s.append(f'<text x="{px:.1f}" y="{ax.bottom + 14}" text-anchor="middle">'
                 f'{escape(fmt(v))}</text>')
    for v in yt:
        py = ax.y(v)
        s.append(f'<line x1="{ax.left}" y1="{py:.1f}" x2="{ax.right}" y2="{py:.1f}" '
                 'stroke="#e6e6e6"/>')
        s.append(f'<text x="{ax.left - 5}" y="{py + 4:.1f}" text-anchor="end">'
                 f'{escape(fmt(v))}</text>')
    s.append(f'<rect x="{ax.left}" y="{ax.top}" width="{ax.right - ax.left}" '
             f'height="{ax.bottom - ax.top}" fill="none" stroke="#444444"/>')
    s.append(f'<text x="{(ax.left + ax.right) / 2:.1f}" y="{height - 6}" '
             f'text-anchor="middle">{escape(xlabel)}</text>')
    cy = (ax.top + ax.bottom) / 2
    s.append(f'<text x="12" y="{cy:.1f}" text-anchor="middle" '
             f'transform="rotate(-90 12 {cy:.1f})">{escape(ylabel)}</text>')
    return s


def _legend(entries: Sequence[tuple[str, str, bool]], x: float, y: float) -> list[str]:
    s = []
    for i, (name, colour, dashed) in enumerate(entries):
        yy = y + 14 * i
        dash = ' stroke-dasharray="4 3"' if dashed else ""
        s.append(f'<line x1="{x}" y1="{yy}" x2="{x + 18}" y2="{yy}" stroke="{colour}" '
                 f'stroke-width="2"{dash}/>')
        s.append(f'<text x="{x + 22}" y="{yy + 4}">{escape(name)}</text>')
    return s


def _range(values: Sequence[float], log: bool) -> tuple[float, float]:
    v = [x for x in values if x is not None and math.isfinite(x) and (x > 0 or not log)]
    if not v:
        return (1.0, 10.0) if log else (0.0, 1.0)
    lo, hi = min(v), max(v)
    if log:
        if hi <= lo:
            lo, hi = lo / 2, hi * 2
        return lo, hi
    if hi <= lo:
        pad = abs(lo) * 0.05 or 0.5
        return lo - pad, hi + pad
    pad = (hi - lo) * 0.05
    return lo - pad, hi + pad


def line_chart(series: Sequence[dict], title: str, xlabel: str, ylabel: str,
               width: int = 560, height: int = 300, log_y: bool = False) -> str:
    """Lines over a shared x axis.

    Parameters
    ----------
    series
        Dicts with ``name``, ``colour``, ``xs``, ``ys`` (NaN or None: a gap) and optionally
        ``dashed``.
    title, xlabel, ylabel
        Texts.
    width, height
        Size in pixels.
    log_y
        Logarithmic y axis.

    Returns
    -------
    str
        The SVG document.
    """
    xs = [x for s in series for x in s["xs"]]
    ys = [y for s in series for y in s["ys"]]
    x_lo, x_hi = _range(xs, False)
    x_lo, x_hi = (min(xs), max(xs)) if xs and max(xs) > min(xs) else (x_lo, x_hi)
    y_lo, y_hi = _range(ys, log_y)
    yt = log_ticks(y_lo, y_hi) if log_y else linear_ticks(y_lo, y_hi)
    xt = linear_ticks(x_lo, x_hi, 6)
    xt = [v for v in xt if x_lo - 1e-9 <= v <= x_hi + 1e-9] or [x_lo, x_hi]
    legend_w = 150
    ax = _Axes(x_lo, x_hi, yt[0], yt[-1], (58, 26, width - legend_w - 10, height - 34),
               False, log_y)
    s = _frame(ax, xt, yt, title, xlabel, ylabel, width, height)
    for ser in series:
        pts, seg = [], []
        for x, y in zip(ser["xs"], ser["ys"], strict=True):
            if y is None or not math.isfinite(y) or (log_y and y <= 0):
                if len(seg) > 1:
                    pts.append(seg)
                seg = []
                continue
            seg.append(f"{ax.x(x):.1f},{ax.y(y):.1f}")
        if len(seg) > 1:
            pts.append(seg)
        dash = ' stroke-dasharray="4 3"' if ser.get("dashed") else ""
        for seg in pts:
            s.append(f'<polyline points="{" ".join(seg)}" fill="none" stroke="{ser["colour"]}" '
                     f'stroke-width="1.6"{dash}><title>{escape(ser["name"])}</title></polyline>')
    s += _legend([(x["name"], x["colour"], bool(x.get("dashed"))) for x in series],
                 width - legend_w + 2, 36)
    s.append("</svg>")
    return "\n".join(s)


def scatter_chart(groups: Sequence[dict], front: Sequence[tuple[float, float]], title: str,
                  xlabel: str, ylabel: str, floor: float | None = None, width: int = 560,
                  height: int = 340, log_x: bool = True, log_y: bool = True) -> str:
    """Points per group (joined in order), a Pareto staircase and a noise-floor line.

    Parameters
    ----------
    groups
        Dicts with ``name``, ``colour`` and ``points``: a list of ``(x, y, label)``.
    front
        ``(x, y)`` of the Pareto-optimal points, by increasing ``x``.
    title, xlabel, ylabel
        Texts.
    floor
        The reference's noise floor of the metric (a dashed horizontal line), or None.
    width, height
        Size in pixels.
    log_x, log_y
        Logarithmic axes.

    Returns
    -------
    str
        The SVG document.
    """
    xs = [p[0] for g in groups for p in g["points"]]
    ys = [p[1] for g in groups for p in g["points"]] + ([floor] if floor else [])
    x_lo, x_hi = _range(xs, log_x)
    y_lo, y_hi = _range(ys, log_y)
    xt = log_ticks(x_lo, x_hi) if log_x else linear_ticks(x_lo, x_hi)
    yt = log_ticks(y_lo, y_hi) if log_y else linear_ticks(y_lo, y_hi)
    legend_w = 160
    ax = _Axes(xt[0], xt[-1], yt[0], yt[-1], (58, 26, width - legend_w - 10, height - 34),
               log_x, log_y)
    s = _frame(ax, xt, yt, title, xlabel, ylabel, width, height)
    if floor is not None and floor > 0 and math.isfinite(floor):
        py = ax.y(floor)
        s.append(f'<line x1="{ax.left}" y1="{py:.1f}" x2="{ax.right}" y2="{py:.1f}" '
                 'stroke="#000000" stroke-dasharray="2 3"><title>reference noise floor '
                 f'{escape(fmt(floor))}</title></line>')
    if front:
        pts = []
        for i, (x, y) in enumerate(front):
            if i:
                pts.append(f"{ax.x(x):.1f},{ax.y(front[i - 1][1]):.1f}")
            pts.append(f"{ax.x(x):.1f},{ax.y(y):.1f}")
        s.append(f'<polyline points="{" ".join(pts)}" fill="none" stroke="#000000" '
                 'stroke-width="1" stroke-opacity="0.6"><title>Pareto front</title></polyline>')
        for x, y in front:
            s.append(f'<circle cx="{ax.x(x):.1f}" cy="{ax.y(y):.1f}" r="7" fill="none" '
                     'stroke="#000000" stroke-width="1.2"/>')
    for g in groups:
        good = [p for p in g["points"] if all(math.isfinite(v) and (v > 0 or not lg)
                                              for v, lg in ((p[0], log_x), (p[1], log_y)))]
        if len(good) > 1:
            pts = " ".join(f"{ax.x(p[0]):.1f},{ax.y(p[1]):.1f}" for p in good)
            s.append(f'<polyline points="{pts}" fill="none" stroke="{g["colour"]}" '
                     'stroke-width="1.2" stroke-opacity="0.7"/>')
        for x, y, label in good:
            s.append(f'<circle cx="{ax.x(x):.1f}" cy="{ax.y(y):.1f}" r="3.8" '
                     f'fill="{g["colour"]}"><title>{escape(g["name"])} {escape(label)}: '
                     f'{escape(fmt(x))} ms, {escape(fmt(y))}</title></circle>')
    entries = [(g["name"], g["colour"], False) for g in groups]
    s += _legend(entries, width - legend_w + 2, 36)
    y_extra = 36 + 14 * len(entries)
    s.append(f'<circle cx="{width - legend_w + 11}" cy="{y_extra}" r="6" fill="none" '
             'stroke="#000000"/>')
    s.append(f'<text x="{width - legend_w + 24}" y="{y_extra + 4}">Pareto front</text>')
    if floor is not None:
        s.append(f'<line x1="{width - legend_w + 2}" y1="{y_extra + 14}" '
                 f'x2="{width - legend_w + 20}" y2="{y_extra + 14}" stroke="#000000" '
                 'stroke-dasharray="2 3"/>')
        s.append(f'<text x="{width - legend_w + 24}" y="{y_extra + 18}">noise floor</text>')
    s.append("</svg>")
    return "\n".join(s)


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
                    "dashed": fam.startswith("envmap")})
    return out


def pareto_groups(runs: Sequence[dict], metric: str) -> tuple[list[dict], list[tuple]]:
    """Scatter groups (one per family, points in budget order) and the Pareto points."""
    from .evaluate import error_of, pareto_front

    groups = []
    for fam in _sorted_families([r["run"] for r in runs]):
        mine = sorted((r for r in runs if family(r) == fam),
                      key=lambda r: budget_of(r["run"]) or 0.0)
        pts = [(r["time_ms"], error_of(metric, r[metric]), budget_of(r["run"]) and
                f"x{budget_of(r['run']):g}" or "") for r in mine
               if r.get("time_ms") is not None and r.get(metric) is not None]
        groups.append({"name": LABELS.get(fam, fam), "colour": COLOURS.get(fam, "#333333"),
                       "points": pts})
    pts = [(r.get("time_ms") or math.nan,
            error_of(metric, r[metric]) if r.get(metric) is not None else math.nan)
           for r in runs]
    front = [pts[i] for i in pareto_front(pts)]
    return groups, front


#: y axis titles of the speed-accuracy charts.
ERROR_TITLES = {"rmse": "RMSE", "pu_ssim": "1 - PU21-SSIM", "E": "E(t) (Eq. 9)"}


def pareto_chart(combo: dict, metric: str, pixels: bool = False) -> str:
    """Error against time per frame for one scene of a study summary (``pixels``: the light
    sets against the one-light-per-pixel reference, whose floor is the 2 x 2 one)."""
    from .evaluate import error_of

    part = combo["pixels"] if pixels else combo
    groups, front = pareto_groups(part["runs"], metric)
    floor = part.get("floor") or {}
    fv = floor.get(metric)
    fv = error_of(metric, fv) if fv is not None else None
    against = " (vs one light per pixel)" if pixels else ""
    return scatter_chart(groups, front,
                         f"{combo['combo']}: {ERROR_TITLES[metric]} vs time{against}",
                         "time per frame, sampling + render (ms, log)",
                         f"{ERROR_TITLES[metric]} (log)", floor=None if pixels else fv)


def study_charts(summary: dict, rows: Sequence[dict]) -> dict[str, str]:
    """Every chart of a study: ``<scene>_frames_<metric>``, ``<scene>_pareto_<metric>``, and
    ``<scene>_frames_pixels_<metric>`` and ``<scene>_pareto_pixels_<metric>`` (the light sets
    against one light per pixel)."""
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
            out[f"{c['combo']}_pareto_{m}"] = pareto_chart(c, m)
            if c.get("pixels"):
                out[f"{c['combo']}_pareto_pixels_{m}"] = pareto_chart(c, m, pixels=True)
    return out


#: Colours of a user's own runs (:func:`runs_charts`), one per run in order (tab10).
RUN_COLOURS = ("#d62728", "#1f77b4", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b", "#e377c2",
               "#7f7f7f", "#bcbd22", "#17becf")


def run_colour(i: int) -> str:
    """Colour of the ``i``-th run of :func:`runs_charts` (the palette repeats)."""
    return RUN_COLOURS[i % len(RUN_COLOURS)]


def runs_charts(summary: dict, rows: Sequence[dict]) -> dict[str, str]:
    """The charts of ``evaluate``'s output (any run names, one reference): ``frames_<metric>``
    (one line per run) and ``pareto_<metric>`` (one point per run)."""
    from .evaluate import error_of, pareto_front

    names = [r["run"] for r in summary["runs"]]
    out = {}
    for m in ("ssim", "rmse", "pu_ssim", "E"):
        series = []
        for i, name in enumerate(names):
            pts = sorted((row["frame"], row[m]) for row in rows if row["run"] == name)
            series.append({"name": name, "colour": run_colour(i), "xs": [p[0] for p in pts],
                           "ys": [p[1] for p in pts]})
        out[f"frames_{m}"] = line_chart(series, f"{METRIC_TITLES[m]} per frame", "frame",
                                        METRIC_TITLES[m], log_y=m in ("rmse", "E"))
    floor = summary.get("floor") or {}
    for m in ("rmse", "pu_ssim", "E"):
        pts = [(r.get("time_ms") if r.get("time_ms") is not None else math.nan,
                error_of(m, r[m]) if r.get(m) is not None else math.nan)
               for r in summary["runs"]]
        groups = [{"name": name, "colour": run_colour(i), "points": [(*p, "")]}
                  for i, (name, p) in enumerate(zip(names, pts, strict=True))]
        fv = floor.get(m)
        out[f"pareto_{m}"] = scatter_chart(
            groups, [pts[i] for i in pareto_front(pts)], f"{ERROR_TITLES[m]} vs time",
            "time per frame, sampling + render (ms, log)", f"{ERROR_TITLES[m]} (log)",
            floor=error_of(m, fv) if fv is not None else None)
    return out
