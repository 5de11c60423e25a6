"""The ``manylights`` integrator: determinism, the furnace test, convergence to ``envmap``."""

from __future__ import annotations

from pathlib import Path

import drjit as dr
import mitsuba as mi
import numpy as np
import pytest

import mi_tspenv  # conftest imported it first: it prepares LLVM and registers the plugins
from mi_tspenv.frameio import write_exr
from mi_tspenv.sphere import pixel_directions, pixel_solid_angles


@pytest.fixture(scope="module")
def museum(tmp_path_factory) -> tuple[str, np.ndarray]:
    """The museum map (or its generated stand-in) at 128x64 as an EXR file."""
    from synthetic import real_map

    frame = real_map("museum.exr", (128, 64))
    path = tmp_path_factory.mktemp("museum") / "museum128.exr"
    write_exr(path, frame)
    return str(path), frame


def env(filename: str, **kw) -> dict:
    return {"type": "tspenvmap", "filename": filename, "method": "tsp", "cache_dir": "none", **kw}


def plane_scene(emitter: dict, res: int = 8) -> dict:
    """A white Lambertian plane (normal +y) seen straight from above by an orthographic camera."""
    return {
        "type": "scene",
        "integrator": {"type": "manylights"},
        "sensor": {
            "type": "orthographic",
            "to_world": mi.ScalarTransform4f().look_at([0, 1, 0], [0, 0, 0], [0, 0, 1]),
            "film": {"type": "hdrfilm", "width": res, "height": res, "rfilter": {"type": "box"}},
            "sampler": {"type": "independent", "sample_count": 1},
        },
        "env": emitter,
        "plane": {"type": "rectangle", "bsdf": {"type": "diffuse", "reflectance": 1.0},
                  "to_world": mi.ScalarTransform4f().rotate([1, 0, 0], -90).scale(5)},
    }


def shadow_scene(emitter: dict, integrator: dict, spp: int, res: int = 24) -> dict:
    """A diffuse plane with a diffuse and a rough-metal sphere casting shadows."""
    return {
        "type": "scene",
        "integrator": integrator,
        "sensor": {
            "type": "perspective", "fov": 45,
            "to_world": mi.ScalarTransform4f().look_at([0, 2.5, 4], [0, 0.4, 0], [0, 1, 0]),
            "film": {"type": "hdrfilm", "width": res, "height": res, "rfilter": {"type": "box"}},
            "sampler": {"type": "independent", "sample_count": spp},
        },
        "env": emitter,
        "floor": {"type": "rectangle", "bsdf": {"type": "diffuse"},
                  "to_world": mi.ScalarTransform4f().rotate([1, 0, 0], -90).scale(3)},
        "ball": {"type": "sphere", "bsdf": {"type": "diffuse"},
                 "to_world": mi.ScalarTransform4f().translate([-0.6, 0.5, 0]).scale(0.5)},
        "metal": {"type": "sphere", "bsdf": {"type": "roughconductor", "alpha": 0.3},
                  "to_world": mi.ScalarTransform4f().translate([0.6, 0.4, 0.3]).scale(0.4)},
    }


def upward_irradiance(frame: np.ndarray) -> np.ndarray:
    """Analytic irradiance of a frame on a surface facing +y (pixel-constant radiance)."""
    h = frame.shape[0]
    cos = np.maximum(pixel_directions(h)[..., 1], 0.0)
    return np.einsum("hwc,hw->c", frame.astype(np.float64), cos * pixel_solid_angles(h))


def test_two_renders_are_identical(museum, jit):
    path, _ = museum
    scene = mi.load_dict(shadow_scene(env(path), {"type": "manylights"}, spp=4, res=32))
    a = np.array(mi.render(scene, seed=3))
    b = np.array(mi.render(scene, seed=3))
    assert np.array_equal(a, b)
    assert a.mean() > 0


def test_furnace_constant_map(tmp_path, jit):
    path = tmp_path / "white.exr"
    write_exr(path, np.ones((32, 64, 3), np.float32))
    img = np.array(mi.render(mi.load_dict(plane_scene(env(str(path))))))
    # A white Lambertian plane under a unit sky has unit radiance.
    assert np.allclose(img, 1.0, atol=0.03)


def test_furnace_museum(museum, jit):
    path, frame = museum
    img = np.array(mi.render(mi.load_dict(plane_scene(env(path)))))
    expected = upward_irradiance(frame) / np.pi
    assert np.allclose(img.mean(axis=(0, 1)), expected, rtol=0.03)
    assert np.ptp(img, axis=(0, 1)).max() < 1e-5 * expected.max()  # every point sees the same


