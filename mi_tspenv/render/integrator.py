"""The ``manylights`` integrator: a path tracer that lights with every light of a light set.

.. code-block:: xml

    <integrator type="manylights">
        <integer name="max_depth" value="2"/>          <!-- 2: direct light; -1: unlimited -->
        <integer name="rr_depth" value="5"/>           <!-- Russian roulette from this depth -->
        <boolean name="hide_emitters" value="false"/>  <!-- camera rays see no emission -->
        <boolean name="light_set_only" value="false"/> <!-- the light set alone, direct only -->
    </integrator>

It is Mitsuba's ``path`` (same depth convention, Russian roulette, next-event estimation of the
scene's other emitters with power-heuristic MIS), except for how the ``tspenvmap`` emitter's
light lands on a surface. At every path vertex the environment's direct light is split between
two estimators by a partition of unity over directions:

**The light set** (next-event estimation over *every* light, one shadow ray each, no random
numbers). A light set approximates the integral of the BSDF times the environment over the
sphere by a quadrature: stratum ``k`` of solid angle ``W_k`` contributes ``f(d_k) E_k V(d_k)``,
its power ``E_k`` times the BSDF and visibility at its direction ``d_k``. The error of this sum
is small where the BSDF lobe is wide against the strata and large (highlights that are copies
of the lights) where it is narrow.

**BSDF sampling** of the continuous environment: the path's BSDF-sampled ray that escapes sees
the frame's radiance (``eval``, the same texel lookup as Mitsuba's ``envmap``).

*What MIS means for a delta light set.* The light set is read as a stratified sampler that
places one sample in each stratum, drawn in proportion to the stratum's radiance (what a
light's power and direction summarise), so its sample density at a direction ``w`` is
``p_L(w) = Y(w) / Phi_k``: the luminance the environment shows there (``eval``, what the
BSDF-sampled ray sees) over the luminous power of the stratum ``k`` that holds ``w``
(:func:`stratum_densities`). A light's own weight uses its stratum's mean density under that
distribution, ``sum Y^2 dw / Phi_k^2`` (``1 / W_k``, the inverse solid angle, for a uniform
stratum). The BSDF sampler has its density ``p_B(w)``. Where the environment is bright the
light set takes it, where it is dim BSDF sampling may: an escaping sample carries at most
``f Phi_k / 2`` (the maximum over ``Y`` of ``Y w_B``), so no fireflies. (An earlier version took
``p_L = 1 / W_k``, the density of a *uniform* draw in the stratum: in a large stratum that
holds a small bright source it handed the source to BSDF sampling, whose rare hits on it are
fireflies. ``python -m mi_tspenv.cli.pathcheck --glossy``: ``flame`` on ``scenes/spheres.xml``
at 1 spp, RMSE 0.151 and E(t) 0.0109 against the light set alone's 0.028 and 0.0025.) Per
BSDF (its flags at the shading point):

- *no glossy component* (diffuse): the light set alone (weight 1). Diffuse pixels stay
  deterministic and free of noise, as the paper's protocol wants, and flicker only with the
  light sets.
- *a glossy component* (rough conductor, rough plastic, ...): the power heuristic,
  ``w_B = p_B^2 / (p_B^2 + p_L^2)`` and ``w_L = 1 - w_B``, over the whole BSDF value ``f``
  (its diffuse part too: away from the glossy peak ``p_B`` is small against ``p_L``, except
  in the dim parts of a stratum, where BSDF sampling takes a share of little light). The light
  set adds ``w_L f(d_k) E_k V(d_k)`` per light (``w_L`` from the light's own density), the
  escaping BSDF sample ``w_B(w) f(w) L(w) / p_B(w)``. Narrow lobes (``p_B`` large) are left
  to BSDF sampling, wide ones to the light set. One BSDF call per light, as without MIS.
- *delta* components (mirror, glass): BSDF sampling alone (the light set has no measure there).

Because ``w_L + w_B = 1`` at every direction, the sum is *consistent*: the BSDF-sampling part
is an unbiased estimate of its share of the integral, and the light-set part is a Riemann sum
of its share that converges as the strata shrink (``w_L -> 1`` then, for any finite ``p_B``);
the only bias left is the light set's own quadrature error, the same as the paper's ``direct``
lighting. The diffuse split adds no noise where the old integrator had none.

Beyond the first vertex (``max_depth > 2``), the path continues by sampling the whole BSDF
(indirect light), with the same light-set NEE at every vertex, so a diffuse surface seen in a
mirror or through glass is lit by the light set too. Area, point, spot and other infinite
emitters of the scene are sampled as in ``path`` (one of them picked uniformly per vertex) and
weighted against BSDF sampling with the power heuristic.

``light_set_only`` gives the original, purely deterministic integrator: the light set alone at
the first hit, plus the background and directly seen emitters (for studies of light sets that
want no BSDF sampling at all).

The film's pixel-sample positions and the BSDF samples come from the render's sampler, so a
render is deterministic for a fixed seed. In JIT variants the lights are visited by a symbolic
``dr.while_loop`` over an opaque light count (and the path by another), so the kernel compiles
once and is reused for every frame and every light count. In ``scalar_rgb`` the same code runs
as Python loops per ray: correct but slow (tiny images only).
"""

