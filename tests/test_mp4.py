"""``--mp4``'s video (:func:`mi_tspenv.render.outputs.write_mp4`): H.264 in yuv420p that a
browser's ``<video>`` plays, odd sizes padded to even, written atomically."""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

import numpy as np
import pytest

from mi_tspenv.render.outputs import write_mp4, write_png

#: Colours of the frames: a video that flickers between them.
COLOURS = ((200, 40, 40), (40, 200, 40), (40, 40, 200))


def _pngs(folder: Path, w: int = 15, h: int = 9) -> list[Path]:
    out = []
    for t, c in enumerate(COLOURS):
        p = folder / f"frame_{t:04d}.png"
        write_png(p, np.full((h, w, 3), c, np.uint8))
        out.append(p)
    return out


def _probe(video: Path) -> str:
    """ffmpeg's description of the file (``ffmpeg -i`` prints it on stderr, exits 1)."""
    import imageio_ffmpeg

    proc = subprocess.run([imageio_ffmpeg.get_ffmpeg_exe(), "-hide_banner", "-i", str(video)],
                          capture_output=True, text=True, timeout=60)
    return proc.stderr


def test_h264_yuv420p_even_size_and_content(tmp_path):
    import imageio_ffmpeg

    video = tmp_path / "sequence.mp4"
    write_mp4(video, _pngs(tmp_path), fps=12)
    info = _probe(video)
    stream = next(ln for ln in info.splitlines() if "Video:" in ln)
    assert "Video: h264" in stream and "yuv420p" in stream, stream
    assert re.search(r"\b16x10\b", stream), stream  # 15 x 9 padded to even
    gen = imageio_ffmpeg.read_frames(str(video))
    meta = gen.__next__()
    assert meta["codec"] == "h264" and tuple(meta["size"]) == (16, 10) and meta["fps"] == 12
    frames = [np.frombuffer(f, np.uint8).reshape(10, 16, 3) for f in gen]
    assert len(frames) == len(COLOURS)
    for f, c in zip(frames, COLOURS, strict=True):
        # every pixel (the padded column and row too) close to the frame's colour
        assert np.abs(f.astype(int) - np.array(c)).max() <= 12
    assert sorted(p.name for p in tmp_path.iterdir() if p.suffix == ".mp4") == ["sequence.mp4"]
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


def test_failure_leaves_no_litter_and_keeps_the_old_video(tmp_path):
    pngs = _pngs(tmp_path)
    video = tmp_path / "sequence.mp4"
    write_mp4(video, pngs)
    before = video.read_bytes()
    (tmp_path / "broken.png").write_bytes(b"not a png")
    with pytest.raises(ValueError, match="broken.png"):
        write_mp4(video, [*pngs, tmp_path / "broken.png"])
    assert video.read_bytes() == before
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".sequence.mp4")]
    with pytest.raises(ValueError, match="no frames"):
        write_mp4(tmp_path / "none.mp4", [])
    assert not (tmp_path / "none.mp4").exists()
