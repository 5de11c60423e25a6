"""Compiled kernels (numba) of :mod:`mi_tspenv.tsp.superpixels`: the SLIC refinement, hole filling,
stray pieces, and per-label reductions (``group_by_label`` and ``region_sums`` are also used by
:mod:`mi_tspenv.tsp.strata`, which sits on top of the superpixels).

The rules every kernel module follows (bit for bit what the numpy code it replaced computed,
imported lazily, cached on disk) are in ``docs/architecture.md``.
"""

from __future__ import annotations

import numpy as np
from numba import njit, types
from numba.extending import overload

from .._sphere_kernels import _root, _union


@njit(inline="always")
def _neighbours(lab: np.ndarray, i: int, r: int, col: int, row: int, width: int, height: int,
                half: int) -> tuple[int, int, int, int]:
    """The labels east, west, south and north of pixel ``i`` (row ``r``, column ``col``, first
    pixel of its row ``row``) on the sphere, as :func:`mi_tspenv.sphere.neighbour_indices`."""
    opp = row + (col + half if col < half else col - half)  # across the pole
    return (lab[i + 1 if col + 1 < width else row], lab[i - 1 if col > 0 else row + width - 1],
            lab[i + width if r + 1 < height else opp], lab[i - width if r > 0 else opp])


def _weight(inv_m2, lb):
    """The colour weight of label ``lb``: ``inv_m2`` itself (one for every label) or
    ``inv_m2[lb]`` (one per label)."""


@overload(_weight, inline="always")
def _weight_impl(inv_m2, lb):
    if isinstance(inv_m2, types.Array):
        return lambda inv_m2, lb: inv_m2[lb]
    return lambda inv_m2, lb: inv_m2


def _colour_term(df, inv_m2):
    """The colour term the contrast test compares: ``df * inv_m2`` with one weight for every
    label, the squared colour difference ``df`` itself with one per label."""


@overload(_colour_term, inline="always")
def _colour_term_impl(df, inv_m2):
    if isinstance(inv_m2, types.Array):
        return lambda df, inv_m2: df
    return lambda df, inv_m2: df * inv_m2


@njit(inline="always")
def _distance(feats: np.ndarray, x: np.ndarray, cf: np.ndarray, cx: np.ndarray, i: int,
              lb: int, inv_m2, inv_s2: float) -> float:
    """The SLIC distance of pixel ``i`` to the centre of label ``lb`` (``inv_m2``: see
    :func:`refine`)."""
    df = 0.0
    dx = 0.0
    for c in range(3):
        e = feats[i, c] - cf[lb, c]
        df += e * e
    for c in range(3):
        e = x[i, c] - cx[lb, c]
        dx += e * e
    return df * _weight(inv_m2, lb) + dx * inv_s2


@njit(inline="always")
def _new_label(feats: np.ndarray, x: np.ndarray, cf: np.ndarray, cx: np.ndarray, i: int,
               own: int, east: int, west: int, south: int, north: int, df0: float,
               inv_m2, inv_s2: float, contrast: float, keep: float,
               keep_free: float) -> int:
    """The label boundary pixel ``i`` of label ``own`` moves to, -1 to stay: the first of its
    neighbours' labels (east, west, south, north) at the smallest distance, when that is below
    ``keep`` (``keep_free`` when ``df0``, the squared colour difference to its own centre,
    exceeds ``contrast``, times ``inv_m2`` when that is one weight for every label) times its
    distance to its own. A label met before
    (its own included) has the same distance, so it cannot win and needs no test."""
    dx0 = 0.0
    for c in range(3):
        e = x[i, c] - cx[own, c]
        dx0 += e * e
    d0 = df0 * _weight(inv_m2, own) + dx0 * inv_s2
    best_d = d0
    best_l = own
    for lb in (east, west, south, north):
        dist = _distance(feats, x, cf, cx, i, lb, inv_m2, inv_s2)
        if dist < best_d:
            best_d = dist
            best_l = lb
    if best_d < (keep_free if _colour_term(df0, inv_m2) > contrast else keep) * d0:
        return best_l
    return -1


