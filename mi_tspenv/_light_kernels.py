"""Compiled kernels (numba) of :mod:`mi_tspenv.lights`: the power, solid angle and representative
pixel of every stratum.

The rules every kernel module follows (bit for bit what the numpy code it replaced computed,
imported lazily, cached on disk) are in ``docs/architecture.md``.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def light_sums(lab: np.ndarray, rgb: np.ndarray, sa: np.ndarray, n: int,
               keep_weighted: bool = True) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Solid-angle-weighted radiance and its sums per label, in one pass.

    Returns
    -------
    weighted : ndarray
        ``(P, 3)`` ``numpy.multiply(rgb, sa[:, None], dtype=numpy.float64)`` (``(0, 3)``
        without ``keep_weighted``: the sums only).
    power : ndarray
        ``(n, 3)`` ``numpy.bincount(lab, weighted[:, j], minlength=n)`` for every column ``j``.
    solid_angle : ndarray
        ``(n,)`` ``numpy.bincount(lab, sa, minlength=n)``.

    A run of pixels of one label is summed in registers, as in
    :func:`mi_tspenv.tsp._strata_kernels.weighted_label_sums`.
    """
    weighted = np.empty((lab.size if keep_weighted else 0, 3))
    power = np.zeros((n, 3))
    solid_angle = np.zeros(n)
    if lab.size == 0:
        return weighted, power, solid_angle
    cur = lab[0]
    p0 = p1 = p2 = s_sa = 0.0
    for i in range(lab.size):
        lb = lab[i]
        if lb != cur:
            power[cur, 0], power[cur, 1], power[cur, 2], solid_angle[cur] = p0, p1, p2, s_sa
            cur = lb
            p0, p1, p2, s_sa = power[cur, 0], power[cur, 1], power[cur, 2], solid_angle[cur]
        si = sa[i]
        v0 = np.float64(rgb[i, 0]) * si
        v1 = np.float64(rgb[i, 1]) * si
        v2 = np.float64(rgb[i, 2]) * si
        if keep_weighted:
            weighted[i, 0], weighted[i, 1], weighted[i, 2] = v0, v1, v2
        p0 += v0
        p1 += v1
        p2 += v2
        s_sa += si
    power[cur, 0], power[cur, 1], power[cur, 2], solid_angle[cur] = p0, p1, p2, s_sa
    return weighted, power, solid_angle


@njit(cache=True)
def representative_pixels(dirs: np.ndarray, lab: np.ndarray, weight: np.ndarray,
                          sa: np.ndarray, n: int) -> np.ndarray:
    """For each label ``0 .. n-1``, the first pixel of highest ``dirs . mean`` where ``mean``
    is the label's ``weight``-weighted mean direction (``sa``-weighted when its weights sum
    to 0), normalised (``+y`` when it vanishes); -1 for a label with no pixel. See
    :func:`mi_tspenv.lights.representative_directions`."""
    wsum = np.zeros(n)
    mean = np.zeros((n, 3))
    if lab.size > 0:  # runs of one label summed in registers, as in weighted_label_sums
        cur = lab[0]
        s = 0.0
        for i in range(lab.size):
            lb = lab[i]
            if lb != cur:
                wsum[cur] = s
                cur = lb
                s = wsum[cur]
            s += weight[i]
        wsum[cur] = s
        cur = lab[0]
        m0 = m1 = m2 = 0.0
        for i in range(lab.size):
            lb = lab[i]
            if lb != cur:
                mean[cur, 0], mean[cur, 1], mean[cur, 2] = m0, m1, m2
                cur = lb
                m0, m1, m2 = mean[cur, 0], mean[cur, 1], mean[cur, 2]
            wi = weight[i] if wsum[lb] > 0.0 else sa[i]
            m0 += wi * dirs[i, 0]
            m1 += wi * dirs[i, 1]
            m2 += wi * dirs[i, 2]
        mean[cur, 0], mean[cur, 1], mean[cur, 2] = m0, m1, m2
    for j in range(n):
        norm = np.sqrt(mean[j, 0] * mean[j, 0] + mean[j, 1] * mean[j, 1]
                       + mean[j, 2] * mean[j, 2])
        if norm > 1e-12:
            for c in range(3):
                mean[j, c] /= max(norm, 1e-300)
        else:
            mean[j, 0], mean[j, 1], mean[j, 2] = 0.0, 1.0, 0.0
    best = np.full(n, -np.inf)
    arg = np.full(n, -1, np.int64)
    for i in range(lab.size):
        lb = lab[i]
        s = dirs[i, 0] * mean[lb, 0] + dirs[i, 1] * mean[lb, 1] + dirs[i, 2] * mean[lb, 2]
        if arg[lb] < 0 or s > best[lb]:
            best[lb] = s
            arg[lb] = i
    return arg


