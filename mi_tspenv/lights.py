"""Light sets: one light per stratum of an environment frame.

Every sampling method (the paper's ``tsp`` and the baselines) returns a :class:`FrameLights`, so
everything downstream -- the emitter, the integrator, the metrics -- treats all methods alike.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cache

import numpy as np

from .sphere import (
    LUMINANCE,
    direction_factors,
    direction_to_uv,
    flat_solid_angles,
    pixel_directions,
    row_solid_angles,
    uv_to_direction,
)

#: How a light of a set shines when rendered (``manylights``' ``light_extent``): ``point``, from
#: its one direction; ``texel``, from one of the four pixel centres around it, with the extent of
#: one texel (:func:`~mi_tspenv.sphere.texel_taps`, :mod:`mi_tspenv.render.integrator`).
LIGHT_EXTENTS = ("point", "texel")


@cache
def _kernels():
    """:mod:`._light_kernels`, imported on the first call (numba loads lazily) and kept: an import
    statement in each function that uses a kernel cost 2-4 us a call, tens of calls a frame."""
    from . import _light_kernels

    return _light_kernels


def check_light_extent(value: str, prefix: str = "") -> str:
    """``value`` when it is one of :data:`LIGHT_EXTENTS`.

    Raises
    ------
    ValueError
        ``"<prefix>light_extent: unknown ... (choose from point, texel)"`` for any other.
    """
    return _check_choice(value, LIGHT_EXTENTS, f"{prefix}light_extent")


#: How a ``texel`` light picks its tap per sample (``manylights``' ``tap_choice``):
#: ``weight``, tap ``k`` with probability its bilinear weight ``w_k``; ``class``, the tap of
#: one of four pixel classes (row and column parity) with probability 1/4 and ``4 w_k`` as a
#: factor, so that which samples take a tap does not depend on the weights
#: (:func:`mi_tspenv.render.integrator.texel_rows`).
TAP_CHOICES = ("weight", "class")


def check_tap_choice(value: str, prefix: str = "") -> str:
    """``value`` when it is one of :data:`TAP_CHOICES`.

    Raises
    ------
    ValueError
        ``"<prefix>tap_choice: unknown ... (choose from weight, class)"`` for any other.
    """
    return _check_choice(value, TAP_CHOICES, f"{prefix}tap_choice")


def _check_choice(value: str, choices: tuple[str, ...], name: str) -> str:
    """``value`` when it is one of ``choices``, else a ValueError naming ``name``."""
    if value not in choices:
        raise ValueError(f"{name}: unknown {value!r} (choose from {', '.join(choices)})")
    return value


@dataclass
class LightSet:
    """A set of ``N`` lights in the emitter's local frame.

    Attributes
    ----------
    ids
        ``(N,)`` int64 persistent ids: a light tracked from the previous frame keeps its id.
    directions
        ``(N, 3)`` float64 unit vectors.
    power
        ``(N, 3)`` float64, the integral of radiance over the light's stratum (per RGB channel).
    solid_angle
        ``(N,)`` float64 solid angle of the stratum (steradians).
    """

    ids: np.ndarray
    directions: np.ndarray
    power: np.ndarray
    solid_angle: np.ndarray

    def __post_init__(self) -> None:
        self.ids = np.asarray(self.ids, dtype=np.int64).reshape(-1)
        n = self.ids.size
        self.directions = np.asarray(self.directions, dtype=np.float64).reshape(n, 3)
        self.power = np.asarray(self.power, dtype=np.float64).reshape(n, 3)
        self.solid_angle = np.asarray(self.solid_angle, dtype=np.float64).reshape(n)

    def __len__(self) -> int:
        return int(self.ids.size)

    @classmethod
    def empty(cls) -> LightSet:
        """A set with no light (a black frame)."""
        return cls(np.zeros(0), np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0))

    def total_power(self) -> np.ndarray:
        """Sum of the lights' powers, ``(3,)``."""
        return self.power.sum(axis=0)

    def to_npz_dict(self, prefix: str = "") -> dict[str, np.ndarray]:
        """Arrays to store with ``numpy.savez``."""
        return {
            prefix + "ids": self.ids,
            prefix + "directions": self.directions,
            prefix + "power": self.power,
            prefix + "solid_angle": self.solid_angle,
        }

    @classmethod
    def from_npz_dict(cls, data, prefix: str = "") -> LightSet:
        """Inverse of :meth:`to_npz_dict`."""
        return cls(
            data[prefix + "ids"],
            data[prefix + "directions"],
            data[prefix + "power"],
            data[prefix + "solid_angle"],
        )


