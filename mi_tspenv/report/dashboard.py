"""The dashboard: one self-contained HTML page of a study's results.

Everything is inline: the charts are SVG drawn by matplotlib from ``frames.csv`` and
``summary.json`` (:mod:`~mi_tspenv.report.charts`), the pictures are PNG files of
``figures/`` embedded as ``data:`` URLs, the style is one ``<style>`` element, and there is
no script. The page loads nothing from the network. The one exception to "inline": the
side-by-side videos (run | reference | difference, H.264, :mod:`~mi_tspenv.report.videos`)
are files in ``<page>_videos/`` beside the page, which it names by relative paths (a study's
videos at x1, an evaluation's of every run), made from the render folders that
``summary.json`` names, when they are there.
"""

from __future__ import annotations

import base64
import re
import time
from collections.abc import Sequence
from html import escape
from pathlib import Path
from urllib.parse import quote

from ..fileio import atomic_write_bytes
from . import charts, tables
from .coherence_section import coherence_section
from .evaluate import read_csv, read_json

CSS = """
body { font-family: Helvetica, Arial, sans-serif; margin: 18px 28px; color: #222;
       background: #fafafa; }
h1 { font-size: 22px; margin-bottom: 4px; }
h2 { font-size: 18px; border-bottom: 2px solid #ddd; padding-bottom: 3px; margin-top: 28px; }
h3 { font-size: 15px; margin: 16px 0 6px; }
table { border-collapse: collapse; font-size: 12px; margin: 6px 0 12px; background: #fff; }
th, td { border: 1px solid #ccc; padding: 3px 7px; text-align: right; }
th { background: #eee; }
td.l, th.l { text-align: left; }
tr.tsp td { background: #fdecec; }
tr.floor td { color: #666; font-style: italic; }
td.front { font-weight: bold; }
.charts { display: flex; flex-wrap: wrap; gap: 10px; }
.charts svg { border: 1px solid #ddd; background: #fff; }
img.fig { border: 1px solid #ddd; background: #fff; image-rendering: pixelated;
          max-width: 100%; height: auto; }
.note { color: #555; font-size: 12px; max-width: 1100px; }
nav a { margin-right: 10px; }
.videos { display: flex; flex-wrap: wrap; gap: 10px; }
.videos figure { margin: 0; font-size: 12px; }
.videos video { border: 1px solid #ddd; background: #000; image-rendering: pixelated; }
"""


def _data_url(path: Path) -> str:
    kind = "jpeg" if path.suffix.lower() in (".jpg", ".jpeg") else "png"
    return f"data:image/{kind};base64," + base64.b64encode(path.read_bytes()).decode("ascii")


def inline_svgs(svgs: dict[str, str], prefix: str = "c") -> dict[str, str]:
    """The charts made fit to share one page: every ``id`` (and every reference to one) of
    the ``i``-th chart gets the prefix ``<prefix><i>-``, so no chart uses another's
    definitions (charts inlined by separate calls need separate prefixes)."""
    out = {}
    for i, (name, svg) in enumerate(svgs.items()):
        p = f"{prefix}{i}-"
        svg = re.sub(r'\bid="', f'id="{p}', svg)
        svg = svg.replace('href="#', f'href="#{p}').replace("url(#", f"url(#{p}")
        out[name] = svg
    return out


def image_size(path: Path) -> tuple[int, int]:
    """``(width, height)`` of a PNG or JPEG file."""
    import cv2
    import numpy as np

    img = cv2.imdecode(np.frombuffer(path.read_bytes(), np.uint8), cv2.IMREAD_COLOR)
    if img is None:
        raise ValueError(f"{path}: not an image")
    return int(img.shape[1]), int(img.shape[0])


