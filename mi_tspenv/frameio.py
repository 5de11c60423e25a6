"""Reading and writing HDR image files: OpenEXR and Radiance ``.hdr`` frames, and resampling.

The lowest layer of the input side: :mod:`mi_tspenv.sequence` (what a sequence is) and the
generators that read a source map (``turntable``) use it; the render outputs write with it.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from .fileio import atomic_path

#: File suffixes read as frames.
FRAME_SUFFIXES = (".exr", ".hdr")


def read_frame(path: str | os.PathLike) -> np.ndarray:
    """Read one HDR image (OpenEXR or Radiance ``.hdr``) as ``float32 (H, W, 3)`` linear RGB.

    Raises
    ------
    FileNotFoundError
        When the file does not exist.
    ValueError
        When the file cannot be decoded, or has no RGB (or one luminance) channel.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such file")
    suffix = path.suffix.lower()
    try:
        if suffix == ".exr":
            img = _read_exr(path)
        elif suffix == ".hdr":
            import cv2

            bgr = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
            if bgr is None:
                raise ValueError("OpenCV could not decode it")
            img = bgr[..., ::-1] if bgr.ndim == 3 else bgr
        else:
            raise ValueError(f"unsupported format {suffix!r} (use .exr or .hdr)")
    except ValueError as e:
        raise ValueError(f"{path}: {e}") from None
    except Exception as e:  # noqa: BLE001 - decoder errors of every kind
        raise ValueError(f"{path}: cannot read ({type(e).__name__}: {e})") from None
    img = np.asarray(img, dtype=np.float32)
    if img.ndim == 2:
        img = np.repeat(img[..., None], 3, axis=2)
    elif img.shape[2] == 1:
        img = np.repeat(img, 3, axis=2)
    elif img.shape[2] >= 3:
        img = img[..., :3]
    else:
        raise ValueError(f"{path}: expected RGB or one-channel data, got {img.shape[2]} channels")
    return np.ascontiguousarray(img)


def _read_exr(path: Path) -> np.ndarray:
    import OpenEXR

    with OpenEXR.File(str(path)) as f:
        channels = f.parts[0].channels
        if "RGB" in channels or "RGBA" in channels:
            return np.asarray(channels.get("RGB", channels.get("RGBA")).pixels)
        names = {k.split(".")[-1]: k for k in channels}
        if all(c in names for c in "RGB"):
            return np.stack([channels[names[c]].pixels for c in "RGB"], axis=-1)
        for single in ("Y", "L", "A"):
            if single in names:
                return np.asarray(channels[names[single]].pixels)
        raise ValueError(f"no RGB or Y channels (has {sorted(channels)})")


def write_exr(path: str | os.PathLike, image: np.ndarray, half: bool = False) -> None:
    """Write ``(H, W, 3)`` linear RGB to an OpenEXR file atomically (temporary file, rename)."""
    import OpenEXR

    path = Path(path)
    data = np.ascontiguousarray(image[..., :3], dtype=np.float16 if half else np.float32)
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    with atomic_path(path, suffix=".exr") as tmp, OpenEXR.File(header, {"RGB": data}) as f:
        f.write(tmp)


def resample(frame: np.ndarray, resolution: tuple[int, int]) -> np.ndarray:
    """Resample a lat-long frame to ``(W, H)``: area average to shrink, bilinear to grow."""
    import cv2

    w, h = resolution
    if frame.shape[1] == w and frame.shape[0] == h:
        return frame
    interp = cv2.INTER_AREA if w < frame.shape[1] else cv2.INTER_LINEAR
    return np.ascontiguousarray(cv2.resize(frame, (w, h), interpolation=interp), np.float32)
