"""Seam-aware dense optical flow between lat-long HDR frames, and warping of label maps.

The flow is OpenCV's DIS (dense inverse search) on a log tone-mapped luminance image. Longitude
wraps, so both frames are padded with columns from the opposite side of the seam before the flow
is computed and the padding is cropped afterwards: content crossing u = 0 is followed.
"""

from __future__ import annotations

import threading
from functools import cache

import numpy as np

from ..sphere import luminance, row_solid_angles

#: OpenCV's DIS needs images of at least 8 rows: smaller frames are enlarged (pixel repeat) to
#: at least this many rows for the flow, and the flow is averaged back.
MIN_FLOW_ROWS = 16
#: DIS computes its finest level at about this many rows (see :func:`backward_flow`): 32, as
#: DIS ``medium`` (finest level at half resolution) does on the 128x64 frames of the studies,
#: for the 256x128 working frames too (was 64: a 64-row level there; ``SuperpixelParams``).
FLOW_ROWS = 32
#: Tone-mapped levels (of 255) above which a pixel counts as mismatched in :func:`flow_residual`.
RESIDUAL_LEVELS = 32


@cache
def _kernels():
    """:mod:`._flow_kernels`, imported on the first call (numba loads lazily) and kept: an import
    statement in each function that uses a kernel cost 2-4 us a call, tens of calls a frame."""
    from . import _flow_kernels

    return _flow_kernels


def log_level(values: np.ndarray, ref: float) -> np.ndarray:
    """``log(1 + values / ref)`` in float32, with numpy's vectorised float32 ``log``.

    A new array of ``values``' shape, its argument ``1 + values / ref`` computed in one pass
    (:func:`~mi_tspenv.tsp._flow_kernels.log_argument`). float32's ``log`` of ``1 + x``
    instead of float64's ``log1p``: 0.2 against 0.6 ms for the 98k colour values of a 256x128
    frame (``log1p`` has no vectorised loop; float32's is no faster than float64's). The
    error, at most
    9.5e-7 absolute against float64's ``log1p`` on the colour values of the flame, room and
    sunsky frames at 256x128, is far below what the values are compared with: the tone map's
    255 levels (:func:`tone_map_pair`; 0-7 of 458,752 levels differ on those frames), the
    SLIC distance, the birth and death contrasts (:mod:`.superpixels`).
    """
    log_argument = _kernels().log_argument

    # a ratio beyond float32's range (only where ref is tiny next to values near float32's
    # largest) would be inf: log(1 + 3e38) = 88.6 instead of float64's log1p
    level = log_argument(np.ascontiguousarray(values), np.float32(ref)).reshape(np.shape(values))
    return np.log(level, out=level)


def tone_map_pair(prev: np.ndarray, cur: np.ndarray,
                  luminances: tuple[np.ndarray, np.ndarray] | None = None
                  ) -> tuple[np.ndarray, np.ndarray]:
    """8-bit log-luminance images of two frames, on one shared scale.

    A shared scale keeps brightness constancy (what optical flow assumes) wherever the radiance
    itself did not change. ``luminances``: the frames' ``(H, W)`` luminance, when already
    computed.
    """
    kernels = _kernels()
    median_and_max = kernels.median_and_max
    scale_to_u8 = kernels.scale_to_u8

    lp, lc = luminances if luminances is not None else (luminance(prev), luminance(cur))
    # numpy.median of both frames' luminances, bit for bit, and their largest
    median, largest = median_and_max(lp.ravel(), lc.ravel())
    ref = max(float(median), 1e-8)
    top = float(log_level(np.array([largest]), ref)[0])
    scale = 255.0 / max(top, 1e-6)
    return scale_to_u8(log_level(lp, ref), scale), scale_to_u8(log_level(lc, ref), scale)


#: This thread's DIS instances, by (preset, height, flow_rows, refinement, stride, descent): see
#: :func:`_dis`.
_DIS_INSTANCES = threading.local()


def _dis(preset: str, height: int, flow_rows: int | None, refinement: int | None = None,
         stride: int | None = None, descent: int | None = None):
    """A DIS instance of the preset, its finest level coarsened to about ``flow_rows`` rows
    of an image ``height`` rows high (never finer than the preset's own), with ``refinement``
    variational refinement iterations per level, patch stride ``stride`` and ``descent``
    gradient descent iterations per patch (each None: the preset's).

    Made once per thread and kept: a DIS instance holds no state from one ``calc`` to the next
    (without an initial flow, as here), so a kept one gives the flow a new one would, bit for
    bit, without the new instance and its buffers on every frame (``tests/test_tsp.py``)."""
    key = (preset, height, flow_rows, refinement, stride, descent)
    kept = vars(_DIS_INSTANCES)
    if key not in kept:
        kept[key] = _new_dis(preset, height, flow_rows, refinement, stride, descent)
    return kept[key]


