"""The scenes' meshes: the committed files, their geometry, and the same shape as Mitsuba's."""

from __future__ import annotations

from pathlib import Path

import mitsuba as mi
import numpy as np
import pytest

import mi_tspenv  # noqa: F401  (registers the plugins)
from mi_tspenv.render.meshes import SCENE_MESHES, ply_bytes, tube, uv_sphere, write_scene_meshes

SCENES = Path(__file__).resolve().parents[1] / "scenes"


@pytest.mark.parametrize("name", sorted(SCENE_MESHES))
def test_committed_meshes_are_the_generators_output(name, tmp_path):
    (written,) = [p for p in write_scene_meshes(tmp_path) if p.name == name]
    assert (SCENES / name).read_bytes() == written.read_bytes()


def closed_edges(faces: np.ndarray) -> np.ndarray:
    """How often each undirected edge occurs."""
    e = np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), axis=1)
    return np.unique(e, axis=0, return_counts=True)[1]


def face_normals(v: np.ndarray, f: np.ndarray) -> np.ndarray:
    return np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])


def test_tube_is_the_unit_open_cylinder():
    v, n, f = tube(8)
    assert np.allclose(np.hypot(v[:, 0], v[:, 1]), 1.0) and set(v[:, 2]) == {0.0, 1.0}
    assert np.allclose(n[:, :2], v[:, :2]) and np.all(n[:, 2] == 0.0)
    centre = v[f].mean(axis=1)
    assert np.all(np.sum(face_normals(v, f)[:, :2] * centre[:, :2], axis=1) > 0.0)  # outward
    counts = closed_edges(f)
    assert np.sum(counts == 1) == 2 * 8 and np.all(counts <= 2)  # open only at the two rims
    with pytest.raises(ValueError, match="segments"):
        tube(2)


def test_uv_sphere_is_closed_outward_and_round():
    v, n, f = uv_sphere(24, 12)
    assert np.allclose(np.linalg.norm(v, axis=1), 1.0, atol=1e-6) and np.array_equal(v, n)
    assert np.all(closed_edges(f) == 2)  # closed, no duplicate faces
    fn = face_normals(v, f)
    assert np.all(np.sum(fn * v[f].mean(axis=1), axis=1) > 0.0)
    area = 0.5 * np.linalg.norm(fn, axis=1).sum()
    assert 0.97 * 4 * np.pi < area < 4 * np.pi
    with pytest.raises(ValueError, match="rows"):
        uv_sphere(24, 1)


def test_ply_header_counts():
    v, n, f = tube(5)
    data = ply_bytes(v, n, f)
    header, body = data.split(b"end_header\n")
    assert b"element vertex 10" in header and b"element face 10" in header
    assert len(body) == 10 * 24 + 10 * 13


def first_hits(shape: dict, origins, directions):
    scene = mi.load_dict({"type": "scene", "s": shape})
    ray = mi.Ray3f(mi.Point3f(*origins.T), mi.Vector3f(*directions.T))
    si = scene.ray_intersect(ray)
    return np.array(si.t), np.array(si.sh_frame.n).T


def test_meshes_stand_where_mitsubas_analytic_shapes_stand():
    """A leg and the vase of reading_room.xml: hit distances and normals of rays at many
    heights and angles agree with Mitsuba's cylinder and sphere to the tessellation error."""
    rng = np.random.default_rng(3)
    a = rng.uniform(0, 2 * np.pi, 400)
    # rays from 1 m away, aimed within 0.9 radius of the axis / the centre
    p0, r, length = np.array([-0.72, 0.0, -0.37]), 0.035, 0.725
    aim = p0 + np.stack([0.9 * r * rng.uniform(-1, 1, a.size) * -np.sin(a),
                         rng.uniform(0.05, 0.95, a.size) * length,
                         0.9 * r * rng.uniform(-1, 1, a.size) * np.cos(a)], axis=1)
    org = aim + np.stack([np.cos(a), np.zeros_like(a), np.sin(a)], axis=1)
    d = aim - org
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    t_ref, n_ref = first_hits({"type": "cylinder", "p0": p0.tolist(),
                               "p1": (p0 + [0, length, 0]).tolist(), "radius": r}, org, d)
    to_world = (mi.ScalarTransform4f().translate(p0.tolist()).rotate([1, 0, 0], -90)
                .scale([r, r, length]))
    t, n = first_hits({"type": "ply", "filename": str(SCENES / "cylinder.ply"),
                       "to_world": to_world}, org, d)
    assert np.all(np.isfinite(t_ref)) and np.all(np.isfinite(t))
    assert np.max(np.abs(t - t_ref)) < r * (1 - np.cos(np.pi / 32)) * 4
    assert np.min(np.sum(n * n_ref, axis=1)) > 0.999

    c, rs = np.array([-0.3, 0.9, 0.1]), 0.1
    u = rng.normal(size=(400, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    org = c + u
    d = c + 0.9 * rs * rng.uniform(-1, 1, (400, 3)) / np.sqrt(3) - org
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    t_ref, n_ref = first_hits({"type": "sphere", "center": c.tolist(), "radius": rs}, org, d)
    t, n = first_hits({"type": "ply", "filename": str(SCENES / "sphere.ply"),
                       "to_world": mi.ScalarTransform4f().translate(c.tolist()).scale(rs)},
                      org, d)
    assert np.all(np.isfinite(t_ref)) and np.all(np.isfinite(t))
    assert np.max(np.abs(t - t_ref)) < rs * 2e-3
    assert np.min(np.sum(n * n_ref, axis=1)) > 0.9999


def test_reading_room_holds_no_analytic_shapes():
    """Embree user geometry (an analytic shape) would slow every ray of the benchmark scene."""
    from mi_tspenv.render.scene import load_scene

    scene, _ = load_scene(SCENES / "reading_room.xml", width="8", height="8", env_res="32x16",
                          spp="1")
    shapes = scene.shapes()  # (Mitsuba's loader merges the meshes of one BSDF: 6 or more)
    assert len(shapes) >= 6 and all(s.is_mesh() for s in shapes)