@njit(cache=True)
def mean_and_anchor(rgb: np.ndarray, lab: np.ndarray, sa: np.ndarray, dirs: np.ndarray,
                    lum_w: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Per label ``0 .. n-1``: the mean direction weighted by ``max(rgb . lum_w, 0) sa``
    (by ``sa`` when those weights sum to 0), normalised (``+y`` when it vanishes), and the
    first pixel of highest ``dirs . mean`` (-1 for a label with no pixel), in two passes.
    ``sa`` may carry a per-pixel factor (:func:`window_share`).
    See :func:`mi_tspenv.lights.subpixel_directions`."""
    wsum = np.zeros(n)
    mean = np.zeros((n, 3))
    msa = np.zeros((n, 3))
    for i in range(lab.size):
        lb = lab[i]
        y = rgb[i, 0] * lum_w[0] + rgb[i, 1] * lum_w[1] + rgb[i, 2] * lum_w[2]
        wi = max(y, 0.0) * sa[i]
        wsum[lb] += wi
        for c in range(3):
            mean[lb, c] += wi * dirs[i, c]
            msa[lb, c] += sa[i] * dirs[i, c]
    for j in range(n):
        if not wsum[j] > 0.0:
            for c in range(3):
                mean[j, c] = msa[j, c]
        norm = np.sqrt(mean[j, 0] ** 2 + mean[j, 1] ** 2 + mean[j, 2] ** 2)
        if norm > 1e-12:
            for c in range(3):
                mean[j, c] /= norm
        else:
            mean[j, 0], mean[j, 1], mean[j, 2] = 0.0, 1.0, 0.0
    best = np.full(n, -1, np.int64)
    best_dot = np.full(n, -np.inf)
    for i in range(lab.size):
        lb = lab[i]
        d = dirs[i, 0] * mean[lb, 0] + dirs[i, 1] * mean[lb, 1] + dirs[i, 2] * mean[lb, 2]
        if d > best_dot[lb]:
            best_dot[lb] = d
            best[lb] = i
    return mean, best


@njit(cache=True)
def mean_and_anchor_grid(rgb: np.ndarray, lab: np.ndarray, sa_rows: np.ndarray,
                         st: np.ndarray, ct: np.ndarray, sphi: np.ndarray, cphi: np.ndarray,
                         lum_w: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """:func:`mean_and_anchor` of a whole lat-long map, bit for bit, without its per-pixel
    arrays: ``rgb`` ``(H, W, 3)``, ``lab`` ``(H, W)`` (any integer type), the solid angle of a
    pixel of each row ``sa_rows`` and the pixel directions as the products
    ``(st[r] sphi[c], ct[r], -st[r] cphi[c])`` (what :func:`mi_tspenv.sphere.pixel_directions`
    holds, checked by the caller). Reads the frame and the labels only (at 2048x1024 about a
    quarter of the memory traffic), and a run of pixels of one label is summed in registers
    onto the label's running sums (the same additions in the same order)."""
    h, w = lab.shape
    acc = np.zeros((n, 7))  # weight sum, weighted mean (3), solid-angle mean (3)
    for r in range(h):
        sa = sa_rows[r]
        s, dy = st[r], ct[r]
        c = 0
        while c < w:
            lb = lab[r, c]
            a = _sums_of(acc, lb)
            while c < w and lab[r, c] == lb:
                a = _add_pixel(a, rgb, lum_w, r, c, sa, s, dy, sphi, cphi)
                c += 1
            _store_sums(acc, lb, a)
    return _normalised_mean_and_anchor(acc, lab, st, ct, sphi, cphi, n)


@njit(inline="always")
def _sums_of(acc: np.ndarray, lb: int) -> tuple:
    """Row ``lb`` of the running sums ``acc`` (weight sum, weighted mean (3), solid-angle mean
    (3)) as seven scalars, held in registers over a run of pixels of one label."""
    return (acc[lb, 0], acc[lb, 1], acc[lb, 2], acc[lb, 3], acc[lb, 4], acc[lb, 5], acc[lb, 6])


@njit(inline="always")
def _store_sums(acc: np.ndarray, lb: int, a: tuple) -> None:
    """Write :func:`_sums_of`'s seven scalars back into row ``lb`` of ``acc``."""
    acc[lb, 0], acc[lb, 1], acc[lb, 2], acc[lb, 3] = a[0], a[1], a[2], a[3]
    acc[lb, 4], acc[lb, 5], acc[lb, 6] = a[4], a[5], a[6]


@njit(inline="always")
def _add_pixel(a: tuple, rgb: np.ndarray, lum_w: np.ndarray, r: int, c: int, sa: float,
               s: float, dy: float, sphi: np.ndarray, cphi: np.ndarray) -> tuple:
    """Pixel ``(r, c)`` of solid angle ``sa`` (direction ``(s sin phi, dy, -s cos phi)``) added
    onto the sums ``a`` of :func:`_sums_of`: its weight ``max(rgb . lum_w, 0) sa`` and its
    direction times the weight and times ``sa`` (the additions of :func:`mean_and_anchor`, in
    its order)."""
    dx, dz = s * sphi[c], -s * cphi[c]
    y = rgb[r, c, 0] * lum_w[0] + rgb[r, c, 1] * lum_w[1] + rgb[r, c, 2] * lum_w[2]
    wi = max(y, 0.0) * sa
    return (a[0] + wi, a[1] + wi * dx, a[2] + wi * dy, a[3] + wi * dz,
            a[4] + sa * dx, a[5] + sa * dy, a[6] + sa * dz)


@njit(cache=True)
def _normalised_mean_and_anchor(acc: np.ndarray, lab: np.ndarray, st: np.ndarray,
                                ct: np.ndarray, sphi: np.ndarray, cphi: np.ndarray, n: int
                                ) -> tuple[np.ndarray, np.ndarray]:
    """The second half of :func:`mean_and_anchor_grid`: each label's mean direction from its
    sums ``acc`` (the weighted one, or the solid-angle one when the weights sum to 0),
    normalised, and its first pixel of highest ``dirs . mean``."""
    h, w = lab.shape
    mean = np.zeros((n, 3))
    for j in range(n):
        off = 1 if acc[j, 0] > 0.0 else 4
        for k in range(3):
            mean[j, k] = acc[j, off + k]
        norm = np.sqrt(mean[j, 0] ** 2 + mean[j, 1] ** 2 + mean[j, 2] ** 2)
        if norm > 1e-12:
            for k in range(3):
                mean[j, k] /= norm
        else:
            mean[j, 0], mean[j, 1], mean[j, 2] = 0.0, 1.0, 0.0
    best = np.full(n, -1, np.int64)
    best_dot = np.full(n, -np.inf)
    for r in range(h):
        s, dy = st[r], ct[r]
        c = 0
        while c < w:
            lb = lab[r, c]
            m0, m1, m2 = mean[lb, 0], mean[lb, 1], mean[lb, 2]
            bd, bi = best_dot[lb], best[lb]
            while c < w and lab[r, c] == lb:
                d = (s * sphi[c]) * m0 + dy * m1 + (-s * cphi[c]) * m2
                if d > bd:
                    bd, bi = d, r * w + c
                c += 1
            best_dot[lb], best[lb] = bd, bi
    return mean, best


@njit(cache=True)
def window_share(lab: np.ndarray, radius: int) -> np.ndarray:
    """``(H, W)`` per pixel, the fraction of the ``(2 radius + 1)^2`` window around it (wrapping
    in ``u``, rows clipped at the poles) whose label is the pixel's own. See
    :func:`mi_tspenv.lights.subpixel_directions`. Counted one offset of the window at a time
    over whole rows, a row against a row of a copy padded by ``radius`` columns on both sides
    (the wrap), in loops without a branch, which the compiler vectorises; integer counts, so
    the same values as counting window by window."""
    h, w = lab.shape
    width = w + 2 * radius
    pad = np.empty((h, width), lab.dtype)
    for r in range(h):
        for c in range(width):
            pad[r, c] = lab[r, (c - radius) % w]
    out = np.empty((h, w))
    same = np.empty(w, np.int32)
    for r in range(h):
        r0, r1 = max(r - radius, 0), min(r + radius, h - 1)
        total = (r1 - r0 + 1) * (2 * radius + 1)
        own = lab[r]
        same[:] = 0
        for rr in range(r0, r1 + 1):
            other = pad[rr]
            for k in range(2 * radius + 1):  # column c sees column c + k - radius
                for c in range(w):
                    same[c] += own[c] == other[c + k]
        for c in range(w):
            out[r, c] = same[c] / total
    return out


@njit(cache=True)
def mean_and_anchor_window(rgb: np.ndarray, lab: np.ndarray, sa_rows: np.ndarray,
                           st: np.ndarray, ct: np.ndarray, sphi: np.ndarray, cphi: np.ndarray,
                           lum_w: np.ndarray, n: int, share: np.ndarray, wlab: np.ndarray,
                           rows: np.ndarray, cols: np.ndarray, radius: int, small: np.ndarray,
                           gain: float) -> tuple[np.ndarray, np.ndarray]:
    """:func:`mean_and_anchor_grid` with each pixel's solid angle times its window factor
    ``f``, bit for bit :func:`mean_and_anchor` of ``sa = flat solid angles * f``: pixel
    ``(r, c)`` of label ``l`` lies in pixel ``(rows[r], cols[c])`` of the window's label map
    ``wlab`` (the same map, or the working resolution's); its share ``s`` is ``share`` there
    (:func:`window_share` of ``wlab``) when ``wlab`` holds ``l`` there, else the fraction of
    that pixel's window in ``wlab`` that is ``l`` (counted, as :func:`window_share` counts);
    ``f = 1`` for a label with ``small[l]``, ``s`` with ``gain >= 1``, else
    ``1 - gain (1 - s)``. See :func:`mi_tspenv.lights.subpixel_directions`."""
    h, w = lab.shape
    hw, ww = wlab.shape
    acc = np.zeros((n, 7))  # weight sum, weighted mean (3), solid-angle mean (3)
    for r in range(h):
        sa_r = sa_rows[r]
        s, dy = st[r], ct[r]
        wr = rows[r]
        r0, r1 = max(wr - radius, 0), min(wr + radius, hw - 1)
        total = (r1 - r0 + 1) * (2 * radius + 1)
        last_wc, last_lb, last_sh = -1, -1, 0.0
        c = 0
        while c < w:
            lb = lab[r, c]
            keep = small[lb]
            a = _sums_of(acc, lb)
            while c < w and lab[r, c] == lb:
                f = 1.0
                if not keep:
                    wc = cols[c]
                    if wlab[wr, wc] == lb:
                        sh = share[wr, wc]
                    elif wc == last_wc and lb == last_lb:  # the input pixel before's count
                        sh = last_sh
                    else:
                        same = 0
                        for dc in range(-radius, radius + 1):
                            cc = (wc + dc) % ww
                            for rr in range(r0, r1 + 1):
                                if wlab[rr, cc] == lb:
                                    same += 1
                        sh = same / total
                        last_wc, last_lb, last_sh = wc, lb, sh
                    f = sh if gain >= 1.0 else 1.0 - gain * (1.0 - sh)
                a = _add_pixel(a, rgb, lum_w, r, c, sa_r * f, s, dy, sphi, cphi)
                c += 1
            _store_sums(acc, lb, a)
    return _normalised_mean_and_anchor(acc, lab, st, ct, sphi, cphi, n)
