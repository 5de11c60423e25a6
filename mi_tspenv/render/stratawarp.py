"""Continuous sampling of one environment frame for ``tspenvmap``'s ``strata`` mode.

The density of a direction is the frame's texel luminance interpolated bilinearly in
``(x, cos theta)`` over the patch between four texels, divided by its integral
(:func:`~mi_tspenv.render.envtexture.patch_tables`): continuous on the sphere and positive
wherever the radiance is. A :class:`StrataWarp` holds the tables of one frame and maps a 2D
sample to a direction of that density; how it does (the *warp*) changes only which sample
goes where, never the density:

``patches``
    One CDF over every patch, in the order of :data:`ORDERS`; the first number picks the patch,
    its remainder and the second number the point within it.
``nested``
    The first number picks the stratum (CDF over strata in the order of their persistent ids),
    the second the patch within it, their remainders the point: a stratum's samples do not move
    when other strata change.
``conditional``
    The exact marginal-conditional inverse of the density: the first number gives
    ``cos theta`` (by the marginal, piecewise quadratic in it), the second ``x`` by the
    conditional at that ``cos theta`` (piecewise linear in ``x``). The map from the unit
    square is continuous, and continuous in the density: a small change of the frame moves
    every sample a little. Ignores the order and the strata.
``hierarchical``
    Hierarchical sample warping (as ``envmap``'s ``Hierarchical2D``) over a quadtree of patch
    masses: at each level the second number picks the row of the 2 x 2 children, the first the
    child in it, their remainders go on; a point in the patch at the end. Ignores the order
    and the strata.

:func:`mixture_variance` measures how well one frame's density serves another, for the emitter's
``hold`` (the density of an earlier frame kept while it serves the current one well).
"""

from __future__ import annotations

import drjit as dr
import mitsuba as mi
import numpy as np

from . import envtexture
from .jit import float_table, gather1, uint_table

#: Warps (see the module documentation).
WARPS = ("patches", "nested", "conditional", "hierarchical")
#: Order of the patches in the CDF: ``id``, by stratum (persistent light id), then in raster
#: order; ``id-morton``, by stratum, then along a Morton (Z) curve; ``morton``, along the Morton
#: curve alone; ``rows``, each row of patches taken as a stratum (with ``nested``: the row from
#: the first number, the column from the second, a marginal-conditional warp). The last two
#: ignore the light set's strata.
ORDERS = ("id", "id-morton", "morton", "rows")
#: The defaults: the exact marginal-conditional warp (``mi_tspenv.studies.strata_study``, 8
#: frames, 16 spp, ``direct``, fixed seed: E(t) 0.69-0.95 x ``envmap`` on the six study
#: combinations, against 0.96-1.74 x for ``nested`` + ``rows`` and 1.47-8.97 x for the CDF in
#: stratum-id order); the order is that of ``nested`` and ``patches``.
DEFAULT_WARP, DEFAULT_ORDER = "conditional", "rows"


