"""The coherence study (issue 10): budget modes, the targets' logic, the report, the CLI and a
tiny run end to end, on built-in sequences only (the turntable cases need the captured maps,
which the suite never reads)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from synthetic import disc_frame

from mi_tspenv.cli.coherence_study import main
from mi_tspenv.studies import coherence_study as cs
from mi_tspenv.studies.experiment import mode_budgets


def test_mode_budgets():
    counts = [6, 54, 10, 9]
    assert mode_budgets(counts, 1.0, "frame") == counts
    assert mode_budgets(counts, 0.5, "frame") == [3, 27, 5, 4]  # round half to even: 4.5 -> 4
    assert mode_budgets(counts, 1.0, "constant") == [20] * 4  # mean 19.75
    assert mode_budgets([0, 0, 1], 1.0, "constant") == [1, 1, 1]  # never below 1
    assert mode_budgets([], 1.0, "constant") == []
    with pytest.raises(ValueError, match="budget mode"):
        mode_budgets(counts, 1.0, "mean")


def moving_discs(n: int = 4, height: int = 16) -> list[np.ndarray]:
    """A bright disc moving along the equator and one growing brighter."""
    return [disc_frame(height, [(0.2 + 0.02 * t, 0.5, 0.3, 40.0),
                                (0.7, 0.3, 0.25, 10.0 + 5.0 * t)]) for t in range(n)]


def test_sample_case_runs_every_baseline_in_both_modes():
    frames = moving_discs()
    runs = cs.sample_case(frames, baselines=("mediancut", "q2tree"), paper=True,
                          sts_variants={"sts-x": {"change": "energy"}})
    assert set(runs) == {"tsp", "tsp-paper", "mediancut-frame", "mediancut-constant",
                         "q2tree-frame", "q2tree-constant", "sts-x-frame", "sts-x-constant"}
    counts = [max(1, len(r.lights)) for r in runs["tsp"]["results"]]
    assert [len(r.lights) for r in runs["mediancut-frame"]["results"]] == counts
    const = mode_budgets(counts, 1.0, "constant")
    for name in ("mediancut-constant", "q2tree-constant", "sts-x-constant"):
        assert [len(r.lights) for r in runs[name]["results"]] == const
    assert runs["sts-x-frame"]["variant"] and not runs["q2tree-frame"]["variant"]
    assert runs["tsp-paper"]["mode"] == "own"
    assert cs.cell_frames(runs["sts-x-frame"]["results"]) >= 1.0
    assert cs.cell_frames(runs["tsp"]["results"]) is None


def row(run: str, method: str, mode: str, rmse: float, e: float, variant: bool = False):
    return {"case": "c", "reference": "pixels", "run": run, "method": method, "mode": mode,
            "variant": variant, "rmse": rmse, "E": e, "E_norm": 10 * e}


def test_best_mode_and_targets():
    rows = [row("tsp", "tsp", "own", 0.010, 0.0020),
            row("tsp-paper", "tsp-paper", "own", 0.001, 0.0001),  # a tsp variant: no rival
            row("q2tree-frame", "q2tree", "frame", 0.012, 0.0030),
            row("q2tree-constant", "q2tree", "constant", 0.013, 0.0018),
            row("sts-frame", "sts", "frame", 0.009, 0.0025),
            row("sts-constant", "sts", "constant", 0.011, 0.0022),
            row("hsw-frame", "hsw", "frame", 0.015, 0.0001),  # not a coherent rival for E
            row("sts-old-frame", "sts-old", "frame", 0.0001, 0.00001, variant=True)]
    assert cs.best_mode(rows, "q2tree", "E") == ("constant", 0.0018)
    assert cs.best_mode(rows, "q2tree", "rmse") == ("frame", 0.012)
    assert cs.best_mode(rows, "nope", "E") is None
    t = {x["metric"]: x for x in cs.check_targets(rows)}
    assert t["E"]["rival"] == "q2tree" and t["E"]["rival_mode"] == "constant"
    assert t["E"]["met"] is False and t["E"]["ratio"] == pytest.approx(0.0020 / 0.0018)
    assert t["E_norm"]["met"] is False
    assert (t["rmse"]["rival"], t["rmse"]["rival_mode"]) == ("sts", "frame")
    assert t["rmse"]["met"] is False
    better = [dict(r, E=0.0017, E_norm=0.017, rmse=0.008) if r["run"] == "tsp" else r
              for r in rows]
    assert all(x["met"] for x in cs.check_targets(better))
    missing = [r for r in rows if r["run"] != "tsp"]
    assert all(x["met"] is None for x in cs.check_targets(missing))


def test_markdown_counts_the_targets():
    rows = [row("tsp", "tsp", "own", 0.010, 0.0020),
            row("q2tree-frame", "q2tree", "frame", 0.012, 0.0030),
            row("sts-frame", "sts", "frame", 0.011, 0.0010)]
    rows += [dict(r, reference="envmap") for r in rows]
    for r in rows:
        r.update(frames=3, lights=5.0, sts_cell_frames=2.0 if r["method"] == "sts" else None)
    summary = {"config": {"n_frames": 3, "film": [8, 8], "env_res": [16, 8], "ref_spp": 4},
               "paper_params": {}, "wall_s": 6.0, "rows": rows,
               "targets": cs.all_targets(rows)}
    md = cs.markdown(summary)
    # per reference: E missed (STS 0.001), E_norm missed, RMSE met
    assert "Met: 2 of 6 (E(t): 0/2, E(t) / mean: 0/2, RMSE: 2/2)" in md
    assert "| c | pixels | 0.002 / 0.001 (STS, frame): missed" in md
    assert "rolled by" not in md and "Over the shifts" not in md


def test_hot_share_tells_a_highlight_from_spread_flicker():
    rng = np.random.default_rng(3)
    refs = [np.full((10, 10, 3), 0.5) for _ in range(4)]
    # every pixel flickers alike: the 2 % (2 pixels) hold 2 % of E(t)
    spread = [r + 0.1 * (t % 2) for t, r in enumerate(refs)]
    assert cs.hot_share(spread, refs) == pytest.approx(0.02)
    # one pixel flickers much more than the rest: it holds nearly all of it
    spot = [r + 0.001 * rng.random((10, 10, 1)) for r in refs]
    for t, img in enumerate(spot):
        img[4, 7] += 5.0 * (t % 2)
    assert cs.hot_share(spot, refs) > 0.95
    assert cs.hot_share(refs, refs) is None and cs.hot_share(refs[:1], refs[:1]) is None


def test_tsp_variants_run_with_their_own_counts_outside_the_targets():
    frames = moving_discs()
    runs = cs.sample_case(frames, baselines=("q2tree",), paper=False,
                          tsp_variants={"tsp-x": {"hysteresis_contrast": None}})
    assert set(runs) == {"tsp", "tsp-x", "q2tree-frame", "q2tree-constant"}
    assert runs["tsp-x"]["variant"] and runs["tsp-x"]["mode"] == "own"
    assert cs.CoherenceConfig(cases=()).tsp_variants == cs.TSP_VARIANTS
    rows = [row("tsp", "tsp", "own", 0.010, 0.0020),
            row("tsp-x", "tsp-x", "own", 0.001, 0.0001, variant=True),
            row("q2tree-frame", "q2tree", "frame", 0.012, 0.0030)]
    assert all(t["met"] for t in cs.check_targets(rows))
    assert all(t["rival"] == "q2tree" for t in cs.check_targets(rows))


def test_tsp_params_set_tsp_and_with_it_every_baselines_budget():
    frames = moving_discs()
    default = cs.sample_case(frames, baselines=("q2tree",), paper=False, tsp_variants={})
    fewer = cs.sample_case(frames, baselines=("q2tree",), paper=False, tsp_variants={},
                           tsp_params={"n_superpixels": 3})
    counts = [len(r.lights) for r in fewer["tsp"]["results"]]
    assert counts != [len(r.lights) for r in default["tsp"]["results"]]
    assert [len(r.lights) for r in fewer["q2tree-frame"]["results"]] == counts
    assert cs.CoherenceConfig(cases=()).tsp_params == {}
    summary = {"config": {"tsp_params": {"n_superpixels": 280}}}
    assert cs._tsp_line(summary["config"]["tsp_params"]) == \
        "`{'n_superpixels': 280}` (the rest its defaults)"
    assert cs._tsp_line({}) == "its defaults"


def test_cli_bad_input(capsys):
    assert main(["--frames", "1"]) == 2
    assert main(["--env-res", "100x64"]) == 2
    assert main(["--cases", "nope"]) == 2
    assert main(["--light-extent", "area"]) == 2
    assert main(["--tap-choice", "parity"]) == 2
    assert main(["--spp", "0"]) == 2
    assert main(["--subpixels", "0"]) == 2
    assert main(["--tsp-params", "n_superpixels"]) == 2
    assert main(["--tsp-params", "bogus=3"]) == 2
    assert main(["--tsp-params", "n_superpixels=0"]) == 2
    for bad in ("0", "-1", "x", "1,1", "nan", ""):
        assert main(["--turntable-degrees", bad]) == 2
    assert main(["--shift-columns", "1.5"]) == 2
    assert main(["--shift-columns", "1,0,1"]) == 2
    assert main(["--shift-columns=-1,2,-1"]) == 2  # the = form parses a list with minuses
    err = capsys.readouterr().err
    assert "--shift-columns: integers, got '1.5'" in err
    assert "--shift-columns: distinct integers, got '1,0,1'" in err
    assert "--shift-columns: distinct integers, got '-1,2,-1'" in err
    assert "--frames" in err and "--env-res" in err and "nope" in err
    assert "--light-extent" in err and "--spp" in err and "--subpixels" in err
    assert "--tap-choice: unknown 'parity' (choose from weight, class)" in err
    assert err.count("--tsp-params") == 3 and "bogus" in err and "n_superpixels" in err
    assert "Traceback" not in err


@pytest.mark.slow
def test_tiny_study_end_to_end(tmp_path, jit):
    out = tmp_path / "res"
    assert main(["--frames", "3", "--env-res", "32x16", "--res", "12x12", "--ref-spp", "4",
                 "--cases", "flame-grace_flame", "--data", str(tmp_path), "--out", str(out),
                 "--tsp-params", "n_superpixels=40", "--quiet"]) == 0
    summary = json.loads((out / "coherence.json").read_text())
    assert summary["config"]["tsp_params"] == {"n_superpixels": 40}
    runs = {r["run"] for r in summary["rows"]}
    assert {"tsp", "tsp-paper", "tsp-no-contrast", "q2tree-frame", "q2tree-constant",
            "sts-constant", "sts-energy-0.05-frame"} <= runs
    assert len(summary["targets"]) == 2 * 3  # two references x three targets
    for r in summary["rows"]:
        assert r["rmse"] is not None and math.isfinite(r["rmse"]) and r["E"] is not None
        assert r["E_hot"] is None or 0.02 <= r["E_hot"] <= 1.0
    md = (out / "COHERENCE.md").read_text()
    assert "## Targets" in md and "flame-grace_flame" in md and "E(t) in 2 % of pixels" in md
    assert "- `tsp`: `{'n_superpixels': 40}` (the rest its defaults)." in md
    for ref in ("envmap", "pixels"):
        svg = (out / "charts" / f"coherence_flame-grace_flame_{ref}.svg").read_text()
        assert svg.startswith("<svg") and "tsp (paper)" in svg and "q2-tree" in svg
    # the exact light set against envmap: one row, outside the targets
    exact = [r for r in summary["rows"] if r["run"] == cs.EXACT_RUN]
    assert [(r["reference"], r["mode"], r["variant"], r["lights"]) for r in exact] == [
        ("envmap", "exact", True, 32 * 16)]
    assert exact[0]["rmse"] > 0 and math.isfinite(exact[0]["E"])
    assert all(t["rival"] != cs.EXACT_RUN for t in summary["targets"])
    assert "| one light per pixel | exact | 512 |" in md
    frames = (out / "coherence_frames.csv").read_text().splitlines()
    assert len(frames) == 1 + 2 * (len(runs) - 1) * 3 + 3


def test_texel_lights_change_only_the_runs_off_pixel_centres(jit):
    """With ``light_extent="texel"`` every run gets the same samples; the baselines whose lights
    sit at pixel centres render exactly as with point lights, tsp's sub-pixel lights do not."""
    frames = moving_discs(n=2)
    runs = cs.sample_case(frames, baselines=("mediancut", "q2tree"), paper=False)
    case = cs.Case("discs", "flame", "spheres.xml")
    images = {}
    for extent, spp in (("point", 1), ("texel", 4)):
        cfg = cs.CoherenceConfig(cases=(case,), n_frames=2, film=(12, 12), env_res=(32, 16),
                                 ref_spp=2, light_extent=extent, spp=spp)
        images[extent], _ = cs.render_case(case, frames, runs, cfg, log=lambda m: None)
    for name in ("mediancut-frame", "q2tree-constant"):
        assert all(np.array_equal(a, b) for a, b in
                   zip(images["point"][name], images["texel"][name], strict=True)), name
    assert not all(np.array_equal(a, b) for a, b in
                   zip(images["point"]["tsp"], images["texel"]["tsp"], strict=True))
    with pytest.raises(ValueError, match="light_extent: unknown 'area'"):
        cs.light_kind("area")
    md = cs.extent_line({"light_extent": "texel", "spp": 16})
    assert "16 spp of `multijitter`" in md and "texel" in md and "`weight`" in md
    assert "`class`" in cs.extent_line({"light_extent": "texel", "spp": 16,
                                        "tap_choice": "class"})
    assert cs.light_kind("texel") == "texel" and cs.DEFAULT_TAP_CHOICE == "class"
    assert cs.light_kind("texel", "weight") == "texel-weight"
    assert cs.light_kind("point", "weight") == "lights"
    with pytest.raises(ValueError, match="tap_choice: unknown 'parity'"):
        cs.light_kind("texel", "parity")