@njit(cache=True)
def boundary_pixels(lab: np.ndarray, height: int, out: np.ndarray, out_row: np.ndarray) -> int:
    """The boundary pixels (a 4-neighbour on the sphere of another label) of the flat
    ``height x 2 height`` map ``lab``, ascending, into ``out`` and their rows into ``out_row``;
    returns how many (one pass, without a branch per pixel)."""
    width = 2 * height
    half = width // 2
    n = 0
    for r in range(height):
        row = r * width
        inner = 0 < r < height - 1
        for col in range(width):
            i = row + col
            own = lab[i]
            if inner and 0 < col < width - 1:
                east, west, south, north = lab[i + 1], lab[i - 1], lab[i + width], lab[i - width]
            else:
                east, west, south, north = _neighbours(lab, i, r, col, row, width, height, half)
            out[n] = i
            out_row[n] = r
            n += (east != own) | (west != own) | (south != own) | (north != own)
    return n


@njit(cache=True)
def refine(lab: np.ndarray, feats: np.ndarray, x: np.ndarray, w: np.ndarray, height: int,
           n_iter: int, hysteresis: float, inv_m2, inv_s2: float,
           contrast: float = np.inf, free_hysteresis: float = 0.0) -> int:
    """SLIC iterations restricted to boundary pixels and neighbouring labels, in place.

    Every iteration recomputes the centres (solid-angle weighted mean direction, normalised,
    and mean colour feature) and moves each boundary pixel to the label among its own and its
    4 neighbours' on the sphere (east, west, south, north, as
    :func:`mi_tspenv.sphere.neighbour_indices`; the first in that order at the smallest
    distance ``|f - f_k|^2 inv_m2 + |x - x_k|^2 inv_s2``) when that is below
    ``(1 - hysteresis)`` times the distance to its own -- ``(1 - free_hysteresis)`` for a
    pixel whose colour term to its own label, ``|f - f_own|^2 inv_m2``, exceeds ``contrast``
    (inf: never); all moves of an iteration are decided on the labels before it. ``inv_m2`` is
    a float (one weight for every label) or a ``(K,)`` array, label ``k``'s weight in the
    distances to it (``SuperpixelParams.smooth_compactness``); the contrast is then compared
    with ``|f - f_own|^2`` itself, in colour units whatever the weights. Stops early
    when none moves. After the first iteration a pixel none of whose 5 labels changed pixels
    in the last one is not looked at again: its labels are the same and so are their centres,
    so it stays, as it did (had it moved, its label would have changed pixels); when few
    labels changed, only their pixels and those pixels' neighbours are looked at (the others
    have none of those labels). With ``hysteresis >= 1`` (the tracking's) a pixel whose colour
    term does not exceed ``contrast`` needs a distance below ``(1 - hysteresis) d0 <= 0`` to
    move, so it stays without its candidates' distances being computed.

    Returns
    -------
    int
        Iterations run.
    """
    p = lab.size
    if p == 0:  # no pixel on a boundary: the first iteration stops
        return min(n_iter, 1)
    width = 2 * height
    half = width // 2
    moved_idx = np.empty(p, np.int64)
    moved_lab = np.empty(p, np.int64)
    keep = 1.0 - hysteresis
    keep_free = 1.0 - free_hysteresis
    # hysteresis >= 1 (tracking's 1.5): only a pixel whose colour term to its own label
    # exceeds contrast can move, and the others' candidates need not be looked at
    stuck = keep <= 0.0
    k = 0  # labels only take labels already there: the largest cannot grow
    for i in range(p):
        if lab[i] + 1 > k:
            k = lab[i] + 1
    wsum = np.zeros(k)
    cx = np.zeros((k, 3))
    cf = np.zeros((k, 3))
    # Centres are summed again only for the labels whose pixels changed (all at first): the
    # others have the same pixels, so the same sums in the same order.
    dirty = np.ones(k, np.bool_)
    look = np.empty(p, np.int64)  # the pixels to look at
    listed = np.zeros(p, np.bool_)
    look_row = np.empty(p, np.int64)
    for it in range(n_iter):
        for j in range(k):
            if dirty[j]:
                wsum[j] = 0.0
                for c in range(3):
                    cx[j, c] = 0.0
                    cf[j, c] = 0.0
        n_own = 0  # after the first iteration: the dirty labels' pixels, listed in look
        if it == 0:  # every label: a run of pixels of one label summed in registers
            cur = lab[0]
            s = x0 = x1 = x2 = f0 = f1 = f2 = 0.0
            for i in range(p):
                lb = lab[i]
                if lb != cur:
                    wsum[cur] = s
                    cx[cur, 0], cx[cur, 1], cx[cur, 2] = x0, x1, x2
                    cf[cur, 0], cf[cur, 1], cf[cur, 2] = f0, f1, f2
                    cur = lb
                    s, x0, x1, x2 = wsum[cur], cx[cur, 0], cx[cur, 1], cx[cur, 2]
                    f0, f1, f2 = cf[cur, 0], cf[cur, 1], cf[cur, 2]
                wi = w[i]
                s += wi
                x0 += wi * x[i, 0]
                x1 += wi * x[i, 1]
                x2 += wi * x[i, 2]
                f0 += wi * feats[i, 0]
                f1 += wi * feats[i, 1]
                f2 += wi * feats[i, 2]
            wsum[cur] = s
            cx[cur, 0], cx[cur, 1], cx[cur, 2] = x0, x1, x2
            cf[cur, 0], cf[cur, 1], cf[cur, 2] = f0, f1, f2
        else:
            for i in range(p):
                lb = lab[i]
                if not dirty[lb]:
                    continue
                wi = w[i]
                wsum[lb] += wi
                for c in range(3):
                    cx[lb, c] += wi * x[i, c]
                    cf[lb, c] += wi * feats[i, c]
                look[n_own] = i
                n_own += 1
        for j in range(k):
            if not dirty[j]:
                continue
            if wsum[j] < 1e-300:
                wsum[j] = 1e-300
            norm = np.sqrt(cx[j, 0] * cx[j, 0] + cx[j, 1] * cx[j, 1] + cx[j, 2] * cx[j, 2])
            if norm < 1e-300:
                norm = 1e-300
            for c in range(3):
                cx[j, c] /= norm
                cf[j, c] /= wsum[j]
        # Moves are decided on the labels before them, each pixel at most once: the order in
        # which pixels are looked at does not change them.
        n_moved = 0
        if it == 0:  # every boundary pixel
            for t in range(boundary_pixels(lab, height, look, look_row)):
                i = look[t]
                own = lab[i]
                df0 = 0.0
                for c in range(3):
                    e = feats[i, c] - cf[own, c]
                    df0 += e * e
                if stuck and not _colour_term(df0, inv_m2) > contrast:
                    continue  # a move needs a distance below keep * d0 <= 0: none is
                r = look_row[t]
                row = r * width
                east, west, south, north = _neighbours(lab, i, r, i - row, row, width, height,
                                                       half)
                b = _new_label(feats, x, cf, cx, i, own, east, west, south, north, df0,
                               inv_m2, inv_s2, contrast, keep, keep_free)
                if b >= 0:
                    moved_idx[n_moved] = i
                    moved_lab[n_moved] = b
                    n_moved += 1
        else:
            if 4 * n_own > p:  # many labels changed: every boundary pixel
                n_look = boundary_pixels(lab, height, look, look_row)
            else:  # the dirty labels' pixels and their neighbours, each once
                n_look = n_own
                for t in range(n_own):
                    i = look[t]
                    listed[i] = True
                    look_row[t] = i // width
                for t in range(n_own):
                    i = look[t]
                    r = look_row[t]
                    row = r * width
                    col = i - row
                    opp = row + (col + half if col < half else col - half)
                    for j, rj in ((i + 1 if col + 1 < width else row, r),
                                  (i - 1 if col > 0 else row + width - 1, r),
                                  (i + width if r + 1 < height else opp,
                                   r + 1 if r + 1 < height else r),
                                  (i - width if r > 0 else opp, r - 1 if r > 0 else r)):
                        if not listed[j]:
                            listed[j] = True
                            look[n_look] = j
                            look_row[n_look] = rj
                            n_look += 1
                for t in range(n_look):
                    listed[look[t]] = False
            for t in range(n_look):
                i = look[t]
                r = look_row[t]
                row = r * width
                own = lab[i]
                east, west, south, north = _neighbours(lab, i, r, i - row, row, width, height,
                                                       half)
                if east == own and west == own and south == own and north == own:
                    continue
                if not (dirty[own] or dirty[east] or dirty[west] or dirty[south]
                        or dirty[north]):
                    continue  # the same labels and centres as last time: it stays again
                df0 = 0.0
                for c in range(3):
                    e = feats[i, c] - cf[own, c]
                    df0 += e * e
                if stuck and not _colour_term(df0, inv_m2) > contrast:
                    continue
                b = _new_label(feats, x, cf, cx, i, own, east, west, south, north, df0,
                               inv_m2, inv_s2, contrast, keep, keep_free)
                if b >= 0:
                    moved_idx[n_moved] = i
                    moved_lab[n_moved] = b
                    n_moved += 1
        if n_moved == 0:
            return it + 1
        dirty[:] = False
        for t in range(n_moved):
            dirty[lab[moved_idx[t]]] = True
            dirty[moved_lab[t]] = True
            lab[moved_idx[t]] = moved_lab[t]
    return n_iter


