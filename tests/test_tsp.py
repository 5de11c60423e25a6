"""Tests of the paper's online sampler (``tsp``): strata, lights, ids and their invariants."""

from __future__ import annotations

import numpy as np
import pytest
from synthetic import disc_frame, real_map, turned

import mi_tspenv
from mi_tspenv.sphere import (
    connected_components,
    direction_to_pixel,
    frame_power,
    luminance,
    pixel_solid_angles,
)
from mi_tspenv.tsp.flow import backward_flow, log_level, warp_labels
from mi_tspenv.tsp.strata import StrataParams, _Regions, merge_phase
from mi_tspenv.tsp.superpixels import SuperpixelParams, TemporalSuperpixels

H = 64  # 128 x 64 frames keep the suite fast


def lights_frame(t: int = 0, height: int = H) -> np.ndarray:
    """Two bright lights (one moving across the seam), a dim lamp near the north pole."""
    return disc_frame(height, [
        ((0.98 + 0.01 * t) % 1.0, 0.45, 0.12, 40.0),
        (0.35, 0.6, 0.2, 6.0),
        (0.6, 0.04, 0.1, 3.0),
    ])


def run(frames, **params):
    sampler = mi_tspenv.OnlineSampler("tsp", **params)
    return sampler, [sampler.step(f) for f in frames]


@pytest.fixture(scope="module")
def moving():
    frames = [lights_frame(t) for t in range(4)]
    sampler, results = run(frames)
    return frames, results


def test_every_pixel_belongs_to_exactly_one_light(moving):
    frames, results = moving
    for res in results:
        assert res.labels.shape == (H, 2 * H) and res.labels.dtype == np.int32
        n = len(res.lights)
        assert res.labels.min() == 0 and res.labels.max() == n - 1
        assert np.bincount(res.labels.ravel(), minlength=n).min() > 0


def test_each_stratum_is_connected_on_the_sphere(moving):
    _, results = moving
    for res in results:
        _, n_components = connected_components(res.labels)
        assert n_components == len(res.lights)


def test_powers_sum_to_the_frame_integral(moving):
    frames, results = moving
    for frame, res in zip(frames, results, strict=True):
        total = frame_power(frame)
        assert np.all(np.abs(res.lights.total_power() - total) <= 1e-4 * total)
        # each light's power is the integral over its own stratum
        sa = pixel_solid_angles(H)
        i = int(np.argmax(luminance(res.lights.power)))
        expect = (frame[res.labels == i] * sa[res.labels == i][:, None]).sum(axis=0)
        np.testing.assert_allclose(res.lights.power[i], expect, rtol=1e-6)


def test_powers_conserved_on_a_real_map():
    frame = real_map("hall.hdr", (256, 128))
    res = mi_tspenv.OnlineSampler("tsp").step(frame)
    total = frame_power(frame)
    assert np.all(np.abs(res.lights.total_power() - total) <= 1e-4 * total)


def test_light_directions_lie_inside_their_strata(moving):
    _, results = moving
    for res in results:
        d = res.lights.directions
        np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.0, atol=1e-9)
        row, col = direction_to_pixel(d, H)
        np.testing.assert_array_equal(res.labels[row, col], np.arange(len(res.lights)))


def test_solid_angles_sum_to_the_sphere(moving):
    _, results = moving
    for res in results:
        assert res.lights.solid_angle.sum() == pytest.approx(4 * np.pi, rel=1e-9)


def test_deterministic():
    frames = [lights_frame(t) for t in range(3)]
    _, a = run(frames)
    _, b = run(frames)
    for ra, rb in zip(a, b, strict=True):
        np.testing.assert_array_equal(ra.labels, rb.labels)
        np.testing.assert_array_equal(ra.lights.ids, rb.lights.ids)
        np.testing.assert_array_equal(ra.lights.power, rb.lights.power)


def test_ids_are_never_reused_for_new_strata(moving):
    _, results = moving
    seen: set[int] = set()
    prev: set[int] = set()
    for res in results:
        ids = set(res.lights.ids.tolist())
        assert len(ids) == len(res.lights)  # unique within a frame
        new = ids - prev
        assert not (new & seen)  # a new stratum never gets an id used before
        seen |= ids
        prev = ids


def test_merged_regions_are_never_split():
    frames = [lights_frame(t) for t in range(4)]
    sampler = mi_tspenv.OnlineSampler("tsp")
    n_merged = 0
    for f in frames:
        res = sampler.step(f)
        strata = sampler._impl.last_strata
        sp = sampler._impl.last_superpixels
        assert not np.any(strata.merged & strata.split)
        n_merged += int(strata.merged.sum())
        # a merged stratum is a union of whole superpixels, none of them shared
        for i in np.flatnonzero(strata.merged):
            inside = np.unique(sp.labels[res.labels == i])
            assert np.all(np.isin(res.labels[np.isin(sp.labels, inside)], [i]))
    assert n_merged > 0