def test_subpixels_render_every_run_and_reference_as_the_finer_film_box_filtered(jit):
    """The study's images at ``subpixels=2`` are its images on a film twice as fine through
    pixel centres, averaged 2 x 2: every light set and both references."""
    frames = moving_discs(n=2)
    runs = cs.sample_case(frames, baselines=("q2tree",), paper=False)
    case = cs.Case("discs", "flame", "spheres.xml")
    out = {}
    for film, k in (((6, 6), 2), ((12, 12), 1)):
        cfg = cs.CoherenceConfig(cases=(case,), n_frames=2, film=film, env_res=(32, 16),
                                 ref_spp=4, spp=4, subpixels=k)
        out[k] = cs.render_case(case, frames, runs, cfg, log=lambda m: None)
    for grid, fine in zip(out[2], out[1], strict=True):
        assert set(grid) == set(fine) and grid
        for name in grid:
            for a, b in zip(grid[name], fine[name], strict=True):
                assert a.shape == (6, 6, 3)
                box = b.reshape(6, 2, 6, 2, 3).mean(axis=(1, 3))
                assert np.allclose(a, box, rtol=1e-5, atol=1e-6), name
    assert "4x4 grid" in cs.rays_line(4) and cs.rays_line(1) == "through pixel centres"


def test_turntable_degrees_make_the_turntable_cases(tmp_path):
    """One ``<map>-<d>deg`` case per speed for each map the folder holds, turning that much."""
    from mi_tspenv.studies.coherence_study import default_cases

    (tmp_path / "hall.hdr").write_bytes(b"")
    names = [c.name for c in default_cases(tmp_path)]
    assert [n for n in names if n.startswith("hall")] == ["hall-0.5deg", "hall-2deg"]
    assert not any(n.startswith("museum") for n in names)
    cases = [c for c in default_cases(tmp_path, (1.0, 4.5)) if c.spec == "turntable"]
    assert [(c.name, c.params["degrees_per_frame"]) for c in cases] == [("hall-1deg", 1.0),
                                                                        ("hall-4.5deg", 4.5)]
    assert cases[0].params["source"] == str(tmp_path / "hall.hdr")