def morton_index(rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
    """Position along a Morton (Z-order) curve of grid cells ``(rows, cols)`` (16-bit each)."""

    def spread(v: np.ndarray) -> np.ndarray:
        v = v.astype(np.uint64) & 0xFFFF
        v = (v | (v << 8)) & 0x00FF00FF
        v = (v | (v << 4)) & 0x0F0F0F0F
        v = (v | (v << 2)) & 0x33333333
        return (v | (v << 1)) & 0x55555555

    return (spread(rows) << 1) | spread(cols)


def stratum_ranks(labels: np.ndarray, ids: np.ndarray) -> np.ndarray:
    """Strata as consecutive indices in the order of their lights' persistent ids.

    ``labels`` index the light set (``ids``); other integers (e.g. -1 on a black frame) keep
    their own order.
    """
    labels = np.asarray(labels)
    if labels.size and 0 <= labels.min() and labels.max() < len(ids):
        labels = np.asarray(ids)[labels]
    _, lab = np.unique(labels.ravel(), return_inverse=True)
    return lab.astype(np.int64).reshape(labels.shape)


def mixture_variance(mass: np.ndarray, held: np.ndarray, mix: float) -> float:
    """Second moment ``sum m^2 / ((1 - mix) h + mix m)`` of sampling patch masses ``mass``
    from the mixture with ``held`` (both normalised to sum 1): 1 when they are equal, larger
    the worse ``held`` serves ``mass`` (at most ``1 / mix``)."""
    m = mass / mass.sum() if mass.sum() > 0 else mass
    h = held / held.sum() if held.sum() > 0 else held
    p = (1.0 - mix) * h + mix * m
    ok = m > 0
    return float(np.sum(m[ok] ** 2 / p[ok]))


class StrataWarp:
    """The sampling tables of one frame (see the module documentation).

    Parameters
    ----------
    frame
        ``(H, 2H, 3)`` cleaned radiance.
    strata
        ``(H, 2H)`` consecutive stratum indices in persistent-id order (:func:`stratum_ranks`).
    warp, order
        See :data:`WARPS` and :data:`ORDERS`.

    Attributes
    ----------
    mass
        ``(H - 1) * W`` patch masses (float64, raster order).
    black
        No radiance: nothing can be sampled.
    stratum_probability
        Per stratum, its share of the sampled mass.
    """

    def __init__(self, frame: np.ndarray, strata: np.ndarray, warp: str = DEFAULT_WARP,
                 order: str = DEFAULT_ORDER,
                 earlier: tuple[envtexture.PatchTables, ...] = ()) -> None:
        h, w = frame.shape[:2]
        self.width, self.height, self.warp = w, h, warp
        t = envtexture.patch_tables(frame)
        black = not t.mass.sum() > 0
        if earlier and not black:
            t = envtexture.blend_tables([t, *earlier])
        patch_lab = strata[t.stratum_pixel].ravel()
        if order == "morton":
            strata = np.zeros_like(strata)
            patch_lab = np.zeros_like(patch_lab)
        elif order == "rows":  # each row of patches a stratum: with nested, row then column
            patch_lab = np.repeat(np.arange(h - 1), w)
            strata = np.arange(h - 1)[:, None]
        self.mass = mass = t.mass.ravel()
        total = float(mass.sum())
        self.black = black or not total > 0
        n_strata = int(strata.max()) + 1
        s_k = np.bincount(patch_lab, mass, minlength=n_strata)
        self.stratum_probability = s_k / total if total > 0 else np.zeros(n_strata)
        if order in ("id", "rows"):
            perm = np.argsort(patch_lab, kind="stable")
        else:
            kk, ii = np.divmod(np.arange(mass.size), w)
            perm = np.lexsort((morton_index(kk, ii), patch_lab))
        self._order = uint_table(perm)
        self._distr = mi.DiscreteDistribution(
            np.ones(1, np.float32) if self.black else mass[perm].astype(np.float32))
        if warp == "nested":
            self._build_nested(patch_lab[perm], mass[perm], s_k)
        elif warp == "conditional":
            self._build_conditional(t.vertex, t.z)
        elif warp == "hierarchical":
            self._build_hierarchical(t.mass)
        self._vertex = float_table(t.vertex * (1.0 / total if total > 0 else 0.0))
        self._z = float_table(t.z)

    def _build_nested(self, stratum: np.ndarray, mass: np.ndarray, s_k: np.ndarray) -> None:
        """A CDF over strata and, per patch, the CDF within its stratum."""
        self._sdistr = mi.DiscreteDistribution(
            np.ones(1, np.float32) if self.black else s_k.astype(np.float32))
        cum = np.cumsum(mass)
        start = np.concatenate([[0.0], cum[:-1]])
        first = np.searchsorted(stratum, np.arange(len(s_k)))  # first patch of each stratum
        local = np.divide(cum - start[first][stratum], s_k[stratum], out=np.ones_like(cum),
                          where=s_k[stratum] > 0)
        self._stratum = uint_table(stratum)
        self._local = float_table(np.minimum(local, 1.0))
        self._n = len(stratum)

    def _build_conditional(self, vertex: np.ndarray, z: np.ndarray) -> None:
        """Row masses and, per texel row, the cumulative patch sums of that row's vertices."""
        trap = 0.5 * (vertex[:, :-1] + vertex[:, 1:])  # (H, W): a row's patch sums
        cum = np.concatenate([np.zeros((len(vertex), 1)), np.cumsum(trap, axis=1)], axis=1)
        scale = 1.0 / max(float(cum[:, -1].max()), 1e-300)
        r = cum[:, -1] * scale
        row_mass = (z[:-1] - z[1:]) * (r[:-1] + r[1:])
        self._rdistr = mi.DiscreteDistribution(
            np.ones(1, np.float32) if self.black else row_mass.astype(np.float32))
        self._rowsum = float_table(r)
        self._cum = float_table(cum * scale)

    def _build_hierarchical(self, mass: np.ndarray) -> None:
        """Patch masses padded with zeros to powers of two, and their sums level by level."""
        rows = 1 << int(np.ceil(np.log2(mass.shape[0])))
        cols = 1 << int(np.ceil(np.log2(mass.shape[1])))
        level = np.zeros((rows, cols))
        level[: mass.shape[0], : mass.shape[1]] = mass / max(float(mass.sum()), 1e-300)
        levels = [level]
        while level.shape != (1, 1):
            r, c = level.shape
            if r > 1:
                level = level[0::2] + level[1::2]
            if c > 1:
                level = level[:, 0::2] + level[:, 1::2]
            levels.append(level)
        # coarse to fine, with whether each step splits rows and columns
        pairs = zip(levels[:0:-1], levels[-2::-1], strict=True)
        self._levels = [(float_table(lv), lv.shape[1], lv.shape[0] > up.shape[0],
                         lv.shape[1] > up.shape[1]) for up, lv in pairs]

    # ------------------------------------------------------------------ kernels

    def _pick(self, sample, active):
        """Index into the ordered patch list and the two numbers left for the point."""
        if self.warp != "nested":
            idx, x = self._distr.sample_reuse(sample.x, active)
            return idx, x, sample.y
        k, x = self._sdistr.sample_reuse(sample.x, active)
        y = sample.y

        def before(i):  # patches before the first of stratum k whose local CDF reaches y
            s_i = gather1(self._stratum, i, active)
            return (s_i < k) | ((s_i == k) & (gather1(self._local, i, active) < y))

        idx = dr.binary_search(0, self._n - 1, before)
        prev = dr.maximum(idx, 1) - 1
        first = (idx == 0) | (gather1(self._stratum, prev, active) != k)
        lo = dr.select(first, 0.0, gather1(self._local, prev, active))
        hi = gather1(self._local, idx, active)
        return idx, x, dr.clip((y - lo) / dr.maximum(hi - lo, 1e-30), 0.0, 1.0)

    def _corners(self, k, i, active):
        """Normalised vertex luminances ``(v00, v10, v01, v11)`` of patch ``(k, i)``."""
        row = self.width + 1
        i00 = k * row + i
        return (gather1(self._vertex, i00, active), gather1(self._vertex, i00 + 1, active),
                gather1(self._vertex, i00 + row, active),
                gather1(self._vertex, i00 + row + 1, active))

    def _locate(self, sample, active):
        """Patch ``(k, i)`` and the point ``st`` in it (``st.y`` along ``cos theta``)."""
        w = self.width
        if self.warp == "conditional":
            return self._locate_conditional(sample, active)
        if self.warp == "hierarchical":
            return self._locate_hierarchical(sample, active)
        idx, x, y = self._pick(sample, active)
        patch = gather1(self._order, idx, active)
        k = patch // w
        i = patch - k * w
        st, _ = mi.warp.square_to_bilinear(*self._corners(k, i, active), mi.Point2f(x, y))
        return k, i, st

    def _locate_conditional(self, sample, active):
        w = self.width
        k, x = self._rdistr.sample_reuse(sample.x, active)
        r0 = gather1(self._rowsum, k, active)
        r1 = gather1(self._rowsum, k + 1, active)
        t = dr.clip(mi.warp.interval_to_linear(r0, r1, x), 0.0, 1.0)
        row = w + 1
        base0, base1 = k * row, (k + 1) * row

        def cum(i):  # cumulative patch sum of the row at t up to vertex column i
            return dr.lerp(gather1(self._cum, base0 + i, active),
                           gather1(self._cum, base1 + i, active), t)

        target = sample.y * cum(w)
        i = dr.binary_search(0, w - 1, lambda j: cum(j + 1) < target)
        c_lo, c_hi = cum(i), cum(i + 1)
        y = dr.clip((target - c_lo) / dr.maximum(c_hi - c_lo, 1e-30), 0.0, 1.0)
        v00, v10, v01, v11 = self._corners(k, i, active)
        s = dr.clip(mi.warp.interval_to_linear(dr.lerp(v00, v01, t), dr.lerp(v10, v11, t), y),
                    0.0, 1.0)
        return k, i, mi.Point2f(s, t)

    def _locate_hierarchical(self, sample, active):
        p = mi.Point2f(sample)
        k = mi.UInt32(0)
        i = mi.UInt32(0)
        for table, cols, split_r, split_c in self._levels:
            if split_r:
                k = k * 2
            if split_c:
                i = i * 2
            if split_r:  # the row of children from the second number
                a = gather1(table, k * cols + i, active)
                b = gather1(table, (k + 1) * cols + i, active)
                if split_c:
                    a = a + gather1(table, k * cols + i + 1, active)
                    b = b + gather1(table, (k + 1) * cols + i + 1, active)
                y = p.y * (a + b)
                down = (y > a) | (a <= 0)
                p.y = dr.clip(dr.select(down, (y - a) / dr.maximum(b, 1e-30),
                                        y / dr.maximum(a, 1e-30)), 0.0, 1.0)
                k = dr.select(down, k + 1, k)
            if split_c:  # the child in the row from the first
                a = gather1(table, k * cols + i, active)
                b = gather1(table, k * cols + i + 1, active)
                x = p.x * (a + b)
                right = (x > a) | (a <= 0)
                p.x = dr.clip(dr.select(right, (x - a) / dr.maximum(b, 1e-30),
                                        x / dr.maximum(a, 1e-30)), 0.0, 1.0)
                i = dr.select(right, i + 1, i)
        k = dr.minimum(k, self.height - 2)
        i = dr.minimum(i, self.width - 1)
        st, _ = mi.warp.square_to_bilinear(*self._corners(k, i, active), p)
        return k, i, st

    def sample(self, sample, active):
        """A local direction of this frame's density for a uniform 2D ``sample``."""
        w = self.width
        k, i, st = self._locate(sample, active)
        u = (mi.Float(i) + st.x + 0.5) / w
        u = u - dr.floor(u)
        z_top = gather1(self._z, k, active)
        z_bot = gather1(self._z, k + 1, active)
        # sin^2 = (1 - cos)(1 + cos), each factor exact near its pole (where 1 - cos^2 rounds
        # to 0 and would put every sample close to the pole on it)
        dz = z_top - z_bot
        cos_t = dr.clip(z_top - dz * st.y, -1.0, 1.0)
        sin_t = dr.safe_sqrt(((1.0 - z_top) + dz * st.y) * ((1.0 + z_bot) + dz * (1.0 - st.y)))
        sin_p, cos_p = dr.sincos(u * dr.two_pi)
        return mi.Vector3f(sin_t * sin_p, cos_t, -sin_t * cos_p)

    def pdf(self, d_local, active):
        """Solid-angle density in local direction ``d_local``."""
        w, h = self.width, self.height
        u = dr.atan2(d_local.x, -d_local.z) * dr.inv_two_pi
        x = u - 0.5 / w
        x = (x - dr.floor(x)) * w
        i = dr.minimum(mi.UInt32(x), w - 1)
        s = dr.clip(x - mi.Float(i), 0.0, 1.0)
        z = dr.clip(d_local.y, -1.0, 1.0)
        k = dr.minimum(mi.UInt32(dr.safe_acos(z) * ((h - 1) * dr.inv_pi)), h - 2)
        z_top = gather1(self._z, k, active)
        z_bot = gather1(self._z, k + 1, active)
        t = dr.clip((z_top - z) / (z_top - z_bot), 0.0, 1.0)
        v00, v10, v01, v11 = self._corners(k, i, active)
        q = dr.lerp(dr.lerp(v00, v10, s), dr.lerp(v01, v11, s), t)
        return dr.select(active, q, 0.0)