#: Captions of the pictures, by the end of their file names (longest first).
CAPTIONS = {
    "method_strata": "Strata and lights of every method at x1 (same for every scene of the "
                     "sequence)",
    "frames": "Frames side by side at x1 (Figures 4, 6)",
    "ssim": "SSIM maps against the reference at x1 (Figure 5): blue 1, red <= 0.5",
    "strata": "tsp: superpixels, merge, mapping from the previous frame, strata (Figures 1-3; "
              "same for every scene of the sequence)",
}


def _f(v, digits: int = 4) -> str:
    return tables._f(v if isinstance(v, (int, float)) else None, digits)


def _summary_table(rows: list[dict]) -> str:
    head = ["method", "lights / spp", *[t for _, t in tables.TABLE_METRICS], "time ms",
            "sample ms", "render ms", "tsp vs it"]
    out = ["<table><tr>" + "".join(f'<th class="l">{h}</th>' if i in (0, len(head) - 1)
                                   else f"<th>{h}</th>" for i, h in enumerate(head)) + "</tr>"]
    for r in rows:
        cls = ' class="tsp"' if r["family"] == "tsp" else \
            ' class="floor"' if r["family"] == "reference2" else ""
        cells = [f'<td class="l">{escape(r["label"])}</td>', f"<td>{_f(r['lights'], 1)}</td>"]
        cells += [f"<td>{_f(r[m])}</td>" for m, _ in tables.TABLE_METRICS]
        cells += [f"<td>{_f(r[k], 1)}</td>" for k in ("time_ms", "sample_ms", "render_ms")]
        floor = "resolution step" if r["label"].startswith("one light per 2x2") else \
            "noise floor"
        verdict = r["vs_tsp"] or (floor if r["family"] == "reference2" else "")
        cells.append(f'<td class="l">{escape(verdict)}</td>')
        out.append(f"<tr{cls}>" + "".join(cells) + "</tr>")
    out.append("</table>")
    return "\n".join(out)


def _runs_table(combo: dict) -> str:
    cols = ["run", "lights", "rmse", "ssim", "pu_psnr", "pu_ssim", "E", "sample_ms",
            "render_ms", "time_ms"]
    front = {n for names in combo["pareto"].values() for n in names}
    out = ["<table><tr>" + "".join(f'<th class="l">{c}</th>' if c == "run" else f"<th>{c}</th>"
                                   for c in cols) + "</tr>"]
    entries = list(combo["runs"]) + ([combo["floor"]] if combo.get("floor") else [])
    for r in entries:
        cls = ' class="floor"' if r["run"] == "reference2" else \
            ' class="tsp"' if charts.family(r) == "tsp" else ""
        name = escape(r["run"]) + (" *" if r["run"] in front else "")
        cells = [f'<td class="l{" front" if r["run"] in front else ""}">{name}</td>']
        cells += [f"<td>{_f(r.get(c), 1 if c.endswith('ms') or c == 'lights' else 4)}</td>"
                  for c in cols[1:]]
        out.append(f"<tr{cls}>" + "".join(cells) + "</tr>")
    out.append("</table>")
    return "\n".join(out)


def video_dir(out: str | Path) -> Path:
    """The folder of a page's videos: ``<stem>_videos`` beside the page ``out``."""
    out = Path(out)
    return out.parent / f"{out.stem}_videos"


