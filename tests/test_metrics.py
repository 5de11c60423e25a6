"""Tests of mi_tspenv.metrics against hand-computed values on tiny arrays."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mi_tspenv import metrics
from mi_tspenv.sphere import LUMINANCE

# PU21 banding_glare, typed in again from gfxdisp/pu21 matlab/pu21_encoder.m, so that a typo in
# the module's constants shows up here.
P = (
    0.353487901,
    0.3734658629,
    8.277049286e-05,
    0.9062562627,
    0.09150303166,
    0.9099517204,
    596.3148142,
)


def pu_scalar(y: float) -> float:
    """PU21 of one luminance in cd/m^2, written out from the published formula."""
    y = min(max(y, 0.005), 10000.0)
    return P[6] * (((P[0] + P[1] * y ** P[3]) / (1.0 + P[2] * y ** P[3])) ** P[4] - P[5])


def grey(values: list[list[float]]) -> np.ndarray:
    """An (H, W, 3) image with equal channels: its luminance is the value (weights sum to 1)."""
    a = np.asarray(values, dtype=np.float64)
    return np.repeat(a[:, :, None], 3, axis=2)


def ssim_constant(a: float, b: float, data_range: float) -> float:
    """SSIM of two constant images: only the luminance term remains."""
    c1 = (0.01 * data_range) ** 2
    return (2 * a * b + c1) / (a * a + b * b + c1)


def srgb(x: float) -> float:
    x = min(max(x, 0.0), 1.0)
    return 12.92 * x if x <= 0.0031308 else 1.055 * x ** (1 / 2.4) - 0.055


def test_luminance_weights_sum_to_one() -> None:
    assert math.isclose(float(LUMINANCE.sum()), 1.0, rel_tol=0, abs_tol=1e-12)


# ---------------------------------------------------------------------------------------- RMSE


def test_rmse_by_hand() -> None:
    ref = np.zeros((2, 2, 3))
    img = np.zeros((2, 2, 3))
    img[0, 0, 0] = 3.0
    img[1, 1, 2] = 4.0
    # 12 values, squared errors 9 + 16 = 25: sqrt(25 / 12)
    assert metrics.rmse(img, ref) == pytest.approx(math.sqrt(25.0 / 12.0), rel=1e-12)
    assert metrics.rmse([[1.0, 2.0], [3.0, 4.0]], [[2.0, 2.0], [3.0, 6.0]]) == pytest.approx(
        math.sqrt((1 + 4) / 4), rel=1e-12
    )


def test_rmse_identical_is_zero() -> None:
    img = np.random.default_rng(1).random((4, 8, 3)) * 10
    assert metrics.rmse(img, img.copy()) == 0.0


# ---------------------------------------------------------------------------------------- SSIM


def test_ssim_constant_images_by_hand() -> None:
    a, b = 0.2, 0.6
    got = metrics.ssim(np.full((12, 12, 3), a), np.full((12, 12, 3), b))
    assert got == pytest.approx(ssim_constant(srgb(a), srgb(b), 1.0), rel=1e-9)
    smap = metrics.ssim_map(np.full((12, 12, 3), a), np.full((12, 12, 3), b))
    assert smap.shape == (12, 12)
    np.testing.assert_allclose(smap, ssim_constant(srgb(a), srgb(b), 1.0), rtol=1e-9)


def test_ssim_tonemap_clips_and_exposure() -> None:
    # Above 1 both saturate to white under the fixed operator: identical.
    assert metrics.ssim(np.full((11, 11), 2.0), np.full((11, 11), 3.0)) == pytest.approx(1.0)
    # exposure 0.25 brings them to 0.5 and 0.75.
    got = metrics.ssim(np.full((11, 11), 2.0), np.full((11, 11), 3.0), exposure=0.25)
    assert got == pytest.approx(ssim_constant(srgb(0.5), srgb(0.75), 1.0), rel=1e-9)


def test_ssim_identical_is_one_and_map_mean() -> None:
    rng = np.random.default_rng(2)
    ref = rng.random((16, 24, 3))
    assert metrics.ssim(ref, ref.copy()) == pytest.approx(1.0, abs=1e-12)
    img = np.clip(ref + 0.1 * rng.standard_normal(ref.shape), 0, None)
    smap = metrics.ssim_map(img, ref)
    assert smap.shape == (16, 24)
    assert metrics.ssim(img, ref) == pytest.approx(smap[5:-5, 5:-5].mean(), rel=1e-12)


def test_ssim_too_small_raises() -> None:
    with pytest.raises(ValueError, match="11x11"):
        metrics.ssim(np.zeros((2, 2, 3)), np.zeros((2, 2, 3)))


# ---------------------------------------------------------------------------------------- PU21


def test_pu21_encode_published_formula() -> None:
    ys = [0.005, 0.01, 0.1, 1.0, 10.0, 100.0, 1000.0, 10000.0]
    got = metrics.pu21_encode(np.array(ys))
    np.testing.assert_allclose(got, [pu_scalar(y) for y in ys], rtol=1e-12, atol=1e-9)
    # At Y = 1, Y**p4 = 1: V = p7 * (((p1 + p2) / (1 + p3)) ** p5 - p6), about 36.54.
    v1 = P[6] * (((P[0] + P[1]) / (1 + P[2])) ** P[4] - P[5])
    assert float(metrics.pu21_encode(1.0)) == pytest.approx(v1, rel=1e-12)
    assert v1 == pytest.approx(36.5439, abs=1e-3)
    # Landmarks: ~0 at the bottom of the range, ~256 at 100 cd/m^2 (SDR white), ~595 at the top.
    assert abs(float(metrics.pu21_encode(0.005))) < 1e-6
    assert float(metrics.pu21_encode(100.0)) == pytest.approx(256.38, abs=0.01)
    assert float(metrics.pu21_encode(10000.0)) == pytest.approx(595.39, abs=0.01)
    # Clipping to [0.005, 10000].
    assert float(metrics.pu21_encode(0.0)) == float(metrics.pu21_encode(0.005))
    assert float(metrics.pu21_encode(1e6)) == float(metrics.pu21_encode(10000.0))
    assert np.all(np.diff(got) > 0)


def test_pu21_decode_inverts_encode() -> None:
    ys = np.geomspace(0.005, 10000.0, 25)
    np.testing.assert_allclose(metrics.pu21_decode(metrics.pu21_encode(ys)), ys, rtol=1e-9)


def test_pu_psnr_by_hand() -> None:
    ref = grey([[0.1, 0.2], [0.5, 1.0]])
    img = grey([[0.1, 0.25], [0.5, 0.8]])
    # reference_white 1 -> scale 1000: cd/m^2 = 1000 * value, clipped to [0.005, 1000]
    pr = [pu_scalar(1000 * v) for v in (0.1, 0.2, 0.5, 1.0)]
    pi = [pu_scalar(1000 * v) for v in (0.1, 0.25, 0.5, 0.8)]
    mse = sum((a - b) ** 2 for a, b in zip(pi, pr, strict=True)) / 4
    expected = 10 * math.log10(256.0**2 / mse)
    got = metrics.pu_psnr(img, ref, peak=1000.0, reference_white=1.0)
    assert got == pytest.approx(expected, rel=1e-10)


def test_pu_psnr_clips_to_peak_and_black() -> None:
    # Both above the display peak, or both below 0.005 cd/m^2: indistinguishable.
    assert metrics.pu_psnr(grey([[2.0]]), grey([[3.0]]), reference_white=1.0) == math.inf
    assert metrics.pu_psnr(grey([[0.0]]), grey([[1e-9]]), reference_white=1.0) == math.inf


def test_pu_psnr_default_reference_white_is_p99() -> None:
    rng = np.random.default_rng(3)
    ref = rng.random((8, 8, 3)) * 5
    img = ref * 1.1
    white = float(np.percentile(ref @ LUMINANCE, 99.0))
    assert metrics.pu_psnr(img, ref) == pytest.approx(
        metrics.pu_psnr(img, ref, reference_white=white), rel=1e-12
    )
    # Scale invariance: the convention is relative to the reference.
    assert metrics.pu_psnr(3 * img, 3 * ref) == pytest.approx(metrics.pu_psnr(img, ref))
    # A black reference does not divide by zero.
    assert metrics.pu_psnr(np.zeros((2, 2)), np.zeros((2, 2))) == math.inf


def test_pu_identical_images() -> None:
    ref = np.random.default_rng(4).random((16, 16, 3))
    assert metrics.pu_psnr(ref, ref.copy()) == math.inf
    assert metrics.pu_ssim(ref, ref.copy()) == pytest.approx(1.0, abs=1e-12)


def test_pu_ssim_constant_by_hand() -> None:
    img = np.full((11, 11), 0.01)
    ref = np.full((11, 11), 0.5)
    a, b = pu_scalar(0.01 * 1000), pu_scalar(0.5 * 1000)
    got = metrics.pu_ssim(img, ref, peak=1000.0, reference_white=1.0)
    assert got == pytest.approx(ssim_constant(a, b, 256.0), rel=1e-9)


def test_pu_bad_parameters() -> None:
    img = np.ones((2, 2))
    with pytest.raises(ValueError, match="peak"):
        metrics.pu_psnr(img, img, peak=0.0)
    with pytest.raises(ValueError, match="reference_white"):
        metrics.pu_psnr(img, img, reference_white=-1.0)


# ------------------------------------------------------------------------------- monotonicity


@pytest.mark.parametrize("metric", ["ssim", "pu_psnr", "pu_ssim"])
def test_more_noise_scores_lower(metric: str) -> None:
    rng = np.random.default_rng(5)
    ref = 0.1 + 0.8 * rng.random((32, 32, 3))
    noise = rng.standard_normal(ref.shape)
    fn = getattr(metrics, metric)
    scores = [fn(np.clip(ref + s * noise * ref, 0, None), ref) for s in (0.02, 0.1, 0.3)]
    assert scores[0] > scores[1] > scores[2]


def test_more_noise_higher_rmse() -> None:
    rng = np.random.default_rng(6)
    ref = rng.random((8, 8, 3))
    noise = rng.standard_normal(ref.shape)
    assert metrics.rmse(ref + 0.01 * noise, ref) < metrics.rmse(ref + 0.1 * noise, ref)


# ------------------------------------------------------------------------------- Eq. 9, E(t)


def test_temporal_inconsistency_by_hand() -> None:
    # 2x2 luminance frames, T = 3.
    x = [[[1, 2], [3, 4]], [[2, 2], [3, 6]], [[2, 5], [1, 6]]]
    xr = [[[1, 2], [3, 4]], [[1, 2], [3, 5]], [[1, 3], [3, 5]]]
    # t = 1: dX = [1,0,0,2], dX^ = [0,0,0,1], |dX - dX^| = [1,0,0,1];
    #        w = |X(1) - X^(1)| + 1 = [2,1,1,2]  -> (2 + 0 + 0 + 2) / 4 = 1.0
    # t = 2: dX = [0,3,-2,0], dX^ = [0,1,0,0], |.| = [0,2,2,0];
    #        w = |[2,5,1,6] - [1,3,3,5]| + 1 = [2,3,3,2]  -> (0 + 6 + 6 + 0) / 4 = 3.0
    e = metrics.temporal_inconsistency(np.array(x, float), np.array(xr, float))
    assert e.shape == (2,)
    np.testing.assert_allclose(e, [1.0, 3.0], rtol=1e-12)
    # Same values as RGB frames with equal channels (luminance = value), as lists.
    e_rgb = metrics.temporal_inconsistency([grey(f) for f in x], [grey(f) for f in xr])
    np.testing.assert_allclose(e_rgb, [1.0, 3.0], rtol=1e-12)


def test_temporal_inconsistency_uses_rec709_luminance() -> None:
    red = np.zeros((1, 1, 3))
    red[..., 0] = 1.0
    frames = [np.zeros((1, 1, 3)), red]
    refs = [np.zeros((1, 1, 3)), np.zeros((1, 1, 3))]
    # dX = 0.212671, dX^ = 0, w = 0.212671 + 1
    y = LUMINANCE[0]
    np.testing.assert_allclose(metrics.temporal_inconsistency(frames, refs), [(y + 1) * y])


def test_temporal_inconsistency_weight_matters() -> None:
    # Both sequences have the same temporal differences (dX = 1, dX^ = 0), but the second one is
    # further from the ground truth, so its weight and E are larger: 2 vs 4 (unweighted: 1, 1).
    refs = [np.zeros((2, 2)), np.zeros((2, 2))]
    near = [np.zeros((2, 2)), np.ones((2, 2))]
    far = [np.full((2, 2), 2.0), np.full((2, 2), 3.0)]
    np.testing.assert_allclose(metrics.temporal_inconsistency(near, refs), [2.0])
    np.testing.assert_allclose(metrics.temporal_inconsistency(far, refs), [4.0])


def test_temporal_inconsistency_identical_is_zero() -> None:
    seq = np.random.default_rng(7).random((4, 3, 6, 3))
    np.testing.assert_array_equal(metrics.temporal_inconsistency(seq, seq.copy()), np.zeros(3))


def test_temporal_inconsistency_bad_input() -> None:
    a = [np.zeros((2, 2)), np.zeros((2, 2))]
    with pytest.raises(ValueError, match="ref_frames"):
        metrics.temporal_inconsistency(a, a + [np.zeros((2, 2))])
    with pytest.raises(ValueError, match="ref_frames"):
        metrics.temporal_inconsistency(a, [np.zeros((2, 3)), np.zeros((2, 3))])
    with pytest.raises(ValueError, match=r"frames\[1\]"):
        metrics.temporal_inconsistency([np.zeros((2, 2)), np.zeros((3, 2))], a)
    with pytest.raises(ValueError, match="at least 2"):
        metrics.temporal_inconsistency(a[:1], a[:1])
    with pytest.raises(ValueError, match="NaN"):
        metrics.temporal_inconsistency(a, [np.zeros((2, 2)), np.full((2, 2), np.nan)])


# -------------------------------------------------------------------------------- validation


@pytest.mark.parametrize("metric", ["rmse", "ssim", "ssim_map", "pu_psnr", "pu_ssim"])
def test_shape_mismatch_raises(metric: str) -> None:
    fn = getattr(metrics, metric)
    with pytest.raises(ValueError, match="img has shape .* ref has shape"):
        fn(np.zeros((12, 12, 3)), np.zeros((12, 13, 3)))
    with pytest.raises(ValueError, match="img has shape"):
        fn(np.zeros((12, 12)), np.zeros((12, 12, 3)))


@pytest.mark.parametrize("metric", ["rmse", "ssim", "pu_psnr", "pu_ssim", "flip"])
def test_nan_raises(metric: str) -> None:
    fn = getattr(metrics, metric)
    bad = np.ones((12, 12, 3))
    bad[3, 4, 1] = np.nan
    with pytest.raises(ValueError, match="ref contains NaN"):
        fn(np.ones((12, 12, 3)), bad)
    with pytest.raises(ValueError, match="img contains NaN"):
        fn(bad, np.ones((12, 12, 3)))


def test_bad_layout_raises() -> None:
    with pytest.raises(ValueError, match="img must have shape"):
        metrics.rmse(np.zeros((2, 2, 4)), np.zeros((2, 2, 4)))
    with pytest.raises(ValueError, match="ref contains infinite"):
        metrics.rmse(np.zeros((2, 2)), np.full((2, 2), np.inf))


# ---------------------------------------------------------------------------------------- FLIP


def test_flip_missing_package_message(monkeypatch: pytest.MonkeyPatch) -> None:
    import sys

    monkeypatch.setitem(sys.modules, "flip_evaluator", None)  # makes the import fail
    with pytest.raises(ImportError, match="flip-evaluator"):
        metrics.flip(np.ones((4, 4, 3)), np.ones((4, 4, 3)))


def test_flip() -> None:
    pytest.importorskip("flip_evaluator")
    rng = np.random.default_rng(8)
    ref = rng.random((16, 16, 3)) * 2
    assert metrics.flip(ref, ref.copy()) == pytest.approx(0.0, abs=1e-7)
    small = metrics.flip(ref * 1.05, ref)
    large = metrics.flip(ref * 1.5, ref)
    assert 0.0 < small < large <= 1.0
    fmap = metrics.flip_map(ref * 1.5, ref)
    assert fmap.shape == (16, 16)
    assert fmap.mean() == pytest.approx(large, rel=1e-5)
    assert metrics.flip_map(ref[..., 0], ref[..., 0] * 1.5).shape == (16, 16)


def test_flip_is_hdr_with_reference_second() -> None:
    flip_evaluator = pytest.importorskip("flip_evaluator")
    rng = np.random.default_rng(9)
    ref = (2.0 + 3.0 * rng.random((16, 16, 3))).astype(np.float32)  # all above 1
    img = (ref * rng.uniform(0.5, 1.5, ref.shape)).astype(np.float32)
    # Above 1 an LDR comparison would see two white images; HDR-FLIP sees the difference.
    assert metrics.flip(img, ref) > 0.01
    _, expected, _ = flip_evaluator.evaluate(ref, img, "HDR", applyMagma=False)
    assert metrics.flip(img, ref) == pytest.approx(float(expected), rel=1e-6)
    _, swapped, _ = flip_evaluator.evaluate(img, ref, "HDR", applyMagma=False)
    assert not math.isclose(float(swapped), float(expected), rel_tol=1e-6)


def test_temporal_inconsistency_normalised_by_hand() -> None:
    # 1x2 luminance frames. Reference means: frame 0: 1, frame 1: 3 -> pair mean m = 2.
    x = [[[1.0, 1.0]], [[4.0, 2.0]]]
    xr = [[[1.0, 1.0]], [[3.0, 3.0]]]
    # raw: dX = [3, 1], dX^ = [2, 2], |.| = [1, 1]; w = |[4,2] - [3,3]| + 1 = [2, 2] -> 2.0
    np.testing.assert_allclose(metrics.temporal_inconsistency(x, xr), [2.0])
    # normalised: |.| / m = [0.5, 0.5]; w = [1, 1] / m + 1 = [1.5, 1.5] -> 0.75
    np.testing.assert_allclose(metrics.temporal_inconsistency(x, xr, normalise=True), [0.75])


def test_temporal_inconsistency_normalised_is_scale_invariant() -> None:
    rng = np.random.default_rng(8)
    ref = rng.random((4, 5, 10, 3))
    run = ref + 0.2 * rng.standard_normal(ref.shape)
    base = metrics.temporal_inconsistency(run, ref, normalise=True)
    for c in (1e-3, 7.0, 1e4):
        np.testing.assert_allclose(
            metrics.temporal_inconsistency(c * run, c * ref, normalise=True), base, rtol=1e-9)
    # the raw metric is not: its weight's "+ 1" is absolute
    raw = metrics.temporal_inconsistency(run, ref)
    assert not np.allclose(metrics.temporal_inconsistency(1e4 * run, 1e4 * ref), 1e4 * raw)


def test_temporal_inconsistency_normalised_black_reference_is_nan() -> None:
    black = [np.zeros((2, 2)), np.zeros((2, 2)), np.ones((2, 2))]
    run = [np.zeros((2, 2)), np.ones((2, 2)), np.ones((2, 2))]
    e = metrics.temporal_inconsistency(run, black, normalise=True)
    assert np.isnan(e[0]) and e[1] == pytest.approx(2.0)  # pair 1: m = 0.5, |dX - dX^| = 2