def test_default_cases_hold_every_scene_of_the_full_study(tmp_path):
    """Issue 10's targets are on every scene of the study: each (sequence, scene) pair of the
    full study is a case, named ``<sequence>-<scene>``, before the stress sequences."""
    from mi_tspenv.studies.experiment import FULL

    cases = cs.default_cases(tmp_path)  # no maps there: no turntables
    assert [(c.spec, c.scene) for c in cases[:-2]] == list(FULL.combos)
    assert [c.name for c in cases] == [
        "flame-grace_flame", "flame-spheres", "room-reading_room", "room-spheres",
        "sunsky-spheres", "sunsky-reading_room", "sun-spheres", "switch-spheres"]


def test_shifted_cases_turn_every_frame_about_the_vertical_axis():
    """A shifted case rolls each frame along the longitude (a turn of the environment: a
    whole turn gives the frames back), and is named after its case and shift."""
    case = cs.Case("flame-grace_flame", "flame", "grace_flame.xml")
    plain, left, whole = cs.shifted_cases([case], (0, -3, 32))
    assert (plain.name, left.name, whole.name) == ("flame-grace_flame",
                                                   "flame-grace_flame-shift-3",
                                                   "flame-grace_flame-shift+32")
    assert [c.shift for c in (plain, left, whole)] == [0, -3, 32]
    assert {c.base for c in (plain, left, whole)} == {"flame-grace_flame"}
    frames = cs.load_case_frames(plain, 2, (32, 16))
    np.testing.assert_array_equal(frames[0], cs.load_case_frames(case, 2, (32, 16))[0])
    shifted = cs.load_case_frames(left, 2, (32, 16))
    assert len(shifted) == 2
    for f, g in zip(frames, shifted, strict=True):
        assert not np.array_equal(f, g)
        np.testing.assert_array_equal(g, np.roll(f, -3, axis=1))
    for f, g in zip(frames, cs.load_case_frames(whole, 2, (32, 16)), strict=True):
        np.testing.assert_array_equal(g, f)
    assert cs._shift_line([{"shift": 0}]) == []
    assert cs._shift_line([{"shift": 1}, {"shift": -1}, {"shift": 0}])[0].startswith(
        "- Shifts (`--shift-columns=-1,0,1`)")


