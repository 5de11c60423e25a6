"""Compiled kernels (numba) of :mod:`mi_tspenv.kcenter`: the first centre and the greedy
farthest-point loop (:func:`partition`, also called by the splits of
:mod:`mi_tspenv.tsp._strata_kernels`).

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


@njit(cache=True)
def partition(pts: np.ndarray, w: np.ndarray, weighted: bool, k: int,
              seeds: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`mi_tspenv.kcenter.kcenter_partition` of checked input: the first centre, when no
    seed is given, then :func:`greedy_kcenter`.

    The first centre is the point closest to the (weighted) mean direction, as the numpy code
    computed it: the mean summed row after row (as ``sum(axis=0)`` of a ``(P, 3)`` array), its
    norm the square root of ``numpy.dot(mean, mean)`` (as ``numpy.linalg.norm``), the scores
    one BLAS matrix-vector product.

    Parameters
    ----------
    pts
        ``(P, 3)`` C-contiguous float64 points, ``P >= 1``.
    w
        ``(P,)`` weights clipped at 0 (read only when ``weighted``).
    weighted
        Weighted k-center.
    k
        Centres wanted, ``1 <= k <= P``.
    seeds
        ``(m, 3)`` C-contiguous seed directions (``m`` may be 0).
    """
    n_pts = pts.shape[0]
    first = -1
    if seeds.shape[0] == 0:
        positive = False
        if weighted:
            for i in range(n_pts):
                if w[i] > 0:
                    positive = True
                    break
        mean = np.empty(3)
        for j in range(3):
            mean[j] = pts[0, j] * w[0] if positive else pts[0, j]
        for i in range(1, n_pts):
            for j in range(3):
                mean[j] += pts[i, j] * w[i] if positive else pts[i, j]
        norm = np.sqrt(np.dot(mean, mean))
        if norm > 1e-12:
            score = np.dot(pts, mean / norm)
        else:
            score = np.zeros(n_pts)
        if positive:
            for i in range(n_pts):
                if not w[i] > 0:
                    score[i] = -np.inf
        first = np.argmax(score)
    return greedy_kcenter(pts, w, weighted, k, seeds, first)
