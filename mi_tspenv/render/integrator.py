"""The ``manylights`` integrator: a path tracer that lights with every light of a light set.

.. code-block:: xml

    <integrator type="manylights">
        <integer name="max_depth" value="2"/>          <!-- 2: direct light; -1: unlimited -->
        <integer name="rr_depth" value="5"/>           <!-- Russian roulette from this depth -->
        <boolean name="hide_emitters" value="false"/>  <!-- camera rays see no emission -->
        <boolean name="light_set_only" value="false"/> <!-- the light set alone, direct only -->
        <string name="light_extent" value="point"/>    <!-- point | texel (see below) -->
        <string name="tap_choice" value="weight"/>     <!-- texel: weight | class -->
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

**Light extent** (``light_extent``). ``point`` (the default): a light shines from its one
direction, deterministically. ``texel``: a light has the extent of one texel of the frame's map
(the map its light set was made from, ``height x 2 height``): it shines, with its whole power,
from one of the four pixel centres around its direction (:func:`~mi_tspenv.sphere.texel_taps`:
columns wrap at the seam, rows clamp at the poles), drawn per sample with their bilinear
weights, so over a pixel's samples it converges to the bilinear blend of four pixel-centre
point lights -- what Mitsuba's ``envmap`` (bilinear texel lookup on a fixed grid) and a light
per pixel make of light that moves by a fraction of a pixel. Why: ``tsp``'s lights follow
their content continuously (sub-pixel directions), so as point lights a compact source's hard
shadow *sweeps* across the scene, while the references *cross-fade* between fixed
pixel-centre shadows; as texel lights they cross-fade too (``studies/flicker.py``'s
``bilinear`` light model is this light, evaluated in closed form). Still one shadow ray and one
BSDF evaluation per light per sample. The tap is picked by the number ``frac(s + u)``: ``s``
a shift of the light's own, from a hash ``h`` of its persistent id (:func:`light_hash`;
``tsp``'s ids persist from frame to frame), ``u`` one number of the render's sampler per
shading point, the same for every light (drawn after every other number of the vertex). With
a fixed seed a light so gets the same number on every frame for the same sample; a stratified
sampler (``multijitter``, ``orthogonal``, ``ldsampler``) stratifies ``u`` over a pixel's
samples (``independent``: one uniform number each). How the number picks the tap
(``tap_choice``):

- ``weight`` (the default): ``s = h``, tap ``k`` with probability its weight ``w_k`` (the
  number against the cumulative weights), the whole power. Between frames a tap changes only
  where a cumulative weight crossed a sample's number, so over ``N`` samples a pixel's value
  for a light moves in steps of ``1 / N`` of the taps' contrast: while a light moves less than
  about ``1 / N`` pixel a frame its pixels step where the blend glides (``hall.hdr`` turning
  0.5 degree a frame at 128x64, about 0.18 pixel: E(t) 13 % above the blend's at 16 spp, 2 %
  at 64). At 1 spp a light dithers between its taps (a pattern fixed in time where the light
  stands still, flipping where its weights move).
- ``class``: slot ``j`` of the four holds the tap of pixel class ``j = 2 (row mod 2) +
  (column mod 2)`` (the four taps have four classes), picked with probability 1/4
  (``s = floor(4 h) / 4``) with its power times ``4 w_k``. Which samples take which pixel
  does not depend on the weights, and a pixel keeps its class as a light crosses from one
  cell of taps to the next (where its weight is 0), so a sample's value is continuous in the
  light's direction: the image glides as the light moves. With a stratified sampler at a
  multiple of 4 spp each class gets a quarter of a pixel's samples (``multijitter`` stratifies
  each dimension over them), so where a pixel's samples share their shading point (rays
  through pixel centres, as in the studies) a light renders exactly as its four-tap blend;
  otherwise the factor adds noise where the weights are unequal (a light near a pixel centre
  spends three quarters of the samples on taps of little weight), and at 1 spp the dither is
  worse than ``weight``'s.

A light at a pixel centre, up to :data:`TAP_SNAP` (every baseline's but ``hsw``'s), keeps its
own direction with weight (factor) 1 under either choice and renders exactly as a point light;
in JIT variants bit for bit at any spp (in ``scalar_rgb`` a pixel's samples share one stream of
numbers, so beyond the first sample only in expectation). The default stays ``point``: it is
deterministic (the paper's 1-spp protocol), and at 1 spp the dither of texel lights raises
E(t) (on all six cases measured, while at 16 spp texel lights lower it on all six:
:data:`mi_tspenv.studies.coherence_study.DEFAULT_LIGHT_EXTENT`, which the coherence study
renders with). Cost: 1.10x the CPU time of a render with point lights (1.03x with
``light_set_only``; ``scenes/spheres.xml``, 256x192, 16 spp, ``flame``'s 44-53 ``tsp``
lights, medians of 64 interleaved renders each on Dec 23, under load, ``weight``): a third
packet gather per light and sample, the shadow ray and BSDF call as before. ``class``: the
same gathers and one multiply more, 1.006x ``weight``'s CPU time (1.012x with
``light_set_only``; the same scene, ratio of medians of 32 interleaved renders each on
Dec 24, under heavy load). Its factor costs noise where a pixel's samples see different
points: on that scene at 96x72 (film samples jittered, ``flame`` frame 3) its RMSE against
1024 spp is 1.26x ``weight``'s at 16 spp (1.33x with ``light_set_only``).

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

from ..lights import check_light_extent, check_tap_choice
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

    def __init__(self, env, scene, light_extent: str = "point",
                 tap_choice: str = "weight") -> None:
        self.key = env.light_tables()[0]
        per_light, inverse_power = stratum_densities(env)
        self.light_density = float_table(per_light)
        self.inverse_power = float_table(inverse_power)
        rot = matrix4(env.m_to_world)[:3, :3]
        self.to_local = float_table(np.linalg.inv(rot))
        self.texel = light_extent == "texel"
        self.rows = texel_rows(env, tap_choice) if self.texel else light_rows(env)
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


#: ``texel``: a tap weight below this is dropped (the light is within ``1e-6`` pixel of a
#: pixel centre's row or column), so a light at a pixel centre, up to the rounding of its
#: ``(u, v)``, keeps its own direction with weight 1 and renders exactly as a point light.
TAP_SNAP = 1e-6
#: Floats per light of :func:`texel_rows`' table.
TEXEL_ROW = 24


def light_hash(ids: np.ndarray) -> np.ndarray:
    """``(N,)`` float32 in ``[0, 1)``: a hash of each light's persistent id (the splitmix64
    finaliser, its top 24 bits, exact in float32), the same for the same id on every frame."""
    z = np.asarray(ids, dtype=np.int64).astype(np.uint64) + np.uint64(0x9E3779B97F4A7C15)
    z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    z = z ^ (z >> np.uint64(31))
    return ((z >> np.uint64(40)).astype(np.float64) / float(1 << 24)).astype(np.float32)


def texel_taps_world(env) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The ``texel`` lights of ``env``'s light set: per light its four taps' flat pixel indices
    ``(N, 4)``, world directions ``(N, 4, 3)`` and weights ``(N, 4)``
    (:func:`~mi_tspenv.sphere.texel_taps` on the frame's map, weights below :data:`TAP_SNAP`
    dropped and the rest renormalised; a tap of weight 1 is the light's own direction, any
    other a pixel centre)."""
    from ..sphere import pixel_directions, texel_taps

    ls = env.frame_lights.lights
    index, weight = texel_taps(ls.directions, env.height)
    weight = np.where(weight < TAP_SNAP, 0.0, weight)
    weight /= weight.sum(axis=1, keepdims=True)
    world = pixel_directions(env.height).reshape(-1, 3)[index] @ env._rot.T
    world /= np.linalg.norm(world, axis=2, keepdims=True)
    whole = weight == 1.0
    world[whole] = np.broadcast_to(env.world_directions[:, None, :], world.shape)[whole]
    return index, world, weight


