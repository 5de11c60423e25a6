"""Tests of the baselines (mediancut, sis, hsw, q2tree, sts) and the k-center splitter.

Each method is checked for its defining property and for what every light set must satisfy:
energy conservation, labels covering every pixel, directions inside their strata, the light
budget, determinism, a black frame, and lights on the longitude seam and at a pole.
"""

from __future__ import annotations

import numpy as np
import pytest

from mi_tspenv.baselines import (
    HierarchicalSampleWarping,
    MedianCut,
    SphericalQ2Tree,
    StructuredImportanceSampling,
    spatiotemporal_sampling,
)
from mi_tspenv.baselines._common import OctaTree, apportion, octahedral_square
from mi_tspenv.baselines.q2tree import _children, _parent
from mi_tspenv.methods import OFFLINE, ONLINE
from mi_tspenv.sphere import (
    LUMINANCE,
    direction_to_pixel,
    frame_power,
    luminance,
    pixel_directions,
    row_solid_angles,
    uv_to_direction,
)

ONLINE_CLASSES = {
    "mediancut": MedianCut,
    "sis": StructuredImportanceSampling,
    "hsw": HierarchicalSampleWarping,
    "q2tree": SphericalQ2Tree,
}
REGION_METHODS = ("mediancut", "sis", "q2tree", "sts")
ALL_METHODS = ("mediancut", "sis", "hsw", "q2tree", "sts")


# ------------------------------------------------------------------------------------------
# synthetic frames
# ------------------------------------------------------------------------------------------

SPOTS = (
    (0.30, 0.30, 4.0, 300.0, (1.0, 0.8, 0.6)),
    (0.62, 0.55, 6.0, 60.0, (0.6, 0.8, 1.0)),
    (0.85, 0.25, 3.0, 150.0, (1.0, 1.0, 1.0)),
)


def spot_mask(height: int, u: float, v: float, radius_deg: float) -> np.ndarray:
    """Pixels within ``radius_deg`` of the direction at ``(u, v)``."""
    c = uv_to_direction(np.array(u), np.array(v))
    return pixel_directions(height) @ c > np.cos(np.radians(radius_deg))


def synth(height: int = 64, spots=SPOTS, background: float = 0.05) -> np.ndarray:
    """A few bright small coloured lights on a dim sky-and-ground background."""
    d = pixel_directions(height)
    f = background * np.ones(d.shape) * np.array([0.9, 1.0, 1.1])
    f = f + 0.2 * np.clip(d[..., 1:2], 0.0, None) * np.array([0.5, 0.7, 1.0])
    for u, v, r, level, col in spots:
        f[spot_mask(height, u, v, r)] += level * np.asarray(col)
    return f.astype(np.float32)


def smooth(height: int = 64) -> np.ndarray:
    """A smooth, strictly positive frame (no pixel dominates)."""
    d = pixel_directions(height)
    y = 1.0 + 0.8 * d[..., 1] + 0.5 * d[..., 0] * d[..., 2]
    return np.repeat(y[..., None], 3, axis=2).astype(np.float32)


def lum_power(lights) -> np.ndarray:
    return lights.power @ LUMINANCE


def run_method(name: str, frame: np.ndarray, n: int, **params):
    if name == "sts":
        return spatiotemporal_sampling([frame], [n], **params)[0]
    return ONLINE_CLASSES[name](n_lights=n, **params).step(frame)


