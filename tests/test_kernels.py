"""The compiled kernels give exactly what the numpy code they replaced gave (bit for bit)."""

from __future__ import annotations

import numpy as np
import pytest

from mi_tspenv import _light_kernels as lk
from mi_tspenv.sphere import (
    connected_components,
    find_sorted,
    label_adjacency,
    neighbour_indices,
    pixel_directions,
    row_solid_angles,
    unique_inverse,
)
from mi_tspenv.tsp import _flow_kernels as fk
from mi_tspenv.tsp import _strata_kernels as stk
from mi_tspenv.tsp import _superpixel_kernels as spk
from mi_tspenv.tsp.flow import warp_labels
from mi_tspenv.tsp.superpixels import fill_unlabelled


def blobs(h: int, n: int, seed: int) -> np.ndarray:
    """``(h, 2h)`` labels ``0 .. n-1`` in ragged blobs (nearest of random centres, noisy), so
    that labels come in several pieces, touch the seam and the poles."""
    rng = np.random.default_rng(seed)
    d = pixel_directions(h).reshape(-1, 3)
    c = rng.normal(size=(n, 3))
    c /= np.linalg.norm(c, axis=1, keepdims=True)
    lab = np.argmax(d @ c.T + 0.3 * rng.random((d.shape[0], n)), axis=1)
    return lab.reshape(h, 2 * h).astype(np.int64)


# -- numpy references: the code the kernels replaced -------------------------------------------


