"""An environment frame read exactly as Mitsuba's ``envmap`` plugin reads its bitmap.

``envmap`` interpolates its bitmap *bilinearly*, on a grid whose vertices are not the pixel
centres of ``docs/interface.md`` in the vertical direction: it appends a copy of column 0 after the
last column (longitude wraps) and maps a direction of lat-long coordinates ``(u, v)`` to the
continuous texel position

    ``x = ((u - 0.5 / W) mod 1) * W``,   ``y = v * (H - 1)``

so column ``c`` sits at ``u = (c + 0.5) / W`` (the pixel centre) while row ``r`` sits at
``v = r / (H - 1)`` (row 0 on the north pole, row ``H - 1`` on the south pole). This module
reproduces that lookup (numpy for references, Dr.Jit for the emitter), so ``tspenvmap`` shows the
same background as ``envmap``, and it integrates the interpolated radiance over each pixel cell
``[c/W, (c+1)/W] x [r/H, (r+1)/H]``.

The emitter's continuous ``strata`` sampling draws directions with a density that is continuous
on the sphere (:func:`patch_tables`): the texel luminances interpolated bilinearly in
``(x, cos theta)`` over the patches between texel columns and rows. Its vertex values are those
of the radiance, so it is positive wherever the radiance is, and it stays positive on the pole
rows (``envmap`` weighs texels by ``sin theta``, which is 0 there).
"""

from __future__ import annotations

from functools import lru_cache
from typing import NamedTuple

import numpy as np

from ..sphere import LUMINANCE, direction_to_uv


def padded(frame: np.ndarray) -> np.ndarray:
    """The frame with column 0 appended after the last one, ``(H, W + 1, 3)`` float32.

    This is the texel array ``envmap`` holds (its ``data`` parameter).
    """
    frame = np.asarray(frame, dtype=np.float32)
    return np.ascontiguousarray(np.concatenate([frame, frame[:, :1]], axis=1))


def texel_position(u: np.ndarray, v: np.ndarray, height: int) -> tuple[np.ndarray, np.ndarray]:
    """Continuous texel coordinates ``(x, y)`` of lat-long coordinates, as ``envmap`` computes."""
    width = 2 * height
    u = np.asarray(u, dtype=np.float64) - 0.5 / width
    v = np.asarray(v, dtype=np.float64)
    u = u - np.floor(u)
    return u * width, np.clip(v, 0.0, 1.0) * (height - 1)


def lookup(frame: np.ndarray, directions: np.ndarray) -> np.ndarray:
    """Radiance of ``frame`` in local ``directions`` ``(..., 3)`` with ``envmap``'s interpolation.

    Parameters
    ----------
    frame
        ``(H, 2H, 3)`` radiance, ``H >= 2``.
    directions
        ``(..., 3)`` unit vectors in the emitter's local frame.

    Returns
    -------
    ndarray
        ``(..., 3)`` float64 radiance.
    """
    h = frame.shape[0]
    w = 2 * h
    tex = padded(frame).astype(np.float64)
    u, v = direction_to_uv(directions)
    x, y = texel_position(u, v, h)
    px = np.minimum(x.astype(np.int64), w - 1)
    py = np.minimum(y.astype(np.int64), h - 2)
    wx = (x - px)[..., None]
    wy = (y - py)[..., None]
    v0 = (1 - wx) * tex[py, px] + wx * tex[py, px + 1]
    v1 = (1 - wx) * tex[py + 1, px] + wx * tex[py + 1, px + 1]
    return (1 - wy) * v0 + wy * v1


@lru_cache(maxsize=16)
def _row_weights(height: int) -> np.ndarray:
    """``A[r, k] = int over cell row r of hat_k(v) sin(pi v) dv``, ``(H, H)``.

    ``hat_k`` is the linear interpolation weight of texel row ``k`` (at ``v = k / (H - 1)``).
    Each piece between consecutive cell edges and texel rows is integrated with 8-point
    Gauss-Legendre, exact to rounding for these smooth integrands.
    """
    h = height
    edges = np.unique(np.concatenate([np.arange(h + 1) / h, np.arange(h) / (h - 1)]))
    nodes, weights = np.polynomial.legendre.leggauss(8)
    a, b = edges[:-1], edges[1:]
    mid = 0.5 * (a + b)
    x = mid[:, None] + 0.5 * (b - a)[:, None] * nodes[None, :]
    wq = 0.5 * (b - a)[:, None] * weights[None, :] * np.sin(np.pi * x)
    cell = np.minimum((mid * h).astype(np.int64), h - 1)
    k0 = np.minimum((mid * (h - 1)).astype(np.int64), h - 2)
    t = x * (h - 1) - k0[:, None]
    out = np.zeros((h, h))
    np.add.at(out, (cell, k0), (wq * (1 - t)).sum(axis=1))
    np.add.at(out, (cell, k0 + 1), (wq * t).sum(axis=1))
    out.setflags(write=False)
    return out