@njit(cache=True)
def fill_unlabelled(lab: np.ndarray, nb: np.ndarray, group: np.ndarray, use_group: bool,
                    pixels: np.ndarray) -> None:
    """Give every pixel of ``pixels`` (those labelled -1) the largest label among its labelled
    4-neighbours (of its own group with ``use_group``), one ring at a time, in place; pixels no
    labelled region reaches stay -1."""
    todo = pixels.copy()
    best = np.empty(todo.size, np.int64)
    m = todo.size
    while m > 0:
        for t in range(m):
            i = todo[t]
            b = -1
            for d in range(4):
                j = nb[d, i]
                if use_group and group[j] != group[i]:
                    continue
                if lab[j] > b:
                    b = lab[j]
            best[t] = b
        left = 0
        for t in range(m):
            if best[t] >= 0:
                lab[todo[t]] = best[t]
            else:
                todo[left] = todo[t]
                left += 1
        if left == m:
            return
        m = left


@njit(cache=True)
def adjacency_after_fill(pairs: np.ndarray, is_dead: np.ndarray, lab: np.ndarray,
                         pix: np.ndarray, nb: np.ndarray) -> np.ndarray:
    """The label adjacency (:func:`mi_tspenv.sphere.label_adjacency`, ``(K, 2)`` sorted pairs
    ``a < b``) of the flat map ``lab`` whose pixels ``pix`` were relabelled (the pixels of the
    labels ``is_dead``, handed to their neighbours), from ``pairs``, the adjacency before:
    the pairs of two labels that kept their pixels are those of their unchanged pixels, and
    every other pair touches a pixel of ``pix``, whose 4 neighbours on the sphere (``nb``,
    :func:`mi_tspenv.sphere.neighbour_indices`) are looked at."""
    n = is_dead.size
    keys = np.empty(pairs.shape[0] + 4 * pix.size, np.int64)
    m = 0
    for t in range(pairs.shape[0]):
        a, b = pairs[t, 0], pairs[t, 1]
        if not (is_dead[a] or is_dead[b]):
            keys[m] = a * n + b
            m += 1
    for i in pix:
        a = lab[i]
        for d in range(4):
            b = lab[nb[d, i]]
            if a != b:
                keys[m] = min(a, b) * n + max(a, b)
                m += 1
    u = np.unique(keys[:m])
    out = np.empty((u.size, 2), np.int64)
    for t in range(u.size):
        out[t, 0] = u[t] // n
        out[t, 1] = u[t] % n
    return out


