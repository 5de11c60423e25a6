"""The ``tspenvmap`` emitter: registration, loading, frames, agreement with ``envmap``, sampling."""

from __future__ import annotations

from pathlib import Path

import drjit as dr
import mitsuba as mi
import numpy as np
import pytest

import mi_tspenv  # conftest imported it first: it prepares LLVM and registers the plugins
from mi_tspenv.frameio import write_exr
from mi_tspenv.render import envtexture
from mi_tspenv.render.emitter import UNPLACED, is_tspenvmap
from mi_tspenv.sphere import frame_power


def random_frame(h: int = 16, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    frame = rng.random((h, 2 * h, 3)).astype(np.float32) * 2.0
    frame[h // 4, 3] = 40.0  # a bright spot
    return frame


def exr(tmp_path: Path, name: str, frame: np.ndarray) -> str:
    path = tmp_path / name
    write_exr(path, frame)
    return str(path)


def env_dict(filename: str, **kw) -> dict:
    return {"type": "tspenvmap", "filename": filename, "method": "tsp", "cache_dir": "none", **kw}


def unit_directions(n: int, seed: int = 1) -> np.ndarray:
    d = np.random.default_rng(seed).normal(size=(n, 3))
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def eval_directions(emitter, d: np.ndarray) -> np.ndarray:
    si = dr.zeros(mi.SurfaceInteraction3f, len(d))
    si.wi = mi.Vector3f(-d.T.astype(np.float32))
    return np.array(emitter.eval(si)).T


def test_registered_in_both_variants(tmp_path):
    frame = random_frame(8)
    path = exr(tmp_path, "f.exr", frame)
    before = mi.variant()
    try:
        for variant in ("scalar_rgb", "llvm_ad_rgb"):
            try:
                mi_tspenv.set_variant(variant)
            except RuntimeError as e:
                pytest.skip(f"{variant} unavailable: {e}")
            env = mi.load_dict(env_dict(path, mode="strata"))
            assert is_tspenvmap(env)
            assert mi.load_dict({"type": "manylights"}) is not None
            if variant == "scalar_rgb":
                ref = mi.load_dict({"type": "envmap", "filename": path})
                si = mi.SurfaceInteraction3f()
                si.wi = mi.Vector3f(-0.3, -0.5, 0.81)
                assert np.allclose(np.array(env.eval(si)), np.array(ref.eval(si)), rtol=1e-5)
                ds, w = env.sample_direction(mi.Interaction3f(), mi.Point2f(0.3, 0.7))
                assert ds.pdf > 0 and np.isclose(env.pdf_direction(mi.Interaction3f(), ds),
                                                 ds.pdf, rtol=1e-4)
    finally:
        mi_tspenv.set_variant(before)


SCENE_XML = """<scene version="3.0.0">
    <integrator type="manylights"/>
    <emitter type="tspenvmap" id="env">
        <string name="filename" value="{filename}"/>
        <integer name="frame" value="0"/>
        <string name="method" value="tsp"/>
        <string name="mode" value="{mode}"/>
        <string name="cache_dir" value="{cache}"/>
        <float name="scale" value="2"/>
    </emitter>
    <shape type="sphere"/>
</scene>"""


@pytest.mark.parametrize("mode", ["lights", "strata"])
def test_xml_load(tmp_path, jit, mode, monkeypatch):
    monkeypatch.setenv("MI_TSPENV_TRUST_SCENE_CACHE", "1")  # a scene's cache_dir is opt-in
    path = exr(tmp_path, "f.exr", random_frame(8))
    scene = mi.load_string(SCENE_XML.format(filename=path, mode=mode, cache=tmp_path / "c"))
    env = scene.emitters()[0]
    assert is_tspenvmap(env) and env.mode == mode and env.scale == 2.0
    assert len(env.frame_lights.lights) > 0
    # A delta emitter is not the scene's environment in Mitsuba; the continuous one is.
    assert (scene.environment() is None) == (mode == "lights")
    assert any((tmp_path / "c").iterdir()), "the light set was not cached"


def test_traverse_frame_update(tmp_path, jit):
    seq_dir = tmp_path / "seq"
    seq_dir.mkdir()
    frames = [random_frame(8, seed=s) for s in range(3)]
    frames[2] *= 5.0
    for i, f in enumerate(frames):
        write_exr(seq_dir / f"f_{i:03d}.exr", f)
    scene = mi.load_dict({"type": "scene", "env": env_dict(str(seq_dir), mode="strata")})
    env = scene.emitters()[0]
    params = mi.traverse(scene)
    assert "env.frame" in params
    d = unit_directions(64)
    assert np.allclose(eval_directions(env, d), envtexture.lookup(frames[0], d), rtol=1e-4)
    power0 = env.frame_lights.lights.total_power()
    params["env.frame"] = 2
    params.update()
    assert env.frame_index == 2
    assert np.allclose(env.frame_lights.lights.total_power(), frame_power(frames[2]), rtol=1e-5)
    assert not np.allclose(power0, env.frame_lights.lights.total_power())
    assert np.allclose(eval_directions(env, d), envtexture.lookup(frames[2], d), rtol=1e-4)
    params["env.frame"] = 7
    with pytest.raises(Exception, match="outside the sequence"):
        params.update()


@pytest.mark.parametrize("mode", ["lights", "strata"])
def test_eval_matches_envmap(tmp_path, jit, mode):
    frame = random_frame(16)
    path = exr(tmp_path, "f.exr", frame)
    to_world = mi.ScalarTransform4f().rotate([0, 1, 0], 70).rotate([1, 0, 0], 25)
    env = mi.load_dict(env_dict(path, mode=mode, to_world=to_world, scale=1.7))
    ref = mi.load_dict({"type": "envmap", "filename": path, "to_world": to_world, "scale": 1.7})
    d = unit_directions(20000)
    a, b = eval_directions(env, d), eval_directions(ref, d)
    assert np.abs(a - b).max() <= 1e-5 * np.abs(b).max()
    # and the numpy reference of the same lookup (in the emitter's local frame)
    m = np.array(to_world.matrix, dtype=np.float64).reshape(4, 4)[:3, :3]
    local = d @ m  # inverse rotation (row vectors)
    assert np.allclose(envtexture.lookup(frame, local) * 1.7, b, rtol=1e-4, atol=1e-4)


def _chi2(extra: dict) -> tuple[bool, str]:
    """Mitsuba's own chi^2 test of sample_direction against pdf_direction (as for envmap)."""
    from mitsuba.chi2 import ChiSquareTest, EmitterAdapter, SphericalDomain

    sample_func, pdf_func = EmitterAdapter("tspenvmap", extra)
    test = ChiSquareTest(domain=SphericalDomain(), sample_func=sample_func, pdf_func=pdf_func,
                         sample_dim=2, ires=32)
    return test.run(), test.messages


@pytest.mark.parametrize("kind", ["one_pixel", "constant", "museum"])
def test_chi2_strata(tmp_path, jit, kind, monkeypatch):
    monkeypatch.chdir(tmp_path)  # a failing test writes chi2_data.py into the working folder
    if kind == "one_pixel":
        frame = np.zeros((16, 32, 3), np.float32)
        frame[5, 11] = 1.0
        extra = env_dict(exr(tmp_path, "p.exr", frame), mode="strata")
    elif kind == "constant":
        frame = np.ones((32, 64, 3), np.float32)
        extra = env_dict(exr(tmp_path, "c.exr", frame), mode="strata")
    else:
        from synthetic import captured_map_file

        museum = captured_map_file("museum.exr", tmp_path)  # or its generated stand-in
        extra = env_dict(str(museum), mode="strata", resolution="128x64")
    ok, messages = _chi2(extra)
    assert ok, messages


def _one_pixel(tmp_path, row: int, col: int, h: int = 32) -> str:
    frame = np.zeros((h, 2 * h, 3), np.float32)
    frame[row, col] = 1000.0
    return exr(tmp_path, f"p{row}_{col}.exr", frame)


@pytest.mark.parametrize("row, col", [(5, 30), (12, 9), (16, 40), (20, 0), (20, 63)])
def test_chi2_strata_one_pixel(tmp_path, jit, monkeypatch, row, col):
    """Black maps but for one pixel: mid-sphere, near a pole and on the u = 0 seam (away from
    the chi^2 grid's own poles, world +-z, where its bins cannot integrate a spot)."""
    monkeypatch.chdir(tmp_path)
    ok, messages = _chi2(env_dict(_one_pixel(tmp_path, row, col), mode="strata"))
    assert ok, messages


#: The map's north pole on the chi^2 grid's pole: there its cells are thin wedges in
#: (phi, cos theta), the coordinates the strata density is bilinear in.
POLE_UP = mi.ScalarTransform4f().rotate([1, 0, 0], 90)


@pytest.mark.parametrize("row, col", [(1, 30), (1, 63), (30, 20), (30, 0)])
def test_chi2_strata_one_pixel_near_poles(tmp_path, jit, monkeypatch, row, col):
    monkeypatch.chdir(tmp_path)
    ok, messages = _chi2(env_dict(_one_pixel(tmp_path, row, col), mode="strata",
                                  to_world=POLE_UP))
    assert ok, messages


@pytest.mark.parametrize("row, col", [(0, 10), (31, 7), (0, 63)])
def test_strata_one_pixel_on_pole_rows_is_unbiased(tmp_path, jit, row, col):
    """A pixel on the first or last row (Mitsuba's ``envmap`` cannot sample its radiance: it
    weighs texels by sin theta, 0 there): E[weight] is the integral of the radiance, and the
    samples' share of each band of cos theta is the density's (fine quadrature)."""
    path = _one_pixel(tmp_path, row, col)
    env = mi.load_dict(env_dict(path, mode="strata"))
    n = 1 << 20
    sample = mi.Point2f(np.random.default_rng(row + col).random((2, n)).astype(np.float32))
    ds, w = env.sample_direction(dr.zeros(mi.Interaction3f, n), sample)
    frame = np.zeros((32, 64, 3), np.float32)
    frame[row, col] = 1000.0
    total = envtexture.cell_power(frame).sum(axis=(0, 1))
    assert np.allclose(np.array(w).mean(axis=1), total, rtol=0.01)
    # band shares against a quadrature of pdf_direction (40 bands of the pole patch row)
    z_in = np.cos(np.pi / 31)
    lo, hi = (z_in, 1.0) if row == 0 else (-1.0, -z_in)
    edges = np.linspace(lo, hi, 41)
    share = np.histogram(np.array(ds.d)[1], edges)[0] / n
    zq = np.linspace(lo, hi, 40 * 200 + 1)
    zq = 0.5 * (zq[1:] + zq[:-1])
    phi = (np.arange(4096) + 0.5) / 4096 * 2 * np.pi
    zz, pp = np.meshgrid(zq, phi, indexing="ij")
    sin = np.sqrt(1 - zz**2)
    d = np.stack([sin * np.sin(pp), zz, -sin * np.cos(pp)], -1).reshape(-1, 3)
    q = dr.zeros(mi.DirectionSample3f, len(d))
    q.d = mi.Vector3f(d.T.astype(np.float32))
    pdf = np.array(env.pdf_direction(dr.zeros(mi.Interaction3f, len(d)), q)).reshape(zz.shape)
    expect = pdf.sum(axis=1).reshape(40, 200).sum(axis=1) * (zq[1] - zq[0]) * 2 * np.pi / 4096
    assert abs(expect.sum() - 1.0) < 1e-3
    sigma = np.sqrt(expect / n) + 1e-6
    assert np.max(np.abs(share - expect) / sigma) < 5.0


@pytest.mark.parametrize("warp, order", [("nested", "id"), ("patches", "id-morton"),
                                         ("nested", "id-morton"), ("patches", "morton"),
                                         ("nested", "rows"), ("conditional", "rows"),
                                         ("hierarchical", "rows")])
def test_chi2_strata_warps(tmp_path, jit, monkeypatch, warp, order):
    """Every warp and order of the patches draws from the same density."""
    monkeypatch.chdir(tmp_path)
    path = exr(tmp_path, "w.exr", random_frame(16))
    ok, messages = _chi2(env_dict(path, mode="strata", warp=warp, order=order))
    assert ok, messages
    ok, messages = _chi2(env_dict(_one_pixel(tmp_path, 12, 9), mode="strata", warp=warp,
                                  order=order))
    assert ok, messages


@pytest.mark.parametrize("key", ["warp", "order"])
def test_unknown_warp_or_order(tmp_path, jit, key):
    with pytest.raises(Exception, match=f"{key}: unknown 'spiral'"):
        mi.load_dict(env_dict(exr(tmp_path, "f.exr", random_frame(8)), mode="strata",
                              **{key: "spiral"}))


def test_chi2_strata_rotated(tmp_path, jit, monkeypatch):
    monkeypatch.chdir(tmp_path)
    frame = random_frame(16)
    extra = env_dict(exr(tmp_path, "r.exr", frame), mode="strata",
                     to_world=mi.ScalarTransform4f().rotate([0.6, 0.8, 0], 40))
    ok, messages = _chi2(extra)
    assert ok, messages


def test_lights_mode_delta_and_weights(tmp_path, jit):
    frame = random_frame(16)
    to_world = mi.ScalarTransform4f().rotate([0, 0, 1], 30)
    env = mi.load_dict(env_dict(exr(tmp_path, "f.exr", frame), mode="lights",
                                to_world=to_world, scale=0.5))
    assert env.flags() & mi.EmitterFlags.DeltaDirection
    lights = env.frame_lights.lights
    # The light powers are the frame's integral (docs/interface.md), times scale.
    assert np.allclose(lights.total_power(), frame_power(frame), rtol=1e-5)
    n = 200_000
    sample = mi.Point2f((np.arange(n) + 0.5) / n, np.full(n, 0.5))
    it = dr.zeros(mi.Interaction3f, n)
    ds, w = env.sample_direction(it, sample)
    assert bool(dr.all(ds.delta))
    assert np.allclose(np.array(w).mean(axis=1), 0.5 * frame_power(frame), rtol=2e-3)
    assert np.max(np.array(env.pdf_direction(it, ds))) == 0.0
    # every sampled direction is a light direction, rotated by to_world
    m = np.array(to_world.matrix, dtype=np.float64).reshape(4, 4)[:3, :3]
    world = lights.directions @ m.T
    d = np.array(ds.d).T[:: n // 97]
    assert np.max(np.min(np.linalg.norm(d[:, None] - world[None], axis=2), axis=1)) < 1e-5
    # weight == power / P(light)
    idx = np.array(ds.uv.x).astype(np.int64)[:: n // 97]
    pdf = np.array(ds.pdf)[:: n // 97]
    assert np.allclose(np.array(w).T[:: n // 97] * pdf[:, None],
                       0.5 * lights.power[idx], rtol=1e-4, atol=1e-7)


def test_strata_weight_is_eval_over_pdf(tmp_path, jit):
    env = mi.load_dict(env_dict(exr(tmp_path, "f.exr", random_frame(16)), mode="strata"))
    rng = np.random.default_rng(3)
    n = 50_000
    sample = mi.Point2f(rng.random((2, n)).astype(np.float32))
    si = dr.zeros(mi.SurfaceInteraction3f, n)
    ds, w = env.sample_direction(si, sample)
    si.wi = -ds.d
    w2 = env.eval(si) / env.pdf_direction(si, ds)
    ok = np.array(ds.pdf) > 0
    assert ok.mean() > 0.999
    assert np.allclose(np.array(w)[:, ok], np.array(w2)[:, ok], rtol=2e-3)
    # E[weight] is the emitter's total (interpolated) power
    assert np.allclose(np.array(w).mean(axis=1),
                       envtexture.cell_power(random_frame(16)).sum(axis=(0, 1)), rtol=0.03)


def _small_scene(env: dict, integrator: dict, spp: int, res: int = 24) -> dict:
    return {
        "type": "scene",
        "integrator": integrator,
        "sensor": {
            "type": "perspective", "fov": 45,
            "to_world": mi.ScalarTransform4f().look_at([0, 2.5, 4], [0, 0.4, 0], [0, 1, 0]),
            "film": {"type": "hdrfilm", "width": res, "height": res, "rfilter": {"type": "box"}},
            "sampler": {"type": "independent", "sample_count": spp},
        },
        "env": env,
        "floor": {"type": "rectangle", "bsdf": {"type": "diffuse"},
                  "to_world": mi.ScalarTransform4f().rotate([1, 0, 0], -90).scale(3)},
        "ball": {"type": "sphere", "to_world": mi.ScalarTransform4f().translate([0, 0.6, 0])
                 .scale(0.6), "bsdf": {"type": "roughconductor", "alpha": 0.3}},
    }


def test_path_strata_converges_to_envmap(tmp_path, jit):
    path = exr(tmp_path, "f.exr", random_frame(16))
    integ = {"type": "path", "max_depth": 3}
    spp = 256
    a = np.array(mi.render(mi.load_dict(_small_scene(env_dict(path, mode="strata"), integ, spp)),
                           seed=1))
    b = np.array(mi.render(mi.load_dict(_small_scene({"type": "envmap", "filename": path}, integ,
                                                     spp)), seed=2))
    # the image means agree closely, and 4x4 blocks agree within the Monte Carlo noise
    assert abs(a.mean() / b.mean() - 1.0) < 0.01
    blocks = [x.reshape(6, 4, 6, 4, 3).mean(axis=(1, 3)) for x in (a, b)]
    rel = np.abs(blocks[0] - blocks[1]) / (0.5 * (blocks[0] + blocks[1]) + 1e-3)
    assert np.median(rel) < 0.03 and rel.max() < 0.15


@pytest.mark.parametrize("mode", ["lights", "strata"])
def test_black_frame(tmp_path, jit, mode):
    path = exr(tmp_path, "black.exr", np.zeros((8, 16, 3), np.float32))
    env = mi.load_dict(env_dict(path, mode=mode))
    it = dr.zeros(mi.Interaction3f, 16)
    ds, w = env.sample_direction(it, mi.Point2f(0.3, 0.4))
    assert np.array(w).max() == 0.0 and np.array(env.pdf_direction(it, ds)).max() == 0.0
    for integrator in ("manylights", "direct"):
        img = np.array(mi.render(mi.load_dict(_small_scene(env_dict(path, mode=mode),
                                                           {"type": integrator}, 1, res=4))))
        assert np.isfinite(img).all() and img.max() == 0.0


def _render_hidden(env: dict, integrator: dict, spp: int, seed: int = 0,
                   place: bool = True) -> np.ndarray:
    from mi_tspenv.render.scene import attach

    scene = mi.load_dict(_small_scene(env, {**integrator, "hide_emitters": True}, spp))
    if place:
        attach(scene)
    return np.array(mi.render(scene, seed=seed))


@pytest.mark.parametrize("integrator", ["ptracer", "volpath"])
@pytest.mark.parametrize("mode", ["lights", "strata"])
def test_other_integrators_match_envmap(tmp_path, jit, integrator, mode):
    """Light tracing (sample_ray) and volpath light the scene as they do with ``envmap``."""
    path = exr(tmp_path, "f.exr", random_frame(16))
    integ = {"type": integrator, "max_depth": 3}
    a = _render_hidden(env_dict(path, mode=mode), integ, 256, seed=1)
    b = _render_hidden({"type": "envmap", "filename": path}, integ, 256, seed=2)
    assert a.mean() > 0 and np.isfinite(a).all()
    assert abs(a.mean() / b.mean() - 1.0) < 0.03


def test_light_tracing_unplaced_fails_in_one_line(tmp_path, jit):
    """After plain mi.load_dict Mitsuba gives a Python emitter no scene: ptracer is refused."""
    path = exr(tmp_path, "f.exr", random_frame(8))
    with pytest.raises(Exception) as e:
        _render_hidden(env_dict(path, mode="strata"), {"type": "ptracer"}, 1, place=False)
    chain, err = [], e.value
    while err is not None:  # mi.render wraps the plugin's exception
        chain.append(str(err))
        err = err.__cause__ or err.__context__
    assert any(UNPLACED in m for m in chain), chain


def _kernel_hashes(change) -> set[str]:
    """The hashes of the JIT kernels that ``change()`` launches (compiled or from the cache).

    Work left scheduled by earlier code is evaluated first: Dr.Jit fuses whatever is scheduled
    into one kernel, so leftovers would change the kernels ``change()`` is seen to launch.
    """
    dr.eval()
    dr.sync_thread()
    dr.set_flag(dr.JitFlag.KernelHistory, True)
    try:
        dr.kernel_history()  # clears it
        change()
        return {k["hash"] for k in dr.kernel_history() if k.get("type") == dr.KernelType.JIT}
    finally:
        dr.set_flag(dr.JitFlag.KernelHistory, False)


def kernels_only_with(first, second) -> set[str]:
    """The JIT kernels (:func:`_kernel_hashes`) that both of two runs of ``second()`` launch and
    none of three runs of ``first()``, run in turn (first, second, first, second, first).

    A kernel holding a value of ``second`` as a constant is launched at every run of it and at
    no run of ``first``; the set is empty where no kernel does. Which value-free kernels Dr.Jit
    launches apart or fuses depends on what else is scheduled, and varied in the whole test
    session: in one run of the suite in five, a run of ``second`` launched one kernel that two
    runs of ``first`` had not. Such a kernel is left out unless it comes back at the next run
    of ``second`` and at none of ``first``'s.
    """
    runs = [_kernel_hashes(f) for f in (first, second, first, second, first)]
    return (runs[1] & runs[3]) - (runs[0] | runs[2] | runs[4])


@pytest.mark.parametrize("key, value", [("scale", 2.5), ("to_world", "rotation")])
@pytest.mark.parametrize("mode", ["lights", "strata"])
def test_scale_and_to_world_never_recompile(tmp_path, jit, mode, key, value):
    """A second value launches no kernel that the first value does not: none holds the value
    as a constant (:func:`kernels_only_with`).

    Judged by kernel hashes, not by Dr.Jit's cache hits: a kernel with the value baked in is a
    cache hit on a machine that rendered the same value before, and compiles on a fresh one.
    """
    path = exr(tmp_path, "f.exr", random_frame(8))
    scene = mi.load_dict(_small_scene(env_dict(path, mode=mode), {"type": "direct"}, 1, res=8))
    params = mi.traverse(scene)
    images = []

    def change(v):
        params[f"env.{key}"] = v
        params.update()
        images.append(np.array(mi.render(scene, seed=0)))

    if value == "rotation":
        first, second = (mi.ScalarTransform4f().rotate([1, 0, 0], 20),
                         mi.ScalarTransform4f().rotate([0, 1, 0], 40))
    else:
        first, second = 0.5 * value, value
    only_second = kernels_only_with(lambda: change(first), lambda: change(second))
    before, after, again, after_again, last = images
    assert not np.allclose(after, before)  # the change took effect
    assert np.array_equal(again, before) and np.array_equal(last, before)
    assert np.array_equal(after_again, after)
    if key == "scale":
        assert np.allclose(after, 2.0 * before, rtol=1e-4, atol=1e-6)
    assert not only_second, only_second


@pytest.mark.parametrize("variant", ["scalar_spectral", "llvm_ad_spectral", "llvm_ad_mono"])
def test_non_rgb_variants_refused_in_one_line(tmp_path, variant):
    path = exr(tmp_path, "f.exr", random_frame(8))
    before = mi.variant()
    try:
        try:
            mi_tspenv.set_variant(variant)
        except Exception as e:  # noqa: BLE001
            pytest.skip(f"{variant} unavailable: {e}")
        with pytest.raises(Exception, match="RGB variants only"):
            mi.load_dict(env_dict(path))
    finally:
        mi_tspenv.set_variant(before)


@pytest.mark.parametrize("scene_integrator, mode, expect", [
    ("path", "strata", "path"), ("volpath", "strata", "volpath"),
    ("manylights", "strata", "direct"), ("manylights", "lights", "manylights")])
def test_render_plan_keeps_the_scenes_integrator(tmp_path, scene_integrator, mode, expect):
    """render_seq changes the scene's integrator only when asked, or where manylights cannot
    render what was asked (strata mode)."""
    from mi_tspenv.render.loop import RenderConfig, plan

    xml = tmp_path / "s.xml"
    xml.write_text(SCENE_XML.replace('type="manylights"', f'type="{scene_integrator}"').format(
        filename=exr(tmp_path, "f.exr", random_frame(8)), mode=mode, cache="none"))
    p = plan(RenderConfig(scene=str(xml), out=str(tmp_path / "out")))
    assert p["integrator"] == expect
    assert p["integrator_override"] == (None if expect == scene_integrator else expect)
    asked = plan(RenderConfig(scene=str(xml), out=str(tmp_path / "o"), integrator="direct"))
    assert asked["integrator"] == asked["integrator_override"] == "direct"


def test_method_parameters_as_typed_properties(tmp_path, jit):
    """A method's parameters as Mitsuba-typed properties, the packed params string as before."""
    path = exr(tmp_path, "f.exr", random_frame(16))
    typed = mi.load_dict(env_dict(path, n_superpixels=40, track_splits=False, alpha=0.3))
    packed = mi.load_dict(env_dict(path, params="n_superpixels=40,track_splits=false,alpha=0.3"))
    assert typed.params == packed.params == {"n_superpixels": 40, "track_splits": False,
                                             "alpha": pytest.approx(0.3)}
    assert np.array_equal(typed.frame_lights.labels, packed.frame_lights.labels)
    with pytest.raises(Exception, match="'alpha' is 0.5 as a property and 0.3 in params"):
        mi.load_dict(env_dict(path, alpha=0.5, params="alpha=0.3"))
    with pytest.raises(Exception, match="tspenvmap: params: .*n_superpixel"):
        mi.load_dict(env_dict(path, n_superpixel=40))


def test_hold_keeps_a_density_that_serves_and_stays_unbiased(tmp_path, jit, monkeypatch):
    """``hold``: frame 1 (frame 0 a little brighter in one place) keeps frame 0's density in a
    mixture; frame 2 (the bright spot elsewhere) gets its own. chi^2 holds for the mixture."""
    monkeypatch.chdir(tmp_path)
    seq = tmp_path / "seq"
    seq.mkdir()
    f0 = random_frame(16)
    f1 = f0.copy()
    f1[8, 20] *= 1.5
    f2 = f0.copy()
    f2[4, 3] = 1.0
    f2[10, 25] = 40.0
    for i, f in enumerate((f0, f1, f2)):
        write_exr(seq / f"f_{i:03d}.exr", f)
    extra = env_dict(str(seq), mode="strata", hold=0.1, frame=1)
    env = mi.load_dict(extra)
    assert env.held_frame == 0 and env._held is not None
    ok, messages = _chi2(extra)
    assert ok, messages
    n = 1 << 18
    sample = mi.Point2f(np.random.default_rng(5).random((2, n)).astype(np.float32))
    ds, w = env.sample_direction(dr.zeros(mi.Interaction3f, n), sample)
    assert np.allclose(np.array(w).mean(axis=1), envtexture.cell_power(f1).sum(axis=(0, 1)),
                       rtol=0.02)
    params = mi.traverse(env)
    params["frame"] = 2
    params.update()
    assert env.held_frame == 2 and env._held is env._cur
    params["frame"] = 1  # the held frame depends on the frame alone
    params.update()
    assert env.held_frame == 0


def test_envmap_data_shows_the_frame(tmp_path, jit):
    """``envmap`` given a frame through ``envmap_data`` (as the studies and ``--method envmap``
    do) evaluates and samples exactly as one loaded from that frame's file (Mitsuba 3.9 keeps
    its bitmap as ``(H, W + 2, 3)``: a ``W + 1`` tensor shifted and squeezed the map)."""
    from mi_tspenv.render.scene import envmap_data

    first, frame = random_frame(16, seed=3), random_frame(16, seed=4)
    frame[9, 0], frame[9, 31] = 500.0, 200.0  # sharp features on both sides of the seam
    fresh = mi.load_dict({"type": "envmap", "filename": exr(tmp_path, "b.exr", frame)})
    env = mi.load_dict({"type": "envmap", "filename": exr(tmp_path, "a.exr", first)})
    params = mi.traverse(env)
    params["data"] = envmap_data(frame)
    params.update()
    d = unit_directions(20000)
    a, b = eval_directions(env, d), eval_directions(fresh, d)
    assert np.allclose(a, b, rtol=1e-5, atol=1e-4)
    it = dr.zeros(mi.Interaction3f, len(d))
    ds = dr.zeros(mi.DirectionSample3f, len(d))
    ds.d = mi.Vector3f(d.T.astype(np.float32))
    assert np.allclose(np.array(env.pdf_direction(it, ds)), np.array(fresh.pdf_direction(it, ds)),
                       rtol=1e-4, atol=1e-6)


def test_window_samples_the_mean_density_and_stays_unbiased(tmp_path, jit, monkeypatch):
    """``window``: the density of frame 2 is the mean of the normalised densities of frames
    0..2 (the bright spot of frame 0 keeps a share though frame 2 lacks it); chi^2 holds, E[weight]
    is frame 2's integral, and ``hold`` with ``window`` is refused."""
    monkeypatch.chdir(tmp_path)
    seq = tmp_path / "seq"
    seq.mkdir()
    f0 = random_frame(16)
    f1 = random_frame(16, seed=1)
    f2 = random_frame(16, seed=2)
    f0[4, 20] = 400.0
    for i, f in enumerate((f0, f1, f2)):
        write_exr(seq / f"f_{i:03d}.exr", f)
    for warp in ("conditional", "nested"):
        extra = env_dict(str(seq), mode="strata", warp=warp, window=3, frame=2)
        ok, messages = _chi2(extra)
        assert ok, messages
    env = mi.load_dict(extra)
    masses = [envtexture.patch_tables(f).mass for f in (f0, f1, f2)]
    expect = sum(m / m.sum() for m in masses) / 3
    assert np.allclose(env._cur.mass.reshape(expect.shape), expect, rtol=1e-6)
    n = 1 << 18
    sample = mi.Point2f(np.random.default_rng(6).random((2, n)).astype(np.float32))
    ds, w = env.sample_direction(dr.zeros(mi.Interaction3f, n), sample)
    assert np.allclose(np.array(w).mean(axis=1), envtexture.cell_power(f2).sum(axis=(0, 1)),
                       rtol=0.03)
    for bad, match in (({"window": 0}, "window: must be >= 1"),
                       ({"window": 2, "hold": 0.1}, "hold and window")):
        with pytest.raises(Exception, match=match):
            mi.load_dict(env_dict(str(seq), mode="strata", **bad))
