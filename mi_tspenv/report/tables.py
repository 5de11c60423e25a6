"""Summary tables of a study (Markdown for ``results/README.md``, rows for the dashboard).

Per sequence, every method at budget 1 (``tsp``'s own count), its metrics averaged over the
sequence's scenes, and where ``tsp`` (lights mode) stands against it: a metric is a *win* of
``tsp`` when its value is better by more than the reference's noise floor of that metric (the
second reference against the first), a *loss* when worse by more, and a tie (``~``) otherwise;
time is a tie within 10 %.

Against the second reference of the study, one light per environment pixel (``part="pixels"``:
the light sets only, the paper's protocol), which is deterministic, a difference within 2 % of
the larger error is a tie.
"""

from __future__ import annotations

import math
import string
import time
from collections.abc import Sequence
from pathlib import Path

from .charts import LABELS, ORDER, budget_of, family
from .evaluate import error_of

#: Metrics of the tables and their titles.
TABLE_METRICS = (("rmse", "RMSE"), ("ssim", "SSIM"), ("pu_ssim", "PU-SSIM"), ("E", "E(t)"),
                 ("E_norm", "E(t) / mean"))
#: Relative time difference counted as a tie.
TIME_TIE = 0.10
#: Relative error difference counted as a tie against the (noise-free) one-light-per-pixel
#: reference.
REL_TIE = 0.02


def part_of(combo: dict, part: str = "envmap") -> dict | None:
    """The ``runs`` / ``floor`` / ``pareto`` of a scene against one reference."""
    return combo if part == "envmap" else combo.get(part)


def _mean(values: Sequence[float | None]) -> float | None:
    v = [x for x in values if x is not None and math.isfinite(x)]
    return sum(v) / len(v) if v else None


def floor_margin(metric: str, combos: Sequence[dict]) -> float:
    """The noise floor of ``metric`` as an error difference, averaged over scenes."""
    vals = []
    for c in combos:
        f = c.get("floor") or {}
        if f.get(metric) is not None:
            vals.append(abs(error_of(metric, f[metric]) - error_of(metric, _perfect(metric))))
    return _mean(vals) or 0.0


def _perfect(metric: str) -> float:
    return {"rmse": 0.0, "ssim": 1.0, "pu_ssim": 1.0, "E": 0.0, "E_norm": 0.0,
            "pu_psnr": math.inf}[metric]


def aggregate(summary: dict, sequence: str, budget: float = 1.0,
              part: str = "envmap") -> list[dict]:
    """Rows of one sequence at ``budget``: per method family, means over its scenes."""
    combos = [c for c in summary["combos"] if c["sequence"] == sequence and part_of(c, part)]
    fams: dict[str, list[dict]] = {}
    for c in combos:
        p = part_of(c, part)
        for r in p["runs"]:
            if budget_of(r["run"]) == budget:
                fams.setdefault(family(r), []).append(r)
        if p.get("floor"):
            fams.setdefault("reference2", []).append(p["floor"])
    rows = []
    for fam in sorted(fams, key=lambda f: ORDER.index(f) if f in ORDER else 99):
        rs = fams[fam]
        label = LABELS.get(fam, fam)
        if fam == "reference2" and part == "pixels":
            label = "one light per 2x2 pixels"
        row = {"family": fam, "label": label, "scenes": len(rs),
               "lights": _mean([r.get("lights") for r in rs]),
               "time_ms": _mean([r.get("time_ms") for r in rs]),
               "sample_ms": _mean([r.get("sample_ms") for r in rs]),
               "render_ms": _mean([r.get("render_ms") for r in rs])}
        for m, _ in TABLE_METRICS:
            row[m] = _mean([r.get(m) for r in rs])
        rows.append(row)
    tsp = next((r for r in rows if r["family"] == "tsp"), None)
    for r in rows:
        r["vs_tsp"] = "" if tsp is None or r is tsp or r["family"] == "reference2" else \
            verdict(tsp, r, combos, part)
    return rows


#: What :func:`outcomes` compares: key, title.
OUTCOME_KEYS = (("rmse", "RMSE"), ("pu_ssim", "PU-SSIM"), ("E", "E(t)"), ("time_ms", "time"))


