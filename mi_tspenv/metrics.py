"""Image and temporal metrics (RMSE, SSIM, PU21 PSNR/SSIM, E(t) of Eq. 9, HDR-FLIP).

Plain numpy and scikit-image; this module never imports Mitsuba. Every function takes linear
HDR images, ``(H, W, 3)`` RGB or ``(H, W)`` single-channel arrays (any float or int dtype, or
anything ``numpy.asarray`` accepts), and computes in float64. The test image comes first and the
reference second, always. Inputs whose shapes differ, or that hold NaN or infinite values, raise
a ``ValueError`` that names the argument.

Conventions (where a choice had to be made)
-------------------------------------------
Luminance
    Rec. 709 weights of :data:`mi_tspenv.sphere.LUMINANCE` (the ones Mitsuba uses) applied to
    linear RGB. A ``(H, W)`` input is taken to be luminance already.
SSIM (:func:`ssim`, :func:`ssim_map`)
    On the luma ``Y' = LUMINANCE . sRGB(clip(exposure * rgb, 0, 1))`` of the images, i.e. on
    what Mitsuba's own 8-bit sRGB conversion of the linear image would show (per-channel clip to
    [0, 1] and sRGB transfer function, no quantisation), weighted with the Rec. 709 weights;
    ``exposure`` defaults to 1. ``data_range = 1``. Gaussian window ``sigma = 1.5`` (11 taps),
    population covariances, ``K1 = 0.01``, ``K2 = 0.03`` (Wang et al. 2004, MATLAB's ``ssim``).
    :func:`ssim` is scikit-image's mean SSIM, which leaves out a 5-pixel border of the map;
    :func:`ssim_map` is the full ``(H, W)`` map. Images must be at least 11 x 11.
PU21 (:func:`pu_psnr`, :func:`pu_ssim`)
    HDR-VDP-style proxies after Mantiuk and Azimi, "PU21: A novel perceptually uniform encoding
    for adapting existing quality metrics for HDR", PCS 2021, with the ``banding_glare``
    parameters of the authors' code (https://github.com/gfxdisp/pu21, ``pu21_encoder.m``, the
    variant its README asks for). Both work on luminance (PU21's "PSNRY" and "SSIM"). The
    relative linear values are mapped to absolute luminance in cd/m^2 by one scale for both
    images, ``peak / reference_white``, so that ``reference_white`` (by default the 99th
    percentile of the reference's luminance) lands on the display peak ``peak`` (default
    1000 cd/m^2); the result is clipped to ``[0.005, peak]`` cd/m^2 (the bottom of PU21's range;
    a display shows nothing above its peak), then PU21-encoded. As in the authors'
    ``pu21_metric.m``, PSNR uses the fixed peak value 256 and SSIM ``DynamicRange`` 256: PU21
    maps 100 cd/m^2 (an SDR display's white) to about 256, so the PU values of an SDR range are
    comparable with 8-bit code values, whatever the display peak. Identical images give
    ``pu_psnr = inf`` (no cap) and ``pu_ssim = 1``.
E(t) (:func:`temporal_inconsistency`)
    Eq. 9 of the paper exactly as written, on luminance. Its weight ``|X - X^| + 1`` is in
    absolute units, so raw E(t) depends on the exposure and cannot be compared across
    sequences; ``normalise=True`` divides both images of each frame pair ``(t-1, t)`` by the
    reference's mean luminance over that pair first, which makes E(t) invariant to a common
    scale of the renders and the reference.
HDR-FLIP (:func:`flip`, :func:`flip_map`)
    Through the optional ``flip-evaluator`` package (``pip install flip-evaluator``), imported
    only when called. Negative values are clipped to 0 (HDR-FLIP takes non-negative input).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from .sphere import LUMINANCE

__all__ = [
    "PU21_L_MAX",
    "PU21_L_MIN",
    "PU21_PARAMS",
    "PU21_PEAK_VALUE",
    "flip",
    "flip_map",
    "pu21_decode",
    "pu21_encode",
    "pu_psnr",
    "pu_ssim",
    "rmse",
    "ssim",
    "ssim_map",
    "temporal_inconsistency",
    "tonemap_srgb",
]

#: PU21 ``banding_glare`` parameters ``p1..p7`` of Mantiuk and Azimi (PCS 2021), as published in
#: https://github.com/gfxdisp/pu21 (``matlab/pu21_encoder.m``, "updated on 06/02/2020"):
#: ``V = p7 * (((p1 + p2 * Y**p4) / (1 + p3 * Y**p4)) ** p5 - p6)``.
PU21_PARAMS: tuple[float, ...] = (
    0.353487901,
    0.3734658629,
    8.277049286e-05,
    0.9062562627,
    0.09150303166,
    0.9099517204,
    596.3148142,
)
#: Range of absolute luminance (cd/m^2) PU21 is defined on; inputs are clipped to it.
PU21_L_MIN: float = 0.005
PU21_L_MAX: float = 10000.0
#: Peak value of PSNR and dynamic range of SSIM on PU21 values (``pu21_metric.m``): PU21(100 cd/m^2)
#: is about 256.
PU21_PEAK_VALUE: float = 256.0

#: Percentile of the reference's luminance that maps to the display peak by default.
REFERENCE_PERCENTILE: float = 99.0

_SSIM_SIGMA = 1.5
_SSIM_MIN_SIDE = 11  # 2 * int(3.5 * 1.5 + 0.5) + 1: scikit-image's Gaussian window


# --------------------------------------------------------------------------------------------
# Validation and conversions
# --------------------------------------------------------------------------------------------


def _as_image(x: ArrayLike, name: str) -> np.ndarray:
    """``x`` as a float64 ``(H, W)`` or ``(H, W, 3)`` array of finite values, else ValueError."""
    try:
        a = np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} is not a numeric array: {exc}") from exc
    if not (a.ndim == 2 or (a.ndim == 3 and a.shape[2] == 3)):
        raise ValueError(f"{name} must have shape (H, W) or (H, W, 3), got {a.shape}")
    if a.size == 0:
        raise ValueError(f"{name} is empty (shape {a.shape})")
    if np.isnan(a).any():
        raise ValueError(f"{name} contains NaN values")
    if not np.isfinite(a).all():
        raise ValueError(f"{name} contains infinite values")
    return a


def _pair(img: ArrayLike, ref: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """Validated test and reference images of one shape."""
    a = _as_image(img, "img")
    b = _as_image(ref, "ref")
    if a.shape != b.shape:
        raise ValueError(f"img has shape {a.shape} but ref has shape {b.shape}; they must match")
    return a, b


def _luminance(a: np.ndarray) -> np.ndarray:
    """Rec. 709 luminance of a validated image; a ``(H, W)`` image is returned as is."""
    return a @ LUMINANCE if a.ndim == 3 else a


def tonemap_srgb(img: ArrayLike, exposure: float = 1.0) -> np.ndarray:
    """Fixed tone mapping of linear values: ``sRGB(clip(exposure * img, 0, 1))``.

    The sRGB transfer function (IEC 61966-2-1) per channel, as in Mitsuba's conversion of a
    linear image to 8-bit sRGB, without the quantisation.

    Parameters
    ----------
    img : array_like
        Linear values, any shape.
    exposure : float, optional
        Multiplier applied before clipping (default 1).

    Returns
    -------
    numpy.ndarray
        Display-encoded values in [0, 1], float64, the shape of ``img``.
    """
    x = np.clip(np.asarray(img, dtype=np.float64) * float(exposure), 0.0, 1.0)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1.0 / 2.4) - 0.055)


def _ssim_luma(a: np.ndarray, exposure: float) -> np.ndarray:
    """Luma of the tone-mapped image (see the module's conventions)."""
    return _luminance(tonemap_srgb(a, exposure))


def _check_ssim_size(a: np.ndarray) -> None:
    if min(a.shape[:2]) < _SSIM_MIN_SIDE:
        raise ValueError(
            f"img and ref must be at least {_SSIM_MIN_SIDE}x{_SSIM_MIN_SIDE} pixels for SSIM "
            f"(11-tap Gaussian window), got {a.shape[:2]}"
        )


def _ssim(x: np.ndarray, y: np.ndarray, data_range: float) -> tuple[float, np.ndarray]:
    from skimage.metrics import structural_similarity

    mssim, smap = structural_similarity(
        x,
        y,
        data_range=data_range,
        gaussian_weights=True,
        sigma=_SSIM_SIGMA,
        use_sample_covariance=False,
        full=True,
    )
    return float(mssim), np.asarray(smap, dtype=np.float64)


# --------------------------------------------------------------------------------------------
# Plain image metrics
# --------------------------------------------------------------------------------------------


def rmse(img: ArrayLike, ref: ArrayLike) -> float:
    """Root mean squared error over all pixels and channels of linear images.

    Parameters
    ----------
    img, ref : array_like
        Test and reference images, ``(H, W, 3)`` or ``(H, W)``, of one shape.

    Returns
    -------
    float
        ``sqrt(mean((img - ref) ** 2))``.

    Raises
    ------
    ValueError
        Shapes differ, or an input holds NaN or infinite values.
    """
    a, b = _pair(img, ref)
    return float(np.sqrt(np.mean((a - b) ** 2)))


def ssim(img: ArrayLike, ref: ArrayLike, exposure: float = 1.0) -> float:
    """Mean SSIM of the luma of the tone-mapped images.

    The images are tone-mapped with :func:`tonemap_srgb` (clip to [0, 1] after ``exposure``,
    sRGB transfer function), reduced to luma with the Rec. 709 weights and compared with
    scikit-image's SSIM (Gaussian window, sigma 1.5, ``data_range=1``), whose mean leaves out a
    5-pixel border.

    Parameters
    ----------
    img, ref : array_like
        Test and reference linear images, ``(H, W, 3)`` or ``(H, W)``, at least 11 x 11.
    exposure : float, optional
        Exposure multiplier of the fixed tone mapping (default 1).

    Returns
    -------
    float
        SSIM, 1 for identical images.

    Raises
    ------
    ValueError
        Shapes differ, images smaller than 11 x 11, or NaN / infinite values.
    """
    a, b = _pair(img, ref)
    _check_ssim_size(a)
    return _ssim(_ssim_luma(a, exposure), _ssim_luma(b, exposure), 1.0)[0]


def ssim_map(img: ArrayLike, ref: ArrayLike, exposure: float = 1.0) -> np.ndarray:
    """Per-pixel SSIM map of the luma of the tone-mapped images (for error-map figures).

    Same conventions as :func:`ssim`; the map covers every pixel (the filters reflect at the
    border), and ``ssim(img, ref)`` is the mean of ``ssim_map(img, ref)[5:-5, 5:-5]``.

    Parameters
    ----------
    img, ref : array_like
        Test and reference linear images, ``(H, W, 3)`` or ``(H, W)``, at least 11 x 11.
    exposure : float, optional
        Exposure multiplier of the fixed tone mapping (default 1).

    Returns
    -------
    numpy.ndarray
        ``(H, W)`` float64 map, values in [-1, 1].

    Raises
    ------
    ValueError
        Shapes differ, images smaller than 11 x 11, or NaN / infinite values.
    """
    a, b = _pair(img, ref)
    _check_ssim_size(a)
    return _ssim(_ssim_luma(a, exposure), _ssim_luma(b, exposure), 1.0)[1]


# --------------------------------------------------------------------------------------------
# PU21
# --------------------------------------------------------------------------------------------


def pu21_encode(luminance: ArrayLike) -> np.ndarray:
    """PU21 ``banding_glare`` encoding of absolute luminance (cd/m^2).

    ``V = p7 * (((p1 + p2 * Y**p4) / (1 + p3 * Y**p4)) ** p5 - p6)`` with ``Y`` clipped to
    ``[0.005, 10000]`` cd/m^2 and ``p`` = :data:`PU21_PARAMS`. ``V`` runs from about 0 (0.005
    cd/m^2) over about 256 (100 cd/m^2) to about 595 (10000 cd/m^2).

    Parameters
    ----------
    luminance : array_like
        Absolute luminance in cd/m^2.

    Returns
    -------
    numpy.ndarray
        PU21 values, float64, the shape of ``luminance``.
    """
    p1, p2, p3, p4, p5, p6, p7 = PU21_PARAMS
    y = np.clip(np.asarray(luminance, dtype=np.float64), PU21_L_MIN, PU21_L_MAX)
    yp = np.power(y, p4)
    return p7 * (np.power((p1 + p2 * yp) / (1.0 + p3 * yp), p5) - p6)


def pu21_decode(values: ArrayLike) -> np.ndarray:
    """Inverse of :func:`pu21_encode`: absolute luminance (cd/m^2) of PU21 values.

    Parameters
    ----------
    values : array_like
        PU21 values (about 0 to 595).

    Returns
    -------
    numpy.ndarray
        Luminance in cd/m^2, float64, the shape of ``values``.
    """
    p1, p2, p3, p4, p5, p6, p7 = PU21_PARAMS
    v = np.asarray(values, dtype=np.float64)
    vp = np.power(np.maximum(v / p7 + p6, 0.0), 1.0 / p5)
    return np.power(np.maximum(vp - p1, 0.0) / (p2 - p3 * vp), 1.0 / p4)


def _absolute_luminance(
    a: np.ndarray, b: np.ndarray, peak: float, reference_white: float | None
) -> tuple[np.ndarray, np.ndarray]:
    """Luminance of test and reference in cd/m^2, scaled and clipped as in the module notes."""
    peak = float(peak)
    if not (np.isfinite(peak) and PU21_L_MIN < peak <= PU21_L_MAX):
        raise ValueError(f"peak must be in ({PU21_L_MIN}, {PU21_L_MAX}] cd/m^2, got {peak}")
    ya, yb = _luminance(a), _luminance(b)
    if reference_white is None:
        white = float(np.percentile(yb, REFERENCE_PERCENTILE))
        if white <= 0.0:
            white = float(yb.max())
        if white <= 0.0:  # a black reference: the values are taken as cd/m^2 already
            white = peak
    else:
        white = float(reference_white)
        if not (np.isfinite(white) and white > 0.0):
            raise ValueError(f"reference_white must be a positive number, got {reference_white}")
    scale = peak / white
    return (
        np.clip(ya * scale, PU21_L_MIN, peak),
        np.clip(yb * scale, PU21_L_MIN, peak),
    )


def pu_psnr(
    img: ArrayLike,
    ref: ArrayLike,
    peak: float = 1000.0,
    reference_white: float | None = None,
) -> float:
    """PSNR of PU21-encoded absolute luminance (an HDR-VDP-style proxy).

    Luminance is scaled by ``peak / reference_white`` into cd/m^2, clipped to
    ``[0.005, peak]``, PU21-encoded (:func:`pu21_encode`) and compared with
    ``10 log10(256**2 / MSE)`` (the fixed peak of the PU21 authors' code).

    Parameters
    ----------
    img, ref : array_like
        Test and reference linear images, ``(H, W, 3)`` or ``(H, W)``, of one shape.
    peak : float, optional
        Display peak luminance in cd/m^2 (default 1000).
    reference_white : float, optional
        Linear luminance value that maps to ``peak``, the same for both images; by default
        the 99th percentile of the reference's luminance (its maximum if that is 0; for an
        all-black reference the values are taken as cd/m^2).

    Returns
    -------
    float
        PU-PSNR in dB; ``inf`` for images whose PU values are identical.

    Raises
    ------
    ValueError
        Shapes differ, NaN / infinite values, or a bad ``peak`` or ``reference_white``.
    """
    a, b = _pair(img, ref)
    la, lb = _absolute_luminance(a, b, peak, reference_white)
    mse = float(np.mean((pu21_encode(la) - pu21_encode(lb)) ** 2))
    if mse == 0.0:
        return float("inf")
    return float(10.0 * np.log10(PU21_PEAK_VALUE**2 / mse))


def pu_ssim(
    img: ArrayLike,
    ref: ArrayLike,
    peak: float = 1000.0,
    reference_white: float | None = None,
) -> float:
    """SSIM of PU21-encoded absolute luminance (an HDR-VDP-style proxy).

    Same mapping to cd/m^2 and encoding as :func:`pu_psnr`, then scikit-image's SSIM with
    ``data_range=256`` (the PU21 authors' ``DynamicRange``), Gaussian window sigma 1.5.

    Parameters
    ----------
    img, ref : array_like
        Test and reference linear images, ``(H, W, 3)`` or ``(H, W)``, at least 11 x 11.
    peak : float, optional
        Display peak luminance in cd/m^2 (default 1000).
    reference_white : float, optional
        Linear luminance value that maps to ``peak`` (default: see :func:`pu_psnr`).

    Returns
    -------
    float
        PU-SSIM, 1 for identical images.

    Raises
    ------
    ValueError
        Shapes differ, images smaller than 11 x 11, NaN / infinite values, or a bad ``peak``
        or ``reference_white``.
    """
    a, b = _pair(img, ref)
    _check_ssim_size(a)
    la, lb = _absolute_luminance(a, b, peak, reference_white)
    return _ssim(pu21_encode(la), pu21_encode(lb), PU21_PEAK_VALUE)[0]


# --------------------------------------------------------------------------------------------
# Temporal inconsistency (Eq. 9)
# --------------------------------------------------------------------------------------------


def _luminance_stack(
    frames: Sequence[ArrayLike] | np.ndarray, name: str
) -> tuple[np.ndarray, tuple[int, ...] | None]:
    """``(T, H, W)`` luminance of a validated sequence of frames of one shape, and that shape."""
    try:
        n = len(frames)
    except TypeError as exc:
        raise ValueError(f"{name} must be a sequence of images") from exc
    planes: list[np.ndarray] = []
    shape: tuple[int, ...] | None = None
    for t in range(n):
        a = _as_image(frames[t], f"{name}[{t}]")
        if shape is None:
            shape = a.shape
        elif a.shape != shape:
            raise ValueError(f"{name}[{t}] has shape {a.shape} but {name}[0] has shape {shape}")
        planes.append(_luminance(a))
    if not planes:
        return np.zeros((0, 0, 0)), None
    return np.stack(planes), shape


def temporal_inconsistency(
    frames: Sequence[ArrayLike] | np.ndarray,
    ref_frames: Sequence[ArrayLike] | np.ndarray,
    normalise: bool = False,
) -> np.ndarray:
    """Temporal inconsistency ``E(t)`` of Eq. 9 (after Wan et al. 2011), for ``t = 1 .. T-1``.

    ``E(t) = (1/N) sum_i w_i |dX_i(t) - dX^_i(t)|`` with ``dX_i(t) = X_i(t) - X_i(t-1)``,
    ``w_i = |X_i(t) - X^_i(t)| + 1``, ``X`` the luminance of the rendered frames (Rec. 709
    weights; ``(H, W)`` frames are taken as luminance), ``X^`` that of the ground-truth frames
    and ``N`` the number of pixels. Close to 0 means temporally coherent.

    Parameters
    ----------
    frames : sequence of array_like
        ``T >= 2`` rendered frames, ``(H, W, 3)`` or ``(H, W)``, a list or a ``(T, H, W[, 3])``
        array.
    ref_frames : sequence of array_like
        The ``T`` ground-truth frames, of the same shape.
    normalise : bool
        Divide ``X`` and ``X^`` of frames ``t - 1`` and ``t`` by ``m_t``, the mean of ``X^``
        over both frames, before Eq. 9: ``E(t)`` in units of the reference's brightness, the
        same for the renders and the reference scaled by any common factor (Eq. 9's weight
        ``+ 1`` is in absolute units, so the raw value is not). A pair whose reference is
        black in both frames (``m_t = 0``) gives NaN.

    Returns
    -------
    numpy.ndarray
        ``(T - 1,)`` float64: ``E(1) .. E(T-1)``.

    Raises
    ------
    ValueError
        Different numbers of frames or frame shapes, fewer than two frames, or NaN / infinite
        values.
    """
    x, shape = _luminance_stack(frames, "frames")
    xr, ref_shape = _luminance_stack(ref_frames, "ref_frames")
    if len(x) != len(xr):
        raise ValueError(
            f"ref_frames has {len(xr)} frames but frames has {len(x)}; they must match"
        )
    if len(x) < 2:
        raise ValueError(f"frames must hold at least 2 frames, got {len(x)}")
    if shape != ref_shape:
        raise ValueError(
            f"ref_frames has frames of shape {ref_shape} but frames has {shape}; they must match"
        )
    scale = np.ones((len(x) - 1, 1, 1))
    if normalise:
        mean = xr.mean(axis=(1, 2))
        pair = 0.5 * (mean[1:] + mean[:-1])
        scale = np.full(pair.shape, np.nan)
        scale[pair > 0] = 1.0 / pair[pair > 0]
        scale = scale[:, None, None]
    dx = (x[1:] - x[:-1]) * scale
    dxr = (xr[1:] - xr[:-1]) * scale
    w = np.abs(x[1:] - xr[1:]) * scale + 1.0
    return np.mean(w * np.abs(dx - dxr), axis=(1, 2))


# --------------------------------------------------------------------------------------------
# HDR-FLIP (optional flip-evaluator package)
# --------------------------------------------------------------------------------------------


def _flip_module() -> Any:
    try:
        import flip_evaluator
    except ImportError as exc:
        raise ImportError(
            "mi_tspenv.metrics.flip needs the optional 'flip-evaluator' package "
            "(pip install flip-evaluator, or the 'flip' extra of mi-tspenv)"
        ) from exc
    return flip_evaluator


def _flip(
    img: ArrayLike, ref: ArrayLike, parameters: dict[str, Any] | None
) -> tuple[float, np.ndarray]:
    a, b = _pair(img, ref)
    module = _flip_module()

    def prepare(x: np.ndarray) -> np.ndarray:
        if x.ndim == 2:
            x = np.repeat(x[:, :, None], 3, axis=2)
        return np.ascontiguousarray(np.maximum(x, 0.0), dtype=np.float32)

    kwargs: dict[str, Any] = {"applyMagma": False}
    if parameters:
        kwargs["parameters"] = dict(parameters)
    error_map, mean_error, _ = module.evaluate(prepare(b), prepare(a), "HDR", **kwargs)
    return float(mean_error), np.asarray(error_map, dtype=np.float64).reshape(a.shape[:2])


def flip(img: ArrayLike, ref: ArrayLike, parameters: dict[str, Any] | None = None) -> float:
    """Mean HDR-FLIP error through the optional ``flip-evaluator`` package.

    Parameters
    ----------
    img, ref : array_like
        Test and reference linear images, ``(H, W, 3)`` or ``(H, W)`` (grey), of one shape;
        negative values are clipped to 0.
    parameters : dict, optional
        ``flip_evaluator.evaluate`` parameters (``ppd``, ``startExposure``, ``stopExposure``,
        ``numExposures``, ``tonemapper``); by default FLIP's own (67 pixels per degree, ACES,
        exposures from the reference).

    Returns
    -------
    float
        Mean HDR-FLIP error, 0 for identical images.

    Raises
    ------
    ImportError
        ``flip-evaluator`` is not installed.
    ValueError
        Shapes differ, or NaN / infinite values.
    """
    return _flip(img, ref, parameters)[0]


def flip_map(
    img: ArrayLike, ref: ArrayLike, parameters: dict[str, Any] | None = None
) -> np.ndarray:
    """Per-pixel HDR-FLIP error map, ``(H, W)`` float64 (see :func:`flip`).

    Parameters
    ----------
    img, ref : array_like
        Test and reference linear images of one shape.
    parameters : dict, optional
        ``flip_evaluator.evaluate`` parameters, see :func:`flip`.

    Returns
    -------
    numpy.ndarray
        ``(H, W)`` error map, values in [0, 1].

    Raises
    ------
    ImportError
        ``flip-evaluator`` is not installed.
    ValueError
        Shapes differ, or NaN / infinite values.
    """
    return _flip(img, ref, parameters)[1]
