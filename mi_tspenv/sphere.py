"""Latitude-longitude geometry of the sphere, exactly as Mitsuba's ``envmap`` plugin reads it.

Pixel (row ``r``, column ``c``) of an ``H x W`` map (``W == 2 H``) has its centre at
``u = (c + 0.5) / W``, ``v = (r + 0.5) / H``, ``phi = 2 pi u``, ``theta = pi v`` and the direction
``d = (sin(theta) sin(phi), cos(theta), -sin(theta) cos(phi))`` in the emitter's local frame.
Row 0 is the top (+y). Longitude wraps: column ``W - 1`` is a neighbour of column 0.
"""

from __future__ import annotations

from functools import cache, lru_cache

import numpy as np

#: Rec. 709 / sRGB luminance weights (linear RGB), the ones Mitsuba uses.
LUMINANCE = np.array([0.212671, 0.715160, 0.072169])


@cache
def _kernels():
    """:mod:`._sphere_kernels`, imported on the first call (numba loads lazily) and kept: an import
    statement in each function that uses a kernel cost 2-4 us a call, tens of calls a frame."""
    from . import _sphere_kernels

    return _sphere_kernels


def luminance(rgb: np.ndarray) -> np.ndarray:
    """Luminance of linear RGB values, over the last axis."""
    return np.asarray(rgb, dtype=np.float64) @ LUMINANCE


