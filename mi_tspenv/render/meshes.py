"""Triangle meshes of the shipped scenes' round shapes (``scenes/cylinder.ply``, ``sphere.ply``).

Mitsuba's analytic ``cylinder`` and ``sphere`` are Embree *user geometry* in the LLVM
variants: once a scene holds any, every ray of the scene costs about twice as much as in a
scene of triangles alone (``scenes/reading_room.xml``, 256x256, 4 spp, ``manylights``: CPU time
0.54 times the analytic scene's with both kinds meshed, 0.99 with the cylinders alone meshed;
results/BENCH.md). The scenes therefore use these meshes, placed by a ``to_world``:

- :func:`tube`: the open unit cylinder of Mitsuba's ``cylinder`` (radius 1, ``z`` from 0 to 1,
  no caps), outward smooth normals. Mitsuba's ``p0``, ``p1``, ``radius`` become
  ``scale(radius, radius, |p1 - p0|)``, then a rotation taking ``+z`` to ``p1 - p0``, then
  ``translate(p0)``.
- :func:`uv_sphere`: the unit sphere, outward smooth normals; ``center``, ``radius`` become
  ``scale(radius)``, then ``translate(center)``.

The committed files are :func:`write_scene_meshes`' output (``tests/test_meshes.py`` checks
that they still are); regenerate them with
``python -c "from mi_tspenv.render.meshes import write_scene_meshes; write_scene_meshes()"``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..fileio import atomic_write_bytes

#: Segments around the cylinder (the silhouette lies within ``1 - cos(pi / 32)``, 0.5 % of the
#: radius, of the analytic one).
TUBE_SEGMENTS = 32
#: Segments around and from pole to pole of the sphere (silhouette within 0.05 % of the radius).
SPHERE_SEGMENTS = (96, 48)


def tube(segments: int = TUBE_SEGMENTS) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The open unit cylinder: radius 1 around ``z``, ``z`` in [0, 1].

    Parameters
    ----------
    segments
        Quads around the axis (two triangles each), at least 3.

    Returns
    -------
    vertices, normals
        ``(2 * segments, 3)`` float32: the ring at ``z = 0``, then the ring at ``z = 1``, and the
        outward unit normals ``(cos a, sin a, 0)``.
    faces
        ``(2 * segments, 3)`` int32, counter-clockwise seen from outside.
    """
    if segments < 3:
        raise ValueError(f"tube: segments must be >= 3, not {segments}")
    a = 2.0 * np.pi * np.arange(segments) / segments
    ring = np.stack([np.cos(a), np.sin(a), np.zeros(segments)], axis=1)
    vertices = np.concatenate([ring, ring + [0.0, 0.0, 1.0]])
    normals = np.concatenate([ring, ring])
    i = np.arange(segments)
    j = (i + 1) % segments
    faces = np.concatenate([np.stack([i, j, segments + j], axis=1),
                            np.stack([i, segments + j, segments + i], axis=1)])
    return vertices.astype(np.float32), normals.astype(np.float32), faces.astype(np.int32)


def uv_sphere(around: int = SPHERE_SEGMENTS[0],
              rows: int = SPHERE_SEGMENTS[1]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The unit sphere as a latitude-longitude mesh, the normals equal to the positions.

    Parameters
    ----------
    around
        Segments around the ``z`` axis, at least 3.
    rows
        Segments from pole (``+z``) to pole, at least 2.

    Returns
    -------
    vertices, normals
        ``(2 + around * (rows - 1), 3)`` float32: the north pole, the rings, the south pole.
    faces
        ``(2 * around * (rows - 1), 3)`` int32, counter-clockwise seen from outside.
    """
    if around < 3 or rows < 2:
        raise ValueError(f"uv_sphere: needs around >= 3 and rows >= 2, not {around}, {rows}")
    theta = np.pi * np.arange(1, rows) / rows
    phi = 2.0 * np.pi * np.arange(around) / around
    st, ct = np.sin(theta)[:, None], np.cos(theta)[:, None]
    rings = np.stack([st * np.cos(phi), st * np.sin(phi), np.broadcast_to(ct, (rows - 1, around))],
                     axis=-1).reshape(-1, 3)
    vertices = np.concatenate([[[0.0, 0.0, 1.0]], rings, [[0.0, 0.0, -1.0]]])
    south = len(vertices) - 1

    def at(row, col):
        return 1 + row * around + col % around

    col = np.arange(around)
    faces = [np.stack([np.zeros(around, dtype=np.int64), at(0, col), at(0, col + 1)], axis=1)]
    for r in range(rows - 2):
        faces.append(np.stack([at(r, col), at(r + 1, col), at(r + 1, col + 1)], axis=1))
        faces.append(np.stack([at(r, col), at(r + 1, col + 1), at(r, col + 1)], axis=1))
    faces.append(np.stack([np.full(around, south), at(rows - 2, col + 1), at(rows - 2, col)],
                          axis=1))
    vertices = vertices.astype(np.float32)
    return vertices, vertices.copy(), np.concatenate(faces).astype(np.int32)


def ply_bytes(vertices: np.ndarray, normals: np.ndarray, faces: np.ndarray) -> bytes:
    """A binary little-endian PLY of a triangle mesh with vertex normals (what Mitsuba reads)."""
    header = (f"ply\nformat binary_little_endian 1.0\nelement vertex {len(vertices)}\n"
              "property float x\nproperty float y\nproperty float z\n"
              "property float nx\nproperty float ny\nproperty float nz\n"
              f"element face {len(faces)}\nproperty list uchar int vertex_indices\n"
              "end_header\n").encode("ascii")
    vert = np.concatenate([vertices, normals], axis=1).astype("<f4")
    face = np.zeros(len(faces), dtype=[("n", "u1"), ("i", "<i4", (3,))])
    face["n"] = 3
    face["i"] = faces
    return header + vert.tobytes() + face.tobytes()


#: The shipped mesh files, by name, and how each is made.
SCENE_MESHES = {"cylinder.ply": tube, "sphere.ply": uv_sphere}


def write_scene_meshes(folder: Path | None = None) -> list[Path]:
    """Write :data:`SCENE_MESHES` into ``folder`` (the checkout's ``scenes/`` by default).

    Returns
    -------
    list of Path
        The files written.
    """
    folder = Path(folder) if folder is not None else Path(__file__).resolve().parents[2] / "scenes"
    if not folder.is_dir():
        raise FileNotFoundError(f"write_scene_meshes: {folder}: no such folder")
    paths = []
    for name, make in SCENE_MESHES.items():
        paths.append(folder / name)
        atomic_write_bytes(paths[-1], ply_bytes(*make()))
    return paths
