"""Evaluation (scripts/evaluate.py) on synthetic run folders with known metric values, the
Pareto front, the renderer at pixel centres, and the quick study end to end."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from mi_tspenv.frameio import write_exr
from mi_tspenv.report.evaluate import (
    error_of,
    evaluate_runs,
    load_run,
    pareto_front,
    read_csv,
)

ROOT = Path(__file__).resolve().parents[1]
SIZE = 16  # SSIM needs at least 11 x 11


def write_run(path: Path, values, sample_ms=1.0, render_ms=2.0, info=None, lights=10) -> Path:
    """A run folder of uniform grey frames ``values[t]`` (luminance = value)."""
    path.mkdir(parents=True, exist_ok=True)
    for t, v in enumerate(values):
        write_exr(path / f"frame_{t:04d}.exr", np.full((SIZE, SIZE, 3), v, np.float32))
        (path / f"frame_{t:04d}.json").write_text(json.dumps(
            {"frame": t, "lights": lights, "sample_ms": sample_ms, "render_ms": render_ms}))
    (path / "run.json").write_text(json.dumps(info or {"method": path.name}))
    return path


@pytest.fixture()
def runs(tmp_path):
    ref = write_run(tmp_path / "ref", [0.5, 0.5, 0.5])
    same = write_run(tmp_path / "same", [0.5, 0.5, 0.5], 5.0, 5.0)
    offset = write_run(tmp_path / "offset", [0.6, 0.6, 0.6], 1.0, 1.0)
    blink = write_run(tmp_path / "blink", [0.5, 0.7, 0.5], 20.0, 20.0)
    return tmp_path, ref, same, offset, blink


def test_known_values(runs):
    tmp, ref, same, offset, blink = runs
    res = evaluate_runs([same, offset, blink], ref, out=tmp / "ev")
    by = {e["run"]: e for e in res["runs"]}
    assert by["same"]["rmse"] == 0.0 and by["same"]["ssim"] == pytest.approx(1.0)
    assert by["same"]["pu_ssim"] == pytest.approx(1.0) and by["same"]["E"] == 0.0
    # a constant offset: RMSE 0.1 on every frame, and no temporal inconsistency at all
    assert by["offset"]["rmse"] == pytest.approx(0.1, rel=1e-6)
    assert by["offset"]["E"] == pytest.approx(0.0, abs=1e-7)
    # Eq. 9: E(1) = (|0.7 - 0.5| + 1) * |0.2 - 0| = 0.24, E(2) = (0 + 1) * |-0.2| = 0.2
    rows = [r for r in res["rows"] if r["run"] == "blink"]
    assert math.isnan(rows[0]["E"])
    assert rows[1]["E"] == pytest.approx(0.24, rel=1e-5)
    assert rows[2]["E"] == pytest.approx(0.2, rel=1e-5)
    assert by["blink"]["E"] == pytest.approx(0.22, rel=1e-5)
    # normalised by the reference's mean luminance 0.5: (0.4 + 1) * 0.4 = 0.56, 1 * 0.4 = 0.4
    assert rows[1]["E_norm"] == pytest.approx(0.56, rel=1e-5)
    assert by["blink"]["E_norm"] == pytest.approx(0.48, rel=1e-5)
    assert by["blink"]["rmse"] == pytest.approx(0.2 / 3, rel=1e-5)
    assert by["blink"]["time_ms"] == 40.0 and by["blink"]["lights"] == 10
    # outputs: one CSV row per frame per run, a CSV per run, a summary JSON (inf as null)
    csv_rows = read_csv(tmp / "ev" / "frames.csv")
    assert len(csv_rows) == 9
    assert {r["run"] for r in csv_rows} == {"same", "offset", "blink"}
    assert len(read_csv(tmp / "ev" / "runs" / "blink.csv")) == 3
    summary = json.loads((tmp / "ev" / "summary.json").read_text())
    assert summary["runs"][0]["pu_psnr"] is None  # identical images: inf PU-PSNR
    assert "rows" not in summary


def test_pareto(runs):
    tmp, ref, same, offset, blink = runs
    res = evaluate_runs([same, offset, blink], ref)
    # offset is fastest (2 ms), same (10 ms) has no error, blink (40 ms) is beaten by both
    assert res["pareto"]["rmse"] == ["offset", "same"]
    assert pareto_front([(1, 5), (2, 4), (3, 6), (4, 1), (float("nan"), 0)]) == [0, 1, 3]
    assert pareto_front([(1, 1), (1, 1)]) == [0]
    assert error_of("pu_ssim", 0.75) == 0.25 and error_of("rmse", 0.3) == 0.3


def test_floor_and_partial_runs(tmp_path):
    ref = write_run(tmp_path / "ref", [0.5] * 4)
    ref2 = write_run(tmp_path / "ref2", [0.51, 0.51])  # the floor over the first two frames
    part = write_run(tmp_path / "part", [0.5, 0.6, 0.5, 0.5])
    (part / "frame_0002.json").unlink()  # frame 2 incomplete: left out, E(3) undefined
    res = evaluate_runs([part], ref, reference2=ref2)
    assert res["floor"]["rmse"] == pytest.approx(0.01, rel=1e-4)
    assert res["floor"]["frames"] == 2
    rows = res["rows"]
    assert [r["frame"] for r in rows] == [0, 1, 3]
    assert math.isnan(rows[2]["E"])
    assert load_run(part).frames.keys() == {0, 1, 3}


def test_cli(runs, capsys):
    from mi_tspenv.cli.evaluate import main

    tmp, ref, same, offset, blink = runs
    assert main(["--runs", str(same), str(blink), "--reference", str(ref), "--out",
                 str(tmp / "cli")]) == 0
    assert (tmp / "cli" / "summary.json").is_file()
    capsys.readouterr()
    assert main(["--runs", str(tmp / "nope"), "--reference", str(ref), "--out",
                 str(tmp / "x")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "nope" in err[0]
    # a run of another size than the reference
    small = tmp / "small"
    small.mkdir()
    write_exr(small / "frame_0000.exr", np.zeros((12, 12, 3), np.float32))
    (small / "frame_0000.json").write_text(json.dumps({"frame": 0}))
    assert main(["--runs", str(small), "--reference", str(ref), "--out", str(tmp / "y")]) == 2


def _sphere_under_sky(width: int, height: int):
    """A diffuse sphere (albedo 0.5) under a unit constant sky, ``direct``, on a film of
    ``width x height``."""
    import mitsuba as mi

    return mi.load_dict({
        "type": "scene", "integrator": {"type": "direct"},
        "sensor": {"type": "perspective", "fov": 40,
                   "to_world": mi.ScalarTransform4f().look_at(origin=[0, 0, 4], target=[0, 0, 0],
                                                              up=[0, 1, 0]),
                   "film": {"type": "hdrfilm", "width": width, "height": height}},
        "sphere": {"type": "sphere", "bsdf": {"type": "diffuse"}},
        "light": {"type": "constant", "radiance": {"type": "rgb", "value": 1.0}},
    })


def test_pixel_centres_deterministic_and_converging():
    from mi_tspenv.report.pixelcentres import render_centres

    scene = _sphere_under_sky(16, 12)
    a = render_centres(scene, 64, 3)
    assert a.shape == (12, 16, 3)
    assert np.array_equal(a, render_centres(scene, 64, 3))
    # a diffuse sphere (albedo 0.5) under a unit constant sky has radiance 0.5
    assert a[6, 8] == pytest.approx([0.5, 0.5, 0.5], abs=0.05)
    # corners see the sky
    assert a[0, 0] == pytest.approx([1.0, 1.0, 1.0], abs=1e-6)
    b = render_centres(scene, 2048, 7, sampler="multijitter")
    assert b[6, 8] == pytest.approx([0.5, 0.5, 0.5], abs=0.005)
    with pytest.raises(ValueError):
        render_centres(scene, 0)


def test_pixel_centres_on_a_grid_are_the_finer_film_box_filtered():
    """``subpixels=k`` traces the pixel centres of the film ``k`` times as fine, each with the
    same samples, and averages them ``k x k``; 1 is the pixel centre itself."""
    from mi_tspenv.report.pixelcentres import render_centres

    coarse, fine = _sphere_under_sky(8, 6), _sphere_under_sky(24, 18)
    for spp, sampler in ((1, "independent"), (16, "multijitter")):
        a = render_centres(coarse, spp, 5, sampler=sampler, subpixels=3)
        b = render_centres(fine, spp, 5, sampler=sampler).reshape(6, 3, 8, 3, 3).mean(axis=(1, 3))
        assert a.shape == (6, 8, 3)
        assert np.allclose(a, b, rtol=1e-5, atol=1e-6)
        # the sphere's edge pixels are part sky, part sphere: not any one point's value
        centre = render_centres(coarse, spp, 5, sampler=sampler)
        assert not np.allclose(a, centre, atol=1e-3)
    assert np.array_equal(render_centres(coarse, 4, 2, subpixels=1), render_centres(coarse, 4, 2))
    with pytest.raises(ValueError, match="subpixels: must be >= 1, got 0"):
        render_centres(coarse, 4, subpixels=0)


@pytest.mark.slow
def test_quick_study(tmp_path):
    from mi_tspenv.cli.experiment import main

    out, results = tmp_path / "study", tmp_path / "results"
    assert main(["--quick", "--out", str(out), "--results", str(results)]) == 0
    summary = json.loads((results / "summary.json").read_text())
    (combo,) = summary["combos"]
    names = {r["run"] for r in combo["runs"]}
    for m in ("tsp", "mediancut", "sis", "hsw", "q2tree", "sts"):
        assert {f"{m}-lights-x1", f"{m}-lights-x2"} <= names
    assert {"tsp-strata-x1", "envmap-fixed-x1", "envmap-frame-x2"} <= names
    floor = combo["floor"]
    for r in combo["runs"]:
        assert r["frames"] == 4 and r["time_ms"] > 0
        # every light set and the Monte Carlo peers are further from the reference than the
        # reference's own noise floor
        assert r["rmse"] > floor["rmse"]
    tsp1 = next(r for r in combo["runs"] if r["run"] == "tsp-lights-x1")
    sis1 = next(r for r in combo["runs"] if r["run"] == "sis-lights-x1")
    assert tsp1["lights"] == sis1["lights"]  # baselines follow tsp's count
    assert all(combo["pareto"][m] for m in ("rmse", "pu_ssim", "E"))
    # the light sets against one light per pixel (deterministic; its floor: 2 x 2 pixels)
    px = combo["pixels"]
    assert {r["run"] for r in px["runs"]} == {n for n in names if "-lights-" in n}
    assert px["floor"]["rmse"] > 0 and "pixels" in names
    assert len(read_csv(results / "frames.csv")) == 4 * (len(combo["runs"]) + len(px["runs"]))
    assert len(list((results / "charts").glob("*.svg"))) == 14
    assert (results / "dashboard.html").is_file() and (results / "README.md").is_file()
    assert (results / "figures" / "flame-spheres_ssim.jpg").is_file()
    # the run folders are render_seq-compatible and evaluate.py reads them
    js = json.loads((out / "renders" / "flame-spheres" / "tsp-lights-x1" / "frame_0001.json")
                    .read_text())
    assert {"frame", "lights", "sample_ms", "render_ms"} <= set(js)
    # rerun: every frame is complete, nothing is rendered again
    before = (out / "renders" / "flame-spheres" / "reference" / "frame_0000.exr").stat()
    assert main(["--quick", "--out", str(out), "--results", str(results)]) == 0
    after = (out / "renders" / "flame-spheres" / "reference" / "frame_0000.exr").stat()
    assert before.st_mtime_ns == after.st_mtime_ns


def test_bad_arguments(capsys):
    from mi_tspenv.cli.experiment import main

    assert main(["--quick", "--combos", "flame"]) == 2
    assert main(["--quick", "--combos", "flame:nosuch.xml"]) == 2
    assert main(["--quick", "--budgets", "0,1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 3 and all(e.startswith("experiment: error:") for e in err)
