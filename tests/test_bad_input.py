"""Bad input (issue 7): a clear exception naming the file or parameter from the API, exit 2 with
one stderr line (no traceback) from the command line; a killed render resumes identically.

Argument syntax of the two programs (``--res``, ``--frames``, ``--method``, ``--mode``...) is
also covered in ``test_render_seq.py`` and ``test_sample_seq.py``; here the files themselves are
bad (missing, unreadable, corrupt, not 2:1, changing resolution, one channel), and the render is
killed with ``--cache-dir none`` (the resumed run must recompute the online sampler's history).
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import mi_tspenv
from mi_tspenv.cli import render_seq, sample_seq
from mi_tspenv.frameio import read_frame, write_exr

ROOT = Path(__file__).resolve().parents[1]
SPHERES = ROOT / "scenes" / "spheres.xml"


def _frame(h: int = 8, value: float = 1.0) -> np.ndarray:
    f = np.full((h, 2 * h, 3), value, np.float32)
    f[h // 2, 3] = 50.0
    return f


@pytest.fixture()
def files(tmp_path):
    """A folder of good frames and one file of each kind of bad one."""
    good = tmp_path / "good"
    good.mkdir()
    for i in range(3):
        write_exr(good / f"f_{i:04d}.exr", _frame(8, 1.0 + i))
    bad = {}
    trunc = tmp_path / "truncated.exr"
    write_exr(trunc, _frame(8))
    trunc.write_bytes(trunc.read_bytes()[: trunc.stat().st_size // 2])
    bad["truncated"] = trunc
    garbage = tmp_path / "garbage.exr"
    garbage.write_bytes(b"this is not an EXR file" * 10)
    bad["garbage"] = garbage
    empty = tmp_path / "empty.exr"
    empty.write_bytes(b"")
    bad["empty"] = empty
    square = tmp_path / "square.exr"
    write_exr(square, np.ones((8, 8, 3), np.float32))
    bad["square"] = square
    mixed = tmp_path / "mixed"
    mixed.mkdir()
    write_exr(mixed / "a.exr", _frame(8))
    write_exr(mixed / "b.exr", _frame(16))
    bad["mixed"] = mixed
    # A "frame" that is a folder: exists, but cannot be read as a file.
    odd = tmp_path / "odd"
    odd.mkdir()
    write_exr(odd / "a.exr", _frame(8))
    (odd / "b.exr").mkdir()
    bad["folder_frame"] = odd
    return tmp_path, good, bad


def _one_channel_exr(path: Path, data: np.ndarray) -> None:
    import OpenEXR

    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    with OpenEXR.File(header, {"Y": np.ascontiguousarray(data, np.float32)}) as f:
        f.write(str(path))


# -- API ---------------------------------------------------------------------------------------


def test_missing_files_name_the_path(tmp_path):
    for spec in (tmp_path / "none.exr", tmp_path / "nodir" / "f_%04d.exr"):
        with pytest.raises(FileNotFoundError, match=str(spec).replace("%", ".")[:20]):
            mi_tspenv.load_sequence(str(spec))
    with pytest.raises(FileNotFoundError, match="none.exr"):
        read_frame(tmp_path / "none.exr")
    (tmp_path / "empty_dir").mkdir()
    with pytest.raises(FileNotFoundError, match="empty_dir"):
        mi_tspenv.load_sequence(str(tmp_path / "empty_dir"))


@pytest.mark.parametrize("kind", ["truncated", "garbage", "empty"])
def test_corrupt_exr_is_value_error_naming_the_file(files, kind):
    _, _, bad = files
    seq = mi_tspenv.load_sequence(str(bad[kind]))  # opening is lazy ...
    with pytest.raises(ValueError, match=bad[kind].name):
        seq[0]  # ... reading names the file


def test_unreadable_frame_names_the_file(files):
    _, _, bad = files
    seq = mi_tspenv.load_sequence(str(bad["folder_frame"]))
    assert seq[0].shape == (8, 16, 3)
    with pytest.raises((FileNotFoundError, ValueError), match="b.exr"):
        seq[1]


def test_frame_not_two_to_one(files):
    _, _, bad = files
    with pytest.raises(ValueError, match="2:1"):
        mi_tspenv.load_sequence(str(bad["square"]))[0]
    with pytest.raises(ValueError, match="2:1"):
        mi_tspenv.OnlineSampler("tsp").step(np.ones((8, 8, 3), np.float32))
    with pytest.raises(ValueError, match="RGB"):
        mi_tspenv.OnlineSampler("sis").step(np.ones((8, 16), np.float32))


def test_resolution_change_inside_a_sequence(files):
    _, _, bad = files
    seq = mi_tspenv.load_sequence(str(bad["mixed"]))
    seq[0]
    with pytest.raises(ValueError, match="b.exr|frame 1"):
        seq[1]
    # resampling every frame to one resolution is the documented way out
    seq = mi_tspenv.load_sequence(str(bad["mixed"]), resolution=(16, 8))
    assert seq[1].shape == (8, 16, 3)


def test_resolution_change_fed_to_a_sampler_restarts_it():
    for method in ("tsp", "mediancut", "sis", "hsw", "q2tree"):
        sampler = mi_tspenv.OnlineSampler(method)
        a = sampler.step(_frame(8), n_lights=4)
        b = sampler.step(_frame(16), n_lights=4)
        assert len(a.lights) and len(b.lights)
        if b.labels is not None:
            assert b.labels.shape == (16, 32)


def test_one_channel_frames_are_grey(tmp_path):
    data = np.full((8, 16), 2.0, np.float32)
    data[3, 5] = 100.0
    _one_channel_exr(tmp_path / "y.exr", data)
    frame = read_frame(tmp_path / "y.exr")
    assert frame.shape == (8, 16, 3)
    np.testing.assert_array_equal(frame[..., 0], data)
    np.testing.assert_array_equal(frame[..., 2], data)
    res = mi_tspenv.OnlineSampler("tsp").step(frame)
    assert len(res.lights) > 0


def test_frame_index_outside_the_sequence():
    seq = mi_tspenv.load_sequence("constant", resolution=(16, 8), n_frames=3)
    with pytest.raises(ValueError, match="frame 3 is outside"):
        seq[3]  # a ValueError naming the frame, and an IndexError (iteration stops on it)
    with pytest.raises(IndexError):
        seq[3]
    assert len(list(seq)) == 3


def test_unknown_names_and_parameters():
    with pytest.raises(ValueError, match="method: unknown 'nope'"):
        mi_tspenv.OnlineSampler("nope")
    with pytest.raises(ValueError, match="method: unknown 'nope'"):
        mi_tspenv.sample_sequence([_frame()], "nope")
    with pytest.raises(ValueError, match="offline"):
        mi_tspenv.OnlineSampler("sts")
    with pytest.raises(ValueError, match="envmap"):
        mi_tspenv.sample_sequence([_frame()], "envmap")
    with pytest.raises(ValueError, match="sequence 'nope'"):
        mi_tspenv.load_sequence("nope")
    with pytest.raises(ValueError, match="resolution"):
        mi_tspenv.load_sequence("flame", resolution=(30, 20))
    with pytest.raises(ValueError, match="n_frames"):
        mi_tspenv.load_sequence("sun", n_frames=0)
    with pytest.raises(ValueError, match="unknown parameter"):
        mi_tspenv.OnlineSampler("tsp", bogus=1)


def test_unknown_mode_and_frame_of_the_emitter():
    import mitsuba as mi

    base = {"type": "tspenvmap", "filename": "constant", "resolution": "16x8", "n_frames": 2,
            "cache_dir": "none"}
    with pytest.raises(Exception, match="mode: unknown 'both'"):
        mi.load_dict({**base, "mode": "both"})
    with pytest.raises(Exception, match="frame: 5 is outside"):
        mi.load_dict({**base, "frame": 5})
    with pytest.raises(Exception, match="method: unknown 'nope'"):
        mi.load_dict({**base, "method": "nope"})


# -- command line ------------------------------------------------------------------------------


def _one_line(capsys, status: int, needle: str) -> None:
    err = capsys.readouterr().err
    lines = [x for x in err.splitlines() if x.strip()]
    assert status == 2, err
    assert len(lines) == 1 and needle in lines[0] and "Traceback" not in err, err


@pytest.mark.parametrize("kind", ["truncated", "garbage", "square", "mixed", "folder_frame"])
def test_sample_seq_bad_files_exit_2(files, capsys, kind):
    tmp, _, bad = files
    status = sample_seq.main(["--sequence", str(bad[kind]), "--out", str(tmp / "o"),
                              "--figures", "0", "--quiet"])
    needle = {"square": "2:1", "mixed": "b.exr", "folder_frame": "b.exr"}.get(kind,
                                                                                bad[kind].name)
    _one_line(capsys, status, needle)


@pytest.mark.parametrize("args, needle", [
    (["--sequence", "missing_dir/f_%04d.exr"], "missing_dir"),
    (["--sequence", "nope"], "nope"),
    (["--env-res", "33x16"], "--env-res"),
    (["--frames", "x"], "--frames"),
    (["--n-frames", "0"], "--n-frames"),
])
def test_sample_seq_bad_arguments_exit_2(tmp_path, capsys, args, needle):
    argv = ["--sequence", "constant", "--out", str(tmp_path / "o"), "--quiet", *args]
    _one_line(capsys, sample_seq.main(argv), needle)


@pytest.mark.parametrize("kind", ["truncated", "garbage", "folder_frame"])
def test_render_seq_bad_files_exit_2(files, capsys, kind):
    """(A scene resamples its frames to ``env_res``, so frames that are not 2:1 or that change
    resolution are resampled there, as ``load_sequence(..., resolution=)`` does.)"""
    tmp, _, bad = files
    argv = ["--scene", str(SPHERES), "--sequence", str(bad[kind]), "--res", "8x6", "--spp",
            "1", "--out", str(tmp / "o"), "--cache-dir", "none", "--quiet"]
    needle = {"folder_frame": "b.exr"}.get(kind, bad[kind].name)
    _one_line(capsys, render_seq.main(argv), needle)


@pytest.mark.parametrize("args, needle", [
    (["--res", "16x"], "--res"),
    (["--res", "-4x4"], "--res"),
    (["--frames", "0:0"], "--frames"),
    (["--frames", "-1:2"], "--frames"),
    (["--frames", "0:50"], "frames"),
    (["--spp", "0"], "--spp"),
    (["--sequence", "no_such_builtin"], "no_such_builtin"),
])
def test_render_seq_bad_arguments_exit_2(tmp_path, capsys, args, needle):
    argv = ["--scene", str(SPHERES), "--sequence", "constant", "--n-frames", "3", "--env-res",
            "16x8", "--out", str(tmp_path / "o"), "--cache-dir", "none", "--quiet", *args]
    _one_line(capsys, render_seq.main(argv), needle)


def test_scripts_exit_2_without_traceback(tmp_path):
    """The scripts themselves, as a user runs them."""
    for script, args in (("sample_seq.py", ["--sequence", str(tmp_path / "x.exr"), "--out",
                                            str(tmp_path / "o")]),
                         ("render_seq.py", ["--scene", str(tmp_path / "none.xml")])):
        res = subprocess.run([sys.executable, str(ROOT / "scripts" / script), *args],
                             capture_output=True, text=True, timeout=120)
        lines = [x for x in res.stderr.splitlines() if x.strip()]
        assert res.returncode == 2 and len(lines) == 1, res.stderr
        assert "Traceback" not in res.stderr and ("x.exr" in lines[0] or "none.xml" in lines[0])


# -- a render killed at any moment -------------------------------------------------------------


def _run_cmd(out: Path) -> list[str]:
    return [sys.executable, str(ROOT / "scripts" / "render_seq.py"), "--scene", str(SPHERES),
            "--sequence", "cut", "--n-frames", "5", "--method", "tsp", "--res", "16x16",
            "--spp", "1", "--env-res", "32x16", "--cache-dir", "none", "--quiet", "--out",
            str(out)]


def test_killed_render_resumes_to_the_same_frames(tmp_path):
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    ref = subprocess.run(_run_cmd(tmp_path / "ref"), env=env, capture_output=True, text=True,
                         timeout=300)
    assert ref.returncode == 0, ref.stderr
    out = tmp_path / "killed"
    cmd = _run_cmd(out)
    # Kill twice: once as soon as the first frame is complete, once in the middle of a frame
    # (shortly after the next frame's files start to appear).
    for wait_for in ("frame_0000.json", "frame_0002.json"):
        proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL,
                                stderr=subprocess.DEVNULL)
        try:
            end = time.monotonic() + 240
            while not (out / wait_for).is_file():
                assert proc.poll() is None and time.monotonic() < end, "no frame appeared"
                time.sleep(0.002)
            if wait_for != "frame_0000.json":
                time.sleep(0.05)
            proc.send_signal(signal.SIGKILL)
        finally:
            proc.wait(timeout=60)
        for p in out.glob("frame_*.exr"):
            read_frame(p)  # every final file is whole
    done = len(list(out.glob("frame_*.json")))
    assert 1 <= done < 5, "the runs were not interrupted"
    res = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    for t in range(5):
        a = read_frame(tmp_path / "ref" / f"frame_{t:04d}.exr")
        b = read_frame(out / f"frame_{t:04d}.exr")
        assert np.array_equal(a, b), f"frame {t} differs after the kills"


# -- issue 13: every bad input is one line, exit 2, checked before the first frame -------------


def _no_sensor_scene(tmp_path: Path) -> Path:
    scene = tmp_path / "nosensor.xml"
    scene.write_text('<scene version="3.0.0"><emitter type="tspenvmap">'
                     '<string name="filename" value="constant"/></emitter>'
                     '<shape type="sphere"/></scene>')
    return scene


def _gap_pattern(tmp_path: Path) -> str:
    gap = tmp_path / "gap"
    gap.mkdir()
    for i in (0, 1, 3):
        write_exr(gap / f"f_{i:04d}.exr", _frame(8))
    return str(gap / "f_%04d.exr")


def _tiny_map_scene(tmp_path: Path) -> str:
    """A scene lit by a 2x1 map, not resampled."""
    path = tmp_path / "tiny_2x1.exr"
    write_exr(path, np.ones((1, 2, 3), np.float32))
    scene = tmp_path / "tiny.xml"
    scene.write_text(f'<scene version="3.0.0"><emitter type="tspenvmap">'
                     f'<string name="filename" value="{path}"/></emitter>'
                     '<sensor type="perspective"/><shape type="sphere"/></scene>')
    return str(scene)


RENDER_BAD = [
    ("out_is_a_file", lambda tmp: ["--out", str(tmp / "a_file")], "a_file is a file"),
    ("out_under_a_file", lambda tmp: ["--out", str(tmp / "a_file" / "x")],
     "lies under the file"),
    ("out_unwritable", lambda tmp: ["--out", "/proc/mi_tspenv_x"], "out: cannot write"),
    ("no_sensor", lambda tmp: ["--scene", str(_no_sensor_scene(tmp))], "no <sensor>"),
    ("envmap_on_2x1", lambda tmp: ["--method", "envmap", "--scene", _tiny_map_scene(tmp),
                                   "--sequence", str(tmp / "tiny_2x1.exr"), "--env-res", "",
                                   "--integrator", "direct"], "too small"),
    ("huge_res", lambda tmp: ["--res", "100000x100000"], "res"),
    ("fps_0", lambda tmp: ["--fps", "0", "--mp4"], "fps"),
    ("exposure_nan", lambda tmp: ["--exposure", "nan"], "exposure"),
    ("pattern_two_fields", lambda tmp: ["--sequence", str(tmp / "x_%04d_%s.exr")], "%d"),
    ("pattern_wide", lambda tmp: ["--sequence", str(tmp / "f_%0300d.exr")], "300 digits"),
    ("pattern_gap", lambda tmp: ["--sequence", _gap_pattern(tmp)], "f_0002.exr is missing"),
    ("float_count", lambda tmp: ["--params", "n_superpixels=2.5"], "n_superpixels"),
    ("not_a_bool", lambda tmp: ["--params", "track_splits=maybe"], "track_splits"),
    ("negative_iter", lambda tmp: ["--params", "max_iter=-1"], "max_iter"),
    ("bogus_preset", lambda tmp: ["--params", "flow_preset=bogus"], "flow_preset"),
    ("bad_first_frame", lambda tmp: ["--sequence", str(tmp / "garbage.exr")], "garbage.exr"),
    ("envmap_bad_first_frame", lambda tmp: ["--method", "envmap", "--integrator", "direct",
                                            "--sequence", str(tmp / "garbage.exr")],
     "garbage.exr"),
]


@pytest.mark.parametrize("case, extra, needle", RENDER_BAD, ids=[c[0] for c in RENDER_BAD])
def test_render_seq_bad_input_writes_nothing(tmp_path, capsys, case, extra, needle):
    (tmp_path / "a_file").write_text("not a folder")
    (tmp_path / "garbage.exr").write_bytes(b"not an EXR" * 20)
    out = tmp_path / "o"
    argv = ["--scene", str(SPHERES), "--sequence", "constant", "--n-frames", "3", "--env-res",
            "16x8", "--res", "8x6", "--spp", "1", "--out", str(out), "--cache-dir",
            str(tmp_path / "cache"), "--quiet"]
    args = extra(tmp_path)
    if "--env-res" in args:  # "" removes the default resampling
        i = args.index("--env-res")
        args = args[:i] + args[i + 2:]
        j = argv.index("--env-res")
        argv = argv[:j] + argv[j + 2:]
    status = render_seq.main([*argv, *args])
    err = capsys.readouterr().err
    lines = [x for x in err.splitlines() if x.strip()]
    assert status == 2, err
    assert len(lines) == 1 and needle in lines[0] and "Traceback" not in err, err
    assert len(lines[0]) < 400
    written = [p for p in out.rglob("*")] if out.is_dir() else []
    assert not out.exists() or not written, f"{case} wrote {written}"
    assert not list(tmp_path.glob(".*")), "temporary files left behind"


def test_hidden_files_are_not_frames(tmp_path):
    folder = tmp_path / "frames"
    folder.mkdir()
    for i in range(3):
        write_exr(folder / f"f_{i:04d}.exr", _frame(8, 1.0 + i))
    (folder / "._f_0001.exr").write_bytes(b"AppleDouble resource fork")
    assert len(mi_tspenv.load_sequence(str(folder))) == 3


def test_sample_seq_bad_params_exit_2_before_any_frame(tmp_path, capsys):
    for params, needle in (("n_superpixels=2.5", "n_superpixels"),
                           ("flow_preset=bogus", "flow_preset")):
        status = sample_seq.main(["--sequence", "constant", "--n-frames", "2", "--env-res",
                                  "16x8", "--cache-dir", str(tmp_path / "c"), "--quiet",
                                  "--params", params])
        _one_line(capsys, status, needle)
        assert not (tmp_path / "c").exists()


def test_atomic_writes_fsync_the_file_and_the_folder(tmp_path, monkeypatch):
    from mi_tspenv import fileio

    synced = []
    real = os.fsync

    def spy(fd):
        synced.append(os.readlink(f"/proc/self/fd/{fd}"))
        return real(fd)

    monkeypatch.setattr(os, "fsync", spy)
    fileio.atomic_write_bytes(tmp_path / "x.bin", b"data")
    assert (tmp_path / "x.bin").read_bytes() == b"data"
    assert len(synced) == 2 and synced[0].startswith(str(tmp_path / ".x.bin."))
    assert synced[1] == str(tmp_path)
