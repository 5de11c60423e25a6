"""Tests of the flicker decomposition (mi_tspenv.studies.flicker) and of tsp's flicker remedies."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from synthetic import disc_frame, real_map, turned

import mi_tspenv
from mi_tspenv.lights import lights_from_labels
from mi_tspenv.sphere import (
    direction_to_pixel,
    direction_to_uv,
    flat_solid_angles,
    label_adjacency,
    luminance,
    pixel_directions,
    uv_to_direction,
)
from mi_tspenv.studies import flicker
from mi_tspenv.tsp.flow import log_level
from mi_tspenv.tsp.sampler import PRESETS
from mi_tspenv.tsp.superpixels import SuperpixelParams, TemporalSuperpixels

H = 32


def moving_frames(n: int = 5, step: float = 0.004) -> list[np.ndarray]:
    """A bright light moving by a fraction of a pixel a frame, a dim one still."""
    return [disc_frame(H, [((0.3 + step * t) % 1.0, 0.4, 0.15, 30.0), (0.7, 0.6, 0.25, 3.0)])
            for t in range(n)]


def test_probe_shadows_and_cosine():
    probe = flicker.default_probe(n_plane=8, n_sphere=2)
    up = np.array([[0.0, 1.0, 0.0]])
    t = probe.transport(up)[:64, 0]  # the plane points, lit from straight above
    # plane points under a sphere are in its shadow, the others get cos(0) / pi
    under = np.array([any(np.hypot(p[0] - c[0], p[2] - c[2]) < r for c, r in flicker.SPHERES)
                      for p in probe.points[:64]])
    assert under.any() and (~under).any()
    np.testing.assert_allclose(t[~under], 1 / np.pi)
    np.testing.assert_array_equal(t[under], 0.0)
    # a light below the horizon lights no plane point
    assert probe.transport(-up)[:64].max() == 0.0


def test_shares_add_up_to_E_and_E_matches_eq9():
    frames = moving_frames()
    results = mi_tspenv.sample_sequence(frames, "tsp")
    ref = flicker.reference_values(frames)
    rows = flicker.decompose(frames, results, ref)
    assert len(rows) == len(frames) - 1
    x = [flicker.light_values(r) for r in results]
    np.testing.assert_allclose([r["E"] for r in rows], flicker.inconsistency(x, ref), rtol=1e-9)
    for r in rows:
        total = sum(r[f"share_{s}"] for s in flicker.SOURCES)
        assert total == pytest.approx(r["E"], rel=1e-9, abs=1e-15)
        assert r["E"] > 0


def test_a_static_sequence_has_no_flicker_and_a_reseed_is_churn():
    frame = moving_frames(1)[0]
    rows = flicker.decompose([frame] * 3, mi_tspenv.sample_sequence([frame] * 3, "tsp"))
    for r in rows:
        assert r["E"] == 0.0 and r["kept"] == 1.0 and r["born"] == r["retired"] == 0
    # the same light sets with every id renewed: all of the change is churn, none is direction
    res = mi_tspenv.sample_sequence(moving_frames(2), "tsp")
    res[1].lights.ids = res[1].lights.ids + 10_000
    (r,) = flicker.decompose(moving_frames(2), res)
    assert r["kept"] == 0.0 and r["share_direction"] == 0.0 and r["share_boundary"] == 0.0


def test_subpixel_directions_move_continuously_and_stay_inside():
    # one stratum holding a small bright disc moving by a tenth of a pixel a frame
    w = 2 * H
    labels = np.zeros((H, w), np.int32)
    labels[:, w // 2 :] = 1
    out = {False: [], True: []}
    for t in range(6):
        c = uv_to_direction(0.2 + t * 0.1 / w, 0.5)
        glow = np.exp(-np.sum((pixel_directions(H) - c) ** 2, axis=-1) / 0.01)
        frame = np.repeat(50.0 * glow[..., None], 3, axis=2).astype(np.float32)
        for sub in (False, True):
            ls = lights_from_labels(frame, labels, np.arange(2), subpixel=sub)
            row, col = direction_to_pixel(ls.directions, H)
            np.testing.assert_array_equal(labels[row, col], [0, 1])
            out[sub].append(direction_to_uv(ls.directions[0])[0])
    snapped, sub = np.diff(out[False]), np.diff(out[True])
    assert np.count_nonzero(snapped) <= 1  # a pixel centre: still, or a whole-pixel jump
    assert np.all(sub > 0)  # the sub-pixel direction follows every step
    np.testing.assert_allclose(sub, 0.1 / w, rtol=0.35)


def test_direction_window_min_and_gain():
    """``window_min``: a stratum smaller than ``window_min`` pixels keeps the plain mean
    direction, a larger one gets the window's; ``window_gain`` 0 is the plain direction,
    1 the window's, and :func:`window_flow_gain` ramps from 0 at ``scale`` to 1 at 2 ``scale``."""
    from mi_tspenv.lights import subpixel_directions
    from mi_tspenv.tsp.sampler import window_flow_gain

    w = 2 * H
    rng = np.random.default_rng(3)
    frame = rng.uniform(0.1, 4.0, (H, w, 3)).astype(np.float32)
    labels = np.zeros((H, w), np.int32)
    labels[8:12, 20:23] = 1  # 12 pixels: small for r = 2, min 1 (25)
    labels[16:26, 30:40] = 2  # 100 pixels: large
    plain = subpixel_directions(frame, labels, 3)
    full = subpixel_directions(frame, labels, 3, 2)
    assert np.all(np.abs(full - plain).max(axis=1) > 1e-6)  # the window moves all three
    gated = subpixel_directions(frame, labels, 3, 2, window_min=25.0)
    np.testing.assert_array_equal(gated[1], plain[1])
    np.testing.assert_array_equal(gated[[0, 2]], full[[0, 2]])
    np.testing.assert_array_equal(subpixel_directions(frame, labels, 3, 2, window_gain=0.0),
                                  plain)
    half = subpixel_directions(frame, labels, 3, 2, window_gain=0.5)
    for k in range(3):  # halfway: strictly between the two, not either of them
        d = np.degrees(np.arccos(np.clip(plain[k] @ full[k], -1, 1)))
        a = np.degrees(np.arccos(np.clip(plain[k] @ half[k], -1, 1)))
        assert 0.1 * d < a < 0.9 * d
    flow = np.zeros((H, w, 2))
    assert window_flow_gain(None, 0.2) == 0.0
    assert window_flow_gain(flow, 0.2) == 0.0
    flow[..., 0] = 0.3
    assert window_flow_gain(flow, 0.2) == pytest.approx(0.5)
    flow[..., 1] = 1.0
    assert window_flow_gain(flow, 0.2) == 1.0
    # in the sampler, a map turning 6 deg (a pixel at 64x32) a frame: the first frame (no
    # flow yet) and a scale far above the flow keep the plain directions, a scale far below
    # it gives the window's from the second frame on; powers never change
    hall = real_map("hall.hdr", (w, H))
    frames = [turned(hall, 6.0 * t) for t in range(3)]
    win = {"direction_window": 2, "direction_window_min": 1.0}
    plain = mi_tspenv.sample_sequence(frames, "tsp", direction_window=0)
    full = mi_tspenv.sample_sequence(frames, "tsp", **win, direction_window_flow=0.0)
    off = mi_tspenv.sample_sequence(frames, "tsp", **win, direction_window_flow=1e3)
    on = mi_tspenv.sample_sequence(frames, "tsp", **win, direction_window_flow=1e-3)
    for t in range(3):
        np.testing.assert_array_equal(off[t].lights.directions, plain[t].lights.directions)
        np.testing.assert_array_equal(on[t].lights.directions,
                                      (plain if t == 0 else full)[t].lights.directions)
        np.testing.assert_array_equal(on[t].lights.power, plain[t].lights.power)
    assert not np.array_equal(full[1].lights.directions, plain[1].lights.directions)