from __future__ import annotations

import drjit as dr
import mitsuba as mi
import numpy as np

from .jit import float_table, gather1, gather3, is_jit, lnot, matrix4, uint_table


def find_lightset_emitter(scene):
    """The scene's ``tspenvmap`` emitter (the Python object).

    Raises
    ------
    ValueError
        When the scene has none.
    """
    from .emitter import is_tspenvmap

    env = scene.environment()
    if is_tspenvmap(env):
        return env
    for e in scene.emitters():
        if is_tspenvmap(e):
            return e
    raise ValueError("manylights: the scene has no tspenvmap emitter (a light set to sum)")


def mis_weight(pdf_a, pdf_b):
    """Power heuristic of strategy ``a`` against ``b`` (0 where it is not finite)."""
    a2 = dr.square(pdf_a)
    w = a2 / (a2 + dr.square(pdf_b))
    return dr.select(dr.isfinite(w), w, 0.0)


#: Rec. 709 luminance of linear RGB (what the MIS densities of the light set weigh).
LUMINANCE = np.array([0.2126, 0.7152, 0.0722])


def stratum_densities(env) -> tuple[np.ndarray, np.ndarray]:
    """The light set's sample densities: per light, and the per-pixel factor of a direction's.

    The light set is read as one sample per stratum drawn in proportion to the stratum's
    radiance (what a light's power and direction summarise), so its density at a direction
    ``w`` of stratum ``k`` is ``p_L(w) = Y(w) / Phi_k``: the luminance the environment shows
    there over the stratum's luminous power ``Phi_k = sum Y dw`` (pixels). A light's own density
    is its stratum's mean density under that same distribution, ``sum Y^2 dw / Phi_k^2``
    (``1 / W_k`` for a uniform stratum; ``1 / W_k`` for a stratum without light).

    Returns
    -------
    per_light
        ``(N,)`` float64, each light's density.
    inverse_power
        ``(H * W,)`` float64, ``1 / Phi_k`` of the stratum of each environment pixel (strata
        from the light set's labels, or each pixel's nearest light where it has none); a huge
        value for a stratum without light (what shows there is left to the light set, which
        has nothing: BSDF sampling gets no weight there).
    """
    from ..sphere import pixel_solid_angles
    from .emitter import nearest_labels

    ls, h = env.frame_lights.lights, env.height
    if env.n == 0:
        return np.zeros(1), np.zeros(h * 2 * h)
    labels = env.frame_lights.labels
    if labels is None or labels.shape != (h, 2 * h) or labels.min() < 0 or labels.max() >= env.n:
        labels = nearest_labels(ls.directions, h)
    labels = np.asarray(labels).ravel()
    uniform = 1.0 / np.maximum(ls.solid_angle, 1e-12)
    image = np.asarray(env.frame_image)
    if image.shape[:2] == (h, 2 * h):
        lum = np.maximum(image.reshape(-1, 3).astype(np.float64) @ LUMINANCE, 0.0)
        dw = pixel_solid_angles(h).ravel()
        phi = np.bincount(labels, lum * dw, minlength=env.n)
        phi2 = np.bincount(labels, lum * lum * dw, minlength=env.n)
    else:  # a frame handed over at another resolution: the lights' powers, uniform strata
        phi = np.maximum(ls.power @ LUMINANCE, 0.0)
        phi2 = phi * phi * uniform
    lit = phi > 0.0
    safe = np.where(lit, phi, 1.0)
    per_light = np.where(lit, phi2 / (safe * safe), uniform)
    return per_light, np.where(lit, 1.0 / safe, UNLIT)[labels]


