"""``manylights``' ``light_extent="texel"``: lights of one texel's extent, one tap per sample.

What could go wrong and is checked here: the taps and weights (seam, poles, pixel centres), the
tap drawn with its weight and the same on every frame for the same light, the image of a light
set at pixel centres (every baseline's) unchanged, the expectation over many samples equal to
the deterministic four-tap blend, one kernel for every frame and light count, and a bad value
refused in one line naming the parameter. ``tap_choice="class"``: each tap in its pixel class
with ``4 w`` as a factor, a light's samples keeping their classes as it moves, pixel-centre
lights still exactly point lights, and through pixel centres at 4 and 16 spp of ``multijitter``
the four-tap blend itself (where ``weight`` is not).
"""

from __future__ import annotations

from pathlib import Path

import drjit as dr
import mitsuba as mi
import numpy as np
import pytest

import mi_tspenv  # noqa: F401  (conftest imported it first: LLVM and the plugins)
from mi_tspenv.lights import FrameLights, LightSet
from mi_tspenv.sphere import direction_to_uv, pixel_directions, texel_taps, uv_to_direction

ROOT = Path(__file__).resolve().parents[1]
SPHERES = ROOT / "scenes" / "spheres.xml"


# ------------------------------------------------------------------ taps and weights (numpy)

def test_a_pixel_centre_is_its_own_tap_with_weight_one():
    h = 8
    dirs = pixel_directions(h).reshape(-1, 3)
    index, weight = texel_taps(dirs, h)
    best = np.argmax(weight, axis=1)
    assert np.array_equal(index[np.arange(len(dirs)), best], np.arange(len(dirs)))
    assert np.allclose(weight.max(axis=1), 1.0, atol=1e-9)