def test_lattice_cases_give_tsp_another_seed_lattice_and_keep_the_case_they_draw():
    """A lattice draw is its case with tsp's n_superpixels set; shifting it keeps the case it
    is a draw of as its base, so the table over the draws groups every pair."""
    case = cs.Case("room-reading_room", "room", "reading_room.xml")
    assert cs.lattice_cases([case]) == (case,)
    a, b = cs.lattice_cases([case], (290, 310))
    assert (a.name, b.name) == ("room-reading_room-n290", "room-reading_room-n310")
    assert (a.tsp_params, b.tsp_params) == ({"n_superpixels": 290}, {"n_superpixels": 310})
    assert a.base == b.base == "room-reading_room" and case.tsp_params == {}
    drawn = cs.shifted_cases([a, b], (0, 1))
    assert [c.name for c in drawn] == ["room-reading_room-n290", "room-reading_room-n290-shift+1",
                                       "room-reading_room-n310", "room-reading_room-n310-shift+1"]
    assert {c.base for c in drawn} == {"room-reading_room"}
    assert drawn[1].tsp_params == {"n_superpixels": 290} and drawn[1].shift == 1
    lines = cs._shift_line([{"shift": 0, "tsp_params": {"n_superpixels": k}} for k in (310, 290)])
    assert lines == ["- Lattices (`--lattices 290,310`): the case `<case>-n<k>` is `<case>` with "
                     "tsp's `n_superpixels` at k (its seed lattice), the baselines at its counts."]


