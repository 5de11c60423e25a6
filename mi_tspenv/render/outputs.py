"""What a sequence render writes: EXR, tone-mapped PNG, JSON (all atomic) and an optional MP4.

Every file is written to a temporary file in its destination folder and renamed into place, so a
reader (or a resumed run) never sees a half-written file.
"""

from __future__ import annotations

import itertools
import os
from collections.abc import Iterable, Sequence
from pathlib import Path

import numpy as np

from ..fileio import atomic_path, atomic_write_bytes, write_json
from ..frameio import write_exr

__all__ = ["atomic_write_bytes", "write_json", "tonemap", "write_png", "write_frame",
           "frame_done", "write_mp4", "encode_mp4"]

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


#: Quality of :func:`write_mp4` on imageio-ffmpeg's 0-10 scale (8: libx264 CRF 10, close to
#: lossless, so the video shows the renders' flicker and not the codec's).
MP4_QUALITY = 8


def _read_rgb(path: str) -> np.ndarray:
    """A PNG as ``(H, W, 3)`` uint8 RGB."""
    import cv2

    img = cv2.imread(path, cv2.IMREAD_COLOR)
    if img is None:
        raise ValueError(f"mp4: {path}: not a readable image")
    return img[..., ::-1]


def write_mp4(path: str | os.PathLike, pngs: Sequence[str | os.PathLike], fps: float = 24.0
              ) -> None:
    """Encode PNG frames into an H.264 MP4 that browsers play in ``<video>``, atomically
    (:func:`encode_mp4` of the images).

    Raises
    ------
    ValueError
        When there is no frame, a frame is not a readable image, or ``fps`` is not > 0.
    OSError
        When ffmpeg fails.
    """
    pngs = [str(p) for p in pngs]
    if not pngs:
        raise ValueError("mp4: no frames to encode")
    encode_mp4(path, (_read_rgb(p) for p in pngs), fps)


def encode_mp4(path: str | os.PathLike, frames: Iterable[np.ndarray], fps: float = 24.0
               ) -> None:
    """Encode RGB frames (``(H, W, 3)`` uint8) into an H.264 MP4 that browsers play in
    ``<video>``, atomically.

    The encoder is the ffmpeg binary that imageio-ffmpeg ships: libx264, ``yuv420p``, the
    index at the front of the file (``+faststart``). yuv420p needs even dimensions, so an odd
    width or height is padded by repeating the last column or row (the pixels stay 1:1). Frames
    of another size than the first are resized to it. The video is encoded in a temporary
    folder of the system's and then copied into place (temporary file, rename), so a run killed
    or failing while encoding leaves nothing in ``path``'s folder and an earlier ``path`` intact.

    Raises
    ------
    ValueError
        When there is no frame, or ``fps`` is not > 0 (and whatever ``frames`` raises).
    OSError
        When ffmpeg fails.
    """
    import shutil
    import tempfile

    import cv2
    import imageio_ffmpeg

    if not fps > 0:
        raise ValueError(f"fps: the MP4 frame rate must be > 0, got {fps}")
    frames = iter(frames)
    first = next(frames, None)
    if first is None:
        raise ValueError("mp4: no frames to encode")
    h, w = first.shape[:2]
    pad = ((0, h % 2), (0, w % 2), (0, 0))
    with tempfile.TemporaryDirectory(prefix="mi_tspenv_mp4.") as tmpdir:
        video = os.path.join(tmpdir, "video.mp4")
        writer = imageio_ffmpeg.write_frames(
            video, (w + w % 2, h + h % 2), pix_fmt_in="rgb24", pix_fmt_out="yuv420p",
            fps=float(fps), codec="libx264", quality=MP4_QUALITY, macro_block_size=1,
            output_params=["-movflags", "+faststart"])
        try:
            writer.send(None)
            for img in itertools.chain([first], frames):
                img = np.asarray(img, dtype=np.uint8)[..., :3]
                if img.shape[:2] != (h, w):
                    img = cv2.resize(img, (w, h))
                writer.send(np.ascontiguousarray(np.pad(img, pad, mode="edge")))
            writer.close()
        except (OSError, RuntimeError, BrokenPipeError) as e:
            raise OSError(f"{path}: ffmpeg could not encode the video ({e})") from None
        finally:
            writer.close()
        with atomic_path(path, suffix=".mp4") as tmp:
            shutil.copyfile(video, tmp)