def ref_components(lab: np.ndarray) -> tuple[np.ndarray, int]:
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components as graph_components
    from skimage.measure import label as image_components

    h, w = lab.shape
    comp = image_components(lab.astype(np.int64) + 1, background=0, connectivity=1) - 1
    n_flat = int(comp.max()) + 1
    a = [comp[:, -1], comp[0, : w // 2], comp[-1, : w // 2]]
    b = [comp[:, 0], comp[0, w // 2 :], comp[-1, w // 2 :]]
    same = [lab[:, -1] == lab[:, 0], lab[0, : w // 2] == lab[0, w // 2 :],
            lab[-1, : w // 2] == lab[-1, w // 2 :]]
    ea = np.concatenate([x[m] for x, m in zip(a, same, strict=True)])
    eb = np.concatenate([x[m] for x, m in zip(b, same, strict=True)])
    graph = coo_matrix((np.ones(ea.size, dtype=np.int8), (ea, eb)), shape=(n_flat, n_flat))
    n, joined = graph_components(graph, directed=False)
    return joined[comp].astype(np.int64), int(n)


def ref_adjacency(lab: np.ndarray) -> np.ndarray:
    h, w = lab.shape
    pairs = [(lab, np.roll(lab, -1, axis=1)), (lab[:-1], lab[1:]),
             (lab[0, : w // 2], lab[0, w // 2 :]), (lab[-1, : w // 2], lab[-1, w // 2 :])]
    a = np.concatenate([p[0].ravel() for p in pairs])
    b = np.concatenate([p[1].ravel() for p in pairs])
    keep = a != b
    lo, hi = np.minimum(a[keep], b[keep]), np.maximum(a[keep], b[keep])
    n = int(lab.max()) + 1
    key = np.unique(lo * n + hi)
    return np.stack([key // n, key % n], axis=1)


def ref_fill(lab: np.ndarray, nb: np.ndarray, group) -> None:
    while True:
        idx = np.flatnonzero(lab < 0)
        if idx.size == 0:
            return
        cand = lab[nb[:, idx]]
        if group is not None:
            cand = np.where(group[nb[:, idx]] == group[idx], cand, -1)
        best = cand.max(axis=0)
        ok = best >= 0
        if not ok.any():
            return
        lab[idx[ok]] = best[ok]


def ref_refine(lab, feats, x, w, nb, n_iter, hysteresis, inv_m2, inv_s2, contrast=np.inf,
               free_hysteresis=0.0) -> None:
    for _ in range(n_iter):
        n = int(lab.max()) + 1
        wsum = np.maximum(np.bincount(lab, w, minlength=n), 1e-300)
        cx = np.stack([np.bincount(lab, w * x[:, c], minlength=n) for c in range(3)], 1)
        cx /= np.maximum(np.linalg.norm(cx, axis=1, keepdims=True), 1e-300)
        cf = np.stack([np.bincount(lab, w * feats[:, c], minlength=n) for c in range(3)], 1)
        cf /= wsum[:, None]
        cand = lab[nb]
        idx = np.flatnonzero((cand != lab).any(axis=0))
        if idx.size == 0:
            return
        cands = np.vstack([lab[idx][None], cand[:, idx]])
        df = ((feats[idx][None] - cf[cands]) ** 2).sum(-1)
        dx = ((x[idx][None] - cx[cands]) ** 2).sum(-1)
        per_label = np.ndim(inv_m2) == 1  # a weight per label: the contrast in colour units
        dist = df * (inv_m2[cands] if per_label else inv_m2) + dx * inv_s2
        best = np.argmin(dist, axis=0)
        cols = np.arange(idx.size)
        keep = np.where(df[0] * (1.0 if per_label else inv_m2) > contrast,
                        1.0 - free_hysteresis, 1.0 - hysteresis)
        move = dist[best, cols] < keep * dist[0]
        if not move.any():
            return
        lab[idx[move]] = cands[best[move], cols[move]]


def ref_colour_weights(lab, q, k, span_rule, scale, neighbours, smooth, step):
    """``TemporalSuperpixels._colour_weights`` as it was: per label min / max of ``q``, each
    combined with its neighbours' (``ufunc.at`` over the label pairs) for ``span`` (and for
    ``bright`` with ``neighbours``: the share ``t``), then ``smooth + t * step``."""
    lo, hi = np.full(k, np.inf), np.full(k, -np.inf)
    np.minimum.at(lo, lab.ravel(), q)
    np.maximum.at(hi, lab.ravel(), q)
    pairs = ref_adjacency(lab)

    def with_neighbours(values, op):
        out = values.copy()
        for a, b in ((0, 1), (1, 0)):
            op.at(out, pairs[:, a], values[pairs[:, b]])
        return out

    if span_rule:
        t = np.minimum((with_neighbours(hi, np.maximum) - with_neighbours(lo, np.minimum))
                       / scale, 1.0)
    else:
        t = np.clip(2.0 * hi / scale - 1.0, 0.0, 1.0)
        if neighbours:
            t = with_neighbours(t, np.maximum)
    return smooth + t * step


def ref_warp(labels: np.ndarray, flow: np.ndarray) -> np.ndarray:
    h, w = labels.shape
    rr, cc = np.mgrid[0:h, 0:w]
    r = np.rint(rr + flow[..., 1]).astype(np.int64)
    c = np.rint(cc + flow[..., 0]).astype(np.int64)
    over = (r < 0) | (r >= h)
    r = np.where(r < 0, -r - 1, np.where(r >= h, 2 * h - 1 - r, r))
    r = np.clip(r, 0, h - 1)
    c = np.where(over, c + w // 2, c) % w
    return labels[r, c]


# -- tests -------------------------------------------------------------------------------------


@pytest.mark.parametrize("h,n,seed", [(4, 3, 0), (16, 5, 1), (32, 40, 2), (64, 300, 3)])
def test_components_and_adjacency_equal_the_numpy_code(h, n, seed):
    lab = blobs(h, n, seed)
    comp, n_comp = connected_components(lab)
    ref, n_ref = ref_components(lab)
    assert n_comp == n_ref
    np.testing.assert_array_equal(comp, ref)
    np.testing.assert_array_equal(label_adjacency(lab), ref_adjacency(lab))


def test_adjacency_of_many_labels_uses_the_sorted_path():
    lab = np.arange(64 * 128, dtype=np.int64).reshape(64, 128)  # 8192 labels > dense limit
    np.testing.assert_array_equal(label_adjacency(lab), ref_adjacency(lab))


@pytest.mark.parametrize("h,n,seed", [(16, 5, 14), (32, 40, 15), (64, 300, 16)])
def test_drop_stray_pieces_equals_the_numpy_code(h, n, seed):
    lab = blobs(h, n, seed)
    comp, n_comp = connected_components(lab)
    lab, comp = lab.ravel(), comp.ravel()
    sa = np.repeat(row_solid_angles(h), 2 * h)
    size = np.bincount(comp, sa, minlength=n_comp)  # in pixel order
    comp_label = np.zeros(n_comp, np.int64)
    comp_label[comp] = lab
    main = np.zeros(n_comp, bool)
    for v in np.unique(lab):
        pieces = np.flatnonzero(comp_label == v)
        main[pieces[np.argmax(size[pieces])]] = True  # ties: the piece numbered first
    ref = np.where(main[comp], lab, -1)
    a = lab.copy()
    stray = spk.drop_stray_pieces(a, comp, n_comp, sa)
    assert 0 < stray.size
    np.testing.assert_array_equal(a, ref)
    np.testing.assert_array_equal(stray, np.flatnonzero(ref < 0))
    b = lab.copy()  # over the pixels of some labels only: those labels' stray pieces
    some = np.isin(lab, np.unique(lab)[::2])
    stray_of = spk.drop_stray_pieces_of(b, np.flatnonzero(some), neighbour_indices(h), sa,
                                        n)
    np.testing.assert_array_equal(b, np.where(some, ref, lab))
    np.testing.assert_array_equal(stray_of, np.flatnonzero(some & (ref < 0)))


@pytest.mark.parametrize("grouped", [False, True])
def test_fill_unlabelled_equals_the_numpy_code(grouped):
    h = 32
    lab = blobs(h, 30, 4).ravel()
    rng = np.random.default_rng(5)
    lab[rng.random(lab.size) < 0.3] = -1
    lab[(lab == 7)] = -1
    group = (blobs(h, 4, 6).ravel() if grouped else None)
    a, b, c = lab.copy(), lab.copy(), lab.copy()
    fill_unlabelled(a, neighbour_indices(h), group)
    ref_fill(b, neighbour_indices(h), group)
    np.testing.assert_array_equal(a, b)
    fill_unlabelled(c, neighbour_indices(h), group, np.flatnonzero(lab < 0))  # the holes given
    np.testing.assert_array_equal(c, b)


@pytest.mark.parametrize("n_iter", [1, 3, 50])
@pytest.mark.parametrize("contrast", [None, 1.0])
def test_refine_equals_the_numpy_code(n_iter, contrast):
    h = 32
    rng = np.random.default_rng(7)
    lab = blobs(h, 40, 8).ravel()
    feats = np.log1p(rng.random((lab.size, 3)) * 4)
    x = pixel_directions(h).reshape(-1, 3)
    w = np.repeat(row_solid_angles(h), 2 * h)
    args = (n_iter, 0.3 if contrast else 0.05, 4.0, 1.0 / (4 * np.pi / 40))
    if contrast is not None:  # hysteresis 0.3, 0.05 for pixels unlike their label
        args += (contrast, 0.05)
    a, b = lab.copy(), lab.copy()
    spk.refine(a, feats, x, w, h, *args)
    ref_refine(b, feats, x, w, neighbour_indices(h), *args)
    np.testing.assert_array_equal(a, b)
    if contrast is not None:  # the contrast term decides: without it fewer pixels move
        c = lab.copy()
        spk.refine(c, feats, x, w, h, *args[:4])
        assert (c != lab).sum() < (a != lab).sum()


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_refine_with_the_tracking_hysteresis_equals_the_numpy_code(dtype):
    # hysteresis >= 1 (the tracking's 1.5): only a pixel whose colour term to its own label
    # exceeds the contrast can move (the kernel skips the others' candidates); float32
    # features (colour_features') and float64 give the numpy code's labels
    h = 32
    rng = np.random.default_rng(9)
    lab = blobs(h, 40, 10).ravel()
    feats = np.log1p(rng.random((lab.size, 3)) * 4).astype(dtype)
    x = pixel_directions(h).reshape(-1, 3)
    w = np.repeat(row_solid_angles(h), 2 * h)
    args = (3, 1.5, 4.0, 1.0 / (4 * np.pi / 40), 1.0, 0.05)
    a, b = lab.copy(), lab.copy()
    spk.refine(a, feats, x, w, h, *args)
    ref_refine(b, feats, x, w, neighbour_indices(h), *args)
    np.testing.assert_array_equal(a, b)
    assert 0 < (a != lab).sum()  # some moved: unlike their label
    c = lab.copy()
    spk.refine(c, feats, x, w, h, *args[:4])  # no contrast: nothing can move
    np.testing.assert_array_equal(c, lab)


@pytest.mark.parametrize("hysteresis,contrast", [(0.05, np.inf), (1.5, 0.25)])
def test_refine_with_a_weight_per_label_equals_the_numpy_code(hysteresis, contrast):
    # SuperpixelParams.smooth_compactness: a colour weight per label, the contrast compared
    # with the squared colour difference itself; equal weights give the one weight's labels
    h, k = 32, 40
    rng = np.random.default_rng(21)
    lab = blobs(h, k, 22).ravel()
    feats = np.log1p(rng.random((lab.size, 3)) * 4).astype(np.float32)
    x = pixel_directions(h).reshape(-1, 3)
    w = np.repeat(row_solid_angles(h), 2 * h)
    inv_s2 = 1.0 / (4 * np.pi / k)
    weights = 0.25 + 3.75 * rng.random(k)
    a, b = lab.copy(), lab.copy()
    spk.refine(a, feats, x, w, h, 20, hysteresis, weights, inv_s2, contrast, 0.05)
    ref_refine(b, feats, x, w, neighbour_indices(h), 20, hysteresis, weights, inv_s2, contrast,
               0.05)
    np.testing.assert_array_equal(a, b)
    assert (a != lab).any()
    one, same = lab.copy(), lab.copy()
    spk.refine(one, feats, x, w, h, 20, hysteresis, 4.0, inv_s2, 4.0 * contrast, 0.05)
    spk.refine(same, feats, x, w, h, 20, hysteresis, np.full(k, 4.0), inv_s2, contrast, 0.05)
    np.testing.assert_array_equal(same, one)
    assert not np.array_equal(a, one)  # the weights decide


@pytest.mark.parametrize("span_rule,neighbours", [(True, False), (False, False), (False, True)])
def test_colour_weights_equal_the_numpy_code(span_rule, neighbours):
    # SuperpixelParams.smooth_compactness' weights (both smooth_rule values, smooth_neighbours)
    # bit for bit: ragged labels across the seam and the poles, a label with no pixel, tied and
    # random log intensities, and a real frame's superpixels
    from mi_tspenv import load_sequence
    from mi_tspenv.tsp.flow import log_level
    from mi_tspenv.tsp.superpixels import TemporalSuperpixels

    rng = np.random.default_rng(31)
    cases = []
    for h, n, seed in ((1, 2, 0), (2, 3, 1), (16, 12, 2), (32, 40, 3), (64, 300, 4)):
        lab = blobs(h, n, seed)
        q = rng.normal(scale=1.5, size=lab.size).astype(np.float32)
        cases += [(lab, q, n + 1), (lab, np.round(q).astype(np.float32), n)]  # ties
    columns = np.tile(np.arange(16), (8, 1))  # a label a column: each touches its east and
    rows = np.repeat(np.arange(8), 16).reshape(8, 16)  # west, and one across each pole
    for lab in (columns, rows):
        cases.append((lab, (2 * rng.random(lab.size)).astype(np.float32), int(lab.max()) + 1))
    frame = np.array(load_sequence("flame", resolution=(128, 64), n_frames=1)[0])
    lab = TemporalSuperpixels().step(frame).labels.astype(np.int64)
    lum = frame @ np.array([0.2126, 0.7152, 0.0722], np.float32)
    cases.append((lab, log_level(lum.ravel(), float(lum.mean())), int(lab.max()) + 1))
    smooth, step = 1.0 / 2.0**2, 1.0 / 0.5**2 - 1.0 / 2.0**2
    spread = 0
    for lab, q, k in cases:
        for scale in (0.3, 1.0, 2.0, 8.0):  # 8: no bright share is 1 (span: on the random q)
            got = spk.colour_weights(lab.ravel(), q, lab.shape[0], k, span_rule, scale,
                                     neighbours, smooth, step)
            want = ref_colour_weights(lab, q, k, span_rule, scale, neighbours, smooth, step)
            assert got.dtype == want.dtype and got.tobytes() == want.tobytes()
            alone = ref_colour_weights(lab, q, k, span_rule, scale, False, smooth, step)
            spread += int((want != alone).sum())
            if not span_rule:  # a label with no pixel has no bright pixel
                assert got[k - 1] == smooth or (lab == k - 1).any()
    assert (spread > 0) == neighbours  # the neighbours' share decides some weights


@pytest.mark.parametrize("h", [1, 2, 32])
def test_boundary_pixels_equal_the_numpy_code(h):
    lab = blobs(h, 5, 11).ravel()
    idx = np.full(lab.size + 1, -1, np.int64)
    rows = np.full(lab.size + 1, -1, np.int64)
    n = spk.boundary_pixels(lab, h, idx, rows)
    ref = np.flatnonzero((lab[neighbour_indices(h)] != lab).any(axis=0))
    assert h < 32 or 0 < ref.size < lab.size // 2
    np.testing.assert_array_equal(idx[:n], ref)
    np.testing.assert_array_equal(rows[:n], ref // (2 * h))


@pytest.mark.parametrize("seed", [12, 13])
def test_refine_tracking_a_changed_frame_equals_the_numpy_code(seed):
    # the steady frames' case: settled superpixels (the first frame's refinement), then new
    # content in a few small caps, tracking hysteresis and contrast: after the first iteration
    # few labels change, and only their pixels and neighbours are looked at
    h, k = 64, 300
    rng = np.random.default_rng(seed)
    x = pixel_directions(h).reshape(-1, 3)
    w = np.repeat(row_solid_angles(h), 2 * h)
    lab = blobs(h, k, seed).ravel()
    feats = np.log1p(rng.random((lab.size, 3)) * 4).astype(np.float32)
    first = (100, 0.05, 4.0, 1.0 / (4 * np.pi / k))
    spk.refine(lab, feats, x, w, h, *first)
    caps = rng.normal(size=(3, 3))
    caps /= np.linalg.norm(caps, axis=1, keepdims=True)
    changed = (x @ caps.T > np.cos(0.1)).any(axis=1)
    feats[changed] += np.float32(3.0)
    for n_iter in (1, 3, 20):
        args = (n_iter, 1.5, 4.0, 1.0 / (4 * np.pi / k), 10.0, 0.05)
        a, b = lab.copy(), lab.copy()
        its = spk.refine(a, feats, x, w, h, *args)
        ref_refine(b, feats, x, w, neighbour_indices(h), *args)
        np.testing.assert_array_equal(a, b)
        moved = a != lab
        assert moved.any()
        if n_iter <= 3:  # few labels changed (a few around each cap): the listed path ran
            assert np.unique(np.concatenate([a[moved], lab[moved]])).size < k // 6
        assert n_iter == 1 or its > 1  # iterations after the first ran


def test_renumber_equals_numpy_indexing():
    rng = np.random.default_rng(17)
    lab = rng.integers(0, 40, 3000)
    lab[lab == 7] = 8  # a label left empty: numbered out
    used = np.unique(lab)
    index = np.full(40, -1, np.int64)
    index[used] = np.arange(used.size)
    ids = np.sort(rng.choice(10**6, used.size, replace=False)).astype(np.int64)
    labels, pid = spk.renumber(lab, index, ids)
    assert labels.dtype == np.int32 and pid.dtype == np.int64
    np.testing.assert_array_equal(labels, np.unique(lab, return_inverse=True)[1])
    np.testing.assert_array_equal(pid, ids[index[lab]])


def test_neighbour_means_equal_the_numpy_code():
    lab = blobs(32, 60, 19)
    pairs = label_adjacency(lab)
    rng = np.random.default_rng(19)
    value, weight = rng.random(61), rng.random(61)  # label 60: no pixel, no neighbour
    to = np.concatenate([pairs[:, 0], pairs[:, 1]])
    frm = np.concatenate([pairs[:, 1], pairs[:, 0]])
    around = np.bincount(to, value[frm] * weight[frm], minlength=61)
    total = np.bincount(to, weight[frm], minlength=61)
    ref = around / np.maximum(total, 1e-300)
    got = spk.neighbour_means(pairs, value, weight)
    np.testing.assert_array_equal(got, ref)
    assert got[60] == 0.0 and (got[:60] > 0).all()


def test_warp_equals_the_numpy_code():
    h = 32
    rng = np.random.default_rng(9)
    labels = blobs(h, 20, 10)
    flow = (rng.normal(size=(h, 2 * h, 2)) * 6).astype(np.float32)
    flow[0, :3] = 0.5  # ties of rint (half to even)
    np.testing.assert_array_equal(warp_labels(labels, flow), ref_warp(labels, flow))


def test_per_label_sums_selections_and_groups():
    rng = np.random.default_rng(11)
    lab = rng.integers(0, 50, 5000)
    lab[lab == 13] = 14  # a label with no pixel
    vals = rng.random((lab.size, 3))
    w = rng.random(lab.size)
    rgb = rng.random((lab.size, 3)).astype(np.float32)
    ref = np.multiply(rgb, w[:, None], dtype=np.float64)
    for labels in (lab, np.sort(lab)):  # the second in runs of one label, as in label maps
        weighted, power, solid_angle = lk.light_sums(labels, rgb, w, 50)
        np.testing.assert_array_equal(weighted, ref)
        sums_only = lk.light_sums(labels, rgb, w, 50, False)
        assert sums_only[0].shape == (0, 3)
        np.testing.assert_array_equal(sums_only[1], power)
        np.testing.assert_array_equal(sums_only[2], solid_angle)
        np.testing.assert_array_equal(solid_angle, np.bincount(labels, w, minlength=50))
        for c in range(3):
            np.testing.assert_array_equal(power[:, c],
                                          np.bincount(labels, ref[:, c], minlength=50))
        np.testing.assert_array_equal(stk.weighted_label_sums(lab, w, vals, 50)[:, c],
                                      np.bincount(lab, w * vals[:, c], minlength=50))
    score = np.round(rng.random(lab.size), 2)  # many ties
    order = np.lexsort((-score, lab))
    first = np.ones(order.size, bool)
    first[1:] = lab[order[1:]] != lab[order[:-1]]
    arg = spk.first_argmax(score, lab, 50)
    np.testing.assert_array_equal(arg[lab[order[first]]], order[first])
    assert arg[13] == -1
    q = score.astype(np.float32)
    for labels in (lab, np.sort(lab)):
        sa, lo, hi = spk.sums_min_max(labels, w, q, 50)
        np.testing.assert_array_equal(sa, np.bincount(labels, w, minlength=50))
        np.testing.assert_array_equal(sa, spk.region_sums(labels, w, w, 50)[1])
        ref_lo, ref_hi = np.full(50, np.inf), np.full(50, -np.inf)
        np.minimum.at(ref_lo, labels, q)
        np.maximum.at(ref_hi, labels, q)
        np.testing.assert_array_equal(lo, ref_lo)
        np.testing.assert_array_equal(hi, ref_hi)
        assert lo[13] == np.inf and hi[13] == -np.inf
    mask = rng.random(50) < 0.3
    mask[13] = True  # marked, with no pixel
    got = spk.pixels_of(lab, mask)
    assert got.dtype == np.int64 and got.size
    np.testing.assert_array_equal(got, np.flatnonzero(mask[lab]))
    assert spk.pixels_of(lab, np.zeros(50, bool)).size == 0
    order, bounds = spk.group_by_label(lab, 50)
    ref = np.argsort(lab, kind="stable")
    np.testing.assert_array_equal(order, ref)
    np.testing.assert_array_equal(bounds, np.searchsorted(lab[ref], np.arange(51)))


def test_unique_inverse_equals_numpy_unique():
    rng = np.random.default_rng(12)
    top = np.iinfo(np.int64)  # a range whose span overflows int64: the sorting path
    for values in (rng.integers(5, 900, 4000), rng.integers(0, 10**12, 300), np.array([3]),
                   np.array([top.max, 0, top.min, 0])):
        u, inv = unique_inverse(values)
        ru, rinv = np.unique(values, return_inverse=True)
        np.testing.assert_array_equal(u, ru)
        np.testing.assert_array_equal(inv, rinv)
        assert inv.dtype == np.int64


def test_find_sorted_answers_as_a_dict():
    rng = np.random.default_rng(13)
    for keys in (np.unique(rng.integers(-50, 50, 40)), np.array([7]), np.array([], np.int64)):
        table = {int(k): i for i, k in enumerate(keys)}
        query = rng.integers(-60, 60, 500)
        pos, hit = find_sorted(keys, query)
        assert pos.shape == hit.shape == query.shape
        np.testing.assert_array_equal(hit, [int(q) in table for q in query])
        np.testing.assert_array_equal(pos[hit], [table[int(q)] for q in query[hit]])
        assert ((pos >= 0) & (pos < max(keys.size, 1))).all()
        for q in (-60, int(keys[0]) if keys.size else 0, 60):  # a scalar query
            j, h = find_sorted(keys, q)
            assert bool(h) == (q in table) and (not h or int(j) == table[q])


def ref_representative(dirs, lab, weight, sa, n):
    wsum = np.bincount(lab, weight, minlength=n)
    w = np.where(wsum[lab] > 0.0, weight, sa)
    mean = np.stack([np.bincount(lab, w * dirs[:, c], minlength=n) for c in range(3)], axis=1)
    norm = np.linalg.norm(mean, axis=1, keepdims=True)
    mean = np.where(norm > 1e-12, mean / np.maximum(norm, 1e-300), np.array([0.0, 1.0, 0.0]))
    score = np.einsum("pc,pc->p", dirs, mean[lab])
    order = np.lexsort((-score, lab))
    first = np.ones(order.size, dtype=bool)
    first[1:] = lab[order[1:]] != lab[order[:-1]]
    return order[first]


def test_representative_pixels_equal_the_numpy_code():
    h = 32
    lab = blobs(h, 25, 13).ravel()
    rng = np.random.default_rng(14)
    weight = rng.random(lab.size) * (rng.random(lab.size) < 0.5)
    weight[lab == 3] = 0.0  # a black stratum: solid-angle weighted
    sa = np.repeat(row_solid_angles(h), 2 * h)
    dirs = pixel_directions(h).reshape(-1, 3)
    best = lk.representative_pixels(dirs, lab, weight, sa, 25)
    np.testing.assert_array_equal(best, ref_representative(dirs, lab, weight, sa, 25))


@pytest.mark.parametrize("h", [16, 48, 256])
def test_mean_and_anchor_on_the_grid_equals_the_per_pixel_kernel(h):
    """The grid kernel (row and column direction factors, 2-D int32 labels) gives the per-pixel
    kernel's means and anchors bit for bit, black strata and empty labels included."""
    from mi_tspenv.lights import _mean_and_anchor
    from mi_tspenv.sphere import LUMINANCE, direction_factors

    factors = direction_factors(h)
    lab = blobs(h, 30, h).astype(np.int32)
    lab[lab == 7] = 8  # label 7: no pixel
    rng = np.random.default_rng(h)
    frame = (rng.random((h, 2 * h, 3)) ** 6 * 40).astype(np.float32)
    frame[lab == 3] = 0.0  # a black stratum: solid-angle weighted
    sa = np.repeat(row_solid_angles(h), 2 * h)
    expect = lk.mean_and_anchor(frame.reshape(-1, 3), lab.ravel().astype(np.int64), sa,
                                pixel_directions(h).reshape(-1, 3), LUMINANCE, 31)
    got = lk.mean_and_anchor_grid(frame, lab, row_solid_angles(h), *factors, LUMINANCE, 31)
    for a, b in zip(got, expect, strict=True):
        np.testing.assert_array_equal(a, b)
    assert got[1][7] == -1 and got[1][30] == -1
    for a, b in zip(_mean_and_anchor(frame, lab, 31), expect, strict=True):
        np.testing.assert_array_equal(a, b)


def ref_kcenter(pts, w, k, seeds=None):
    """The numpy greedy farthest-point loop :func:`mi_tspenv.kcenter.kcenter_partition` had."""
    pts = np.ascontiguousarray(pts, dtype=np.float64)
    n_pts = pts.shape[0]
    k = min(int(k), n_pts)
    w = None if w is None else np.maximum(np.asarray(w, dtype=np.float64), 0.0)
    best = np.full(n_pts, -np.inf)
    assign = np.zeros(n_pts, dtype=np.int64)
    centers: list[int] = []
    is_center = np.zeros(n_pts, dtype=bool)

    def add(idx: int) -> None:
        dot = pts @ pts[idx]
        upd = dot > best
        upd[idx] = True
        best[upd] = dot[upd]
        assign[upd] = len(centers)
        centers.append(idx)
        is_center[idx] = True

    if seeds is not None:
        for s in np.asarray(seeds, dtype=np.float64).reshape(-1, 3):
            if len(centers) >= k:
                break
            idx = int(np.argmax(pts @ s))
            if not is_center[idx] and best[idx] < 1.0:
                add(idx)
    if not centers:
        mean = (pts if w is None else pts * w[:, None]).sum(axis=0)
        if w is not None and not np.any(w > 0):
            mean = pts.sum(axis=0)
        norm = np.linalg.norm(mean)
        score = pts @ (mean / norm) if norm > 1e-12 else np.zeros(n_pts)
        if w is not None and np.any(w > 0):
            score = np.where(w > 0, score, -np.inf)
        add(int(np.argmax(score)))
    while len(centers) < k:
        gap = np.where(is_center, -np.inf, -best)
        if w is not None:
            dist = np.sqrt(np.maximum(2.0 - 2.0 * best, 0.0))
            score = np.where(is_center, -np.inf, w * dist)
            idx = int(np.argmax(score))
            if not score[idx] > 0.0:
                idx = int(np.argmax(gap))
        else:
            idx = int(np.argmax(gap))
        if not best[idx] < 1.0:
            break
        add(idx)
    return assign, np.asarray(centers, dtype=np.int64)


@pytest.mark.parametrize("n", [1, 2, 5, 109, 400, 20000])
def test_kcenter_equals_the_numpy_code(n):
    """The compiled greedy loop (BLAS dot products as numpy's) gives the numpy loop's
    assignment and centres exactly: plain, weighted (some weights 0, all 0), seeded (a repeated
    seed, more seeds than k), with duplicate points and k above the distinct points."""
    from mi_tspenv.kcenter import kcenter_partition

    rng = np.random.default_rng(n)
    pts = rng.normal(size=(n, 3))
    pts /= np.linalg.norm(pts, axis=1, keepdims=True)
    if n > 4:
        pts[3] = pts[1]  # a duplicate point
    w = rng.random(n) ** 4 * (rng.random(n) > 0.3)
    seeds = rng.normal(size=(6, 3))
    seeds[2] = seeds[0]
    cases = [(None, k, None) for k in (1, 3, 17)] + [(w, 9, None), (np.zeros(n), 4, None),
                                                     (None, 5, seeds), (w, 3, seeds),
                                                     (None, n + 3, None)]
    for weights, k, sd in cases:
        got = kcenter_partition(pts, weights, k, sd)
        expect = ref_kcenter(pts, weights, k, sd)
        for a, b in zip(got, expect, strict=True):
            np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("h", [1, 7, 16, 64, 100, 128, 256, 512])
def test_cached_grid_equals_the_direct_formula(h):
    """The cached directions (products of the rows' and columns' factors) and row solid angles
    are, bit for bit, :func:`uv_to_direction` of the pixel centres and the closed form the
    map of directions was made of before (a whole-map SIMD routine must round as the short
    arrays' one, else every kernel on the factors would differ from the per-pixel ones)."""
    from mi_tspenv.sphere import uv_to_direction

    w = 2 * h
    u, v = (np.arange(w) + 0.5) / w, (np.arange(h) + 0.5) / h
    np.testing.assert_array_equal(pixel_directions(h), uv_to_direction(u[None, :], v[:, None]))
    edges = np.pi * np.arange(h + 1) / h
    np.testing.assert_array_equal(row_solid_angles(h),
                                  (2.0 * np.pi / w) * (np.cos(edges[:-1]) - np.cos(edges[1:])))
    assert not pixel_directions(h).flags.writeable and not row_solid_angles(h).flags.writeable


def test_stray_pieces_over_some_pixels_equal_the_whole_map():
    from mi_tspenv.tsp.superpixels import enforce_connectivity

    h = 32
    base = blobs(h, 12, 15).ravel()
    enforce_connectivity(base, h)  # every label one piece, but those cut below
    rng = np.random.default_rng(16)
    lab = base.copy()
    cut = np.flatnonzero(np.isin(base, [2, 5, 9]))
    lab[cut] = 12 + rng.integers(0, 4, cut.size)  # labels 12..15 in many pieces, in 2, 5, 9
    group = base.copy()
    a, b = lab.copy(), lab.copy()
    enforce_connectivity(a, h, group=group)
    enforce_connectivity(b, h, group=group, pixels=cut)
    np.testing.assert_array_equal(a, b)
    assert connected_components(a.reshape(h, 2 * h))[1] == np.unique(a).size


def test_region_sums_mismatch_rows_and_u8():
    rng = np.random.default_rng(17)
    lum, sa = rng.random(3000), rng.random(3000)
    runs = np.repeat(rng.integers(0, 40, 300), 10)  # runs of one label, as in label maps
    for lab in (rng.integers(0, 40, 3000), runs):
        s_lum, s_sa, count = spk.region_sums(lab, lum, sa, 41)
        np.testing.assert_array_equal(s_lum, np.bincount(lab, lum, minlength=41))
        np.testing.assert_array_equal(s_sa, np.bincount(lab, sa, minlength=41))
        np.testing.assert_array_equal(count, np.bincount(lab, minlength=41))
        vals = rng.random((lab.size, 3))
        for c in range(3):
            np.testing.assert_array_equal(stk.weighted_label_sums(lab, sa, vals, 41)[:, c],
                                          np.bincount(lab, sa * vals[:, c], minlength=41))
    h = 16
    prev = rng.integers(0, 256, (h, 2 * h)).astype(np.uint8)
    cur = rng.integers(0, 256, (h, 2 * h)).astype(np.uint8)
    flow = (rng.normal(size=(h, 2 * h, 2)) * 3).astype(np.float32)
    warped = ref_warp(prev, flow)
    bad = np.abs(warped.astype(np.int16) - cur.astype(np.int16)) > 32
    np.testing.assert_array_equal(fk.mismatch_rows(prev, cur, flow, 32), bad.sum(axis=1))
    diff = fk.pulled_difference(prev, cur, flow)
    np.testing.assert_array_equal(diff, cur.astype(np.int64) - warped)
    np.testing.assert_array_equal(np.abs(diff) > 32, bad)
    v = rng.random((50, 60)) * 3 - 0.5
    np.testing.assert_array_equal(fk.scale_to_u8(v, 91.3),
                                  np.clip(v * 91.3, 0, 255).astype(np.uint8))


def test_flow_checks_equal_the_numpy_code():
    rng = np.random.default_rng(25)
    h = 16
    prev = rng.integers(0, 256, (h, 2 * h)).astype(np.uint8)
    cur = rng.integers(0, 256, (h, 2 * h)).astype(np.uint8)
    flow = (rng.normal(size=(h, 2 * h, 2)) * 3).astype(np.float32)
    length = np.hypot(flow[..., 0], flow[..., 1])
    for scale in (1.0, 1e-30, 1e20):  # hypot's under- and overflow guards
        big = (flow * np.float32(scale)).astype(np.float32)
        ref = np.hypot(big[..., 0], big[..., 1])
        _, got, _, _ = fk.flow_checks(prev, cur, big, 32, np.float32(1.0))
        np.testing.assert_array_equal(got.view(np.uint32), ref.view(np.uint32))
    # the flow gate's sums over the vectors of at least gate_min pixels, compared in float32
    # as numpy compares a float32 array with a Python float (0.6 is not a float32)
    for gate_min in (1.0, 0.6):
        far = length >= gate_min
        assert far.any() and not far.all()
        still = np.abs(cur.astype(np.int64) - prev.astype(np.int64))[far].sum()
        moved = np.abs(fk.pulled_difference(prev, cur, flow))[far].sum()
        bad, got, s, m = fk.flow_checks(prev, cur, flow, 32, np.float32(gate_min))
        assert (s, m) == (still, moved) and moved != still
        np.testing.assert_array_equal(bad, fk.mismatch_rows(prev, cur, flow, 32))
        np.testing.assert_array_equal(got.view(np.uint32), length.view(np.uint32))
    assert fk.flow_checks(prev, cur, flow, 32, np.float32(np.inf))[2:] == (0, 0)


def test_zero_still_equals_numpy_where():
    rng = np.random.default_rng(23)
    flow = (rng.normal(size=(16, 32, 2)) * 0.8).astype(np.float32)
    carry = flow - np.rint(flow)  # signed zeros and halves included
    moving = np.hypot(flow[..., 0], flow[..., 1]) >= 0.6
    assert moving.any() and not moving.all()
    ref = np.where(moving[..., None], carry, 0.0)
    spk.zero_still(carry, moving)
    assert carry.dtype == ref.dtype
    np.testing.assert_array_equal(carry.view(np.uint32), ref.view(np.uint32))


def test_median_and_max_equal_numpy():
    # the tone map's reference level: numpy.median of two frames' luminances, bit for bit, and
    # their largest, through the sampled candidates and through the fallback (a sample that
    # misleads: every sampled value far above the others)
    rng = np.random.default_rng(21)
    cases = [(np.array([3.0]), np.array([1.0])), (np.array([2.0]), np.array([5.0, 1.0])),
             (np.zeros(7), np.ones(6))]
    for _ in range(300):
        n1, n2 = rng.integers(1, 5000, 2)
        cases.append((rng.integers(0, rng.integers(1, 40), n1).astype(float),  # ties
                      np.exp(rng.normal(0, 4, n2))))
    x = rng.random(40000)
    x[:: 40009 // 2048] = 1e6  # the values sampled (every 19th of the 40009) all outliers
    cases.append((x, rng.random(9)))
    for a, b in cases:
        both = np.concatenate([a, b])
        assert fk.median_and_max(a, b) == (np.median(both), both.max())


def ref_window_share(lab: np.ndarray, radius: int) -> np.ndarray:
    h, w = lab.shape
    same = np.zeros((h, w))
    total = np.zeros((h, w))
    rows = np.arange(h)
    for dr in range(-radius, radius + 1):
        rr = rows + dr
        ok = (rr >= 0) & (rr < h)
        shifted = np.full((h, w), -1, lab.dtype)
        shifted[ok] = lab[rr[ok]]
        for dc in range(-radius, radius + 1):
            nb = np.roll(shifted, -dc, axis=1)
            total[ok] += 1
            same += (nb == lab) & ok[:, None]
    return same / total


@pytest.mark.parametrize("radius", [1, 2])
def test_window_share_equals_the_numpy_code(radius):
    lab = blobs(16, 12, 21)
    got = lk.window_share(lab, radius)
    np.testing.assert_array_equal(got, ref_window_share(lab, radius))
    assert got.min() > 0 and got.max() == 1.0 and (got < 1).any()


@pytest.mark.parametrize("radius", [1, 2, 3, 5])
def test_window_share_slides_along_runs_exactly(radius):
    # the count slid along a run of one label (a column off, a column on) equals the count of
    # every window: short runs, runs across the seam, a map narrower than the window (columns
    # counted more than once)
    rng = np.random.default_rng(22)
    runs = np.repeat(rng.integers(0, 4, (9, 10)), 3, axis=1)[:, 1:]
    for lab in (runs, np.roll(runs, 2, axis=1), rng.integers(0, 3, (3, 4))):
        lab = np.ascontiguousarray(lab, dtype=np.int32)
        np.testing.assert_array_equal(lk.window_share(lab, radius), ref_window_share(lab, radius))


def ref_window_factor(lab, wlab, radius, small, gain):
    """The window factor of every pixel of ``lab`` as numpy: the share of ``wlab``'s window
    around the pixel of ``wlab`` it lies in (nearest centre) in the pixel's own label, 1 for a
    small label, ``1 - gain (1 - share)`` below gain 1 (what ``subpixel_directions`` had)."""
    height, h = lab.shape[0], wlab.shape[0]
    rows = np.minimum(((np.arange(height) + 0.5) * h / height).astype(np.int64), h - 1)
    cols = np.minimum(((np.arange(2 * height) + 0.5) * h / height).astype(np.int64), 2 * h - 1)
    share = np.empty(lab.shape)
    for r in range(height):
        wr = rows[r]
        win_rows = np.arange(max(wr - radius, 0), min(wr + radius, h - 1) + 1)
        for c in range(2 * height):
            win_cols = (cols[c] + np.arange(-radius, radius + 1)) % (2 * h)
            window = wlab[win_rows[:, None], win_cols[None, :]]
            share[r, c] = np.count_nonzero(window == lab[r, c]) / window.size
    share[small[lab]] = 1.0
    return share if gain >= 1 else 1.0 - gain * (1.0 - share)


@pytest.mark.parametrize("h, wh, radius, gain", [(16, 16, 2, 1.0), (48, 48, 1, 0.4),
                                                 (32, 8, 2, 1.0), (24, 12, 3, 0.7)])
def test_mean_and_anchor_window_equals_the_per_pixel_kernel(h, wh, radius, gain):
    """The window's one-pass kernel gives the per-pixel kernel's means and anchors, bit for bit,
    with the solid angles times the window factor (numpy, from the shares of the window's map:
    the same map, or a coarser one with input pixels in other labels than the coarse pixel they
    lie in), small labels and gains below 1 included; at the same resolution that is
    ``window_share``'s factor, the code ``subpixel_directions`` had before the kernel."""
    from mi_tspenv.sphere import LUMINANCE, direction_factors

    wlab = blobs(wh, 12, wh).astype(np.int32)
    if wh == h:
        lab = wlab
    else:  # the coarse labels, nearest, with the pixels of a band taking a neighbour's label
        k = h // wh
        lab = np.repeat(np.repeat(wlab, k, axis=0), k, axis=1)
        band = np.zeros(lab.shape, bool)
        band[:, ::5] = True
        lab = np.where(band, np.roll(lab, 3, axis=1), lab).astype(np.int32)
    rng = np.random.default_rng(h + wh)
    frame = (rng.random((h, 2 * h, 3)) ** 6 * 40).astype(np.float32)
    frame[lab == 3] = 0.0  # a black stratum: solid-angle weighted
    small = np.bincount(wlab.ravel(), minlength=13) < 0.4 * wlab.size / 12
    assert small.any() and not small.all()
    factor = ref_window_factor(lab, wlab, radius, small, gain)
    assert (factor < 1).any() and (factor[small[lab]] == 1).all()
    sa = np.repeat(row_solid_angles(h), 2 * h) * factor.ravel()
    expect = lk.mean_and_anchor(frame.reshape(-1, 3), lab.ravel().astype(np.int64), sa,
                                pixel_directions(h).reshape(-1, 3), LUMINANCE, 13)
    rows = np.minimum(((np.arange(h) + 0.5) * wh / h).astype(np.int64), wh - 1)
    cols = np.minimum(((np.arange(2 * h) + 0.5) * wh / h).astype(np.int64), 2 * wh - 1)
    got = lk.mean_and_anchor_window(frame, lab, row_solid_angles(h), *direction_factors(h),
                                    LUMINANCE, 13, lk.window_share(wlab, radius), wlab, rows,
                                    cols, radius, small, gain)
    for a, b in zip(got, expect, strict=True):
        np.testing.assert_array_equal(a, b)
    if wh == h:
        np.testing.assert_array_equal(factor, np.where(
            small[lab], 1.0, 1.0 - gain * (1.0 - lk.window_share(lab, radius))
            if gain < 1 else lk.window_share(lab, radius)))


# -- strata: the mapping of merged groups, the adjacency sets, the splits ----------------------


def _regions(h: int, n: int, seed: int, **params):
    """A frame's ``_Regions`` over ragged blobs, with some black regions, and its ids."""
    from mi_tspenv.sphere import flat_solid_angles
    from mi_tspenv.tsp.strata import StrataParams, _Regions

    rng = np.random.default_rng(seed)
    rl = blobs(h, n, seed).ravel()
    rl = unique_inverse(rl)[1]  # every label present
    k = int(rl.max()) + 1
    sa = flat_solid_angles(h)
    level = rng.random(k) ** 3 * (rng.random(k) > 0.15)
    lum = level[rl] * (0.5 + rng.random(rl.size)) * sa
    reg = _Regions(rl.copy(), lum, sa, np.arange(k), StrataParams(**params),
                   float(lum.sum() / sa.sum()))
    reg.pid[:] = np.where(rng.random(k) < 0.5, rng.integers(0, 50, k), -1)
    sp_ids = rng.permutation(3 * k)[:k] + 100  # persistent labels
    return reg, sp_ids, rng


def _generators(reg) -> dict[int, np.ndarray]:
    """Region -> generator of its part, the last cut's (``_Regions.gen``, cut after cut)."""
    return {r: g for regions, gens in reg.gen for r, g in zip(regions.tolist(), gens,
                                                             strict=True)}


def _same_regions(a, b) -> None:
    for name in ("rl", "lum", "sa", "npix", "pid", "sp", "merged", "split", "alive"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    assert a.members == b.members
    ga, gb = _generators(a), _generators(b)
    assert sorted(ga) == sorted(gb)
    for r in ga:
        np.testing.assert_array_equal(ga[r], gb[r])


def ref_adjacency_sets(reg) -> list[set[int]]:
    """``_Regions.adjacency`` as it was: one ``set.add`` per direction of every pair."""
    h = int(np.sqrt(reg.rl.size / 2))
    adj: list[set[int]] = [set() for _ in range(reg.sp.size)]
    for a, b in label_adjacency(reg.rl.reshape(h, 2 * h)).tolist():
        adj[a].add(b)
        adj[b].add(a)
    return adj


def ref_largest_connected(nodes: list[int], adj: list[set[int]]) -> list[int]:
    todo = set(nodes)
    best: list[int] = []
    for start in nodes:
        if start not in todo:
            continue
        comp, stack = [], [start]
        todo.discard(start)
        while stack:
            x = stack.pop()
            comp.append(x)
            for y in adj[x]:
                if y in todo:
                    todo.discard(y)
                    stack.append(y)
        if len(comp) > len(best):
            best = sorted(comp)
    return best


def ref_map_groups(reg, state, gamma_prev, index_of, params) -> int:
    """``strata._map_groups`` as it was (Python sets, contracted as regions merge)."""
    adj = ref_adjacency_sets(reg)
    redirect = np.arange(reg.sp.size)
    whole = params.eq8_whole_set
    passes = (reg.gamma(reg.lum, reg.sa) <= gamma_prev).tolist()
    n = 0
    b = state.group_bounds.tolist()
    for g, gid in enumerate(state.group_ids.tolist()):
        members = state.group_labels[b[g]:b[g + 1]]
        present = [index_of[s] for s in members.tolist() if s in index_of]
        present = [p for p in present if (whole or passes[p]) and reg.alive[p]
                   and not reg.merged[p]]
        part = ref_largest_connected(present, adj)
        if len(part) < 2:
            continue
        if whole and not reg.gamma(reg.lum[part].sum(), reg.sa[part].sum()) <= gamma_prev:
            continue
        for p in part[1:]:
            reg.merge_into(p, part[0], adj, redirect)
        reg.pid[part[0]] = gid
        n += 1
    if n:
        reg.apply_redirect(redirect)
    return n


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_adjacency_sets_iterate_as_the_sets_filled_pair_by_pair(seed):
    """The neighbour sets built from the lists hold the same regions and iterate in the same
    order (which breaks ties of Eq. 4) as the sets filled by ``set.add`` over the pairs."""
    reg, _, _ = _regions(32, 150, seed)
    got, expect = reg.adjacency(), ref_adjacency_sets(reg)
    assert [list(s) for s in got] == [list(s) for s in expect]
    offs, nbrs = reg.neighbours()
    assert [sorted(s) for s in expect] == [nbrs[a:b].tolist() for a, b in
                                          zip(offs[:-1], offs[1:], strict=True)]


@pytest.mark.parametrize("whole", [False, True])
@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_map_groups_equals_the_python_code(seed, whole):
    """Groups of present and absent superpixels, disconnected ones, a superpixel in two groups
    and twice in one: the same regions merged, sums, ids, flags and pixel map."""
    from mi_tspenv.tsp.strata import StrataState, _map_groups

    reg, sp_ids, rng = _regions(32, 150, seed, eq8_whole_set=whole)
    ref = _regions(32, 150, seed, eq8_whole_set=whole)[0]
    k = sp_ids.size
    adj = ref_adjacency_sets(reg)
    groups = {}
    for gid in rng.permutation(400)[:40]:
        start = int(rng.integers(k))
        nodes = [start]
        for _ in range(int(rng.integers(1, 7))):  # a walk over neighbours, sometimes a jump
            nb = sorted(adj[nodes[-1]])
            nodes.append(int(rng.integers(k)) if rng.random() < 0.15 or not nb
                         else nb[int(rng.integers(len(nb)))])
        labels = sp_ids[nodes].tolist() + [5000 + int(gid)]  # and one absent superpixel
        groups[int(gid)] = np.array(labels, np.int64)
    first = next(iter(groups))
    groups[first] = np.concatenate([groups[first], groups[first][:1]])
    state = StrataState(group_ids=np.array(list(groups), np.int64),
                        group_labels=np.concatenate(list(groups.values())),
                        group_bounds=np.cumsum([0] + [len(m) for m in groups.values()]))
    gamma_prev = float(np.median(reg.gamma(reg.lum, reg.sa))) * (4.0 if whole else 1.5)
    index_of = {int(s): i for i, s in enumerate(sp_ids.tolist())}
    n_ref = ref_map_groups(ref, state, gamma_prev, index_of, ref.p)
    assert _map_groups(reg, state, gamma_prev, sp_ids, reg.p) == n_ref > 3
    _same_regions(reg, ref)


def _merge_status(reg, threshold, min_live, cap) -> int:
    """Status of :func:`~mi_tspenv.tsp._strata_kernels.merge_regions` on copies of ``reg``'s
    arrays, with the neighbours: 0 done, 2 stopped at a tie."""
    offs, nbrs = reg.neighbours()
    arrays = [x.copy() for x in (reg.lum, reg.sa, reg.npix, reg.pid, reg.sp, reg.merged,
                                 reg.alive)]
    p = reg.p
    return stk.merge_regions(offs, nbrs, *arrays, reg.split, np.arange(reg.sp.size),
                             threshold, 1.0 + p.decision_hysteresis, min_live, cap,
                             float(p.a), float(p.b), float(p.intensity_eps),
                             float(reg.mean_lum))[0]


def test_redirected_equals_pointer_jumping():
    """Chains of merges (a region merged into one merged later), roots and untouched regions:
    the pixel map numpy's pointer jumping and take gave."""
    rng = np.random.default_rng(5)
    n = 300
    redirect = np.arange(n)
    for i in rng.permutation(n)[:200].tolist():  # merge i into a live region, in turn
        live = np.flatnonzero(redirect == np.arange(n))
        live = live[live != i]
        if redirect[i] == i and live.size:
            redirect[i] = rng.choice(live)
    rl = rng.integers(0, n, 5000)
    root = redirect.copy()
    while True:
        nxt = root[root]
        if np.array_equal(nxt, root):
            break
        root = nxt
    assert np.count_nonzero(root != redirect) > 20  # chains longer than one step
    got = stk.redirected(rl, redirect)
    assert got.dtype == np.int64
    np.testing.assert_array_equal(got, root[rl])


@pytest.mark.parametrize("ties", [False, True])
@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_merge_phase_equals_the_python_sets(seed, ties):
    """The merges of ``merge_regions`` (Eqs. 3-5, the cap, the count floor, hysteresis, split
    and merged regions, regions merged again) are those of the Python code contracting
    neighbour sets: the same regions, sums, ids, flags, members and pixel map. With black
    regions side by side (equal minima of Eq. 4, which only the sets' order breaks) the kernel
    stops and ``merge_phase`` leaves the phase to the sets."""
    import copy

    from mi_tspenv.tsp.strata import _merge_phase_sets, merge_phase

    reg, _, rng = _regions(32, 150, seed, decision_hysteresis=(0.0, 0.5)[seed % 2],
                           intensity_eps=(1.0, 3.0)[seed // 2])
    n = reg.sp.size
    if ties:
        reg.lum[rng.random(n) < 0.4] = 0.0
    else:  # no two regions alike
        reg.lum += (1.0 + rng.random(n)) * 1e-6 * reg.lum.max()
    reg.split[rng.random(n) < 0.1] = True
    reg.merged[rng.random(n) < 0.1] = True
    g = reg.gammas()
    threshold = float(np.median(g[g > 0])) * (1.0, 2.0)[seed % 2]
    cap = (np.inf, 0.7 * float(np.mean(g[g > 0])))[seed % 2]
    min_live = (0, n - 25)[seed == 2]
    ref = copy.deepcopy(reg)
    assert _merge_status(reg, threshold, min_live, cap) == (2 if ties else 0)
    n_ref = _merge_phase_sets(ref, threshold, min_live, cap)
    assert merge_phase(reg, threshold, min_live, cap) == n_ref > 10
    _same_regions(reg, ref)
    assert merge_phase(reg, threshold, min_live, cap) == _merge_phase_sets(ref, threshold,
                                                                           min_live, cap)
    _same_regions(reg, ref)


def ref_split_region(reg, k, pix, n_parts, dirs, seed_ids=None, seed_dirs=None) -> None:
    """``strata.split_region`` as it was, with the numpy k-center of :func:`ref_kcenter`."""
    if seed_dirs is not None and len(seed_dirs):
        snapped = np.argmax(dirs[pix] @ np.asarray(seed_dirs).T, axis=0)
        first = np.sort(np.unique(snapped, return_index=True)[1])
        seed_ids, seed_dirs = seed_ids[first], seed_dirs[first]
    weights = reg.lum_pix[pix] if reg.p.weighted_split else None
    assign, centers = ref_kcenter(dirs[pix], weights, n_parts, seed_dirs)
    used = np.unique(assign)
    n_seeds = 0 if seed_ids is None else len(seed_ids)
    pids = [int(seed_ids[part]) if part < n_seeds else -1 for part in used.tolist()]
    reg.pid[k] = pids[0]
    reg.split[k] = True
    start = reg.sp.size
    of, n = np.full(len(pids) - 1, k, np.int64), len(pids) - 1  # _Regions.append_parts as it was
    reg.sp = np.concatenate([reg.sp, reg.sp[of]])
    reg.merged = np.concatenate([reg.merged, np.zeros(n, bool)])
    reg.split = np.concatenate([reg.split, np.ones(n, bool)])
    reg.alive = np.concatenate([reg.alive, np.ones(n, bool)])
    reg.pid = np.concatenate([reg.pid, np.array(pids[1:], np.int64)])
    index = np.concatenate([[k], np.arange(start, start + used.size - 1)])
    reg.gen.append((index, dirs[pix[centers[used]]]))
    reg.rl[pix] = index[np.searchsorted(used, assign)]


def _flat_cuts(cuts: list[tuple]):
    """``(k, n_parts, seed_ids, seed_dirs)`` of each region (None, None: no seeds) as the flat
    ``strata._Cuts`` that ``split_regions`` takes."""
    from mi_tspenv.tsp.strata import _Cuts

    seeded = [c for c in cuts if c[3] is not None]
    bounds = np.concatenate([[0], np.cumsum([0 if c[3] is None else len(c[3]) for c in cuts])])
    return _Cuts(np.array([c[0] for c in cuts], np.int64), np.array([c[1] for c in cuts], np.int64),
                 bounds.astype(np.int64),
                 np.concatenate([np.empty(0, np.int64), *[c[2] for c in seeded]]).astype(np.int64),
                 np.concatenate([np.empty((0, 3)), *[c[3] for c in seeded]]))


@pytest.mark.parametrize("weighted", [True, False])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_split_regions_equals_the_python_code(seed, weighted):
    """Regions cut one after the other: unseeded, seeded (one seed, a repeated seed, two seeds
    snapping to one pixel, more parts than seeds), black and one-pixel-short regions."""
    from mi_tspenv.tsp._superpixel_kernels import group_by_label
    from mi_tspenv.tsp.strata import split_regions

    reg, _, rng = _regions(32, 60, seed, weighted_split=weighted)
    ref = _regions(32, 60, seed, weighted_split=weighted)[0]
    dirs = pixel_directions(32).reshape(-1, 3)
    order, bounds = group_by_label(reg.rl, reg.sp.size)
    cuts = []
    for q, k in enumerate(rng.permutation(reg.sp.size)[:12].tolist()):
        pix = order[bounds[k] : bounds[k + 1]]
        n_parts = int(min(rng.integers(2, 7), pix.size))
        if n_parts < 2:
            continue
        if q % 3 == 0:
            cuts.append((k, n_parts, None, None))
            continue
        m = 1 if q % 3 == 1 and q < 6 else int(rng.integers(2, 5))
        sd = dirs[pix[rng.integers(pix.size, size=m)]] + 0.01 * rng.normal(size=(m, 3))
        if m > 2:
            sd[1] = sd[0]  # a repeated seed
            sd[2] = sd[0] * (1 + 1e-9)  # one snapping to the same pixel
        sd /= np.linalg.norm(sd, axis=1, keepdims=True)
        cuts.append((k, n_parts, rng.integers(0, 90, m), sd))
    assert len(cuts) >= 8
    cut = split_regions(reg, _flat_cuts(cuts), dirs)
    pixels = [order[bounds[k] : bounds[k + 1]] for k, *_ in cuts]
    np.testing.assert_array_equal(cut, np.sort(np.concatenate(pixels)))
    for (k, n_parts, ids, sd), pix in zip(cuts, pixels, strict=True):
        ref_split_region(ref, k, pix, n_parts, dirs, ids, sd)
    _same_regions(reg, ref)


def ref_rotation(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``strata._rotation`` as it was: the rotation taking ``a`` to ``b`` (Rodrigues)."""
    a0, a1, a2 = a.tolist()
    b0, b1, b2 = b.tolist()
    v0, v1, v2 = a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0
    c = float(np.dot(a, b))
    if c < -1.0 + 1e-9:
        return -np.eye(3)
    vx = np.array([[0.0, -v2, v1], [v2, 0.0, -v0], [-v1, v0, 0.0]])
    return np.eye(3) + vx + vx @ vx / (1.0 + c)


def test_rotated_points_equal_the_numpy_code():
    """Groups of 1 to 6 points turned by the rotation of their pair of unit vectors (near,
    far, equal and opposite pairs): ``points @ R.T`` of numpy, bit for bit."""
    rng = np.random.default_rng(5)
    n = 200
    a = rng.normal(size=(n, 3))
    a /= np.linalg.norm(a, axis=1, keepdims=True)
    b = a + rng.choice([1e-3, 0.1, 2.0], size=(n, 1)) * rng.normal(size=(n, 3))
    b /= np.linalg.norm(b, axis=1, keepdims=True)
    b[0], b[1] = a[0], -a[1]
    sizes = rng.integers(1, 7, n)
    bounds = np.concatenate([[0], np.cumsum(sizes)])
    pts = rng.normal(size=(bounds[-1], 3))
    got = stk.rotated(a, b, pts, bounds)
    for q in range(n):
        seg = pts[bounds[q] : bounds[q + 1]]
        np.testing.assert_array_equal(got[bounds[q] : bounds[q + 1]],
                                      seg @ ref_rotation(a[q], b[q]).T)


def test_part_map_equals_numpy_where():
    rng = np.random.default_rng(5)
    labels = rng.integers(0, 40, 3000)
    split = rng.random(40) < 0.4
    ids = rng.integers(0, 10**6, 40)
    out = stk.part_map(labels, split, ids)
    assert out.dtype == np.int64
    np.testing.assert_array_equal(out, np.where(split[labels], ids[labels], -1))
    assert (out == -1).any() and (out >= 0).any()


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_log_argument_equals_the_numpy_passes(dtype):
    rng = np.random.default_rng(29)
    values = (rng.lognormal(0.0, 3.0, (64, 96)) * rng.integers(0, 2, (64, 96))).astype(dtype)
    values[0, :4] = [np.finfo(np.float32).max, 1e38, np.nan, 0.0]  # saturated, nan, zero
    if dtype == np.float64:
        values[1, 0] = 1e300  # beyond float32: inf after the cast, then saturated
    for ref in (0.37, 1e-30):
        with np.errstate(over="ignore"):
            want = np.divide(values, np.float32(ref), dtype=np.float32)
        np.minimum(want, np.float32(3e38), out=want)
        want += np.float32(1.0)
        got = fk.log_argument(values, np.float32(ref))
        assert got.dtype == np.float32 and got.shape == (values.size,)
        np.testing.assert_array_equal(got.view(np.uint32), want.ravel().view(np.uint32))


def test_superpixel_sums_equal_the_two_kernels_and_numpy_norm():
    rng = np.random.default_rng(31)
    lab = np.sort(rng.integers(0, 60, 4000))  # in runs, as in label maps
    lab[::7] = rng.integers(0, 60, lab[::7].size)  # and not
    lab[lab == 17] = 18  # a label with no pixel
    lum, sa = rng.random(lab.size), rng.random(lab.size)
    dirs = rng.normal(size=(lab.size, 3))
    weighted, s_lum, s_sa, count = stk.superpixel_sums(lab, lum, sa, dirs, 62)
    want = stk.weighted_label_sums(lab, sa, dirs, 62)
    want /= np.maximum(np.linalg.norm(want, axis=1, keepdims=True), 1e-300)
    np.testing.assert_array_equal(weighted, want)
    for got, want in zip((s_lum, s_sa, count), spk.region_sums(lab, lum, sa, 62), strict=True):
        assert got.dtype == want.dtype
        np.testing.assert_array_equal(got, want)
    assert count[17] == 0 and count[61] == 0


def test_mean_and_std_without_numpys_python_equal_numpys():
    # superpixels._mean and strata._mean_std repeat numpy's own steps: bit for bit its mean
    # (float32 and float64, 1-D and 2-D) and its mean and std
    from mi_tspenv.tsp.strata import _mean_std
    from mi_tspenv.tsp.superpixels import _mean

    rng = np.random.default_rng(5)
    for _ in range(400):
        n = int(rng.integers(2, 3000))
        x = rng.random(n) * 10.0 ** rng.uniform(-6, 6)
        for v in (x, x.astype(np.float32), x[: n - n % 2].reshape(-1, 2)):
            got, ref = _mean(v), v.mean()
            assert got.dtype == ref.dtype and got.tobytes() == ref.tobytes()
        mean, std = _mean_std(x)
        assert mean.tobytes() == x.mean().tobytes() and std.tobytes() == x.std().tobytes()


def ref_part_seeds(r, sp, split, sp_ids, centroids, part_labels, part_bounds, part_ids,
                   part_dirs, centroid_labels, centroid_dirs):
    """``strata.build_strata``'s ``seeds_of`` as it was with numpy (a non-empty ``r`` and
    ``part_labels``)."""
    bounds = np.zeros(r.size + 1, np.int64)
    s = sp[r]
    sid = sp_ids[s]
    u, hit = find_sorted(part_labels, sid)
    found = ((s >= 0) & ~split[r] & hit).nonzero()[0]
    if found.size == 0:
        return bounds, np.empty(0, np.int64), np.empty((0, 3))
    s, sid, u = s[found], sid[found], u[found]
    count = part_bounds[u + 1] - part_bounds[u]
    seeds_per = np.zeros(r.size, np.int64)
    seeds_per[found] = count
    seeds_per.cumsum(out=bounds[1:])
    at = bounds[found]
    flat = np.arange(int(bounds[-1])) + (part_bounds[u] - at).repeat(count)
    b = centroids[s]
    if centroid_labels.size == 0:
        a = b.copy()
    else:
        pos, hit = find_sorted(centroid_labels, sid)
        a = np.where(hit[:, None], centroid_dirs[pos], b)
    moved = stk.rotated(a, b, part_dirs[flat], np.concatenate((at, bounds[-1:])))
    return bounds, part_ids[flat], moved


def ref_select(regions, n_parts, seed_bounds, seed_ids, seeds, keep):
    """``strata._Cuts.select`` as it was with numpy."""
    count = seed_bounds[1:] - seed_bounds[:-1]
    region_of = np.arange(count.size).repeat(count)
    rank = np.arange(seed_ids.size) - seed_bounds[:-1].repeat(count)
    take = keep[region_of] & (rank < n_parts[region_of])
    bounds = np.zeros(int(np.count_nonzero(keep)) + 1, np.int64)
    np.minimum(count, n_parts)[keep].cumsum(out=bounds[1:])
    return regions[keep], n_parts[keep], bounds, seed_ids[take], seeds[take]


@pytest.mark.parametrize("seed", range(6))
def test_part_seeds_and_select_cuts_equal_the_numpy_code(seed):
    """The tracked parts moved with their superpixels (whole superpixels, split ones, merged
    regions, superpixels new on this frame or without a previous centroid) and the cuts kept
    with their first seeds: what the numpy code gave, bit for bit."""
    rng = np.random.default_rng(seed)
    k = 60
    sp_ids = np.sort(rng.choice(400, k, replace=False)).astype(np.int64)
    n_reg = k + 20
    sp = np.concatenate([np.arange(k), rng.integers(0, k, 20)]).astype(np.int64)
    sp[rng.random(n_reg) < 0.15] = -1  # merged regions
    split = rng.random(n_reg) < 0.2
    centroids = rng.normal(size=(k, 3))
    centroids /= np.linalg.norm(centroids, axis=1, keepdims=True)
    part_labels = np.sort(rng.choice(np.concatenate([sp_ids, 400 + np.arange(20)]),
                                     25, replace=False)).astype(np.int64)
    part_bounds = np.concatenate([[0], np.cumsum(rng.integers(1, 6, part_labels.size))])
    part_ids = rng.integers(0, 1000, part_bounds[-1]).astype(np.int64)
    part_dirs = rng.normal(size=(part_bounds[-1], 3))
    centroid_labels = (np.sort(rng.choice(sp_ids, k - 10, replace=False)) if seed % 3
                       else np.empty(0, np.int64))
    centroid_dirs = rng.normal(size=(centroid_labels.size, 3))
    centroid_dirs /= np.maximum(np.linalg.norm(centroid_dirs, axis=1, keepdims=True), 1e-300)
    if seed == 1:
        centroid_dirs[0] = -centroids[np.searchsorted(sp_ids, centroid_labels[0])]
    regions = rng.permutation(n_reg)[: n_reg // 2].astype(np.int64)
    args = (regions, sp, split, sp_ids, centroids, part_labels, part_bounds, part_ids,
            part_dirs, centroid_labels, centroid_dirs)
    got = stk.part_seeds(*args)
    want = ref_part_seeds(*args)
    assert want[0][-1] > 0
    for g, w in zip(got, want, strict=True):
        assert g.dtype == w.dtype
        np.testing.assert_array_equal(g, w)
    n_parts = rng.integers(0, 5, regions.size).astype(np.int64)
    cut = (regions, n_parts, *got, n_parts >= 2)
    for g, w in zip(stk.select_cuts(*cut), ref_select(*cut), strict=True):
        assert g.dtype == w.dtype
        np.testing.assert_array_equal(g, w)


def ref_last_generators(regions, gens, live, n):
    """``strata._next_state``'s table of each live region's last generator, as it was."""
    from mi_tspenv.tsp.strata import _table

    regions, gens = _table(regions, gens)
    at = np.full(n, -1, np.int64)
    at[live] = np.arange(live.size)
    regions = at[regions]
    return regions[regions >= 0], gens[regions >= 0]


def ref_parts_by_superpixel(split, merged, sp_of, ids, dirs):
    """``strata._next_state``'s split parts by superpixel, as they were."""
    part = (split & ~merged).nonzero()[0]
    part = part[sp_of[part].argsort(kind="stable")]
    of = sp_of[part]
    starts = np.ones(of.size + 1, bool)
    starts[1:-1] = of[1:] != of[:-1]
    bounds = starts.nonzero()[0]
    return bounds, of[bounds[:-1]], ids[part], dirs[part]


@pytest.mark.parametrize("seed", range(4))
def test_next_states_part_tables_equal_the_numpy_code(seed):
    """Regions cut several times (the last cut wins), dead ones, strata with no split part,
    superpixels with several parts: the tables ``StrataState`` takes, bit for bit."""
    rng = np.random.default_rng(seed)
    n = 90
    live = np.sort(rng.choice(n, 60, replace=False)).astype(np.int64)
    regions = rng.integers(0, n, 70).astype(np.int64)
    if seed == 0:
        regions = np.sort(np.unique(regions))  # one cut: the keys already increase
    gens = rng.normal(size=(regions.size, 3))
    got = stk.last_generators(regions, gens, live, n)
    for g, w in zip(got, ref_last_generators(regions, gens, live, n), strict=True):
        assert g.dtype == w.dtype
        np.testing.assert_array_equal(g, w)
    m = live.size
    split = rng.random(m) < (0.0 if seed == 3 else 0.6)
    merged = rng.random(m) < 0.2
    sp_of = rng.choice(np.arange(1000, 1030), m).astype(np.int64)
    ids = rng.permutation(5000)[:m].astype(np.int64)
    dirs = rng.normal(size=(m, 3))
    got = stk.parts_by_superpixel(split, merged, sp_of, ids, dirs)
    for g, w in zip(got, ref_parts_by_superpixel(split, merged, sp_of, ids, dirs), strict=True):
        assert g.dtype == w.dtype
        np.testing.assert_array_equal(g, w)


def ref_contested(pid, sa):
    """The strata ``strata._unique_ids`` gave new ids to, as it was with numpy."""
    order = np.lexsort((-sa, pid))
    dup = np.zeros(pid.size, bool)
    dup[order[1:]] = pid[order[1:]] == pid[order[:-1]]
    return ((pid < 0) | dup).nonzero()[0]


@pytest.mark.parametrize("seed", range(4))
def test_contested_ids_equal_numpys_lexsort(seed):
    """Ids shared by several strata (the largest keeps it; equal sizes: the first), strata
    without an id, sizes of nan and of both zeros: the strata that need a new id."""
    rng = np.random.default_rng(seed)
    n = 300
    pid = rng.integers(-1, 80, n).astype(np.int64)
    sa = rng.choice([0.5, 1.0, 2.0], n) if seed % 2 else rng.random(n)
    if seed == 2:
        sa[rng.integers(0, n, 20)] = np.nan
        sa[:10], sa[10:20] = 0.0, -0.0
    got = stk.contested_ids(pid, sa)
    assert got.dtype == np.int64
    np.testing.assert_array_equal(got, ref_contested(pid, sa))


def test_look_up_equals_numpy_where_over_find_sorted():
    """Keys in the table, between and beyond its keys, and an empty table."""
    rng = np.random.default_rng(3)
    keys = np.sort(rng.choice(500, 80, replace=False)).astype(np.int64)
    values = rng.integers(0, 10**6, keys.size).astype(np.int64)
    query = rng.integers(-5, 520, 400).astype(np.int64)
    pos, hit = find_sorted(keys, query)
    np.testing.assert_array_equal(stk.look_up(keys, values, query, -1),
                                  np.where(hit, values[pos], -1))
    empty = np.empty(0, np.int64)
    np.testing.assert_array_equal(stk.look_up(empty, empty, query, -1), np.full(query.size, -1))


def ref_split_cuts(g, alive, merged, pid, npix, beta, gamma_a, hysteresis):
    """``strata.split_phase``'s regions to cut and their part counts, as they were."""
    thr = beta * gamma_a * np.where(pid >= 0, 1.0 + hysteresis, 1.0)
    todo = (alive & ~merged & (g > thr)).nonzero()[0]
    n_parts = np.minimum(np.floor(g[todo] / gamma_a), npix[todo])
    keep = n_parts >= 2
    return todo[keep], n_parts[keep].astype(np.int64)


@pytest.mark.parametrize("hysteresis", [0.0, 0.3])
def test_split_cuts_equal_the_numpy_code(hysteresis):
    """Dead (nan), merged, tracked and untracked regions around the threshold, regions of one
    pixel and importances of inf: the regions cut and their part counts."""
    rng = np.random.default_rng(7)
    n = 400
    g = rng.random(n) ** 4 * 12.0
    alive = rng.random(n) > 0.1
    g[~alive] = np.nan
    g[:5] = np.inf
    merged = rng.random(n) < 0.2
    pid = np.where(rng.random(n) < 0.5, rng.integers(0, 90, n), -1).astype(np.int64)
    npix = rng.integers(1, 9, n).astype(np.int64)
    beta, gamma_a = 2.0, 0.5
    got = stk.split_cuts(g, alive, merged, pid, npix, beta * gamma_a, 1.0 + hysteresis, gamma_a)
    want = ref_split_cuts(g, alive, merged, pid, npix, beta, gamma_a, hysteresis)
    assert want[0].size > 20
    for a, b in zip(got, want, strict=True):
        assert a.dtype == b.dtype
        np.testing.assert_array_equal(a, b)


def ref_cut_spread(lum, sa_pix, labels, ids, factor, half_ids, new_id, max_lights=None,
                   terms=None):
    """``strata.cut_spread`` as it was with numpy (17f7cc8), which its kernels replaced; its
    intermediate arrays put in ``terms`` (a dict) when given."""
    h = labels.shape[0]
    lab = labels.ravel().astype(np.int64)
    n = int(ids.size)
    w = np.maximum(lum, 0.0) * sa_pix
    dirs = pixel_directions(h).reshape(-1, 3)
    power = np.bincount(lab, w, n)
    mean = np.stack([np.bincount(lab, w * dirs[:, c], n) for c in range(3)], axis=1)
    mean /= np.maximum(power, 1e-300)[:, None]
    dev = dirs - mean[lab]
    spread = np.bincount(lab, w * np.einsum("pc,pc->p", dev, dev), n)
    npix = np.bincount(lab, minlength=n)
    if terms is not None:
        terms.update(mean=mean, spread=spread, npix=npix)
    wide = (spread > factor * spread.mean()) & (npix >= 2)
    if max_lights is not None and int(wide.sum()) > max_lights - n:
        room = max(max_lights - n, 0)
        order = np.flatnonzero(wide)[np.argsort(-spread[wide], kind="stable")]
        wide[order[room:]] = False
    if not wide.any():
        half_ids.clear()
        return labels, ids
    sel = np.flatnonzero(wide)
    pix = np.flatnonzero(wide[lab])
    moments = np.zeros((sel.size, 3, 3))
    row = np.searchsorted(sel, lab[pix])
    for i in range(3):
        for j in range(i, 3):
            moments[:, i, j] = moments[:, j, i] = np.bincount(
                row, w[pix] * dev[pix, i] * dev[pix, j], sel.size)
    axis = np.linalg.eigh(moments)[1][:, :, 2]
    big = np.abs(axis).argmax(axis=1)
    axis *= np.sign(axis[np.arange(sel.size), big])[:, None]
    side = np.einsum("pc,pc->p", dev[pix], axis[row]) > 0
    if terms is not None:
        terms.update(sel=sel, moments=moments, pix=pix, side=side)
    moved = np.bincount(row[side], minlength=sel.size)
    ok = (moved > 0) & (moved < npix[sel])
    new_index = np.where(ok, n + np.cumsum(ok) - 1, -1)
    take = side & ok[row]
    lab[pix[take]] = new_index[row[take]]
    parents = ids[sel[ok]].tolist()
    kept = {p: half_ids[p] for p in parents if p in half_ids}
    half_ids.clear()
    half_ids.update(kept)
    extra = np.empty(len(parents), np.int64)
    for k, p in enumerate(parents):
        if p not in half_ids:
            half_ids[p] = new_id()
        extra[k] = half_ids[p]
    return lab.reshape(labels.shape).astype(np.int32), np.concatenate([ids, extra])


@pytest.fixture(scope="module")
def spread_sequences() -> list[list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]]]:
    """``(lum, sa, labels, ids)`` of consecutive frames, as the sampler hands them to
    ``cut_spread``: four frames each of ``flame``, ``sunsky`` and ``room`` at 128x64 (the
    strata of tsp with ``n_superpixels=230``), and four random frames (ragged blobs, HDR
    luminance with black pixels and black blobs, ids carried from frame to frame)."""
    import mi_tspenv
    from mi_tspenv import load_sequence
    from mi_tspenv.sphere import flat_solid_angles, luminance

    out = []
    for name in ("flame", "sunsky", "room"):
        seq = load_sequence(name, resolution=(128, 64), n_frames=4)
        sampler = mi_tspenv.OnlineSampler("tsp", n_superpixels=230)
        frames = []
        for i in range(4):
            frame = np.array(seq[i])
            sampler.step(frame)
            st = sampler._impl.last_strata
            frames.append((luminance(frame).ravel(), flat_solid_angles(64),
                           st.labels, st.ids))
        out.append(frames)
    rng = np.random.default_rng(11)
    frames = []
    ids = rng.permutation(10**6)[:60].astype(np.int64)
    for seed in range(4):
        lab = blobs(48, 60, seed)
        lum = rng.lognormal(0.0, 2.0, lab.size) * (rng.random(lab.size) > 0.05)
        lum[(lab == seed).ravel()] = 0.0  # a black stratum: no power, no direction
        frames.append((lum, flat_solid_angles(48), lab.astype(np.int32), ids.copy()))
        ids[rng.random(60) < 0.2] = rng.integers(10**6, 2 * 10**6)
    out.append(frames)
    return out


@pytest.mark.parametrize("cap", [None, 5, 0, -3])
def test_cut_spread_equals_the_numpy_code(cap, spread_sequences):
    """On 16 frames (12 real, 4 random), the kernels' ``cut_spread`` gives main's numpy
    labels (and dtype), ids and half ids, frame after frame (the half ids carried), with no
    cap on the count and with ``max_lights`` the frame's strata plus ``cap`` (0 and below: no
    room for a cut), a stratum cut again on the next frame keeping its half's id; and each
    kernel gives the numpy code's intermediate arrays bit for bit
    (the means, spreads and counts, the second moments, the side of every pixel), which the
    labels alone rarely show (a last-bit change seldom moves a threshold or a side)."""
    from mi_tspenv.sphere import direction_factors
    from mi_tspenv.tsp.strata import cut_spread

    x = np.random.default_rng(3).normal(size=(1000, 3)) * 10.0 ** np.arange(-4, 5, 4)
    y = np.random.default_rng(4).normal(size=(1000, 3))
    # the order in which numpy's einsum adds a row's three products on this CPU, the kernels'
    np.testing.assert_array_equal(np.einsum("pc,pc->p", x, y),
                                  (x[:, 0] * y[:, 0] + x[:, 2] * y[:, 2]) + x[:, 1] * y[:, 1])
    n_cut = n_again = 0
    for frames in spread_sequences:
        half_got: dict[int, int] = {}
        half_want: dict[int, int] = {}
        new_got = iter(range(10**7, 2 * 10**7)).__next__
        new_want = iter(range(10**7, 2 * 10**7)).__next__
        for lum, sa, labels, ids in frames:
            ml = None if cap is None else ids.size + cap
            before = set(half_got.values())
            got = cut_spread(lum, sa, labels, ids, 1.2, half_got, new_got, ml)
            terms: dict = {}
            want = ref_cut_spread(lum, sa, labels, ids, 1.2, half_want, new_want, ml, terms)
            factors = direction_factors(labels.shape[0])
            lab = labels.ravel()
            mean, spread, npix = stk.spread_sums(lab, lum, sa, *factors, ids.size)
            for a, b in ((mean, terms["mean"]), (spread, terms["spread"]),
                         (npix, terms["npix"])):
                np.testing.assert_array_equal(a, b)
            if "sel" in terms:
                wide = np.zeros(ids.size, bool)
                wide[terms["sel"]] = True
                moments, row_of = stk.spread_moments(lab, lum, sa, *factors, mean, wide)
                np.testing.assert_array_equal(moments, terms["moments"])
                assert (row_of[terms["sel"]] == np.arange(terms["sel"].size)).all()
                assert (row_of[~wide] == -1).all()
                # every pixel's side (a count above any: each stratum with a positive side cut)
                cut, ok = stk.spread_cut(lab, *factors, mean, row_of,
                                         np.linalg.eigh(moments)[1],
                                         np.full(ids.size, lab.size + 1))
                row = np.searchsorted(terms["sel"], lab[terms["pix"]])
                side = terms["side"]
                np.testing.assert_array_equal(ok, np.bincount(row[side], minlength=ok.size) > 0)
                np.testing.assert_array_equal(cut[terms["pix"]] >= ids.size, side & ok[row])
            for a, b in zip(got, want, strict=True):
                assert a.dtype == b.dtype
                np.testing.assert_array_equal(a, b)
            assert half_got == half_want
            n_cut += got[1].size - ids.size
            n_again += len(before.intersection(got[1][ids.size:].tolist()))
            assert cap is None or got[1].size - ids.size <= max(cap, 0)
    if cap is None:
        assert n_cut > 100 and n_again > 20
    elif cap > 0:
        assert n_cut > 10
    else:
        assert n_cut == 0


def test_signed_axis_equals_the_numpy_code():
    """``cut_spread``'s sign of an axis (its component of largest magnitude made positive) on
    ties of magnitude (the first wins), signed zeros, zeros and nans (numpy's argmax takes the
    first nan, numpy.sign keeps it), and random axes: numpy's ``v * numpy.sign(v[b])``."""
    rng = np.random.default_rng(5)
    cases = [(-0.6, 0.6, 0.5), (0.6, -0.6, 0.5), (0.3, -0.7, 0.7), (0.0, -0.0, 0.0),
             (-0.0, 0.0, -0.0), (np.nan, -2.0, 1.0), (1.0, np.nan, -3.0), (-1.0, 0.5, np.nan),
             (-2.0, np.nan, np.nan), (0.1, -0.2, -0.2), (np.inf, -1.0, 0.0), (-np.inf, 1.0, 0.0)]
    cases += [tuple(v) for v in rng.normal(size=(200, 3))]
    for v in cases:
        a = np.array(v)
        want = a * np.sign(a[np.abs(a).argmax()])
        got = np.array(stk._signed_axis(*v))
        np.testing.assert_array_equal(got, want)
        assert (np.signbit(got) == np.signbit(want)).all(), v


def ref_merge_to_target(labels, ids, power, dirs, moments, centres, ref, params, state):
    """``tsp.target.merge_to_target`` as it was before ``_target_kernels.greedy_merge``: the
    greedy merge as a Python loop over a heap, with adjacency sets."""
    import heapq

    from mi_tspenv.sphere import direction_to_pixel
    from mi_tspenv.tsp import target as tg
    from mi_tspenv.tsp.strata import contract_edges
    from mi_tspenv.tsp.superpixels import fibonacci_directions

    normals = fibonacci_directions(int(params.error_normals))
    k = ids.size
    own_power = np.asarray(power, np.float64)
    power = own_power.copy()
    mean = np.array(moments, np.float64)
    lobes = tg._lobes(power, dirs, normals)
    total = lobes.sum(axis=0)
    before = err = tg.relative_error(total, ref)
    target = float(params.target_error)
    parent = np.arange(k)
    adj = [set() for _ in range(k)]
    for a, b in label_adjacency(labels).tolist():
        adj[a].add(b)
        adj[b].add(a)
    last = [state.group_of.get(int(s), -1 - i) for i, s in enumerate(ids.tolist())]
    version = np.zeros(k, np.int64)
    merges = 0
    h = labels.shape[0]

    def root(s):
        while parent[s] != s:
            parent[s] = parent[parent[s]]
            s = parent[s]
        return s

    def merged(i, j):
        m = mean[i] + mean[j]
        norm = np.sqrt(m @ m)
        if not norm > 0:
            return np.zeros(len(normals)), True
        r, c = direction_to_pixel(m / norm, h)
        d = m / norm if centres is None else centres[r, c]
        lobe = np.maximum(normals @ d, 0.0) * (power[i] + power[j])
        return lobe, root(int(labels[r, c])) in (i, j)

    def entry(i, j):
        delta = merged(i, j)[0] - lobes[i] - lobes[j]
        return (last[i] != last[j], float(np.sqrt(delta @ delta)), i, j, version[i],
                version[j])

    heap = []
    if err <= target:
        pairs = np.array([(i, j) for i in range(k) for j in adj[i] if i < j], np.int64)
        if pairs.size:
            a, b = pairs[:, 0], pairs[:, 1]
            m = mean[a] + mean[b]
            norm = np.sqrt((m * m).sum(axis=1))
            d = np.where(norm[:, None] > 0, m / np.maximum(norm, 1e-300)[:, None], dirs[b])
            delta = (np.maximum(d @ normals.T, 0.0) * (power[a] + power[b])[:, None]
                     - lobes[a] - lobes[b])
            cost = np.sqrt((delta * delta).sum(axis=1))
            heap = [(last[i] != last[j], c, i, j, 0, 0)
                    for i, j, c in zip(a.tolist(), b.tolist(), cost.tolist(), strict=True)]
    heapq.heapify(heap)
    while heap:
        new, _, i, j, vi, vj = heapq.heappop(heap)
        if version[i] != vi or version[j] != vj or parent[i] != i or parent[j] != j:
            continue
        if power[i] > power[j]:
            i, j = j, i
        lobe, ok = merged(i, j)
        trial = total - lobes[i] - lobes[j] + lobe
        e = tg.relative_error(trial, ref)
        if not ok or e > (tg.NEW_MERGE_MARGIN * target if new else target):
            continue
        total, err = trial, e
        power[j] += power[i]
        mean[j] += mean[i]
        lobes[j] = lobe
        parent[i] = j
        version[j] += 1
        contract_edges(adj, i, j)
        for n in adj[j]:
            heapq.heappush(heap, entry(min(j, n), max(j, n)))
        merges += 1
    while True:
        nxt = parent[parent]
        if np.array_equal(nxt, parent):
            break
        parent = nxt
    roots, group = np.unique(parent, return_inverse=True)
    best = np.full(roots.size, -1)
    for s in np.argsort(-own_power, kind="stable").tolist():
        if best[group[s]] < 0:
            best[group[s]] = s
    led = np.array([state.group_of.get(int(s)) == int(s) for s in ids.tolist()], bool)
    for s in np.flatnonzero(led).tolist():
        lead = best[group[s]]
        if not led[lead] or own_power[s] > own_power[lead]:
            best[group[s]] = s
    new_ids = ids[best]
    new_state = tg.TargetState({int(ids[s]): int(new_ids[group[s]]) for s in range(k)})
    stats = {"irradiance_error": err, "irradiance_error_before": before,
             "target_merges": merges, "target_splits": 0, "target_floor": False,
             "n_strata_before_target": k, "n_strata": int(roots.size)}
    return group[labels].astype(np.int32), new_ids, stats, new_state


def _same_target_step(got, want):
    """Two results of ``merge_to_target`` / ``split_to_target``: the same strata, ids, stats
    and state."""
    np.testing.assert_array_equal(got[0], want[0])
    np.testing.assert_array_equal(got[1], want[1])
    assert got[2] == want[2] and got[3] == want[3]


def _target_runs_agree(monkeypatch, name, checked, reference, frames, target):
    """A target run of ``frames`` with ``tsp.target.<name>`` replaced by ``checked`` (which
    compares the kernel with the reference on every call) and one with the ``reference``
    itself: the same lights on every frame."""
    from mi_tspenv.methods import OnlineSampler
    from mi_tspenv.tsp import target as tg

    runs = []
    for step in (checked, reference):
        monkeypatch.setattr(tg, name, step)
        sampler = OnlineSampler("tsp", target_error=target)
        runs.append([sampler.step(f) for f in frames])
    for a, b in zip(*runs, strict=True):
        np.testing.assert_array_equal(a.labels, b.labels)
        np.testing.assert_array_equal(a.lights.ids, b.lights.ids)
        np.testing.assert_array_equal(a.lights.power, b.lights.power)
        np.testing.assert_array_equal(a.lights.directions, b.lights.directions)


@pytest.mark.parametrize("sequence, res, target", [
    ("flame", (128, 64), 0.01), ("flame", (512, 256), 0.001), ("sunsky", (256, 128), 0.003),
    ("room", (1024, 512), 0.01)])
def test_greedy_merge_equals_the_python_loop(monkeypatch, sequence, res, target):
    """``merge_to_target`` with ``_target_kernels.greedy_merge`` gives what the Python loop it
    replaced gave, on every call of a target run of a built-in sequence (at the working
    resolution and above it, where merged lights sit at the anchors' directions): the same
    strata, ids, stats and state, so the same lights (compared too)."""
    from mi_tspenv.sequence import load_sequence
    from mi_tspenv.tsp import target as tg

    frames = [np.asarray(f) for f in load_sequence(sequence, res, n_frames=6)]
    calls = []
    kernel = tg.merge_to_target

    def both(*args):
        got = kernel(*args)
        _same_target_step(got, ref_merge_to_target(*args))
        calls.append(got[2]["target_merges"])
        return got

    _target_runs_agree(monkeypatch, "merge_to_target", both, ref_merge_to_target, frames,
                       target)
    assert sum(calls) > 20  # the merges were made, not skipped


def ref_split_in_two(d, wts):
    """``tsp.target._split_in_two`` as it was before ``_target_kernels._split_in_two``."""
    m = wts @ d / wts.sum()
    x = d - m
    _, vec = np.linalg.eigh((x * wts[:, None]).T @ x)
    side = x @ vec[:, -1] > 0.0
    for _ in range(2):
        if side.all() or not side.any():
            return None
        ca, cb = wts[side] @ d[side], wts[~side] @ d[~side]
        side = d @ ca / np.linalg.norm(ca) >= d @ cb / np.linalg.norm(cb)
    return None if side.all() or not side.any() else side


def ref_split_to_target(labels, ids, power, dirs, cells, centres, ref, params, state, new_id,
                        max_strata):
    """``tsp.target.split_to_target`` as it was before ``_target_kernels.greedy_split``: the
    greedy split as a Python loop over a heap."""
    import heapq

    from mi_tspenv.sphere import direction_to_pixel, flat_solid_angles
    from mi_tspenv.tsp.superpixels import fibonacci_directions
    from mi_tspenv.tsp.target import (
        FLOOR_GAIN,
        FLOOR_WINDOW,
        TargetState,
        _lobes,
        relative_error,
    )

    normals = fibonacci_directions(int(params.error_normals))
    h, w = labels.shape
    k = ids.size
    flat = labels.ravel()
    pix_dirs, y, cos = cells.directions, cells.power, cells.cosines
    sa = flat_solid_angles(h)
    order = np.argsort(flat, kind="stable")
    starts = np.searchsorted(flat[order], np.arange(k + 1))
    members = [order[starts[i]:starts[i + 1]] for i in range(k)]
    pw = [float(p) for p in np.asarray(power, np.float64)]
    lobes = list(_lobes(np.asarray(power, np.float64), dirs, normals))
    total = np.sum(lobes, axis=0)
    before = err = relative_error(total, ref)
    target = float(params.target_error)

    def own_error(idx, lobe):
        e = cos[:, idx] @ y[idx].astype(np.float32) - lobe
        return float(np.sqrt(e @ e))

    def lit(idx, p):
        """The irradiance of a light of power ``p`` for the pixels ``idx``, placed as a merged
        one."""
        wts = np.maximum(y[idx], 0.0)
        m = (wts if wts.sum() > 0 else sa[idx]) @ pix_dirs[idx]
        norm = np.sqrt(m @ m)
        if not norm > 0:
            return np.zeros(len(normals))
        r, c = direction_to_pixel(m / norm, h)
        d = m / norm if centres is None else centres[r, c]
        return np.maximum(normals @ d, 0.0) * p

    heap = [(-own_error(members[i], lobes[i]), i) for i in range(k) if members[i].size > 1]
    heapq.heapify(heap)
    new_ids = [int(s) for s in ids.tolist()]
    used = set(new_ids)
    count = {s: 0 for s in new_ids}
    children = {}
    splits = 0
    history = [err]  # the error after each split
    floor = False
    while heap and err > target and len(members) < max_strata:
        _, i = heapq.heappop(heap)
        idx = members[i]
        wts = np.maximum(y[idx], 0.0)
        side = ref_split_in_two(pix_dirs[idx], wts if wts.sum() > 0 else sa[idx])
        if side is None:
            continue
        a, b = idx[side], idx[~side]
        ya, yb = wts[side].sum(), wts[~side].sum()
        if ya < yb:
            a, b, ya, yb = b, a, yb, ya
        # the parts share the light's power (exact at the input resolution) as the working
        # pixels share it
        pa = pw[i] * (ya / (ya + yb)) if ya + yb > 0 else pw[i] * (a.size / idx.size)
        la, lb = lit(a, pa), lit(b, pw[i] - pa)
        trial = total - lobes[i] + la + lb
        e = relative_error(trial, ref)
        if not e < err:
            continue
        total, err = trial, e
        members[i], lobes[i] = a, la
        members.append(b)
        lobes.append(lb)
        pw.append(pw[i] - pa)
        pw[i] = pa
        parent = new_ids[i]
        prev = state.children.get(parent, [])
        n_done = count.get(parent, 0)
        child = prev[n_done] if n_done < len(prev) and prev[n_done] not in used else new_id()
        used.add(child)
        count[parent] = n_done + 1
        children.setdefault(parent, []).append(child)
        new_ids.append(child)
        for j, part in ((i, a), (len(members) - 1, b)):
            if part.size > 1:
                heapq.heappush(heap, (-own_error(part, lobes[j]), j))
        splits += 1
        history.append(err)
        then = int(np.ceil((k + splits) / FLOOR_WINDOW)) - k
        if then >= 0 and err > (1.0 - FLOOR_GAIN) * history[then]:
            floor = True
            break
    out = np.empty(h * w, np.int32)
    for j, idx in enumerate(members):
        out[idx] = j
    stats = {"irradiance_error": err, "irradiance_error_before": before, "target_merges": 0,
             "target_splits": splits, "target_floor": floor, "n_strata_before_target": k,
             "n_strata": len(members)}
    return (out.reshape(h, w), np.array(new_ids, dtype=ids.dtype), stats,
            TargetState({s: s for s in new_ids}, children=children))


@pytest.mark.parametrize("sequence, res, target", [
    ("flame", (128, 64), 0.001), ("room", (512, 256), 0.0003), ("sunsky", (256, 128), 0.0003),
    ("flame", (1024, 512), 0.0003)])
def test_greedy_split_equals_the_python_loop(monkeypatch, sequence, res, target):
    """``split_to_target`` with ``_target_kernels.greedy_split`` gives what the Python loop it
    replaced gave, on every call of a target run below the strata's own error (at the working
    resolution and above it): the same strata, ids, stats and state, so the same lights."""
    from mi_tspenv.sequence import load_sequence
    from mi_tspenv.tsp import target as tg

    frames = [np.asarray(f) for f in load_sequence(sequence, res, n_frames=5)]
    calls = []
    kernel = tg.split_to_target

    def both(labels, ids, power, dirs, cells, centres, ref, params, state, new_id, limit):
        taken = []

        def once():  # the same fresh ids for both
            taken.append(int(new_id()))
            return taken[-1]

        got = kernel(labels, ids, power, dirs, cells, centres, ref, params, state, once, limit)
        fresh = iter(taken)
        _same_target_step(got, ref_split_to_target(labels, ids, power, dirs, cells, centres,
                                                   ref, params, state, lambda: next(fresh),
                                                   limit))
        calls.append(got[2]["target_splits"])
        return got

    _target_runs_agree(monkeypatch, "split_to_target", both, ref_split_to_target, frames,
                       target)
    assert sum(calls) > 20  # the splits were made, not skipped