#: ``1 / Phi`` of a stratum without light (:func:`stratum_densities`).
UNLIT = 1e30


class _Tables:
    """Dr.Jit tables of one light set for the integrator (rebuilt when the light set changes)."""

    def __init__(self, env, scene) -> None:
        self.key = env.light_tables()[0]
        per_light, inverse_power = stratum_densities(env)
        self.light_density = float_table(per_light)
        self.inverse_power = float_table(inverse_power)
        rot = matrix4(env.m_to_world)[:3, :3]
        self.to_local = float_table(np.linalg.inv(rot))
        self.rows = light_rows(env)
        self.width, self.height = env.width, env.height
        others = [e for e in scene.emitters() if e is not env]
        self.n_others = len(others)
        if is_jit():
            index = [i for i, e in enumerate(scene.emitters()) if e is not env]
            self.others = uint_table(np.array(index or [0]))
        else:
            self.others = others

    def direction_density(self, d, lum, active):
        """``p_L`` at world direction ``d`` where the environment shows luminance ``lum``
        (without ``scale``): ``lum / Phi_k`` (:func:`stratum_densities`)."""
        m = [gather1(self.to_local, mi.UInt32(i) if is_jit() else i, active) for i in range(9)]
        x = m[0] * d.x + m[1] * d.y + m[2] * d.z
        y = m[3] * d.x + m[4] * d.y + m[5] * d.z
        z = m[6] * d.x + m[7] * d.y + m[8] * d.z
        w, h = self.width, self.height
        u = dr.atan2(x, -z) * dr.inv_two_pi
        u = u - dr.floor(u)
        v = dr.safe_acos(y / dr.maximum(dr.sqrt(x * x + y * y + z * z), 1e-30)) * dr.inv_pi
        c = dr.minimum(mi.UInt32(u * w), w - 1)
        r = dr.minimum(mi.UInt32(v * h), h - 1)
        return lum * gather1(self.inverse_power, r * w + c, active)


def luminance(c):
    """Rec. 709 luminance of an RGB colour."""
    r, g, b = (float(x) for x in LUMINANCE)
    return r * c[0] + g * c[1] + b * c[2]


#: Class name of Mitsuba's ``diffuse`` BSDF, whose value the light loop computes itself.
LAMBERTIAN = "SmoothDiffuse"


def lambertian_mask(scene, bsdf, active):
    """Lanes whose BSDF is Mitsuba's plain ``diffuse`` (JIT: compared by pointer)."""
    if not is_jit():
        return bool(active) and bsdf.class_name() == LAMBERTIAN
    mask = mi.Bool(False)
    seen = []
    for shape in scene.shapes():
        b = shape.bsdf()
        if b is not None and b.class_name() == LAMBERTIAN and not any(b is x for x in seen):
            seen.append(b)
            mask |= bsdf == mi.BSDFPtr(b)
    return active & mask


def light_rows(env):
    """JIT: the light set as one flat table of 8 floats per light (direction, 0, power, 0), so
    that a light's direction and power are two 4-float packet gathers instead of six scalar
    ones from :meth:`~mi_tspenv.render.emitter.TspEnvmap.light_tables`' tables (the same
    values); None in scalar variants.

    (The padding stays 0: the MIS density put there instead of its own gather made the frame
    slower, 1.10-1.17x, a value held across the BSDF call.)
    """
    if not is_jit():
        return None
    dirs, power, _, n = env.light_tables()
    rows = np.zeros((max(n, 1), 8), np.float32)
    rows[:, 0:3] = np.asarray(dirs, np.float32).reshape(-1, 3)[: len(rows)]
    rows[:, 4:7] = np.asarray(power, np.float32).reshape(-1, 3)[: len(rows)]
    return float_table(rows)