def test_importance_is_balanced_compared_with_a_grid():
    frame = disc_frame(128, [(0.2, 0.3, 0.03, 2000.0), (0.7, 0.45, 0.05, 300.0),
                             (0.5, 0.2, 0.08, 30.0)])
    res = mi_tspenv.OnlineSampler("tsp").step(frame)
    lum, sa = luminance(res.lights.power), res.lights.solid_angle
    gamma = lum * sa**0.25
    cv = gamma.std() / gamma.mean()
    # a lat-long grid with (about) as many cells
    n = len(res.lights)
    rows = max(1, int(round(np.sqrt(n / 2))))
    cols = max(1, int(round(n / rows)))
    r = np.arange(128) * rows // 128
    c = np.arange(256) * cols // 256
    grid = (r[:, None] * cols + c[None, :])
    y = luminance(frame) * pixel_solid_angles(128)
    g_lum = np.bincount(grid.ravel(), y.ravel())
    g_sa = np.bincount(grid.ravel(), pixel_solid_angles(128).ravel())
    g_gamma = g_lum * g_sa**0.25
    cv_grid = g_gamma.std() / g_gamma.mean()
    assert cv < 0.25 * cv_grid, (cv, cv_grid)


def seam_lamp(t: int) -> np.ndarray:
    """A lamp crossing u = 0, moving a little each frame, and a brighter light elsewhere."""
    return disc_frame(H, [((0.99 + 0.004 * t) % 1.0, 0.5, 0.1, 0.5), (0.5, 0.3, 0.1, 30.0)])


def lamp_strata(res, frame):
    lamp = luminance(frame) > 0.3
    lamp[:, 20:-20] = False  # only the lamp near the seam, not the other light
    return lamp, np.unique(res.labels[lamp])


def test_a_light_on_the_seam_is_one_stratum_with_one_id():
    # With splitting off, the lamp is exactly one stratum, across the seam, with one id.
    sampler = mi_tspenv.OnlineSampler("tsp", beta=1e9)
    ids = []
    for t in range(5):
        frame = seam_lamp(t)
        res = sampler.step(frame)
        lamp, strata = lamp_strata(res, frame)
        assert strata.size == 1
        mask = res.labels == strata[0]
        assert mask[:, 0].any() and mask[:, -1].any()  # it spans the seam
        assert (lamp & ~mask).sum() == 0 and (mask & ~lamp).sum() <= lamp.sum()
        ids.append(int(res.lights.ids[strata[0]]))
    assert len(set(ids)) == 1


def _lamp_id_changes(params: dict, u0: float, v0: float, radiance: float) -> int:
    """Frames (of 5 after the first) on which the ids of the strata under a lamp moving 0.004
    a frame (radius 0.1, beside a brighter light) are not those of the frame before."""
    sampler = mi_tspenv.OnlineSampler("tsp", **params)
    sets = []
    for t in range(6):
        u = (u0 + 0.004 * t) % 1.0
        frame = disc_frame(H, [(u, v0, 0.1, radiance), (0.5, 0.3, 0.1, 30.0)])
        res = sampler.step(frame)
        cols = (np.arange(2 * H) + 0.5) / (2 * H)
        lamp = luminance(frame) > 0.3 * radiance
        lamp[:, np.abs((cols - u + 0.5) % 1.0 - 0.5) > 0.15] = False
        sets.append(set(res.lights.ids[np.unique(res.labels[lamp])].tolist()))
    return sum(a != b for a, b in zip(sets[:-1], sets[1:], strict=True))


def test_the_default_keeps_a_moving_lamps_ids_as_one_compactness_does():
    """The default's rounder dim superpixels (smooth_compactness) renew the ids under a moving
    lamp no more often than one compactness everywhere, over eight lamps (on the seam and off
    it, two heights, two radiances; measured: 8 changes each, on the same frames)."""
    lamps = [(u0, v0, r) for u0 in (0.99, 0.2) for v0 in (0.45, 0.6) for r in (0.5, 1.5)]
    default = [_lamp_id_changes({}, *lamp) for lamp in lamps]
    flat = [_lamp_id_changes({"smooth_compactness": None}, *lamp) for lamp in lamps]
    assert sum(flat) > 0  # the comparison can tell: one compactness renews some
    assert sum(default) <= sum(flat)


def test_the_parts_of_a_split_seam_light_keep_their_ids():
    # One compactness (smooth_compactness None): with the default's rounder dim superpixels the
    # lamp's superpixel is the same (14 pixels, the same power) but at frame 2 its split is cut
    # afresh into 3 parts (ids {133, 233} -> {233, 234, 235}: 133 retired, the set then kept to
    # frame 4). Measured over 24 other lamps (u 0.99 / 0.2 / 0.7, v 0.45 / 0.6, radiance 0.5 /
    # 1.5, 0.004 / 0.002 a frame; 6 frames each) the lamp's id set changed on the same frames
    # with and without it (32 changes each).
    sampler = mi_tspenv.OnlineSampler("tsp", smooth_compactness=None)
    sets = []
    for t in range(5):
        frame = seam_lamp(t)
        res = sampler.step(frame)
        _, strata = lamp_strata(res, frame)
        sets.append(set(res.lights.ids[strata].tolist()))
    assert len(sets[0]) >= 2  # it is split (it is bright against the rest)
    assert all(s == sets[0] for s in sets)


def test_a_static_sequence_gives_identical_strata_and_ids():
    frame = real_map("museum.exr", (128, 64))
    sampler = mi_tspenv.OnlineSampler("tsp")
    first = sampler.step(frame)
    for _ in range(3):
        res = sampler.step(frame.copy())
        np.testing.assert_array_equal(res.labels, first.labels)
        np.testing.assert_array_equal(res.lights.ids, first.lights.ids)
        np.testing.assert_array_equal(res.lights.power, first.lights.power)