@dataclass
class FrameLights:
    """What a sampler returns for one frame.

    Attributes
    ----------
    lights
        The frame's :class:`LightSet`.
    labels
        ``(H, W)`` int32: per pixel, the index into ``lights`` of the stratum holding it; None
        for methods with no regions.
    stats
        Counts and diagnostics (numbers of strata, merges, splits, cleaned pixels, ...).
    timings_ms
        Milliseconds per stage.
    """

    lights: LightSet
    labels: np.ndarray | None = None
    stats: dict = field(default_factory=dict)
    timings_ms: dict = field(default_factory=dict)


def lights_from_labels(frame: np.ndarray, labels: np.ndarray, ids: np.ndarray,
                       directions: np.ndarray | None = None,
                       subpixel: bool = False) -> LightSet:
    """One light per stratum of a labelling: exact power, solid angle, a direction inside it.

    Parameters
    ----------
    frame
        ``(H, W, 3)`` radiance.
    labels
        ``(H, W)`` integer labels ``0 .. N-1``; every label must own at least one pixel.
    ids
        ``(N,)`` persistent id of each label.
    directions
        Optional ``(N, 3)`` directions to use (the caller's, each inside its stratum).
    subpixel
        With False (default), a light sits at the centre of its stratum's pixel closest to the
        luminance-weighted mean direction; with True at the point of that pixel closest to the
        mean (the mean itself when that pixel holds it): still inside the stratum, but moving
        continuously when the stratum's content moves by a fraction of a pixel
        (:func:`subpixel_directions`).

    Returns
    -------
    LightSet
        ``power[i]`` is ``sum(L dOmega)`` over the pixels of label ``i`` (so the powers sum to
        the frame's integral), and unless given, ``directions[i]`` is the centre of the pixel
        of label ``i`` closest to the stratum's luminance-weighted mean direction (its
        solid-angle-weighted mean when the stratum is black), so it lies inside the stratum.
    """
    light_sums = _kernels().light_sums

    h = labels.shape[0]
    n = int(np.asarray(ids).size)
    lab = labels.ravel().astype(np.int64)
    sa = flat_solid_angles(h)
    # the weighted radiance only for the representative directions' weights
    centres = directions is None and not subpixel
    rgb, power, solid_angle = light_sums(lab, frame.reshape(-1, 3), sa, n, centres)
    if directions is None and subpixel:
        directions = subpixel_directions(frame, labels, n)
    elif centres:
        dirs = pixel_directions(h).reshape(-1, 3)
        directions = representative_directions(dirs, lab, np.maximum(rgb @ LUMINANCE, 0.0), sa,
                                               n)
    return LightSet(ids, directions, power, solid_angle)


def subpixel_directions(frame: np.ndarray, labels: np.ndarray, n: int,
                        window: int = 0, window_min: float = 0.0,
                        window_gain: float = 1.0,
                        window_labels: np.ndarray | None = None) -> np.ndarray:
    """A direction inside each stratum, as close as possible to its weighted mean direction.

    The stratum's pixel closest to its luminance-weighted mean direction (solid-angle-weighted
    when the stratum is black) is found, and the mean's lat-long coordinates are clamped into
    that pixel's cell: the mean itself when that pixel holds it, else the nearest point of the
    cell (in ``u, v``). A stratum whose content moves by a fraction of a pixel moves its light
    by as much, not by 0 or 1 pixel.

    Parameters
    ----------
    frame
        ``(H, W, 3)`` radiance.
    labels
        ``(H, W)`` integer labels ``0 .. n-1``.
    n
        Number of labels.
    window
        0 (default): every pixel of a stratum weighs its power. ``r > 0``: a pixel weighs its
        power times the share of the ``(2r + 1)^2`` pixels of ``window_labels`` around it that
        are in its stratum (:func:`~mi_tspenv._light_kernels.window_share`), so a boundary
        pixel counts less and a pixel changing stratum moves the two lights' directions by a
        fraction of what it would move them at full weight (powers are not affected).
    window_min
        With ``window``: only a stratum of at least ``window_min`` pixels of
        ``window_labels`` is weighed by the window; the pixels of a smaller one weigh their
        power (0, default: every stratum is weighed).
    window_gain
        With ``window``: how much of the window's factor a pixel takes, ``0 .. 1``: it weighs
        its power times ``1 - window_gain (1 - share)`` (1, default: the whole factor; 0: the
        directions without the window, computed as without ``window``).
    window_labels
        With ``window``: the ``(h, 2h)`` map the window counts on, ``h <= H``, numbered as
        ``labels`` (None, default: ``labels``): the working resolution's strata of a frame
        sampled there (:mod:`~mi_tspenv.tsp.resolution`). An input pixel's window is that of
        the pixel of ``window_labels`` it lies in (nearest centre), counting the input pixel's
        own stratum, so the window's radius and ``window_min`` are in that map's pixels.

    Returns
    -------
    ndarray
        ``(n, 3)`` unit directions, each strictly inside a pixel of its stratum (zero for a
        label with no pixel).
    """
    height = labels.shape[0]
    if window > 0 and window_gain > 0:
        mean, best = _window_mean_and_anchor(frame, labels, int(n), int(window), window_min,
                                             float(window_gain), window_labels)
    else:
        mean, best = _mean_and_anchor(frame, labels, int(n))
    ok = best >= 0
    every = bool(ok.all())  # (the usual case: no label without a pixel, no copies)
    if not every and not ok.any():
        return np.zeros((int(n), 3))
    width = 2 * height
    u, v = direction_to_uv(mean if every else mean[ok])
    b = best if every else best[ok]
    row, col = b // width, b % width
    du = u * width - (col + 0.5)
    du -= width * (du / width).round()  # the seam: the nearest copy of the cell
    inset = 1e-6  # strictly inside the cell, not on its edge
    uc = (col + 0.5 + du.clip(inset - 0.5, 0.5 - inset)) / width
    vc = (v * height).clip(row + inset, row + 1 - inset) / height
    if every:
        return uv_to_direction(uc, vc)
    out = np.zeros((int(n), 3))
    out[ok] = uv_to_direction(uc, vc)
    return out


