"""Compiled kernels (numba) of :mod:`mi_tspenv.tsp.strata`: per-label weighted sums, the
mapping of merged groups (neighbour lists, largest connected parts, merges), the splits of a
phase (seed snapping and the k-center of :mod:`mi_tspenv._kcenter_kernels`), the moving of
tracked parts and the per-pixel passes of ``strata.cut_spread`` (``spread_split``).

The rules every kernel module follows (bit for bit what the numpy code it replaced computed,
imported lazily, cached on disk) are in ``docs/architecture.md``. The matrix products are
numba's ``numpy.dot``, the BLAS routine numpy's ``@`` calls for arrays of the same shapes and
layouts (``dgemm``; ``dgemv`` where numpy takes it, a single column or row; ``ddot``).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .._kcenter_kernels import partition


@njit(cache=True)
def weighted_label_sums(lab: np.ndarray, w: np.ndarray, vals: np.ndarray,
                        n: int) -> np.ndarray:
    """``(n, 3)`` sums of ``w * vals[:, j]`` per label: ``numpy.bincount(lab, w * vals[:, j],
    minlength=n)`` for every column ``j`` of ``vals`` ``(P, 3)`` in one pass.

    A run of pixels of one label is summed in registers, onto that label's running sum, so
    the additions are those of ``bincount``, in its order.
    """
    out = np.zeros((n, 3))
    if lab.size == 0:
        return out
    cur = lab[0]
    s0 = s1 = s2 = 0.0
    for i in range(lab.size):
        lb = lab[i]
        if lb != cur:
            out[cur, 0], out[cur, 1], out[cur, 2] = s0, s1, s2
            cur = lb
            s0, s1, s2 = out[cur, 0], out[cur, 1], out[cur, 2]
        wi = w[i]
        s0 += wi * vals[i, 0]
        s1 += wi * vals[i, 1]
        s2 += wi * vals[i, 2]
    out[cur, 0], out[cur, 1], out[cur, 2] = s0, s1, s2
    return out


@njit(cache=True)
def superpixel_sums(lab: np.ndarray, lum: np.ndarray, sa: np.ndarray, dirs: np.ndarray,
                    n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """:func:`weighted_label_sums` of ``sa`` and ``dirs`` and
    :func:`~mi_tspenv.tsp._superpixel_kernels.region_sums` of ``lum`` and ``sa`` in one pass
    (each sum's additions those of the two, in their order); the weighted sums normalised as
    ``w / numpy.maximum(numpy.linalg.norm(w, axis=1, keepdims=True), 1e-300)`` (the norm
    ``sqrt((x^2 + y^2) + z^2)``, numpy's order of the row's additions).

    Returns
    -------
    centroids : ndarray
        ``(n, 3)`` sums of ``sa * dirs[:, j]`` per label, normalised.
    lum, solid_angle : ndarray
        ``(n,)`` sums of ``lum`` and of ``sa`` per label.
    count : ndarray
        ``(n,)`` int64 pixel count per label.
    """
    out = np.zeros((n, 3))
    out_lum = np.zeros(n)
    out_sa = np.zeros(n)
    count = np.zeros(n, np.int64)
    if lab.size == 0:
        return out, out_lum, out_sa, count
    cur = lab[0]
    s0 = s1 = s2 = s_lum = s_sa = 0.0
    c = 0
    for i in range(lab.size):
        lb = lab[i]
        if lb != cur:
            out[cur, 0], out[cur, 1], out[cur, 2] = s0, s1, s2
            out_lum[cur], out_sa[cur], count[cur] = s_lum, s_sa, c
            cur = lb
            s0, s1, s2 = out[cur, 0], out[cur, 1], out[cur, 2]
            s_lum, s_sa, c = out_lum[cur], out_sa[cur], count[cur]
        wi = sa[i]
        s0 += wi * dirs[i, 0]
        s1 += wi * dirs[i, 1]
        s2 += wi * dirs[i, 2]
        s_lum += lum[i]
        s_sa += wi
        c += 1
    out[cur, 0], out[cur, 1], out[cur, 2] = s0, s1, s2
    out_lum[cur], out_sa[cur], count[cur] = s_lum, s_sa, c
    for x in range(n):
        norm = np.sqrt((out[x, 0] * out[x, 0] + out[x, 1] * out[x, 1]) + out[x, 2] * out[x, 2])
        if not norm >= 1e-300 and not np.isnan(norm):  # numpy.maximum(norm, 1e-300)
            norm = 1e-300
        out[x, 0] /= norm
        out[x, 1] /= norm
        out[x, 2] /= norm
    return out, out_lum, out_sa, count


@njit(cache=True)
def neighbour_lists(pairs: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """The symmetric adjacency of ``n`` nodes from their pairs ``(K, 2)`` (``a < b``, sorted,
    as :func:`mi_tspenv.sphere.label_adjacency` gives them), as lists: the neighbours of node
    ``x`` are ``nbrs[offs[x]:offs[x + 1]]``, in the order the pairs name them (increasing,
    the order in which ``set.add`` over the pairs met them)."""
    offs = np.zeros(n + 1, np.int64)
    for t in range(pairs.shape[0]):
        offs[pairs[t, 0] + 1] += 1
        offs[pairs[t, 1] + 1] += 1
    for x in range(n):
        offs[x + 1] += offs[x]
    fill = offs[:-1].copy()
    nbrs = np.empty(offs[n], np.int64)
    for t in range(pairs.shape[0]):
        a, b = pairs[t, 0], pairs[t, 1]
        nbrs[fill[a]] = b
        fill[a] += 1
        nbrs[fill[b]] = a
        fill[b] += 1
    return offs, nbrs


@njit(cache=True)
def largest_part(offs: np.ndarray, nbrs: np.ndarray, nodes: np.ndarray, ok: np.ndarray,
                 mark: np.ndarray) -> np.ndarray:
    """The largest connected set, sorted, of the ``nodes`` (negative: none) with ``ok`` in the
    graph of :func:`neighbour_lists`; at a tie the first found, searching from each node in
    the order of ``nodes``. ``mark``: ``(n,)`` int8 zeros, left zeros."""
    for x in nodes:
        if x >= 0 and ok[x]:
            mark[x] = 1  # a candidate not yet reached
    comp = np.empty(nodes.size, np.int64)
    best = np.empty(0, np.int64)
    for start in nodes:
        if start < 0 or mark[start] != 1:
            continue
        mark[start] = 2
        comp[0] = start
        size, head = 1, 0  # breadth first: comp[head:size] still to expand
        while head < size:
            x = comp[head]
            head += 1
            for t in range(offs[x], offs[x + 1]):
                y = nbrs[t]
                if mark[y] == 1:
                    mark[y] = 2
                    comp[size] = y
                    size += 1
        if size > best.size:
            best = np.sort(comp[:size])
    for x in nodes:
        if x >= 0:
            mark[x] = 0
    return best


@njit(cache=True)
def merge_part(part: np.ndarray, lum: np.ndarray, sa: np.ndarray, npix: np.ndarray,
               pid: np.ndarray, sp: np.ndarray, merged: np.ndarray, alive: np.ndarray,
               ok: np.ndarray, redirect: np.ndarray) -> None:
    """Merge the regions ``part[1:]``, in order, into ``part[0]``: the per-region steps of
    ``_Regions.merge_into`` (sums, the tracked id, the flags, ``redirect``); every region of
    ``part`` loses ``ok``."""
    j = part[0]
    for t in range(1, part.size):
        i = part[t]
        _merge_into(i, j, lum, sa, npix, pid, sp, merged, alive, redirect)
        ok[i] = False
    ok[j] = False


@njit(cache=True)
def _merge_into(i: int, j: int, lum: np.ndarray, sa: np.ndarray, npix: np.ndarray,
                pid: np.ndarray, sp: np.ndarray, merged: np.ndarray, alive: np.ndarray,
                redirect: np.ndarray) -> None:
    """Region ``i`` merged into region ``j``: its sums added, the tracked id of the larger
    part kept (``_Regions.merge_into``), ``j`` marked merged, ``i`` dead and redirected."""
    lum[j] += lum[i]
    sa[j] += sa[i]
    npix[j] += npix[i]
    if pid[i] >= 0 and (pid[j] < 0 or sa[i] > sa[j] - sa[i]):
        pid[j] = pid[i]
    sp[j] = -1
    merged[j] = True
    alive[i] = False
    redirect[i] = j


@njit(cache=True)
def map_groups(offs: np.ndarray, nbrs: np.ndarray, members: np.ndarray, bounds: np.ndarray,
               gids: np.ndarray, ok: np.ndarray, lum: np.ndarray, sa: np.ndarray,
               npix: np.ndarray, pid: np.ndarray, sp: np.ndarray, merged: np.ndarray,
               alive: np.ndarray, redirect: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Merge again every group ``g`` (regions ``members[bounds[g]:bounds[g + 1]]``, negative:
    absent), in order: its largest connected set of regions with ``ok``
    (:func:`largest_part`), when of two or more, merged into its first region
    (:func:`merge_part`), which takes the id ``gids[g]``.

    Returns
    -------
    parts : ndarray
        The regions merged, group after group, each group's root first.
    part_bounds : ndarray
        Group ``m`` merged is ``parts[part_bounds[m]:part_bounds[m + 1]]``.
    """
    mark = np.zeros(ok.size, np.int8)
    parts = np.empty(members.size, np.int64)
    part_bounds = np.zeros(bounds.size, np.int64)
    m = 0
    for g in range(bounds.size - 1):
        part = largest_part(offs, nbrs, members[bounds[g]:bounds[g + 1]], ok, mark)
        if part.size < 2:
            continue
        merge_part(part, lum, sa, npix, pid, sp, merged, alive, ok, redirect)
        pid[part[0]] = gids[g]
        parts[part_bounds[m]:part_bounds[m] + part.size] = part
        part_bounds[m + 1] = part_bounds[m] + part.size
        m += 1
    return parts[:part_bounds[m]], part_bounds[:m + 1]


@njit(cache=True)
def redirected(rl: np.ndarray, redirect: np.ndarray) -> np.ndarray:
    """``root[rl]``, ``root`` the region at the end of each region's chain of ``redirect``
    (``redirect[x] == x`` there), what pointer jumping with numpy (``root = root[root]`` until
    it stays) and a take gave."""
    root = np.empty(redirect.size, np.int64)
    for x in range(redirect.size):
        r = x
        while redirect[r] != r:
            r = redirect[r]
        root[x] = r
    out = np.empty(rl.size, np.int64)
    for i in range(rl.size):
        out[i] = root[rl[i]]
    return out


@njit(cache=True)
def _intensity(lum: float, sa: float, mean_lum: float) -> float:
    """``_Regions.intensity`` of one region: ``log1p(lum / max(sa, 1e-300) / mean_lum)``."""
    return np.log1p(lum / max(sa, 1e-300) / mean_lum)


@njit(cache=True)
def merge_regions(offs: np.ndarray, nbrs: np.ndarray, lum: np.ndarray, sa: np.ndarray,
                  npix: np.ndarray, pid: np.ndarray, sp: np.ndarray, merged: np.ndarray,
                  alive: np.ndarray, split: np.ndarray, redirect: np.ndarray, threshold: float,
                  slack: float, min_live: int, cap: float, a: float, b: float,
                  intensity_eps: float, mean_lum: float) -> tuple[int, np.ndarray]:
    """The merges of :func:`~mi_tspenv.tsp.strata.merge_phase` (Eqs. 3-5), in its order, on
    the regions' arrays (the steps of ``_Regions.merge_into``, in place).

    The neighbours of a region are those of its members in the graph of
    :func:`neighbour_lists` (``offs``, ``nbrs``: the regions before any merge), each taken to
    the region it was merged into -- the sets ``merge_phase`` contracts, as sets. Eq. 4's
    ``numpy.argmin`` takes the first of equal minima in the order the Python set iterates in,
    which only the set knows: at a tie (or a nan) the kernel stops.

    Returns
    -------
    status : int
        0: done; 1: the neighbours are needed (``offs`` empty) -- nothing changed yet; 2: a tie
        at Eq. 4's minimum -- the arrays are part-way, the caller starts again from copies.
    merges : ndarray
        ``(M, 2)`` int64: region ``merges[m, 0]`` merged into ``merges[m, 1]``, in order.
    """
    n = lum.size
    merges = np.empty((max(n - 1, 0), 2), np.int64)
    count = 0
    live = 0
    for x in range(n):
        live += alive[x]
    thr_kept = threshold / slack
    g = np.empty(n)
    thr = np.empty(n)
    root = np.arange(n)  # the region each region of the graph is in now
    nxt = np.full(n, -1, np.int64)  # each region's members, as a chain from the region
    tail = np.arange(n)
    seen = np.full(n, -1, np.int64)  # the last search that met each region
    search = 0
    while live > min_live:
        nb = 0
        for x in range(n):
            g[x] = lum[x] ** a * sa[x] ** b if alive[x] else np.nan
            thr[x] = thr_kept if pid[x] >= 0 and not merged[x] else threshold
            if alive[x] and not split[x] and g[x] < thr[x]:
                nb += 1
        below = np.empty(nb, np.int64)
        nb = 0
        for x in range(n):
            if alive[x] and not split[x] and g[x] < thr[x]:
                below[nb] = x
                nb += 1
        merged_now = 0
        for i in below[np.argsort(g[below], kind="mergesort")]:
            if live <= min_live:
                break
            if not alive[i] or not lum[i] ** a * sa[i] ** b < thr[i]:
                continue
            if offs.size == 0:
                return 1, merges[:0]
            # Eq. 4 among the neighbours within Eq. 5 (and the cap)
            ii = _intensity(lum[i], sa[i], mean_lum)
            best, best_g, ties = -1, np.inf, 0
            search += 1
            m = i
            while m >= 0:
                for t in range(offs[m], offs[m + 1]):
                    j = root[nbrs[t]]
                    if j == i or seen[j] == search:
                        continue
                    seen[j] = search
                    if not alive[j] or split[j]:
                        continue
                    if not abs(_intensity(lum[j], sa[j], mean_lum) - ii) < intensity_eps:
                        continue
                    gj = (lum[i] + lum[j]) ** a * (sa[i] + sa[j]) ** b
                    if cap < np.inf and not gj <= cap:
                        continue
                    if np.isnan(gj):
                        return 2, merges[:count]
                    if best < 0 or gj < best_g:
                        best, best_g, ties = j, gj, 1
                    elif gj == best_g:
                        ties += 1
                m = nxt[m]
            if best < 0:
                continue
            if ties > 1:
                return 2, merges[:count]
            j = best
            _merge_into(i, j, lum, sa, npix, pid, sp, merged, alive, redirect)
            m = i
            while m >= 0:
                root[m] = j
                m = nxt[m]
            nxt[tail[j]] = i
            tail[j] = tail[i]
            merges[count, 0], merges[count, 1] = i, j
            count += 1
            merged_now += 1
            live -= 1
        if merged_now == 0:
            break
    return 0, merges[:count]


@njit(cache=True)
def kcenter_cuts(rl: np.ndarray, regions: np.ndarray, n_parts: np.ndarray, seeds: np.ndarray,
                 seed_bounds: np.ndarray, seed_ids: np.ndarray, dirs: np.ndarray,
                 lum_pix: np.ndarray, weighted: bool, start: int) -> tuple:
    """The k-center cut of each region ``regions[q]`` (labels of ``rl``, all below ``start``)
    into ``n_parts[q]`` parts, as the former ``strata.split_region`` computed it (kept as the
    oracle ``ref_split_region`` in ``tests/test_kernels.py``).

    The seeds of region ``q`` are ``seeds[seed_bounds[q]:seed_bounds[q + 1]]`` (ids
    ``seed_ids``): each is snapped to the pixel of the largest dot product (one BLAS product
    of the pixels' directions with the seeds, as numpy's ``@`` of the same arrays), a seed
    snapped to the pixel of an earlier one dropped; the k-center is
    :func:`mi_tspenv._kcenter_kernels.partition` of the region's pixels in index order
    (weighted by ``lum_pix`` when ``weighted``) around the seeds kept.

    Returns
    -------
    pixels, pix_bounds : ndarray
        Region ``q``'s pixels, in index order, are ``pixels[pix_bounds[q]:pix_bounds[q + 1]]``.
    assign : ndarray
        Beside ``pixels``: the centre of each pixel, numbered within its region.
    centers, center_bounds : ndarray
        Region ``q``'s centres (indices into its pixels, in the order chosen) are
        ``centers[center_bounds[q]:center_bounds[q + 1]]``.
    ids, id_bounds : ndarray
        The ids of the seeds kept, region after region.
    cut : ndarray
        The pixels of all the regions, in index order.
    """
    n_reg = regions.size
    slot = np.full(start, -1, np.int64)
    for q in range(n_reg):
        slot[regions[q]] = q
    # the regions' pixels in one pass over the map, then grouped by region
    pix_bounds = np.zeros(n_reg + 1, np.int64)
    cut = np.empty(rl.size, np.int64)
    n_cut = 0
    for i in range(rl.size):
        q = slot[rl[i]]
        if q >= 0:
            pix_bounds[q + 1] += 1
            cut[n_cut] = i
            n_cut += 1
    cut = cut[:n_cut]
    for q in range(n_reg):
        pix_bounds[q + 1] += pix_bounds[q]
    fill = pix_bounds[:-1].copy()
    pixels = np.empty(n_cut, np.int64)
    for i in cut:
        q = slot[rl[i]]
        pixels[fill[q]] = i
        fill[q] += 1
    assign = np.empty(pixels.size, np.int64)
    center_bounds = np.zeros(n_reg + 1, np.int64)
    id_bounds = np.zeros(n_reg + 1, np.int64)
    for q in range(n_reg):
        center_bounds[q + 1] = center_bounds[q] + n_parts[q]
        id_bounds[q + 1] = id_bounds[q] + seed_bounds[q + 1] - seed_bounds[q]
    centers = np.empty(center_bounds[n_reg], np.int64)
    ids = np.empty(id_bounds[n_reg], np.int64)
    n_centers = 0
    n_ids = 0
    for q in range(n_reg):
        p0, p1 = pix_bounds[q], pix_bounds[q + 1]
        n_pts = p1 - p0
        pts = np.empty((n_pts, 3))
        for i in range(n_pts):
            for j in range(3):
                pts[i, j] = dirs[pixels[p0 + i], j]
        s0, s1 = seed_bounds[q], seed_bounds[q + 1]
        m = s1 - s0
        keep = np.zeros(m, np.bool_)
        if m == 1:
            keep[0] = True
        elif m > 1:
            sd = np.ascontiguousarray(seeds[s0:s1])
            prod = np.dot(pts, sd.T)
            snapped = np.empty(m, np.int64)
            for c in range(m):
                best = 0
                for i in range(1, n_pts):
                    if prod[i, c] > prod[best, c]:
                        best = i
                snapped[c] = best
                keep[c] = True
                for c2 in range(c):
                    if snapped[c2] == best:
                        keep[c] = False
                        break
        n_keep = 0
        for c in range(m):
            if keep[c]:
                n_keep += 1
        kept = np.empty((n_keep, 3))
        t = 0
        for c in range(m):
            if keep[c]:
                for j in range(3):
                    kept[t, j] = seeds[s0 + c, j]
                ids[n_ids + t] = seed_ids[s0 + c]
                t += 1
        id_bounds[q + 1] = n_ids + n_keep
        n_ids += n_keep
        w = np.empty(n_pts if weighted else 0)
        if weighted:
            for i in range(n_pts):
                x = lum_pix[pixels[p0 + i]]
                w[i] = x if (x >= 0.0 or np.isnan(x)) else 0.0  # numpy.maximum(x, 0.0)
        part_of, chosen = partition(pts, w, weighted, min(n_parts[q], n_pts), kept)
        assign[p0:p1] = part_of
        centers[n_centers:n_centers + chosen.size] = chosen
        n_centers += chosen.size
        center_bounds[q + 1] = n_centers
    return (pixels, pix_bounds, assign, centers[:n_centers], center_bounds, ids[:n_ids],
            id_bounds, cut)


@njit(cache=True)
def apply_cuts(rl: np.ndarray, regions: np.ndarray, pixels: np.ndarray, pix_bounds: np.ndarray,
               assign: np.ndarray, centers: np.ndarray, center_bounds: np.ndarray,
               ids: np.ndarray, id_bounds: np.ndarray, dirs: np.ndarray,
               start: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Make each region ``regions[q]`` the parts of its cut (as :func:`kcenter_cuts` returns
    them), as the former ``strata.split_region`` did: the parts with a pixel, in the order of their
    centres; the first keeps the region's index, the others take ``start``, ``start + 1``, ...
    region after region; part ``c`` takes the id ``ids[c]`` of the region where there is one
    (-1: none); ``rl`` is relabelled.

    Returns
    -------
    part_region, part_pid : ndarray
        ``(Q,)`` region index and tracked id (-1: none) of every part, region after region.
    part_gen : ndarray
        ``(Q, 3)`` the direction of each part's centre (its k-center generator).
    part_bounds : ndarray
        ``(R + 1,)``: region ``q``'s parts are ``part_bounds[q]:part_bounds[q + 1]``.
    """
    n_reg = regions.size
    total = centers.size
    part_region = np.empty(total, np.int64)
    part_pid = np.empty(total, np.int64)
    part_gen = np.empty((total, 3))
    part_bounds = np.zeros(n_reg + 1, np.int64)
    nxt = start
    out = 0
    for q in range(n_reg):
        k = regions[q]
        p0, p1 = pix_bounds[q], pix_bounds[q + 1]
        c0, n_c = center_bounds[q], center_bounds[q + 1] - center_bounds[q]
        i0, n_ids = id_bounds[q], id_bounds[q + 1] - id_bounds[q]
        count = np.zeros(n_c, np.int64)
        for i in range(p0, p1):
            count[assign[i]] += 1
        region_of = np.empty(n_c, np.int64)
        first = True
        for c in range(n_c):
            if count[c] == 0:
                continue
            region_of[c] = k if first else nxt
            if not first:
                nxt += 1
            first = False
            part_region[out] = region_of[c]
            part_pid[out] = ids[i0 + c] if c < n_ids else -1
            for j in range(3):
                part_gen[out, j] = dirs[pixels[p0 + centers[c0 + c]], j]
            out += 1
        part_bounds[q + 1] = out
        for i in range(p0, p1):
            rl[pixels[i]] = region_of[assign[i]]
    return part_region[:out], part_pid[:out], part_gen[:out], part_bounds


@njit(cache=True)
def rotated(a: np.ndarray, b: np.ndarray, points: np.ndarray, bounds: np.ndarray) -> np.ndarray:
    """``points[bounds[q]:bounds[q + 1]] @ R_q.T`` for every ``q``, ``R_q`` the rotation taking
    unit vector ``a[q]`` to ``b[q]`` (Rodrigues), as ``strata`` computed them with numpy:
    ``R = eye(3) + [v]x + [v]x @ [v]x / (1 + c)``, ``v = a x b`` written out, ``c`` the BLAS
    dot product, ``-eye(3)`` for opposite vectors; the products BLAS ones as numpy's ``@`` of
    the same shapes (a vector times a matrix for a single point)."""
    out = np.empty_like(points)
    for q in range(a.shape[0]):
        a0, a1, a2 = a[q, 0], a[q, 1], a[q, 2]
        b0, b1, b2 = b[q, 0], b[q, 1], b[q, 2]
        v0, v1, v2 = a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0
        c = np.dot(a[q], b[q])
        if c < -1.0 + 1e-9:
            rot = -np.eye(3)
        else:
            vx = np.zeros((3, 3))
            vx[0, 1], vx[0, 2] = -v2, v1
            vx[1, 0], vx[1, 2] = v2, -v0
            vx[2, 0], vx[2, 1] = -v1, v0
            sq = np.dot(vx, vx)
            rot = np.eye(3) + vx
            for i in range(3):
                for j in range(3):
                    rot[i, j] += sq[i, j] / (1.0 + c)
        s0, s1 = bounds[q], bounds[q + 1]
        if s1 - s0 == 1:
            out[s0] = np.dot(np.ascontiguousarray(points[s0]), rot.T)
        elif s1 > s0:
            out[s0:s1] = np.dot(np.ascontiguousarray(points[s0:s1]), rot.T)
    return out


@njit(cache=True)
def part_map(labels: np.ndarray, split: np.ndarray, ids: np.ndarray) -> np.ndarray:
    """``numpy.where(split[labels], ids[labels], -1)`` as int64, in one pass: the id of the
    split part holding each pixel, -1 outside split parts (``labels``: ``(P,)`` stratum of
    every pixel; ``split``, ``ids``: per stratum)."""
    out = np.empty(labels.size, np.int64)
    for i in range(labels.size):
        lb = labels[i]
        out[i] = ids[lb] if split[lb] else -1
    return out


@njit(cache=True)
def _find(keys: np.ndarray, key: int) -> int:
    """The index of ``key`` in ``keys`` (1-D, increasing, each value once), -1 when it is not
    there: the hit of :func:`mi_tspenv.sphere.find_sorted` (a binary search for the first key
    not below it, as ``numpy.searchsorted``)."""
    lo, hi = 0, keys.size
    while lo < hi:
        mid = (lo + hi) >> 1
        if keys[mid] < key:
            lo = mid + 1
        else:
            hi = mid
    return lo if lo < keys.size and keys[lo] == key else -1


@njit(cache=True)
def part_seeds(regions: np.ndarray, sp: np.ndarray, split: np.ndarray, sp_ids: np.ndarray,
               centroids: np.ndarray, part_labels: np.ndarray, part_bounds: np.ndarray,
               part_ids: np.ndarray, part_dirs: np.ndarray, centroid_labels: np.ndarray,
               centroid_dirs: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The previous frame's parts of the superpixel of each region of ``regions``, moved with
    it, as ``strata.build_strata``'s ``seeds_of`` computed them with numpy: a region that is a
    whole superpixel (``sp >= 0``, not ``split``) whose persistent label (``sp_ids``) is one of
    ``part_labels`` takes that superpixel's parts (``part_bounds``, ``part_ids``,
    ``part_dirs``: ``StrataState``'s), turned by :func:`rotated` from the superpixel's previous
    centroid (``centroid_labels``, ``centroid_dirs``; its centroid on this frame,
    ``centroids``, when it had none) to its centroid on this frame, all regions' in one call
    of it, as numpy's code made it.

    Returns
    -------
    seed_bounds : ndarray
        ``(R + 1,)`` int64: region ``q``'s seeds are ``seed_bounds[q]:seed_bounds[q + 1]``.
    seed_ids : ndarray
        ``(S,)`` int64 the stratum id of each seed's part.
    seeds : ndarray
        ``(S, 3)`` the moved generators.
    """
    n = regions.size
    bounds = np.zeros(n + 1, np.int64)
    at_part = np.empty(n, np.int64)  # the superpixel's row of part_labels, -1: none
    n_found = 0
    for q in range(n):
        s = sp[regions[q]]
        u = -1
        if s >= 0 and not split[regions[q]]:
            u = _find(part_labels, sp_ids[s])
        at_part[q] = u
        c = 0
        if u >= 0:
            c = part_bounds[u + 1] - part_bounds[u]
            n_found += 1
        bounds[q + 1] = bounds[q] + c
    total = bounds[n]
    a = np.empty((n_found, 3))
    b = np.empty((n_found, 3))
    rot_bounds = np.empty(n_found + 1, np.int64)
    points = np.empty((total, 3))
    ids = np.empty(total, np.int64)
    f = 0
    for q in range(n):
        u = at_part[q]
        if u < 0:
            continue
        s = sp[regions[q]]
        prev = _find(centroid_labels, sp_ids[s])
        for j in range(3):
            b[f, j] = centroids[s, j]
            a[f, j] = centroid_dirs[prev, j] if prev >= 0 else centroids[s, j]
        rot_bounds[f] = bounds[q]
        p0 = part_bounds[u]
        for t in range(bounds[q + 1] - bounds[q]):
            ids[bounds[q] + t] = part_ids[p0 + t]
            for j in range(3):
                points[bounds[q] + t, j] = part_dirs[p0 + t, j]
        f += 1
    rot_bounds[n_found] = total
    return bounds, ids, rotated(a, b, points, rot_bounds)


@njit(cache=True)
def select_cuts(regions: np.ndarray, n_parts: np.ndarray, seed_bounds: np.ndarray,
                seed_ids: np.ndarray, seeds: np.ndarray,
                keep: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                                           np.ndarray]:
    """The cuts (``strata._Cuts``' fields) of the regions ``keep`` (bool, beside ``regions``),
    each with its first ``n_parts`` seeds (at most), in one pass: ``_Cuts.select`` as it was
    with numpy."""
    n_keep = 0
    n_seeds = 0
    for q in range(regions.size):
        if keep[q]:
            n_keep += 1
            n_seeds += min(seed_bounds[q + 1] - seed_bounds[q], n_parts[q])
    out_regions = np.empty(n_keep, np.int64)
    out_parts = np.empty(n_keep, np.int64)
    bounds = np.zeros(n_keep + 1, np.int64)
    ids = np.empty(n_seeds, np.int64)
    out_seeds = np.empty((n_seeds, 3))
    m = 0
    for q in range(regions.size):
        if not keep[q]:
            continue
        out_regions[m], out_parts[m] = regions[q], n_parts[q]
        c = min(seed_bounds[q + 1] - seed_bounds[q], n_parts[q])
        s0, o = seed_bounds[q], bounds[m]
        for t in range(c):
            ids[o + t] = seed_ids[s0 + t]
            for j in range(3):
                out_seeds[o + t, j] = seeds[s0 + t, j]
        bounds[m + 1] = o + c
        m += 1
    return out_regions, out_parts, bounds, ids, out_seeds


@njit(cache=True)
def append_parts(sp: np.ndarray, merged: np.ndarray, split: np.ndarray, alive: np.ndarray,
                 pid: np.ndarray, regions: np.ndarray, part_pid: np.ndarray,
                 part_bounds: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                   np.ndarray, np.ndarray]:
    """The regions' arrays after the cuts of :func:`apply_cuts` (``part_pid``,
    ``part_bounds``: its outputs for ``regions``), as ``strata.split_regions`` made them with
    numpy: each region cut takes its first part's tracked id and is marked split, in place; its
    other parts are appended, region after region, each of the region's superpixel, not
    merged, split, alive, with its tracked id.

    Returns
    -------
    sp, merged, split, alive, pid : ndarray
        The arrays with the parts appended (new arrays).
    """
    n = sp.size
    n_reg = regions.size
    for q in range(n_reg):
        pid[regions[q]] = part_pid[part_bounds[q]]
        split[regions[q]] = True
    size = n + part_bounds[n_reg] - n_reg
    out_sp = np.empty(size, sp.dtype)
    out_merged = np.zeros(size, np.bool_)
    out_split = np.ones(size, np.bool_)
    out_alive = np.ones(size, np.bool_)
    out_pid = np.empty(size, pid.dtype)
    out_sp[:n] = sp
    out_merged[:n] = merged
    out_split[:n] = split
    out_alive[:n] = alive
    out_pid[:n] = pid
    m = n
    for q in range(n_reg):
        s = sp[regions[q]]
        for t in range(part_bounds[q] + 1, part_bounds[q + 1]):
            out_sp[m] = s
            out_pid[m] = part_pid[t]
            m += 1
    return out_sp, out_merged, out_split, out_alive, out_pid


@njit(cache=True)
def last_generators(regions: np.ndarray, gens: np.ndarray, live: np.ndarray,
                    n: int) -> tuple[np.ndarray, np.ndarray]:
    """Each live region's generator from the last cut that made it: ``regions`` ``(M,)`` (of
    ``0 .. n-1``) and ``gens`` ``(M, 3)`` the cuts' parts, cut after cut; ``live`` the regions
    of the map, increasing. As ``strata._next_state`` found them with numpy (the table of the
    last occurrence of each region, taken to its position in ``live``).

    Returns
    -------
    at, dirs : ndarray
        ``(L,)`` int64 positions in ``live`` of the regions with a generator, increasing, and
        ``(L, 3)`` their generators.
    """
    last = np.full(n, -1, np.int64)
    for t in range(regions.size):
        last[regions[t]] = t
    count = 0
    for x in live:
        if last[x] >= 0:
            count += 1
    at = np.empty(count, np.int64)
    dirs = np.empty((count, 3))
    m = 0
    for p in range(live.size):
        t = last[live[p]]
        if t >= 0:
            at[m] = p
            for j in range(3):
                dirs[m, j] = gens[t, j]
            m += 1
    return at, dirs


@njit(cache=True)
def parts_by_superpixel(split: np.ndarray, merged: np.ndarray, sp_of: np.ndarray,
                        ids: np.ndarray, dirs: np.ndarray) -> tuple[np.ndarray, np.ndarray,
                                                                    np.ndarray, np.ndarray]:
    """``StrataState``'s split parts by superpixel, as ``strata._next_state`` grouped them with
    numpy: the strata ``split`` and not ``merged``, ordered by their superpixel's persistent
    label ``sp_of`` (a stable sort: each superpixel's in stratum order).

    Returns
    -------
    part_bounds : ndarray
        ``(U + 1,)`` int64: superpixel ``u``'s parts are ``part_bounds[u]:part_bounds[u + 1]``.
    part_labels : ndarray
        ``(U,)`` the superpixels' persistent labels, increasing.
    part_ids, part_dirs : ndarray
        ``(Q,)`` the parts' stratum ``ids`` and ``(Q, 3)`` their rows of ``dirs``.
    """
    count = 0
    for x in range(split.size):
        if split[x] and not merged[x]:
            count += 1
    part = np.empty(count, np.int64)
    m = 0
    for x in range(split.size):
        if split[x] and not merged[x]:
            part[m] = x
            m += 1
    keys = np.empty(count, sp_of.dtype)
    for t in range(count):
        keys[t] = sp_of[part[t]]
    part = part[np.argsort(keys, kind="mergesort")]
    n_sp = 0
    for t in range(count):
        if t == 0 or sp_of[part[t]] != sp_of[part[t - 1]]:
            n_sp += 1
    bounds = np.empty(n_sp + 1, np.int64)
    labels = np.empty(n_sp, sp_of.dtype)
    part_ids = np.empty(count, ids.dtype)
    part_dirs = np.empty((count, 3))
    u = 0
    for t in range(count):
        x = part[t]
        if t == 0 or sp_of[x] != sp_of[part[t - 1]]:
            bounds[u] = t
            labels[u] = sp_of[x]
            u += 1
        part_ids[t] = ids[x]
        for j in range(3):
            part_dirs[t, j] = dirs[x, j]
    bounds[n_sp] = count
    return bounds, labels, part_ids, part_dirs


@njit(cache=True)
def contested_ids(pid: np.ndarray, sa: np.ndarray) -> np.ndarray:
    """The strata that need a new id, ascending: those without a tracked id (``pid < 0``) and
    those that lose theirs to a larger stratum of the same id (the largest ``sa`` keeps it; at
    a tie the first), as ``strata._unique_ids`` found them with numpy (``numpy.lexsort((-sa,
    pid))``: every stratum but the first of each id in that order)."""
    n = pid.size
    order = np.argsort(pid, kind="mergesort")
    lose = np.zeros(n, np.bool_)
    t = 0
    while t < n:
        first = t
        best = order[t]
        t += 1
        while t < n and pid[order[t]] == pid[order[first]]:
            i = order[t]
            key_i, key_best = -sa[i], -sa[best]
            if key_i < key_best or (np.isnan(key_best) and not np.isnan(key_i)):
                lose[best] = True
                best = i
            else:
                lose[i] = True
            t += 1
    count = 0
    for i in range(n):
        if pid[i] < 0 or lose[i]:
            count += 1
    out = np.empty(count, np.int64)
    m = 0
    for i in range(n):
        if pid[i] < 0 or lose[i]:
            out[m] = i
            m += 1
    return out


@njit(cache=True)
def look_up(keys: np.ndarray, values: np.ndarray, query: np.ndarray,
            missing: int) -> np.ndarray:
    """The values of ``query``'s keys in the table ``keys`` (1-D, increasing, each value once),
    ``values`` (beside them), ``missing`` where a key is not in it: what
    ``numpy.where(hit, values[pos], missing)`` over :func:`mi_tspenv.sphere.find_sorted`'s
    positions gave, as int64."""
    out = np.empty(query.size, np.int64)
    for t in range(query.size):
        j = _find(keys, query[t])
        out[t] = values[j] if j >= 0 else missing
    return out


@njit(cache=True)
def split_cuts(g: np.ndarray, alive: np.ndarray, merged: np.ndarray, pid: np.ndarray,
               npix: np.ndarray, threshold: float, slack: float,
               gamma_a: float) -> tuple[np.ndarray, np.ndarray]:
    """The regions ``strata.split_phase`` cuts and their parts, in one pass, as it found them
    with numpy: each live region not merged whose importance ``g`` is above ``threshold``
    (times ``slack`` for a region with a tracked id, ``pid >= 0``), cut into
    ``numpy.minimum(numpy.floor(g / gamma_a), npix)`` parts when that is at least 2.

    Returns
    -------
    regions, n_parts : ndarray
        ``(C,)`` int64 the regions, increasing, and their part counts.
    """
    n = g.size
    regions = np.empty(n, np.int64)
    n_parts = np.empty(n, np.int64)
    m = 0
    for x in range(n):
        thr = threshold * (slack if pid[x] >= 0 else 1.0)
        if not (alive[x] and not merged[x] and g[x] > thr):
            continue
        v = np.floor(g[x] / gamma_a)
        if np.isnan(v):  # numpy.minimum keeps the nan, which is not >= 2
            continue
        v = min(v, float(npix[x]))
        if v >= 2.0:
            regions[m] = x
            n_parts[m] = np.int64(v)
            m += 1
    return regions[:m].copy(), n_parts[:m].copy()


@njit(cache=True)
def _spread_power(lum: float, sa: float) -> float:
    """``numpy.maximum(lum, 0.0) * sa`` of one pixel (a nan luminance stays nan)."""
    return (0.0 if lum < 0.0 else lum) * sa


@njit(cache=True)
def spread_sums(lab: np.ndarray, lum: np.ndarray, sa: np.ndarray, st: np.ndarray,
                ct: np.ndarray, sphi: np.ndarray, cphi: np.ndarray,
                n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The per-stratum sums of ``strata.cut_spread`` in two passes over the pixels, as it
    computed them with numpy (``numpy.bincount`` of every term, in pixel order).

    Pixel ``i = r W + c`` of stratum ``lab[i]`` has the power ``w = max(lum, 0) sa`` and the
    direction ``d = (st[r] sphi[c], ct[r], -st[r] cphi[c])`` (``sphere.direction_factors``'
    products: ``sphere.pixel_directions``' values, without the ``(P, 3)`` array). The first
    pass sums ``w``, ``w d`` and the pixel count per stratum; the mean direction is ``m = sum(w
    d) / numpy.maximum(sum(w), 1e-300)``; the second sums the spread ``w |d - m|^2``, the
    squared norm as ``numpy.einsum("pc,pc->p", dev, dev)`` adds the products on this CPU
    (``(x^2 + z^2) + y^2``: asserted in ``tests/test_kernels.py``). A run of pixels of one
    stratum is summed in registers, onto that stratum's running sums (as
    :func:`weighted_label_sums`): the additions of ``bincount``, in its order.

    Returns
    -------
    mean : ndarray
        ``(n, 3)`` power-weighted mean direction per stratum.
    spread : ndarray
        ``(n,)`` the spread ``S`` per stratum.
    npix : ndarray
        ``(n,)`` int64 pixel count per stratum.
    """
    h, width = st.size, sphi.size
    power = np.zeros(n)
    mean = np.zeros((n, 3))
    npix = np.zeros(n, np.int64)
    spread = np.zeros(n)
    if lab.size == 0:
        return mean, spread, npix
    cur = lab[0]
    p = s0 = s1 = s2 = 0.0
    count = 0
    i = 0
    for r in range(h):
        sr, cr, nsr = st[r], ct[r], -st[r]
        for c in range(width):
            lb = lab[i]
            if lb != cur:
                power[cur], npix[cur] = p, count
                mean[cur, 0], mean[cur, 1], mean[cur, 2] = s0, s1, s2
                cur = lb
                p, count = power[cur], npix[cur]
                s0, s1, s2 = mean[cur, 0], mean[cur, 1], mean[cur, 2]
            wi = _spread_power(lum[i], sa[i])
            p += wi
            s0 += wi * (sr * sphi[c])
            s1 += wi * cr
            s2 += wi * (nsr * cphi[c])
            count += 1
            i += 1
    power[cur], npix[cur] = p, count
    mean[cur, 0], mean[cur, 1], mean[cur, 2] = s0, s1, s2
    for x in range(n):
        p = power[x]
        if not p >= 1e-300 and not np.isnan(p):  # numpy.maximum(power, 1e-300)
            p = 1e-300
        mean[x, 0] /= p
        mean[x, 1] /= p
        mean[x, 2] /= p
    cur = lab[0]
    m0, m1, m2 = mean[cur, 0], mean[cur, 1], mean[cur, 2]
    sp = 0.0
    i = 0
    for r in range(h):
        sr, cr, nsr = st[r], ct[r], -st[r]
        for c in range(width):
            lb = lab[i]
            if lb != cur:
                spread[cur] = sp
                cur = lb
                sp = spread[cur]
                m0, m1, m2 = mean[cur, 0], mean[cur, 1], mean[cur, 2]
            d0 = sr * sphi[c] - m0
            d1 = cr - m1
            d2 = nsr * cphi[c] - m2
            sp += _spread_power(lum[i], sa[i]) * ((d0 * d0 + d2 * d2) + d1 * d1)
            i += 1
    spread[cur] = sp
    return mean, spread, npix


@njit(cache=True)
def spread_moments(lab: np.ndarray, lum: np.ndarray, sa: np.ndarray, st: np.ndarray,
                   ct: np.ndarray, sphi: np.ndarray, cphi: np.ndarray, mean: np.ndarray,
                   wide: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The power-weighted second moments ``sum w (d - mean)_i (d - mean)_j`` of the strata to
    cut (``wide``, bool per stratum), in one pass over the pixels, each term ``(w dev_i)
    dev_j`` added in pixel order as ``numpy.bincount`` did in ``strata.cut_spread`` (the
    pixels, powers and directions of :func:`spread_sums`, a run of one stratum summed in
    registers).

    Returns
    -------
    moments : ndarray
        ``(m, 3, 3)`` symmetric, row ``k`` the ``k``-th stratum to cut in stratum order.
    row_of : ndarray
        ``(n,)`` int64 each stratum's row, -1 for a stratum not to cut.
    """
    row_of = np.full(wide.size, -1, np.int64)
    m = 0
    for x in range(wide.size):
        if wide[x]:
            row_of[x] = m
            m += 1
    mom = np.zeros((m, 3, 3))
    if lab.size == 0:
        return mom, row_of
    h, width = st.size, sphi.size
    cur = lab[0]
    k = row_of[cur]
    m0, m1, m2 = mean[cur, 0], mean[cur, 1], mean[cur, 2]
    a00 = a01 = a02 = a11 = a12 = a22 = 0.0
    i = 0
    for r in range(h):
        sr, cr, nsr = st[r], ct[r], -st[r]
        for c in range(width):
            lb = lab[i]
            if lb != cur:
                if k >= 0:
                    mom[k, 0, 0], mom[k, 0, 1], mom[k, 0, 2] = a00, a01, a02
                    mom[k, 1, 1], mom[k, 1, 2], mom[k, 2, 2] = a11, a12, a22
                cur = lb
                k = row_of[cur]
                if k >= 0:
                    a00, a01, a02 = mom[k, 0, 0], mom[k, 0, 1], mom[k, 0, 2]
                    a11, a12, a22 = mom[k, 1, 1], mom[k, 1, 2], mom[k, 2, 2]
                    m0, m1, m2 = mean[cur, 0], mean[cur, 1], mean[cur, 2]
            if k >= 0:
                wi = _spread_power(lum[i], sa[i])
                d0 = sr * sphi[c] - m0
                d1 = cr - m1
                d2 = nsr * cphi[c] - m2
                w0, w1, w2 = wi * d0, wi * d1, wi * d2
                a00 += w0 * d0
                a01 += w0 * d1
                a02 += w0 * d2
                a11 += w1 * d1
                a12 += w1 * d2
                a22 += w2 * d2
            i += 1
    if k >= 0:
        mom[k, 0, 0], mom[k, 0, 1], mom[k, 0, 2] = a00, a01, a02
        mom[k, 1, 1], mom[k, 1, 2], mom[k, 2, 2] = a11, a12, a22
    for k in range(m):
        mom[k, 1, 0] = mom[k, 0, 1]
        mom[k, 2, 0] = mom[k, 0, 2]
        mom[k, 2, 1] = mom[k, 1, 2]
    return mom, row_of


@njit(cache=True)
def _signed_axis(v0: float, v1: float, v2: float) -> tuple[float, float, float]:
    """An axis signed as ``strata.cut_spread`` signed it with numpy: ``v * numpy.sign(v[b])``,
    ``b = numpy.abs(v).argmax()`` (the first largest magnitude; the first nan, if any)."""
    big, b = v0, abs(v0)
    if not np.isnan(b):
        x = abs(v1)
        if np.isnan(x) or x > b:
            big, b = v1, x
        if not np.isnan(b):
            x = abs(v2)
            if np.isnan(x) or x > b:
                big = v2
    s = 1.0 if big > 0.0 else -1.0 if big < 0.0 else 0.0 if big == 0.0 else np.nan
    return v0 * s, v1 * s, v2 * s


@njit(cache=True)
def spread_cut(lab: np.ndarray, st: np.ndarray, ct: np.ndarray, sphi: np.ndarray,
               cphi: np.ndarray, mean: np.ndarray, row_of: np.ndarray, vecs: np.ndarray,
               npix: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The cuts of ``strata.cut_spread``: the axis of the stratum to cut in row ``k`` (of
    ``row_of``, -1: not cut) is the last eigenvector ``vecs[k, :, 2]`` (``numpy.linalg.eigh``'s
    ``(m, 3, 3)``, the largest eigenvalue's) signed by :func:`_signed_axis`; its pixel is on
    the positive side when ``(d - mean) . axis > 0`` (the dot product as
    ``numpy.einsum("pc,pc->p")`` adds it on this CPU, ``(x + z) + y``); a stratum is cut when
    both sides hold pixels (``npix`` its count), its positive side becoming stratum ``N + q``,
    ``q`` the number of strata cut before it (``N = mean.shape[0]``).

    Returns
    -------
    labels : ndarray
        ``(P,)`` int32 the strata after the cuts.
    ok : ndarray
        ``(m,)`` bool, which of the strata to cut were cut.
    """
    n, m = mean.shape[0], vecs.shape[0]
    axis = np.empty((m, 3))
    for k in range(m):
        axis[k, 0], axis[k, 1], axis[k, 2] = _signed_axis(vecs[k, 0, 2], vecs[k, 1, 2],
                                                          vecs[k, 2, 2])
    out = np.empty(lab.size, np.int32)
    side = np.empty(lab.size, np.int64)  # the pixels on a positive side, in order
    n_side = 0
    moved = np.zeros(m, np.int64)
    h, width = st.size, sphi.size
    cur = -1
    k = -1
    m0 = m1 = m2 = a0 = a1 = a2 = 0.0
    i = 0
    for r in range(h):
        sr, cr, nsr = st[r], ct[r], -st[r]
        for c in range(width):
            lb = lab[i]
            out[i] = lb
            if lb != cur:
                cur = lb
                k = row_of[cur]
                if k >= 0:
                    m0, m1, m2 = mean[cur, 0], mean[cur, 1], mean[cur, 2]
                    a0, a1, a2 = axis[k, 0], axis[k, 1], axis[k, 2]
            if k >= 0:
                d0 = sr * sphi[c] - m0
                d1 = cr - m1
                d2 = nsr * cphi[c] - m2
                if (d0 * a0 + d2 * a2) + d1 * a1 > 0.0:
                    side[n_side] = i
                    n_side += 1
                    moved[k] += 1
            i += 1
    ok = np.zeros(m, np.bool_)
    new_index = np.empty(m, np.int64)
    q = n
    for x in range(n):
        k = row_of[x]
        if k >= 0 and moved[k] > 0 and moved[k] < npix[x]:
            ok[k] = True
            new_index[k] = q
            q += 1
    for t in range(n_side):
        i = side[t]
        k = row_of[lab[i]]
        if ok[k]:
            out[i] = new_index[k]
    return out, ok