def test_a_slowly_turning_real_map_keeps_most_ids():
    base = real_map("museum.exr", (256, 128))
    frames = [turned(base, 0.5 * t) for t in range(8)]
    kept = {}
    for track in (True, False):
        _, results = run(frames, track_splits=track)
        kept[track] = np.mean([np.isin(b.lights.ids, a.lights.ids).mean()
                               for a, b in zip(results, results[1:], strict=False)])
    assert kept[True] >= 0.85
    assert kept[True] > kept[False] + 0.2  # tracking split parts is what keeps them


def test_the_count_does_not_run_away_at_dawn():
    # The sky brightening from night: literal Alg. 2 (steady_split=False) cascades towards a
    # stratum per pixel on these frames; the steady split mean keeps the count near its start.
    # Measured with the superpixels following the flow everywhere (flow_gate=None): the flow
    # gate alone holds most of the cascade off (literal: 250 -> 290 over these frames, against
    # 250 -> 2202 without it), since the sliding superpixels are what kept re-cutting the sky.
    seq = mi_tspenv.load_sequence("sunsky", (256, 128), n_frames=120)
    frames = [seq[t] for t in range(5)]
    counts = {}
    for steady in (True, False):
        _, results = run(frames, steady_split=steady, track_splits=False, flow_gate=None)
        counts[steady] = [len(r.lights) for r in results]
    assert max(counts[True]) <= 1.5 * counts[True][0]
    assert max(counts[False]) > 5 * max(counts[True])  # the cascade it prevents is real
    _, results = run(frames, steady_split=True, track_splits=False)  # with the flow gate
    assert max(len(r.lights) for r in results) <= 1.5 * len(results[0].lights)


def test_tracked_parts_keep_the_count_steady_on_a_flickering_fire():
    seq = mi_tspenv.load_sequence("flame", (128, 64), n_frames=120)
    _, results = run([seq[t] for t in range(0, 40, 2)])
    counts = np.array([len(r.lights) for r in results])
    assert counts.max() <= 1.6 * np.median(counts) and counts.min() >= 0.6 * np.median(counts)


def test_a_black_frame_gives_no_light():
    sampler = mi_tspenv.OnlineSampler("tsp")
    sampler.step(lights_frame())
    res = sampler.step(np.zeros((H, 2 * H, 3), np.float32))
    assert len(res.lights) == 0 and np.all(res.labels == -1)
    res = sampler.step(lights_frame())
    assert len(res.lights) > 0


def test_light_cap_is_respected():
    res = mi_tspenv.OnlineSampler("tsp").step(lights_frame(), n_lights=20)
    assert 1 <= len(res.lights) <= 20
    assert np.allclose(res.lights.total_power(), frame_power(lights_frame()), rtol=1e-4)


def test_timings_and_stats_are_reported(moving):
    _, results = moving
    res = results[-1]
    for stage in ("flow", "refine", "mapping", "merge_split", "lights", "total"):
        assert res.timings_ms[stage] >= 0.0
    assert res.stats["n_strata"] == len(res.lights)
    assert res.stats["mapped"] > 0


def test_unknown_parameter_is_named():
    with pytest.raises(ValueError, match="frobnicate"):
        mi_tspenv.OnlineSampler("tsp", frobnicate=1)


# -- the stages --------------------------------------------------------------------------------


def test_merge_picks_the_neighbour_of_least_combined_importance_within_eq5():
    # Four regions on a 4 x 8 map: 0 | 1 | 2 | 3 by column pairs (3 touches 0 over the seam).
    h = 4
    rl = np.repeat(np.arange(4), 2)[None, :].repeat(h, 0).ravel()
    sa = pixel_solid_angles(h).ravel()
    y = np.array([1.0, 0.1, 5.0, 0.2])[rl]  # region 1 is dim, its neighbours 0 and 2
    reg = _Regions(rl.copy(), y * sa, sa, np.arange(4), StrataParams(), float(y.mean()))
    gamma = reg.gammas()
    n = merge_phase(reg, threshold=0.6 * np.nanmean(gamma))
    assert n >= 1
    # region 1 went to region 0 (Eq. 4: 0 is dimmer than 2), never to 2
    assert len(np.unique(reg.rl[rl == 1])) == 1
    assert reg.rl[rl == 1][0] == reg.rl[rl == 0][0]
    # Eq. 5: with a tiny intensity threshold nothing can merge
    reg = _Regions(rl.copy(), y * sa, sa, np.arange(4), StrataParams(intensity_eps=1e-3),
                   float(y.mean()))
    assert merge_phase(reg, threshold=10 * np.nanmean(reg.gammas())) == 0