def test_converges_to_envmap_as_strata_grow(museum, jit):
    path, _ = museum
    ref = np.array(mi.render(mi.load_dict(shadow_scene(
        {"type": "envmap", "filename": path}, {"type": "direct"}, spp=1024)), seed=7))
    errors = []
    for n in (8, 32, 128, 512):
        scene = mi.load_dict(shadow_scene(env(path, method="mediancut", n_lights=n),
                                          {"type": "manylights"}, spp=64))
        assert len(scene.emitters()[0].frame_lights.lights) == n
        img = np.array(mi.render(scene, seed=1))
        # 4x4 blocks: compare lighting, not the anti-aliasing noise of edges
        a, b = (x.reshape(6, 4, 6, 4, 3).mean(axis=(1, 3)) for x in (img, ref))
        errors.append(float(np.sqrt(np.mean((a - b) ** 2)) / b.mean()))
    assert errors[-1] < 0.5 * errors[0], errors
    assert all(b < a * 1.15 for a, b in zip(errors, errors[1:], strict=False)), errors
    assert errors[-1] < 0.03, errors


def test_scalar_variant_tiny_image(museum):
    path, _ = museum
    before = mi.variant()
    try:
        images = {}
        for variant in ("llvm_ad_rgb", "scalar_rgb"):
            try:
                mi_tspenv.set_variant(variant)
            except RuntimeError as e:
                pytest.skip(f"{variant} unavailable: {e}")
            scene = mi.load_dict(shadow_scene(env(path, method="mediancut", n_lights=16),
                                              {"type": "manylights"}, spp=1, res=6))
            images[variant] = np.array(mi.render(scene, seed=0))
        a, b = images["llvm_ad_rgb"], images["scalar_rgb"]
        assert a.shape == b.shape and b.mean() > 0
        # the same lights and BSDFs; pixel positions differ between the variants' samplers
        assert abs(a.mean() / b.mean() - 1.0) < 0.25
    finally:
        mi_tspenv.set_variant(before)


# ---------------------------------------------------------------- a path tracer for real scenes

SPHERES = Path(__file__).resolve().parents[1] / "scenes" / "reading_room_spheres.xml"


def furnace_map(tmp_path, value: float = 1.0) -> str:
    path = tmp_path / "furnace.exr"
    write_exr(path, np.full((32, 64, 3), value, np.float32))
    return str(path)


def ball_scene(emitter: dict, bsdf: dict, integrator: dict, spp: int = 4, res: int = 16) -> dict:
    """One sphere filling most of the frame, seen by an orthographic camera."""
    return {
        "type": "scene", "integrator": integrator,
        "sensor": {
            "type": "orthographic",
            "to_world": mi.ScalarTransform4f().look_at([0, 0, 3], [0, 0, 0], [0, 1, 0]),
            "film": {"type": "hdrfilm", "width": res, "height": res, "rfilter": {"type": "box"}},
            "sampler": {"type": "independent", "sample_count": spp},
        },
        "env": emitter,
        "ball": {"type": "sphere", "bsdf": bsdf},
    }


def ball_mask(res: int) -> np.ndarray:
    """Pixels of :func:`ball_scene` whose whole footprint lies inside the sphere."""
    c = (np.arange(res) + 0.5) / res * 2 - 1
    x, y = np.meshgrid(c, c)
    return np.hypot(np.abs(x) + 1 / res, np.abs(y) + 1 / res) < 0.98


def test_mirror_sphere_reflects_the_environment(tmp_path, jit):
    scene = mi.load_dict(ball_scene(env(furnace_map(tmp_path)),
                                    {"type": "conductor", "material": "none"},
                                    {"type": "manylights"}))
    img = np.array(mi.render(scene, seed=0))
    # a perfect mirror in a unit furnace is 1 everywhere (it was 0 with the light set alone)
    assert np.allclose(img[ball_mask(16)], 1.0, atol=1e-4)


def test_glass_sphere_transmits_the_environment(tmp_path, jit):
    scene = mi.load_dict(ball_scene(env(furnace_map(tmp_path)),
                                    {"type": "dielectric", "int_ior": 1.5},
                                    {"type": "manylights", "max_depth": 24}, spp=64))
    img = np.array(mi.render(scene, seed=0))
    # glass conserves energy: a unit furnace stays 1 (Russian roulette is unbiased)
    assert abs(img[ball_mask(16)].mean() - 1.0) < 0.03
    shallow = mi.load_dict(ball_scene(env(furnace_map(tmp_path)),
                                      {"type": "dielectric", "int_ior": 1.5},
                                      {"type": "manylights", "max_depth": 2}))
    # at max_depth 2 a ray inside the glass cannot get out, as with path: the reflection only
    assert np.array(mi.render(shallow, seed=0))[ball_mask(16)].mean() < 0.3


