"""The ``tspenvmap`` emitter: an environment sequence lit through its light sets.

.. code-block:: xml

    <emitter type="tspenvmap" id="env">
        <string name="filename" value="flame"/>   <!-- any load_sequence spec -->
        <integer name="frame" value="0"/>         <!-- traversable: params["env.frame"] -->
        <string name="method" value="tsp"/>
        <string name="mode" value="lights"/>      <!-- or "strata" -->
        <float name="scale" value="1"/>           <!-- traversable -->
        <transform name="to_world"> ... </transform>
        <!-- optional: -->
        <string name="resolution" value="256x128"/>  <!-- resample the frames (W x H) -->
        <integer name="n_frames" value="120"/>       <!-- frame count of a built-in -->
        <integer name="n_lights" value="0"/>         <!-- light budget, 0: as sample_sequence -->
        <string name="params" value="n_superpixels=300,track_splits=true"/>  <!-- method's -->
        <string name="cache_dir" value="none"/>      <!-- no disk store (a path: see below) -->
    </emitter>

Both modes show the frame as the background (``eval``) exactly as Mitsuba's ``envmap`` does
(same orientation, ``to_world``, ``scale`` and bilinear texel lookup, see
:mod:`~mi_tspenv.render.envtexture`). They differ in how the emitter is *sampled*:

``lights``
    The paper's light set: one directional (delta) light per stratum, its irradiance the stratum's
    power. ``sample_direction`` picks a light with probability proportional to the luminance of
    its power and returns ``power / P(light)``; the flags say ``DeltaDirection``. Mitsuba does not
    treat a delta emitter as the scene's environment, so stock integrators (``direct``, ``path``)
    light the scene with the light set alone and show no background (they would otherwise count
    the sky twice); the ``manylights`` integrator adds the background for camera rays itself.

``strata``
    Continuous and unbiased: the density of a direction is the luminance of the frame's texels
    interpolated bilinearly in ``(x, cos theta)`` over the patch between four texels, divided
    by its integral (:func:`~mi_tspenv.render.envtexture.patch_tables`). It is continuous on
    the sphere and positive wherever ``eval`` is (the pole rows included, which ``envmap``
    cannot sample), and ``pdf_direction`` is exactly what ``sample_direction`` draws from.
    A patch is picked from a CDF ordered by stratum (the light's persistent id), then a point
    in it (``mi.warp.square_to_bilinear``). Stock integrators (``direct``, ``path``,
    ``volpath``, ``ptracer``) converge to the same image as with ``envmap``.

Light tracing (``sample_ray``, e.g. ``ptracer``) needs the scene's bounding sphere, which
Mitsuba gives C++ emitters only: scenes loaded by :func:`mi_tspenv.render.scene.load_scene` have
it; after ``mi.load_file`` / ``mi.load_dict`` call :func:`mi_tspenv.render.scene.attach`
(``sample_ray`` otherwise fails with one line saying so). Only RGB variants are supported (a
spectral or monochrome variant is refused when the emitter is created). ``scale`` and
``to_world`` are opaque to the JIT: changing them never recompiles a kernel, as frames do not.

The light sets are computed in frame order through the online sampler and kept in the light-set
store (see :mod:`mi_tspenv.store`: its folder is the process's, set by ``--cache-dir`` or
``$MI_TSPENV_CACHE``; a scene's ``cache_dir`` path is used only with
``$MI_TSPENV_TRUST_SCENE_CACHE=1``); moving to another frame
(``params["env.frame"] = t; params.update()``) reads or computes that frame's light set and
never reloads the scene.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import drjit as dr
import mitsuba as mi
import numpy as np

from ..sequence import clean_frame, load_sequence
from ..sphere import LUMINANCE
from ..store import AUTO, scene_store_dir, sequence_lights
from . import envtexture
from .jit import (
    float_table,
    gather1,
    gather3,
    is_jit,
    matrix4,
    no_wavelengths,
    opaque,
    opaque_uint,
    param_float,
    param_uint,
    read_scalar,
    uint_table,
    zeros_like_struct,
)
from .options import parse_params, parse_resolution

#: Emitter modes.
MODES = ("lights", "strata")
#: How ``strata`` mode maps a 2D sample to a patch (the density is the same): ``patches``, one
#: CDF over every patch in stratum order; ``nested``, the first number picks the stratum and
#: the second the patch within it (a stratum's samples do not move when others change).
WARPS = ("patches", "nested")
#: Order of the patches in ``strata`` mode's CDF: ``id``, by stratum (persistent light id), then
#: in raster order; ``id-morton``, by stratum, then along a Morton (Z) curve; ``morton``, along
#: the Morton curve alone (strata ignored).
ORDERS = ("id", "id-morton", "morton")


def morton_index(rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
    """Position along a Morton (Z-order) curve of grid cells ``(rows, cols)`` (16-bit each)."""

    def spread(v: np.ndarray) -> np.ndarray:
        v = v.astype(np.uint64) & 0xFFFF
        v = (v | (v << 8)) & 0x00FF00FF
        v = (v | (v << 4)) & 0x0F0F0F0F
        v = (v | (v << 2)) & 0x33333333
        return (v | (v << 1)) & 0x55555555

    return (spread(rows) << 1) | spread(cols)
#: Distance of the emitter until :meth:`TspEnvmap.set_scene` gives the scene's bounding sphere.
DEFAULT_RADIUS = 1e6
#: Why light tracing fails on an emitter that was never given its scene.
UNPLACED = ("tspenvmap: light tracing (sample_ray, e.g. ptracer) needs the scene's bounding "
            "sphere, which Mitsuba does not give Python emitters: load the scene with "
            "mi_tspenv.render.scene.load_scene, or call mi_tspenv.render.scene.attach(scene) "
            "after mi.load_file/mi.load_dict")


def check_variant(variant: str | None) -> None:
    """Refuse variants other than RGB ones (the emitter's radiance is ``Color3f``).

    Raises
    ------
    ValueError
        For a spectral, monochrome or polarized variant.
    """
    if not str(variant).endswith("_rgb"):
        raise ValueError(f"tspenvmap: variant {variant!r} is not supported (RGB variants only: "
                         "scalar_rgb, llvm_ad_rgb, cuda_ad_rgb)")


def resolve_spec(spec: str) -> str:
    """A sequence spec with relative paths resolved through Mitsuba's file resolver.

    Built-in names and paths that exist as given are returned unchanged; otherwise the file (or
    a pattern's or directory's folder) is looked up in the resolver's folders (the scene file's
    folder first, when the scene is loaded from a file).
    """
    from ..generators import GENERATORS

    if spec in GENERATORS or os.path.isabs(spec):
        return spec
    path = Path(spec)
    probe = path.parent if "%" in path.name else path
    if probe.exists() and str(probe) not in ("", "."):
        return spec
    resolved = Path(str(mi.file_resolver().resolve(str(probe))))
    if resolved.exists() and resolved != probe:
        return str(resolved / path.name) if probe != path else str(resolved)
    return spec


def _luminance_weights(power: np.ndarray) -> np.ndarray:
    """Light selection weights: luminance of the power, the channel sum where that is 0."""
    lum = np.maximum(power @ LUMINANCE, 0.0)
    return np.where(lum > 0.0, lum, np.maximum(power, 0.0).sum(axis=1) * 1e-6)


def nearest_labels(directions: np.ndarray, height: int) -> np.ndarray:
    """Strata for a light set without regions: each pixel goes to the nearest light's stratum."""
    from ..sphere import pixel_directions

    dirs = pixel_directions(height).reshape(-1, 3)
    out = np.empty(dirs.shape[0], dtype=np.int32)
    step = 16384
    for s in range(0, dirs.shape[0], step):
        out[s : s + step] = np.argmax(dirs[s : s + step] @ directions.T, axis=1)
    return out.reshape(height, 2 * height)


