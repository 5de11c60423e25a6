"""The dashboard's coherence section: does ``tsp`` flicker least, and where its flicker comes
from, before the flicker remedies and after.

It is made from the files the two flicker studies write into a results folder, where they are
(the study's dashboard lives in ``results/`` beside them):

- ``coherence.json`` and ``charts/coherence_<case>_<reference>.svg``
  (:mod:`mi_tspenv.studies.coherence_study`): the targets, rendered, against both references,
  and E(t) frame by frame;
- ``flicker.csv`` and ``charts/flicker_<case>.svg`` (:mod:`mi_tspenv.studies.flicker`): each
  run's E(t) on the diffuse probe split into its sources (lights born or retired, kept lights
  moving, strata gaining or losing pixels, the map's own change), frame by frame, for ``tsp``
  before the flicker remedies (``tsp-before``), with them (``tsp``) and as the paper has it.

Only data files are read (JSON, CSV, SVG), never the studies' code: this is the report layer.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from html import escape
from pathlib import Path

from .charts import LABELS
from .evaluate import read_csv, read_json

#: The runs of the flicker breakdown shown, and their names in the table.
BREAKDOWN_RUNS = {"tsp-before": "tsp before the remedies", "tsp": "tsp",
                  "tsp-paper": "tsp (paper)"}
#: The target metrics of the coherence study, in the table's order, and their headings.
TARGET_METRICS = {"E": "E(t)", "E_norm": "E(t) / mean", "rmse": "RMSE"}


def _charts(results: Path, names: Sequence[str]) -> dict[str, str]:
    """The SVG text of ``charts/<name>.svg`` of ``results`` for each of ``names`` that is
    there, by name."""
    return {n: (results / "charts" / f"{n}.svg").read_text() for n in names
            if (results / "charts" / f"{n}.svg").is_file()}


def _num(v) -> str:
    return "-" if v is None or (isinstance(v, float) and not math.isfinite(v)) else f"{v:.4g}"


def targets_rows(targets: Sequence[dict]) -> list[str]:
    """HTML table of the coherence study's targets: one row per case and reference, each
    metric's ``tsp / best rival (rival, mode)`` and its verdict."""
    by = {}
    for t in targets:
        by.setdefault((t["case"], t["reference"]), {})[t["metric"]] = t
    out = ["<table><tr><th class='l'>case</th><th class='l'>reference</th>"
           + "".join(f"<th class='l'>{h}: tsp / best rival</th>"
                     for h in TARGET_METRICS.values()) + "</tr>"]
    for (case, ref), metrics in by.items():
        cells = [f"<td class='l'>{escape(case)}</td>", f"<td class='l'>{escape(ref)}</td>"]
        for m in TARGET_METRICS:
            t = metrics.get(m)
            if t is None:
                cells.append("<td class='l'>-</td>")
                continue
            verdict = "-" if t["met"] is None else "<b>met</b>" if t["met"] else "missed"
            rival = escape(LABELS.get(t["rival"], str(t["rival"])))
            cells.append(f"<td class='l'>{_num(t['tsp'])} / {_num(t['rival_value'])} "
                         f"({rival}, {escape(str(t['rival_mode']))}): {verdict}</td>")
        out.append("<tr>" + "".join(cells) + "</tr>")
    out.append("</table>")
    return out


