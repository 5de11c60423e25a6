"""Tests of ``tsp``'s working resolution: the same strata and count at any stored resolution,
exact powers at the input resolution, and today's results at or below the working resolution."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from synthetic import disc_frame

import mi_tspenv
from mi_tspenv.sphere import direction_to_pixel, frame_power, pixel_solid_angles
from mi_tspenv.tsp.resolution import (
    ResolutionParams,
    full_resolution_lights,
    nearest_labels,
    strata_agreement,
    working_frame,
)


def run(frames, **params):
    sampler = mi_tspenv.OnlineSampler("tsp", **params)
    return sampler, [sampler.step(f) for f in frames]


def generated(name: str, height: int, n: int) -> list[np.ndarray]:
    seq = mi_tspenv.load_sequence(name, resolution=(2 * height, height), n_frames=120)
    return [seq[t] for t in range(n)]


def area(frame: np.ndarray, height: int) -> np.ndarray:
    return cv2.resize(frame, (2 * height, height), interpolation=cv2.INTER_AREA)


@pytest.mark.parametrize("height", [64, 128])
def test_at_or_below_the_working_resolution_results_are_unchanged(height):
    frames = generated("flame", height, 3)
    _, new = run(frames)
    _, old = run(frames, work_rows=None)
    for a, b in zip(new, old, strict=True):
        assert np.array_equal(a.labels, b.labels)
        for field in ("ids", "directions", "power", "solid_angle"):
            assert np.array_equal(getattr(a.lights, field), getattr(b.lights, field))


@pytest.fixture(scope="module")
def flame_512():
    frames = generated("flame", 256, 3)
    sampler, results = run(frames)
    return frames, sampler, results


def test_powers_are_exact_at_the_input_resolution(flame_512):
    frames, _, results = flame_512
    sa = pixel_solid_angles(256)
    for frame, res in zip(frames, results, strict=True):
        assert res.labels.shape == frame.shape[:2]
        n = len(res.lights)
        lab = res.labels.ravel()
        assert lab.min() == 0 and lab.max() == n - 1
        for c in range(3):
            expect = np.bincount(lab, (frame[..., c] * sa).ravel(), minlength=n)
            np.testing.assert_allclose(res.lights.power[:, c], expect, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(res.lights.total_power(), frame_power(frame), rtol=1e-9)
        np.testing.assert_allclose(res.lights.solid_angle,
                                   np.bincount(lab, sa.ravel(), minlength=n), rtol=1e-9)


def test_light_directions_lie_inside_their_strata_at_the_input_resolution(flame_512):
    _, _, results = flame_512
    for res in results:
        r, c = direction_to_pixel(res.lights.directions, res.labels.shape[0])
        assert np.array_equal(res.labels[r, c], np.arange(len(res.lights)))


def test_pictures_get_label_maps_of_the_input_resolution(flame_512):
    frames, sampler, _ = flame_512
    impl = sampler._impl
    assert impl.last_superpixels.labels.shape == frames[0].shape[:2]
    assert impl.last_strata.merged_labels.shape == frames[0].shape[:2]


def test_content_stored_at_several_resolutions_gets_the_same_strata():
    """One capture stored at 256x128 .. 1024x512 (area averages of the 1024x512 frames)."""
    master = generated("flame", 512, 2)
    runs = {h: run([f if h == 512 else area(f, h) for f in master])[1] for h in (128, 256, 512)}
    for t in range(2):
        ref = runs[256][t]
        for h in (128, 512):
            res = runs[h][t]
            assert abs(len(res.lights) - len(ref.lights)) <= 0.15 * len(ref.lights)
            assert strata_agreement(res.labels, ref.labels) >= 0.9


@pytest.mark.parametrize("name", ["flame", "sunsky"])
def test_generated_content_gets_the_same_light_count_at_every_resolution(name):
    heights = (128, 256, 512) if name == "sunsky" else (128, 256)
    counts = {h: [len(r.lights) for r in run(generated(name, h, 2))[1]] for h in heights}
    for h in heights:
        for a, b in zip(counts[h], counts[256], strict=True):
            assert abs(a - b) <= 0.15 * b, (h, counts)


def test_boundaries_follow_the_content_at_full_resolution():
    """A bright disc whose edge cuts through working pixels: deciding the boundary pixels at
    full resolution puts the disc's stratum closer to the true disc than nearest pixels do."""
    height = 512
    frame = disc_frame(height, [(0.3, 0.45, 0.13, 50.0)])
    small = working_frame(frame, ResolutionParams())
    labels = mi_tspenv.OnlineSampler("tsp", max_lights=1 << 30).step(small).labels
    ids = np.arange(labels.max() + 1)
    disc = frame[..., 0] > 1.0
    sa = pixel_solid_angles(height)
    errors = []
    for refine in (True, False):
        full, lights = full_resolution_lights(labels, ids, small, frame, refine)
        bright = np.isin(full, np.unique(full[disc]))
        # solid angle of the disc's strata outside the disc
        errors.append(float(sa[bright & ~disc].sum()))
        np.testing.assert_allclose(lights.total_power(), frame_power(frame), rtol=1e-9)
    refined, nearest = errors
    assert refined < 0.5 * nearest


