"""Tests of ``tsp``'s target error: as few lights as keep the irradiance error below it."""

from __future__ import annotations

import numpy as np
import pytest

import mi_tspenv
from mi_tspenv.sphere import LUMINANCE, frame_power, pixel_directions, pixel_solid_angles
from mi_tspenv.tsp.superpixels import fibonacci_directions

NORMALS = fibonacci_directions(200)  # not the sampler's 256: an independent measure


def irradiance_error(frame: np.ndarray, lights) -> float:
    """Relative irradiance error of a light set against every pixel of the frame."""
    h = frame.shape[0]
    y = (frame.reshape(-1, 3) @ LUMINANCE) * pixel_solid_angles(h).ravel()
    ref = np.maximum(NORMALS @ pixel_directions(h).reshape(-1, 3).T, 0.0) @ y
    e = np.maximum(NORMALS @ lights.directions.T, 0.0) @ (lights.power @ LUMINANCE)
    return float(np.linalg.norm(e - ref) / np.linalg.norm(ref))


@pytest.fixture(scope="module")
def frames():
    seq = mi_tspenv.load_sequence("flame", resolution=(256, 128), n_frames=120)
    return [seq[t] for t in range(4)]


def run(frames, **params):
    sampler = mi_tspenv.OnlineSampler("tsp", **params)
    return [sampler.step(f) for f in frames]


@pytest.fixture(scope="module")
def runs(frames):
    return {t: run(frames, target_error=t) for t in (None, 0.003, 0.01, 0.05)}


def test_the_lights_meet_the_target(frames, runs):
    for target in (0.003, 0.01, 0.05):
        for frame, res in zip(frames, runs[target], strict=True):
            assert res.stats["irradiance_error"] <= target
            # measured independently, from every pixel, with the lights actually made
            assert irradiance_error(frame, res.lights) <= 1.25 * target


def test_a_larger_target_needs_fewer_lights(runs):
    counts = {t: np.median([len(r.lights) for r in runs[t]]) for t in runs}
    assert counts[None] > counts[0.003] > counts[0.01] > counts[0.05] >= 1


def test_powers_stay_exact_and_strata_cover_the_sphere(frames, runs):
    for frame, res in zip(frames, runs[0.01], strict=True):
        np.testing.assert_allclose(res.lights.total_power(), frame_power(frame), rtol=1e-9)
        n = len(res.lights)
        assert np.bincount(res.labels.ravel(), minlength=n).min() > 0
        assert res.labels.max() == n - 1
        assert np.unique(res.lights.ids).size == n


def test_merged_lights_keep_their_ids(runs):
    res = runs[0.01]
    kept = [np.isin(a.lights.ids, b.lights.ids).mean() for a, b in zip(res[1:], res[:-1],
                                                                       strict=True)]
    assert np.mean(kept) >= 0.8


def test_a_target_below_the_strata_error_splits_them(frames, runs):
    """Below the merge-and-split's own error the strata are split until the target is met:
    more lights than without a target, the error at or below it (also measured from every
    pixel), powers exact, ids unique and mostly kept from frame to frame."""
    before = [r.stats for r in run(frames, target_error=1.0)]  # nothing to merge or split
    target = 0.6 * max(s["irradiance_error_before"] for s in before)
    res = run(frames, target_error=target)
    for frame, r, plain in zip(frames, res, runs[None], strict=True):
        assert r.stats["target_splits"] > 0 and r.stats["target_merges"] == 0
        assert len(r.lights) > len(plain.lights)
        assert r.stats["irradiance_error"] <= target
        assert irradiance_error(frame, r.lights) <= 1.25 * target
        assert irradiance_error(frame, r.lights) < irradiance_error(frame, plain.lights)
        np.testing.assert_allclose(r.lights.total_power(), frame_power(frame), rtol=1e-9)
        n = len(r.lights)
        assert np.bincount(r.labels.ravel(), minlength=n).min() > 0
        assert np.unique(r.lights.ids).size == n
    kept = [np.isin(a.lights.ids, b.lights.ids).mean() for a, b in zip(res[1:], res[:-1],
                                                                       strict=True)]
    assert np.mean(kept) >= 0.75


def test_an_unreachable_target_splits_up_to_the_limit(frames, runs):
    from mi_tspenv.tsp.target import SPLIT_LIMIT

    res = run(frames[:1], target_error=1e-7)[0]
    k = res.stats["n_strata_before_target"]
    assert k == len(runs[None][0].lights)
    assert k < len(res.lights) <= SPLIT_LIMIT * k
    assert res.stats["irradiance_error"] < 0.5 * res.stats["irradiance_error_before"]
    capped = run(frames[:1], target_error=1e-7, max_lights=k + 10)[0]
    assert len(capped.lights) <= k + 10