@njit(cache=True)
def neighbour_means(pairs: np.ndarray, value: np.ndarray, weight: np.ndarray) -> np.ndarray:
    """Per label, the ``weight``-weighted mean of ``value`` over its neighbours (``pairs``:
    the ``(K, 2)`` label adjacency), summed pair by pair and then over the reversed pairs, as
    ``numpy.bincount`` over the two directions concatenated (a label with no neighbour: 0)."""
    n = value.size
    around = np.zeros(n)
    total = np.zeros(n)
    for d in range(2):
        for t in range(pairs.shape[0]):
            to, frm = pairs[t, d], pairs[t, 1 - d]
            around[to] += value[frm] * weight[frm]
            total[to] += weight[frm]
    for k in range(n):
        around[k] /= max(total[k], 1e-300)
    return around


@njit(cache=True)
def zero_still(carry: np.ndarray, moving: np.ndarray) -> None:
    """``carry[~moving] = 0.0`` of an ``(H, W, 2)`` array and an ``(H, W)`` mask, in place
    (what ``numpy.where(moving[..., None], carry, 0.0)`` gives, without numpy's broadcast)."""
    c = carry.reshape(-1, 2)
    m = moving.ravel()
    for i in range(m.size):
        if not m[i]:
            c[i, 0] = 0.0
            c[i, 1] = 0.0


