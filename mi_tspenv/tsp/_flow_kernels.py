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


@njit(cache=True)
def log_argument(values: np.ndarray, ref: np.float32) -> np.ndarray:
    """``1 + min(values / ref, 3e38)`` in float32 (``values`` cast to float32 first, as
    ``numpy.divide(values, ref, dtype=numpy.float32)`` does; a nan stays nan, as under
    ``numpy.minimum``), in one pass: the argument of :func:`mi_tspenv.tsp.flow.log_level`'s
    ``log``, which stays numpy's vectorised one."""
    flat = values.ravel()
    out = np.empty(flat.size, np.float32)
    big = np.float32(3e38)
    one = np.float32(1.0)
    for i in range(flat.size):
        x = np.float32(flat[i]) / ref
        if x > big:
            x = big
        out[i] = x + one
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
    if cs < 0 or cs >= w:  # the modulo (an integer division) only off the map
        cs %= w
    return rs * w + cs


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


@njit(cache=True)
def flow_checks(prev: np.ndarray, cur: np.ndarray, flow: np.ndarray, levels: int,
                gate_min: float) -> tuple[np.ndarray, np.ndarray, int, int]:
    """In one pass: :func:`mismatch_rows`, the length of every vector (``numpy.hypot``: the
    same libm ``hypot``, in the flow's precision) and, over the pixels whose
    vector is at least ``gate_min`` long, the sums of ``|cur - prev|`` and of ``|cur - prev
    pulled along the backward flow|`` (integers: exact). ``gate_min``: a scalar of the
    flow's dtype."""
    h, w = cur.shape
    src = prev.ravel()
    bad = np.zeros(h, np.int64)
    length = np.empty((h, w), flow.dtype)
    still = 0
    moved = 0
    for r in range(h):
        for c in range(w):
            now = np.int64(cur[r, c])
            pulled = np.int64(src[_source(r, c, flow, h, w)])
            if abs(pulled - now) > levels:
                bad[r] += 1
            ln = np.hypot(flow[r, c, 0], flow[r, c, 1])
            length[r, c] = ln
            if ln >= gate_min:
                still += abs(now - np.int64(prev[r, c]))
                moved += abs(now - pulled)
    return bad, length, still, moved


@njit(cache=True)
def _select(a: np.ndarray, k: int) -> float:
    """The ``k``-th smallest value of ``a`` (Hoare's quickselect, median-of-3 pivots); ``a`` is
    reordered in place: ``a[:k]`` at or below it, ``a[k + 1:]`` at or above it."""
    lo, hi = 0, a.size - 1
    while hi > lo:
        x, y, z = a[lo], a[(lo + hi) >> 1], a[hi]
        piv = max(min(x, y), min(max(x, y), z))
        i, j = lo, hi
        while i <= j:
            while a[i] < piv:
                i += 1
            while a[j] > piv:
                j -= 1
            if i <= j:
                a[i], a[j] = a[j], a[i]
                i += 1
                j -= 1
        if k <= j:
            hi = j
        elif k >= i:
            lo = i
        else:
            return a[k]
    return a[k]


@njit(cache=True)
def _middle(a: np.ndarray, k: int, even: bool) -> float:
    """``numpy.median`` of values whose middle ones are ``a``'s ``k``-th smallest (and, when
    ``even``, its ``(k-1)``-th: their mean), ``a`` reordered."""
    hi = _select(a, k)
    if not even:
        return hi
    lo = a[0]
    for i in range(1, k):
        if a[i] > lo:
            lo = a[i]
    return (lo + hi) / 2.0


@njit(cache=True)
def median_and_max(x: np.ndarray, y: np.ndarray) -> tuple[float, float]:
    """``numpy.median(numpy.concatenate([x, y]))`` of two non-empty 1-D float64 arrays of
    finite values, bit for bit, and their largest value: the middle values are found among
    those between two values of a regular sample (about 2,000 values) around the middle rank,
    counted in one pass (which also finds the largest), and among all values when the sample
    put them outside."""
    n = x.size + y.size
    k = n // 2
    even = n % 2 == 0
    step = max(n // 2048, 1)
    sample = np.empty((x.size + step - 1) // step + (y.size + step - 1) // step)
    m = 0
    for i in range(0, x.size, step):
        sample[m] = x[i]
        m += 1
    for i in range(0, y.size, step):
        sample[m] = y[i]
        m += 1
    at = int(k / n * m)
    margin = int(2.5 * np.sqrt(m)) + 1
    r_lo, r_hi = max(at - margin, 0), min(at + margin, m - 1)
    p_lo = _select(sample, r_lo)  # the sample's values above it now after it
    p_hi = _select(sample[r_lo:], r_hi - r_lo)
    below = 0
    cand = np.empty(n + 1)
    c = 0
    top = x[0]
    for v in x:  # without branches: the comparisons are coin flips near the middle
        below += v < p_lo
        cand[c] = v
        c += (v >= p_lo) & (v <= p_hi)
        top = max(top, v)
    for v in y:
        below += v < p_lo
        cand[c] = v
        c += (v >= p_lo) & (v <= p_hi)
        top = max(top, v)
    if below <= k - (1 if even else 0) and k < below + c:  # both middle values in cand
        return _middle(cand[:c], k - below, even), top
    cand[: x.size] = x
    cand[x.size : n] = y
    return _middle(cand[:n], k, even), top
