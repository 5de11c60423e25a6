"""The charts (matplotlib, SVG with its text kept as text): what each one shows."""

from __future__ import annotations

import math
import re
from html import unescape

import pytest

from mi_tspenv.report import charts


def texts(svg: str) -> list[str]:
    """Every ``<text>`` of an SVG, unescaped."""
    return [unescape(t) for t in re.findall(r"<text\b[^>]*>([^<]*)</text>", svg)]


def test_family_and_budget():
    assert charts.family("tsp-lights-x0.5") == "tsp"
    assert charts.family("tsp-strata-x2") == "tsp-strata"
    assert charts.family("envmap-frame-x1") == "envmap-frame"
    assert charts.family("q2tree-lights-x4") == "q2tree"
    assert charts.family("sis-lights-const-x1") == "sis-const"
    assert charts.budget_of("sis-lights-x0.5") == 0.5 and charts.budget_of("reference") is None


def test_line_chart_lines_gaps_emphasis_and_text():
    series = [{"name": "tsp <lights>", "colour": "#d62728", "xs": [0, 1, 2, 3],
               "ys": [1.0, float("nan"), 2.0, 3.0], "emphasis": True},
              {"name": "q2-tree", "colour": "#8c564b", "xs": [0, 1, 2, 3],
               "ys": [2.0, 2.5, -1.0, 2.0], "dashed": True}]
    fig = charts.line_figure(series, "E(t) per frame", "frame", "E(t)", log_y=True)
    ax = fig.axes[0]
    assert ax.get_yscale() == "log"
    lines = {ln.get_label(): ln for ln in ax.get_lines()}
    tsp, q2 = lines["tsp <lights>"], lines["q2-tree"]
    assert tsp.get_color() == "#d62728" and q2.get_linestyle() == "--"
    assert tsp.get_linewidth() > q2.get_linewidth() and tsp.get_zorder() > q2.get_zorder()
    # NaN stays a gap; a value <= 0 on a log axis becomes one
    assert math.isnan(tsp.get_ydata()[1]) and math.isnan(q2.get_ydata()[2])
    svg = charts.line_chart(series, "E(t) per frame", "frame", "E(t)", log_y=True)
    assert svg.startswith("<svg") and svg.rstrip().endswith("</svg>")
    words = texts(svg)
    for w in ("E(t) per frame", "frame", "E(t)", "tsp <lights>", "q2-tree"):
        assert w in words, w
    assert "tsp &lt;lights&gt;" in svg and "<lights>" not in svg
    assert svg == charts.line_chart(series, "E(t) per frame", "frame", "E(t)", log_y=True)


def test_scatter_chart_budget_labels_front_floor_and_emphasis():
    groups = [{"name": "tsp (lights)", "colour": "#d62728", "emphasis": True,
               "points": [(10.0, 0.05, "x0.5"), (20.0, 0.03, "x1"), (40.0, 0.02, "x2")]},
              {"name": "median cut", "colour": "#2ca02c",
               "points": [(8.0, 0.08, "x0.5"), (16.0, 0.06, "x1"), (0.0, 0.01, "x9")]}]
    front = [(8.0, 0.08), (10.0, 0.05), (20.0, 0.03), (40.0, 0.02)]
    fig = charts.scatter_figure(groups, front, "RMSE vs time", "ms", "RMSE", floor=0.004)
    ax = fig.axes[0]
    assert ax.get_xscale() == ax.get_yscale() == "log"
    lines = {ln.get_label(): ln for ln in ax.get_lines()}
    assert lines["tsp (lights)"].get_marker() == "*"
    assert lines["tsp (lights)"].get_markersize() > lines["median cut"].get_markersize()
    # the point at time 0 cannot sit on a log axis: left out, and so is its label
    assert list(lines["median cut"].get_xdata()) == [8.0, 16.0]
    labels = [(a.get_text(), a.xy) for a in ax.texts]
    assert sorted(labels) == sorted([("x0.5", (10.0, 0.05)), ("x1", (20.0, 0.03)),
                                     ("x2", (40.0, 0.02)), ("x0.5", (8.0, 0.08)),
                                     ("x1", (16.0, 0.06))])
    bold = {a.get_text() for a in ax.texts if a.get_fontweight() == "bold"}
    assert bold == {"x0.5", "x1", "x2"} and [a for a in ax.texts if a.xy == (8.0, 0.08)][
        0].get_fontweight() == "normal"
    # the front: a staircase through its points; the floor: a horizontal line
    stair = lines["Pareto front"]
    assert list(stair.get_xdata()) == [p[0] for p in front]
    assert list(lines["noise floor"].get_ydata()) == [0.004, 0.004]
    svg = charts.scatter_chart(groups, front, "RMSE vs time", "ms", "RMSE", floor=0.004)
    words = texts(svg)
    assert words.count("x0.5") == 2 and words.count("x1") == 2 and "x2" in words
    for w in ("RMSE vs time", "Pareto front", "noise floor", "tsp (lights)", "median cut"):
        assert w in words, w
    assert "x9" not in words


def _run(name: str, rmse: float, sample_ms: float, render_ms: float) -> dict:
    return {"run": name, "rmse": rmse, "pu_ssim": 1 - rmse, "E": rmse / 10,
            "sample_ms": sample_ms, "render_ms": render_ms, "time_ms": sample_ms + render_ms}