@njit(cache=True)
def first_argmax(score: np.ndarray, lab: np.ndarray, n: int) -> np.ndarray:
    """For each label ``0 .. n-1``, the first pixel (lowest index) of highest ``score``; -1 for
    a label with no pixel."""
    best = np.full(n, -np.inf)
    arg = np.full(n, -1, np.int64)
    for i in range(lab.size):
        lb = lab[i]
        if arg[lb] < 0 or score[i] > best[lb]:
            best[lb] = score[i]
            arg[lb] = i
    return arg


@njit(cache=True)
def sums_min_max(lab: np.ndarray, sa: np.ndarray, values: np.ndarray,
                 n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per label ``0 .. n-1``, in one pass: the sum of ``sa`` (in pixel order, as
    ``numpy.bincount`` and :func:`region_sums`: a run of pixels of one label summed in
    registers) and the smallest and largest of ``values`` (``inf`` / ``-inf`` for a label with
    no pixel)."""
    out_sa = np.zeros(n)
    lo = np.full(n, np.inf)
    hi = np.full(n, -np.inf)
    if lab.size == 0:
        return out_sa, lo, hi
    cur = lab[0]
    s_sa, v_lo, v_hi = 0.0, np.inf, -np.inf
    for i in range(lab.size):
        lb = lab[i]
        if lb != cur:
            out_sa[cur], lo[cur], hi[cur] = s_sa, v_lo, v_hi
            cur = lb
            s_sa, v_lo, v_hi = out_sa[cur], lo[cur], hi[cur]
        s_sa += sa[i]
        v = values[i]
        if v < v_lo:
            v_lo = v
        if v > v_hi:
            v_hi = v
    out_sa[cur], lo[cur], hi[cur] = s_sa, v_lo, v_hi
    return out_sa, lo, hi


@njit(cache=True)
def colour_weights(lab: np.ndarray, q: np.ndarray, height: int, k: int, span_rule: bool,
                   scale: float, neighbours: bool, smooth: float, step: float) -> np.ndarray:
    """Per label ``0 .. k-1`` of the flat ``height x 2 height`` map ``lab``, the colour weight
    ``smooth + t * step`` of ``SuperpixelParams.smooth_compactness`` (``q``: the pixels' log
    intensity). ``span_rule``: ``t = min(span / scale, 1)``, ``span`` the largest ``q`` of the
    label and its neighbours less their smallest; else (``bright``) ``t = clip(2 hi / scale
    - 1, 0, 1)``, ``hi`` the label's largest ``q``, and with ``neighbours`` the largest ``t``
    of it and its neighbours. Neighbours as :func:`mi_tspenv.sphere.label_adjacency` (east
    with the seam, south, and across the poles the pixel half a turn away); the smallest and
    largest ``q`` as :func:`sums_min_max` (``inf`` / ``-inf`` for a label with no pixel), the
    minimum, maximum and clip as numpy's (NaN-propagating), so the weights are bit for bit
    those of the numpy passes they replaced; a label with no pixel (no neighbour either) gets
    ``smooth`` with ``bright`` and ``-inf`` with ``span``, as there."""
    lo = np.full(k, np.inf)
    hi = np.full(k, -np.inf)
    p = lab.size
    if p > 0:
        cur = lab[0]
        v_lo, v_hi = np.inf, -np.inf
        for i in range(p):  # a run of pixels of one label kept in registers
            lb = lab[i]
            if lb != cur:
                lo[cur], hi[cur] = v_lo, v_hi
                cur = lb
                v_lo, v_hi = lo[cur], hi[cur]
            v = q[i]
            if v < v_lo:
                v_lo = v
            if v > v_hi:
                v_hi = v
        lo[cur], hi[cur] = v_lo, v_hi
    t = np.empty(k)
    if span_rule:
        top, bottom = hi.copy(), lo.copy()
        _spread(lab, height, hi, top, lo, bottom, True)
        for j in range(k):
            x = (top[j] - bottom[j]) / scale
            t[j] = 1.0 if x > 1.0 else x  # numpy.minimum(x, 1.0)
    else:
        for j in range(k):
            x = 2.0 * hi[j] / scale - 1.0
            x = 0.0 if x < 0.0 else x  # numpy.clip(x, 0.0, 1.0)
            t[j] = 1.0 if x > 1.0 else x
        if neighbours:
            own = t.copy()
            _spread(lab, height, own, t, own, own, False)
    out = np.empty(k)
    for j in range(k):
        out[j] = smooth + t[j] * step
    return out


@njit(inline="always")
def _take_max(out: np.ndarray, a: int, v: float) -> None:
    """``numpy.maximum.at(out, a, v)`` of one value."""
    o = out[a]
    if not (o >= v or o != o):
        out[a] = v


@njit(inline="always")
def _take_min(out: np.ndarray, a: int, v: float) -> None:
    """``numpy.minimum.at(out, a, v)`` of one value."""
    o = out[a]
    if not (o <= v or o != o):
        out[a] = v


@njit(inline="always")
def _spread(lab: np.ndarray, height: int, hi: np.ndarray, top: np.ndarray, lo: np.ndarray,
            bottom: np.ndarray, with_min: bool) -> None:
    """``top`` (a copy of ``hi``, one value per label) raised to the largest ``hi`` of each
    label's neighbours, and with ``with_min`` ``bottom`` (of ``lo``) lowered to their smallest:
    every pair of different labels that touch (:func:`colour_weights`) in one pass, once each
    way. The four updates of a pair are written out at each of its three kinds of pair (east,
    south, across a pole): through one ``inline="always"`` helper the kernel measured 15 %
    slower (57 against 50 us a call on a 128x64 ``flame`` frame, alternated, same process)."""
    width = 2 * height
    half = width // 2
    for r in range(height):
        row = r * width
        south = r + 1 < height
        for c in range(width):
            i = row + c
            a = lab[i]
            b = lab[i + 1] if c + 1 < width else lab[row]
            if a != b:
                _take_max(top, a, hi[b])
                _take_max(top, b, hi[a])
                if with_min:
                    _take_min(bottom, a, lo[b])
                    _take_min(bottom, b, lo[a])
            if south:
                b = lab[i + width]
                if a != b:
                    _take_max(top, a, hi[b])
                    _take_max(top, b, hi[a])
                    if with_min:
                        _take_min(bottom, a, lo[b])
                        _take_min(bottom, b, lo[a])
    for base in (0, (height - 1) * width):  # across the north and the south pole
        for c in range(half):
            a, b = lab[base + c], lab[base + c + half]
            if a != b:
                _take_max(top, a, hi[b])
                _take_max(top, b, hi[a])
                if with_min:
                    _take_min(bottom, a, lo[b])
                    _take_min(bottom, b, lo[a])


@njit(cache=True)
def drop_stray_pieces(lab: np.ndarray, comp: np.ndarray, n: int, sa: np.ndarray) -> np.ndarray:
    """Set to -1, in place, every pixel outside the largest (by solid angle ``sa``, summed in
    pixel order) of the ``n`` connected pieces ``comp`` of its label (ties: the piece numbered
    first; pieces numbered in the raster order of their first pixel, as
    :func:`mi_tspenv.sphere.connected_components`); returns those pixels, ascending."""
    size = np.zeros(n)
    comp_label = np.zeros(n, np.int64)
    first = np.full(n, lab.size)  # a piece's first and last pixel
    last = np.full(n, -1)
    n_lab = 0
    cur = -1
    s = 0.0
    for i in range(lab.size):  # a run of pixels of one piece summed in registers
        c = comp[i]
        if c != cur:
            if cur >= 0:
                size[cur] = s
                last[cur] = i - 1
            cur = c
            s = size[cur]
            first[cur] = min(first[cur], i)
            comp_label[cur] = lab[i]  # one label a piece
            n_lab = max(n_lab, lab[i] + 1)
        s += sa[i]
    if cur >= 0:
        size[cur] = s
        last[cur] = lab.size - 1
    best = first_argmax(size, comp_label, n_lab)
    drop = np.ones(n, np.bool_)
    for b in best:
        if b >= 0:
            drop[b] = False
    lo, hi = lab.size, -1
    for c in range(n):
        if drop[c]:
            lo = min(lo, first[c])
            hi = max(hi, last[c])
    out = np.empty(max(hi + 1 - lo, 0), np.int64)
    count = 0
    for i in range(lo, hi + 1):
        if drop[comp[i]]:
            lab[i] = -1
            out[count] = i
            count += 1
    return out[:count].copy()


@njit(cache=True)
def drop_stray_pieces_of(lab: np.ndarray, pix: np.ndarray, nb: np.ndarray, sa: np.ndarray,
                         n: int) -> np.ndarray:
    """:func:`mi_tspenv._sphere_kernels.sphere_components` and :func:`drop_stray_pieces`
    restricted to the pixels ``pix`` (ascending), which must hold every pixel of their labels
    (``0 .. n-1``): pieces are numbered in raster order and sized in pixel order as over the
    whole map, so the same pixels are set to -1, in place (``nb``: the 4 neighbours of every
    pixel on the sphere, :func:`mi_tspenv.sphere.neighbour_indices`). Returns those pixels,
    ascending."""
    m = pix.size
    width = 2 * int(np.sqrt(lab.size // 2) + 0.5)
    # A neighbour of the same label is one of pix (which holds every pixel of its label):
    # the one after a pixel east of it, and the pixels a row below, found by a pointer moving
    # forward as they do; the others across the seam or a pole are searched for.
    below = 0
    parent = np.arange(m)
    for t in range(m):
        i = pix[t]
        v = lab[i]
        for d in range(4):
            j = nb[d, i]
            if j <= i or lab[j] != v:
                continue  # a pair is joined from its first pixel
            if j == i + 1:
                _union(parent, t, t + 1)
            elif j == i + width:
                while pix[below] < j:
                    below += 1
                _union(parent, t, below)
            else:
                _union(parent, t, np.searchsorted(pix, j))
    comp = np.empty(m, np.int64)
    n_comp = 0
    for t in range(m):
        root = _root(parent, t)
        if root == t:
            comp[t] = n_comp
            n_comp += 1
        else:
            comp[t] = comp[root]
    size = np.zeros(n_comp)
    comp_label = np.zeros(n_comp, np.int64)
    for t in range(m):
        size[comp[t]] += sa[pix[t]]
        comp_label[comp[t]] = lab[pix[t]]
    best = first_argmax(size, comp_label, n)
    main = np.zeros(n_comp, np.bool_)
    for b in best:
        if b >= 0:
            main[b] = True
    out = np.empty(m, np.int64)
    count = 0
    for t in range(m):
        if not main[comp[t]]:
            lab[pix[t]] = -1
            out[count] = pix[t]
            count += 1
    return out[:count].copy()


@njit(cache=True)
def pixels_of(lab: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """``numpy.flatnonzero(mask[lab])``: the pixels, ascending, whose label is one of those
    marked in ``mask`` (per label), in one pass."""
    out = np.empty(lab.size, np.int64)
    count = 0
    for i in range(lab.size):
        if mask[lab[i]]:
            out[count] = i
            count += 1
    return out[:count].copy()


@njit(cache=True)
def renumber(lab: np.ndarray, index: np.ndarray, ids: np.ndarray
             ) -> tuple[np.ndarray, np.ndarray]:
    """``index[lab].astype(numpy.int32)`` and ``ids[index[lab]]`` in one pass: labels numbered
    again (``index``: old label -> new) and their persistent labels ``ids``."""
    out = np.empty(lab.size, np.int32)
    pid = np.empty(lab.size, np.int64)
    for i in range(lab.size):
        j = index[lab[i]]
        out[i] = j
        pid[i] = ids[j]
    return out, pid


@njit(cache=True)
def group_by_label(lab: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Pixels grouped by label: what ``argsort(lab, kind="stable")`` and the bounds of each
    label in it give, by counting sort.

    Returns
    -------
    order : ndarray
        ``(P,)`` pixel indices, by label, in index order within a label.
    bounds : ndarray
        ``(n + 1,)``: the pixels of label ``k`` are ``order[bounds[k]:bounds[k + 1]]``.
    """
    bounds = np.zeros(n + 1, np.int64)
    for i in range(lab.size):
        bounds[lab[i] + 1] += 1
    for k in range(n):
        bounds[k + 1] += bounds[k]
    fill = bounds[:-1].copy()
    order = np.empty(lab.size, np.int64)
    for i in range(lab.size):
        lb = lab[i]
        order[fill[lb]] = i
        fill[lb] += 1
    return order, bounds


@njit(cache=True)
def region_sums(lab: np.ndarray, lum: np.ndarray, sa: np.ndarray,
                n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per label ``0 .. n-1``: the sums of ``lum`` and of ``sa`` (in pixel order, as
    ``numpy.bincount``) and the pixel count, in one pass (a run of pixels of one label summed
    in registers, as in
    :func:`mi_tspenv.tsp._strata_kernels.weighted_label_sums`)."""
    out_lum = np.zeros(n)
    out_sa = np.zeros(n)
    count = np.zeros(n, np.int64)
    if lab.size == 0:
        return out_lum, out_sa, count
    cur = lab[0]
    s_lum = s_sa = 0.0
    c = 0
    for i in range(lab.size):
        lb = lab[i]
        if lb != cur:
            out_lum[cur], out_sa[cur], count[cur] = s_lum, s_sa, c
            cur = lb
            s_lum, s_sa, c = out_lum[cur], out_sa[cur], count[cur]
        s_lum += lum[i]
        s_sa += sa[i]
        c += 1
    out_lum[cur], out_sa[cur], count[cur] = s_lum, s_sa, c
    return out_lum, out_sa, count