def test_subpixel_direction_outside_its_cell_is_clamped_into_it():
    # a crescent-like stratum: two pixels far apart, the mean lies in neither
    w = 2 * H
    labels = np.ones((H, w), np.int32)
    labels[H // 2, 10] = labels[H // 2, 14] = 0
    frame = np.full((H, w, 3), 1e-3, np.float32)
    frame[H // 2, 10] = frame[H // 2, 14] = 5.0
    ls = lights_from_labels(frame, labels, np.arange(2), subpixel=True)
    row, col = direction_to_pixel(ls.directions, H)
    assert labels[row[0], col[0]] == 0
    assert np.linalg.norm(ls.directions, axis=1) == pytest.approx(1.0)


def test_tsp_before_is_the_default_with_every_remedy_off():
    """The flicker study's ``tsp-before`` turns off every remedy the paper preset does (so a
    remedy added to the preset cannot be left on there), and none of the paper's literal
    readings."""
    before = flicker.RUNS["tsp-before"][1]
    remedies = set(PRESETS["paper"]) - set(flicker.PAPER_READING)
    assert {"smooth_compactness", "merge_cap", "relit_merge_base", "flow_gate"} <= remedies
    assert before == {k: PRESETS["paper"][k] for k in remedies}
    impl = mi_tspenv.OnlineSampler("tsp", **before)._impl
    assert impl.st_params.track_splits and impl.sp_params.smooth_compactness is None
    assert impl.sp_params.flow_still == mi_tspenv.OnlineSampler("tsp")._impl.sp_params.flow_still


def test_presets():
    paper = mi_tspenv.OnlineSampler("tsp", preset="paper")._impl
    for k, v in PRESETS["paper"].items():
        got = getattr(paper.st_params, k, getattr(paper.sp_params, k, None))
        assert got == v, k
    default = mi_tspenv.OnlineSampler("tsp")._impl
    assert default.st_params.subpixel_directions and default.sp_params.track_hysteresis
    assert default.sp_params.smooth_compactness == 2.0
    # explicit parameters override the preset
    mixed = mi_tspenv.OnlineSampler("tsp", preset="paper", track_splits=True)._impl
    assert mixed.st_params.track_splits and not mixed.st_params.steady_split
    with pytest.raises(ValueError, match="preset"):
        mi_tspenv.OnlineSampler("tsp", preset="nope")


@pytest.mark.parametrize("preset", ["paper", "default"])
def test_presets_keep_energy_and_never_reuse_ids(preset):
    from mi_tspenv.sphere import frame_power

    frames = moving_frames(6, step=0.02)
    results = mi_tspenv.sample_sequence(frames, "tsp", preset=preset)
    seen: set[int] = set()
    prev: set[int] = set()
    for f, r in zip(frames, results, strict=True):
        total = frame_power(f)
        assert np.all(np.abs(r.lights.total_power() - total) <= 1e-9 * total)
        ids = set(r.lights.ids.tolist())
        assert len(ids) == len(r.lights) and not ((ids - prev) & seen)
        seen |= ids
        prev = ids


def test_track_hysteresis_keeps_superpixel_boundaries_still():
    # a slightly noisy static scene: boundary pixels flip with a low hysteresis
    rng = np.random.default_rng(3)
    base = moving_frames(1)[0]
    frames = [base * (1 + 0.15 * rng.standard_normal(base.shape[:2]))[..., None].astype(np.float32)
              for _ in range(5)]
    frames = [np.maximum(f, 0) for f in frames]
    # with one compactness (smooth_compactness None): pixels changing superpixel over the 4
    # frame pairs, measured 284 (hysteresis 0.05) -> 252 (0.5); with the default
    # smooth_compactness the rounder dim superpixels flip less already (245) and 0.5 gives 254
    moved = {}
    for hyst in (None, 0.5):
        tsp = TemporalSuperpixels(SuperpixelParams(n_superpixels=60, track_hysteresis=hyst,
                                                   smooth_compactness=None))
        ids = [tsp.step(f) for f in frames]
        maps = [sp.ids[sp.labels] for sp in ids]
        moved[hyst] = sum(int((a != b).sum()) for a, b in zip(maps[:-1], maps[1:], strict=True))
    assert moved[0.5] < moved[None]


def test_uv_round_trip_used_by_subpixel():
    u, v = np.array([0.1, 0.999]), np.array([0.3, 0.7])
    uu, vv = direction_to_uv(uv_to_direction(u, v))
    np.testing.assert_allclose(uu, u)
    np.testing.assert_allclose(vv, v)


def _stratum_id_map(res) -> np.ndarray:
    return res.lights.ids[res.labels]


def test_steady_generators_seed_the_next_frame_with_the_k_center_generators():
    # a large bright disc split into parts
    frames = [disc_frame(H, [(0.4 + 0.002 * t, 0.5, 0.5, 40.0)]) for t in range(3)]
    pix = pixel_directions(H).reshape(-1, 3)
    for steady in (False, True):
        sampler = mi_tspenv.OnlineSampler("tsp", steady_generators=steady)
        for f in frames:
            res = sampler.step(f)
        state = sampler._impl.state
        pb = state.part_bounds.tolist()
        parts = [(state.part_ids[a:b], state.part_dirs[a:b])
                 for a, b in zip(pb[:-1], pb[1:], strict=True)]
        assert parts  # something was split
        id_map = _stratum_id_map(res).ravel()
        on_pixel = []
        for ids, gens in parts:
            nearest = np.argmax(gens @ pix.T, axis=1)
            on_pixel.append(np.allclose(pix[nearest], gens, atol=1e-12))
            if steady:  # each generator is a pixel of its own part
                np.testing.assert_array_equal(id_map[nearest], ids)
        # the generators are pixel centres; the centroids of the parts (the paper's seeds, one
        # Lloyd step a frame) in general are not
        assert all(on_pixel) if steady else not all(on_pixel)


def _split_part_overlap(stable: bool) -> np.ndarray:
    """Share of a split part's pixels that were its pixels on the previous frame, for every
    split part kept from frame to frame of a real map whose brightness changes slightly."""
    base = real_map("museum.exr", (128, 64))
    sampler = mi_tspenv.OnlineSampler("tsp", stable_recut=stable)
    prev, keep = None, []
    for t in range(5):
        res = sampler.step(base * np.float32(1.0 + 0.01 * t))
        strata = sampler._impl.last_strata
        id_map = _stratum_id_map(res).ravel()
        split = set(strata.ids[strata.split].tolist())
        if prev is not None:
            for i in split & prev[1]:
                now = id_map == i
                keep.append((now & (prev[0] == i)).sum() / now.sum())
        prev = (id_map, split)
    return np.array(keep)


def test_stable_recut_keeps_the_pixels_of_tracked_split_parts():
    # nothing moves: a k-center cut from scratch moves some parts' pixels anyway (measured:
    # 94.2 % of the parts keep all their pixels, 96.6 % with the previous cut kept)
    stable, fresh = _split_part_overlap(True), _split_part_overlap(False)
    assert stable.size > 100 and fresh.size > 100
    assert stable.mean() > fresh.mean()
    assert (stable == 1).mean() > (fresh == 1).mean() + 0.015


def test_carried_cut_keeps_carried_pixels_and_refills_a_lost_part():
    from mi_tspenv.tsp.strata import _carried_cut

    dirs = pixel_directions(H).reshape(-1, 3)
    pix = np.arange(6)  # six pixels of one row, one region
    gens = dirs[[0, 5]]
    # pixels 0-2 were part 10, 3-4 part 11, pixel 5 is new: it goes to the nearest generator
    assign, centers = _carried_cut(pix, np.array([10, 10, 10, 11, 11, -1]), np.array([10, 11]),
                                   gens, dirs)
    np.testing.assert_array_equal(assign, [0, 0, 0, 1, 1, 1])
    np.testing.assert_array_equal(centers, [0, 5])
    # part 11 lost its pixels (to another superpixel): it takes the one nearest its generator
    assign, _ = _carried_cut(pix, np.full(6, 10), np.array([10, 11]), gens, dirs)
    np.testing.assert_array_equal(assign, [0, 0, 0, 0, 0, 1])
    # no pixel to give: no carried cut
    assert _carried_cut(pix[:1], np.array([10]), np.array([10, 11]), gens, dirs) is None


def _label_shift(step: float, **params) -> int:
    """How far (columns) the superpixel labels of a texture turning ``step`` pixels a frame
    move over 10 frames: the best circular shift of the first label map onto the last."""
    rng = np.random.default_rng(9)
    w = 2 * H
    tex = np.exp(rng.standard_normal((H, w))).astype(np.float32)
    from mi_tspenv.generators._util import shift_u

    base = np.repeat(tex[..., None], 3, axis=2)
    frames = [np.ascontiguousarray(shift_u(base, step * t / w), dtype=np.float32)
              for t in range(11)]
    tsp = TemporalSuperpixels(SuperpixelParams(n_superpixels=40, track_hysteresis=1.0,
                                               **params))
    first = last = None
    for f in frames:
        sp = tsp.step(f)
        m = sp.ids[sp.labels]
        first = m if first is None else first
        last = m
    agree = [np.mean(np.roll(first, k, axis=1) == last) for k in range(-1, 13)]
    return int(np.argmax(agree)) - 1


def test_subpixel_flow_moves_labels_as_far_as_the_content_moved():
    # a texture turning by 0.3 pixel a frame: rounding alone never moves the labels
    assert _label_shift(0.3, subpixel_flow=False) == 0
    assert _label_shift(0.3, subpixel_flow=True, subpixel_flow_min=0.0) == 3  # 10 x 0.3


def test_subpixel_flow_min_carries_only_flows_of_at_least_that_length():
    assert SuperpixelParams().subpixel_flow and SuperpixelParams().subpixel_flow_min == 0.6
    # below it the labels stay put, as with rounding alone
    assert _label_shift(0.3, subpixel_flow=True, subpixel_flow_min=0.6) == 0
    # above it they move as far as the content (10 x 0.8), where rounding moves them 10
    assert _label_shift(0.8, subpixel_flow=False) == 10
    assert _label_shift(0.8, subpixel_flow=True, subpixel_flow_min=0.6) == 8


def test_flow_gate_lets_content_that_moves_carry_its_labels():
    assert SuperpixelParams().flow_gate == 0.5 and SuperpixelParams().flow_gate_min == 1.0
    # a texture turning 1.2 pixels a frame: the flow explains the change, the labels follow it
    assert _label_shift(1.2, subpixel_flow=True) == 12
    assert _label_shift(1.2, subpixel_flow=True, flow_gate=None) == 12


def _sky_label_changes(**params) -> list[float]:
    """Per frame, the fraction of the pixels of ``sunsky`` (128x64, frames 2-7 of 24) whose
    superpixel changed: the sky's brightness follows the sun, but no content in it moves."""
    seq = mi_tspenv.load_sequence("sunsky", (128, 64), n_frames=24)
    tsp = TemporalSuperpixels(SuperpixelParams(**params))
    prev, out = None, []
    for t in range(2, 8):
        sp = tsp.step(np.asarray(seq[t]))
        m = sp.ids[sp.labels]
        if prev is not None:
            out.append(float((m != prev).mean()))
        prev = m
    return out


def test_flow_gate_holds_labels_where_the_flow_does_not_explain_the_change():
    # DIS finds pixels of flow on the smooth sky; followed, the superpixels slide across it
    assert min(_sky_label_changes(flow_gate=None)) > 0.3
    # gated (the flow explains a small part of the change), only the refinement moves them
    assert max(_sky_label_changes()) < 0.05


def test_flow_gate_is_validated():
    with pytest.raises(ValueError, match="flow_gate"):
        SuperpixelParams(flow_gate=-0.1)
    with pytest.raises(ValueError, match="flow_gate_min"):
        SuperpixelParams(flow_gate_min=-1.0)


def test_mean_and_anchor_kernel_matches_numpy():
    from mi_tspenv._light_kernels import mean_and_anchor
    from mi_tspenv.sphere import LUMINANCE, flat_solid_angles

    rng = np.random.default_rng(2)
    frame = rng.random((H, 2 * H, 3)).astype(np.float32)
    frame[:, :5] = 0.0  # a black stratum: its mean is solid-angle weighted
    labels = np.minimum(np.arange(2 * H) // 5, 9)[None, :].repeat(H, axis=0)
    lab = labels.ravel().astype(np.int64)
    sa = flat_solid_angles(H)
    dirs = pixel_directions(H).reshape(-1, 3)
    mean, best = mean_and_anchor(frame.reshape(-1, 3), lab, sa, dirs, LUMINANCE, 11)
    w = np.maximum(frame.reshape(-1, 3).astype(np.float64) @ LUMINANCE, 0) * sa
    assert best[10] == -1  # label 10 has no pixel
    for j in range(10):
        m = lab == j
        ww = w[m] if w[m].sum() > 0 else sa[m]
        expect = (ww[:, None] * dirs[m]).sum(axis=0)
        np.testing.assert_allclose(mean[j], expect / np.linalg.norm(expect), atol=1e-12)
        assert best[j] == np.flatnonzero(m)[np.argmax(dirs[m] @ mean[j])]


def test_run_case_and_report(tmp_path):
    case = flicker.Case("tiny-flame", "flame", res=(32, 16), frames=3)
    runs = {k: flicker.RUNS[k] for k in ("tsp", "tsp-before", "q2tree-const")}
    out = flicker.run_case(case, runs)
    assert set(out) == set(runs) and all(len(v) == 2 for v in out.values())
    csv_path, md_path = flicker.write({case.name: out}, tmp_path, "cmd")
    assert len(csv_path.read_text().splitlines()) == 1 + 3 * 2
    md = md_path.read_text()
    assert "tiny-flame" in md and "`cmd`" in md and "| tsp-before |" in md


def test_cli_rejects_an_unknown_case(capsys):
    from mi_tspenv.cli.flicker import main

    assert main(["--cases", "nope", "--out", "/nonexistent"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--cases" in err[0] and "nope" in err[0]


def test_cli_env_res_sets_every_case_resolution(tmp_path, capsys):
    from mi_tspenv.cli.flicker import main

    assert main(["--cases", "flame", "--runs", "tsp", "--env-res", "32x16", "--out",
                 str(tmp_path), "--quiet"]) == 0
    md = (tmp_path / "FLICKER.md").read_text()
    assert "Cases: 32x16 environment" in md and "--env-res 32x16" in md
    assert main(["--env-res", "32x32", "--out", str(tmp_path)]) == 2
    assert "--env-res" in capsys.readouterr().err


def test_eq8_whole_set_maps_at_most_the_previous_groups_and_fewer_than_per_candidate():
    frames = [disc_frame(H, [((0.3 + 0.01 * t) % 1, 0.4, 0.1, 30.0), (0.7, 0.6, 0.3, 2.0)])
              for t in range(5)]
    mapped = {}
    for whole in (False, True):
        res = mi_tspenv.sample_sequence(frames, "tsp", eq8_whole_set=whole, track_splits=False)
        for r in res[1:]:
            assert 0 <= r.stats["mapped"] <= r.stats["groups_prev"]
        assert res[1].stats["groups_prev"] > 0
        mapped[whole] = sum(r.stats["mapped"] for r in res[1:])
    # the whole set must pass Eq. 8 together, so it is mapped no more often
    assert mapped[True] <= mapped[False]


def test_hysteresis_contrast_is_on_by_default_and_checked():
    assert SuperpixelParams().hysteresis_contrast == 10.0
    with pytest.raises(ValueError, match="hysteresis_contrast"):
        SuperpixelParams(hysteresis_contrast=-1.0)
    # without track_hysteresis (the paper preset) it has nothing to act on: same results
    frames = moving_frames(4, step=0.02)
    a = mi_tspenv.sample_sequence(frames, "tsp", track_hysteresis=None)
    b = mi_tspenv.sample_sequence(frames, "tsp", track_hysteresis=None, hysteresis_contrast=None)
    for ra, rb in zip(a, b, strict=True):
        np.testing.assert_array_equal(ra.labels, rb.labels)


def test_local_reseed_keeps_the_superpixels_a_switch_did_not_touch():
    """A lamp switched on re-seeds the superpixels it changed, not the whole sphere."""
    seq = mi_tspenv.load_sequence("switch", resolution=(64, 32), n_frames=6)
    frames = [np.asarray(seq[t], dtype=np.float32) for t in range(6)]
    kept = {}
    for local in (None, 0.5):
        tsp = TemporalSuperpixels(SuperpixelParams(reseed_local=local, reseed_all=1.1))
        prev, seen, fractions, n_local = None, set(), [], 0
        for f in frames:
            sp = tsp.step(f)
            ids = set(sp.ids.tolist())
            if prev is not None:
                assert not ((ids - prev) & seen)  # never reused
                fractions.append(len(ids & prev) / len(ids))
            n_local += sp.reseeded
            assert tsp.reseeded == (local is None and tsp.flow_residual > 0.2)
            seen |= ids
            prev = ids
        kept[local] = fractions
        assert (n_local > 0) == (local is not None)
    # frame 4 (all off -> desk and floor lamps on) re-seeds, locally only part of the sphere
    assert tsp.params.reseed_threshold < 0.5
    assert kept[None][3] == 0.0 and 0.2 < kept[0.5][3] < 1.0
    assert min(kept[0.5]) > 0.0


def test_local_reseed_is_the_default_and_a_lost_flow_still_reseeds_everywhere():
    assert SuperpixelParams().reseed_local == 0.5
    # pan_fast's sudden turn: below reseed_all, but its mismatch has both signs
    seq = mi_tspenv.load_sequence("pan_fast", resolution=(64, 32), n_frames=6)
    results = mi_tspenv.sample_sequence(seq, "tsp", reseed_all=1.1)
    assert [t for t, r in enumerate(results) if r.stats["reseeded"]] == [3]
    assert results[3].stats["flow_residual"] < 0.6
    assert not np.isin(results[3].lights.ids, results[2].lights.ids).any()
    # with the sign test off (0) it is re-seeded locally: some ids stay
    results = mi_tspenv.sample_sequence(seq, "tsp", reseed_all=1.1, reseed_sign=0.0)
    assert not any(r.stats["reseeded"] for r in results)
    assert np.isin(results[3].lights.ids, results[2].lights.ids).any()


def test_local_reseed_still_reseeds_a_cut_everywhere():
    seq = mi_tspenv.load_sequence("cut", resolution=(64, 32), n_frames=6)
    results = mi_tspenv.sample_sequence(seq, "tsp", reseed_local=0.5)
    assert [t for t, r in enumerate(results) if r.stats["reseeded"]] == [3]
    assert not np.isin(results[3].lights.ids, results[2].lights.ids).any()
    with pytest.raises(ValueError, match="reseed_local"):
        SuperpixelParams(reseed_local=2.0)


def test_bilinear_light_model_is_the_point_light_at_pixel_centres_and_blends_between_them():
    h, w = 16, 32
    probe = flicker.default_probe()
    centres = pixel_directions(h).reshape(-1, 3)[::7]
    np.testing.assert_allclose(flicker.bilinear_transport(centres, h), probe.transport(centres),
                               rtol=0, atol=1e-12)
    pix = probe.transport(pixel_directions(h).reshape(-1, 3))
    # a quarter of the way from column 5 to column 6 of row 9; across the seam; at a pole
    d = uv_to_direction(np.array([5.75 / w, 0.25 / w, 0.3 / w]),
                        np.array([9.5 / h, 3.5 / h, 0.1 / h]))
    got = flicker.bilinear_transport(d, h)
    np.testing.assert_allclose(got[:, 0], 0.75 * pix[:, 9 * w + 5] + 0.25 * pix[:, 9 * w + 6],
                               atol=1e-12)
    np.testing.assert_allclose(got[:, 1], 0.25 * pix[:, 3 * w + w - 1] + 0.75 * pix[:, 3 * w],
                               atol=1e-12)
    # above the first row's centres the rows are clamped: columns 31 and 0 of row 0
    np.testing.assert_allclose(got[:, 2], 0.2 * pix[:, w - 1] + 0.8 * pix[:, 0], atol=1e-12)
    with pytest.raises(ValueError, match="light_model"):
        flicker.decompose(moving_frames(2), mi_tspenv.sample_sequence(moving_frames(2), "tsp"),
                          light_model="disc")


def test_bilinear_light_model_changes_only_lights_between_pixel_centres():
    frames = moving_frames(4)
    ref = flicker.reference_values(frames)
    for method, params, same in (("q2tree", {}, True), ("tsp", {"subpixel_directions": False},
                                                        True), ("tsp", {}, False)):
        res = mi_tspenv.sample_sequence(frames, method, **params)
        point = flicker.decompose(frames, res, ref)
        blend = flicker.decompose(frames, res, ref, "bilinear")
        for r in blend:
            assert sum(r[f"share_{s}"] for s in flicker.SOURCES) == pytest.approx(r["E"],
                                                                                 rel=1e-9)
        e_point, e_blend = [r["E"] for r in point], [r["E"] for r in blend]
        if same:  # pixel-centre lights: the point light exactly
            np.testing.assert_allclose(e_blend, e_point, rtol=1e-9)
        else:
            assert not np.allclose(e_blend, e_point, rtol=1e-3)


def test_run_case_with_the_bilinear_light_model_reports_it_against_the_same_model(tmp_path):
    case = flicker.Case("tiny-flame", "flame", res=(32, 16), frames=3)
    runs = {k: flicker.RUNS[k] for k in ("tsp", "q2tree")}
    out = flicker.run_case(case, runs, light_models=("point", "bilinear"))
    assert set(out) == {"tsp", "q2tree", "tsp@bilinear", "q2tree@bilinear"}
    tg = flicker.targets({case.name: out})
    assert [(t["model"], t["by_E"]) for t in tg] == [("point", "q2tree"),
                                                     ("bilinear", "q2tree@bilinear")]
    _, md_path = flicker.write({case.name: out}, tmp_path, "cmd")
    md = md_path.read_text()
    assert "| tiny-flame (bilinear) |" in md and flicker.BILINEAR_NOTE in md
    assert "(light model `bilinear`)." in md
    with pytest.raises(ValueError, match="light_models"):
        flicker.run_case(case, runs, light_models=("disc",))


def test_cli_tsp_params_set_the_tsp_run_and_the_baselines_counts(tmp_path, capsys):
    from mi_tspenv.cli.flicker import main

    rows = {}
    for extra in ([], ["--tsp-params", "n_superpixels=40"]):
        out = tmp_path / str(len(extra))
        assert main(["--cases", "flame", "--runs", "tsp,q2tree", "--env-res", "64x32",
                     "--out", str(out), "--quiet", *extra]) == 0
        lines = (out / "flicker.csv").read_text().splitlines()
        cols = lines[0].split(",")
        rows[len(extra)] = [dict(zip(cols, line.split(","), strict=True)) for line in lines[1:]]
        if extra:
            md = (out / "FLICKER.md").read_text()
            assert "--tsp-params n_superpixels=40" in md
            assert "default sampler (every measured flicker remedy on; here with " \
                   "`n_superpixels=40`)" in md
    for run in ("tsp", "q2tree"):
        counts = [[r["n"] for r in rows[k] if r["run"] == run] for k in (0, 2)]
        assert counts[0] != counts[1]  # fewer superpixels: fewer lights, for q2tree too
    tsp_n = [r["n"] for r in rows[2] if r["run"] == "tsp"]
    assert [r["n"] for r in rows[2] if r["run"] == "q2tree"] == tsp_n
    assert main(["--tsp-params", "n_superpixels=-1", "--out", str(tmp_path)]) == 2
    assert "--tsp-params" in capsys.readouterr().err


def test_cli_rejects_an_unknown_light_model(capsys):
    from mi_tspenv.cli.flicker import main

    assert main(["--light-models", "point,disc", "--out", "/nonexistent"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--light-models" in err[0] and "disc" in err[0]


def test_direction_window_is_resolution_independent():
    """The window's radius, its least stratum and its flow threshold are in pixels of a
    ``WINDOW_ROWS``-row map, so the same turning map at 64, 128 and 256 rows (the last sampled
    at the 128-row working resolution) gets a window of the same angle and the same gate: shut
    at 0.4 degrees a frame (0.14 pixels at 64 rows, where the coherence study chose 0.2; in
    each map's own pixels the gate opened at 128 and 256 rows), fully open at 2 degrees."""
    from mi_tspenv.tsp.sampler import TSPSampler, window_in_pixels
    from mi_tspenv.tsp.strata import WINDOW_ROWS, StrataParams

    v = {"direction_window": 2, "direction_window_min": 1.0, "direction_window_flow": 0.2}
    params = StrataParams(**v)
    assert window_in_pixels(params, WINDOW_ROWS) == (2, 25.0)
    for rows in (32, 64, 128, 256):
        radius, least = window_in_pixels(params, rows)
        assert radius * 180.0 / rows == 2 * 180.0 / WINDOW_ROWS  # the same angle
        assert least * (180.0 / rows) ** 2 == pytest.approx(25 * (180.0 / WINDOW_ROWS) ** 2)
    for rows in (64, 128, 256):
        hall = real_map("hall.hdr", (2 * rows, rows))
        for degrees, gain in ((0.4, 0.0), (2.0, 1.0)):
            frames = [turned(hall, degrees * t) for t in range(4)]
            window, plain = TSPSampler(**v), TSPSampler(direction_window=0)
            for t, frame in enumerate(frames):
                on, off = window.step(frame), plain.step(frame)
                assert on.stats["window_gain"] == (0.0 if t == 0 else gain), (rows, degrees, t)
                assert "window_gain" not in off.stats
                same = np.array_equal(on.lights.directions, off.lights.directions)
                assert same == (t == 0 or gain == 0.0), (rows, degrees, t)
                np.testing.assert_array_equal(on.lights.power, off.lights.power)


def _births_and_spread(frames: list[np.ndarray], params: SuperpixelParams) -> tuple[int, float]:
    """Births over the frames, and the superpixels' second moment of direction about their
    centre over their solid angle squared (about 1 / (2 pi) for a flat disc, more when
    elongated or ragged), averaged over the superpixels and the frames."""
    tsp = TemporalSuperpixels(params)
    births, spread = 0, []
    for f in frames:
        sp = tsp.step(f)
        births += sp.births
        spread.append(float(np.mean(_spreads(sp.labels))))
    return births, float(np.mean(spread))


def _spreads(labels: np.ndarray) -> np.ndarray:
    """Per superpixel of the ``(H, W)`` labels, its second moment of direction about its
    centre over its solid angle squared (see :func:`_births_and_spread`)."""
    h = labels.shape[0]
    x = pixel_directions(h).reshape(-1, 3)
    sa = flat_solid_angles(h)
    lab = labels.ravel()
    k = int(lab.max()) + 1
    w = np.bincount(lab, sa, k)
    centre = np.stack([np.bincount(lab, sa * x[:, i], k) for i in range(3)], 1) / w[:, None]
    moment = np.bincount(lab, sa * ((x - centre[lab]) ** 2).sum(axis=1), k)
    return moment / w**2


def test_compactness_rounds_the_superpixels_and_moves_the_contrast_threshold():
    """A higher compactness gives rounder superpixels; hysteresis_contrast divides by m^2, so
    scaled by (0.5 / m)^2 it keeps the births where they were, and unscaled (16 times the
    threshold at m = 2) tracked boundaries lag the content and the births multiply."""
    assert SuperpixelParams().compactness == 0.5
    seq = mi_tspenv.load_sequence("room", resolution=(128, 64), n_frames=12)
    frames = [np.asarray(seq[t], dtype=np.float32) for t in range(12)]
    flat = SuperpixelParams(smooth_compactness=None)  # one compactness everywhere
    births, spread = _births_and_spread(frames, flat)
    scaled, scaled_spread = _births_and_spread(
        frames, replace(flat, compactness=2.0, hysteresis_contrast=10.0 * 0.25**2))
    unscaled, _ = _births_and_spread(frames, replace(flat, compactness=2.0))
    # measured: spread 0.1785 -> 0.1689; births 6 (m 0.5), 6 (scaled), 61 (unscaled)
    assert scaled_spread < 0.97 * spread
    assert scaled <= births + 3
    assert unscaled > 4 * max(scaled, 1)


def _striped_and_disc(h: int) -> tuple[np.ndarray, np.ndarray, int]:
    """A ``(h, 2h, 3)`` frame: faint stripes (1 and 1.6, 3 columns wide) on the left half of
    the sphere, a bright disc on the right; also the striped columns (bool, ``(2h,)``) and the
    flat index of the disc's brightest pixel."""
    frame = disc_frame(h, [(0.75, 0.4, 0.06, 300.0)], background=1.0, sky=1.0)
    col = np.arange(2 * h)
    striped = col < h
    frame[:, striped] *= np.where((col[striped] // 3) % 2 == 0, 1.0, 1.6)[None, :, None]
    return frame, striped, int(np.argmax(frame.sum(axis=2)))


def test_smooth_compactness_rounds_the_superpixels_where_the_map_is_smooth_only():
    """smooth_compactness with smooth_rule ``span``: a superpixel whose log intensity, with
    its neighbours', spans little is refined with the higher compactness: on a half of the
    sphere of faint stripes (1 and 1.6, 3 columns wide) the superpixels no longer follow the
    stripes, while the superpixel of a bright disc on the other half, and its weight, are those
    of ``compactness``."""
    h = 64
    frame, striped, bright = _striped_and_disc(h)
    on_params = SuperpixelParams(smooth_compactness=2.0, smooth_rule="span")
    labels = {}
    for name, params in (("off", SuperpixelParams(smooth_compactness=None)),
                         ("on", on_params)):
        labels[name] = TemporalSuperpixels(params).step(frame).labels
    lab = labels["on"].ravel().astype(np.int64)
    in_stripes = np.bincount(lab, np.tile(striped, h)) == np.bincount(lab)
    lum = luminance(frame)
    q = log_level(lum.ravel(), float(lum.mean()))
    weights = TemporalSuperpixels(on_params)._colour_weights(lab, q, h, int(lab.max()) + 1)
    assert weights[lab[bright]] == 1.0 / 0.5**2  # a lamp: compactness' colour weight
    assert (weights[in_stripes] > 1.0 / 2.0**2).all()  # the stripes span a little
    # measured: the stripes' superpixels' spread 0.1912 -> 0.1634 (flat ones 0.1632 / 0.1634)
    off = _spreads(labels["off"])
    on = _spreads(labels["on"])
    lab_off = labels["off"].ravel()
    off_stripes = np.bincount(lab_off, np.tile(striped, h)) == np.bincount(lab_off)
    assert on[in_stripes].mean() < 0.9 * off[off_stripes].mean()
    np.testing.assert_array_equal(labels["on"].ravel() == lab[bright],
                                  lab_off == lab_off[bright])


def test_smooth_rule_keeps_compactness_at_a_lamp_and_rounds_the_rest():
    """smooth_rule ``bright`` (at ``smooth_level`` 2 here): the superpixel of a
    bright disc keeps ``compactness``'s colour weight, while the superpixels of faint stripes
    elsewhere (``span`` gives them a weight between the two: they span 0.23 of log intensity)
    get about ``smooth_compactness``'s and round; with ``smooth_neighbours`` the disc's
    neighbours take its weight too, and the disc's superpixel is exactly the one of the switch
    off."""
    for rule in ("lamp", "importance"):
        with pytest.raises(ValueError, match="smooth_rule"):
            SuperpixelParams(smooth_rule=rule)
    h = 64
    frame, striped, bright = _striped_and_disc(h)
    lum = luminance(frame)
    q = log_level(lum.ravel(), float(lum.mean()))
    on = SuperpixelParams(smooth_compactness=2.0, smooth_rule="bright", smooth_level=2.0,
                          smooth_neighbours=False)
    nb = replace(on, smooth_neighbours=True)
    off = SuperpixelParams(smooth_compactness=None)
    labels = {name: TemporalSuperpixels(params).step(frame).labels for name, params in
              (("off", off), ("on", on), ("nb", nb))}
    weights = {}
    for name, params in (("on", on), ("nb", nb)):
        lab = labels["on"].ravel().astype(np.int64)
        weights[name] = TemporalSuperpixels(params)._colour_weights(lab, q, h, int(lab.max()) + 1)
    lab = labels["on"].ravel().astype(np.int64)
    k = int(lab.max()) + 1
    in_stripes = np.bincount(lab, np.tile(striped, h), k) == np.bincount(lab, minlength=k)
    lamp = lab[bright]
    assert weights["on"][lamp] == 1.0 / 0.5**2
    # measured: stripes 0.25; span's rule gives them 1.10
    assert weights["on"][in_stripes].max() < 0.5
    pairs = label_adjacency(labels["on"])
    around = np.setdiff1d(pairs[(pairs == lamp).any(axis=1)].ravel(), [lamp])
    assert around.size and (weights["on"][around] < 1.0 / 0.5**2).any()
    np.testing.assert_array_equal(weights["nb"][around], 1.0 / 0.5**2)
    # the stripes' superpixels round (measured: spread 0.1912 -> 0.1633)
    lab_off = labels["off"].ravel()
    off_stripes = np.bincount(lab_off, np.tile(striped, h)) == np.bincount(lab_off)
    on_spread = _spreads(labels["on"])[in_stripes].mean()
    assert on_spread < 0.9 * _spreads(labels["off"])[off_stripes].mean()
    # the lamp's superpixel: with its neighbours at compactness too, the one of the switch off;
    # without, they weigh colour 16 times less and take some of its edge pixels (measured: 4)
    lamp_off = lab_off == lab_off[bright]
    lab_nb = labels["nb"].ravel()
    np.testing.assert_array_equal(lab_nb == lab_nb[bright], lamp_off)
    lamp_on = labels["on"].ravel() == lamp
    assert not (lamp_on & ~lamp_off).any() and lamp_on.sum() >= lamp_off.sum() - 8


def test_default_rounds_the_dim_superpixels_and_keeps_the_lamps():
    """The defaults (smooth_compactness 2, smooth_rule ``bright`` at level 1 with
    smooth_neighbours): the bright disc's superpixel and its neighbours keep ``compactness``'s
    colour weight, and the disc's superpixel is exactly the one of a single compactness; the
    faint stripes (``q`` 0.55 and 0.78: above half the level) get a weight between the two and
    round."""
    d = SuperpixelParams()
    assert (d.smooth_compactness, d.smooth_rule, d.smooth_level, d.smooth_neighbours) == (
        2.0, "bright", 1.0, True)
    h = 64
    frame, striped, bright = _striped_and_disc(h)
    lum = luminance(frame)
    q = log_level(lum.ravel(), float(lum.mean()))
    sp = TemporalSuperpixels(d)
    lab = sp.step(frame).labels.ravel().astype(np.int64)
    k = int(lab.max()) + 1
    weights = sp._colour_weights(lab, q, h, k)
    lamp = lab[bright]
    pairs = label_adjacency(lab.reshape(h, 2 * h))
    around = np.setdiff1d(pairs[(pairs == lamp).any(axis=1)].ravel(), [lamp])
    assert around.size
    np.testing.assert_array_equal(weights[np.append(around, lamp)], 1.0 / 0.5**2)
    in_stripes = np.bincount(lab, np.tile(striped, h), k) == np.bincount(lab, minlength=k)
    # measured: 2.318 (t = 2 * 0.776 - 1 on the brighter stripes)
    assert (weights[in_stripes] > 1.0 / 2.0**2).all()
    assert (weights[in_stripes] < 1.0 / 0.5**2).all()
    off = TemporalSuperpixels(SuperpixelParams(smooth_compactness=None)).step(frame).labels
    lab_off = off.ravel()
    off_stripes = np.bincount(lab_off, np.tile(striped, h)) == np.bincount(lab_off)
    # measured: the stripes' superpixels' spread 0.1912 -> 0.1664
    assert (_spreads(lab.reshape(h, 2 * h))[in_stripes].mean()
            < 0.92 * _spreads(off)[off_stripes].mean())
    np.testing.assert_array_equal(lab == lamp, lab_off == lab_off[bright])