def test_the_target_works_above_the_working_resolution():
    seq = mi_tspenv.load_sequence("sunsky", resolution=(512, 256), n_frames=120)
    frame = seq[40]
    res = run([frame], target_error=0.01)[0]
    assert res.labels.shape == frame.shape[:2]
    assert irradiance_error(frame, res.lights) <= 0.0125
    np.testing.assert_allclose(res.lights.total_power(), frame_power(frame), rtol=1e-9)


def test_bad_target_is_refused():
    with pytest.raises(ValueError, match="target_error"):
        mi_tspenv.OnlineSampler("tsp", target_error=0.0)


def test_target_study_reports_both_directions(tmp_path):
    from mi_tspenv.studies import target_study

    res = target_study.study(("flame",), (64, 32), n_frames=2, targets=(1e-4, 0.05),
                             progress=lambda *_: None)
    rows = {r["target"]: r for r in res["rows"]}
    assert rows[1e-4]["splits_median"] > 0 and rows[0.05]["splits_median"] == 0
    assert rows[1e-4]["lights_median"] > rows[None]["lights_median"] > rows[0.05]["lights_median"]
    assert rows[0.05]["met"] == 1.0
    target_study.write(res, tmp_path, "cmd")
    md = (tmp_path / "TARGET.md").read_text()
    assert md.count("| flame |") == 3 and "| met | floor | splits |" in md
    assert len((tmp_path / "target_study.csv").read_text().splitlines()) == 4


def test_the_reference_irradiance_follows_a_small_sun_within_its_cells():
    """A small bright sun off the cell centres of a 512-row frame: the reference from cells at
    128 rows (each cell's power at its mean direction) matches the irradiance of every pixel;
    cells at their centres (the frame's area average) miss it by the sun's offset."""
    import cv2
    from synthetic import disc_frame

    from mi_tspenv.tsp.target import reference_irradiance

    frame = disc_frame(512, [(0.3071, 0.2113, 0.004, 5e4)])
    normals = fibonacci_directions(256)  # the reference's normals, computed from every pixel
    y = (frame.reshape(-1, 3) @ LUMINANCE) * pixel_solid_angles(512).ravel()
    exact = np.maximum(normals @ pixel_directions(512).reshape(-1, 3).T, 0.0) @ y

    def rel(e):
        return np.linalg.norm(e - exact) / np.linalg.norm(exact)

    assert rel(reference_irradiance(frame, 256, rows=128)) < 5e-5
    small = cv2.resize(frame, (256, 128), interpolation=cv2.INTER_AREA)
    centres = (np.maximum(normals @ pixel_directions(128).reshape(-1, 3).T, 0.0)
               @ ((small.reshape(-1, 3) @ LUMINANCE) * pixel_solid_angles(128).ravel()))
    assert rel(centres) > 2e-3


def test_a_target_below_the_floor_stops_splitting_there_and_says_so(frames, runs, caplog,
                                                                   monkeypatch):
    """Far below what splitting reaches, the splits stop where the error stops falling: about
    the error of splitting to the limit, with fewer lights; stats and one warning say so."""
    import logging

    import mi_tspenv.tsp.target as target

    with caplog.at_level(logging.WARNING, logger="mi_tspenv.tsp.target"):
        res = run(frames[:3], target_error=1e-7)
    assert [r.levelname for r in caplog.records] == ["WARNING"]
    assert "below the error's floor" in caplog.records[0].getMessage()
    monkeypatch.setattr(target, "FLOOR_GAIN", -np.inf)  # no floor: split to the limit
    limit = run(frames[:3], target_error=1e-7)
    for r, lim, plain in zip(res, limit, runs[None][:3], strict=True):
        assert r.stats["target_floor"] and not lim.stats["target_floor"]
        assert len(plain.lights) < len(r.lights) < 0.8 * len(lim.lights)
        assert r.stats["irradiance_error"] <= 1.05 * lim.stats["irradiance_error"]
        assert r.stats["irradiance_error"] < 0.5 * r.stats["irradiance_error_before"]
    for r in runs[0.003] + runs[0.01]:
        assert not r.stats["target_floor"]


def test_a_small_target_on_a_sunny_sky_is_met_with_few_lights():
    """sunsky at 512x256 (above the working resolution): 0.2 % is met with fewer lights than
    the merge-and-split's own (measured from every pixel); the reference at the working
    resolution put its floor at 0.4-0.6 % before each cell's power was placed at its mean
    direction, and such a target split to the limit."""
    seq = mi_tspenv.load_sequence("sunsky", resolution=(512, 256), n_frames=120)
    frame = seq[40]
    plain, res = (run([frame], target_error=t)[0] for t in (None, 0.002))
    assert res.stats["target_merges"] > 0 and not res.stats["target_floor"]
    assert len(res.lights) < len(plain.lights)
    assert irradiance_error(frame, res.lights) <= 1.25 * 0.002