def uv_to_direction(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Unit directions for lat-long coordinates in [0, 1]; shape: ``u`` and ``v`` broadcast
    together, then ``(3,)``."""
    u, v = np.asarray(u, dtype=np.float64), np.asarray(v, dtype=np.float64)
    if u.shape != v.shape:
        u, v = np.broadcast_arrays(u, v)
    phi = 2.0 * np.pi * u
    theta = np.pi * v
    st = np.sin(theta)
    out = np.empty((*u.shape, 3))  # numpy.stack's result, without its Python steps
    out[..., 0] = st * np.sin(phi)
    out[..., 1] = np.cos(theta)
    out[..., 2] = -st * np.cos(phi)
    return out


def direction_to_uv(d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Lat-long coordinates ``(u, v)`` in [0, 1) x [0, 1] of unit directions ``(..., 3)``."""
    d = np.asarray(d, dtype=np.float64)
    u = np.arctan2(d[..., 0], -d[..., 2]) / (2.0 * np.pi)
    u = np.where(u < 0.0, u + 1.0, u)
    v = np.arccos(d[..., 1].clip(-1.0, 1.0)) / np.pi
    return u, v


def direction_to_pixel(d: np.ndarray, height: int) -> tuple[np.ndarray, np.ndarray]:
    """Row and column (int arrays) of the pixels that hold directions ``(..., 3)``."""
    u, v = direction_to_uv(d)
    width = 2 * height
    col = np.minimum((u * width).astype(np.int64), width - 1)
    row = np.minimum((v * height).astype(np.int64), height - 1)
    return row, col


@lru_cache(maxsize=16)
def direction_factors(height: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(sin theta, cos theta, sin phi, cos phi)`` of the rows (``(H,)``) and columns
    (``(2H,)``) of an ``height x 2 height`` map: the pixel centre of row ``r``, column ``c``
    has the direction ``(st[r] sphi[c], ct[r], -st[r] cphi[c])`` (:func:`pixel_directions` is
    made of these products). Cached, read-only."""
    width = 2 * height
    phi = 2.0 * np.pi * ((np.arange(width) + 0.5) / width)
    theta = np.pi * ((np.arange(height) + 0.5) / height)
    out = (np.sin(theta), np.cos(theta), np.sin(phi), np.cos(phi))
    for a in out:
        a.setflags(write=False)
    return out


@lru_cache(maxsize=16)
def _directions(height: int) -> np.ndarray:
    st, ct, sphi, cphi = direction_factors(height)
    dirs = np.empty((height, 2 * height, 3))
    np.multiply(st[:, None], sphi[None, :], out=dirs[..., 0])
    dirs[..., 1] = ct[:, None]
    np.multiply(-st[:, None], cphi[None, :], out=dirs[..., 2])
    dirs.setflags(write=False)
    return dirs


def pixel_directions(height: int) -> np.ndarray:
    """Directions of the pixel centres of an ``height x 2 height`` map, ``(H, W, 3)`` float64:
    :func:`uv_to_direction` of the centres, computed as products of the rows' and columns'
    sines and cosines (:func:`direction_factors`).

    The array is cached and read-only.
    """
    return _directions(height)


def texel_taps(dirs: np.ndarray, height: int) -> tuple[np.ndarray, np.ndarray]:
    """The four pixel centres around each direction and their bilinear weights.

    ``x = u W - 0.5`` and ``y = v H - 0.5`` put the pixel centres on the integer grid of an
    ``height x 2 height`` map; the taps are the centres at ``floor(x)``, ``floor(x) + 1``
    (columns wrap at the seam) and ``floor(y)``, ``floor(y) + 1`` (``y`` clamped to
    ``[0, H - 1]``: between the pole and the first or last row's centres a direction takes
    that row alone), weighted ``(1 - fx)(1 - fy)``, ``fx (1 - fy)``, ``(1 - fx) fy`` and
    ``fx fy``. A direction at a pixel centre gets that pixel with weight 1 (up to the
    rounding of ``direction_to_uv``), one between centres a blend whose weights change
    linearly with it: the lights of the ``bilinear`` light model of
    :mod:`mi_tspenv.studies.flicker` and of the ``manylights`` integrator's
    ``light_extent="texel"``.

    Parameters
    ----------
    dirs
        ``(L, 3)`` unit directions (the map's local frame).
    height
        Rows of the map.

    Returns
    -------
    index
        ``(L, 4)`` int64 flat pixel indices ``row * 2 height + column``, in the order
        ``(r0, c0), (r0, c1), (r1, c0), (r1, c1)``.
    weight
        ``(L, 4)`` float64 weights (non-negative, summing to 1 per direction).
    """
    dirs = np.asarray(dirs, dtype=np.float64).reshape(-1, 3)
    height = int(height)
    width = 2 * height
    u, v = direction_to_uv(dirs)
    x = u * width - 0.5
    y = np.clip(v * height - 0.5, 0.0, height - 1.0)
    x0 = np.floor(x)
    y0 = np.minimum(np.floor(y), max(height - 2, 0))
    fx, fy = x - x0, y - y0
    c0 = x0.astype(np.int64) % width
    c1 = (c0 + 1) % width
    r0 = y0.astype(np.int64)
    r1 = np.minimum(r0 + 1, height - 1)
    index = np.stack([r0 * width + c0, r0 * width + c1, r1 * width + c0, r1 * width + c1], 1)
    weight = np.stack([(1 - fx) * (1 - fy), fx * (1 - fy), (1 - fx) * fy, fx * fy], 1)
    return index, weight


@lru_cache(maxsize=16)
def row_solid_angles(height: int) -> np.ndarray:
    """Solid angle of one pixel in each row, ``(H,)``: ``(2 pi / W)(cos t_top - cos t_bottom)``
    (cached, read-only)."""
    theta_edges = np.pi * np.arange(height + 1) / height
    row_sa = (2.0 * np.pi / (2 * height)) * (np.cos(theta_edges[:-1]) - np.cos(theta_edges[1:]))
    row_sa.setflags(write=False)
    return row_sa


def pixel_solid_angles(height: int) -> np.ndarray:
    """Solid angle of every pixel, ``(H, W)`` float64; sums to ``4 pi``."""
    return np.broadcast_to(row_solid_angles(height)[:, None], (height, 2 * height))


@lru_cache(maxsize=16)
def flat_solid_angles(height: int) -> np.ndarray:
    """Solid angle of every pixel in row-major order, ``(H * 2H,)`` float64.

    The array is cached and read-only.
    """
    sa = np.repeat(row_solid_angles(height), 2 * height)
    sa.setflags(write=False)
    return sa


def frame_power(frame: np.ndarray) -> np.ndarray:
    """Integral of radiance over the sphere, ``sum(L dOmega)`` per RGB channel, ``(3,)``."""
    sa = row_solid_angles(frame.shape[0])
    return np.einsum("hwc,h->c", frame.astype(np.float64), sa)


def check_frame(frame: np.ndarray, name: str = "frame") -> np.ndarray:
    """Validate an environment frame and return it as ``float32 (H, 2H, 3)``.

    Raises
    ------
    ValueError
        When the array is not ``(H, W, 3)`` with ``W == 2 H``.
    """
    frame = np.asarray(frame)
    if frame.ndim != 3 or frame.shape[2] != 3:
        raise ValueError(f"{name}: expected an (H, W, 3) RGB array, got shape {frame.shape}")
    h, w = frame.shape[:2]
    if w != 2 * h or h < 1:
        raise ValueError(f"{name}: a lat-long frame must be 2:1 (W == 2 H), got {w}x{h}")
    return np.ascontiguousarray(frame, dtype=np.float32)


def label_adjacency(labels: np.ndarray) -> np.ndarray:
    """Pairs of 4-connected neighbouring labels on the sphere, ``(K, 2)`` with ``a < b``, unique.

    Longitude wraps (the last column touches the first). All pixels of the top row touch each
    other through the pole, and so do those of the bottom row; we connect each polar pixel to the
    one half a turn away, which is its true neighbour across the pole.
    """
    label_pairs = _kernels().label_pairs

    lab = np.ascontiguousarray(labels, dtype=np.int64)
    return label_pairs(lab, int(lab.max()) + 1 if lab.size else 0)


@lru_cache(maxsize=8)
def neighbour_indices(height: int) -> np.ndarray:
    """Flat indices of the 4 neighbours of every pixel on the sphere, ``(4, H*W)`` int64.

    Rows are east, west, south, north. Longitude wraps at the seam; the north neighbour of a
    top-row pixel is the top-row pixel half a turn away (across the pole), and likewise for the
    south neighbour of a bottom-row pixel. The array is cached and read-only.
    """
    h, w = height, 2 * height
    r, c = np.divmod(np.arange(h * w), w)
    east = r * w + (c + 1) % w
    west = r * w + (c - 1) % w
    half = (c + w // 2) % w
    south = np.where(r + 1 < h, (r + 1) * w + c, r * w + half)
    north = np.where(r > 0, (r - 1) * w + c, r * w + half)
    out = np.stack([east, west, south, north]).astype(np.int64)
    out.setflags(write=False)
    return out


def connected_components(labels: np.ndarray) -> tuple[np.ndarray, int]:
    """Connected components of every label on the sphere (seam and poles included).

    Parameters
    ----------
    labels
        ``(H, W)`` integer labels; pixels of one label that are not 4-connected on the sphere
        get different components.

    Returns
    -------
    components : ndarray
        ``(H, W)`` int64 component index per pixel, ``0 .. n-1``, numbered in the raster order
        of each component's first pixel.
    n : int
        Number of components.
    """
    sphere_components = _kernels().sphere_components

    comp, n = sphere_components(np.ascontiguousarray(labels, dtype=np.int64))
    return comp, int(n)


def find_sorted(keys: np.ndarray, query: np.ndarray | int) -> tuple[np.ndarray, np.ndarray]:
    """Where each of ``query``'s values is in ``keys`` (1-D, increasing, each value once).

    Returns
    -------
    pos : ndarray
        ``query``'s shape, intp: the index in ``keys`` of the value where it is there (``hit``);
        elsewhere some index in range (``keys[pos]`` can always be read when ``keys`` is not
        empty), 0 when it is.
    hit : ndarray
        ``query``'s shape, bool: whether ``keys[pos] == query``.
    """
    if keys.size == 0:
        shape = np.shape(query)
        return np.zeros(shape, np.intp), np.zeros(shape, bool)
    pos = np.minimum(keys.searchsorted(query), keys.size - 1)
    return pos, keys[pos] == query


def unique_inverse(values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``numpy.unique(values, return_inverse=True)`` of 1-D integers, in O(P) when the values
    span a range not much larger than their count (labels, ids), by a table instead of a sort.

    Returns
    -------
    unique : ndarray
        The sorted distinct values.
    inverse : ndarray
        ``(P,)`` int64 index of each value in ``unique``.
    """
    values = np.asarray(values).ravel()
    if values.size == 0:
        return np.unique(values, return_inverse=True)
    dense_unique_inverse = _kernels().dense_unique_inverse

    dense, uniq, inv = dense_unique_inverse(values, 4 * values.size + 4096)
    if dense:
        return uniq, inv
    uniq, inv = np.unique(values, return_inverse=True)
    return uniq, inv.astype(np.int64)