def _videos(entries: Sequence[tuple[str, str, str | None]], ref_dir: str | None, out: Path,
            prefix: str = "") -> list[str]:
    """The ``<video>`` elements of runs against their reference, writing the videos.

    ``entries`` are ``(name, label, run folder)``; a run whose folder (or the reference's) is
    not found gets a line saying so instead of a video.
    """
    from .videos import safe_name, side_by_side

    if not entries:
        return []
    folder = video_dir(out)
    h = ['<div class="videos">']
    missing = []
    cache: dict = {}
    for name, label, run_dir in entries:
        if not (run_dir and ref_dir and Path(run_dir).is_dir() and Path(ref_dir).is_dir()):
            missing.append(label)
            continue
        file = folder / f"{safe_name(prefix + name)}.mp4"
        try:
            v = side_by_side(run_dir, ref_dir, file, label, ref_cache=cache)
        except FileNotFoundError:
            v = None
        if v is None:
            missing.append(label)
            continue
        src = f"{quote(folder.name)}/{quote(file.name)}"
        h.append(f'<figure><video controls loop muted playsinline preload="metadata" '
                 f'width="{v["width"]}" height="{v["height"]}" src="{escape(src)}"></video>'
                 f"<figcaption>{escape(label)}: {v['frames']} frames</figcaption></figure>")
    h.append("</div>")
    if missing:
        h.append(f'<p class="note">No video of {escape(", ".join(missing))}: the render '
                 f"folders (or the reference's, {escape(str(ref_dir))}) are not here.</p>")
    return h


def check_results(results: str | Path) -> Path:
    """``results`` as a folder with the two files a page is made of.

    Raises
    ------
    FileNotFoundError
        When ``summary.json`` or ``frames.csv`` is missing.
    """
    results = Path(results)
    for name in ("summary.json", "frames.csv"):
        if not (results / name).is_file():
            raise FileNotFoundError(f"--results: {results / name}: no such file (run "
                                    "scripts/experiment.py or scripts/evaluate.py first)")
    return results


