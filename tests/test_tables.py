"""Study tables: budget modes (a baseline at tsp's per-frame count and at a constant budget)
kept apart, and each baseline's better mode per metric."""

from __future__ import annotations

from mi_tspenv.report.charts import budget_of, family
from mi_tspenv.report.tables import aggregate, better_modes, win_counts


def test_family_keeps_the_constant_budget_apart():
    assert family("q2tree-lights-x1") == "q2tree"
    assert family("q2tree-lights-const-x1") == "q2tree-const"
    assert budget_of("q2tree-lights-const-x0.5") == 0.5
    assert family("tsp-strata-x1") == "tsp-strata" and family("envmap-frame-x2") == "envmap-frame"


def run(name: str, rmse: float, e: float, pu: float = 0.9) -> dict:
    return {"run": name, "kind": "lights", "lights": 10.0, "rmse": rmse, "ssim": 0.9,
            "pu_ssim": pu, "E": e, "E_norm": 10 * e, "time_ms": 5.0, "sample_ms": 1.0,
            "render_ms": 4.0}


def summary() -> dict:
    runs = [run("tsp-lights-x1", 0.010, 0.0020),
            run("q2tree-lights-x1", 0.012, 0.0030, pu=0.95),
            run("q2tree-lights-const-x1", 0.013, 0.0018, pu=0.92),
            run("sts-lights-x1", 0.011, 0.0025)]
    floor = {"run": "reference2", "rmse": 0.0001, "ssim": 1.0, "pu_ssim": 1.0, "E": 0.00001,
             "E_norm": 0.0001}
    return {"config": {"budgets": [1.0]},
            "combos": [{"combo": "s-a", "sequence": "s", "runs": runs, "floor": floor}]}


def test_aggregate_reports_both_modes():
    rows = {r["family"]: r for r in aggregate(summary(), "s")}
    assert rows["q2tree"]["E"] == 0.0030 and rows["q2tree-const"]["E"] == 0.0018
    assert "loses PU-SSIM, E(t)" in rows["q2tree-const"]["vs_tsp"]
    assert "wins" in rows["q2tree"]["vs_tsp"] and "E(t)" in rows["q2tree"]["vs_tsp"]
    assert rows["q2tree-const"]["label"] == "q2-tree, constant budget"


def test_better_modes_per_metric():
    md = better_modes(summary(), "s")
    lines = md.splitlines()
    assert len(lines) == 3  # header, rule, q2-tree (STS has no constant run)
    q2 = lines[2].split(" | ")
    assert q2[0] == "| q2-tree"
    assert q2[1].endswith("(frame)")  # RMSE 0.012 < 0.013
    assert q2[2].endswith("(frame)")  # PU-SSIM 0.95 > 0.92
    assert q2[3].endswith("(constant)")  # E(t) 0.0018 < 0.0030
    assert q2[4].rstrip(" |").endswith("(constant)")


def test_win_counts_count_each_mode():
    md = win_counts(summary())
    assert "| q2-tree, constant budget |" in md and "| q2-tree |" in md


def test_readme_is_its_templates_filled_from_the_summary(tmp_path):
    """results/README.md: the prose comes from the templates beside the code, every field is
    filled, the tables follow."""
    import json
    from pathlib import Path

    from mi_tspenv.report import tables

    summary = json.loads((Path(__file__).resolve().parents[1] / "results" / "summary.json")
                         .read_text())
    tables.write_readme(summary, tmp_path / "README.md")
    text = (tmp_path / "README.md").read_text()
    assert "$" not in text and text.endswith(tables.README_FILES)
    fixed = [ln for ln in tables.README_HEAD.template.replace("\\\n", "").splitlines()
             if "$" not in ln]
    lines = text.splitlines()
    assert all(ln in lines for ln in fixed)
    assert f"# Study results ({summary['config']['name']})" in lines
    assert lines.count(tables.MATRIX_LEGEND) == 2
    n_floor = sum(1 for ln in lines if ln.startswith("| ") and ln.split(" | ")[0][2:] in
                  {c["combo"] for c in summary["combos"]})
    assert n_floor >= len(summary["combos"])