def test_light_set_only_is_the_direct_light_set(tmp_path, jit):
    bsdf = {"type": "roughplastic", "alpha": 0.05}
    a, b = (np.array(mi.render(mi.load_dict(ball_scene(
        env(furnace_map(tmp_path)), bsdf, {"type": "manylights", "light_set_only": only})),
        seed=0)) for only in (True, False))
    # a glossy lobe: the light set alone shows its lights as highlights, MIS does not
    mask = ball_mask(16)
    assert not np.allclose(a[mask], b[mask], rtol=0.01)
    plain = np.array(mi.render(mi.load_dict(ball_scene(
        env(furnace_map(tmp_path)), {"type": "diffuse"},
        {"type": "manylights", "light_set_only": True})), seed=0))
    mis = np.array(mi.render(mi.load_dict(ball_scene(
        env(furnace_map(tmp_path)), {"type": "diffuse"}, {"type": "manylights"})), seed=0))
    # a diffuse lobe is lit by the light set alone either way, bit for bit
    assert np.array_equal(plain, mis)


def test_glossy_mis_is_no_noisier_than_the_light_set(jit):
    from mi_tspenv.studies.pathcheck import glossy_noise

    res = glossy_noise(frames=6)
    # tsp's large dim strata hold the small bright fire: with p_L = 1 / W_k (before) BSDF
    # sampling got the fire and its fireflies: 6x the light set's error and its flicker
    mis, only = res["default"], res["light_set_only"]
    assert mis["rmse"] < 1.2 * only["rmse"] and mis["et"] < 1.2 * only["et"], res


