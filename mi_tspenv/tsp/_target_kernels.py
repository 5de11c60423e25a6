"""Compiled kernel (numba) of :mod:`mi_tspenv.tsp.target`: the greedy merge of
:func:`~mi_tspenv.tsp.target.merge_to_target`, its heap of pairs, its union-find and its
contracted adjacency in one loop.

It follows the rules of the other kernel modules (``docs/architecture.md``): the float64
operations of the Python loop it replaced, in its order, and its matrix products through
numba's ``numpy.dot`` (``dgemv`` for the lobes, ``ddot`` for the norms, the BLAS routines
numpy's ``@`` and ``numpy.linalg.norm`` call for these shapes). One difference is left: the
pixel that holds a merged light's mean direction is found with the C library's ``atan2`` and
``acos``, where numpy's may round the last bit differently (its AVX-512 loops: about one value
in twelve differs by one unit in the last place here), so a merge could go another way only
where a mean direction lies within that of a pixel's edge. ``tests/test_kernels.py`` checks
the kernel against the Python loop on real frames.
"""

from __future__ import annotations

import heapq
import math

import numpy as np
from numba import njit


@njit(cache=True)
def _root(parent: np.ndarray, s: int) -> int:
    """The root of ``s``, halving the path on the way (as the Python loop's ``root``)."""
    while parent[s] != s:
        parent[s] = parent[parent[s]]
        s = parent[s]
    return s


@njit(cache=True)
def _merged(i: int, j: int, power: np.ndarray, mean: np.ndarray, normals: np.ndarray,
            labels: np.ndarray, height: int, centres: np.ndarray, use_centres: bool,
            parent: np.ndarray) -> tuple[np.ndarray, bool]:
    """The lobe of the light ``i`` and ``j`` merge into, at the centre of the pixel holding
    their mean direction (or at that direction), and whether that pixel is in one of them."""
    m = mean[i] + mean[j]
    norm = np.sqrt(np.dot(m, m))
    if not norm > 0:  # a black pair: no light to place
        return np.zeros(normals.shape[0]), True
    d = m / norm
    width = 2 * height
    u = math.atan2(d[0], -d[2]) / (2.0 * np.pi)
    if u < 0.0:
        u = u + 1.0
    v = math.acos(min(max(d[1], -1.0), 1.0)) / np.pi
    col = min(int(u * width), width - 1)
    row = min(int(v * height), height - 1)
    pixel = row * width + col
    at = centres[pixel] if use_centres else d
    lobe = np.maximum(np.dot(normals, at), 0.0) * (power[i] + power[j])
    r = _root(parent, labels[pixel])
    return lobe, r == i or r == j


@njit(cache=True)
def _relative_error(e: np.ndarray, ref: np.ndarray, ref_norm: float) -> float:
    """``||e - ref|| / ||ref||`` (0 for a black reference)."""
    if not ref_norm > 0:
        return 0.0
    x = e - ref
    return np.sqrt(np.dot(x, x)) / ref_norm


@njit(cache=True)
def greedy_merge(pairs: np.ndarray, costs: np.ndarray, last: np.ndarray, power: np.ndarray,
                 mean: np.ndarray, lobes: np.ndarray, total: np.ndarray, err: float,
                 ref: np.ndarray, normals: np.ndarray, labels: np.ndarray, height: int,
                 centres: np.ndarray, use_centres: bool, target: float, margin: float
                 ) -> tuple[np.ndarray, np.ndarray, float, int]:
    """Merge neighbouring strata, the pair that changes the irradiance least first, while the
    error stays at or below the target (:func:`~mi_tspenv.tsp.target.merge_to_target`).

    Parameters
    ----------
    pairs, costs
        ``(P, 2)`` int64 neighbouring strata ``i < j`` and ``(P,)`` the irradiance each merge
        changes: the heap's first entries.
    last
        ``(K,)`` int64 group of each stratum on the last frame (a pair of one group is tried
        first; a pair of two must keep the error at or below ``margin * target``).
    power, mean, lobes, total
        ``(K,)`` luminous power, ``(K, 3)`` moments, ``(K, N)`` irradiance of each stratum's
        light at the normals and ``(N,)`` their sum: updated in place as strata merge (the
        absorbing stratum's), ``total`` returned.
    err
        The error of ``total``.
    ref, normals
        ``(N,)`` the frame's irradiance at the ``(N, 3)`` normals.
    labels, height
        ``(height * 2 height,)`` stratum of every pixel of the working map.
    centres, use_centres
        ``(P, 3)`` where a light whose mean direction falls in each pixel is placed, used when
        ``use_centres`` (else at the mean direction itself).
    target, margin
        The target error and :data:`~mi_tspenv.tsp.target.NEW_MERGE_MARGIN`.

    Returns
    -------
    parent, total, err, merges
        ``(K,)`` union-find parents (each stratum's group is its root), the irradiance and
        error after the merges, and their number.
    """
    k = power.size
    parent = np.arange(k)
    version = np.zeros(k, np.int64)
    adj = np.zeros((k, k), np.bool_)
    ref_norm = np.sqrt(np.dot(ref, ref))
    heap = []
    for p in range(pairs.shape[0]):
        a, b = pairs[p, 0], pairs[p, 1]
        adj[a, b] = True
        adj[b, a] = True
        heap.append((1.0 if last[a] != last[b] else 0.0, costs[p], float(a), float(b),
                     0.0, 0.0))
    heapq.heapify(heap)
    merges = 0
    while len(heap) > 0:
        new, _, fi, fj, vi, vj = heapq.heappop(heap)
        i, j = int(fi), int(fj)
        if version[i] != vi or version[j] != vj or parent[i] != i or parent[j] != j:
            continue
        if power[i] > power[j]:  # the more powerful one absorbs the other
            i, j = j, i
        lobe, ok = _merged(i, j, power, mean, normals, labels, height, centres, use_centres,
                           parent)
        trial = total - lobes[i] - lobes[j] + lobe
        e = _relative_error(trial, ref, ref_norm)
        if not ok or e > (margin * target if new > 0.0 else target):
            continue
        total, err = trial, e
        power[j] += power[i]
        mean[j] += mean[i]
        lobes[j] = lobe
        parent[i] = j
        version[j] += 1
        for n in range(k):  # i's neighbours become j's
            if adj[i, n]:
                adj[n, i] = False
                if n != j:
                    adj[n, j] = True
                    adj[j, n] = True
        adj[j, i] = False
        adj[j, j] = False
        adj[i, :] = False
        for n in range(k):
            if adj[j, n]:
                a, b = min(j, n), max(j, n)
                lobe_ab = _merged(a, b, power, mean, normals, labels, height, centres,
                                  use_centres, parent)[0]
                delta = lobe_ab - lobes[a] - lobes[b]
                heapq.heappush(heap, (1.0 if last[a] != last[b] else 0.0,
                                      np.sqrt(np.dot(delta, delta)), float(a), float(b),
                                      float(version[a]), float(version[b])))
        merges += 1
    return parent, total, err, merges