def test_taps_wrap_at_the_seam_and_clamp_at_the_poles():
    h, w = 8, 16
    # on the seam (u = 0), half-way between the centres of the last and the first column
    index, weight = texel_taps(uv_to_direction(np.array([0.0]), np.array([3.0 / h])), h)
    taps = {(int(i) // w, int(i) % w): float(x) for i, x in zip(index[0], weight[0], strict=True)
            if x > 1e-9}
    assert set(taps) == {(2, w - 1), (2, 0), (3, w - 1), (3, 0)}
    assert np.allclose(list(taps.values()), 0.25)
    # above the first row's centres: that row alone, blended along the row
    index, weight = texel_taps(uv_to_direction(np.array([1.25 / w]), np.array([0.2 / h])), h)
    taps = {(int(i) // w, int(i) % w): float(x) for i, x in zip(index[0], weight[0], strict=True)
            if x > 1e-9}
    assert set(taps) == {(0, 0), (0, 1)} and np.allclose([taps[0, 0], taps[0, 1]], [0.25, 0.75])
    # below the last row's centres, and the south pole itself
    for v in (1.0 - 0.3 / h, 1.0):
        index, weight = texel_taps(uv_to_direction(np.array([5.5 / w]), np.array([v])), h)
        assert {int(i) // w for i, x in zip(index[0], weight[0], strict=True) if x > 1e-9} == {
            h - 1}


def test_weights_are_bilinear_in_the_maps_coordinates():
    rng = np.random.default_rng(3)
    h, w = 16, 32
    d = rng.normal(size=(500, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    index, weight = texel_taps(d, h)
    assert np.all(weight >= 0) and np.allclose(weight.sum(axis=1), 1.0)
    u, v = direction_to_uv(d)
    rows, cols = index // w, index % w
    # the blend of the taps' centres is the direction's own (u, v): columns unwrapped around
    # the first tap, rows clamped to the centres' range
    dc = (cols - cols[:, :1] + w // 2) % w - w // 2
    x = ((cols[:, 0] + (weight * dc).sum(axis=1) + 0.5) / w) % 1.0
    y = ((weight * rows).sum(axis=1) + 0.5) / h
    assert np.allclose(np.minimum(np.abs(x - u), 1 - np.abs(x - u)), 0, atol=1e-12)
    assert np.allclose(y, np.clip(v, 0.5 / h, 1 - 0.5 / h), atol=1e-12)


# ------------------------------------------------------------------ rendering helpers

def session(tmp_path, extent: str, spp: int = 1, only: bool = True, res=(24, 18),
            tap_choice: str | None = None):
    from mi_tspenv.render.loop import RenderConfig, open_session

    props = {"light_extent": extent, **({"light_set_only": True} if only else {}),
             **({"tap_choice": tap_choice} if tap_choice else {})}
    cfg = RenderConfig(scene=str(SPHERES), out=None, sequence="flame", n_frames=3,
                       env_resolution=(32, 16), resolution=res, spp=spp,
                       cache_dir=str(tmp_path / "store"), integrator_props=props)
    return open_session(cfg)


def render(s, t: int, lights=None, spp: int = 1, seed: int = 0, sampler="multijitter"):
    from mi_tspenv.render.loop import render_frame
    from mi_tspenv.report.pixelcentres import render_centres

    return render_frame(s, t, lights, seed=seed,
                        render=lambda scene, sd: render_centres(scene, spp, sd, sampler))[0]


def subpixel_lights(frame: np.ndarray, n: int = 12, seed: int = 5) -> FrameLights:
    """``n`` lights of the frame's brightest pixels, each moved off its pixel centre."""
    from mi_tspenv.sphere import flat_solid_angles, luminance

    h = frame.shape[0]
    rng = np.random.default_rng(seed)
    flat = frame.reshape(-1, 3).astype(np.float64)
    top = np.argsort(luminance(flat))[::-1][:n]
    r, c = top // (2 * h), top % (2 * h)
    u = (c + 0.5 + rng.uniform(-0.5, 0.5, n)) / (2 * h)
    v = (r + 0.5 + rng.uniform(-0.5, 0.5, n)) / h
    power = flat[top] * flat_solid_angles(h)[top][:, None] * 40.0
    return FrameLights(LightSet(directions=uv_to_direction(u, v), power=power,
                                solid_angle=flat_solid_angles(h)[top], ids=np.arange(n) + 100))


def blend_lights(fl: FrameLights, height: int) -> FrameLights:
    """The deterministic four-tap blend of ``fl``'s texel lights as point lights: each light
    replaced by its taps (pixel centres) with its power times the tap's weight."""
    index, weight = texel_taps(fl.lights.directions, height)
    dirs = pixel_directions(height).reshape(-1, 3)[index.ravel()]
    power = (fl.lights.power[:, None, :] * weight[:, :, None]).reshape(-1, 3)
    keep = weight.ravel() > 0
    return FrameLights(LightSet(directions=dirs[keep], power=power[keep],
                                solid_angle=np.repeat(fl.lights.solid_angle, 4)[keep],
                                ids=np.arange(int(keep.sum()))))


# ------------------------------------------------------------------ rendering


@pytest.mark.parametrize("tap_choice", ["weight", "class"])
def test_lights_at_pixel_centres_render_exactly_as_point_lights(tmp_path, jit, tap_choice):
    """A baseline's light set (pixel centres) gives the same image, bit for bit, under both
    extents and either tap choice: with the light set alone and in the path-traced default
    (where the tap's number is the vertex's last draw, so every path is the point lights'
    own)."""
    from mi_tspenv.methods import sample_sequence

    for only in (True, False):
        point = session(tmp_path, "point", only=only)
        texel = session(tmp_path, "texel", only=only, tap_choice=tap_choice)
        frame = point.env.sequence[1]
        lights = sample_sequence([frame], "mediancut", n_lights=24)[0]
        for spp in (1, 3):
            a = render(point, 1, lights, spp, seed=4)
            b = render(texel, 1, lights, spp, seed=4)
            assert np.array_equal(a, b), (only, spp, np.abs(a - b).max())
        # and lights between pixel centres do change it
        off = subpixel_lights(frame)
        assert not np.array_equal(render(point, 1, off), render(texel, 1, off))
        point.close()
        texel.close()


@pytest.mark.parametrize("degrees", [0.0, 37.0])
def test_texel_lights_converge_to_the_four_tap_blend(tmp_path, jit, degrees):
    """Over many samples a texel light renders as the bilinear blend of its four pixel-centre
    point lights (the ``bilinear`` light model of ``studies/flicker.py``), also with the
    environment turned by ``to_world`` (the taps are the map's pixel centres, turned)."""
    point, texel = session(tmp_path, "point"), session(tmp_path, "texel")
    for s in (point, texel):
        s.params[f"{s.env_id}.to_world"] = mi.ScalarTransform4f().rotate([0, 1, 0], degrees)
        s.params.update()
    frame = point.env.sequence[1]
    fl = subpixel_lights(frame)
    blend = render(point, 1, blend_lights(fl, frame.shape[0]))
    as_point = render(point, 1, fl)
    one = render(texel, 1, fl, 1)
    many = render(texel, 1, fl, 256)

    def rmse(a, b):
        return float(np.sqrt(np.mean((a - b) ** 2)))

    gap = rmse(as_point, blend)  # what the extent changes
    assert gap > 0.05 * float(blend.mean()), gap
    assert rmse(many, blend) < 0.05 * gap, (rmse(many, blend), gap)
    assert abs(float(many.mean() / blend.mean()) - 1.0) < 2e-3
    assert rmse(one, blend) > 4 * rmse(many, blend)  # 1 spp dithers between the taps
    point.close()
    texel.close()


def test_the_same_light_draws_the_same_tap_on_every_frame(jit):
    """The tap of a light is a function of its id, its weights and the sample's number: moved
    a little (its weights change by ``dw``) it changes tap for a share ``<= sum |dc|`` of the
    numbers (``c``: its cumulative weights), and a light with another id draws other taps."""
    from mi_tspenv.render.integrator import texel_rows, texel_tap

    class Env:  # what texel_rows reads of the emitter
        def __init__(self, fl, h):
            self.frame_lights, self.height, self.n = fl, h, len(fl.lights)
            self._rot = np.eye(3)
            self.world_directions = fl.lights.directions

    h = 16
    u = np.linspace(0.0, 1.0, 4096, endpoint=False)

    def taps(directions, ids):
        fl = FrameLights(LightSet(directions=np.asarray(directions), power=np.ones((len(ids), 3)),
                                  solid_angle=np.ones(len(ids)), ids=np.asarray(ids)))
        rows = texel_rows(Env(fl, h))
        out = []
        for i in range(len(ids)):
            d, factor = texel_tap(rows, mi.UInt32(i), mi.Float(u), dr.full(mi.Bool, True, len(u)))
            assert np.all(np.array(factor) == 1.0)  # tap_choice="weight": no factor
            out.append(np.array(d).T)
        return out

    d0 = uv_to_direction(np.array([3.3 / 32, 9.1 / 32]), np.array([5.6 / 16, 11.2 / 16]))
    d1 = uv_to_direction(np.array([3.31 / 32, 9.1 / 32]), np.array([5.62 / 16, 11.2 / 16]))
    first = taps(d0, [7, 8])
    # the same lights in another order, beside another light, the first one moved a little
    second = taps(np.concatenate([d1[::-1], d0[:1]]), [8, 7, 99])
    assert np.array_equal(first[1], second[0])  # not moved: the same tap for every number
    changed = np.mean(np.any(first[0] != second[1], axis=1))
    _, w0 = texel_taps(d0[:1], h)
    _, w1 = texel_taps(d1[:1], h)
    bound = np.abs(np.cumsum(w1 - w0, axis=1)[0, :3]).sum()
    assert 0 < changed <= bound + 2.0 / len(u), (changed, bound)
    # another id at the same place: the same weights, other taps for some numbers
    assert np.mean(np.any(second[2] != first[0], axis=1)) > 0.1
    # each tap drawn with its weight
    _, w = texel_taps(d0[:1], h)
    dirs = pixel_directions(h).reshape(-1, 3)
    index, _ = texel_taps(d0[:1], h)
    share = [np.mean(np.all(np.isclose(first[0], dirs[k], atol=1e-6), axis=1)) for k in index[0]]
    assert np.allclose(share, w[0], atol=2.0 / len(u))


class _Env:
    """What :func:`~mi_tspenv.render.integrator.texel_rows` reads of the emitter."""

    def __init__(self, fl, h):
        self.frame_lights, self.height, self.n = fl, h, len(fl.lights)
        self._rot = np.eye(3)
        self.world_directions = fl.lights.directions


def test_class_choice_puts_each_tap_in_its_pixel_class_with_four_times_its_weight(jit):
    """``tap_choice="class"``: slot ``2 (row mod 2) + (column mod 2)`` holds the tap of that
    class with factor ``4 w`` (also across the seam and at the poles); the slot a number picks
    does not depend on the weights (a light moved within its cell keeps its samples' slots);
    a light at a pixel centre holds its own direction with factor 1 in every slot."""
    from mi_tspenv.render.integrator import texel_rows, texel_tap

    h = 16
    dirs = pixel_directions(h).reshape(-1, 3)
    uv = np.array([[3.3, 5.6], [31.8, 7.2], [0.2, 7.9], [12.7, 0.1], [20.4, 15.8]])
    d = uv_to_direction(uv[:, 0] / 32, uv[:, 1] / 16)
    moved = uv_to_direction((uv[:, 0] + 0.03) / 32, (uv[:, 1] + 0.02) / 16)
    n = len(d)
    u = np.linspace(0.0, 1.0, 64, endpoint=False)

    def slots(directions):
        fl = FrameLights(LightSet(directions=directions, power=np.ones((n, 3)),
                                  solid_angle=np.ones(n), ids=np.arange(n) + 3))
        rows = texel_rows(_Env(fl, h), "class")
        out = []
        for i in range(n):
            t, f = texel_tap(rows, mi.UInt32(i), mi.Float(u), dr.full(mi.Bool, True, len(u)))
            out.append((np.array(t).T, np.array(f)))
        return np.asarray(rows).reshape(-1, 6, 4), out

    rows, taps = slots(d)
    index, weight = texel_taps(d, h)
    cls = 2 * ((index // 32) % 2) + (index % 32) % 2
    for i in range(n):
        assert sorted(cls[i]) == [0, 1, 2, 3]
        for k in range(4):
            assert np.allclose(rows[i, 1 + cls[i, k], :3], dirs[index[i, k]], atol=1e-6)
            assert np.isclose(rows[i, 1 + cls[i, k], 3], 4 * weight[i, k], atol=1e-6)
        # each slot taken by a quarter of the numbers
        counts = [np.sum(np.isclose(taps[i][1], rows[i, 1 + j, 3])
                         & np.all(np.isclose(taps[i][0], rows[i, 1 + j, :3]), axis=1))
                  for j in range(4)]
        assert counts == [16] * 4 or len({tuple(r) for r in rows[i, 1:5]}) < 4, counts
    # moved within the cell: the same slot (class of pixel) for every number
    _, again = slots(moved)
    index2, _ = texel_taps(moved, h)
    assert np.array_equal(index, index2)
    for i in range(n):  # the same taps (pixel centres) for every number, other factors
        assert np.array_equal(taps[i][0], again[i][0])
        assert not np.array_equal(taps[i][1], again[i][1])
    # a light at a pixel centre: its own direction, factor 1, in every slot
    centre = dirs[[37, 200]]
    fl = FrameLights(LightSet(directions=centre, power=np.ones((2, 3)), solid_angle=np.ones(2),
                              ids=np.arange(2)))
    r = np.asarray(texel_rows(_Env(fl, h), "class")).reshape(-1, 6, 4)
    assert np.array_equal(r[:, 1:5, 3], np.ones((2, 4)))
    assert np.allclose(r[:, 1:5, :3], centre[:, None, :].astype(np.float32), atol=0)


@pytest.mark.parametrize("degrees", [0.0, 37.0])
def test_class_choice_renders_the_blend_at_any_multiple_of_four_samples(tmp_path, jit, degrees):
    """Through pixel centres with a stratified sampler (``multijitter``, a multiple of 4 spp)
    each class gets a quarter of a pixel's samples, so texel lights with
    ``tap_choice="class"`` render the four-tap blend itself (to float32 rounding), at 4 spp as
    at 16, and the same for a fixed seed on every call; ``weight`` converges to it only as the
    samples grow (a step of ``1/spp`` of a tap each time a weight crosses a sample's number:
    the flicker of the hall turntables at 16 spp)."""
    point = session(tmp_path, "point")
    weight = session(tmp_path, "texel", tap_choice="weight")
    cls = session(tmp_path, "texel", tap_choice="class")
    for s in (point, weight, cls):
        s.params[f"{s.env_id}.to_world"] = mi.ScalarTransform4f().rotate([0, 1, 0], degrees)
        s.params.update()
    frame = point.env.sequence[1]
    fl = subpixel_lights(frame)
    blend = render(point, 1, blend_lights(fl, frame.shape[0]))
    scale = float(np.abs(blend).max())
    for spp in (4, 16):
        image = render(cls, 1, fl, spp)
        assert np.abs(image - blend).max() < 1e-5 * scale, (spp, np.abs(image - blend).max())
        assert np.array_equal(image, render(cls, 1, fl, spp))
        assert np.abs(render(weight, 1, fl, spp) - blend).max() > 1e-2 * scale
    for s in (point, weight, cls):
        s.close()


def test_texel_frames_and_light_counts_reuse_the_kernels(tmp_path, jit):
    from test_emitter import kernels_only_with

    from mi_tspenv.render.loop import RenderConfig, open_session, render_frame

    for only in (True, False):
        props = {"light_extent": "texel", **({"light_set_only": True} if only else {})}
        cfg = RenderConfig(scene=str(SPHERES), out=None, sequence="flame", n_frames=4,
                           env_resolution=(32, 16), resolution=(16, 12), spp=2,
                           cache_dir=str(tmp_path / "store"), integrator_props=props)
        s = open_session(cfg)
        assert "light_extent=texel" in str(s.scene.integrator())
        only_second = kernels_only_with(lambda s=s: render_frame(s, 0),
                                        lambda s=s: render_frame(s, 3))
        assert len({len(s.env.lights[t].lights) for t in (0, 3)}) == 2
        assert not only_second, only_second
        s.close()


def test_scalar_variant_renders_texel_lights(tmp_path):
    """The same code in ``scalar_rgb`` (Python loops, a tiny image): lights at pixel centres
    give exactly the point lights' image at 1 spp, lights between them another one. (A scalar
    sampler hands a pixel's samples one stream, so at more samples the texel lights' number
    moves the later samples' film positions: the same image in expectation only.)"""
    from mi_tspenv.methods import sample_sequence

    before = mi.variant()
    try:
        try:
            mi_tspenv.set_variant("scalar_rgb")
        except RuntimeError as e:
            pytest.skip(f"scalar_rgb unavailable: {e}")
        images = {}
        for extent, choice in (("point", None), ("texel", "weight"), ("texel", "class")):
            s = session(tmp_path, extent, res=(4, 3), tap_choice=choice)
            frame = s.env.sequence[1]
            for name, fl in (("centres", sample_sequence([frame], "mediancut", n_lights=8)[0]),
                             ("between", subpixel_lights(frame, n=6))):
                s.env.set_frame_lights(1, fl)
                images[choice, name] = np.array(mi.render(s.scene, seed=1, spp=1))
            s.close()
        assert images[None, "centres"].mean() > 0
        for choice in ("weight", "class"):
            assert np.array_equal(images[None, "centres"], images[choice, "centres"])
            assert not np.array_equal(images[None, "between"], images[choice, "between"])
    finally:
        mi_tspenv.set_variant(before)


def test_bad_light_extent_is_one_line_naming_the_parameter(jit):
    from mi_tspenv.render.scene import load_error_message

    with pytest.raises(Exception) as err:
        mi.load_dict({"type": "manylights", "light_extent": "area"})
    line = load_error_message(err.value)
    assert line.startswith("ValueError: manylights: light_extent: unknown 'area'"), line
    assert "point, texel" in line and "\n" not in line
    with pytest.raises(Exception) as err:
        mi.load_dict({"type": "manylights", "light_extent": "texel", "tap_choice": "parity"})
    line = load_error_message(err.value)
    assert line.startswith("ValueError: manylights: tap_choice: unknown 'parity'"), line
    assert "weight, class" in line and "\n" not in line