def test_pathcheck_cli_glossy(capsys):
    from mi_tspenv.cli.pathcheck import main

    assert main(["--glossy", "--film", "8x8", "--frames", "2"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].startswith("spheres.xml 8x8, flame at 64x32, tsp, 2 frames, 1 spp")
    assert [line.split(":")[0] for line in out[1:]] == ["default", "light_set_only"]


def test_light_set_density_follows_the_radiance(tmp_path, jit):
    from mi_tspenv.render.integrator import find_lightset_emitter, stratum_densities
    from mi_tspenv.sphere import pixel_solid_angles

    frame = np.full((16, 32, 3), 0.1, np.float32)
    frame[5, 7] = 500.0  # a small bright source
    path = tmp_path / "spot.exr"
    write_exr(path, frame)
    scene = mi.load_dict(plane_scene(env(str(path), method="mediancut", n_lights=4)))
    e = find_lightset_emitter(scene)
    per_light, inverse_power = stratum_densities(e)
    labels = e.frame_lights.labels.ravel()
    dw = pixel_solid_angles(16).ravel()
    per_pixel = frame.reshape(-1, 3).astype(np.float64) @ [0.2126, 0.7152, 0.0722] * inverse_power
    # a density in each stratum: it integrates to 1 there
    assert np.allclose(np.bincount(labels, per_pixel * dw), 1.0, rtol=1e-9)
    k = labels[5 * 32 + 7]
    uniform = 1.0 / e.frame_lights.lights.solid_angle[k]
    # the source's pixel holds most of its stratum's light: far above a uniform draw, and so
    # is the light's own (radiance-weighted) density; the rest of the stratum far below
    assert per_pixel[5 * 32 + 7] > 20 * uniform and per_light[k] > 10 * uniform
    rest = (labels == k) & (np.arange(labels.size) != 5 * 32 + 7)
    assert np.all(per_pixel[rest] < 0.1 * uniform)


def lamp_scene(env_file: str, integrator: dict, spp: int, lamp: bool = True) -> dict:
    """A diffuse floor and a box under a dim sky, lit by an area lamp and a point light."""
    scene = shadow_scene(env(env_file), integrator, spp=spp, res=16)
    if lamp:
        scene["lamp"] = {"type": "rectangle", "emitter": {"type": "area", "radiance": 8.0},
                         "to_world": mi.ScalarTransform4f().translate([0, 2.0, 0]).rotate(
                             [1, 0, 0], 90).scale(0.4)}
        scene["bulb"] = {"type": "point", "position": [1.0, 1.5, 1.0], "intensity": 3.0}
    return scene


def test_area_and_point_lights_light_the_scene(tmp_path, jit):
    path = furnace_map(tmp_path, 0.02)
    ref = lamp_scene(path, {"type": "path", "max_depth": 2}, spp=1024)
    ref["env"] = {"type": "envmap", "filename": path}
    expected = np.array(mi.render(mi.load_dict(ref), seed=5))
    img = np.array(mi.render(mi.load_dict(lamp_scene(path, {"type": "manylights"}, 256)),
                             seed=1))
    dark = np.array(mi.render(mi.load_dict(lamp_scene(path, {"type": "manylights"}, 4,
                                                      lamp=False)), seed=1))
    assert img.mean() > 5 * dark.mean()  # the lamps light the floor, not only the sky
    assert abs(img.mean() / expected.mean() - 1.0) < 0.03


def spheres_scene(**params):
    """reading_room_spheres.xml, small."""
    params = {"width": 40, "height": 30, "env_res": "64x32", "cache_dir": "none", **params}
    from mi_tspenv.render.scene import SceneOverrides, load_scene

    return load_scene(SPHERES, SceneOverrides(emitter={"cache_dir": "none"}),
                      **{k: str(v) for k, v in params.items() if k != "cache_dir"})[0]


def test_indirect_light_and_determinism(jit):
    scene = spheres_scene(spp=2, max_depth=4)
    a, b = (np.array(mi.render(scene, seed=3)) for _ in range(2))
    assert np.array_equal(a, b)  # a fixed seed renders the same image
    assert not np.array_equal(a, np.array(mi.render(scene, seed=4)))  # BSDF samples vary
    direct = np.array(mi.render(spheres_scene(spp=2, max_depth=2), seed=3))
    assert a.mean() > 1.05 * direct.mean()  # light bounces off the floor, chairs and table


def test_spheres_scene_matches_path_with_envmap(jit):
    from mi_tspenv.studies.pathcheck import compare_with_path

    # 256 spp against 4096: the glass sphere's noise at 64 against 2048 spp was about the 5 %
    # tolerance (-7.0, +0.5, -0.7, -6.4 % on seeds 1-4), now 1-3 %
    res = compare_with_path(film=(40, 30), spp=256, reference_spp=4096, env_res="64x32")
    assert abs(res["mean"]) < 0.02
    for name, ball in res["balls"].items():
        assert ball["pixels"] > 20, name
        assert abs(ball["relative"]) < 0.05, name


def test_pathcheck_cli_bad_input_is_one_line(capsys):
    from mi_tspenv.cli.pathcheck import main

    assert main(["--spp", "0"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--spp" in err[0]


# ---------------------------------------------------------------- the speed measurement (bench)

def test_equal_error_spp_inverts_a_monte_carlo_error_curve():
    from mi_tspenv.studies.bench import equal_error_spp

    spp = np.array([4, 16, 64, 256])
    mse = 0.8 / spp + 0.001  # variance 0.8 / spp, reference noise 0.001
    eq = equal_error_spp(spp, mse, 0.8 / 32 + 0.001)
    assert eq.spp == pytest.approx(32, rel=1e-6) and not eq.extrapolated
    assert eq.reference_mse == pytest.approx(0.001, rel=1e-6)
    assert equal_error_spp(spp, mse, 0.0005).spp is None  # below the reference's noise
    assert equal_error_spp(spp, mse, 0.8 / 1024 + 0.001).extrapolated


def test_manylights_speed_tiny(jit):
    from mi_tspenv.studies.bench import format_manylights, manylights_speed

    res = manylights_speed(film=(12, 12), spp=1, frames=(0,), repeats=1, envmap_spp=(1, 4),
                           reference_spp=16)
    row = res.rows[0]
    assert row.lights > 0 and row.ns_per_light_sample["manylights"] > 0
    assert set(row.relative_mse) == {"manylights", "manylights_light_set_only",
                                     "direct_lights", "envmap_1", "envmap_4"}
    assert row.relative_mse["envmap_4"] < row.relative_mse["envmap_1"]
    rays = row.shadow_rays_alone
    assert 0 < rays.unoccluded <= rays.rays <= 12 * 12 * row.lights
    assert rays.no_rays.cpu_ms > 0 and rays.compacted.cpu_ms > 0  # (same rays: counts checked)
    assert "| 0 |" in format_manylights(res)



def draw_probe_class():
    """A delta BSDF of the active variant that passes light straight through with weight
    ``2 u`` (``u`` its first sample, mean 1): a path through two of them carries
    ``4 u_1 u_2``, mean 1 when the two vertices draw independent numbers, 4/3 when both draw
    the same one."""
    flags = mi.BSDFFlags.DeltaTransmission | mi.BSDFFlags.FrontSide | mi.BSDFFlags.BackSide

    class DrawProbe(mi.BSDF):
        def __init__(self, props):
            mi.BSDF.__init__(self, props)
            self.m_components = [flags]
            self.m_flags = flags

        def sample(self, ctx, si, sample1, sample2, active=True):
            bs = dr.zeros(mi.BSDFSample3f)
            bs.wo = -si.wi
            bs.pdf = mi.Float(1.0)
            bs.eta = mi.Float(1.0)
            bs.sampled_type = mi.UInt32(+mi.BSDFFlags.DeltaTransmission)
            bs.sampled_component = mi.UInt32(0)
            return bs, mi.Color3f(2.0 * sample1)

        def eval(self, ctx, si, wo, active=True):
            return mi.Color3f(0.0)

        def pdf(self, ctx, si, wo, active=True):
            return mi.Float(0.0)

        def eval_pdf(self, ctx, si, wo, active=True):
            return mi.Color3f(0.0), mi.Float(0.0)

        def to_string(self):
            return "DrawProbe"

    return DrawProbe


def test_path_vertices_draw_independent_numbers(tmp_path, jit):
    """The path loop carries the sampler's state from vertex to vertex."""
    path = tmp_path / "white.exr"
    write_exr(path, np.ones((16, 32, 3), np.float32))
    probe = draw_probe_class()
    mi.register_bsdf("draw_probe", lambda props: probe(props))
    sheet = {"type": "rectangle", "bsdf": {"type": "draw_probe"}}
    scene = mi.load_dict({
        **plane_scene(env(str(path)), res=32),
        "integrator": {"type": "manylights", "max_depth": 3},
        "plane": {**sheet, "to_world": mi.ScalarTransform4f().rotate([1, 0, 0], -90).scale(5)},
        "upper": {**sheet, "to_world": mi.ScalarTransform4f().translate([0, 0.5, 0])
                  .rotate([1, 0, 0], -90).scale(5)},
    })
    img = np.array(mi.render(scene, seed=2, spp=16))
    # 16,384 paths through both sheets to the white sky below: mean 1 (sd 0.007), 4/3 if the
    # second vertex reused the first one's numbers
    assert abs(img.mean() - 1.0) < 0.03, img.mean()


def test_frames_and_light_counts_reuse_the_kernels(tmp_path, jit):
    """A frame with another light set (and light count) runs only kernels the first frame ran:
    no table of the light set is a constant in a kernel."""
    from test_emitter import kernels_only_with

    from mi_tspenv.render.loop import RenderConfig, open_session, render_frame

    cfg = RenderConfig(scene=str(SPHERES), out=str(tmp_path / "o"), sequence="flame",
                       n_frames=4, env_resolution=(32, 16), resolution=(16, 12), spp=2,
                       cache_dir=str(tmp_path / "store"))
    session = open_session(cfg)
    assert str(session.scene.integrator()).startswith("ManyLights")
    only_second = kernels_only_with(lambda: render_frame(session, 0),
                                    lambda: render_frame(session, 3))
    lights = {len(session.env.lights[t].lights) for t in (0, 3)}
    assert len(lights) == 2, lights  # the light count changed
    assert not only_second, only_second



def test_tables_read_with_the_same_kernel_wherever_numpy_put_them(jit):
    """A light table gathered in packets gives one kernel whatever the alignment of the numpy
    array it was made from (Dr.Jit maps that memory and packet-gathers only aligned memory)."""
    from test_emitter import _kernel_hashes

    from mi_tspenv.render.jit import float_table

    buf = np.arange(64 + 16, dtype=np.float32)
    index = dr.arange(mi.UInt32, 16) % 8
    hashes, values = set(), []
    for offset in range(8):  # 4-byte steps: every alignment modulo 32 bytes
        table = float_table(buf[offset:offset + 64])

        def read(table=table):
            values.append(np.array(dr.gather(mi.Vector4f, table, index)))

        hashes |= _kernel_hashes(read)
    assert len(hashes) == 1, hashes
    for offset, v in enumerate(values):
        expected = buf[offset:offset + 64].reshape(-1, 4)[np.arange(16) % 8].T
        assert np.array_equal(v, expected)