@pytest.mark.parametrize("bad", ["0,30", "30,30", "thirty"])
def test_lattices_must_be_distinct_positive_counts(bad, capsys):
    assert main(["--lattices", bad, "--cases", "flame-grace_flame", "--quiet"]) == 2
    assert "--lattices:" in capsys.readouterr().err


@pytest.mark.slow
def test_a_study_over_lattices_runs_tsp_at_each_count_and_tables_over_them(tmp_path, jit):
    out = tmp_path / "res"
    assert main(["--frames", "2", "--env-res", "32x16", "--res", "8x8", "--ref-spp", "4",
                 "--cases", "flame-grace_flame", "--data", str(tmp_path), "--out", str(out),
                 "--lattices", "20,40", "--quiet"]) == 0
    summary = json.loads((out / "coherence.json").read_text())
    assert {r["case"] for r in summary["rows"]} == {"flame-grace_flame-n20",
                                                    "flame-grace_flame-n40"}
    n = {c["name"]: c["tsp_params"]["n_superpixels"] for c in summary["config"]["cases"]}
    assert n == {"flame-grace_flame-n20": 20, "flame-grace_flame-n40": 40}
    # tsp ran on each lattice: the two draws are other strata (9.5 and 8 lights a frame; the
    # merge-and-split, not the superpixel count, sets the count on flame)
    lights = {r["case"]: r["lights"] for r in summary["rows"]
              if r["run"] == "tsp" and r["reference"] == "pixels"}
    assert lights["flame-grace_flame-n20"] != lights["flame-grace_flame-n40"]
    over = summary["over_shifts"]
    assert {r["case"] for r in over} == {"flame-grace_flame"} and {r["shifts"] for r in over} == {2}
    assert "- Lattices (`--lattices 20,40`)" in (out / "COHERENCE.md").read_text()