def outcomes(tsp: dict, other: dict, combos: Sequence[dict],
             part: str = "envmap") -> dict[str, str]:
    """Per key of :data:`OUTCOME_KEYS`: ``"+"`` (tsp better by more than the floor; time: by
    more than :data:`TIME_TIE`), ``"-"`` (worse) or ``"="`` (a tie); missing values are left out.
    Against the one-light-per-pixel reference the margin is :data:`REL_TIE` of the larger error.
    """
    out = {}
    for m, _ in OUTCOME_KEYS[:3]:
        a, b = tsp.get(m), other.get(m)
        if a is None or b is None:
            continue
        ea, eb = error_of(m, a), error_of(m, b)
        d = eb - ea  # > 0: tsp's error is lower
        margin = floor_margin(m, combos) if part == "envmap" else \
            REL_TIE * max(abs(ea), abs(eb))
        out[m] = "+" if d > margin else "-" if d < -margin else "="
    a, b = tsp.get("time_ms"), other.get("time_ms")
    if a and b:
        rel = (b - a) / max(a, b)
        out["time_ms"] = "+" if rel > TIME_TIE else "-" if rel < -TIME_TIE else "="
    return out


def verdict(tsp: dict, other: dict, combos: Sequence[dict], part: str = "envmap") -> str:
    """``tsp``'s wins, losses and ties against ``other`` in words (see :func:`outcomes`)."""
    res = outcomes(tsp, other, combos, part)
    parts = []
    for sym, word in (("+", "wins"), ("-", "loses"), ("=", "ties")):
        keys = [title for k, title in OUTCOME_KEYS if res.get(k) == sym]
        if keys:
            parts.append(f"{word} " + ", ".join(keys))
    return "; ".join(parts)


def per_scene_matrix(summary: dict, budget: float = 1.0, part: str = "envmap") -> str:
    """Markdown: per method (rows) and scene (columns), :func:`outcomes` as ``R+ P- E= t-``
    (RMSE, PU-SSIM, E(t), time)."""
    combos = summary["combos"]
    fams: list[str] = []
    cells: dict[tuple[str, str], str] = {}
    for c in combos:
        p = part_of(c, part)
        if not p:
            continue
        runs = [r for r in p["runs"] if budget_of(r["run"]) == budget]
        tsp = next((r for r in runs if family(r) == "tsp"), None)
        if tsp is None:
            continue
        for r in runs:
            fam = family(r)
            if fam == "tsp":
                continue
            if fam not in fams:
                fams.append(fam)
            res = outcomes(tsp, r, [c], part)
            cells[(fam, c["combo"])] = " ".join(
                f"{short}{res.get(k, '?')}" for (k, _), short in zip(OUTCOME_KEYS, "RPEt",
                                                                    strict=True))
    fams.sort(key=lambda f: ORDER.index(f) if f in ORDER else 99)
    head = ["tsp vs", *[c["combo"] for c in combos]]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for fam in fams:
        lines.append("| " + " | ".join([LABELS.get(fam, fam)] + [
            cells.get((fam, c["combo"]), "") for c in combos]) + " |")
    return "\n".join(lines)


def win_counts(summary: dict, budget: float = 1.0, part: str = "envmap") -> str:
    """Markdown: per method, in how many scenes tsp wins / ties / loses each comparison."""
    counts: dict[str, dict[str, dict[str, int]]] = {}
    for c in summary["combos"]:
        p = part_of(c, part)
        if not p:
            continue
        runs = [r for r in p["runs"] if budget_of(r["run"]) == budget]
        tsp = next((r for r in runs if family(r) == "tsp"), None)
        if tsp is None:
            continue
        for r in runs:
            fam = family(r)
            if fam == "tsp":
                continue
            res = outcomes(tsp, r, [c], part)
            per = counts.setdefault(fam, {k: {"+": 0, "=": 0, "-": 0} for k, _ in OUTCOME_KEYS})
            for k, sym in res.items():
                per[k][sym] += 1
    head = ["tsp vs", *[t for _, t in OUTCOME_KEYS]]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for fam in sorted(counts, key=lambda f: ORDER.index(f) if f in ORDER else 99):
        cells = [f"{v['+']}+ {v['=']}= {v['-']}-" for k, _ in OUTCOME_KEYS
                 for v in [counts[fam][k]]]
        lines.append("| " + " | ".join([LABELS.get(fam, fam), *cells]) + " |")
    return "\n".join(lines)


#: Metrics of :func:`better_modes`.
MODE_METRICS = (("rmse", "RMSE"), ("pu_ssim", "PU-SSIM"), ("E", "E(t)"), ("E_norm", "E(t) / mean"))