class TspEnvmap:
    """Mitsuba emitter ``tspenvmap`` (see the module documentation for its parameters).

    This class holds the implementation; :func:`emitter_class` makes from it the subclass of the
    active variant's ``mi.Emitter`` that Mitsuba instantiates (:func:`is_tspenvmap` recognises
    those in every variant).

    Attributes
    ----------
    frame_lights
        The current frame's :class:`~mi_tspenv.lights.FrameLights`.
    frame_image
        The current frame, ``(H, W, 3)`` float32 (cleaned: no NaN or negative radiance).
    """

    def __init__(self, props: mi.Properties) -> None:
        mi.Emitter.__init__(self, props)
        check_variant(mi.variant())
        if "filename" not in props:
            raise ValueError("tspenvmap: the 'filename' parameter (a sequence spec) is required")
        self.spec = resolve_spec(str(props.get("filename")))
        self.method = str(props.get("method", "tsp"))
        self.mode = str(props.get("mode", "lights"))
        if self.mode not in MODES:
            raise ValueError(f"mode: unknown {self.mode!r} (choose from {', '.join(MODES)})")
        self.warp = str(props.get("warp", "patches"))
        if self.warp not in WARPS:
            raise ValueError(f"warp: unknown {self.warp!r} (choose from {', '.join(WARPS)})")
        self.order = str(props.get("order", "id"))
        if self.order not in ORDERS:
            raise ValueError(f"order: unknown {self.order!r} (choose from {', '.join(ORDERS)})")
        self.resolution = parse_resolution(props.get("resolution", ""))
        self.n_frames = int(props.get("n_frames", 0))
        self.n_lights = int(props.get("n_lights", AUTO))
        self.params = parse_params(props.get("params", ""))
        self.cache_dir = scene_store_dir(str(props.get("cache_dir", "")))

        from ..generators import GENERATORS

        extra = {"n_frames": self.n_frames} if self.n_frames and self.spec in GENERATORS else {}
        self.sequence = load_sequence(self.spec, self.resolution, **extra)
        self.lights = sequence_lights(self.sequence, self.method, self.params, self.n_lights,
                                      self.cache_dir)
        h = self.sequence[0].shape[0]
        if h < 2:
            raise ValueError("tspenvmap: frames need at least 2 rows")
        self.height, self.width = h, 2 * h

        self.m_flags = (mi.EmitterFlags.Infinite | mi.EmitterFlags.DeltaDirection
                        if self.mode == "lights"
                        else mi.EmitterFlags.Infinite | mi.EmitterFlags.SpatiallyVarying)
        self.m_frame = param_uint(int(props.get("frame", 0)))
        self.m_scale = opaque(param_float(float(props.get("scale", 1.0))))
        self.m_to_world = mi.Transform4f(self.world_transform())
        self._place(np.zeros(3), DEFAULT_RADIUS)
        self._placed = False
        self.frame_index = -1
        self._update_transform()
        self._load_frame(int(read_scalar(self.m_frame)))

    # ------------------------------------------------------------------ parameters

    def traverse(self, callback) -> None:
        """Expose ``frame``, ``scale`` and ``to_world`` to :func:`mitsuba.traverse`."""
        callback.put("frame", self.m_frame, mi.ParamFlags.NonDifferentiable)
        callback.put("scale", self.m_scale, mi.ParamFlags.NonDifferentiable)
        callback.put("to_world", self.m_to_world, mi.ParamFlags.NonDifferentiable)

    def parameters_changed(self, keys=None) -> None:
        """Move to a new frame and/or apply a new ``to_world``."""
        keys = list(keys or [])
        if not keys or "scale" in keys:
            self.m_scale = opaque(self.m_scale)
        if not keys or "to_world" in keys:
            self._update_transform()
            self._build_lights()
        if not keys or "frame" in keys:
            t = int(read_scalar(self.m_frame))
            if t != self.frame_index:
                self._load_frame(t)

    def set_scene(self, scene) -> None:
        """Use the scene's bounding sphere for sample distances (Mitsuba does not call this for
        Python emitters; :func:`mi_tspenv.render.scene.attach` does)."""
        bbox = scene.bbox()
        if bbox.valid():
            sphere = bbox.bounding_sphere()
            self._place(np.array(sphere.center, dtype=np.float64).reshape(3),
                        max(float(sphere.radius) * (1 + 1e-4), 1e-4))
        self._placed = True

    def _place(self, center: np.ndarray, radius: float) -> None:
        """Set the bounding sphere (as opaque values: moving it never recompiles)."""
        self._center, self._radius = center, radius
        self._center_p = opaque(mi.Point3f(*(float(x) for x in center)))
        self._radius_f = opaque(mi.Float(radius))

    def _s(self):
        """``scale`` as a Dr.Jit value (JIT: the traversable parameter itself) or a float."""
        return self.m_scale if is_jit() else float(read_scalar(self.m_scale))

    @property
    def scale(self) -> float:
        """The current radiance scale."""
        return float(read_scalar(self.m_scale))

    # ------------------------------------------------------------------ frame state

    def _update_transform(self) -> None:
        m = matrix4(self.m_to_world)
        self._rot = m[:3, :3]
        self.m_to_world = opaque(self.m_to_world)
        self._to_local = opaque(mi.Transform4f(np.linalg.inv(m).astype(np.float32)))

    def _load_frame(self, t: int) -> None:
        n = len(self.sequence)
        if not 0 <= t < n:
            raise ValueError(f"frame: {t} is outside the sequence {self.spec!r} (0..{n - 1})")
        start, computed = time.perf_counter(), self.lights.computed
        self.frame_lights = self.lights[t]
        self.frame_image = clean_frame(self.sequence[t])[0]
        self.frame_index = t
        self._texture = float_table(envtexture.padded(self.frame_image))
        self._build_lights()
        if self.mode == "strata":
            self._build_strata()
        #: Milliseconds the last frame change took (light set computed or read, tables built).
        self.last_load_ms = (time.perf_counter() - start) * 1e3
        #: Sampler steps the last frame change ran (0: the light set came from the cache).
        self.last_steps = self.lights.computed - computed

    def _build_lights(self) -> None:
        if getattr(self, "frame_index", -1) < 0:
            return
        ls = self.frame_lights.lights
        world = ls.directions @ self._rot.T
        norm = np.linalg.norm(world, axis=1, keepdims=True)
        self.world_directions = world / np.maximum(norm, 1e-300)
        self.n = len(ls)
        weights = _luminance_weights(ls.power) if self.n else np.zeros(0)
        self._black = self.n == 0 or not np.any(weights > 0)
        self._ldir = float_table(self.world_directions if self.n else np.zeros((1, 3)))
        self._lpow = float_table(ls.power if self.n else np.zeros((1, 3)))
        self._lcount = opaque_uint(self.n)
        self._ldistr = mi.DiscreteDistribution(
            np.ones(1, np.float32) if self._black else weights.astype(np.float32))

    def _build_strata(self) -> None:
        h, w = self.height, self.width
        labels = self.frame_lights.labels
        if labels is None or labels.shape != (h, w):
            labels = (nearest_labels(self.frame_lights.lights.directions, h) if self.n
                      else np.zeros((h, w), np.int32))
        # strata as consecutive indices in the order of their lights' persistent ids (labels
        # index the light set; any other integers, e.g. -1 on a black frame, keep their order)
        labels = np.asarray(labels)
        ids = np.asarray(self.frame_lights.lights.ids)
        if labels.size and 0 <= labels.min() and labels.max() < len(ids):
            labels = ids[labels]
        _, lab = np.unique(labels.ravel(), return_inverse=True)
        lab = lab.astype(np.int64).reshape(h, w)
        t = envtexture.patch_tables(self.frame_image)
        patch_lab = lab[t.stratum_pixel].ravel()
        if self.order == "morton":
            lab = np.zeros_like(lab)
            patch_lab = np.zeros_like(patch_lab)
        mass = t.mass.ravel()
        total = float(mass.sum())
        self._black_strata = not total > 0
        n_strata = int(lab.max()) + 1
        s_k = np.bincount(patch_lab, mass, minlength=n_strata)
        #: P(stratum) of ``strata`` sampling: its share of the sampled mass.
        self.stratum_probability = s_k / total if total > 0 else np.zeros(n_strata)
        if self.order == "id":
            order = np.argsort(patch_lab, kind="stable")
        else:
            kk, ii = np.divmod(np.arange(mass.size), w)
            order = np.lexsort((morton_index(kk, ii), patch_lab))
        self._porder = uint_table(order)
        self._pdistr = mi.DiscreteDistribution(
            np.ones(1, np.float32) if self._black_strata else mass[order].astype(np.float32))
        if self.warp == "nested":
            self._build_nested(patch_lab[order], mass[order], s_k)
        norm = 1.0 / total if total > 0 else 0.0
        self._vertex = float_table(t.vertex * norm)  # vertex luminance / total mass, (H, W+1)
        self._zrow = float_table(t.z)

    def _build_nested(self, stratum: np.ndarray, mass: np.ndarray, s_k: np.ndarray) -> None:
        """Tables of the ``nested`` warp: a CDF over strata and one within each stratum."""
        self._sdistr = mi.DiscreteDistribution(
            s_k.astype(np.float32) if not self._black_strata else np.ones(1, np.float32))
        cum = np.cumsum(mass)
        start = np.concatenate([[0.0], cum[:-1]])
        first = np.searchsorted(stratum, np.arange(len(s_k)))  # first patch of each stratum
        base = start[first][stratum]
        local = np.divide(cum - base, s_k[stratum], out=np.ones_like(cum),
                          where=s_k[stratum] > 0)
        self._pstratum = uint_table(stratum)
        self._plocal = float_table(np.minimum(local, 1.0))

    def _pick_patch(self, sample, active):
        """Index into the id-ordered patch list and the two reused sample numbers."""
        if self.warp != "nested":
            idx, x = self._pdistr.sample_reuse(sample.x, active)
            return idx, x, sample.y
        k, x = self._sdistr.sample_reuse(sample.x, active)
        y = sample.y

        def before(i):  # patches before the first of stratum k whose local CDF reaches y
            s_i = gather1(self._pstratum, i, active)
            return (s_i < k) | ((s_i == k) & (gather1(self._plocal, i, active) < y))

        n = len(self._plocal)
        idx = dr.binary_search(0, n - 1, before)
        hi = gather1(self._plocal, idx, active)
        first = (idx == 0) | (gather1(self._pstratum, dr.maximum(idx, 1) - 1, active) != k)
        lo = dr.select(first, 0.0, gather1(self._plocal, dr.maximum(idx, 1) - 1, active))
        y2 = dr.clip((y - lo) / dr.maximum(hi - lo, 1e-30), 0.0, 1.0)
        return idx, x, y2

    # ------------------------------------------------------------------ helpers

    def _lookup(self, d_local, active=True):
        """Bilinear radiance lookup of the current frame, exactly as ``envmap``'s."""
        w, h = self.width, self.height
        u = dr.atan2(d_local.x, -d_local.z) * dr.inv_two_pi
        v = dr.safe_acos(d_local.y) * dr.inv_pi
        u = u - 0.5 / w
        u = u - dr.floor(u)
        v = v - dr.floor(v)
        x = u * w
        y = v * (h - 1)
        px = dr.minimum(mi.UInt32(x), w - 1)
        py = dr.minimum(mi.UInt32(y), h - 2)
        wx1 = x - mi.Float(px)
        wy1 = y - mi.Float(py)
        wx0 = 1.0 - wx1
        wy0 = 1.0 - wy1
        row = w + 1
        i00 = py * row + px
        v00 = gather3(mi.Color3f, self._texture, i00, active)
        v10 = gather3(mi.Color3f, self._texture, i00 + 1, active)
        v01 = gather3(mi.Color3f, self._texture, i00 + row, active)
        v11 = gather3(mi.Color3f, self._texture, i00 + row + 1, active)
        v0 = dr.fma(wx0, v00, wx1 * v10)
        v1 = dr.fma(wx0, v01, wx1 * v11)
        return dr.fma(wy0, v0, wy1 * v1)

    def _distance(self, p):
        radius = dr.maximum(self._radius_f, dr.norm(p - self._center_p))
        return 2.0 * radius

    def _direction_sample(self, it, d, pdf, uv, delta: bool):
        ds = zeros_like_struct(mi.DirectionSample3f)
        dist = self._distance(it.p)
        ds.p = it.p + d * dist
        ds.n = -d
        ds.uv = uv
        ds.time = it.time
        ds.pdf = pdf
        ds.delta = delta
        ds.emitter = mi.EmitterPtr(self) if is_jit() else self
        ds.d = d
        ds.dist = dist
        return ds

    # ------------------------------------------------------------------ Emitter interface

    def eval(self, si, active=True):
        """Radiance arriving from direction ``-si.wi``: the current frame, as ``envmap``."""
        d = self._to_local @ mi.Vector3f(-si.wi)
        return dr.select(active, self._lookup(d, active) * self._s(), 0.0)

    def sample_direction(self, it, sample, active=True):
        """Sample a light (``lights``) or a direction in a stratum (``strata``)."""
        if self.mode == "lights":
            idx, pmf = self._ldistr.sample_pmf(sample.x, active)
            ok = active & (pmf > 0) & (not self._black)
            d = gather3(mi.Vector3f, self._ldir, idx, ok)
            power = gather3(mi.Color3f, self._lpow, idx, ok)
            ds = self._direction_sample(it, d, dr.select(ok, pmf, 0.0),
                                        mi.Point2f(mi.Float(idx), 0.0), True)
            weight = dr.select(ok, power * self._s() / dr.maximum(pmf, 1e-30), 0.0)
            return ds, mi.Color3f(weight)
        w = self.width
        idx, x, y = self._pick_patch(sample, active)
        ok = active & (not self._black_strata)
        patch = gather1(self._porder, idx, ok)
        k = patch // w
        i = patch - k * w
        corners = self._corners(k, i, ok)
        st, _ = mi.warp.square_to_bilinear(*corners, mi.Point2f(x, y))
        u = (mi.Float(i) + st.x + 0.5) / w
        u = u - dr.floor(u)
        z_top = gather1(self._zrow, k, ok)
        z_bot = gather1(self._zrow, k + 1, ok)
        # sin^2 = (1 - cos)(1 + cos), each factor exact near its pole (where 1 - cos^2 rounds
        # to 0 and would put every sample close to the pole on it)
        dz = z_top - z_bot
        cos_t = dr.clip(z_top - dz * st.y, -1.0, 1.0)
        sin_t = dr.safe_sqrt(((1.0 - z_top) + dz * st.y) * ((1.0 + z_bot) + dz * (1.0 - st.y)))
        sin_p, cos_p = dr.sincos(u * dr.two_pi)
        d_local = mi.Vector3f(sin_t * sin_p, cos_t, -sin_t * cos_p)
        # The density where the direction landed, exactly what pdf_direction returns; it is
        # continuous, so float rounding at a patch's edge changes it by rounding only.
        pdf = self._patch_pdf(d_local, ok)
        ok &= pdf > 0
        d = self._to_world_dir(d_local)
        v = dr.safe_acos(cos_t) * dr.inv_pi
        ds = self._direction_sample(it, d, dr.select(ok, pdf, 0.0), mi.Point2f(u, v), False)
        weight = dr.select(ok, self._lookup(d_local, ok) * self._s() / dr.maximum(pdf, 1e-30),
                           0.0)
        return ds, mi.Color3f(weight)

    def _to_world_dir(self, d_local):
        return self.m_to_world @ mi.Vector3f(d_local)

    def pdf_direction(self, it, ds, active=True):
        """Solid-angle density of :meth:`sample_direction` (0 for the delta lights)."""
        if self.mode == "lights":
            return mi.Float(0.0)
        d = self._to_local @ mi.Vector3f(ds.d)
        return self._patch_pdf(d, active & (not self._black_strata))

    def _corners(self, k, i, active):
        """Normalised vertex luminances ``(v00, v10, v01, v11)`` of patch ``(k, i)``."""
        row = self.width + 1
        i00 = k * row + i
        return (gather1(self._vertex, i00, active), gather1(self._vertex, i00 + 1, active),
                gather1(self._vertex, i00 + row, active),
                gather1(self._vertex, i00 + row + 1, active))

    def _patch_pdf(self, d_local, active):
        """Solid-angle density of ``strata`` sampling in local direction ``d_local``: the
        texel luminances interpolated bilinearly in ``(x, cos theta)`` over the total mass
        (see :func:`~mi_tspenv.render.envtexture.patch_tables`)."""
        w, h = self.width, self.height
        u = dr.atan2(d_local.x, -d_local.z) * dr.inv_two_pi
        x = u - 0.5 / w
        x = (x - dr.floor(x)) * w
        i = dr.minimum(mi.UInt32(x), w - 1)
        s = dr.clip(x - mi.Float(i), 0.0, 1.0)
        z = dr.clip(d_local.y, -1.0, 1.0)
        k = dr.minimum(mi.UInt32(dr.safe_acos(z) * ((h - 1) * dr.inv_pi)), h - 2)
        z_top = gather1(self._zrow, k, active)
        z_bot = gather1(self._zrow, k + 1, active)
        t = dr.clip((z_top - z) / (z_top - z_bot), 0.0, 1.0)
        v00, v10, v01, v11 = self._corners(k, i, active)
        q = dr.lerp(dr.lerp(v00, v10, s), dr.lerp(v01, v11, s), t)
        return dr.select(active, q, 0.0)

    def eval_direction(self, it, ds, active=True):
        """Irradiance of the light of ``ds`` (``lights``) or radiance toward ``-ds.d``."""
        if self.mode == "lights":
            idx = mi.UInt32(ds.uv.x)
            ok = active & (idx < self._lcount) & (not self._black)
            return dr.select(ok, gather3(mi.Color3f, self._lpow, idx, ok) * self._s(), 0.0)
        d = self._to_local @ mi.Vector3f(ds.d)
        return dr.select(active, self._lookup(d, active) * self._s(), 0.0)

    def sample_ray(self, time, sample1, sample2, sample3, active=True):
        """A ray from the emitter toward the scene (for light tracing)."""
        if not self._placed:
            raise RuntimeError(UNPLACED)
        it = zeros_like_struct(mi.Interaction3f)
        it.p = self._center_p
        ds, weight = self.sample_direction(it, sample3, active)
        offset = mi.warp.square_to_uniform_disk_concentric(sample2)
        perp = mi.Frame3f(ds.d).to_world(mi.Vector3f(offset.x, offset.y, 0.0))
        origin = it.p + (perp + ds.d) * self._radius_f
        ray = mi.Ray3f(origin, -ds.d, time, no_wavelengths())
        return ray, mi.Color3f(weight * (dr.pi * dr.square(self._radius_f)))

    def sample_position(self, time, sample, active=True):
        """Not available for an infinite emitter (NaN density, as ``envmap``)."""
        return zeros_like_struct(mi.PositionSample3f), mi.Float(dr.nan)

    def pdf_position(self, ps, active=True):
        """Not available for an infinite emitter."""
        return mi.Float(0.0)

    def sample_wavelengths(self, si, sample, active=True):
        """RGB variants: no wavelengths; the weight is the radiance toward ``-si.wi``."""
        return no_wavelengths(), self.eval(si, active)

    def bbox(self):
        """An infinite emitter has no bounding box (an invalid one, as ``envmap``)."""
        return mi.ScalarBoundingBox3f()

    def to_string(self) -> str:
        """Short description."""
        return (f"TspEnvmap[filename={self.spec!r}, method={self.method!r}, mode={self.mode!r}, "
                f"frame={self.frame_index}/{len(self.sequence)}, lights={self.n}, "
                f"res={self.width}x{self.height}]")

    # ------------------------------------------------------------------ for the integrator

    def light_tables(self):
        """The current light set for :mod:`~mi_tspenv.render.integrator`.

        Returns
        -------
        directions
            Flat float table of the ``N`` world-space unit directions (3 floats each).
        power
            Flat float table of the ``N`` powers (RGB, without ``scale``).
        count
            ``N``, as an opaque ``UInt32`` in JIT variants.
        n
            ``N`` as a Python int.
        """
        return self._ldir, self._lpow, self._lcount, self.n

    def total_power(self) -> np.ndarray:
        """Sum of the current lights' powers times ``scale``, ``(3,)``."""
        return self.frame_lights.lights.total_power() * self.scale


_CLASSES: dict[str, type] = {}


def emitter_class() -> type:
    """The ``tspenvmap`` class of the active variant: :class:`TspEnvmap`'s methods on its
    ``mi.Emitter`` (nanobind classes take a single base, so the methods are copied)."""
    variant = mi.variant()
    if variant not in _CLASSES:
        body = {k: v for k, v in vars(TspEnvmap).items() if k not in ("__dict__", "__weakref__")}
        _CLASSES[variant] = type("TspEnvmap", (mi.Emitter,), body)
    return _CLASSES[variant]


def is_tspenvmap(obj) -> bool:
    """Whether ``obj`` is a ``tspenvmap`` emitter (of any variant)."""
    return isinstance(obj, tuple(_CLASSES.values()))
