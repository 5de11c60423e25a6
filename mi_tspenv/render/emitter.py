"""The ``tspenvmap`` emitter: an environment sequence lit through its light sets.

.. list-table:: Parameters (also in ``docs/plugins.md``)
   :header-rows: 1

   * - Parameter
     - Type
     - Default
     - Description
     - Traversable
   * - ``filename``
     - string
     - (required)
     - The sequence: a built-in, a printf pattern, a folder or one ``.exr``/``.hdr`` file.
     - no
   * - ``frame``
     - integer
     - ``0``
     - The frame shown; changing it never reloads the scene nor recompiles.
     - yes, not differentiable
   * - ``method``
     - string
     - ``tsp``
     - ``tsp``, ``mediancut``, ``sis``, ``hsw``, ``q2tree`` or ``sts``.
     - no
   * - ``mode``
     - string
     - ``lights``
     - ``lights`` (one delta light per stratum) or ``strata`` (continuous, unbiased).
     - no
   * - ``warp``
     - string
     - ``conditional``
     - ``strata``: ``conditional``, ``hierarchical``, ``nested`` or ``patches``
       (:mod:`~mi_tspenv.render.stratawarp`).
     - no
   * - ``order``
     - string
     - ``rows``
     - ``strata``, ``nested`` and ``patches``: ``rows``, ``id``, ``id-morton`` or ``morton``
       (patch order of the CDF).
     - no
   * - ``hold``
     - float
     - ``0``
     - ``strata``: keep an earlier frame's density while its variance factor is at most
       ``1 + hold`` (mixed with the current one's); ``0``: off.
     - no
   * - ``window``
     - integer
     - ``1``
     - ``strata``: sample the mean of the normalised densities of the last ``window`` frames
       (the current one included; fewer at the start); ``1``: the current frame's.
     - no
   * - ``scale``
     - float
     - ``1``
     - Radiance scale.
     - yes, opaque (no recompilation)
   * - ``to_world``
     - transform
     - identity
     - Orientation, as ``envmap``'s.
     - yes, opaque (no recompilation)
   * - ``resolution``
     - string
     - as read
     - ``WxH``: resample the frames.
     - no
   * - ``n_frames``
     - integer
     - ``0`` (120)
     - Frame count of a built-in sequence.
     - no
   * - ``n_lights``
     - integer
     - ``0``
     - Light budget; ``0``: the method's own count.
     - no
   * - ``params``
     - string
     - ``""``
     - Method parameters packed as ``k=v,k=v`` or JSON (older form of the next row).
     - no
   * - any other name
     - boolean, integer, float, string
     - the method's
     - One method parameter, e.g. ``<integer name="n_superpixels" value="300"/>``.
     - no
   * - ``cache_dir``
     - string
     - ``""``
     - ``none``: no light-set store on disk (a path: see below).
     - no

.. code-block:: xml

    <emitter type="tspenvmap" id="env">
        <string name="filename" value="flame"/>
        <integer name="frame" value="0"/>          <!-- params["env.frame"] -->
        <string name="mode" value="strata"/>
        <integer name="n_superpixels" value="300"/> <!-- a parameter of tsp -->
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
    By default the first sample number gives ``cos theta`` through the density's marginal, the
    second the longitude through its conditional at that ``cos theta`` (both exact): a warp
    continuous in the sample and in the frame, so a small change of the frame moves every
    sample a little (fixed seed: less flicker, E(t) 0.69-0.95 x ``envmap``'s). Ordering a CDF
    by stratum (``warp=nested`` or ``patches`` with ``order=id``, the light's persistent id) is
    available and measured to flicker more
    (:mod:`~mi_tspenv.studies.strata_study`). Stock integrators (``direct``, ``path``,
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
    gather3,
    is_jit,
    matrix4,
    no_wavelengths,
    opaque,
    opaque_array,
    opaque_transform,
    opaque_uint,
    param_float,
    param_uint,
    read_scalar,
    zeros_like_struct,
)
from .options import parse_params, parse_resolution
from .stratawarp import (
    DEFAULT_ORDER,
    DEFAULT_WARP,
    ORDERS,
    WARPS,
    StrataWarp,
    mixture_variance,
    stratum_ranks,
)

#: Emitter modes.
MODES = ("lights", "strata")
#: Distance of the emitter until :meth:`TspEnvmap.set_scene` gives the scene's bounding sphere.
DEFAULT_RADIUS = 1e6
#: Share of ``strata`` samples drawn from the current frame's density while ``hold`` keeps an
#: earlier one (so the mixture covers every direction the current frame lights).
HOLD_MIX = 0.25
#: Why light tracing fails on an emitter that was never given its scene.
UNPLACED = ("tspenvmap: light tracing (sample_ray, e.g. ptracer) needs the scene's bounding "
            "sphere, which Mitsuba does not give Python emitters: load the scene with "
            "mi_tspenv.render.scene.load_scene, or call mi_tspenv.render.scene.attach(scene) "
            "after mi.load_file/mi.load_dict")


#: The emitter's own properties; every other one is a parameter of the method.
OWN_PROPERTIES = ("filename", "frame", "method", "mode", "warp", "order", "hold", "window",
                  "scale",
                  "to_world", "resolution", "n_frames", "n_lights", "params", "cache_dir")


def method_params(props) -> dict:
    """The method's parameters: the packed ``params`` string (``"k=v,k=v"`` or JSON) and every
    boolean, integer, float or string property that is not the emitter's own.

    Raises
    ------
    ValueError
        For a property of another type, or a parameter given both ways with two values.
    """
    packed = parse_params(props.get("params", ""))
    scalar = (mi.Properties.Type.Bool, mi.Properties.Type.Integer, mi.Properties.Type.Float,
              mi.Properties.Type.String)
    typed = {}
    for key in props.keys():
        if key in OWN_PROPERTIES:
            continue
        if props.type(key) not in scalar:
            raise ValueError(f"tspenvmap: property {key!r}: a method parameter is a boolean, "
                             "integer, float or string")
        typed[key] = props[key]
        if key in packed and packed[key] != typed[key]:
            raise ValueError(f"tspenvmap: {key!r} is {typed[key]!r} as a property and "
                             f"{packed[key]!r} in params")
    return {**packed, **typed}


def check_params(method: str, params: dict) -> None:
    """Fail early (ValueError, one line) on a parameter the method does not take."""
    from .. import methods

    if method in methods.ONLINE:
        try:
            methods.OnlineSampler(method, **params)
        except (TypeError, ValueError) as e:
            raise ValueError(f"tspenvmap: params: {e}") from None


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
        self.warp = str(props.get("warp", DEFAULT_WARP))
        if self.warp not in WARPS:
            raise ValueError(f"warp: unknown {self.warp!r} (choose from {', '.join(WARPS)})")
        self.order = str(props.get("order", DEFAULT_ORDER))
        if self.order not in ORDERS:
            raise ValueError(f"order: unknown {self.order!r} (choose from {', '.join(ORDERS)})")
        self.hold = float(props.get("hold", 0.0))
        if not self.hold >= 0:
            raise ValueError(f"hold: must be >= 0, got {self.hold}")
        self.window = int(props.get("window", 1))
        if self.window < 1:
            raise ValueError(f"window: must be >= 1, got {self.window}")
        if self.window > 1 and self.hold > 0:
            raise ValueError("tspenvmap: hold and window exclude each other (give one)")
        self._holds: dict[int, int] = {}
        self._tables: dict[int, envtexture.PatchTables] = {}
        #: The frame whose density ``strata`` mode keeps (``hold``), or the current one.
        self.held_frame = -1
        self.resolution = parse_resolution(props.get("resolution", ""))
        self.n_frames = int(props.get("n_frames", 0))
        self.n_lights = int(props.get("n_lights", AUTO))
        self.params = method_params(props)
        self.cache_dir = scene_store_dir(str(props.get("cache_dir", "")))

        from ..generators import GENERATORS

        extra = {"n_frames": self.n_frames} if self.n_frames and self.spec in GENERATORS else {}
        self.sequence = load_sequence(self.spec, self.resolution, **extra)
        check_params(self.method, self.params)
        self.lights = sequence_lights(self.sequence, self.method, self.params, self.n_lights,
                                      self.cache_dir)
        first = min(max(int(props.get("frame", 0)), 0), len(self.sequence) - 1)
        h = self.sequence[first].shape[0]  # the frame shown first: read once (shards of A:B)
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
        self._center_p = opaque_array(mi.Point3f, center)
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
        # in place: mi.traverse keeps this object, so a new one would not see later changes
        world = opaque_transform(m)
        self.m_to_world.matrix = world.matrix
        self.m_to_world.inverse_transpose = world.inverse_transpose
        self._to_local = opaque_transform(np.linalg.inv(m))

    def set_frame_lights(self, t: int, frame_lights, image: np.ndarray | None = None) -> None:
        """Show frame ``t`` lit by a given light set: the public way to hand the emitter one.

        Parameters
        ----------
        t
            The frame index (``frame_index`` becomes ``t``; the traversable ``frame`` is left
            as it is).
        frame_lights
            The frame's :class:`~mi_tspenv.lights.FrameLights` (e.g. read from a store).
        image
            ``(H, W, 3)`` radiance shown as the background and sampled in ``strata`` mode;
            None: the sequence's frame ``t``.
        """
        self._load_frame(t, frame_lights, image)

    def _load_frame(self, t: int, frame_lights=None, image: np.ndarray | None = None) -> None:
        n = len(self.sequence)
        if not 0 <= t < n:
            raise ValueError(f"frame: {t} is outside the sequence {self.spec!r} (0..{n - 1})")
        start, computed = time.perf_counter(), self.lights.computed
        self.frame_lights = self.lights[t] if frame_lights is None else frame_lights
        self.frame_image = self.sequence[t] if image is None else clean_frame(image)[0]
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
        t = self.frame_index
        earlier = tuple(self._patch_tables(s) for s in range(t - 1, max(t - self.window, -1), -1))
        self._cur = self._warp_of(self.frame_image, self.frame_lights, earlier)
        #: P(stratum) of ``strata`` sampling (of the current frame's density).
        self.stratum_probability = self._cur.stratum_probability
        self._black_strata = self._cur.black
        self._held = None
        if self.hold > 0 and not self._cur.black:
            self.held_frame = self._held_frame(self.frame_index)
            t = self.held_frame  # the current frame's own density when it is the held one,
            # so that the warp keeps its form (the mixture) from frame to frame
            self._held = (self._cur if t == self.frame_index else
                          self._warp_of(self.sequence[t], self.lights[t]))

    def _warp_of(self, image: np.ndarray, fl, earlier=()) -> StrataWarp:
        h = self.height
        labels = fl.labels
        if labels is None or labels.shape != (h, 2 * h):
            labels = (nearest_labels(fl.lights.directions, h) if len(fl.lights)
                      else np.zeros((h, 2 * h), np.int32))
        return StrataWarp(image, stratum_ranks(labels, fl.lights.ids), self.warp, self.order,
                          earlier)

    def _held_frame(self, t: int) -> int:
        """The frame whose density ``strata`` mode keeps at frame ``t`` (``hold``): scanning
        from frame 0, a frame's density is kept while its mixture variance with the current
        frame's (:func:`~mi_tspenv.render.stratawarp.mixture_variance`) stays at most
        ``1 + hold``, so the held frame depends on ``t`` alone, not on the order frames are
        visited in."""
        self._holds.setdefault(0, 0)
        s = max(k for k in self._holds if k <= t)
        while s < t:
            s += 1
            held = self._holds[s - 1]
            m = self._patch_masses(s)
            good = (m.sum() > 0 and mixture_variance(m, self._patch_masses(held), HOLD_MIX)
                    <= 1.0 + self.hold)
            self._holds[s] = held if good else s
        return self._holds[t]

    def _patch_masses(self, t: int) -> np.ndarray:
        return self._patch_tables(t).mass.ravel()

    def _patch_tables(self, t: int) -> envtexture.PatchTables:
        """The patch tables of the sequence's frame ``t`` (the last few cached)."""
        if t not in self._tables:
            if len(self._tables) > max(4, self.window):
                self._tables.pop(max(self._tables, key=lambda k: abs(k - t)))
            self._tables[t] = envtexture.patch_tables(self.sequence[t])
        return self._tables[t]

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
        ok = active & (not self._black_strata)
        if self._held is None:
            d_local = self._cur.sample(sample, ok)
        else:  # the held frame's density, or (share HOLD_MIX) the current one's
            use_held = sample.x < 1.0 - HOLD_MIX
            x = dr.select(use_held, sample.x / (1.0 - HOLD_MIX),
                          (sample.x - (1.0 - HOLD_MIX)) / HOLD_MIX)
            s2 = mi.Point2f(dr.minimum(x, 1.0 - 1e-7), sample.y)
            d_local = dr.select(use_held, self._held.sample(s2, ok & use_held),
                                self._cur.sample(s2, ok & ~use_held))
        # The density where the direction landed, exactly what pdf_direction returns; it is
        # continuous, so float rounding at a patch's edge changes it by rounding only.
        pdf = self._strata_pdf(d_local, ok)
        ok &= pdf > 0
        d = self._to_world_dir(d_local)
        u = dr.atan2(d_local.x, -d_local.z) * dr.inv_two_pi
        uv = mi.Point2f(u - dr.floor(u), dr.safe_acos(d_local.y) * dr.inv_pi)
        ds = self._direction_sample(it, d, dr.select(ok, pdf, 0.0), uv, False)
        weight = dr.select(ok, self._lookup(d_local, ok) * self._s() / dr.maximum(pdf, 1e-30),
                           0.0)
        return ds, mi.Color3f(weight)

    def _strata_pdf(self, d_local, active):
        pdf = self._cur.pdf(d_local, active)
        if self._held is None:
            return pdf
        return dr.fma(1.0 - HOLD_MIX, self._held.pdf(d_local, active), HOLD_MIX * pdf)

    def _to_world_dir(self, d_local):
        return self.m_to_world @ mi.Vector3f(d_local)

    def pdf_direction(self, it, ds, active=True):
        """Solid-angle density of :meth:`sample_direction` (0 for the delta lights)."""
        if self.mode == "lights":
            return mi.Float(0.0)
        d = self._to_local @ mi.Vector3f(ds.d)
        return self._strata_pdf(d, active & (not self._black_strata))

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