def better_modes(summary: dict, sequence: str, budget: float = 1.0,
                 part: str = "envmap") -> str:
    """Markdown: per baseline, each metric at tsp's per-frame count (``frame``) and at a
    constant budget (``constant``, tsp's mean count), and which of the two is better.

    Baselines without a constant-budget run are left out.
    """
    rows = {r["family"]: r for r in aggregate(summary, sequence, budget, part)}
    head = ["baseline", *[f"{t}: frame / constant (better)" for _, t in MODE_METRICS]]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for fam, r in rows.items():
        c = rows.get(f"{fam}-const")
        if c is None:
            continue
        cells = [r["label"]]
        for m, _ in MODE_METRICS:
            a, b = r.get(m), c.get(m)
            if a is None or b is None:
                cells.append(f"{_f(a)} / {_f(b)}")
                continue
            better = "frame" if error_of(m, a) <= error_of(m, b) else "constant"
            cells.append(f"{_f(a)} / {_f(b)} ({better})")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def budget_table(summary: dict) -> str:
    """Markdown: per sequence and budget, the target count and what tsp and the baselines used."""
    cfg = summary["config"]
    seqs = list(dict.fromkeys(c["sequence"] for c in summary["combos"]))
    head = ["sequence", *[f"x{k:g}: target / tsp / baselines" for k in cfg["budgets"]]]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for s in seqs:
        combos = [c for c in summary["combos"] if c["sequence"] == s]
        base = _mean([r.get("lights") for c in combos for r in c["runs"]
                      if r["run"] == "tsp-lights-x1"])
        cells = [s]
        for k in cfg["budgets"]:
            tsp = _mean([r.get("lights") for c in combos for r in c["runs"]
                         if family(r) == "tsp" and budget_of(r["run"]) == k])
            other = _mean([r.get("lights") for c in combos for r in c["runs"]
                           if budget_of(r["run"]) == k and r.get("kind") == "lights"
                           and family(r) != "tsp"])
            target = k * base if base is not None else None
            cells.append(f"{_f(target, 1)} / {_f(tsp, 1)} / {_f(other, 1)}")
        lines.append("| " + " | ".join(cells) + " |")
    params = {}
    for c in summary["combos"]:
        for r in c["runs"]:
            if family(r) == "tsp" and r.get("params"):
                params[f"{c['sequence']} x{budget_of(r['run']):g}"] = r["params"]
    lines.append("")
    lines.append("tsp parameters above x1 (calibrated on the first frames): " + "; ".join(
        f"{k}: {', '.join(f'{a}={b}' for a, b in v.items())}" for k, v in params.items()))
    return "\n".join(lines)


def _f(v: float | None, digits: int = 4) -> str:
    if v is None or not math.isfinite(v):
        return "-"
    if abs(v) >= 100:
        return f"{v:.0f}"
    return f"{v:.{digits}g}" if abs(v) < 0.01 else f"{v:.{digits}f}"