def breakdown_rows(rows: Sequence[dict]) -> list[str]:
    """HTML table of the flicker study's sources: per case and run of :data:`BREAKDOWN_RUNS`
    (the point-light rows of ``flicker.csv``), the means over its frames of E(t), of each
    source's share of it (``share_<source>`` columns; they add up to E(t)) and of the light
    count."""
    sources = [k[len("share_"):] for k in (rows[0] if rows else {}) if k.startswith("share_")]
    groups: dict[tuple[str, str], list[dict]] = {}
    for r in rows:
        if r["run"] in BREAKDOWN_RUNS:
            groups.setdefault((str(r["case"]), r["run"]), []).append(r)
    out = ["<table><tr><th class='l'>case</th><th class='l'>run</th><th>E(t)</th>"
           + "".join(f"<th>{escape(s)}</th>" for s in sources) + "<th>lights</th></tr>"]
    cases = list(dict.fromkeys(str(r["case"]) for r in rows))
    runs = list(BREAKDOWN_RUNS)
    for case, run in sorted(groups, key=lambda k: (cases.index(k[0]), runs.index(k[1]))):
        g = groups[case, run]
        mean = {k: sum(float(r[k]) for r in g) / len(g)
                for k in ("E", "n", *(f"share_{s}" for s in sources))}
        cls = ' class="tsp"' if run == "tsp" else ""
        out.append(f"<tr{cls}><td class='l'>{escape(case)}</td><td class='l'>"
                   f"{escape(BREAKDOWN_RUNS[run])}</td><td>{_num(mean['E'])}</td>"
                   + "".join(f"<td>{_num(mean[f'share_{s}'])}</td>" for s in sources)
                   + f"<td>{mean['n']:.1f}</td></tr>")
    out.append("</table>")
    return out


def coherence_section(results: Path,
                      inline: Callable[[dict[str, str]], dict[str, str]]) -> list[str]:
    """The section's HTML lines (none when ``results`` has neither study's files).

    Parameters
    ----------
    results
        The results folder; each study's files are read once.
    inline
        Makes the section's charts (SVG text by file stem: the coherence study's
        ``charts/coherence_<case>_<reference>.svg`` in the order of its cases, then the flicker
        study's ``charts/flicker_<case>.svg`` in the order of its) fit to share the page
        (:func:`~mi_tspenv.report.dashboard.inline_svgs`).

    Raises
    ------
    ValueError
        When ``coherence.json`` is not JSON (one line naming it).
    """
    path = results / "coherence.json"
    summary = read_json(path) if path.is_file() else None
    path = results / "flicker.csv"
    flicker = read_csv(path) if path.is_file() else None
    if summary is None and flicker is None:
        return []
    targets = [] if summary is None else summary.get("targets", [])
    coherence = [f"coherence_{c}_{r}" for c, r in
                 dict.fromkeys((t["case"], t["reference"]) for t in targets)]
    probe = [f"flicker_{c}" for c in dict.fromkeys(str(r["case"]) for r in flicker or [])]
    svgs = inline(_charts(results, coherence + probe))
    h = ['<h2 id="coherence">Coherence: flicker on a fair comparison</h2>']
    if summary is not None:
        met = [t for t in targets if t.get("met") is not None]
        h += ["<h3>Flicker and accuracy on a fair comparison (rendered; COHERENCE.md)</h3>",
              f'<p class="note">tsp against q2-tree and STS (E(t), each in its better budget '
              f"mode: tsp's count of each frame or its mean) and against every baseline "
              f"(RMSE), on the light sets rendered against Mitsuba's envmap and against one "
              f"light per pixel. Met: {sum(1 for t in met if t['met'])} of {len(met)}. "
              f"Command: <code>{escape(summary.get('command') or '')}</code>.</p>",
              *targets_rows(targets),
              "<h3>E(t) per frame, rendered</h3>", '<div class="charts">',
              *[svgs[n] for n in coherence if n in svgs], "</div>"]
    if flicker is not None:
        h += ["<h3>Where tsp's flicker comes from, before the flicker remedies and after "
              "(the diffuse probe; FLICKER.md)</h3>",
              '<p class="note">Means over the frames of E(t) against one light per pixel on '
              "a closed-form diffuse scene with shadows, and each source's share of it (the "
              "shares add up to E(t); negative: it cancels another). churn: lights born or "
              "retired; direction: kept lights moving; boundary: power a kept light gained or "
              "lost with its stratum's pixels; representation: the rest, the map's own "
              "change.</p>",
              *breakdown_rows(flicker),
              "<h3>E(t) per frame on the probe</h3>", '<div class="charts">',
              *[svgs[n] for n in probe if n in svgs], "</div>"]
    return h