def texel_rows(env, tap_choice: str = "weight"):
    """The light set as :data:`TEXEL_ROW` floats per light for ``light_extent="texel"``: the
    tap thresholds ``c1, c2, c3`` and the shift of the light's number, the four tap
    directions (each with its factor as the 4th float) and the power (padded), so that a light
    costs three 4-float packet gathers (the thresholds, the drawn tap, the power). A flat float
    table in both variants (numpy in scalar ones).

    ``tap_choice="weight"``: the thresholds are the cumulative tap weights, the shift the id's
    hash (:func:`light_hash`), every factor 1. A threshold is exactly 0 where every weight
    before it is 0 and exactly 1 where every weight from it on is, so a tap of weight 0 is
    never drawn and one of weight 1 always is.

    ``tap_choice="class"``: slot ``j`` holds the tap of pixel class ``j = 2 (row mod 2) +
    (column mod 2)`` with factor ``4 w``; the thresholds are ``1/4, 1/2, 3/4`` and the shift
    ``floor(4 h) / 4`` of the id's hash ``h``, so which samples take a tap does not depend on
    the weights. A light with one tap of weight 1 (at a pixel centre) holds its own direction
    with factor 1 in every slot.
    """
    check_tap_choice(tap_choice)
    n = env.n
    rows = np.zeros((max(n, 1), TEXEL_ROW // 4, 4), np.float64)
    if n:
        index, taps, weight = texel_taps_world(env)
        h = light_hash(env.frame_lights.lights.ids)
        if tap_choice == "weight":
            cum = np.cumsum(weight, axis=1)[:, :3]
            head = cum > 0.0
            tail = np.cumsum(weight[:, ::-1], axis=1)[:, ::-1][:, 1:] > 0.0  # weight from k+1
            rows[:n, 0, :3] = np.where(tail, np.where(head, cum, 0.0), 1.0)
            rows[:n, 0, 3] = h
            rows[:n, 1:5, :3] = taps
            rows[:n, 1:5, 3] = 1.0
        else:
            rows[:n, 0, :3] = (0.25, 0.5, 0.75)
            rows[:n, 0, 3] = np.floor(4.0 * h.astype(np.float64)) / 4.0
            # texel_taps' order (r0, c0), (r0, c1), (r1, c0), (r1, c1): r1 = r0 + 1 and
            # c1 = c0 + 1 (mod the even width), so the four taps have four distinct classes
            width = 2 * env.height
            cls = 2 * ((index // width) % 2) + (index % width) % 2
            slot = np.empty_like(cls)
            np.put_along_axis(slot, cls, np.arange(4)[None, :].repeat(n, 0), axis=1)
            rows[:n, 1:5, :3] = np.take_along_axis(taps, slot[:, :, None], axis=1)
            rows[:n, 1:5, 3] = 4.0 * np.take_along_axis(weight, slot, axis=1)
            whole = (weight == 1.0).any(axis=1)
            rows[:n, 1:5, :3][whole] = env.world_directions[whole][:, None, :]
            rows[:n, 1:5, 3][whole] = 1.0
        rows[:n, 5, :3] = env.frame_lights.lights.power
    return float_table(rows)


def _gather4(table, index, active):
    """Floats ``4 index .. 4 index + 3`` of a flat table as a ``mi.Vector4f``."""
    if is_jit():
        return dr.gather(mi.Vector4f, table, index, active)
    if not active:
        return mi.Vector4f(0.0)
    i = 4 * int(index)
    return mi.Vector4f(*(float(x) for x in table[i : i + 4]))


def texel_tap(rows, i, u, active):
    """Light ``i``'s tap of :func:`texel_rows` for the sample number ``u`` in ``[0, 1)``: the
    number ``frac(shift + u)``, compared with the light's thresholds, picks slot ``k``; its
    world direction and factor (``tap_choice="weight"``: tap ``k`` with probability ``w_k``,
    factor 1; ``"class"``: each class with probability 1/4, factor ``4 w_k``)."""
    q = _gather4(rows, 6 * i, active)
    x = q.w + u
    x = x - dr.floor(x)
    if is_jit():
        one, zero = mi.UInt32(1), mi.UInt32(0)
        k = (dr.select(x >= q.x, one, zero) + dr.select(x >= q.y, one, zero)
             + dr.select(x >= q.z, one, zero))
    else:
        k = int(x >= q.x) + int(x >= q.y) + int(x >= q.z)
    tap = _gather4(rows, 6 * i + 1 + k, active)
    return mi.Vector3f(tap.xyz), tap.w


def light_loop(scene, si, bsdf, env, active, glossy=False, light_density=None, rows=None,
               u=None):
    """Sum over every light of ``env`` of BSDF x power x visibility, one shadow ray each.

    Where ``glossy`` is set, the BSDF is weighted by ``1 - w_B`` (the power heuristic of BSDF
    sampling against the light set, ``light_density`` per light). A
    plain ``diffuse`` BSDF is evaluated here without a call into the BSDF (the same arithmetic
    as Mitsuba's: reflectance / pi x cos); lights below the horizon cast no shadow ray.
    ``rows`` (JIT) is :func:`light_rows` of ``env``: the same values, read in fewer gathers.
    With a sample number ``u`` the lights are ``texel`` ones: ``rows`` is :func:`texel_rows`
    of ``env`` (both variants) and each light shines from the tap :func:`texel_tap` draws.
    """
    texel = u is not None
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
        if texel:
            d, factor = texel_tap(rows, i, u, active)
        elif rows is None:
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
        if texel:
            lit &= factor > 0.0
        occluded = scene.ray_test(si.spawn_ray(d), lit)
        if texel:
            e = mi.Color3f(_gather4(rows, 6 * i + 5, lit).xyz) * factor
        elif rows is None:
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
        self.light_extent = check_light_extent(str(props.get("light_extent", "point")),
                                               "manylights: ")
        self.tap_choice = check_tap_choice(str(props.get("tap_choice", "weight")),
                                           "manylights: ")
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
            self._tables = _Tables(env, scene, self.light_extent, self.tap_choice)
        return self._tables

    def sample(self, scene, sampler, ray, medium=None, active=True):
        """Radiance along ``ray`` (see the module documentation)."""
        env = find_lightset_emitter(scene)
        if self.max_depth == 0:
            return mi.Spectrum(0.0), active, []
        if self.light_set_only:
            return (mi.Spectrum(self.sample_light_set_only(scene, sampler, ray, env, active)),
                    active, [])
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

        # --- next-event estimation of one other emitter (added after the light set's, below)
        nee_throughput = throughput
        other = (throughput * self._other_emitters(scene, sampler, si, bsdf, tab, smooth)
                 if tab.n_others else None)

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

        # --- next-event estimation over every light of the set. Its sum is taken last so that
        # the number of ``texel`` lights is the vertex's last draw: every other number (and so
        # every path) is the one point lights get, and a light set at pixel centres renders
        # exactly as in ``point`` mode.
        u = sampler.next_1d(smooth) if tab.texel else None
        result += nee_throughput * self.light_set(scene, si, bsdf, env, tab, smooth, glossy, u)
        if other is not None:
            result += other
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

    def light_set(self, scene, si, bsdf, env, tab, active, glossy, u=None):
        """Sum over every light of ``env`` of ``w_L f x power x visibility`` (``u``: the
        sample number of ``texel`` lights)."""
        return light_loop(scene, si, bsdf, env, active, glossy, tab.light_density, tab.rows, u)

    def sample_light_set_only(self, scene, sampler, ray, env, active):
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
        tab = self.tables(env, scene)
        u = sampler.next_1d(hit) if tab.texel else None
        return result + light_loop(scene, si, si.bsdf(), env, hit, rows=tab.rows, u=u)

    def aov_names(self):
        """No AOVs."""
        return []

    def to_string(self) -> str:
        """Short description."""
        return (f"ManyLights[max_depth={self.max_depth}, rr_depth={self.rr_depth}, "
                f"hide_emitters={self.hide_background}, light_set_only={self.light_set_only}, "
                f"light_extent={self.light_extent}, tap_choice={self.tap_choice}]")


_CLASSES: dict[str, type] = {}


def integrator_class() -> type:
    """The ``manylights`` class of the active variant."""
    variant = mi.variant()
    if variant not in _CLASSES:
        body = {k: v for k, v in vars(ManyLights).items() if k not in ("__dict__", "__weakref__")}
        _CLASSES[variant] = type("ManyLights", (mi.SamplingIntegrator,), body)
    return _CLASSES[variant]
