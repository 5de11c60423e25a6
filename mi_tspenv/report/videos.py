"""Side-by-side videos of a run against its reference: ``method | reference | difference``,
H.264 that a browser's ``<video>`` plays (:func:`~mi_tspenv.render.outputs.encode_mp4`).

Flicker is seen in motion: the left panel is the run, the middle one the reference, both
tone-mapped alike (no auto-exposure, so a panel flickers only where its renders do), and the
right one the absolute difference of their luminance in a fixed colour scale (inferno: black
where equal, pale yellow at :data:`DIFF_FULL` times the reference's mean luminance over the
frames shown, or more). Small films are enlarged by an integer factor (nearest neighbour) to at
least :data:`MIN_HEIGHT` rows.
"""

from __future__ import annotations

import re
from collections.abc import Iterator, Sequence
from pathlib import Path

import numpy as np

#: The difference panel's full scale, as a fraction of the reference's mean luminance.
DIFF_FULL = 0.25
#: Videos are enlarged to at least this many rows of picture.
MIN_HEIGHT = 192
#: Frame rate of the videos (a study's 30 frames loop in 2.5 s).
FPS = 12.0
#: Height of the title strip above the panels, in pixels.
HEAD = 22


def luminance(img: np.ndarray) -> np.ndarray:
    """Rec. 709 luminance of linear RGB, ``(H, W)`` float64."""
    x = np.asarray(img, dtype=np.float64)
    return 0.2126 * x[..., 0] + 0.7152 * x[..., 1] + 0.0722 * x[..., 2]


def difference_colours(img: np.ndarray, ref: np.ndarray, full: float) -> np.ndarray:
    """``|L(img) - L(ref)|`` as RGB uint8 in the inferno colour map, ``full`` and above at its
    top (non-finite pixels count as full)."""
    import cv2

    d = np.abs(luminance(img) - luminance(ref)) / max(float(full), 1e-30)
    x = np.clip(np.nan_to_num(d, nan=1.0, posinf=1.0), 0.0, 1.0)
    bgr = cv2.applyColorMap(np.round(x * 255).astype(np.uint8), cv2.COLORMAP_INFERNO)
    return bgr[..., ::-1].copy()


def _enlarge(img: np.ndarray, k: int) -> np.ndarray:
    return np.repeat(np.repeat(img, k, axis=0), k, axis=1)


def _title(strip: np.ndarray, text: str, x: int, width: int) -> None:
    import cv2

    scale = 0.42
    while scale > 0.25 and cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, scale, 1)[0][0] > \
            width - 6:
        scale -= 0.03
    cv2.putText(strip, text, (x + 3, HEAD - 7), cv2.FONT_HERSHEY_SIMPLEX, scale, (0, 0, 0), 1,
                cv2.LINE_AA)


def comparison_frame(img: np.ndarray, ref: np.ndarray, full: float, titles: Sequence[str],
                     exposure: float = 0.0, operator: str = "reinhard",
                     min_height: int = MIN_HEIGHT) -> np.ndarray:
    """One frame of the video: ``img | ref | difference`` under a strip of ``titles``.

    Parameters
    ----------
    img, ref
        Linear RGB of the run and of the reference, the same size.
    full
        The luminance difference shown at the top of the colour map.
    titles
        The three panels' titles.
    exposure, operator
        The tone mapping of the two images (:func:`~mi_tspenv.render.outputs.tonemap`).
    min_height
        Panels are enlarged by an integer factor to at least this many rows.

    Returns
    -------
    numpy.ndarray
        ``(HEAD + k H, 3 k W + 2 gaps, 3)`` uint8 RGB.
    """
    from ..render.outputs import tonemap

    if img.shape[:2] != ref.shape[:2]:
        raise ValueError(f"video: a frame of {img.shape[1]}x{img.shape[0]} against a reference "
                         f"of {ref.shape[1]}x{ref.shape[0]}")
    k = max(1, -(-int(min_height) // img.shape[0]))
    panels = [tonemap(img, exposure, operator), tonemap(ref, exposure, operator),
              difference_colours(img, ref, full)]
    panels = [_enlarge(p, k) for p in panels]
    h, w = panels[0].shape[:2]
    gap = 4
    page = np.full((HEAD + h, 3 * w + 2 * gap, 3), 255, np.uint8)
    for i, (p, title) in enumerate(zip(panels, titles, strict=True)):
        x = i * (w + gap)
        page[HEAD:, x:x + w] = p
        _title(page[:HEAD], title, x, w)
    return page


def safe_name(text: str) -> str:
    """``text`` with every character but letters, digits, ``.``, ``_`` and ``-`` replaced by
    ``_`` (a file name that needs no quoting)."""
    return re.sub(r"[^A-Za-z0-9._-]", "_", text) or "_"


def side_by_side(run_dir: str | Path, ref_dir: str | Path, out: str | Path, label: str,
                 fps: float = FPS, ref_cache: dict | None = None) -> dict | None:
    """Write the video of a run against its reference.

    Parameters
    ----------
    run_dir, ref_dir
        Run folders (``frame_%04d.exr`` and ``.json``, as ``render_seq`` writes them).
    out
        The MP4 file (written atomically).
    label
        The run's title in the video.
    fps
        Frame rate.
    ref_cache
        Optional dict that keeps the reference's frames between calls (one reference, many
        runs).

    Returns
    -------
    dict or None
        ``path``, ``frames``, ``width``, ``height`` and ``full`` (the difference's full scale),
        or None when the two folders share no frame.

    Raises
    ------
    FileNotFoundError
        When a folder is missing or holds no complete frame.
    """
    from ..render.outputs import encode_mp4
    from .evaluate import load_run

    run, ref = load_run(run_dir), load_run(ref_dir, "reference")
    frames = sorted(set(run.frames) & set(ref.frames))
    if not frames:
        return None
    cache = {} if ref_cache is None else ref_cache

    def ref_image(t: int) -> np.ndarray:
        if t not in cache:
            cache[t] = ref.image(t)
        return cache[t]

    mean = float(np.mean([luminance(ref_image(t)).mean() for t in frames]))
    full = DIFF_FULL * mean if np.isfinite(mean) and mean > 0 else 1.0
    exposure = float(ref.info.get("exposure") or 0.0)
    operator = str(ref.info.get("tonemap") or "reinhard")
    titles = (label, "reference", f"|difference| (top: {DIFF_FULL:.0%} of mean)")
    shape: list[tuple[int, ...]] = []

    def images() -> Iterator[np.ndarray]:
        for t in frames:
            page = comparison_frame(run.image(t), ref_image(t), full, titles, exposure, operator)
            shape.append(page.shape)
            yield page

    encode_mp4(out, images(), fps)
    return {"path": str(out), "frames": len(frames), "width": shape[0][1] + shape[0][1] % 2,
            "height": shape[0][0] + shape[0][0] % 2, "full": full}