def light_loop(scene, si, bsdf, env, active, glossy=False, light_density=None, rows=None):
    """Sum over every light of ``env`` of BSDF x power x visibility, one shadow ray each.

    Where ``glossy`` is set, the BSDF is weighted by ``1 - w_B`` (the power heuristic of BSDF
    sampling against the light set, ``light_density`` per light). A
    plain ``diffuse`` BSDF is evaluated here without a call into the BSDF (the same arithmetic
    as Mitsuba's: reflectance / pi x cos); lights below the horizon cast no shadow ray.
    ``rows`` (JIT) is :func:`light_rows` of ``env``: the same values, read in fewer gathers.
    """
    dirs, power, count, n = env.light_tables()
    if n == 0 or (not is_jit() and not active):
        return mi.Color3f(0.0)
    jit = is_jit()
    ctx = mi.BSDFContext()
    lamb = lambertian_mask(scene, bsdf, active) & (si.wi.z > 0.0)
    albedo = (dr.select(lamb, mi.Color3f(bsdf.eval_diffuse_reflectance(si, lamb)) * dr.inv_pi,
                        0.0) if (jit or lamb) else mi.Color3f(0.0))
    other = active & lnot(lamb)

    def body(i, acc):
        if rows is None:
            d = gather3(mi.Vector3f, dirs, i, active)
        else:
            d = mi.Vector3f(dr.gather(mi.Vector4f, rows, 2 * i, active).xyz)
        wo = si.to_local(d)
        f = dr.select(wo.z > 0.0, albedo * wo.z, 0.0)
        if jit or other:
            if glossy is False:
                fo = mi.Color3f(bsdf.eval(ctx, si, wo, other))
            else:
                fo, pdf = bsdf.eval_pdf(ctx, si, wo, other)
                g = other & glossy
                if jit or g:
                    wl = 1.0 - mis_weight(pdf, gather1(light_density, i, g))
                    fo = dr.select(g, fo * wl, fo)
                fo = mi.Color3f(fo)
            f = dr.select(other, fo, f)
        lit = active & dr.any(f != 0.0)
        occluded = scene.ray_test(si.spawn_ray(d), lit)
        if rows is None:
            e = gather3(mi.Color3f, power, i, lit)
        else:
            e = mi.Color3f(dr.gather(mi.Vector4f, rows, 2 * i + 1, lit).xyz)
        acc += dr.select(lit & lnot(occluded), f * e, 0.0)
        return i + 1, acc

    if not jit:
        acc = mi.Color3f(0.0)
        for i in range(n):
            _, acc = body(i, acc)
    else:
        _, acc = dr.while_loop(state=(mi.UInt32(0), mi.Color3f(0.0)),
                               cond=lambda i, acc: active & (i < count),
                               body=body, labels=("i", "acc"))
    return acc * (env.m_scale if jit else env.scale)