def build_dashboard(results: str | Path, out: str | Path) -> Path:
    """Write the dashboard of a results folder.

    Parameters
    ----------
    results
        A study's results folder (``summary.json``, ``frames.csv``, ``figures/``) or
        ``evaluate``'s output folder (``summary.json``, ``frames.csv``): its runs get the
        per-frame and speed-accuracy charts and the table. A study's page also gets the
        coherence section where the folder holds the coherence and flicker studies' files
        (:mod:`~mi_tspenv.report.coherence_section`).
    out
        The HTML file to write; the videos go to :func:`video_dir` of it.

    Returns
    -------
    Path
        ``out``.

    Raises
    ------
    FileNotFoundError
        When ``summary.json`` or ``frames.csv`` is missing.
    ValueError
        When ``summary.json`` is neither kind of summary.
    """
    results = check_results(results)
    summary = read_json(results / "summary.json")
    rows = read_csv(results / "frames.csv")
    if "combos" not in summary:
        if not isinstance(summary.get("runs"), list):
            raise ValueError(f"--results: {results / 'summary.json'}: neither a study's "
                             "summary (combos) nor evaluate's (runs)")
        return _write(out, _runs_page(summary, rows, results, Path(out)))
    svgs = inline_svgs(charts.study_charts(summary, rows))
    coherence = coherence_section(results, lambda c: inline_svgs(c, prefix="k"))
    cfg = summary["config"]
    ref = summary["reference"]
    seqs = list(dict.fromkeys(c["sequence"] for c in summary["combos"]))
    h = ["<!DOCTYPE html>", '<html lang="en"><head><meta charset="utf-8">',
         f"<title>mi-tspenv study: {escape(cfg['name'])}</title>",
         f"<style>{CSS}</style></head><body>",
         "<h1>mi-tspenv: temporally coherent environment sequence sampling — study "
         f"<em>{escape(cfg['name'])}</em></h1>",
         f'<p class="note">{len(summary["combos"])} scenes, {cfg["n_frames"]} frames each, '
         f'film {cfg["film"][0]}x{cfg["film"][1]}, environment {cfg["env_res"][0]}x'
         f'{cfg["env_res"][1]}, budgets {", ".join(f"x{k:g}" for k in cfg["budgets"])} of '
         f"tsp's own light count. Reference: envmap + direct, {ref['spp']} spp "
         f"({escape(ref['sampler'])}), seed {ref['seeds'][0]}; noise floor from a second seed "
         f"{ref['seeds'][1]}. Camera rays through pixel centres for every run. Wall time "
         f"{summary.get('wall_s', 0) / 60:.1f} min. Command: "
         f"<code>{escape(summary.get('command') or '')}</code>. Built "
         f"{time.strftime('%Y-%m-%d %H:%M')}.</p>",
         "<nav>" + "".join(f'<a href="#{escape(c["combo"])}">{escape(c["combo"])}</a>'
                           for c in summary["combos"])
         + ('<a href="#coherence">coherence</a>' if coherence else "") + "</nav>",
         "<h2>Summary per sequence: budget x1, against the continuous reference (means over "
         "scenes)</h2>",
         '<p class="note">tsp vs it: a metric is a win of tsp (lights mode) when tsp is better '
         "by more than the reference's noise floor, a loss when worse by more, else a tie; "
         "time ties within 10 %.</p>"]
    for s in seqs:
        h += [f"<h3>{escape(s)}</h3>", _summary_table(tables.aggregate(summary, s))]
    if any(c.get("pixels") for c in summary["combos"]):
        h += ["<h2>Summary per sequence: budget x1, light sets against one light per pixel "
              "(the paper's protocol)</h2>",
              '<p class="note">One light per environment pixel, rendered like the light sets: '
              "the limit of every light set as its count grows (the paper's ground truth was "
              "100,000 uniform light samples). Noise-free, so a difference within 2 % is a "
              "tie.</p>"]
        for s in seqs:
            h += [f"<h3>{escape(s)}</h3>",
                  _summary_table(tables.aggregate(summary, s, part="pixels"))]
    h.append("<h2>References and their floors</h2><table><tr><th class='l'>scene</th>"
             "<th>floor RMSE</th><th>floor SSIM</th><th>floor PU-SSIM</th><th>floor E(t)</th>"
             "<th>smallest run error / floor</th><th>1 light/pixel vs continuous: RMSE</th>"
             "<th>PU-SSIM</th><th>1 light/2x2 vs 1/pixel: RMSE</th><th>PU-SSIM</th></tr>")
    for r in tables.floor_rows(summary):
        h.append(f"<tr><td class='l'>{escape(r['combo'])}</td>" + "".join(
            f"<td>{_f(r[m])}</td>" for m in ("rmse", "ssim", "pu_ssim", "E"))
                 + f"<td>{_f(r['min_ratio'], 3)}</td>" + "".join(
            f"<td>{_f(r[m])}</td>" for m in ("pixels_rmse", "pixels_pu_ssim", "pixels2_rmse",
                                             "pixels2_pu_ssim")) + "</tr>")
    h.append("</table>")
    h += coherence
    figures = summary.get("figures", {})
    for c in summary["combos"]:
        name = c["combo"]
        h += [f'<h2 id="{escape(name)}">{escape(name)}</h2>',
              "<h3>Speed against accuracy (one point per method and budget, labelled with the "
              "budget; circled: Pareto front; dotted: noise floor; times per frame at "
              f"{charts.REALISTIC_FILM[0]}x{charts.REALISTIC_FILM[1]}: the render time measured "
              f"at {cfg['film'][0]}x{cfg['film'][1]} scaled by the pixel count past the fixed "
              "cost of a render call)</h3>",
              '<div class="charts">']
        h += [svgs[f"{name}_pareto_{m}"] for m in ("rmse", "pu_ssim", "E")]
        if f"{name}_pareto_pixels_rmse" in svgs:
            h += ["</div>", "<h3>Light sets against one light per pixel</h3>",
                  '<div class="charts">']
            h += [svgs[f"{name}_pareto_pixels_{m}"] for m in ("rmse", "pu_ssim", "E")]
        h += ["</div>", "<h3>Per frame at x1, against the continuous reference (the paper's "
              "Figures 7-9)</h3>",
              '<div class="charts">']
        h += [svgs[f"{name}_frames_{m}"] for m in ("ssim", "rmse", "pu_ssim", "E")]
        if f"{name}_frames_pixels_E" in svgs:
            h += ["</div>", "<h3>Per frame at x1, light sets against one light per pixel (the "
                  "paper's protocol for Figures 7-9)</h3>", '<div class="charts">']
            h += [svgs[f"{name}_frames_pixels_{m}"] for m in ("ssim", "rmse", "pu_ssim", "E")]
        h += ["</div>", "<h3>Every run (* on a Pareto front)</h3>", _runs_table(c)]
        x1 = [r for r in c["runs"] if charts.budget_of(r["run"]) == 1.0
              and not charts.family(r).endswith("-const")]
        x1.sort(key=lambda r: charts.ORDER.index(charts.family(r))
                if charts.family(r) in charts.ORDER else len(charts.ORDER))
        if x1:
            h += ["<h3>Videos at x1: method | reference | difference (played in a loop; the "
                  "difference in luminance, black where equal)</h3>"]
            h += _videos([(r["run"], charts.LABELS.get(charts.family(r), r["run"]),
                           r.get("dir")) for r in x1], c["reference"].get("dir"), Path(out),
                         prefix=f"{name}_")
        for rel in figures.get(name, []):
            p = results / rel
            if not p.is_file():
                continue
            kind = next((k for k in CAPTIONS if p.stem.endswith("_" + k)), p.stem)
            w, ht = image_size(p)
            zoom = 2 if w <= 900 else 1  # the pictures are at the film's own size
            h += [f"<h3>{escape(CAPTIONS.get(kind, kind))}</h3>",
                  f'<img class="fig" alt="{escape(p.stem)}" width="{zoom * w}" '
                  f'style="aspect-ratio: {w} / {ht}" src="{_data_url(p)}">']
    h.append("</body></html>")
    return _write(out, h)