def cell_power(frame: np.ndarray) -> np.ndarray:
    """Integral of the interpolated radiance over each pixel cell, ``(H, W, 3)`` float64.

    The cell of pixel ``(r, c)`` is ``u in [c/W, (c+1)/W]``, ``v in [r/H, (r+1)/H]``; the integral
    is in solid angle (``dOmega = 2 pi^2 sin(pi v) du dv``). The cells tile the sphere, so the sum
    is the exact integral of the radiance ``envmap`` (and ``tspenvmap``) evaluates; it differs
    from the pixel-constant power of ``docs/interface.md`` only by the interpolation.

    Parameters
    ----------
    frame
        ``(H, 2H, 3)`` radiance, ``H >= 2``.
    """
    f = np.asarray(frame, dtype=np.float64)
    h, w = f.shape[:2]
    # Along u the cell [c - 1/2, c + 1/2] (texel units) straddles texel column c: the integral
    # of the piecewise-linear interpolant over it is (1/8, 3/4, 1/8) of columns c-1, c, c+1.
    horiz = 0.75 * f + 0.125 * (np.roll(f, 1, axis=1) + np.roll(f, -1, axis=1))
    band, first = _row_band(h)
    out = np.zeros_like(horiz)
    for j in range(band.shape[1]):  # each cell row overlaps at most a few texel rows
        out += band[:, j, None, None] * horiz[np.minimum(first + j, h - 1)]
    return (2.0 * np.pi**2 / w) * out


@lru_cache(maxsize=16)
def _row_band(height: int) -> tuple[np.ndarray, np.ndarray]:
    """:func:`_row_weights` as a band: ``band[r, j]`` weighs texel row ``first[r] + j``."""
    rows = _row_weights(height)
    nz = rows != 0
    first = np.argmax(nz, axis=1)
    last = height - 1 - np.argmax(nz[:, ::-1], axis=1)
    width = int((last - first).max()) + 1
    idx = np.minimum(first[:, None] + np.arange(width)[None, :], height - 1)
    band = np.take_along_axis(rows, idx, axis=1)
    band = np.where(first[:, None] + np.arange(width)[None, :] <= height - 1, band, 0.0)
    band.setflags(write=False)
    return band, first


def cell_weights(frame: np.ndarray) -> np.ndarray:
    """Luminance of :func:`cell_power`, ``(H, W)``, clamped at 0."""
    return np.maximum(cell_power(frame) @ LUMINANCE, 0.0)


class PatchTables(NamedTuple):
    """The sampling density of ``strata`` mode for one frame (see :func:`patch_tables`).

    Attributes
    ----------
    vertex
        ``(H, W + 1)`` float64 luminance at the texel vertices (column 0 repeated at the end).
    z
        ``(H,)`` float64 ``cos theta`` of the texel rows, ``cos(pi k / (H - 1))``.
    mass
        ``(H - 1, W)`` float64 integral of the density over each patch, in solid angle.
    stratum_pixel
        ``(rows, cols)``, two ``(H - 1, W)`` int arrays: the pixel holding each patch's centre,
        whose stratum the patch belongs to.
    """

    vertex: np.ndarray
    z: np.ndarray
    mass: np.ndarray
    stratum_pixel: tuple[np.ndarray, np.ndarray]


def patch_tables(frame: np.ndarray) -> PatchTables:
    """The patches of ``frame`` and their mass for continuous sampling.

    Patch ``(k, i)`` lies between texel rows ``k, k + 1`` and texel columns ``i, i + 1`` (column
    ``W`` is column 0): ``x in [i, i + 1]`` of :func:`texel_position`, ``cos theta`` between
    ``z[k]`` and ``z[k + 1]``. The unnormalised density is the bilinear interpolant of the
    vertex luminances in ``(x, cos theta)``; as ``dOmega = (2 pi / W) dx d(cos theta)``, a
    patch's mass is ``(2 pi / W) (z[k] - z[k + 1])`` times the mean of its four corners.
    """
    f = np.asarray(frame, dtype=np.float64)
    h, w = f.shape[:2]
    vertex = np.maximum(padded(f).astype(np.float64) @ LUMINANCE, 0.0)
    z = np.cos(np.pi * np.arange(h) / (h - 1))
    z[-1] = -1.0
    corners = vertex[:-1, :-1] + vertex[:-1, 1:] + vertex[1:, :-1] + vertex[1:, 1:]
    mass = (0.5 * np.pi / w) * (z[:-1] - z[1:])[:, None] * corners
    rows = np.minimum(((np.arange(h - 1) + 0.5) / (h - 1) * h).astype(np.int64), h - 1)
    cols = (np.arange(w) + 1) % w
    pix = (np.broadcast_to(rows[:, None], (h - 1, w)), np.broadcast_to(cols[None, :], (h - 1, w)))
    return PatchTables(vertex, z, mass, pix)


def blend_tables(tables: list[PatchTables]) -> PatchTables:
    """The mean of the normalised densities of ``tables`` (frames of one size; black ones
    left out): continuous and positive wherever one of them is."""
    lit = [t for t in tables if t.mass.sum() > 0] or tables[:1]
    scale = [1.0 / max(float(t.mass.sum()), 1e-300) / len(lit) for t in lit]
    vertex = sum(t.vertex * k for t, k in zip(lit, scale, strict=True))
    mass = sum(t.mass * k for t, k in zip(lit, scale, strict=True))
    return PatchTables(vertex, lit[0].z, mass, lit[0].stratum_pixel)
