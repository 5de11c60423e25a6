"""Compiled kernels (numba) of :mod:`mi_tspenv.tsp.resolution`: a label map of the working
resolution brought to the input resolution, with the pixels near label boundaries decided again
at full resolution.

The rules every kernel module follows (bit for bit what the numpy code it replaced computed,
imported lazily, cached on disk) are in ``docs/architecture.md``.
"""

from __future__ import annotations

import numpy as np
from numba import njit

#: Luminance weights (Rec. 709), as :data:`mi_tspenv.sphere.LUMINANCE`.
_LR, _LG, _LB = 0.212671, 0.715160, 0.072169


@njit(cache=True)
def boundary_mask(lab: np.ndarray, q: np.ndarray, contrast: float) -> np.ndarray:
    """``(h, w)`` bool: the pixel has an 8-neighbour of another label, and the log intensities
    ``q`` of its 3 x 3 neighbourhood span more than ``contrast`` (columns wrap, rows are
    clamped at the poles)."""
    h, w = lab.shape
    out = np.zeros((h, w), np.bool_)
    for r in range(h):
        for c in range(w):
            v = lab[r, c]
            other = False
            lo = hi = q[r, c]
            for dr in (-1, 0, 1):
                rr = r + dr
                if rr < 0 or rr >= h:
                    continue
                for dc in (-1, 0, 1):
                    cc = (c + dc) % w
                    if lab[rr, cc] != v:
                        other = True
                    lo = min(lo, q[rr, cc])
                    hi = max(hi, q[rr, cc])
            out[r, c] = other and hi - lo > contrast
    return out


@njit(cache=True)
def _spans(n_small: int, n_big: int) -> np.ndarray:
    """``(n_small + 1,)`` first index of the full-resolution pixels whose centres lie in each
    working pixel (row or column), and the end."""
    out = np.full(n_small + 1, n_big, np.int64)
    scale = n_small / n_big
    prev = -1
    for i in range(n_big):
        p = min(int((i + 0.5) * scale), n_small - 1)
        while prev < p:
            prev += 1
            out[prev] = i
    return out


@njit(cache=True, inline="always")
def _add(power: np.ndarray, solid_angle: np.ndarray, lb: int, frame: np.ndarray, r: int, c: int,
         sa: float) -> None:
    """Add pixel ``(r, c)``'s ``L dOmega`` and solid angle to label ``lb``'s sums."""
    power[lb, 0] += frame[r, c, 0] * sa
    power[lb, 1] += frame[r, c, 1] * sa
    power[lb, 2] += frame[r, c, 2] * sa
    solid_angle[lb] += sa


@njit(cache=True)
def upsample_labels(lab: np.ndarray, q_small: np.ndarray, frame: np.ndarray, sa_rows: np.ndarray,
                    n: int, mean_lum: float, inv_2ss: float, inv_2sr: float,
                    contrast: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Labels of the full-resolution pixels from the labels of the working resolution, and the
    power and solid angle of every label summed over its full-resolution pixels.

    Every full-resolution pixel lies in one working pixel (its parent: the one holding its
    centre). Away from label boundaries it takes its parent's label. Where the parent has a
    neighbour of another label and the intensity around it varies (:func:`boundary_mask`
    with ``contrast``), the pixel takes the label of the nearest of the 3 x 3 working pixels
    around its parent in space and intensity: the one minimising
    ``d^2 inv_2ss + (q_p - q_n)^2 inv_2sr``, ``d`` the distance between the centres in
    working pixels, ``q = log(1 + Y / mean_lum)`` the log intensity of the pixel and of the
    working pixel (a joint bilateral choice). Ties keep the parent's label. The
    full-resolution pixel nearest its parent's centre always keeps the parent's label, so no
    label loses all its pixels.

    Parameters
    ----------
    lab
        ``(h, w)`` int32 labels at the working resolution.
    q_small
        ``(h, w)`` float64 log intensity of the working pixels.
    frame
        ``(H, W, 3)`` float32 full-resolution radiance (``H >= h``, ``W / H == w / h``).
    sa_rows
        ``(H,)`` solid angle of a full-resolution pixel of each row.
    n
        Number of labels (``lab.max() + 1``).
    mean_lum
        The luminance ``q`` is relative to (> 0).
    inv_2ss, inv_2sr
        ``1 / (2 sigma_space^2)`` and ``1 / (2 sigma_range^2)``.
    contrast
        Least span of log intensity over a working pixel's 3 x 3 neighbourhood for its
        pixels to be decided again (``inf``: nearest, every pixel its parent's label).

    Returns
    -------
    labels : ndarray
        ``(H, W)`` int32.
    power : ndarray
        ``(n, 3)`` ``sum(L dOmega)`` of every label over its pixels.
    solid_angle : ndarray
        ``(n,)`` solid angle of every label.
    """
    h, w = lab.shape
    big_h, big_w = frame.shape[0], frame.shape[1]
    sy, sx = h / big_h, w / big_w
    rows, cols = _spans(h, big_h), _spans(w, big_w)
    edge = boundary_mask(lab, q_small, contrast)
    out = np.empty((big_h, big_w), np.int32)
    power = np.zeros((n, 3))
    solid_angle = np.zeros(n)
    inv_mean = 1.0 / mean_lum
    for pr in range(h):
        anchor_r = min(int((pr + 0.5) / sy), big_h - 1)
        for pc in range(w):
            own = lab[pr, pc]
            if not edge[pr, pc]:
                p0 = p1 = p2 = s_sa = 0.0
                for rr in range(rows[pr], rows[pr + 1]):
                    sa = sa_rows[rr]
                    for cc in range(cols[pc], cols[pc + 1]):
                        out[rr, cc] = own
                        p0 += frame[rr, cc, 0] * sa
                        p1 += frame[rr, cc, 1] * sa
                        p2 += frame[rr, cc, 2] * sa
                        s_sa += sa
                power[own, 0] += p0
                power[own, 1] += p1
                power[own, 2] += p2
                solid_angle[own] += s_sa
                continue
            anchor_c = min(int((pc + 0.5) / sx), big_w - 1)
            for rr in range(rows[pr], rows[pr + 1]):
                y = (rr + 0.5) * sy - 0.5
                for cc in range(cols[pc], cols[pc + 1]):
                    sa = sa_rows[rr]
                    if rr == anchor_r and cc == anchor_c:
                        out[rr, cc] = own
                        _add(power, solid_angle, own, frame, rr, cc, sa)
                        continue
                    x = (cc + 0.5) * sx - 0.5
                    yl = (_LR * frame[rr, cc, 0] + _LG * frame[rr, cc, 1]
                          + _LB * frame[rr, cc, 2])
                    qp = np.log1p(max(yl, 0.0) * inv_mean)
                    dq = qp - q_small[pr, pc]
                    best_cost = ((y - pr) ** 2 + (x - pc) ** 2) * inv_2ss + dq * dq * inv_2sr
                    best = own
                    for dr in (-1, 0, 1):
                        nr = pr + dr
                        if nr < 0 or nr >= h:
                            continue
                        for dc in (-1, 0, 1):
                            nc = (pc + dc) % w
                            dq = qp - q_small[nr, nc]
                            cost = (((y - nr) ** 2 + (x - (pc + dc)) ** 2) * inv_2ss
                                    + dq * dq * inv_2sr)
                            if cost < best_cost:
                                best_cost, best = cost, lab[nr, nc]
                    out[rr, cc] = best
                    _add(power, solid_angle, best, frame, rr, cc, sa)
    return out, power, solid_angle
