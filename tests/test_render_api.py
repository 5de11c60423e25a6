"""``mi_tspenv.render_sequence``: the render loop as a user calls it from Python (the same
files as ``mi-tspenv render``)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
SCENE = ROOT / "scenes" / "spheres.xml"


def test_render_sequence_as_a_user(tmp_path):
    import mi_tspenv
    from mi_tspenv.cli import render_seq
    from mi_tspenv.frameio import read_frame

    calls = []
    res = mi_tspenv.render_sequence(
        str(SCENE), str(tmp_path / "api"), sequence="flame", n_frames=8, frames="1:7:3",
        resolution=(16, 12), spp=1, env_resolution="32x16", cache_dir=str(tmp_path / "c"),
        params={"n_superpixels": 40}, progress=lambda done, total, info: calls.append(
            (done, total, None if info is None else info["frame"])))
    assert res["rendered"] == 2 and res["skipped"] == 0 and res["frames"] == 2
    assert Path(res["out"]) == tmp_path / "api" and res["mp4"] is None
    assert calls == [(0, 2, None), (1, 2, 1), (2, 2, 4)]
    record = json.loads((tmp_path / "api" / "run.json").read_text())
    assert record["resolution"] == [16, 12] and "n_superpixels=40" in record["params"]
    # the same frames as the command line renders, bit for bit
    assert render_seq.main(["--scene", str(SCENE), "--sequence", "flame", "--n-frames", "8",
                            "--frames", "1:7:3", "--res", "16x12", "--spp", "1", "--env-res",
                            "32x16", "--cache-dir", str(tmp_path / "c"), "--params",
                            "n_superpixels=40", "--out", str(tmp_path / "cli"), "-q"]) == 0
    for t in (1, 4):
        a = read_frame(tmp_path / "api" / f"frame_{t:04d}.exr")
        b = read_frame(tmp_path / "cli" / f"frame_{t:04d}.exr")
        assert a.shape == (12, 16, 3) and a.mean() > 0 and np.array_equal(a, b)
    # a rerun skips; a range object works as well
    res = mi_tspenv.render_sequence(
        str(SCENE), str(tmp_path / "api"), sequence="flame", n_frames=8, frames=range(1, 7, 3),
        resolution=(16, 12), spp=1, env_resolution=(32, 16), cache_dir=str(tmp_path / "c"),
        params={"n_superpixels": 40})
    assert res["rendered"] == 0 and res["skipped"] == 2


def test_render_sequence_bad_options(tmp_path):
    import mi_tspenv

    with pytest.raises(ValueError, match=r"unknown option\(s\) film .*valid: sequence, method"):
        mi_tspenv.render_sequence(str(SCENE), str(tmp_path / "o"), film=(16, 12))
    with pytest.raises(ValueError, match="frames: expected A:B or A:B:S"):
        mi_tspenv.render_sequence(str(SCENE), str(tmp_path / "o"), frames="1-4")
    with pytest.raises(ValueError, match="method: unknown 'nope'"):
        mi_tspenv.render_sequence(str(SCENE), str(tmp_path / "o"), method="nope")
    with pytest.raises(FileNotFoundError):
        mi_tspenv.render_sequence(str(tmp_path / "none.xml"), str(tmp_path / "o"))
    assert not (tmp_path / "o").exists()