def markdown_table(rows: Sequence[dict]) -> str:
    """A Markdown table of :func:`aggregate` rows."""
    head = ["method", "lights / spp", *[t for _, t in TABLE_METRICS], "time ms", "tsp vs it"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        cells = [r["label"], _f(r["lights"], 1)]
        cells += [_f(r[m]) for m, _ in TABLE_METRICS]
        floor = "(resolution step)" if r["label"].startswith("one light per 2x2") else "(floor)"
        cells += [f"{_f(r['time_ms'], 1)} ({_f(r['sample_ms'], 1)} + {_f(r['render_ms'], 1)})",
                  r["vs_tsp"] or (floor if r["family"] == "reference2" else "")]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def floor_rows(summary: dict) -> list[dict]:
    """Per scene: the floor's metrics, the smallest error of any run over the floor, and the
    one-light-per-pixel render against the continuous reference (the error every light set
    keeps however many lights it has) and against one light per 2 x 2 pixels."""
    out = []
    for c in summary["combos"]:
        f = c.get("floor") or {}
        row = {"combo": c["combo"], **{m: f.get(m) for m, _ in TABLE_METRICS}}
        ratios = []
        for m in ("rmse", "E"):
            fv = f.get(m)
            errs = [r[m] for r in c["runs"] if r.get(m) is not None]
            if fv and errs:
                ratios.append(min(errs) / fv)
        row["min_ratio"] = min(ratios) if ratios else None
        px = next((r for r in c["runs"] if r["run"] == "pixels"), {})
        row["pixels_rmse"], row["pixels_pu_ssim"] = px.get("rmse"), px.get("pu_ssim")
        p2 = ((c.get("pixels") or {}).get("floor")) or {}
        row["pixels2_rmse"], row["pixels2_pu_ssim"] = p2.get("rmse"), p2.get("pu_ssim")
        out.append(row)
    return out


def pareto_lines(summary: dict, part: str = "envmap") -> list[str]:
    """Per scene and error metric, the runs on the time-error Pareto front."""
    lines = []
    for c in summary["combos"]:
        p = part_of(c, part)
        if not p:
            continue
        parts = []
        for m, title in (("rmse", "RMSE"), ("pu_ssim", "PU-SSIM"), ("E", "E(t)")):
            parts.append(f"{title}: " + ", ".join(p["pareto"].get(m, [])))
        lines.append(f"- **{c['combo']}** — " + "; ".join(parts))
    return lines


#: The prose of ``results/README.md`` up to the floors' table (``$name`` fields from the
#: summary); :func:`write_readme` adds the tables after it.
README_HEAD = string.Template("""\
# Study results ($name)

Generated by the study itself (`mi_tspenv.studies.experiment`); every number below comes from \
`summary.json` / `summary.csv` / `frames.csv` in this folder. Open `dashboard.html` \
(self-contained) for every chart and picture. `frames.csv`, `dashboard.html` and \
`dashboard_videos/` are written by the command below but not kept in the repository (several \
MiB each): run it to get them.

## Command

```
$command
```

This invocation: $wall_min min on $cpus CPU cores ($date); the sampling and rendering of all \
frames (references included, as recorded in the frame JSONs; a rerun reuses the frames already \
rendered) took $frames_min min.

## Set-up

- Scenes (sequence on scene): $combos; $n_frames frames each, film $film, environment $env.
- Budgets: $budgets times the light count `tsp` chooses per frame (x1 is the paper's \
protocol). Baselines get that count, and (`constant budget` rows) that factor times tsp's mean \
count over the sequence on every frame; the better of the two modes is given per metric. \
`tsp` is capped at it below x1 and run with more superpixels / a lower merge threshold \
(calibrated on the first frames) above x1. `tsp` (strata mode) and `envmap` get as many light \
samples per pixel (`direct`, spp = budget).
- Light sets are rendered with `manylights` (every light, one shadow ray each). Every method \
shades the same points: camera rays through pixel centres (`mi_tspenv.report.pixelcentres`; \
with `mi.render`'s jittered film samples, two seeds of one light-set render at 4 spp differed \
by as much as the methods did).
- Time per frame = sampling (sampler step + emitter tables; for `envmap` its tables) + render, \
medians over the frames, measured while the study ran (a shared 2-core machine: timings are \
indicative to about 10-20 %).

## References and their floors

- **Continuous reference** (every method is compared with it): Mitsuba's `envmap` with \
`direct`, $ref_spp samples per pixel of the `$ref_sampler` sampler, seed $seed for every \
frame. Its noise floor is a second render with seed $seed2, compared with the first like a \
run: a difference between two methods smaller than it is a tie.
- **One light per pixel** (the paper's ground truth was 100,000 uniform light samples): \
`manylights` with one light per environment pixel ($env_pixels lights, exact pixel powers), \
deterministic. It is the limit of every light set as its count grows; compared with it, the \
light sets show their own sampling error without the error that all point-light sets share at \
this environment resolution. Its own resolution error: one light per 2 x 2 pixels against it \
(not a noise floor: a coarser light set, whose lights sit at other pixel centres).

The column *1 light/pixel vs continuous* is the error every point-light set keeps however many \
lights it has (lights at pixel centres against the continuous, bilinearly interpolated \
environment of Mitsuba's `envmap`). It is largest on glossy materials lit by small bright \
sources (the sun, the room's lamps): there the Monte Carlo `envmap` can beat every light set on \
RMSE against the continuous reference, and the comparison against one light per pixel \
separates the light sets' own sampling error from it.

| scene | floor RMSE | floor SSIM | floor PU-SSIM | floor E(t) | smallest run error / floor \
(RMSE, E) | 1 light/pixel vs continuous: RMSE, PU-SSIM | 1 light/2x2 vs 1/pixel: RMSE, PU-SSIM |
|---|---|---|---|---|---|---|---|""")
#: The two comparisons of ``README.md``: the reference part, its title, how tsp is judged.
README_PARTS = (
    ("envmap", "against the continuous reference",
     "Every method. `tsp vs it`: `wins` / `loses` a metric when tsp is better / worse by more "
     "than the reference's noise floor, else `ties`; time ties within 10 %."),
    ("pixels", "against one light per pixel (light sets only: the paper's protocol)",
     "`wins` / `loses` when tsp is better / worse by more than 2 % (this reference is "
     "noise-free), else `ties`; time ties within 10 %."))
#: The legend of the per-scene matrix.
MATRIX_LEGEND = ("R: RMSE, P: PU-SSIM, E: E(t), t: time per frame; `+` tsp better, `-` worse, "
                 "`=` a tie (margins as above).")
#: The ``Files`` section of ``README.md``.
README_FILES = """\
## Files

- `summary.json`: configuration, references, floors, per scene every run's means and the \
Pareto fronts (`pixels`: the light sets against one light per pixel).
- `summary.csv`: one row per scene, reference and run. `frames.csv`: one row per scene, \
reference, run and frame.
- `charts/`: per scene, SSIM / RMSE / PU-SSIM / E(t) per frame at x1 (`*_frames_*.svg`, the \
paper's Figures 7-9; `*_frames_pixels_*.svg`: the light sets against one light per pixel) and \
error against time (`*_pareto_*.svg`; `*_pareto_pixels_*.svg` against one light per pixel).
- `figures/`: per scene, the frames of every method side by side (`<scene>_frames.jpg`, \
Figures 4 and 6) and SSIM maps (`<scene>_ssim.jpg`, blue 1, red <= 0.5; Figure 5); per \
sequence, tsp's superpixels, merge, mapping and strata (`<sequence>_strata.jpg`, Figures 1-3) \
and every method's strata and lights (`<sequence>_method_strata.jpg`).
- `dashboard.html`: all of it on one page, with `dashboard_videos/` (each method at x1 beside \
the reference and their difference, H.264).
"""


def write_readme(summary: dict, path: str | Path) -> None:
    """``results/README.md``: :data:`README_HEAD` filled from the summary, then the floors and
    the tables, then :data:`README_FILES`."""
    cfg = summary["config"]
    ref = summary["reference"]
    seqs = list(dict.fromkeys(c["sequence"] for c in summary["combos"]))
    env_w, env_h = cfg["env_res"]
    head = README_HEAD.substitute(
        name=cfg["name"], command=summary.get("command") or "python scripts/experiment.py",
        wall_min=f"{summary['wall_s'] / 60:.1f}", cpus=summary["host"]["cpus"],
        date=time.strftime("%Y-%m-%d"), frames_min=f"{summary.get('frames_s', 0.0) / 60:.1f}",
        combos=", ".join(c["combo"] for c in summary["combos"]), n_frames=cfg["n_frames"],
        film=f"{cfg['film'][0]}x{cfg['film'][1]}", env=f"{env_w}x{env_h}",
        budgets=", ".join(f"x{k:g}" for k in cfg["budgets"]), ref_spp=ref["spp"],
        ref_sampler=ref["sampler"], seed=ref["seeds"][0], seed2=ref["seeds"][1],
        env_pixels=env_w * env_h)
    out = head.split("\n")
    for r in floor_rows(summary):
        out.append(f"| {r['combo']} | {_f(r['rmse'])} | {_f(r['ssim'])} | {_f(r['pu_ssim'])} | "
                   f"{_f(r['E'])} | {_f(r['min_ratio'], 3)} | {_f(r['pixels_rmse'])}, "
                   f"{_f(r['pixels_pu_ssim'])} | {_f(r['pixels2_rmse'])}, "
                   f"{_f(r['pixels2_pu_ssim'])} |")
    out += [""]
    for part, title, note in README_PARTS:
        out += [f"## Per sequence, budget x1, {title}", "", note, "",
                "Means over the sequence's scenes.", ""]
        for s in seqs:
            out += [f"### {s}", "", markdown_table(aggregate(summary, s, part=part)), ""]
            modes = better_modes(summary, s, part=part)
            if modes.count("\n") > 1:
                out += [f"Each baseline at tsp's per-frame count and at a constant budget "
                        f"({s}):", "", modes, ""]
        out += [f"### tsp against each method, per scene ({title})", "", MATRIX_LEGEND, "",
                per_scene_matrix(summary, part=part), "",
                "In how many scenes:", "", win_counts(summary, part=part), ""]
    out += ["## Light counts at each budget (means over frames and scenes)", "",
            budget_table(summary), ""]
    out += ["## Speed against accuracy: runs on the Pareto front (time per frame vs error)",
            "", "Against the continuous reference:", ""] + pareto_lines(summary)
    out += ["", "Light sets against one light per pixel:", ""] + pareto_lines(summary, "pixels")
    out += [""]
    from ..fileio import atomic_write_bytes

    atomic_write_bytes(Path(path), ("\n".join(out) + "\n" + README_FILES).encode())