def test_merge_cap_keeps_a_dim_region_from_making_a_bright_one_unsplittable():
    # 0 | 1 | 2 | 3 by column pairs: within Eq. 5 region 1 borders only the bright region 2
    h = 4
    rl = np.repeat(np.arange(4), 2)[None, :].repeat(h, 0).ravel()
    sa = pixel_solid_angles(h).ravel()
    y = np.array([0.001, 2.0, 5.0, 0.001])[rl]

    def regions():
        return _Regions(rl.copy(), y * sa, sa, np.arange(4), StrataParams(intensity_eps=0.7),
                        float(y.mean()))

    reg = regions()
    cap = 2.0 * float(np.nanmean(reg.gammas()))  # the split test's beta Gamma_a
    assert reg.gamma(reg.lum[1] + reg.lum[2], reg.sa[1] + reg.sa[2]) > cap
    threshold = 1.1 * reg.gammas()[1]
    merge_phase(reg, threshold)
    assert reg.rl[rl == 1][0] == reg.rl[rl == 2][0]  # 1 went into 2, which no split may cut
    reg = regions()
    merge_phase(reg, threshold, cap=cap)
    assert reg.rl[rl == 1][0] != reg.rl[rl == 2][0]
    assert StrataParams().merge_cap
    assert not mi_tspenv.OnlineSampler("tsp", preset="paper")._impl.st_params.merge_cap



@pytest.mark.parametrize("params", [{}, {"stable_recut": True}, {"preset": "paper"},
                                    {"max_lights": 25}])
def test_each_step_gets_the_importances_of_the_regions_as_they_are(monkeypatch, params):
    """``build_strata`` keeps Eq. 1 of every region (``g``) from step to step and recomputes
    it only after a step that changed the regions: every step that reads it gets
    ``_Regions.gammas()`` of the regions as they are then, bit for bit (nan where dead)."""
    from mi_tspenv.tsp import strata

    seen = []

    def checked(orig):
        def step(reg, *args):
            np.testing.assert_array_equal(args[-1], reg.gammas())
            seen.append(orig.__name__)
            return orig(reg, *args)
        return step

    for name in ("_map_groups", "_map_parts", "split_phase"):
        monkeypatch.setattr(strata, name, checked(getattr(strata, name)))
    monkeypatch.setattr(strata._Regions, "gamma_a", checked(strata._Regions.gamma_a))
    sampler = mi_tspenv.OnlineSampler("tsp", **params)
    totals = dict.fromkeys(("mapped", "mapped_splits", "merges", "splits", "capped"), 0)
    seq = mi_tspenv.load_sequence("flame", (128, 64), n_frames=6)
    for t in range(6):
        sampler.step(seq[t])
        for k in totals:
            totals[k] += sampler._impl.last_strata.stats.get(k, 0)
    # every step that changes the regions ran, and the checks with them
    assert totals["mapped"] and totals["merges"] and totals["splits"]
    assert bool(totals["mapped_splits"]) == (params.get("preset") != "paper")  # (no tracking)
    assert bool(totals["capped"]) == ("max_lights" in params)
    assert seen.count("split_phase") >= 6 and seen.count("gamma_a") >= 12


def test_flow_follows_content_across_the_seam():
    a = lights_frame(0)
    b = np.roll(a, 3, axis=1)  # content moved 3 pixels east, through u = 0
    flow = backward_flow(a, b)
    labels = np.arange(a.shape[0] * a.shape[1]).reshape(a.shape[:2]) % 977
    warped = warp_labels(labels, flow)
    bright = luminance(b) > 10  # the seam light
    assert bright[:, :3].any() and bright[:, -3:].any()
    expect = np.roll(labels, 3, axis=1)
    assert (warped[bright] == expect[bright]).mean() > 0.8


def test_the_kept_dis_instance_gives_a_new_instances_flow():
    # backward_flow keeps one DIS instance per thread and size (flow._dis): its flow must be
    # that of a new instance, bit for bit, whatever it computed before
    from mi_tspenv.tsp import flow as fl

    frames = [lights_frame(t) for t in range(4)]
    pairs = [(frames[0], frames[1]), (frames[3], frames[1]), (frames[2], frames[3]),
             (frames[0], frames[1])]
    kept = [backward_flow(a, b) for a, b in pairs]
    assert fl._dis("medium", H, fl.FLOW_ROWS) is fl._dis("medium", H, fl.FLOW_ROWS)
    for (a, b), flow in zip(pairs, kept, strict=True):
        fl._DIS_INSTANCES.__dict__.clear()  # a new instance for this pair alone
        assert np.array_equal(backward_flow(a, b), flow)
    assert np.abs(kept[0]).max() > 0.5  # the lights moved: a flow, not zeros


