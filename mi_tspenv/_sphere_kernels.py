"""Compiled kernels (numba) of :mod:`mi_tspenv.sphere`: connected components and label adjacency
on the sphere, and a table-based ``unique``.

The rules every kernel module follows (bit for bit what the numpy code it replaced computed,
imported lazily, cached on disk) are in ``docs/architecture.md``.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def _root(parent: np.ndarray, i: int) -> int:
    while parent[i] != i:
        parent[i] = parent[parent[i]]  # path halving
        i = parent[i]
    return i


@njit(cache=True)
def _union(parent: np.ndarray, a: int, b: int) -> None:
    """Join the sets of ``a`` and ``b``; the smaller index stays the root, so every pointer
    goes to a lower index."""
    ra, rb = _root(parent, a), _root(parent, b)
    if ra < rb:
        parent[rb] = ra
    elif rb < ra:
        parent[ra] = rb


@njit(cache=True)
def sphere_components(lab: np.ndarray) -> tuple[np.ndarray, int]:
    """Connected components of every label on the sphere, numbered in the raster order of
    their first pixel.

    Parameters
    ----------
    lab
        ``(H, W)`` int64 labels. Pixels are 4-connected on the map, across the seam (column
        ``W - 1`` touches column 0) and across the poles (a pixel of the top or bottom row
        touches the one half a turn away), when their labels are equal.

    Returns
    -------
    comp : ndarray
        ``(H, W)`` int64 component of every pixel, ``0 .. n-1``.
    n : int
        Number of components.
    """
    h, w = lab.shape
    flat = lab.ravel()
    p = h * w
    parent = np.empty(p, np.int64)
    for r in range(h):
        base = r * w
        for c in range(w):
            i = base + c
            v = flat[i]
            west = c > 0 and flat[i - 1] == v
            north = r > 0 and flat[i - w] == v
            if west:
                parent[i] = parent[i - 1]  # already a root or one step above it
                # west and north meet through the north-west pixel when it is the same label
                if north and flat[i - w - 1] != v:
                    _union(parent, i, i - w)
            elif north:
                parent[i] = _root(parent, i - w)
            else:
                parent[i] = i
        if flat[base + w - 1] == flat[base]:  # the seam
            _union(parent, base + w - 1, base)
    half = w // 2
    for base in (0, (h - 1) * w):  # the poles
        for c in range(half):
            if flat[base + c] == flat[base + c + half]:
                _union(parent, base + c, base + c + half)
    comp = np.empty(p, np.int64)
    n = 0
    for i in range(p):
        # pointers go down, and every lower pixel already points at its root
        root = parent[parent[i]]
        parent[i] = root
        if root == i:
            comp[i] = n
            n += 1
        else:
            comp[i] = comp[root]
    return comp.reshape(h, w), n


@njit(cache=True)
def label_pairs(lab: np.ndarray, n: int) -> np.ndarray:
    """``(K, 2)`` pairs ``(lo, hi)``, ``lo < hi``, of the different labels that touch on the
    sphere, sorted and unique (neighbours as in :func:`sphere_components`; labels
    ``0 .. n-1``): their keys ``lo * n + hi`` from one pass over the pixels, each with its
    east (the seam included) and south neighbour, then the pixels across the poles; sorted,
    then split into the two labels."""
    h, w = lab.shape
    flat = lab.ravel()
    half = w // 2
    dense = n <= 2048
    seen = np.zeros(n * n if dense else 1, np.bool_)
    keys = np.empty(2 * h * w + w, np.int64)  # at most one key per pixel pair
    m = 0
    for r in range(h):
        row = r * w
        south = r + 1 < h
        prev_e = -1  # the last key met eastwards and southwards: runs repeat them
        prev_s = -1
        for c in range(w):
            i = row + c
            a = flat[i]
            b = flat[i + 1] if c + 1 < w else flat[row]
            if a != b:
                key = min(a, b) * n + max(a, b)
                if key != prev_e:
                    prev_e = key
                    if not dense or not seen[key]:
                        if dense:
                            seen[key] = True
                        keys[m] = key
                        m += 1
            if south:
                b = flat[i + w]
                if a != b:
                    key = min(a, b) * n + max(a, b)
                    if key != prev_s:
                        prev_s = key
                        if not dense or not seen[key]:
                            if dense:
                                seen[key] = True
                            keys[m] = key
                            m += 1
    for base in (0, (h - 1) * w):  # across the north and the south pole
        for c in range(half):
            a, b = flat[base + c], flat[base + c + half]
            if a != b:
                key = min(a, b) * n + max(a, b)
                if not dense or not seen[key]:
                    if dense:
                        seen[key] = True
                    keys[m] = key
                    m += 1
    key = np.unique(keys[:m]) if not dense else _sorted_distinct(keys[:m], n)
    pairs = np.empty((key.size, 2), np.int64)
    for i in range(key.size):
        pairs[i, 0] = key[i] // n
        pairs[i, 1] = key[i] % n
    return pairs


@njit(cache=True)
def _sorted_distinct(keys: np.ndarray, n: int) -> np.ndarray:
    """``numpy.sort`` of distinct keys ``lo * n + hi`` (``0 <= lo, hi < n``): a counting sort
    on ``lo``, then an insertion sort among the few keys of each ``lo`` (a label's
    neighbours), in O(keys + n) instead of a sort's O(keys log keys)."""
    start = np.zeros(n + 1, np.int64)
    for key in keys:
        start[key // n + 1] += 1
    for x in range(n):
        start[x + 1] += start[x]
    fill = start[:n].copy()
    out = np.empty(keys.size, np.int64)
    for key in keys:
        x = key // n
        q = fill[x]
        fill[x] = q + 1
        while q > start[x] and out[q - 1] > key:
            out[q] = out[q - 1]
            q -= 1
        out[q] = key
    return out


@njit(cache=True)
def dense_unique_inverse(values: np.ndarray, max_span: int
                         ) -> tuple[bool, np.ndarray, np.ndarray]:
    """``numpy.unique(values, return_inverse=True)`` of non-empty integers, through a table of
    their range ``[lo, hi]`` (found in a first pass), as ``(True, unique, inverse)``; when
    ``hi - lo`` exceeds ``max_span``, ``(False, ...)`` with empty arrays instead."""
    lo = hi = values[0]
    for v in values:
        if v < lo:
            lo = v
        elif v > hi:
            hi = v
    d = hi - lo  # negative where it overflowed
    if d < 0 or d > max_span:
        return False, values[:0].copy(), np.empty(0, np.int64)
    span = d + 1
    index = np.full(span, -1, np.int64)
    for v in values:
        index[v - lo] = 0
    count = 0
    for j in range(span):
        if index[j] == 0:
            index[j] = count
            count += 1
    uniq = np.empty(count, values.dtype)
    for j in range(span):
        if index[j] >= 0:
            uniq[index[j]] = j + lo
    inverse = np.empty(values.size, np.int64)
    for i in range(values.size):
        inverse[i] = index[values[i] - lo]
    return True, uniq, inverse
