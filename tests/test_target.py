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


def test_strata_already_above_the_target_are_left_alone(frames, runs):
    res = run(frames[:1], target_error=1e-7)[0]
    assert len(res.lights) == len(runs[None][0].lights)
    assert res.stats["target_merges"] == 0
    assert res.stats["irradiance_error"] > 1e-7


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