def test_the_flow_on_one_thread_is_the_flow_on_several():
    # backward_flow runs DIS with OpenCV's thread count at 1 (flow._serial_calc): the flow
    # must be the one several threads compute, and the caller's thread count is left as it was
    import cv2

    from mi_tspenv.tsp import flow as fl

    frames = [lights_frame(t) for t in range(3)]
    threads = cv2.getNumThreads()
    try:
        cv2.setNumThreads(3)
        for a, b in ((frames[0], frames[1]), (frames[2], frames[1])):
            flow = backward_flow(a, b)
            assert cv2.getNumThreads() == 3
            gp, gc = fl.tone_map_pair(a, b)
            pad = max(gc.shape[1] // 8, 4)
            wrap = [np.ascontiguousarray(np.concatenate([g[:, -pad:], g, g[:, :pad]], axis=1))
                    for g in (gc, gp)]
            several = fl._new_dis("medium", H, fl.FLOW_ROWS).calc(*wrap, None)
            assert np.array_equal(flow, several[:, pad:-pad])
    finally:
        cv2.setNumThreads(threads)


def test_the_flow_switches_reach_the_dis_instance():
    # flow_refinement / flow_stride / flow_descent set the kept DIS instance's settings (None:
    # the preset's own, the default flow bit for bit); flow_pad changes the seam padding only
    from mi_tspenv.tsp import flow as fl

    own = fl._new_dis("medium", H, fl.FLOW_ROWS)
    dis = fl._dis("medium", H, fl.FLOW_ROWS, 1, 4, 12)
    assert (dis.getVariationalRefinementIterations(), dis.getPatchStride(),
            dis.getGradientDescentIterations()) == (1, 4, 12)
    assert dis.getFinestScale() == own.getFinestScale()
    kept = fl._dis("medium", H, fl.FLOW_ROWS, None, None, None)
    assert kept is fl._dis("medium", H, fl.FLOW_ROWS)
    assert (kept.getVariationalRefinementIterations(), kept.getPatchStride(),
            kept.getGradientDescentIterations()) == (
        own.getVariationalRefinementIterations(), own.getPatchStride(),
        own.getGradientDescentIterations())
    a, b = lights_frame(0), lights_frame(1)
    flow = backward_flow(a, b)
    assert np.array_equal(backward_flow(a, b, refinement=None, stride=None, descent=None,
                                        pad=None), flow)
    assert np.array_equal(backward_flow(a, b, pad=0.125), flow)  # W // 8 at W = 2 H
    cheap = backward_flow(a, b, refinement=0, stride=4, descent=12, pad=1 / 16)
    assert cheap.shape == flow.shape and not np.array_equal(cheap, flow)
    # through the sampler's parameters
    steps = []
    for params in ({}, {"flow_refinement": 0, "flow_stride": 4}):
        sp = TemporalSuperpixels(SuperpixelParams(**params))
        sp.step(a)
        sp.step(b)
        steps.append(sp.last_flow)
    assert not np.array_equal(*steps)


def test_flow_still_skips_the_flow_of_still_frames_only():
    # flow_still: no flow (zeros, DIS not run) where the tone-mapped pair barely differs; a
    # moving light is followed as without it
    from mi_tspenv.tsp import flow as fl

    a = lights_frame(0)
    b = a * np.float32(1.01)  # 1 % brighter: no tone-mapped pixel moves by 16 levels
    assert fl.still_pair(fl.tone_map_pair(a, b), 0.0, 16, 128)
    c = lights_frame(1)  # the lights moved
    assert not fl.still_pair(fl.tone_map_pair(a, c), 1 / 128, 16, 128)
    calls = []
    dis = fl._serial_calc
    try:
        fl._serial_calc = lambda *args: calls.append(1) or dis(*args)
        flows = {}
        for still in (None, 1 / 128):
            sp = TemporalSuperpixels(SuperpixelParams(flow_still=still))
            for frame in (a, b, c):
                sp.step(frame)
                flows[still, len(calls)] = sp.last_flow
        # off: a flow for b and for c; on: for c only
        assert len(calls) == 3
    finally:
        fl._serial_calc = dis
    assert not np.any(flows[1 / 128, 2])  # b after a: no flow (calls still at 2 after it)
    assert np.array_equal(flows[None, 2], flows[1 / 128, 3])  # c after b: DIS's flow, as off
    # the frame's stats say where DIS was skipped
    stats = [r.stats["flow_still"]
             for r in mi_tspenv.sample_sequence([a, b, c], "tsp", flow_still=1 / 128)]
    assert stats == [False, True, False]
    # on by default (1/512), off in the paper preset and with None
    assert [r.stats["flow_still"]
            for r in mi_tspenv.sample_sequence([a, b, c], "tsp")] == [False, True, False]
    for off in ({"flow_still": None}, {"preset": "paper"}):
        assert not any(r.stats["flow_still"]
                       for r in mi_tspenv.sample_sequence([a, b, c], "tsp", **off))


def test_flow_still_on_a_turning_smooth_sky():
    # A pixel-difference test takes a smooth sky turning 4 degrees a frame at 128x64 (1.4
    # pixels) for still: the strata stay where they are instead of following the sky. On such
    # content that flickers far less (E(t) on the flicker study's probe against one light per
    # pixel) and costs little error (its RMSE)
    from mi_tspenv.generators._util import shift_u
    from mi_tspenv.studies import flicker as fl

    sky = np.asarray(mi_tspenv.load_sequence("sunsky", resolution=(128, 64), n_frames=10,
                                             sun_scale=0.0)[4], dtype=np.float32)
    frames = [np.ascontiguousarray(shift_u(sky, 4.0 * i / 360), dtype=np.float32)
              for i in range(12)]
    probe = fl.default_probe(n_plane=20, n_sphere=6)
    transport = probe.transport(fl.pixel_directions(64).reshape(-1, 3))
    ref = [transport @ fl.pixel_power(f) for f in frames]
    measured = {}
    for still in ("default", None):
        params = {} if still == "default" else {"flow_still": still}
        res = mi_tspenv.sample_sequence(frames, "tsp", **params)
        x = [fl.light_values(r, probe) for r in res]
        rmse = [np.sqrt(np.mean((a - b) ** 2)) for a, b in zip(x, ref, strict=True)]
        measured[still] = (sum(r.stats["flow_still"] for r in res),
                           float(fl.inconsistency(x, ref).mean()), float(np.mean(rmse)))
    (skipped, e_still, rmse_still), (_, e_flow, rmse_flow) = measured["default"], measured[None]
    assert skipped == len(frames) - 1
    assert e_still < e_flow / 10
    assert rmse_still < 1.05 * rmse_flow


@pytest.mark.parametrize("field, value", [("flow_refinement", -1), ("flow_stride", 0),
                                          ("flow_descent", 0), ("flow_pad", 0.6),
                                          ("flow_pad", -0.1), ("flow_still", -0.1),
                                          ("flow_still", 2),
                                          ("flow_still_levels", 200),
                                          ("flow_still_max", 300)])
def test_bad_flow_switches_raise(field, value):
    with pytest.raises(ValueError, match=field):
        SuperpixelParams(**{field: value})


def test_superpixels_are_connected_and_persist():
    sp = TemporalSuperpixels()
    a = sp.step(lights_frame(0))
    b = sp.step(lights_frame(1))
    for s in (a, b):
        assert connected_components(s.labels)[1] == s.ids.size
    assert np.isin(b.ids, a.ids).mean() > 0.95


def test_the_adjacency_the_superpixels_hand_on_is_that_of_their_labels():
    # Superpixels.adjacency (what the strata take instead of computing it again) must be the
    # label adjacency of the labels returned, on frames that retired superpixels (the pairs
    # brought up to date) as on the others
    from mi_tspenv.sphere import label_adjacency

    sp = TemporalSuperpixels()
    given = {True: 0, False: 0}
    for t in range(8):
        s = sp.step(turned(real_map("museum.exr", (128, 64)), 2.0 * t))
        if s.adjacency is not None:
            given[s.deaths > 0] += 1
            np.testing.assert_array_equal(s.adjacency, label_adjacency(s.labels))
    assert given[True] > 0 and given[False] > 0


def strata_of_scaled_frames(scales, relit=(), **params):
    """Strata of one real map's superpixels, the map scaled by each of ``scales`` in turn
    (the frames whose indices are in ``relit`` passed to ``build_strata`` as relit)."""
    from mi_tspenv.sphere import flat_solid_angles
    from mi_tspenv.tsp.strata import StrataState, build_strata

    frame = real_map("museum.exr", (128, 64))
    sp = TemporalSuperpixels().step(frame)
    lum, sa = luminance(frame).ravel(), flat_solid_angles(frame.shape[0])
    state, counter, out = StrataState(), iter(range(10**6)), []
    for t, k in enumerate(scales):
        strata, state = build_strata(k * lum, sa, sp.labels, sp.ids, state,
                                     StrataParams(**params), lambda: next(counter),
                                     relit=t in relit)
        out.append(strata)
    return out


def test_a_global_change_of_brightness_changes_no_stratum():
    # the same superpixels four frames, then the map 4x brighter or 4x dimmer (powers of two:
    # every sum scales exactly): with steady_merge + relative_importance the strata are those
    # an unchanged fifth frame gets, bit for bit; the paper's tests against the previous
    # frame's own mean change them
    steady = {"steady_merge": True, "relative_importance": True}
    for params, same in ((steady, True), ({}, False)):
        still = strata_of_scaled_frames([1.0] * 5, **params)[-1]
        for k in (4.0, 0.25):
            last = strata_of_scaled_frames([1.0] * 4 + [k], **params)[-1]
            equal = (np.array_equal(last.labels, still.labels)
                     and np.array_equal(last.ids, still.ids))
            assert equal == same, (params, k)


def test_a_frame_relit_abruptly_merges_at_its_own_brightness():
    # the map, the map at 1/16 or 1/64 (the lamps off), then the map again relit abruptly (its
    # superpixels re-seeded in part): the steady base of Eq. 3 is a running minimum, so without
    # relit_merge_base the third frame keeps the dark frame's level, merges nothing and has far
    # more strata than an unchanged third frame; scaled by the change of brightness it merges
    still = strata_of_scaled_frames([1.0] * 3)[-1].stats["n_strata"]
    for k in (1 / 16, 1 / 64):
        on = strata_of_scaled_frames([1.0, k, 1.0], relit=(2,))[-1].stats
        off = strata_of_scaled_frames([1.0, k, 1.0], relit=(2,), relit_merge_base=False)[-1]
        assert off.stats["merges"] == 0 and off.stats["n_strata"] > 1.4 * still, k
        assert on["merges"] > 50 and abs(on["n_strata"] - still) < 0.1 * still, k
    # a frame not relit is untouched by it
    a = strata_of_scaled_frames([1.0, 1 / 16, 1.0])[-1]
    b = strata_of_scaled_frames([1.0, 1 / 16, 1.0], relit_merge_base=False)[-1]
    assert np.array_equal(a.labels, b.labels) and np.array_equal(a.ids, b.ids)


def test_switch_count_swings_less_with_relit_merge_base():
    # lights switched on and off (64x32): frames re-seeded in part merge at their own level,
    # which halves the swing of the count; energy exact on every frame, ids never reused
    seq = mi_tspenv.load_sequence("switch", resolution=(64, 32), n_frames=12)
    frames = [np.asarray(seq[t], dtype=np.float32) for t in range(12)]
    swing = {}
    for on in (True, False):
        results = mi_tspenv.sample_sequence(frames, "tsp", relit_merge_base=on)
        seen: set[int] = set()
        prev: set[int] = set()
        for frame, res in zip(frames, results, strict=True):
            total = frame_power(frame)
            assert np.all(np.abs(res.lights.total_power() - total) <= 1e-4 * total)
            ids = set(res.lights.ids.tolist())
            assert len(ids) == len(res.lights) and not (ids - prev) & seen
            seen |= ids
            prev = ids
        swing[on] = np.abs(np.diff([len(r.lights) for r in results])).mean()
    assert swing[True] < 0.6 * swing[False], swing


def test_steady_merge_holds_the_count_on_a_smooth_sky():
    # the sky over a day at 128x64: with the paper's Eq. 3 base (the previous frame's final
    # mean) every frame merges at a higher threshold than the last and the count ratchets down;
    # the steady base (the default) and a floor of 3 % a frame hold it. Measured with the
    # superpixels following the flow everywhere (flow_gate=None); with the flow gate the
    # paper's base ratchets less (356 -> 192 lights over these frames, against 331 -> 80)
    seq = mi_tspenv.load_sequence("sunsky", (128, 64), n_frames=30)
    frames = [seq[t] for t in range(16)]
    counts = {}
    for name, params in (("paper", {"steady_merge": False}), ("steady", {}),
                         ("floor", {"steady_merge": False, "max_count_drop": 0.03})):
        _, results = run(frames, flow_gate=None, **params)
        counts[name] = np.array([len(r.lights) for r in results])
    assert counts["paper"][-1] < 0.3 * counts["paper"].max()
    assert counts["steady"][-1] >= 0.6 * counts["steady"].max()
    assert counts["floor"][-1] >= 0.5 * counts["floor"].max()
    assert counts["floor"][-1] > 1.5 * counts["paper"][-1]


def test_log_level_is_log1p_in_float32_and_stays_finite():
    # the float32 log(1 + x / ref) of the colour features, q and the tone map: within 1e-6 of
    # float64's log1p over 20 decades of ratios, and finite (no warning) where the ratio is
    # beyond float32's range
    values = np.concatenate([[0.0], np.logspace(-10, 10, 2001)])
    got = log_level(values, 0.5)
    assert got.dtype == np.float32 and got.shape == values.shape
    np.testing.assert_allclose(got, np.log1p(values / 0.5), rtol=1e-6, atol=1e-6)
    with np.errstate(all="raise"):
        huge = log_level(np.array([3.4e38, 1.0]), 1e-8)
    assert np.isfinite(huge).all() and huge[0] == pytest.approx(np.log(3e38), rel=1e-6)


def _spreads(frame: np.ndarray, labels: np.ndarray) -> np.ndarray:
    """Each stratum's power-weighted second moment of directions about its weighted mean."""
    from mi_tspenv.sphere import pixel_directions

    n = int(labels.max()) + 1
    lab = labels.ravel()
    w = luminance(frame).ravel() * pixel_solid_angles(H).ravel()
    d = pixel_directions(H).reshape(-1, 3)
    p = np.bincount(lab, w, n)
    m = np.stack([np.bincount(lab, w * d[:, c], n) for c in range(3)], 1) / p[:, None]
    return np.bincount(lab, w * ((d - m[lab]) ** 2).sum(1), n)


def test_spread_split_cuts_each_wide_stratum_in_two():
    # a bright band along the horizon on a dim sky (sunsky's ground just below the horizon):
    # every stratum whose spread is above 1.2 times the mean is cut into two strata that hold
    # its pixels, every other stratum is the same pixels; power is conserved, every light lies
    # in its stratum, the ids are distinct, and the next frame's strata are those without it
    frame = np.full((H, 2 * H, 3), 0.1, np.float32)
    frame[30:37] = 4.0
    frames = [frame, frame * np.float32(1.5)]
    off_sampler, off = run(frames)
    on_sampler, on = run(frames, spread_split=1.2)
    for f, a, b in zip(frames, off, on, strict=True):
        spread = _spreads(f, a.labels)
        wide = np.flatnonzero(spread > 1.2 * spread.mean())
        assert wide.size > 0
        assert len(b.lights) == len(a.lights) + wide.size
        for k in range(len(a.lights)):
            inside = np.unique(b.labels[a.labels == k])
            assert inside.size == (2 if k in wide else 1), k
            assert np.isin(b.labels, inside).sum() == (a.labels == k).sum()
        total = frame_power(f)
        assert np.all(np.abs(b.lights.total_power() - total) <= 1e-4 * total)
        row, col = direction_to_pixel(b.lights.directions, H)
        np.testing.assert_array_equal(b.labels[row, col], np.arange(len(b.lights)))
        assert np.unique(b.lights.ids).size == len(b.lights)
        keep = np.isin(b.lights.ids, a.lights.ids)
        assert keep.sum() == len(a.lights)  # the uncut part of every stratum keeps its id
    np.testing.assert_array_equal(on_sampler._impl.last_strata.labels,
                                  off_sampler._impl.last_strata.labels)
    # a cap on the count holds, the widest strata cut first
    cap = len(off[0].lights) + 3
    capped = mi_tspenv.OnlineSampler("tsp", spread_split=1.2, max_lights=cap).step(frame)
    assert len(capped.lights) == cap
    spread = _spreads(frame, off[0].labels)
    widest = np.argsort(-spread, kind="stable")[:3]
    for k in range(len(off[0].lights)):
        inside = np.unique(capped.labels[off[0].labels == k])
        assert inside.size == (2 if k in widest else 1), k


def test_spread_split_gives_a_stratum_cut_again_the_same_half_id():
    from mi_tspenv.tsp.strata import cut_spread

    frame = np.full((H, 2 * H, 3), 0.1, np.float32)
    frame[30:37] = 4.0
    res = mi_tspenv.OnlineSampler("tsp").step(frame)
    lum = luminance(frame).ravel()
    sa = pixel_solid_angles(H).ravel()
    counter = iter(range(10**6, 2 * 10**6))
    half_ids: dict[int, int] = {}
    lab1, ids1 = cut_spread(lum, sa, res.labels, res.lights.ids, 1.2, half_ids,
                            lambda: next(counter))
    lab2, ids2 = cut_spread(lum, sa, res.labels, res.lights.ids, 1.2, half_ids,
                            lambda: next(counter))
    assert ids1.size > len(res.lights)
    np.testing.assert_array_equal(lab1, lab2)
    np.testing.assert_array_equal(ids1, ids2)
    assert sorted(half_ids.values()) == ids1[len(res.lights):].tolist()
    # a stratum no longer cut forgets its half id; cut again later, it gets a new one
    cut_spread(lum, sa, res.labels, res.lights.ids, 1e9, half_ids, lambda: next(counter))
    assert half_ids == {}
    _, ids3 = cut_spread(lum, sa, res.labels, res.lights.ids, 1.2, half_ids,
                         lambda: next(counter))
    assert not np.isin(ids3[len(res.lights):], ids1).any()


def test_horizon_warp_maps_the_sphere_onto_itself():
    from mi_tspenv.tsp.superpixels import horizon_geometry, horizon_warp_y

    y = np.linspace(-1.0, 1.0, 101)
    g = horizon_warp_y(y, 2.0, 10.0)
    assert abs(g[0] + 1.0) < 1e-12 and abs(g[-1] - 1.0) < 1e-12
    assert np.all(np.diff(g) > 0)
    np.testing.assert_allclose(g, -horizon_warp_y(-y, 2.0, 10.0), atol=1e-9)  # symmetric
    np.testing.assert_allclose(horizon_warp_y(y, 1.0, 10.0), y, atol=1e-12)
    x, sa = horizon_geometry(H, 2.0, 10.0)
    assert abs(sa.sum() - 4.0 * np.pi) < 1e-9
    np.testing.assert_allclose(np.linalg.norm(x, axis=1), 1.0, atol=1e-12)
    ratio = sa.reshape(H, 2 * H)[:, 0] / pixel_solid_angles(H)[:, 0]
    # twice the density per steradian at the horizon as at the poles
    assert abs(ratio[H // 2] / ratio[0] - 2.0) < 0.05
    with pytest.raises(ValueError, match="horizon_density"):
        mi_tspenv.OnlineSampler("tsp", horizon_density=0.0)
    with pytest.raises(ValueError, match="horizon_band"):
        mi_tspenv.OnlineSampler("tsp", horizon_band=-1.0)
    with pytest.raises(ValueError, match="horizon_side"):
        mi_tspenv.OnlineSampler("tsp", horizon_side="above")
    # below the horizon only: the density is even above it, twice as high just below it
    _, sa_below = horizon_geometry(H, 2.0, 10.0, "below")
    ratio = sa_below.reshape(H, 2 * H)[:, 0] / pixel_solid_angles(H)[:, 0]
    np.testing.assert_allclose(ratio[: H // 2], ratio[0], rtol=1e-9)
    assert abs(ratio[H // 2] / ratio[0] - 2.0) < 0.05
    assert abs(sa_below.sum() - 4.0 * np.pi) < 1e-9


def test_horizon_density_lays_smaller_superpixels_along_the_horizon():
    # a uniform frame: off, the superpixels are of about equal solid angle everywhere; with
    # horizon_density 2 those next to the horizon are about half the size of those far from it,
    # the count is the same, and the lights still hold the frame's power
    frame = np.ones((H, 2 * H, 3), np.float32)
    sa = pixel_solid_angles(H).ravel()
    rows = np.repeat(np.arange(H), 2 * H)

    def sizes(**params):
        sp = TemporalSuperpixels(SuperpixelParams(**params)).step(frame)
        lab = sp.labels.ravel()
        k = lab.max() + 1
        area = np.bincount(lab, sa, k)
        el = 90.0 - 180.0 * (np.bincount(lab, sa * (rows + 0.5), k) / area) / H
        near = np.abs(el) < 6.0
        far = np.abs(el) > 40.0
        return k, area[near].mean() / area[far].mean()

    k_off, r_off = sizes()
    k_on, r_on = sizes(horizon_density=2.0)
    assert 0.8 < r_off < 1.25
    assert r_on < 0.7
    assert abs(k_on - k_off) <= 0.05 * k_off
    res = mi_tspenv.OnlineSampler("tsp", horizon_density=2.0).step(frame)
    total = frame_power(frame)
    assert np.all(np.abs(res.lights.total_power() - total) <= 1e-4 * total)
