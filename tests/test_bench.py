"""The speed benchmark runs end to end on a tiny configuration and writes a sane report (no
timed assertions: the speed targets are checked by running the benchmark, not by tests)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from mi_tspenv.cli.bench import main
from mi_tspenv.studies import bench


@pytest.fixture(scope="module")
def result(tmp_path_factory):
    out = tmp_path_factory.mktemp("bench") / "bench.json"
    status = main(["--resolutions", "32x16,64x32", "--sequences", "flame,room", "--frames", "3",
                   "--memory", "tsp", "--film", "16x16", "--flow-rows-change", "off",
                   "--out", str(out)])
    assert status == 0
    return json.loads(out.read_text()), out


def test_report_has_every_method_stage_and_resolution(result):
    res, _ = result
    assert res["config"]["resolutions"] == [[32, 16], [64, 32]]
    assert len(res["runs"]) == 4
    for run in res["runs"]:
        assert run["pixels"] == run["resolution"][0] * run["resolution"][1]
        assert set(run["methods"]) == set(bench.ONLINE + bench.OFFLINE)
        for r in run["methods"].values():
            assert r["ms_median"] > 0 and r["cpu_ms_median"] > 0 and r["lights_median"] >= 1
        tsp = run["methods"]["tsp"]
        assert set(tsp["stages_ms"]) == set(bench.STAGES) | {"other"}
        assert all(v >= 0 for v in tsp["stages_ms"].values())
        assert sum(tsp["stages_ms"].values()) == pytest.approx(tsp["ms_median"], rel=0.05)
        assert tsp["ms_first"] > 0


def test_memory_ratios_growth_targets_and_render(result):
    res, out = result
    assert {(tuple(m["resolution"]), m["method"]) for m in res["memory"]} >= {
        ((32, 16), "tsp"), ((64, 32), "tsp")}
    for m in res["memory"]:
        assert m["peak_rss_mib"] > 50 and m["delta_rss_mib"] >= 0
    assert [r["sequence"] for r in res["paper_ratios"]] == ["flame", "flame", "room", "room"]
    for row in res["paper_ratios"]:
        assert all(v > 0 for v in row["speedup"].values())
        assert {"tsp", "tsp_flow", "tsp_superpixels", "tsp_sampling", "q2tree", "sts"} <= set(
            row["speedup"])
    assert res["method_ratios"][0]["paper_tsp_over"]["q2tree"] == pytest.approx(
        (4223 + 2028 + 132) / 27)
    assert isinstance(res["summary"]["growth"]["tsp"]["median"], float)
    t = res["summary"]["targets"]
    assert t["tsp_ms_512x256"] is None and t["tsp_growth_met"] in (True, False)
    r = res["render"]
    assert r["film"] == [16, 16] and r["lights_median"] >= 1
    assert r["manylights"]["render_ms_median"] > 0 and r["envmap"]["render_ms_median"] > 0
    assert r["envmap"]["rays_per_pixel"] >= r["manylights"]["rays_per_pixel"]
    svg = out.with_suffix(".svg").read_text()
    assert svg.startswith("<svg") and svg.count("<polyline") == 6


def test_table_prints_every_section(result):
    text = bench.format_table(bench.BenchResult.from_dict(result[0]))
    for part in ("flame: ms per frame", "room: ms per frame", "Table 1", "baseline",
                 "peak memory", "growth exponent", "render", "targets"):
        assert part in text


def test_growth_exponent():
    assert bench.growth_exponent([1e3, 4e3, 16e3], [2.0, 8.0, 32.0]) == pytest.approx(1.0)
    assert bench.growth_exponent([1e3], [2.0]) is None


def test_bad_input_is_one_line(capsys):
    assert main(["--resolutions", "30x16"]) == 2
    assert main(["--methods", "mediancut"]) == 2
    assert main(["--cold-start", "--sequences", "nope"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 3 and all(line.startswith("bench: error:") for line in err)
    assert "--sequences" in err[2]


def test_tsp_variant_is_timed_beside_tsp_on_the_same_frames(tmp_path):
    out = tmp_path / "bench.json"
    assert main(["--resolutions", "64x32", "--sequences", "flame", "--frames", "3",
                 "--methods", "tsp,q2tree", "--memory", "none", "--no-render",
                 "--flow-rows-change", "off", "--tsp-variant", "max_lights=8",
                 "--out", str(out)]) == 0
    res = json.loads(out.read_text())
    assert res["config"]["tsp_variant"] == {"max_lights": 8}
    (run,) = res["runs"]
    assert set(run["methods"]) == {"tsp", "q2tree", bench.VARIANT}
    variant, tsp = run["methods"][bench.VARIANT], run["methods"]["tsp"]
    assert variant["over"]["tsp"] > 0 and variant["cpu_over"]["tsp"] > 0
    # its own light count (capped at 8; tsp's is above it), not tsp's
    assert variant["lights_median"] <= 8 < tsp["lights_median"]
    assert run["methods"]["q2tree"]["lights_median"] == tsp["lights_median"]
    assert bench.VARIANT not in res["method_ratios"][0]["tsp_over"]
    assert set(tsp["over"]) == set(tsp["cpu_over"]) == {"q2tree"}  # baselines only
    text = bench.format_table(bench.BenchResult.from_dict(res))
    assert "tsp-variant (max_lights=8) against tsp" in text


def test_bad_tsp_variant_is_one_line_naming_the_option(capsys):
    assert main(["--tsp-variant", "no_such_parameter=1"]) == 2
    assert main(["--tsp-variant", "n_superpixels=0"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and all(line.startswith("bench: error: --tsp-variant") for line in err)


def test_flow_rows_change_compares_the_two_flows():
    rows = bench.flow_rows_change(["flame"], (128, 64), 3)
    (r,) = rows
    assert 0 < r.agreement_frame_to_frame <= 1 + 1e-12
    assert r.agreement == pytest.approx(1.0)  # 64 rows: the preset's own levels
    for side in (r.before, r.after):
        assert 0 <= side.ids_kept <= 1 and side.lights_median >= 1
    # 128 rows (the working frames): a level of 32 rows, not the preset's 64, on a sequence
    # whose frames move (flame's are still: flow_still skips the flow of both runs)
    (r,) = bench.flow_rows_change(["sunsky"], (256, 128), 3)
    assert r.agreement < 1.0
    (r,) = bench.flow_rows_change(["flame"], (256, 128), 3)
    assert r.agreement == pytest.approx(1.0)


RESULTS = Path(__file__).resolve().parents[1] / "results"


def _same_or_added_none(saved, new) -> bool:
    """``new`` holds every key and value of ``saved``; keys it adds hold None (fields measured
    since the file was written)."""
    if isinstance(saved, dict):
        return (isinstance(new, dict) and all(_same_or_added_none(v, new.get(k))
                                              for k, v in saved.items() if k in new)
                and set(saved) <= set(new)
                and all(new[k] is None for k in set(new) - set(saved)))
    if isinstance(saved, list):
        return (isinstance(new, list) and len(new) == len(saved)
                and all(_same_or_added_none(a, b) for a, b in zip(saved, new, strict=True)))
    return saved == new


@pytest.mark.parametrize("name, cls", [("bench.json", "BenchResult"),
                                       ("bench_manylights.json", "ManylightsSpeed")])
def test_saved_results_read_back_as_dataclasses(name, cls):
    """The result dataclasses describe the saved files: read back and written again, every
    key and value is kept."""
    saved = json.loads((RESULTS / name).read_text())
    again = bench.to_plain(getattr(bench, cls).from_dict(saved))
    assert _same_or_added_none(saved, again)


def test_fresh_result_reads_back_and_writes_the_same_json(result):
    res, _ = result
    assert bench.to_plain(bench.BenchResult.from_dict(res)) == res
    saved = json.loads((RESULTS / "bench.json").read_text())
    assert set(res) == set(saved)
    tsp, saved_tsp = res["runs"][0]["methods"]["tsp"], saved["runs"][0]["methods"]["tsp"]
    assert set(saved_tsp) <= set(tsp) and set(tsp) - set(saved_tsp) <= {"over", "cpu_over"}
    assert set(res["runs"][0]["methods"]["sts"]) == set(saved["runs"][0]["methods"]["sts"])
    assert set(res["render"]["envmap"]) == set(saved["render"]["envmap"])
    assert set(res["render"]["manylights"]) == set(saved["render"]["manylights"])


def _kernel_signatures() -> dict[str, int]:
    """Compiled signatures of every numba kernel of the package loaded so far."""
    import importlib
    import sys

    out = {}
    for name in [m for m in sys.modules if m.startswith("mi_tspenv.") and "_kernels" in m]:
        mod = importlib.import_module(name)
        for attr in dir(mod):
            f = getattr(mod, attr)
            if hasattr(f, "signatures"):
                out[f"{name}.{attr}"] = len(f.signatures)
    return out


def test_warm_up_loads_every_kernel_the_timed_frames_use():
    """After the benchmark's warm-up, sampling frames of other sequences (at the working
    resolution and above it, frames as the workers read them: writeable float32; flame's
    first frame at 128x64 gives birth to superpixels; the paper's preset, as the sampler and
    coherence studies run it; smooth_compactness on and off, whichever is the default;
    spread_split) compiles or loads no further kernel, so no method's first timed frame pays
    numba."""
    import numpy as np

    from mi_tspenv import load_sequence
    from mi_tspenv.methods import OnlineSampler

    methods = ["tsp", "q2tree"]
    bench.warm_up(methods)
    before = _kernel_signatures()
    for name, res, work in (("room", (64, 32), None), ("room", (128, 64), 16),
                            ("flame", (128, 64), None)):
        seq = load_sequence(name, resolution=res, n_frames=3)
        frames = np.stack([seq[i] for i in range(3)])  # writeable, as np.load gives
        for m in methods:
            s = OnlineSampler(m) if work is None or m != "tsp" else OnlineSampler(m, work_rows=work)
            for f in frames:
                s.step(f, n_lights=None if m == "tsp" else 8)
        paper = OnlineSampler("tsp", preset="paper")
        # the refinement with one colour weight per label (smooth_compactness: its weights'
        # kernel, refine's array signature) and with one for every label, whichever the default
        smooth = OnlineSampler("tsp", smooth_compactness=2, smooth_rule="bright",
                               smooth_level=1, smooth_neighbours=True)
        plain = OnlineSampler("tsp", smooth_compactness=None)
        spread = OnlineSampler("tsp", spread_split=1.2, n_superpixels=230)
        for f in frames:
            for s in (paper, smooth, plain, spread):
                s.step(f)
    after = _kernel_signatures()
    assert {k: v for k, v in after.items() if v != before.get(k, 0)} == {}


def test_first_frame_above_the_working_resolution_builds_no_input_sized_direction_map(
        monkeypatch):
    """A frame above ``work_rows`` is sampled at the working resolution and lit at its own:
    nothing on the way needs the map of pixel directions at the input resolution (at 2048x1024
    it is 48 MiB and took 0.5 s of the first frame)."""
    import numpy as np

    from mi_tspenv import load_sequence, sphere
    from mi_tspenv.methods import OnlineSampler

    heights = []
    inner = sphere._directions

    def spy(height):
        heights.append(height)
        return inner(height)

    monkeypatch.setattr(sphere, "_directions", spy)
    seq = load_sequence("flame", resolution=(256, 128), n_frames=2)
    frames = [np.array(seq[i]) for i in range(2)]
    heights.clear()
    s = OnlineSampler("tsp", work_rows=32)
    for f in frames:
        assert len(s.step(f).lights) > 0
    assert heights and set(heights) == {32}


def test_first_frames_times_the_import_and_each_frame():
    """In this process (kernels cached): the import, then one figure per frame, each a
    positive number of seconds."""
    times = bench.first_frames("room", (64, 32), 2)
    assert len(times) == 3
    assert all(t >= 0 for t in times) and times[1] > 0 and times[2] > 0


def test_cold_start_compiles_into_its_own_cache_and_reads_it_back():
    """A fresh process with an empty kernel cache compiles every kernel: its first frame is
    many times the first frame of the second process, which reads the kernels the first one
    cached (in a temporary folder, not the package's: the package's cache files are left as
    they were)."""
    import mi_tspenv

    root = Path(mi_tspenv.__file__).parent
    before = sorted(p.name for p in root.rglob("*.nbi"))
    res = bench.cold_start("flame", (64, 32), 2)
    assert res.sequence == "flame" and res.resolution == [64, 32]
    assert len(res.cold_s) == len(res.warm_s) == 3
    assert res.cold_s[1] > 5 * res.warm_s[1]
    assert sorted(p.name for p in root.rglob("*.nbi")) == before
    text = bench.format_cold_start(res)
    assert "empty" in text and "filled" in text and "frame 1" in text
