"""Side-by-side videos (run | reference | difference): the frames they are made of."""

from __future__ import annotations

import json

import numpy as np
import pytest

from mi_tspenv.report import videos


def test_comparison_frame_layout_and_colours():
    img = np.zeros((8, 16, 3), np.float32)
    img[:, 8:] = 1.0  # right half brighter than the reference
    ref = np.zeros((8, 16, 3), np.float32)
    page = videos.comparison_frame(img, ref, full=0.5, titles=("tsp", "reference", "diff"))
    k = -(-videos.MIN_HEIGHT // 8)
    assert page.shape == (videos.HEAD + 8 * k, 3 * 16 * k + 2 * 4, 3) and page.dtype == np.uint8
    body = page[videos.HEAD:].astype(int)
    w = 16 * k
    left, mid, right = body[:, :w], body[:, w + 4:2 * w + 4], body[:, 2 * w + 8:]
    assert (left[:, : 8 * k] == 0).all() and (left[:, 8 * k:] > 100).all()
    assert (mid == 0).all()
    black = videos.difference_colours(ref[:1, :1], ref[:1, :1], 0.5)[0, 0]
    top = videos.difference_colours(img[:1, 8:9], ref[:1, :1], 0.5)[0, 0]
    assert (right[:, : 8 * k] == black).all() and (right[:, 8 * k:] == top).all()
    assert top.astype(int).sum() > 500 and black.astype(int).sum() < 30  # pale yellow, black
    # the title strip holds dark text pixels over each panel
    strip = page[:videos.HEAD].astype(int).sum(axis=2)
    for x in (0, w + 4, 2 * w + 8):
        assert (strip[:, x:x + w] < 300).any()
    with pytest.raises(ValueError, match="video"):
        videos.comparison_frame(img, ref[:4], 0.5, ("a", "b", "c"))


def test_difference_scale_and_bad_pixels():
    ref = np.full((1, 3, 3), 1.0, np.float32)
    img = np.array([[[1.0] * 3, [1.25] * 3, [np.nan] * 3]], np.float32)
    d = videos.difference_colours(img, ref, full=0.5).astype(int)
    top = videos.difference_colours(np.full((1, 1, 3), 2.0), np.zeros((1, 1, 3)), 1.0)[0, 0]
    assert d[0, 0].sum() < d[0, 1].sum() < top.sum() and (d[0, 2] == top).all()


def test_safe_name():
    assert videos.safe_name("flame-spheres_tsp-lights-x1") == "flame-spheres_tsp-lights-x1"
    assert videos.safe_name("my<run>/é") == "my_run___"


def _run(path, values):
    from mi_tspenv.frameio import write_exr

    path.mkdir()
    for t, v in values.items():
        write_exr(path / f"frame_{t:04d}.exr", np.full((6, 10, 3), v, np.float32))
        (path / f"frame_{t:04d}.json").write_text(json.dumps({"frame": t}))
    return path


def test_side_by_side_common_frames_only(tmp_path):
    ref = _run(tmp_path / "ref", {0: 0.5, 1: 0.5, 2: 0.5})
    run = _run(tmp_path / "run", {1: 0.6, 2: 0.7, 5: 0.1})
    out = tmp_path / "v" / "run.mp4"
    out.parent.mkdir()
    info = videos.side_by_side(run, ref, out, "run")
    assert info["frames"] == 2 and out.is_file()
    assert info["full"] == pytest.approx(videos.DIFF_FULL * 0.5, rel=1e-6)
    assert (info["width"], info["height"]) == (3 * 10 * 32 + 8, videos.HEAD + 6 * 32)
    lonely = _run(tmp_path / "lonely", {7: 0.5})
    assert videos.side_by_side(lonely, ref, tmp_path / "v" / "x.mp4", "x") is None
    assert sorted(p.name for p in out.parent.iterdir()) == ["run.mp4"]