def test_over_shifts_counts_each_targets_verdicts_over_its_shifts():
    """The table over the shifts: a case's verdicts at each shift counted, tsp's and the best
    rival's values averaged; nothing when no case is shifted."""
    cases = [{"name": "c", "shift": 0, "base": "c"}, {"name": "c-shift+1", "shift": 1,
                                                       "base": "c"}]
    targets = [{"case": "c", "reference": "pixels", "metric": "E", "tsp": 1.0,
                "rival_value": 2.0, "met": True},
               {"case": "c-shift+1", "reference": "pixels", "metric": "E", "tsp": 3.0,
                "rival_value": 1.0, "met": False},
               {"case": "c", "reference": "pixels", "metric": "rmse", "tsp": None,
                "rival_value": 1.0, "met": None}]
    (row,) = cs.over_shifts(targets, cases)
    assert row == {"case": "c", "reference": "pixels", "metric": "E", "shifts": 2, "met": 1,
                   "tsp": 2.0, "rival_value": 1.5}
    lines = cs.shifts_table([row])
    assert lines[0] == "## Over the shifts"
    assert "| c | pixels | 2 / 1.5: met at 1 of 2 | - | - |" in lines
    assert cs.over_shifts(targets[:1], cases[:1]) == []
    assert cs.shifts_table([]) == []


@pytest.mark.slow
def test_a_study_over_shifts_reports_each_shift_and_the_table_over_them(tmp_path, jit):
    out = tmp_path / "res"
    assert main(["--frames", "2", "--env-res", "32x16", "--res", "8x8", "--ref-spp", "4",
                 "--cases", "flame-grace_flame", "--data", str(tmp_path), "--out", str(out),
                 "--tsp-params", "n_superpixels=40", "--shift-columns", "0,3",
                 "--quiet"]) == 0
    summary = json.loads((out / "coherence.json").read_text())
    cases = {r["case"] for r in summary["rows"]}
    assert cases == {"flame-grace_flame", "flame-grace_flame-shift+3"}
    # the shifted frames are other frames: tsp's RMSE differs between the two
    rmse = {r["case"]: r["rmse"] for r in summary["rows"]
            if r["run"] == "tsp" and r["reference"] == "pixels"}
    assert rmse["flame-grace_flame"] != rmse["flame-grace_flame-shift+3"]
    assert len(summary["targets"]) == 2 * 2 * 3
    over = summary["over_shifts"]
    assert len(over) == 2 * 3 and {r["case"] for r in over} == {"flame-grace_flame"}
    for r in over:
        pair = [t for t in summary["targets"] if t["reference"] == r["reference"]
                and t["metric"] == r["metric"]]
        assert r["shifts"] == 2 and r["met"] == sum(t["met"] for t in pair)
        assert r["tsp"] == pytest.approx(np.mean([t["tsp"] for t in pair]))
    md = (out / "COHERENCE.md").read_text()
    assert "- Shifts (`--shift-columns=0,3`)" in md and "## Over the shifts" in md
    assert (out / "charts" / "coherence_flame-grace_flame-shift+3_pixels.svg").is_file()