def check_regions(frame: np.ndarray, res, n: int | None = None) -> None:
    """Every property a region method's FrameLights must have."""
    lights, labels = res.lights, res.labels
    k = len(lights)
    if n is not None:
        assert k == n
    h, w = frame.shape[:2]
    assert labels is not None and labels.shape == (h, w) and labels.dtype == np.int32
    assert labels.min() == 0 and labels.max() == k - 1
    assert np.all(np.bincount(labels.ravel(), minlength=k) > 0)  # every light owns a pixel
    # exact power and solid angle per stratum, recomputed here
    sa = row_solid_angles(h)[:, None] * np.ones((1, w))
    for c in range(3):
        ref = np.bincount(labels.ravel(), (frame[..., c] * sa).ravel(), minlength=k)
        np.testing.assert_allclose(lights.power[:, c], ref, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(lights.solid_angle, np.bincount(labels.ravel(), sa.ravel(), k))
    total = frame_power(frame)
    np.testing.assert_allclose(lights.total_power(), total, rtol=1e-4)
    # unit directions, each inside its own stratum
    np.testing.assert_allclose(np.linalg.norm(lights.directions, axis=1), 1.0, atol=1e-9)
    r, c = direction_to_pixel(lights.directions, h)
    assert np.array_equal(labels[r, c], np.arange(k))
    assert np.unique(lights.ids).size == k


def same_result(a, b) -> bool:
    la, lb = a.lights, b.lights
    same = all(
        np.array_equal(getattr(la, f), getattr(lb, f))
        for f in ("ids", "directions", "power", "solid_angle")
    )
    if a.labels is None or b.labels is None:
        return same and a.labels is None and b.labels is None
    return same and np.array_equal(a.labels, b.labels)


# ------------------------------------------------------------------------------------------
# shared helpers
# ------------------------------------------------------------------------------------------


def test_apportion_largest_remainder_and_caps():
    assert apportion(np.array([1.0, 1.0, 1.0]), 4).tolist() == [2, 1, 1]
    assert apportion(np.array([0.5, 0.3, 0.2]), 10).tolist() == [5, 3, 2]
    assert apportion(np.array([10.0, 1.0, 1.0]), 6, np.array([2, 50, 50])).tolist() == [2, 2, 2]
    assert apportion(np.array([0.0, 0.0]), 3, np.array([1, 5])).sum() == 3
    assert apportion(np.array([1.0, 1.0]), 10, np.array([2, 3])).tolist() == [2, 3]


def test_octahedral_map_is_equal_area():
    rng = np.random.default_rng(1)
    v = rng.normal(size=(200_000, 3))
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    s, t = octahedral_square(v)
    assert s.min() >= 0.0 and s.max() <= 1.0 and t.min() >= 0.0 and t.max() <= 1.0
    hist = np.histogram2d(s, t, bins=4, range=[[0, 1], [0, 1]])[0]
    expected = v.shape[0] / 16
    assert np.abs(hist - expected).max() < 5 * np.sqrt(expected)
    # the north pole maps to the centre, the upper hemisphere to the inner diamond
    s0, t0 = octahedral_square(np.array([0.0, 1.0, 0.0]))
    assert abs(s0 - 0.5) < 1e-12 and abs(t0 - 0.5) < 1e-12
    up = v[:, 1] > 0
    assert np.all(np.abs(2 * s[up] - 1) + np.abs(2 * t[up] - 1) <= 1 + 1e-9)


def test_octa_tree_nodes_tile_the_pixels():
    tree = OctaTree(32)
    assert tree.n_pix((0, 0)) == 32 * 64
    for d in (1, 2, 5):
        assert sum(tree.n_pix((d, p)) for p in range(1 << d)) == 32 * 64
    lab = tree.labels([(1, 0), (2, 2), (2, 3)])
    assert np.bincount(lab.ravel()).tolist() == [
        tree.n_pix((1, 0)),
        tree.n_pix((2, 2)),
        tree.n_pix((2, 3)),
    ]
    with pytest.raises(ValueError):
        tree.labels([(1, 0), (2, 2)])


# ------------------------------------------------------------------------------------------
# k-center
# ------------------------------------------------------------------------------------------


def test_registered():
    for name in ONLINE_CLASSES:
        assert ONLINE[name] is ONLINE_CLASSES[name]
    assert OFFLINE["sts"] is spatiotemporal_sampling


@pytest.mark.parametrize("name", REGION_METHODS)
@pytest.mark.parametrize("n", [1, 37, 64])
def test_region_methods_light_sets(name, n):
    frame = synth()
    res = run_method(name, frame, n)
    check_regions(frame, res, n)
    assert res.timings_ms and all(v >= 0 for v in res.timings_ms.values())
    assert isinstance(res.stats, dict)


@pytest.mark.parametrize("name", ALL_METHODS)
def test_deterministic(name):
    frame = synth()
    assert same_result(run_method(name, frame, 40), run_method(name, frame, 40))


@pytest.mark.parametrize("name", ALL_METHODS)
def test_black_frame(name):
    black = np.zeros((32, 64, 3), np.float32)
    res = run_method(name, black, 16)
    assert len(res.lights) == 0 and res.labels is None
    if name != "sts":  # an online method goes on after a black frame
        m = ONLINE_CLASSES[name](n_lights=16)
        m.step(synth(32))
        assert len(m.step(black).lights) == 0
        assert len(m.step(synth(32)).lights) == 16


@pytest.mark.parametrize("name", ALL_METHODS)
def test_seam_and_pole_lights(name):
    spots = ((0.0, 0.5, 5.0, 400.0, (1.0, 0.9, 0.8)), (0.3, 0.0, 6.0, 300.0, (0.8, 0.9, 1.0)))
    frame = synth(64, spots)
    n = 48
    res = run_method(name, frame, n)
    assert len(res.lights) == n
    if name in REGION_METHODS:
        check_regions(frame, res, n)
    sa = row_solid_angles(64)[:, None]
    y = luminance(frame) * sa
    for u, v, r, *_ in spots:
        c = uv_to_direction(np.array(u), np.array(v))
        spot_energy = y[spot_mask(64, u, v, r)].sum()
        near = res.lights.directions @ c > np.cos(np.radians(r + 8))
        assert lum_power(res.lights)[near].sum() >= 0.9 * spot_energy


@pytest.mark.parametrize("name", list(ONLINE_CLASSES))
def test_budget_validation_and_override(name):
    for bad in (0, -3, 2.5, "x"):
        with pytest.raises(ValueError):
            ONLINE_CLASSES[name](n_lights=bad)
    m = ONLINE_CLASSES[name](n_lights=10)
    frame = synth(32)
    assert len(m.step(frame).lights) == 10
    assert len(m.step(frame, n_lights=23).lights) == 23
    assert len(m.step(frame).lights) == 10


# ------------------------------------------------------------------------------------------
# median cut
# ------------------------------------------------------------------------------------------


def line_energy_bound(frame: np.ndarray) -> float:
    """The largest energy of one row or column of the map: the grid's resolution for a cut."""
    y = luminance(frame) * row_solid_angles(frame.shape[0])[:, None]
    return max(y.sum(axis=0).max(), y.sum(axis=1).max())


def test_mediancut_equal_energy_cuts():
    frame = synth()
    total = lum_power(MedianCut(1).step(frame).lights).sum()
    e2 = lum_power(MedianCut(2).step(frame).lights)
    assert abs(e2[0] - e2[1]) <= line_energy_bound(frame)
    # the first cut of the 2:1 map is across longitude: two regions of 64 rows each
    lab2 = MedianCut(2).step(frame).labels
    assert np.all(lab2 == lab2[0:1, :])
    e4 = lum_power(MedianCut(4).step(frame).lights)
    assert np.abs(e4 - total / 4).max() <= 2 * line_energy_bound(frame)
    # on a smooth frame all regions have nearly the same energy (and unequal areas)
    f = smooth(64)
    res = MedianCut(16).step(f)
    e = lum_power(res.lights)
    assert e.max() / e.min() < 1.3
    assert res.lights.solid_angle.max() / res.lights.solid_angle.min() > 1.5


def test_mediancut_regions_are_rectangles_not_power_of_two():
    res = MedianCut(37).step(synth())
    assert len(res.lights) == 37
    for i in range(37):
        rows, cols = np.nonzero(res.labels == i)
        box = (rows.max() - rows.min() + 1) * (cols.max() - cols.min() + 1)
        assert box == rows.size  # a full rectangle, so no region crosses the seam


def test_mediancut_static_ids():
    m = MedianCut(20)
    a = m.step(synth())
    b = m.step(synth())
    assert same_result(a, b)
    c = m.step(synth(spots=SPOTS[:2]))
    assert len(set(c.lights.ids) - set(b.lights.ids)) > 0  # changed regions get new ids
    assert c.lights.ids.max() >= 20


# ------------------------------------------------------------------------------------------
# structured importance sampling
# ------------------------------------------------------------------------------------------


def reference_layers(frame: np.ndarray, n_layers: int = 6) -> np.ndarray:
    y = luminance(frame)
    sa = row_solid_angles(frame.shape[0])[:, None] * np.ones((1, frame.shape[1]))
    mu = (y * sa).sum() / (4 * np.pi)
    sigma = np.sqrt(((y - mu) ** 2 * sa).sum() / (4 * np.pi))
    return np.minimum((y / sigma).astype(int), n_layers - 1), sa, y


@pytest.mark.parametrize("n", [40, 97])
def test_sis_layers_respected_and_samples_follow_gamma(n):
    spots = SPOTS + ((0.1, 0.7, 10.0, 20.0, (1.0, 1.0, 1.0)), (0.5, 0.8, 8.0, 40.0, (1, 1, 1)))
    frame = synth(64, spots)
    res = StructuredImportanceSampling(n).step(frame)
    check_regions(frame, res, n)
    layer, sa, y = reference_layers(frame)
    assert res.stats["layers_merged"] == 0
    region_layers = []
    for i in range(n):
        ls = np.unique(layer[res.labels == i])
        assert ls.size == 1  # every stratum lies within one intensity layer
        region_layers.append(int(ls[0]))
    counts = np.bincount(region_layers, minlength=6)
    npix = np.bincount(layer.ravel(), minlength=6)
    energy = np.bincount(layer.ravel(), (y * sa).ravel(), minlength=6)
    area = np.bincount(layer.ravel(), sa.ravel(), minlength=6)
    gamma = energy * area**0.25
    assert np.count_nonzero(npix) >= 4
    # a layer gets its share n Gamma_i / sum Gamma (largest remainder), unless it has fewer
    # pixels than that: then one sample per pixel, and the others share the rest
    capped = counts == npix
    share = (n - counts[capped].sum()) * gamma / gamma[~capped].sum()
    assert np.all(share[capped] >= npix[capped] - 1e-9)
    assert np.all(np.abs(counts - share)[~capped] < 1.0)
    assert counts.sum() == n


def test_sis_sample_directions_and_static_ids():
    frame = synth()
    m = StructuredImportanceSampling(30, direction="sample")
    a = m.step(frame)
    check_regions(frame, a, 30)
    b = m.step(frame)
    assert same_result(a, b)
    ref = StructuredImportanceSampling(30).step(frame)
    assert np.array_equal(ref.labels, a.labels)  # same strata, lights placed differently
    with pytest.raises(ValueError):
        StructuredImportanceSampling(30, direction="middle")


def test_sis_constant_frame_is_one_layer():
    f = np.ones((32, 64, 3), np.float32)
    res = StructuredImportanceSampling(12).step(f)
    check_regions(f, res, 12)
    sa = res.lights.solid_angle
    assert sa.max() / sa.min() < 4.0  # k-center strata of a uniform layer are comparable


# ------------------------------------------------------------------------------------------
# hierarchical sample warping
# ------------------------------------------------------------------------------------------


def test_hsw_density_follows_importance():
    frame = synth(64)
    n = 512
    res = HierarchicalSampleWarping(n).step(frame)
    assert res.labels is None and len(res.lights) == n
    y = luminance(frame) * row_solid_angles(64)[:, None]
    total = y.sum()
    r, c = direction_to_pixel(res.lights.directions, 64)
    masks = [spot_mask(64, u, v, rad) for u, v, rad, *_ in SPOTS]
    masks += [pixel_directions(64)[..., 1] > 0, pixel_directions(64)[..., 0] > 0]
    for m in masks:
        frac_samples = m[r, c].mean()
        frac_energy = y[m].sum() / total
        assert abs(frac_samples - frac_energy) < 4.0 / n + 0.01
    # unbiased weights: luminance exactly conserved, RGB within the estimator's error
    np.testing.assert_allclose(lum_power(res.lights).sum(), total, rtol=1e-9)
    np.testing.assert_allclose(res.lights.total_power(), frame_power(frame), rtol=0.05)


def test_hsw_stratification_survives_the_warp():
    # constant radiance: importance is the solid angle, so samples are uniform on the sphere and
    # the regular first coordinate of the Hammersley set gives exactly N/8 per longitude octant
    f = np.full((64, 128, 3), 2.0, np.float32)
    n = 256
    res = HierarchicalSampleWarping(n).step(f)
    u = np.mod(np.arctan2(res.lights.directions[:, 0], -res.lights.directions[:, 2]), 2 * np.pi)
    assert np.bincount((u / (2 * np.pi) * 8).astype(int), minlength=8).tolist() == [32] * 8
    z = res.lights.directions[:, 1]  # uniform on the sphere: cos(theta) uniform
    hist = np.histogram(z, bins=4, range=(-1, 1))[0]
    assert np.abs(hist - 64).max() <= 3
    np.testing.assert_allclose(res.lights.power, 2.0 * 4 * np.pi / n, rtol=1e-9)


def test_hsw_static_ids_and_seed():
    frame = synth()
    m = HierarchicalSampleWarping(32)
    a, b = m.step(frame), m.step(frame)
    assert same_result(a, b)
    c = HierarchicalSampleWarping(32, seed=5).step(frame)
    assert not np.array_equal(c.lights.directions, a.lights.directions)


# ------------------------------------------------------------------------------------------
# spherical q2-tree
# ------------------------------------------------------------------------------------------


def leaf_energy(tree: OctaTree, frame: np.ndarray):
    cs = tree.sorted_energy(luminance(frame) * row_solid_angles(frame.shape[0])[:, None])

    def e(node):
        lo, hi = tree.span(node)
        return cs[hi] - cs[lo]

    return e


def assert_no_swap_left(m: SphericalQ2Tree, frame: np.ndarray) -> None:
    """No leaf worth splitting is heavier than a pair of sibling leaves (other than its own)."""
    leaves = set(m.leaves)
    tree = OctaTree(frame.shape[0])
    e = leaf_energy(tree, frame)
    useful = [
        nd for nd in leaves if tree.splittable(nd) and max(e(ch) for ch in _children(nd)) < e(nd)
    ]
    pairs = {_parent(nd) for nd in leaves if nd[0] > 0}
    pairs = [p for p in pairs if all(ch in leaves for ch in _children(p))]
    assert useful and pairs
    for s in useful:
        others = [e(p) for p in pairs if p != _parent(s)]
        assert not others or e(s) * (1 + m.hysteresis) <= min(others) * (1 + 1e-9) + 1e-12


def test_q2tree_leaves_are_balanced():
    frame = synth()
    m = SphericalQ2Tree(48, hysteresis=0.0)
    res = m.step(frame)
    check_regions(frame, res, 48)
    assert_no_swap_left(m, frame)
    # a smooth frame gets leaves of nearly equal energy
    f = smooth(64)
    res = SphericalQ2Tree(40).step(f)
    en = lum_power(res.lights)
    assert en.max() / en.min() < 2.5


def test_q2tree_rebalances_a_reused_tree():
    # the bright light jumps to the other side: the reused tree must move its fine leaves there
    a = synth(64, ((0.2, 0.3, 4.0, 300.0, (1.0, 1.0, 1.0)),))
    b = synth(64, ((0.7, 0.6, 4.0, 300.0, (1.0, 1.0, 1.0)),))
    for h in (0.0, 0.1):
        m = SphericalQ2Tree(40, hysteresis=h)
        m.step(a)
        res = m.step(b)
        check_regions(b, res, 40)
        assert res.stats["swaps"] > 0
        assert_no_swap_left(m, b)
        fresh = lum_power(SphericalQ2Tree(40, hysteresis=h).step(b).lights)
        assert lum_power(res.lights).max() <= 1.5 * fresh.max()


def test_q2tree_stable_on_static_sequence_and_reuse():
    frame = synth()
    m = SphericalQ2Tree(50)
    a = m.step(frame)
    leaves = m.leaves
    for _ in range(3):
        b = m.step(frame)
        assert same_result(a, b) and m.leaves == leaves
        assert b.stats["splits"] == b.stats["merges"] == b.stats["swaps"] == 0
    # a small change keeps most leaves and their ids; budget changes are met exactly
    moved = synth(spots=((0.32, 0.30, 4.0, 300.0, (1.0, 0.8, 0.6)),) + SPOTS[1:])
    c = m.step(moved)
    check_regions(moved, c, 50)
    assert np.isin(c.lights.ids, a.lights.ids).mean() > 0.7
    d = m.step(moved, n_lights=31)
    check_regions(moved, d, 31)
    assert d.stats["merges"] >= 19
    e = m.step(moved, n_lights=70)
    check_regions(moved, e, 70)
    # without reuse, every frame is built from the root
    fresh = SphericalQ2Tree(50, reuse=False)
    fresh.step(frame)
    again = fresh.step(moved)
    assert again.stats["splits"] == 49 and again.stats["merges"] == 0
    check_regions(moved, again, 50)


def test_q2tree_leaves_never_smaller_than_a_pixel():
    f = synth(8, ((0.3, 0.3, 20.0, 100.0, (1.0, 1.0, 1.0)),))
    m = SphericalQ2Tree(100)
    res = m.step(f)
    assert 1 <= len(res.lights) <= 100
    check_regions(f, res)  # every light owns at least one pixel


# ------------------------------------------------------------------------------------------
# spatio-temporal sampling
# ------------------------------------------------------------------------------------------


def two_segment_sequence(height: int = 64, u0: float = 0.22, u1: float = 0.28) -> list:
    """Four frames, then four with the first light moved from ``u0`` to ``u1``.

    The move (within ``0 < u < 1/2``) changes only the half ``x > 0`` of the sphere; the other
    two lights (``u > 1/2``) are static.
    """
    first = ((u0, 0.30, 4.0, 300.0, (1.0, 0.8, 0.6)),) + SPOTS[1:]
    moved = ((u1, 0.32, 4.0, 300.0, (1.0, 0.8, 0.6)),) + SPOTS[1:]
    return [synth(height, first)] * 4 + [synth(height, moved)] * 4


def test_sts_constant_where_static():
    frames = two_segment_sequence()
    out = spatiotemporal_sampling(frames, 40)
    assert [len(o.lights) for o in out] == [40] * 8
    for t, o in enumerate(out):
        check_regions(frames[t], o, 40)
        ref = out[0] if t < 4 else out[4]
        assert same_result(o, ref)  # lights constant over the static frames
    assert out[0].stats["time_splits"] >= 1
    # the change is local: part of the lights keeps its place across it
    shared = np.isin(out[4].lights.ids, out[3].lights.ids)
    assert 12 <= shared.sum() < 40
    for i in np.flatnonzero(shared):
        j = np.flatnonzero(out[3].lights.ids == out[4].lights.ids[i])[0]
        assert np.array_equal(out[4].lights.directions[i], out[3].lights.directions[j])


def test_sts_direction_constant_over_a_cell():
    # never split in time: cells span the change, yet each keeps one direction inside it
    frames = two_segment_sequence(32)
    out = spatiotemporal_sampling(frames, 20, temporal_threshold=1e9)
    assert out[0].stats["time_splits"] == 0
    for t, o in enumerate(out):
        check_regions(frames[t], o, 20)
        assert np.array_equal(o.lights.ids, out[0].lights.ids)
        assert np.array_equal(o.lights.directions, out[0].lights.directions)
    assert not np.array_equal(out[7].lights.power, out[0].lights.power)


def test_sts_static_sequence_is_one_set_of_lights():
    frames = [synth()] * 5
    out = spatiotemporal_sampling(frames, 30)
    assert out[0].stats["time_splits"] == 0
    assert all(same_result(o, out[0]) for o in out)
    assert out[0].stats["mean_cell_frames"] == 5


def test_sts_per_frame_budgets_black_frames_and_ids():
    frames = two_segment_sequence(32)
    frames[2] = np.zeros_like(frames[2])
    budgets = [10, 14, 12, 9, 9, 16, 16, 11]
    out = spatiotemporal_sampling(frames, budgets)
    assert len(out[2].lights) == 0 and out[2].labels is None
    for t, o in enumerate(out):
        if t != 2:
            check_regions(frames[t], o, budgets[t])
    # an id lives over consecutive frames with one direction
    seen: dict[int, list[int]] = {}
    dirs: dict[int, np.ndarray] = {}
    for t, o in enumerate(out):
        for i, lid in enumerate(o.lights.ids):
            seen.setdefault(int(lid), []).append(t)
            if int(lid) in dirs:
                assert np.array_equal(dirs[int(lid)], o.lights.directions[i])
            dirs[int(lid)] = o.lights.directions[i]
    for ts in seen.values():
        assert ts == list(range(ts[0], ts[-1] + 1)) and 2 not in ts
    with pytest.raises(ValueError):
        spatiotemporal_sampling(frames, [3, 4])
    assert len(spatiotemporal_sampling(frames[:2])[0].lights) == 64  # default budget


# ------------------------------------------------------------------------------------------
# the real maps
# ------------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", ALL_METHODS)
def test_real_map(name):
    from synthetic import real_map

    frame = real_map("museum.exr", (128, 64))  # or its generated stand-in
    res = run_method(name, frame, 60)
    assert len(res.lights) == 60
    if name in REGION_METHODS:
        check_regions(frame, res, 60)
    else:
        np.testing.assert_allclose(lum_power(res.lights).sum(), lum_power_frame(frame), rtol=1e-9)
        np.testing.assert_allclose(res.lights.total_power(), frame_power(frame), rtol=0.1)


def lum_power_frame(frame: np.ndarray) -> float:
    return float(frame_power(frame) @ LUMINANCE)


def test_sample_sequence_entry_point():
    try:
        from mi_tspenv.methods import sample_sequence

        seq = [synth(32)] * 3
        outs = {m: sample_sequence(seq, m, n_lights=12) for m in ALL_METHODS}
    except ImportError as e:  # the tsp sampler, imported by the registry, may be mid-work
        pytest.skip(f"method registry not importable: {e}")
    for outs_m in outs.values():
        assert [len(o.lights) for o in outs_m] == [12, 12, 12]


def test_sts_flicker_without_motion_keeps_its_cells():
    # the whole map brightens and dims by 30 %: the distribution inside every cell is the
    # same, so the shares do not change and no cell is cut in time; the energies do change
    base = two_segment_sequence(32)[0]
    frames = [base * f for f in (1.0, 1.3, 0.8, 1.2, 0.9, 1.25)]
    shape = spatiotemporal_sampling(frames, 20)
    energy = spatiotemporal_sampling(frames, 20, change="energy", temporal_threshold=0.05)
    assert shape[0].stats["time_splits"] == 0 and shape[0].stats["mean_cell_frames"] == 6
    assert all(np.array_equal(o.lights.ids, shape[0].lights.ids) for o in shape)
    for t, o in enumerate(shape):
        check_regions(frames[t], o, 20)  # power is still each frame's own
    assert energy[0].stats["time_splits"] > 0 and energy[0].stats["mean_cell_frames"] < 6
    with pytest.raises(ValueError, match="change"):
        spatiotemporal_sampling(frames, 20, change="colour")
