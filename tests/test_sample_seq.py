"""End-to-end tests of ``scripts/sample_seq.py`` (``mi_tspenv.cli.sample_seq``): the sample pass
fills the light-set store that renders read."""

from __future__ import annotations

import json
import signal

import numpy as np
import pytest

import mi_tspenv
from mi_tspenv.cli import sample_seq
from mi_tspenv.sample_pass import SampleConfig, open_store

ARGS = ["--sequence", "flame", "--n-frames", "6", "--env-res", "64x32", "--quiet"]


def run(tmp_path, *extra, store="store"):
    return sample_seq.main([*ARGS, "--out", str(tmp_path), "--cache-dir",
                            str(tmp_path.parent / store), *extra])


def stored(tmp_path, method="tsp", n_lights=None, store="store"):
    return open_store(SampleConfig("flame", method, n_lights=n_lights, env_resolution=(64, 32),
                                   n_frames=6, store=str(tmp_path.parent / store)))


def test_writes_store_json_figures_and_summary(tmp_path):
    assert run(tmp_path, "--figures", "3") == 0
    store = stored(tmp_path)
    for t in range(6):
        info = json.loads((tmp_path / f"frame_{t:04d}.json").read_text())
        fl = store.load(t)
        assert info["frame"] == t and info["lights"] == len(fl.lights) > 0
        assert fl.labels.shape == (32, 64)
    for name in ("superpixels", "merge_split", "mapped"):
        assert (tmp_path / "figures" / f"{name}_0003.png").is_file()
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["frames"] == 6 and 0 < summary["ids_kept_mean"] <= 1
    assert json.loads((tmp_path / "run.json").read_text())["method"] == "tsp"
    assert not list(tmp_path.glob("lights_*.npz")), "light sets belong in the store"


def test_same_light_sets_as_the_api(tmp_path):
    assert run(tmp_path, "--figures", "0") == 0
    seq = mi_tspenv.load_sequence("flame", (64, 32), n_frames=6)
    store = stored(tmp_path)
    for t, res in enumerate(mi_tspenv.sample_sequence(seq, "tsp")):
        fl = store.load(t)
        np.testing.assert_array_equal(fl.lights.ids, res.lights.ids)
        np.testing.assert_array_equal(fl.lights.power, res.lights.power)


def test_an_interrupted_run_resumes_to_the_same_result(tmp_path, monkeypatch, capsys):
    full = tmp_path / "full"
    assert run(full, "--figures", "0", store="s_full") == 0
    part = tmp_path / "part"
    step = mi_tspenv.OnlineSampler.step
    calls = {"n": 0}

    def interrupted_step(self, frame, n_lights=None):  # Ctrl-C while frame 2 is sampled
        calls["n"] += 1
        if calls["n"] == 3:
            signal.raise_signal(signal.SIGINT)
        return step(self, frame, n_lights)

    monkeypatch.setattr(mi_tspenv.OnlineSampler, "step", interrupted_step)
    assert run(part, "--figures", "0", "--checkpoint-every", "100", store="s_part") == 130
    store = stored(part, store="s_part")
    assert store.missing(range(6)) == [3, 4, 5]
    assert store.load_checkpoint()[0] == 3  # written at exit, not only every 100 frames
    monkeypatch.setattr(mi_tspenv.OnlineSampler, "step", step)
    before = store.path(0).stat().st_mtime_ns
    capsys.readouterr()
    assert run(part, "--figures", "0", store="s_part") == 0
    assert "3 frames sampled into the store, 3 already there (3 sampler steps from frame 3)" \
        in capsys.readouterr().err
    assert store.path(0).stat().st_mtime_ns == before  # not recomputed
    ref = stored(full, store="s_full")
    for t in range(6):
        a, b = ref.load(t), store.load(t)
        np.testing.assert_array_equal(a.lights.ids, b.lights.ids)
        np.testing.assert_array_equal(a.lights.power, b.lights.power)
        np.testing.assert_array_equal(a.labels, b.labels)


def test_offline_and_baseline_methods(tmp_path):
    assert run(tmp_path / "sts", "--method", "sts", "--n-lights", "16", "--figures", "2") == 0
    assert json.loads((tmp_path / "sts" / "frame_0005.json").read_text())["lights"] == 16
    assert len(stored(tmp_path / "sts", "sts", 16).load(5).lights) == 16
    assert run(tmp_path / "mc", "--method", "mediancut", "--n-lights", "8") == 0
    assert (tmp_path / "mc" / "figures" / "strata_0000.png").is_file()


@pytest.mark.parametrize("extra, needle", [
    (["--method", "nope"], "--method"),
    (["--frames", "4:2"], "--frames"),
    (["--frames", "0:99"], "--frames"),
    (["--env-res", "64x64"], "resolution"),
    (["--params", "frobnicate=1"], "frobnicate"),
    (["--checkpoint-every", "0"], "--checkpoint-every"),
    (["--cache-dir", "none"], "--cache-dir"),
])
def test_bad_input_exits_2_with_one_line(tmp_path, capsys, extra, needle):
    assert run(tmp_path, *extra) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and needle in err[0]


def test_out_is_checked_before_the_pass(tmp_path, capsys):
    """An --out that holds the input frames, or lies under a file, fails before any sampling."""
    from mi_tspenv.frameio import write_exr

    frames = tmp_path / "frames"
    frames.mkdir()
    for i in range(2):
        write_exr(frames / f"f_{i:04d}.exr", np.full((8, 16, 3), 1.0 + i, np.float32))
    (tmp_path / "a_file").write_text("x")
    for out, needle in ((frames, "holds the input file f_0000.exr"),
                        (tmp_path / "a_file" / "o", "lies under the file")):
        status = sample_seq.main(["--sequence", str(frames), "--cache-dir",
                                  str(tmp_path / "store"), "--out", str(out), "--quiet"])
        err = capsys.readouterr().err.strip().splitlines()
        assert status == 2 and len(err) == 1 and needle in err[0], err
        assert not (tmp_path / "store").exists()  # nothing sampled
    assert sorted(p.name for p in frames.iterdir()) == ["f_0000.exr", "f_0001.exr"]
    assert sample_seq.main(["--sequence", "flame", "--n-frames", "2", "--env-res", "32x16",
                            "--cache-dir", str(tmp_path / "s2"), "--out", str(tmp_path / "o"),
                            "--figures", "x", "--quiet"]) == 2
    assert "--figures" in capsys.readouterr().err


def test_reports_of_another_run_or_input_are_not_mixed(tmp_path, capsys):
    """--out holds the reports of one run: another method, or changed frames, are refused."""
    from mi_tspenv.frameio import write_exr

    frames = tmp_path / "frames"
    frames.mkdir()
    for i in range(3):
        write_exr(frames / f"f_{i:04d}.exr", np.full((8, 16, 3), 1.0 + i, np.float32))
    base = ["--sequence", str(frames), "--cache-dir", str(tmp_path / "store"), "--out",
            str(tmp_path / "o"), "--figures", "0", "--quiet"]
    assert sample_seq.main(base) == 0
    assert sample_seq.main(base) == 0  # the same run again: fine
    capsys.readouterr()
    assert sample_seq.main([*base, "--method", "sis"]) == 2
    assert "method" in capsys.readouterr().err
    write_exr(frames / "f_0001.exr", np.full((8, 16, 3), 9.0, np.float32))
    assert sample_seq.main(base) == 2
    assert "frame 1 made from other input" in capsys.readouterr().err