def test_strata_agreement_of_resampled_label_maps():
    rng = np.random.default_rng(0)
    a = rng.integers(0, 5, (8, 16))
    assert strata_agreement(a, nearest_labels(a, 32)) == pytest.approx(1.0)
    b = a.copy()
    b[:4] = 7  # the top half one stratum
    assert strata_agreement(a, b) < 0.75


def test_bad_working_resolution_is_refused():
    with pytest.raises(ValueError, match="work_rows"):
        mi_tspenv.OnlineSampler("tsp", work_rows=0)


def test_resolution_study_reports_where_strata_differ_and_how_well_they_light(tmp_path):
    from mi_tspenv.studies import resolution_study

    res = resolution_study.study(("flame",), (32, 64), n_frames=2,
                                 variants={"work128": {}, "work16": {"work_rows": 16}},
                                 progress=lambda *_: None)
    assert res["ref_height"] == 64 and len(res["rows"]) == 2 * 2 * 2
    for r in res["rows"]:
        ref = r["resolution"][1] == 64
        for key in ("agreement", "merged_agreement", "sp_agreement"):
            assert len(r[key]) == 2 and all(0.0 < a <= 1.0 + 1e-12 for a in r[key])
            assert not ref or r[key] == pytest.approx([1.0, 1.0])
        assert all(0.0 < e < 0.1 for e in r["irradiance_error"])
        if ref:  # a frame against itself
            assert r["content_l1"] == [0.0, 0.0] and r["content_share"] == [0.0, 0.0]
    rows = {(r["mode"], r["variant"], r["resolution"][1]): r for r in res["rows"]}
    for mode in ("generated", "stored"):  # 7 lights light worse than 50
        fine, coarse = rows[(mode, "work128", 64)], rows[(mode, "work16", 64)]
        assert max(coarse["counts"]) < min(fine["counts"])
        assert min(coarse["irradiance_error"]) > max(fine["irradiance_error"])
    # stored: area averages of the same frames agree to rounding; generated: each grid sees
    # the procedural scene differently
    assert max(rows[("stored", "work128", 32)]["content_l1"]) < 1e-6
    assert min(rows[("generated", "work128", 32)]["content_l1"]) > 1e-4
    resolution_study.write(res, tmp_path, "cmd")
    md = (tmp_path / "RESOLUTION.md").read_text()
    assert ("| strata agree | merged agree | superpixels agree | content | irradiance | power |"
            in md)
    assert md.count("| flame |") == 8


def test_content_difference_weighs_by_solid_angle_and_compares_at_a_common_resolution():
    from mi_tspenv.sphere import pixel_solid_angles
    from mi_tspenv.studies.resolution_study import content_difference

    ref = np.ones((16, 32, 3))
    assert content_difference(ref, ref, 8) == (0.0, 0.0)
    # the same constant at twice the resolution is the same content
    assert content_difference(np.ones((32, 64, 3)), ref, 8) == pytest.approx((0.0, 0.0))
    # 10 % brighter on the top quarter of the rows: weighted by those rows' solid angle
    frame = ref.copy()
    frame[:4] *= 1.1
    w = pixel_solid_angles(8)
    top = w[:2].sum() / w.sum()
    l1, share = content_difference(frame, ref, 8)
    assert l1 == pytest.approx(0.1 * top) and share == pytest.approx(top)
    assert top < 0.25  # rows near the pole hold less than their share of the pixels
