"""Compiled kernel (numba) of :mod:`mi_tspenv.kcenter`: the greedy farthest-point loop.

The rules every kernel module follows (bit for bit what the numpy code it replaced computed,
imported lazily, cached on disk) are in ``docs/architecture.md``. The dot products of a new
centre with every point are ``numpy.dot`` of the ``(P, 3)`` points and the centre, which numba
computes with the same BLAS matrix-vector product (``dgemv``) as numpy's ``pts @ pts[idx]``.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def _add(pts: np.ndarray, idx: int, best: np.ndarray, assign: np.ndarray, centers: np.ndarray,
         n_centers: int, is_center: np.ndarray) -> int:
    """Make point ``idx`` centre number ``n_centers``: every point closer to it (a larger dot
    product) than to its own centre, and ``idx`` itself, is assigned to it. Returns the new
    number of centres."""
    dot = np.dot(pts, pts[idx])
    for i in range(pts.shape[0]):
        if dot[i] > best[i] or i == idx:
            best[i] = dot[i]
            assign[i] = n_centers
    centers[n_centers] = idx
    is_center[idx] = True
    return n_centers + 1


@njit(cache=True)
def greedy_kcenter(pts: np.ndarray, w: np.ndarray, weighted: bool, k: int, seeds: np.ndarray,
                   first: int) -> tuple[np.ndarray, np.ndarray]:
    """The greedy loop of :func:`mi_tspenv.kcenter.kcenter_partition`.

    Parameters
    ----------
    pts
        ``(P, 3)`` C-contiguous float64 points.
    w
        ``(P,)`` weights, clipped at 0 (read only when ``weighted``).
    weighted
        Maximise ``w`` times the chord distance (else the plain distance).
    k
        Centres wanted, ``1 <= k <= P``.
    seeds
        ``(m, 3)`` directions snapped to their nearest point (largest dot product, the first
        at a tie) and made centres in order, a repeated or duplicate one skipped.
    first
        The first centre when no seed gave one.

    Returns
    -------
    assignment : ndarray
        ``(P,)`` int64 index of each point's centre.
    centers : ndarray
        ``(k',)`` int64 point index of each centre, in the order chosen.
    """
    n_pts = pts.shape[0]
    best = np.full(n_pts, -np.inf)
    assign = np.zeros(n_pts, np.int64)
    centers = np.empty(k, np.int64)
    is_center = np.zeros(n_pts, np.bool_)
    n = 0
    for s in range(seeds.shape[0]):
        if n >= k:
            break
        idx = np.argmax(np.dot(pts, seeds[s]))
        if not is_center[idx] and best[idx] < 1.0:
            n = _add(pts, idx, best, assign, centers, n, is_center)
    if n == 0:
        n = _add(pts, first, best, assign, centers, n, is_center)
    while n < k:
        idx = -1
        if weighted:
            top = -np.inf
            for i in range(n_pts):
                if is_center[i]:
                    continue
                d = 2.0 - 2.0 * best[i]
                score = w[i] * np.sqrt(d if d > 0.0 else 0.0)
                if idx < 0 or score > top:
                    top, idx = score, i
            if not top > 0.0:
                idx = -1
        if idx < 0:
            top = -np.inf
            for i in range(n_pts):
                if not is_center[i] and (idx < 0 or -best[i] > top):
                    top, idx = -best[i], i
        if idx < 0 or not best[idx] < 1.0:  # only duplicates of centres remain
            break
        n = _add(pts, idx, best, assign, centers, n, is_center)
    return assign, centers[:n]