def test_study_pareto_times_at_the_realistic_film():
    """A study rendered at 64x64: each point's time is its sampling plus its render time
    times 1280*720 / (64*64); the labels are the budgets; the front is of those times."""
    runs = [_run("tsp-lights-x1", 0.03, 10.0, 2.0), _run("tsp-lights-x2", 0.02, 12.0, 4.0),
            _run("mediancut-lights-x1", 0.04, 1.0, 2.0),
            _run("envmap-fixed-x1", 0.05, 0.1, 1.0)]
    scale = charts.film_scale((64, 64))
    assert scale == pytest.approx(1280 * 720 / 4096)
    groups, front = charts.pareto_groups(runs, "rmse", scale)
    by_name = {g["name"]: g for g in groups}
    tsp = by_name[charts.LABELS["tsp"]]
    assert tsp["emphasis"] and not by_name[charts.LABELS["mediancut"]]["emphasis"]
    assert [p[2] for p in tsp["points"]] == ["x1", "x2"]
    assert tsp["points"][0][:2] == pytest.approx((10.0 + 2.0 * scale, 0.03))
    # at 64x64 median cut (3 ms) beats tsp x1 (12 ms) on time; at 1280x720 the render
    # dominates and envmap (0.1 + 225 ms) is fastest, then median cut, then tsp
    assert [x for x, _ in front] == pytest.approx(
        [0.1 + scale, 1.0 + 2.0 * scale, 10.0 + 2.0 * scale, 12.0 + 4.0 * scale])
    summary = {"config": {"film": [64, 64]},
               "combos": [{"combo": "flame-spheres", "runs": runs, "floor": {"rmse": 0.001},
                           "pareto": {}}]}
    rows = [{"combo": "flame-spheres", "reference": "envmap", "run": r["run"], "frame": t,
             "ssim": 0.9, "rmse": r["rmse"] * (1 + t), "pu_ssim": 0.9, "E": 0.01}
            for r in runs for t in range(3)]
    out = charts.study_charts(summary, rows)
    assert sorted(out) == sorted([f"flame-spheres_frames_{m}" for m in
                                  ("ssim", "rmse", "pu_ssim", "E")]
                                 + [f"flame-spheres_pareto_{m}" for m in ("rmse", "pu_ssim", "E")])
    words = texts(out["flame-spheres_pareto_rmse"])
    assert any("1280x720" in w and "64x64" in w for w in words)
    assert words.count("x1") == 3 and words.count("x2") == 1 and "noise floor" in words
    frames = texts(out["flame-spheres_frames_E"])
    assert "flame-spheres: E(t) (Eq. 9) per frame (x1)" in frames
    for m in ("tsp", "mediancut", "envmap-fixed"):
        assert charts.LABELS[m] in frames


def test_fixed_render_cost_is_set_apart_before_scaling():
    """The fixed cost of a render call (the intercept of render time against light count over
    the manylights runs) is not multiplied by the pixel ratio."""
    runs = [{"run": f"tsp-lights-x{k}", "integrator": "manylights", "lights": n,
             "render_ms": 2.0 + 0.1 * n, "sample_ms": 1.0} for k, n in ((1, 10), (2, 20), (4, 40))]
    runs.append({"run": "envmap-fixed-x1", "integrator": "direct", "lights": 10,
                 "render_ms": 50.0, "sample_ms": 0.1})
    fixed = charts.fixed_render_ms(runs)
    assert fixed == pytest.approx(2.0)
    assert charts.frame_time_ms(runs[1], 100.0, fixed) == pytest.approx(1.0 + 2.0 + 100 * 2.0)
    assert charts.frame_time_ms(runs[3], 100.0, fixed) == pytest.approx(0.1 + 2.0 + 100 * 48.0)
    # clamped: never below 0 nor above the fastest render; one light count: no fit
    steep = [{**r, "render_ms": 0.5 * r["lights"] - 4.0} for r in runs[:3]]
    assert charts.fixed_render_ms(steep) == 0.0
    assert charts.fixed_render_ms(runs[:1]) == 0.0
    assert charts.frame_time_ms({"time_ms": 7.0, "sample_ms": 1, "render_ms": 6}) == 7.0


def test_missing_matplotlib_is_one_clear_error(monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "matplotlib", None)
    with pytest.raises(charts.MissingExtra, match=r"mi-tspenv\[report\]"):
        charts.line_chart([], "t", "x", "y")


def test_missing_matplotlib_is_one_line_exit_2(tmp_path, monkeypatch, capsys):
    """``mi-tspenv dashboard`` without the extra: one line naming it, status 2."""
    import json
    import sys

    from mi_tspenv.cli.dashboard import main

    res = tmp_path / "ev"
    res.mkdir()
    (res / "summary.json").write_text(json.dumps(
        {"reference": {"dir": "ref"}, "floor": None, "pareto": {},
         "runs": [{"run": "a", "method": "tsp", "rmse": 0.1, "time_ms": 1.0}]}))
    (res / "frames.csv").write_text("run,frame,ssim,rmse,pu_ssim,E\na,0,0.9,0.1,0.9,\n")
    monkeypatch.setitem(sys.modules, "matplotlib", None)
    assert main(["--results", str(res), "--out", str(tmp_path / "d.html")]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "mi-tspenv[report]" in err and "Traceback" not in err
    assert not (tmp_path / "d.html").exists()
