"""What a sequence render writes: EXR, tone-mapped PNG, JSON (all atomic) and an optional MP4.

Every file is written to a temporary file in its destination folder and renamed into place, so a
reader (or a resumed run) never sees a half-written file.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ..fileio import atomic_path, atomic_write_bytes, write_json
from ..frameio import write_exr

__all__ = ["atomic_write_bytes", "write_json", "tonemap", "write_png", "write_frame",
           "frame_done", "write_mp4"]

#: Tone-mapping operators for the PNGs.
TONEMAPS = ("reinhard", "clip")


def tonemap(image: np.ndarray, exposure: float = 0.0, operator: str = "reinhard") -> np.ndarray:
    """Linear RGB -> 8-bit sRGB, ``(H, W, 3)`` uint8.

    Parameters
    ----------
    image
        Linear radiance.
    exposure
        Exposure in stops (the image is multiplied by ``2 ** exposure`` first).
    operator
        ``reinhard`` (``x / (1 + x)`` per channel, no clipping of highlights) or ``clip``.

    Notes
    -----
    The mapping is the same for every frame (no auto-exposure), so the PNGs of a sequence flicker
    only where the renders do.
    """
    if operator not in TONEMAPS:
        raise ValueError(f"tonemap: unknown {operator!r} (choose from {', '.join(TONEMAPS)})")
    x = np.nan_to_num(np.asarray(image, dtype=np.float64)[..., :3], nan=0.0, posinf=1e6)
    x = np.maximum(x * 2.0**exposure, 0.0)
    x = x / (1.0 + x) if operator == "reinhard" else np.minimum(x, 1.0)
    srgb = np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1 / 2.4) - 0.055)
    return np.clip(np.round(srgb * 255.0), 0, 255).astype(np.uint8)


def write_png(path: str | os.PathLike, rgb8: np.ndarray) -> None:
    """Write an 8-bit RGB image as PNG, atomically."""
    import cv2

    ok, buf = cv2.imencode(".png", np.ascontiguousarray(rgb8[..., ::-1]))
    if not ok:
        raise OSError(f"{path}: PNG encoding failed")
    atomic_write_bytes(path, buf.tobytes())


def write_frame(out_dir: Path, t: int, image: np.ndarray, info: dict, exposure: float = 0.0,
                operator: str = "reinhard") -> dict:
    """Write frame ``t``: ``frame_%04d.exr``, ``.png``, then ``.json`` (last: it marks completion).

    Returns
    -------
    dict
        The JSON written (``info`` plus the file names).
    """
    stem = out_dir / f"frame_{t:04d}"
    write_exr(stem.with_suffix(".exr"), np.asarray(image, dtype=np.float32))
    write_png(stem.with_suffix(".png"), tonemap(image, exposure, operator))
    info = {**info, "exr": stem.name + ".exr", "png": stem.name + ".png"}
    write_json(stem.with_suffix(".json"), info)
    return info


def frame_done(out_dir: Path, t: int) -> bool:
    """Whether frame ``t`` is complete in ``out_dir`` (its JSON exists)."""
    return (out_dir / f"frame_{t:04d}.json").is_file()


def write_mp4(path: str | os.PathLike, pngs: Sequence[str | os.PathLike], fps: float = 24.0
              ) -> None:
    """Encode PNG frames (all of one size) into an MP4 (OpenCV ``mp4v``), atomically.

    The video is encoded in a temporary folder of the system's and then copied into place
    (temporary file, rename), so a run killed while encoding leaves nothing in ``path``'s folder.

    Raises
    ------
    ValueError
        When there is no frame, or ``fps`` is not > 0.
    OSError
        When OpenCV cannot open a video writer.
    """
    import shutil
    import tempfile

    import cv2

    pngs = [str(p) for p in pngs]
    if not pngs:
        raise ValueError("mp4: no frames to encode")
    if not fps > 0:
        raise ValueError(f"fps: the MP4 frame rate must be > 0, got {fps}")
    first = cv2.imread(pngs[0], cv2.IMREAD_COLOR)
    h, w = first.shape[:2]
    with tempfile.TemporaryDirectory(prefix="mi_tspenv_mp4.") as tmpdir:
        video = os.path.join(tmpdir, "video.mp4")
        writer = cv2.VideoWriter(video, cv2.VideoWriter_fourcc(*"mp4v"), float(fps), (w, h))
        if not writer.isOpened():
            raise OSError(f"{path}: OpenCV cannot write MP4 here")
        for p in pngs:
            img = cv2.imread(p, cv2.IMREAD_COLOR)
            if img.shape[:2] != (h, w):
                img = cv2.resize(img, (w, h))
            writer.write(img)
        writer.release()
        with atomic_path(path, suffix=".mp4") as tmp:
            shutil.copyfile(video, tmp)
