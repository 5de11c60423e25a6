"""Compiled kernels (numba) of :mod:`mi_tspenv.tsp.target`: the greedy merge of
:func:`~mi_tspenv.tsp.target.merge_to_target` (its heap of pairs, its union-find and its
contracted adjacency in one loop) and the greedy split of
:func:`~mi_tspenv.tsp.target.split_to_target` (its heap of strata, the 2-means cuts and the
strata's own irradiance).

It follows the rules of the other kernel modules (``docs/architecture.md``): the float64
operations of the Python loop it replaced, in its order, and its matrix products through
numba's ``numpy.dot`` (``dgemv`` for the lobes, ``ddot`` for the norms, ``dgemm`` for the
cuts' moments, ``sgemv`` on columns gathered in numpy's layout for a stratum's own irradiance:
the BLAS routines numpy's ``@`` and ``numpy.linalg.norm`` call for these shapes), numba's
``numpy.linalg.eigh`` (LAPACK's, as numpy's) and numpy's pairwise summation for ``sum``
(:func:`_pairwise_sum`). One difference is left: the pixel that holds a light's mean
direction is found with the C library's ``atan2`` and ``acos``, where numpy's may round the
last bit differently (its AVX-512 loops), so a merge or a split could go another way only
where a mean direction lies within one unit in the last place of a pixel's edge.
``tests/test_kernels.py`` checks both kernels against the Python loops on real frames.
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
def _pixel_of(d: np.ndarray, height: int) -> int:
    """The pixel (row-major) of a ``height``-row map holding the unit direction ``d``
    (``sphere.direction_to_pixel``, with the C library's ``atan2`` and ``acos``)."""
    width = 2 * height
    u = math.atan2(d[0], -d[2]) / (2.0 * np.pi)
    if u < 0.0:
        u = u + 1.0
    v = math.acos(min(max(d[1], -1.0), 1.0)) / np.pi
    return min(int(v * height), height - 1) * width + min(int(u * width), width - 1)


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
    pixel = _pixel_of(d, height)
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


@njit(cache=True)
def _pairwise_sum(a: np.ndarray) -> float:
    """``a.sum()`` of a contiguous float64 array as numpy adds it (pairwise: blocks of up to
    128 summed in 8 running sums, halves of longer runs at multiples of 8), bit for bit."""
    n = a.size
    if n < 8:
        res = 0.0
        for i in range(n):
            res += a[i]
        return res
    if n <= 128:
        r = a[:8].copy()
        i = 8
        while i < n - (n % 8):
            for j in range(8):
                r[j] += a[i + j]
            i += 8
        res = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]))
        while i < n:
            res += a[i]
            i += 1
        return res
    n2 = n // 2
    n2 -= n2 % 8
    return _pairwise_sum(a[:n2]) + _pairwise_sum(a[n2:])


@njit(cache=True)
def _own_error(cos: np.ndarray, y: np.ndarray, idx: np.ndarray, lobe: np.ndarray) -> float:
    """The norm over the normals of a stratum's own irradiance (its cells ``idx``) less its
    light's ``lobe``: numpy's ``cos[:, idx] @ y[idx].astype(float32) - lobe``, the gathered
    columns laid out as numpy lays them (Fortran order, so the same ``sgemv``)."""
    sub = np.empty((idx.size, cos.shape[0]), np.float32)
    for c in range(idx.size):
        sub[c] = cos[:, idx[c]]
    e = np.dot(sub.T, y[idx].astype(np.float32)) - lobe
    return np.sqrt(np.dot(e, e))


@njit(cache=True)
def _lit(idx: np.ndarray, p: float, y: np.ndarray, sa: np.ndarray, pix_dirs: np.ndarray,
         normals: np.ndarray, height: int, centres: np.ndarray, use_centres: bool
         ) -> np.ndarray:
    """The irradiance of a light of power ``p`` for the cells ``idx``, placed as a merged one
    (at the pixel holding their luminance-weighted mean direction)."""
    wts = np.maximum(y[idx], 0.0)
    m = np.dot(wts if _pairwise_sum(wts) > 0 else sa[idx], pix_dirs[idx])
    norm = np.sqrt(np.dot(m, m))
    if not norm > 0:
        return np.zeros(normals.shape[0])
    d = m / norm
    at = centres[_pixel_of(d, height)] if use_centres else d
    return np.maximum(np.dot(normals, at), 0.0) * p


@njit(cache=True)
def _split_in_two(d: np.ndarray, wts: np.ndarray) -> np.ndarray:
    """Sides (bool) of a weighted 2-means of the directions ``d`` ``(P, 3)``: started on the
    plane through their weighted mean across their widest spread, two Lloyd steps; an empty
    array when a side is empty."""
    m = np.dot(wts, d) / _pairwise_sum(wts)
    x = d - m
    xw = x * wts.reshape(-1, 1)
    vec = np.linalg.eigh(np.dot(xw.T, x))[1]
    side = np.dot(x, vec[:, -1]) > 0.0
    for _ in range(2):
        if side.all() or not side.any():
            return np.empty(0, np.bool_)
        ca, cb = np.dot(wts[side], d[side]), np.dot(wts[~side], d[~side])
        side = np.dot(d, ca) / np.sqrt(np.dot(ca, ca)) >= np.dot(d, cb) / np.sqrt(np.dot(cb, cb))
    if side.all() or not side.any():
        return np.empty(0, np.bool_)
    return side


