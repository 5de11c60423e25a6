"""``scripts/render_seq.py``: outputs, resuming, the ``envmap`` peer, bad input, kill and resume."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from mi_tspenv.cli.render_seq import main
from mi_tspenv.sequence import read_frame

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "scripts" / "render_seq.py"
SPHERES = ROOT / "scenes" / "spheres.xml"
TINY = ["--scene", str(SPHERES), "--sequence", "flame", "--n-frames", "12", "--env-res",
        "32x16", "--res", "16x12", "--spp", "1"]


def run(tmp_path: Path, *extra: str, out: str = "out", cache: str = "cache") -> int:
    return main([*TINY, "--out", str(tmp_path / out), "--cache-dir", str(tmp_path / cache),
                 "--quiet", *extra])


def test_writes_every_file_and_resumes(tmp_path, capsys):
    assert run(tmp_path, "--frames", "0:3", "--mp4") == 0
    out = tmp_path / "out"
    for t in range(3):
        info = json.loads((out / f"frame_{t:04d}.json").read_text())
        assert {"frame", "lights", "sample_ms", "render_ms"} <= set(info)
        assert info["frame"] == t and info["lights"] > 0 and info["render_ms"] > 0
        img = read_frame(out / f"frame_{t:04d}.exr")
        assert img.shape == (12, 16, 3) and np.isfinite(img).all() and img.mean() > 0
        assert (out / f"frame_{t:04d}.png").stat().st_size > 0
    record = json.loads((out / "run.json").read_text())
    assert record["method"] == "tsp" and record["mode"] == "lights"
    assert record["integrator"] == "manylights" and record["spp"] == 1
    assert record["resolution"] == [16, 12] and record["env_resolution"] == [32, 16]
    assert (out / "sequence.mp4").stat().st_size > 0
    assert not list(out.glob(".*")), "temporary files left behind"
    assert "3 frames rendered" in capsys.readouterr().out

    stamps = {p.name: p.stat().st_mtime_ns for p in out.glob("frame_*")}
    assert run(tmp_path, "--frames", "0:4") == 0
    assert "1 frames rendered, 3 already complete" in capsys.readouterr().out
    assert all(out.joinpath(n).stat().st_mtime_ns == m for n, m in stamps.items())
    assert (out / "frame_0003.json").is_file()
    # another setting into the same folder is refused
    assert run(tmp_path, "--frames", "0:4", "--spp", "2") == 2
    assert "spp" in capsys.readouterr().err


def test_envmap_peer_follows_the_frames(tmp_path):
    assert run(tmp_path, "--frames", "0:2", "--method", "envmap", "--spp", "4", "--seed",
               "frame") == 0
    out = tmp_path / "out"
    infos = [json.loads((out / f"frame_{t:04d}.json").read_text()) for t in range(2)]
    assert [i["method"] for i in infos] == ["envmap", "envmap"]
    assert [i["integrator"] for i in infos] == ["direct", "direct"]
    assert [i["seed"] for i in infos] == [0, 1]
    a, b = (read_frame(out / f"frame_{t:04d}.exr") for t in range(2))
    assert a.mean() > 0 and not np.array_equal(a, b)


def test_strata_mode_uses_direct(tmp_path):
    assert run(tmp_path, "--frames", "0:1", "--mode", "strata", "--spp", "4") == 0
    info = json.loads((tmp_path / "out" / "frame_0000.json").read_text())
    assert info["mode"] == "strata" and info["integrator"] == "direct"


@pytest.mark.parametrize(
    "args, needle",
    [
        (["--method", "nope"], "--method"),
        (["--mode", "both"], "--mode"),
        (["--res", "16by12"], "--res"),
        (["--res", "0x12"], "--res"),
        (["--frames", "3"], None),  # valid: one frame (checked below to succeed)
        (["--frames", "a:b"], "--frames"),
        (["--frames", "5:2"], "--frames"),
        (["--frames", "0:99"], "frames"),
        (["--env-res", "32x32"], "--env-res"),
        (["--env-res", "x16"], "--env-res"),
        (["--scene", "missing.xml"], "--scene"),
        (["--integrator", "bidir"], "--integrator"),
        (["--seed", "-1"], "--seed"),
        (["--sequence", "nowhere/f_%04d.exr"], "sequence"),
        (["--method", "envmap", "--integrator", "manylights"], "manylights"),
        (["--bogus-flag"], "unrecognized"),
        (["--params", "no_such_param=1"], "no_such_param"),
        (["--params", "novalue"], "--params"),
    ],
)
def test_bad_arguments_exit_2_with_one_line(tmp_path, capsys, args, needle):
    argv = [*TINY, "--out", str(tmp_path / "o"), "--cache-dir", str(tmp_path / "c"), "--quiet"]
    # later flags win, so the bad value replaces the good one
    status = main([*argv, *args])
    err = capsys.readouterr().err
    if needle is None:
        assert status == 0
        return
    assert status == 2
    lines = [x for x in err.splitlines() if x.strip()]
    assert len(lines) == 1 and needle in lines[0] and "Traceback" not in err, err


def test_unloadable_scene_is_bad_input(tmp_path, capsys):
    scene = tmp_path / "bad.xml"
    scene.write_text('<scene version="3.0.0"><emitter type="tspenvmap">'
                     '<string name="filename" value="flame"/></emitter>'
                     '<shape type="no_such_shape"/></scene>')
    status = main(["--scene", str(scene), "--out", str(tmp_path / "o"), "--frames", "0:1",
                   "--env-res", "32x16", "--cache-dir", "none", "--quiet"])
    err = capsys.readouterr().err
    assert status == 2 and len(err.strip().splitlines()) == 1 and "no_such_shape" in err


@pytest.mark.parametrize("name", ["spheres.xml", "grace_flame.xml", "reading_room.xml"])
def test_project_scenes_render(name):
    import mitsuba as mi

    from mi_tspenv.render.scene import SceneOverrides, load_scene

    ov = SceneOverrides(emitter={"resolution": "32x16", "n_frames": 2, "cache_dir": "none"},
                        resolution=(12, 8), spp=1)
    scene, env_id = load_scene(ROOT / "scenes" / name, ov)
    assert f"{env_id}.frame" in mi.traverse(scene)
    img = np.array(mi.render(scene))
    assert img.shape == (8, 12, 3) and np.isfinite(img).all() and img.mean() > 0


def _wait_for(path: Path, proc: subprocess.Popen, timeout: float = 120.0) -> None:
    end = time.monotonic() + timeout
    while not path.is_file():
        if proc.poll() is not None or time.monotonic() > end:
            raise AssertionError(f"{path} never appeared (rc={proc.poll()})")
        time.sleep(0.005)


def test_kill_and_resume_gives_identical_frames(tmp_path):
    n = 24
    tiny = [*TINY[:4], "--n-frames", str(n), *TINY[6:]]
    base = [sys.executable, str(SCRIPT), *tiny, "--frames", f"0:{n}", "--quiet"]
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    ref = subprocess.run([*base, "--out", str(tmp_path / "ref"), "--cache-dir",
                          str(tmp_path / "cache_ref")], env=env, capture_output=True, text=True)
    assert ref.returncode == 0, ref.stderr

    out = tmp_path / "killed"
    cmd = [*base, "--out", str(out), "--cache-dir", str(tmp_path / "cache_killed")]
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        _wait_for(out / "frame_0000.json", proc)
        proc.send_signal(signal.SIGKILL)
    finally:
        proc.wait(timeout=60)
    done = sorted(out.glob("frame_*.json"))
    assert len(done) >= 1
    if len(done) == n:
        pytest.skip("the run finished before it could be killed")
    for p in out.glob("frame_*.exr"):  # whatever was written is whole
        read_frame(p)

    res = subprocess.run(cmd, env=env, capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    assert f"{len(done)} already complete" in res.stdout
    for t in range(n):
        a = read_frame(tmp_path / "ref" / f"frame_{t:04d}.exr")
        b = read_frame(out / f"frame_{t:04d}.exr")
        assert np.array_equal(a, b), f"frame {t} differs after resuming"
        ja = json.loads((tmp_path / "ref" / f"frame_{t:04d}.json").read_text())
        jb = json.loads((out / f"frame_{t:04d}.json").read_text())
        assert ja["lights"] == jb["lights"]


# -- issue 13: the output folder never destroys inputs nor mixes two inputs' frames ------------


def _raw_exr(path: Path, frame: np.ndarray) -> None:
    """An uncompressed EXR: frames of one resolution have the same file size."""
    import OpenEXR

    header = {"compression": OpenEXR.NO_COMPRESSION, "type": OpenEXR.scanlineimage}
    with OpenEXR.File(header, {"RGB": np.ascontiguousarray(frame, np.float32)}) as f:
        f.write(str(path))


def _file_frames(folder: Path, n: int = 3, seed: int = 0) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    for i in range(n):
        f = rng.random((8, 16, 3), dtype=np.float32) * 0.3
        f[2, 3 + i] = 60.0
        _raw_exr(folder / f"frame_{i:04d}.exr", f)


def _render_files(tmp_path: Path, folder: Path, out: Path, scene: Path = SPHERES) -> int:
    return main(["--scene", str(scene), "--sequence", str(folder / "frame_%04d.exr"),
                 "--res", "8x6", "--spp", "1", "--out", str(out), "--cache-dir",
                 str(tmp_path / "cache"), "--quiet"])


def test_out_holding_the_inputs_is_refused(tmp_path, capsys):
    folder = tmp_path / "d"
    _file_frames(folder)
    before = {p.name: p.read_bytes() for p in folder.iterdir()}
    assert _render_files(tmp_path, folder, folder) == 2
    err = capsys.readouterr().err
    assert "holds the input file frame_0000.exr" in err and len(err.strip().splitlines()) == 1
    assert {p.name: p.read_bytes() for p in folder.iterdir()} == before  # untouched, no litter


def test_rerun_after_a_frame_changed_in_place_is_refused(tmp_path, capsys):
    folder, out = tmp_path / "d", tmp_path / "out"
    _file_frames(folder)
    assert _render_files(tmp_path, folder, out) == 0
    assert _render_files(tmp_path, folder, out) == 0  # the same input: every frame skipped
    assert "0 frames rendered, 3 already complete" in capsys.readouterr().out
    stamps = {p.name: p.stat().st_mtime_ns for p in out.iterdir()}
    # frame 1 rewritten with other pixels, its size and time kept (cp -p, rsync -a, tar)
    target = folder / "frame_0001.exr"
    st = target.stat()
    other = tmp_path / "other"
    _file_frames(other, seed=5)
    target.write_bytes((other / "frame_0001.exr").read_bytes())
    os.utime(target, ns=(st.st_atime_ns, st.st_mtime_ns))
    assert target.stat().st_size == st.st_size
    assert _render_files(tmp_path, folder, out) == 2
    err = capsys.readouterr().err
    assert "frame 1 made from other input" in err and len(err.strip().splitlines()) == 1
    assert {p.name: p.stat().st_mtime_ns for p in out.iterdir()} == stamps  # nothing mixed in


def test_rerun_after_the_scene_changed_is_refused(tmp_path, capsys):
    folder, out = tmp_path / "d", tmp_path / "out"
    _file_frames(folder)
    scene = tmp_path / "scene.xml"
    scene.write_text(SPHERES.read_text())
    assert _render_files(tmp_path, folder, out, scene) == 0
    scene.write_text(SPHERES.read_text().replace("</scene>", "<!-- edited -->\n</scene>"))
    assert _render_files(tmp_path, folder, out, scene) == 2
    assert "scene_digest" in capsys.readouterr().err


@pytest.mark.parametrize("argv, demo", [([], True), (["-q"], True), (["-v"], True),
                                        (["--quiet", "--verbose"], True), (["-vvv"], True),
                                        (["-qv"], True), (["--verb"], True),
                                        (["-q", "--spp", "2"], False)])
def test_no_arguments_or_only_output_flags_render_the_demo(argv, demo):
    from mi_tspenv.cli.render_seq import DEMO_SCENE, config_from_args

    _, args, is_demo = config_from_args(argv)
    assert is_demo is demo
    if demo:
        assert args.out == "out/demo" and args.frames == (0, 120, 1) and args.mp4
        assert args.scene is None and DEMO_SCENE == "grace_flame.xml"
        assert args.quiet == any(a.startswith(("-q", "--q")) for a in argv)
    else:
        assert args.out is None and args.spp == 2


def test_an_output_flag_glued_to_another_letter_is_an_error_not_the_demo():
    from mi_tspenv.cli.args import UsageError, only_output_flags
    from mi_tspenv.cli.render_seq import config_from_args

    assert not only_output_flags(["-qx"])
    with pytest.raises(UsageError, match="--quiet"):
        config_from_args(["-qx"])