def _new_dis(preset: str, height: int, flow_rows: int | None, refinement: int | None = None,
             stride: int | None = None, descent: int | None = None):
    """A new DIS instance (see :func:`_dis`)."""
    import cv2

    presets = {
        "ultrafast": cv2.DISOPTICAL_FLOW_PRESET_ULTRAFAST,
        "fast": cv2.DISOPTICAL_FLOW_PRESET_FAST,
        "medium": cv2.DISOPTICAL_FLOW_PRESET_MEDIUM,
    }
    if preset not in presets:
        raise ValueError(f"flow_preset: unknown {preset!r} (choose from {', '.join(presets)})")
    dis = cv2.DISOpticalFlow_create(presets[preset])
    if flow_rows is not None and height > flow_rows:
        dis.setFinestScale(max(dis.getFinestScale(), int(np.log2(height / flow_rows))))
    if refinement is not None:
        dis.setVariationalRefinementIterations(int(refinement))
    if stride is not None:
        dis.setPatchStride(int(stride))
    if descent is not None:
        dis.setGradientDescentIterations(int(descent))
    return dis


def _serial_calc(dis, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``dis.calc(a, b, None)`` on this thread alone: OpenCV's thread count is 1 during the
    call and restored after it. DIS's stripes do not depend on the thread count (the same flow
    on 1, 2 or 3 threads); OpenCV's workers, like numba's OpenMP ones
    (``docs/architecture.md``), spin after each parallel region, which on the shared 2-core
    machine cost more than they gave (flame's DIS at 256x128: 2.7 ms CPU and 2.1 ms wall on
    2 threads, 1.7 and 1.7 on 1, at load 4.5). Threads calling this at once may leave the
    count at 1 (each restores what it found): no result depends on it."""
    import cv2

    threads = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        return dis.calc(a, b, None)
    finally:
        cv2.setNumThreads(threads)


def backward_flow(prev: np.ndarray, cur: np.ndarray, preset: str = "medium",
                  tone_mapped: tuple[np.ndarray, np.ndarray] | None = None,
                  flow_rows: int | None = FLOW_ROWS, refinement: int | None = None,
                  stride: int | None = None, descent: int | None = None,
                  pad: float | None = None) -> np.ndarray:
    """Dense flow from the current frame back to the previous one, seam-aware.

    Parameters
    ----------
    prev, cur
        ``(H, W, 3)`` frames.
    preset
        DIS preset: ``ultrafast``, ``fast`` or ``medium``.
    tone_mapped
        :func:`tone_map_pair` of the two frames, when already computed.
    flow_rows
        DIS estimates the flow coarse to fine and upsamples its finest level to the full
        resolution; its finest level is made no finer than about this many rows (scale
        ``2^-floor(log2(H / flow_rows))``, or the preset's own when coarser), so the flow costs
        about the same at every resolution and follows motion at the same angular detail.
        With the default 32, frames up to 64 rows keep the presets' own levels (``medium``:
        half resolution) and the 256x128 working frames (``work_rows``) get a level of 32
        rows too, a quarter of their rows (64 before Dec 23). None: the
        preset's levels at every resolution.
    refinement, stride, descent
        DIS's variational refinement iterations per level, patch stride (pixels between the
        patches it matches) and gradient descent iterations per patch; None: the preset's
        (``medium``: 5, 3 and 25).
    pad
        Columns copied from across the seam onto each side of both images before the flow,
        as a fraction of the width (at least 4 columns); None: an eighth (``W // 8``).

    Returns
    -------
    ndarray
        ``(H, W, 2)`` float32 ``(dx, dy)`` in pixels: the content at pixel ``(r, c)`` of ``cur``
        was at ``(r + dy, c + dx)`` of ``prev`` (columns modulo W).
    """
    gp, gc = tone_mapped if tone_mapped is not None else tone_map_pair(prev, cur)
    h0 = gc.shape[0]
    up = -(-MIN_FLOW_ROWS // h0) if h0 < 8 else 1
    if up > 1:
        gp, gc = (np.repeat(np.repeat(g, up, axis=0), up, axis=1) for g in (gp, gc))
    w = gc.shape[1]
    pad = max(w // 8 if pad is None else int(round(w * pad)), 4)
    def wrap(img: np.ndarray) -> np.ndarray:
        return np.ascontiguousarray(np.concatenate([img[:, -pad:], img, img[:, :pad]], axis=1))
    dis = _dis(preset, gc.shape[0], flow_rows, refinement, stride, descent)
    flow = _serial_calc(dis, wrap(gc), wrap(gp))
    flow = flow[:, pad : pad + w]
    if up > 1:
        flow = flow.reshape(h0, up, w // up, up, 2).mean(axis=(1, 3)) / up
    return np.ascontiguousarray(flow, dtype=np.float32)


def still_pair(tone_mapped: tuple[np.ndarray, np.ndarray], fraction: float, levels: int,
               largest: int) -> bool:
    """Whether two frames look still: at most ``fraction`` of the pixels of
    :func:`tone_map_pair`'s images differ by more than ``levels`` (of 255), and none by more
    than ``largest`` (``SuperpixelParams.flow_still``)."""
    gp, gc = tone_mapped
    d = np.abs(gp.astype(np.int16) - gc.astype(np.int16))
    return bool(d.max() <= largest and np.count_nonzero(d > levels) <= fraction * d.size)


def flow_residual(prev: np.ndarray, cur: np.ndarray, flow: np.ndarray,
                  levels: int = RESIDUAL_LEVELS,
                  tone_mapped: tuple[np.ndarray, np.ndarray] | None = None) -> float:
    """Fraction of the sphere where the flow does not explain the current frame.

    The previous frame's tone-mapped image (:func:`tone_map_pair`, the images the flow is
    computed on) is pulled onto the current frame along the backward flow; a pixel is
    mismatched where it then differs from the current image by more than ``levels`` of 255.
    After a scene cut or a motion the flow could not follow (a fast turn), most of the sphere
    is mismatched; lights switching or a moving sun mismatch only a small part of it.
    ``tone_mapped``: :func:`tone_map_pair` of the two frames, when already computed.

    Returns
    -------
    float
        Solid-angle weighted fraction of mismatched pixels, in ``[0, 1]``.
    """
    gp, gc = tone_mapped if tone_mapped is not None else tone_map_pair(prev, cur)
    mismatch_rows = _kernels().mismatch_rows

    bad = mismatch_rows(np.ascontiguousarray(gp), np.ascontiguousarray(gc),
                        np.ascontiguousarray(flow), int(levels))
    return _mismatched_fraction(bad, gc.shape[1])


def _mismatched_fraction(bad: np.ndarray, width: int) -> float:
    """Solid-angle weighted fraction of the sphere of ``bad`` mismatched pixels per row."""
    sa = row_solid_angles(bad.size)
    return float((bad * sa).sum() / (sa.sum() * width))


def flow_checks(flow: np.ndarray, tone_mapped: tuple[np.ndarray, np.ndarray],
                gate_min: float, levels: int = RESIDUAL_LEVELS
                ) -> tuple[float, np.ndarray, int, int]:
    """What the superpixels check of a backward flow, in one pass over it
    (:func:`~mi_tspenv.tsp._flow_kernels.flow_checks`): :func:`flow_residual`, the length of
    every vector (``numpy.hypot``) and, over the vectors of at least ``gate_min`` pixels, the
    sums of ``|cur - prev|`` and of ``|cur - prev along the flow|`` on the
    :func:`tone_map_pair` images (``SuperpixelParams.flow_gate``; 0 and 0 where there is no
    such vector). Returns ``(residual, length, still, moved)``."""
    checks = _kernels().flow_checks

    gp, gc = tone_mapped
    flow = np.ascontiguousarray(flow)
    bad, length, still, moved = checks(np.ascontiguousarray(gp), np.ascontiguousarray(gc),
                                       flow, int(levels), flow.dtype.type(gate_min))
    return _mismatched_fraction(bad, gc.shape[1]), length, int(still), int(moved)


def flow_difference(flow: np.ndarray, tone_mapped: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    """``(H, W)`` int64: the current tone-mapped image minus the previous one pulled along the
    backward flow; :func:`flow_residual` counts the pixels where it exceeds ``levels`` in
    magnitude. ``tone_mapped``: :func:`tone_map_pair` of the two frames."""
    pulled_difference = _kernels().pulled_difference

    gp, gc = tone_mapped
    return pulled_difference(np.ascontiguousarray(gp), np.ascontiguousarray(gc),
                             np.ascontiguousarray(flow))


def warp_labels(labels: np.ndarray, flow: np.ndarray) -> np.ndarray:
    """Pull a label map of the previous frame onto the current one along a backward flow.

    Each pixel of the current frame takes the label of the previous frame's pixel its content
    came from (nearest). Columns wrap at the seam; a row beyond a pole continues on the other
    side of the pole, half a turn away.
    """
    warp_nearest = _kernels().warp_nearest

    return warp_nearest(np.ascontiguousarray(labels), np.ascontiguousarray(flow))