@njit(cache=True)
def greedy_split(order: np.ndarray, starts: np.ndarray, power: np.ndarray, lobes0: np.ndarray,
                 total: np.ndarray, err: float, ref: np.ndarray, normals: np.ndarray,
                 cos: np.ndarray, y: np.ndarray, sa: np.ndarray, pix_dirs: np.ndarray,
                 height: int, centres: np.ndarray, use_centres: bool, target: float,
                 max_strata: int, floor_window: float, floor_gain: float
                 ) -> tuple[np.ndarray, np.ndarray, float, bool]:
    """Split strata while the error is above the target and falls
    (:func:`~mi_tspenv.tsp.target.split_to_target`, its loop).

    Parameters
    ----------
    order, starts
        The cells of stratum ``i`` are ``order[starts[i]:starts[i + 1]]`` (ascending).
    power, lobes0, total, err
        ``(K,)`` power and ``(K, N)`` irradiance of each stratum's light, their sum and its
        error.
    ref, normals
        The frame's irradiance at the normals.
    cos, y, sa, pix_dirs
        ``(N, P)`` float32 cosines, ``(P,)`` power, solid angle and ``(P, 3)`` direction of
        every cell.
    height, centres, use_centres
        As for :func:`greedy_merge`.
    target, max_strata, floor_window, floor_gain
        The target, the most strata, :data:`~mi_tspenv.tsp.target.FLOOR_WINDOW` and
        :data:`~mi_tspenv.tsp.target.FLOOR_GAIN`.

    Returns
    -------
    labels, split_of, err, floor
        ``(P,)`` int32 stratum of every cell (the split parts numbered ``K ..`` in the order
        of the splits), ``(S,)`` the stratum each split cut, the error after them and
        whether they stopped at the error's floor.
    """
    k = power.size
    n_norm = normals.shape[0]
    cap = max(max_strata, k)
    members = []
    for i in range(k):
        members.append(order[starts[i]:starts[i + 1]].copy())
    pw = np.zeros(cap)
    pw[:k] = power
    lobes = np.zeros((cap, n_norm))
    lobes[:k] = lobes0
    ref_norm = np.sqrt(np.dot(ref, ref))
    heap = [(0.0, -1.0)]
    heap.pop()
    for i in range(k):
        if members[i].size > 1:
            heap.append((-_own_error(cos, y, members[i], lobes[i]), float(i)))
    heapq.heapify(heap)
    split_of = np.empty(cap, np.int64)
    history = np.empty(cap + 1)
    history[0] = err
    splits = 0
    floor = False
    while len(heap) > 0 and err > target and len(members) < max_strata:
        i = int(heapq.heappop(heap)[1])
        idx = members[i]
        wts = np.maximum(y[idx], 0.0)
        side = _split_in_two(pix_dirs[idx], wts if _pairwise_sum(wts) > 0 else sa[idx])
        if side.size == 0:
            continue
        a, b = idx[side], idx[~side]
        ya, yb = _pairwise_sum(wts[side]), _pairwise_sum(wts[~side])
        if ya < yb:
            a, b, ya, yb = b, a, yb, ya
        pa = pw[i] * (ya / (ya + yb)) if ya + yb > 0 else pw[i] * (a.size / idx.size)
        la = _lit(a, pa, y, sa, pix_dirs, normals, height, centres, use_centres)
        lb = _lit(b, pw[i] - pa, y, sa, pix_dirs, normals, height, centres, use_centres)
        trial = total - lobes[i] + la + lb
        e = _relative_error(trial, ref, ref_norm)
        if not e < err:
            continue
        total, err = trial, e
        j = len(members)
        members[i] = a
        members.append(b)
        lobes[i] = la
        lobes[j] = lb
        pw[j] = pw[i] - pa
        pw[i] = pa
        split_of[splits] = i
        if a.size > 1:
            heapq.heappush(heap, (-_own_error(cos, y, a, lobes[i]), float(i)))
        if b.size > 1:
            heapq.heappush(heap, (-_own_error(cos, y, b, lobes[j]), float(j)))
        splits += 1
        history[splits] = err
        then = int(math.ceil((k + splits) / floor_window)) - k
        if then >= 0 and err > (1.0 - floor_gain) * history[then]:
            floor = True
            break
    labels = np.empty(y.size, np.int32)
    for j in range(len(members)):
        labels[members[j]] = j
    return labels, split_of[:splits].copy(), err, floor