def _mean_and_anchor(frame: np.ndarray, labels: np.ndarray, n: int
                     ) -> tuple[np.ndarray, np.ndarray]:
    """The luminance-weighted mean direction and the closest pixel of every label
    (:func:`~mi_tspenv._light_kernels.mean_and_anchor`); on a full lat-long map from the
    rows' and columns' direction factors (:func:`~mi_tspenv.sphere.direction_factors`, of
    which :func:`~mi_tspenv.sphere.pixel_directions` is made: the same directions bit for bit,
    without reading, or computing, the map of directions)."""
    height = labels.shape[0]
    k = _kernels()
    if labels.shape == (height, 2 * height):
        return k.mean_and_anchor_grid(np.ascontiguousarray(frame),
                                      np.ascontiguousarray(labels), row_solid_angles(height),
                                      *direction_factors(height), LUMINANCE, n)
    return k.mean_and_anchor(np.ascontiguousarray(frame.reshape(-1, 3)),
                             labels.ravel().astype(np.int64), flat_solid_angles(height),
                             pixel_directions(height).reshape(-1, 3), LUMINANCE, n)


def _window_mean_and_anchor(frame: np.ndarray, labels: np.ndarray, n: int, window: int,
                            window_min: float, window_gain: float,
                            window_labels: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    """:func:`_mean_and_anchor` with each pixel's solid angle times its window factor
    (:func:`subpixel_directions`), in one pass over the frame
    (:func:`~mi_tspenv._light_kernels.mean_and_anchor_window`): the window's shares are
    counted on ``window_labels`` (:func:`~mi_tspenv._light_kernels.window_share`)."""
    k = _kernels()
    height = labels.shape[0]
    wlab = np.ascontiguousarray(labels if window_labels is None else window_labels)
    h = wlab.shape[0]
    if wlab.shape != (h, 2 * h) or labels.shape != (height, 2 * height) or h > height:
        raise ValueError(f"window_labels: {wlab.shape} is not a lat-long map of at most "
                         f"{labels.shape}")
    small = (np.bincount(wlab.ravel(), minlength=n) < window_min if window_min > 0
             else np.zeros(n, bool))
    rows = np.minimum(((np.arange(height) + 0.5) * h / height).astype(np.int64), h - 1)
    cols = np.minimum(((np.arange(2 * height) + 0.5) * h / height).astype(np.int64),
                      2 * h - 1)
    return k.mean_and_anchor_window(np.ascontiguousarray(frame), np.ascontiguousarray(labels),
                                    row_solid_angles(height), *direction_factors(height),
                                    LUMINANCE, n, k.window_share(wlab, window), wlab, rows,
                                    cols, window, small, window_gain)


def representative_directions(
    dirs: np.ndarray, lab: np.ndarray, weight: np.ndarray, sa: np.ndarray, n: int
) -> np.ndarray:
    """A direction inside each stratum, closest to its weighted mean direction.

    Parameters
    ----------
    dirs
        ``(P, 3)`` pixel directions.
    lab
        ``(P,)`` label of each pixel, ``0 .. n-1``.
    weight
        ``(P,)`` non-negative weight (luminance times solid angle).
    sa
        ``(P,)`` solid angle, the fallback weight of black strata.
    n
        Number of labels.

    Returns
    -------
    ndarray
        ``(n, 3)`` unit directions, each the centre of a pixel of its stratum.
    """
    representative_pixels = _kernels().representative_pixels

    best = representative_pixels(dirs, lab, weight, sa, n)
    out = np.zeros((n, 3))
    has = best >= 0
    out[has] = dirs[best[has]]
    return out