def _write(out: str | Path, lines: list[str]) -> Path:
    """Write the page's lines to ``out`` atomically."""
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(out, "\n".join(lines).encode())
    return out


def _runs_page(summary: dict, rows: list[dict], results: Path, out: Path) -> list[str]:
    """The page of ``evaluate``'s output: a user's own runs against one reference (per-frame
    charts, speed against accuracy, every run's table)."""
    svgs = inline_svgs(charts.runs_charts(summary, rows))
    ref = summary.get("reference") or {}
    floor = " Noise floor: a second reference (reference2 in the table)." \
        if summary.get("floor") else ""
    h = ["<!DOCTYPE html>", '<html lang="en"><head><meta charset="utf-8">',
         f"<title>mi-tspenv runs: {escape(results.name)}</title>",
         f"<style>{CSS}</style></head><body>",
         f"<h1>mi-tspenv: runs against a reference — <em>{escape(results.name)}</em></h1>",
         f'<p class="note">{len(summary["runs"])} run(s) against the reference '
         f"<code>{escape(str(ref.get('dir', '')))}</code> ({ref.get('frames', '?')} frames), "
         f"as compared by evaluate.{floor} Built {time.strftime('%Y-%m-%d %H:%M')}.</p>",
         "<h2>Per frame, against the reference</h2>", '<div class="charts">']
    h += [svgs[f"frames_{m}"] for m in ("ssim", "rmse", "pu_ssim", "E")]
    h += ["</div>", "<h2>Speed against accuracy (one point per run, labelled with its budget; "
          "circled: Pareto front; dotted: noise floor; times as measured)</h2>",
          '<div class="charts">']
    h += [svgs[f"pareto_{m}"] for m in ("rmse", "pu_ssim", "E")]
    h += ["</div>", "<h2>Every run (* on a Pareto front)</h2>", _runs_table(summary),
          "<h2>Videos: run | reference | difference (played in a loop; the difference in "
          "luminance, black where equal)</h2>"]
    h += _videos([(r["run"], r["run"], r.get("dir")) for r in summary["runs"]],
                 ref.get("dir"), out)
    h.append("</body></html>")
    return h
