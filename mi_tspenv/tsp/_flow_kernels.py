"""Compiled kernels (numba) of :mod:`mi_tspenv.tsp.flow`: tone mapping to 8 bits and label warping
along a backward flow.

The rules every kernel module follows (bit for bit what the numpy code it replaced computed,
imported lazily, cached on disk) are in ``docs/architecture.md``.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def scale_to_u8(values: np.ndarray, scale: float) -> np.ndarray:
    """``numpy.clip(values * scale, 0, 255).astype(numpy.uint8)`` in one pass."""
    out = np.empty(values.shape, np.uint8)
    flat, dst = values.ravel(), out.ravel()
    for i in range(flat.size):
        dst[i] = np.uint8(min(max(flat[i] * scale, 0.0), 255.0))
    return out


@njit(cache=True, inline="always")
def _source(r: int, c: int, flow: np.ndarray, h: int, w: int) -> int:
    """Flat index of the previous frame's pixel that pixel ``(r, c)`` came from, along a
    backward flow (nearest; the seam wraps, a row beyond a pole continues half a turn away)."""
    rs = np.int64(np.rint(r + np.float64(flow[r, c, 1])))
    cs = np.int64(np.rint(c + np.float64(flow[r, c, 0])))
    if rs < 0:
        rs = -rs - 1
        cs += w // 2
    elif rs >= h:
        rs = 2 * h - 1 - rs
        cs += w // 2
    rs = min(max(rs, 0), h - 1)
    return rs * w + cs % w


@njit(cache=True)
def warp_nearest(labels: np.ndarray, flow: np.ndarray) -> np.ndarray:
    """Labels pulled along a backward flow, nearest pixel, seam- and pole-aware (see
    :func:`mi_tspenv.tsp.flow.warp_labels`)."""
    h, w = labels.shape
    src = labels.ravel()
    out = np.empty((h, w), labels.dtype)
    for r in range(h):
        for c in range(w):
            out[r, c] = src[_source(r, c, flow, h, w)]
    return out


@njit(cache=True)
def mismatch_rows(prev: np.ndarray, cur: np.ndarray, flow: np.ndarray,
                  levels: int) -> np.ndarray:
    """Per row, the pixels of ``cur`` that differ by more than ``levels`` from ``prev``
    pulled along the backward flow (as :func:`warp_nearest`), ``(H,)`` int64."""
    h, w = cur.shape
    src = prev.ravel()
    out = np.zeros(h, np.int64)
    for r in range(h):
        for c in range(w):
            if abs(np.int64(src[_source(r, c, flow, h, w)]) - np.int64(cur[r, c])) > levels:
                out[r] += 1
    return out


@njit(cache=True)
def pulled_difference(prev: np.ndarray, cur: np.ndarray, flow: np.ndarray) -> np.ndarray:
    """``cur`` minus ``prev`` pulled along the backward flow (as :func:`warp_nearest`),
    ``(H, W)`` int64: the pixels :func:`mismatch_rows` counts are those where its magnitude
    exceeds ``levels``."""
    h, w = cur.shape
    src = prev.ravel()
    out = np.empty((h, w), np.int64)
    for r in range(h):
        for c in range(w):
            out[r, c] = np.int64(cur[r, c]) - np.int64(src[_source(r, c, flow, h, w)])
    return out