class ManyLights:
    """Mitsuba integrator ``manylights`` (see the module documentation).

    :func:`integrator_class` puts its methods on the active variant's ``mi.SamplingIntegrator``.
    """

    def __init__(self, props: mi.Properties) -> None:
        mi.SamplingIntegrator.__init__(self, props)
        self.hide_background = bool(props.get("hide_emitters", False))
        self.max_depth = int(props.get("max_depth", 2))
        self.rr_depth = int(props.get("rr_depth", 5))
        self.light_set_only = bool(props.get("light_set_only", False))
        if self.max_depth < -1:
            raise ValueError(f"manylights: max_depth must be -1 (unlimited) or >= 0, "
                             f"not {self.max_depth}")
        if self.rr_depth < 1:
            raise ValueError(f"manylights: rr_depth must be >= 1, not {self.rr_depth}")
        self._tables = None

    def tables(self, env, scene) -> _Tables:
        """The light set's tables, rebuilt when ``env`` has a new light set or transform."""
        key = env.light_tables()[0]
        if self._tables is None or self._tables.key is not key:
            self._tables = _Tables(env, scene)
        return self._tables

    def sample(self, scene, sampler, ray, medium=None, active=True):
        """Radiance along ``ray`` (see the module documentation)."""
        env = find_lightset_emitter(scene)
        if self.max_depth == 0:
            return mi.Spectrum(0.0), active, []
        if self.light_set_only:
            return mi.Spectrum(self.sample_light_set_only(scene, ray, env, active)), active, []
        tab = self.tables(env, scene)
        state = self._initial_state(ray, active)
        if is_jit():
            # the sampler is loop state: each vertex draws new numbers (a sampler left out of
            # the state hands every vertex the same ones)
            state = dr.while_loop(
                state=(sampler, *state), cond=lambda _, *s: s[0],
                body=lambda smp, *s: (smp, *self._vertex(scene, smp, env, tab, s)),
                labels=("sampler", *self._STATE))[1:]
        else:
            while state[0]:
                state = self._vertex(scene, sampler, env, tab, state)
        return mi.Spectrum(state[1]), active, []

    _STATE = ("active", "result", "ray", "throughput", "env_weight", "eta", "depth", "prev_si",
              "prev_pdf", "prev_delta", "env_mis")

    def _initial_state(self, ray, active):
        if is_jit():
            return (mi.Bool(active), mi.Color3f(0.0), mi.Ray3f(ray), mi.Color3f(1.0),
                    mi.Color3f(0.0 if self.hide_background else 1.0), mi.Float(1.0),
                    mi.UInt32(0), dr.zeros(mi.SurfaceInteraction3f), mi.Float(1.0),
                    mi.Bool(True), mi.Bool(False))
        return (bool(active), mi.Color3f(0.0), mi.Ray3f(ray), mi.Color3f(1.0),
                mi.Color3f(0.0 if self.hide_background else 1.0), 1.0, 0,
                mi.SurfaceInteraction3f(), 1.0, True, False)

    def _vertex(self, scene, sampler, env, tab, state):
        """One path vertex: emission arriving at it, NEE, BSDF sampling, Russian roulette."""
        (active, result, ray, throughput, env_weight, eta, depth, prev_si, prev_pdf,
         prev_delta, env_mis) = state
        jit = is_jit()
        si = scene.ray_intersect(ray, mi.RayFlags.All, coherent=(depth == 0) if jit else True,
                                 active=active)
        valid = active & si.is_valid()
        miss = active & lnot(si.is_valid())

        # --- emission: the light set's environment through the BSDF-sampled share, others MIS
        if jit or miss:
            result += env_weight * self._escape(env, tab, si, ray, prev_pdf, env_mis, miss)
        seen = active if not self.hide_background else active & (depth > 0)
        result += throughput * self._emission(scene, env, tab, si, prev_si, prev_pdf,
                                              prev_delta, seen)

        active_next = valid & ((depth + 1 < self.max_depth) if self.max_depth >= 0 else True)
        if not jit and not active_next:
            return (False, result, ray, throughput, env_weight, eta, depth, prev_si, prev_pdf,
                    prev_delta, env_mis)
        bsdf = si.bsdf(ray)
        ctx = mi.BSDFContext()
        smooth = active_next & mi.has_flag(bsdf.flags(), mi.BSDFFlags.Smooth)
        glossy = smooth & mi.has_flag(bsdf.flags(), mi.BSDFFlags.Glossy)

        # --- next-event estimation: every light of the set, then one other emitter
        result += throughput * self.light_set(scene, si, bsdf, env, tab, smooth, glossy)
        if tab.n_others:
            result += throughput * self._other_emitters(scene, sampler, si, bsdf, tab, smooth)

        # --- BSDF sampling: the next ray, and the share of the environment it carries
        bs, weight = bsdf.sample(ctx, si, sampler.next_1d(active_next),
                                 sampler.next_2d(active_next), active_next)
        delta = mi.has_flag(bs.sampled_type, mi.BSDFFlags.Delta)
        wo_world = si.to_world(bs.wo)
        env_mis = active_next & glossy & lnot(delta)
        throughput = dr.select(active_next, throughput * weight, 0.0)
        env_weight = dr.select(delta | env_mis, throughput, 0.0)
        eta = eta * dr.select(active_next, bs.eta, 1.0)
        ray = si.spawn_ray(wo_world)
        prev_si = si
        prev_pdf = bs.pdf
        prev_delta = delta
        depth = dr.select(valid, depth + 1, depth)

        # --- Russian roulette, as path
        tmax = dr.max(throughput)
        rr_prob = dr.minimum(tmax * dr.square(eta), 0.95)
        rr_active = depth >= self.rr_depth
        inv_rr = dr.select(rr_active, 1.0 / dr.maximum(rr_prob, 1e-30), 1.0)
        throughput *= inv_rr
        env_weight *= inv_rr  # (an escape at the next vertex is counted only if the path goes on)
        go_on = lnot(rr_active) | (sampler.next_1d(active_next) < rr_prob)
        active = active_next & go_on & (tmax != 0.0)
        return (active, result, ray, throughput, env_weight, eta, depth, prev_si, prev_pdf,
                prev_delta, env_mis)

    def _emission(self, scene, env, tab, si, prev_si, prev_pdf, prev_delta, active):
        """Emission of a hit area emitter or another infinite emitter, MIS-weighted."""
        if not tab.n_others:
            return mi.Color3f(0.0)
        if not is_jit():
            em = si.emitter(scene, active) if active else None
            if em is None or em is env:
                return mi.Color3f(0.0)
            ds = mi.DirectionSample3f(scene, si=si, ref=prev_si)
            em_pdf = 0.0 if prev_delta else em.pdf_direction(prev_si, ds) / tab.n_others
            return mi.Color3f(em.eval(si)) * mis_weight(prev_pdf, em_pdf)
        em = si.emitter(scene, active)
        mask = active & (em != None)  # noqa: E711
        if env is scene.environment():
            mask &= si.is_valid()  # (the tspenvmap background is added through env_weight)
        ds = mi.DirectionSample3f(scene, si=si, ref=prev_si)
        em_pdf = em.pdf_direction(prev_si, ds, mask & lnot(prev_delta)) / tab.n_others
        em_pdf = dr.select(prev_delta, 0.0, em_pdf)
        return dr.select(mask, mi.Color3f(em.eval(si, mask)) * mis_weight(prev_pdf, em_pdf), 0.0)

    def _other_emitters(self, scene, sampler, si, bsdf, tab, active):
        """NEE of one of the scene's other emitters, picked uniformly, with one shadow ray."""
        n = tab.n_others
        u = sampler.next_1d(active)
        s2 = sampler.next_2d(active)
        if is_jit():
            k = dr.minimum(mi.UInt32(u * n), n - 1)
            em = dr.gather(mi.EmitterPtr, scene.emitters_dr(), gather1(tab.others, k, active),
                           active)
        else:
            if not active:
                return mi.Color3f(0.0)
            em = tab.others[min(int(u * n), n - 1)]
        ds, w = em.sample_direction(si, s2, active)
        ok = active & (ds.pdf != 0.0)
        if not is_jit() and not ok:
            return mi.Color3f(0.0)
        ok &= lnot(scene.ray_test(si.spawn_ray_to(ds.p), ok))
        f, pdf = bsdf.eval_pdf(mi.BSDFContext(), si, si.to_local(ds.d), ok)
        mis = dr.select(ds.delta, 1.0, mis_weight(ds.pdf / n, pdf))
        return dr.select(ok, mi.Color3f(f) * mi.Color3f(w) * (n * mis), 0.0)

    def _escape(self, env, tab, si, ray, bsdf_pdf, mis, active):
        """The environment seen by an escaping ray, times ``w_B`` where ``mis`` is set."""
        radiance = mi.Color3f(env.eval(si, active))
        if not is_jit() and not (active and mis):
            return radiance
        scale = env.m_scale if is_jit() else env.scale
        y = luminance(radiance) / dr.select(scale > 0.0, scale, 1.0)
        mis = active & mis
        wb = mis_weight(bsdf_pdf, tab.direction_density(ray.d, y, mis))
        return radiance * dr.select(mis, wb, 1.0)

    def light_set(self, scene, si, bsdf, env, tab, active, glossy):
        """Sum over every light of ``env`` of ``w_L f x power x visibility``."""
        return light_loop(scene, si, bsdf, env, active, glossy, tab.light_density, tab.rows)

    def sample_light_set_only(self, scene, ray, env, active):
        """The light set alone at the first hit, the background and directly seen emitters."""
        ray = mi.Ray3f(ray)
        si = scene.ray_intersect(ray, mi.RayFlags.All, coherent=True, active=active)
        hit = active & si.is_valid()
        result = mi.Color3f(0.0)
        if not self.hide_background:
            miss = active & lnot(hit)
            result = dr.select(miss, env.eval(si, miss), result)
        emitter = si.emitter(scene, hit)
        if is_jit():
            result += dr.select(hit & (emitter != None), emitter.eval(si, hit), 0.0)  # noqa: E711
        elif hit and emitter is not None and emitter is not env:
            result += emitter.eval(si, hit)
        if not is_jit() and not hit:
            return result
        return result + light_loop(scene, si, si.bsdf(), env, hit,
                                   rows=self.tables(env, scene).rows)

    def aov_names(self):
        """No AOVs."""
        return []

    def to_string(self) -> str:
        """Short description."""
        return (f"ManyLights[max_depth={self.max_depth}, rr_depth={self.rr_depth}, "
                f"hide_emitters={self.hide_background}, light_set_only={self.light_set_only}]")


_CLASSES: dict[str, type] = {}


def integrator_class() -> type:
    """The ``manylights`` class of the active variant."""
    variant = mi.variant()
    if variant not in _CLASSES:
        body = {k: v for k, v in vars(ManyLights).items() if k not in ("__dict__", "__weakref__")}
        _CLASSES[variant] = type("ManyLights", (mi.SamplingIntegrator,), body)
    return _CLASSES[variant]
