"""``manylights`` against Mitsuba's ``path`` + ``envmap`` on a scene with a mirror and glass.

The check behind issue 11's target: ``scenes/reading_room_spheres.xml`` (the reading room with a
mirror and a glass sphere on the floor) rendered by ``manylights`` with the frame's light set,
and by ``path`` (the same ``max_depth``) with Mitsuba's ``envmap`` of the same frame (the
emitter's cleaned frame, written to an EXR), at many more samples. Reported: the relative
difference of the image means, and of the means over each sphere's pixels (found from an
``aov`` position render: pixels whose first hit lies on the sphere).

Run it with ``python -m mi_tspenv.cli.pathcheck`` (``--help`` for the sizes).
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np

#: The scene of the check.
SPHERES_SCENE = Path(__file__).resolve().parents[2] / "scenes" / "reading_room_spheres.xml"
#: Centres and radii of the mirror and the glass sphere of ``reading_room_spheres.xml``.
BALLS = {"mirror": ((-1.15, 0.32, -0.25), 0.32), "glass": ((0.6, 0.3, -1.0), 0.3)}


def ball_masks(scene: Path, size: dict) -> dict[str, np.ndarray]:
    """Pixels whose first hit lies on each of :data:`BALLS` (a 1-spp position AOV)."""
    import mitsuba as mi

    from ..render.scene import SceneOverrides, load_scene

    aov, _ = load_scene(scene, SceneOverrides(integrator="aov",
                                              integrator_props={"aovs": "pp:position"}),
                        spp="1", **size)
    pos = np.array(mi.render(aov, seed=0))[..., :3]
    return {name: np.linalg.norm(pos - centre, axis=-1) < radius * 1.02
            for name, (centre, radius) in BALLS.items()}


def compare_with_path(scene: Path = SPHERES_SCENE, film: tuple[int, int] = (160, 120),
                      spp: int = 64, reference_spp: int = 4096, max_depth: int = 8,
                      env_res: str = "128x64", seed: int = 1) -> dict:
    """Render the scene with ``manylights`` and with ``path`` + ``envmap``; compare the means.

    Returns
    -------
    dict
        ``mean`` (relative difference of the image means, ``manylights / path - 1``), and per
        sphere ``pixels`` and ``relative``; the two images (``image``, ``reference``).
    """
    import mitsuba as mi

    from ..frameio import write_exr
    from ..render.scene import SceneOverrides, load_scene

    size = {"width": str(film[0]), "height": str(film[1])}
    ml, _ = load_scene(scene, SceneOverrides(integrator="manylights",
                                             integrator_props={"max_depth": max_depth}),
                       spp=str(spp), env_res=env_res, **size)
    img = np.array(mi.render(ml, seed=seed))
    with tempfile.TemporaryDirectory(prefix="mi_tspenv_pathcheck_") as tmp:
        frame = Path(tmp) / "frame.exr"
        write_exr(frame, ml.emitters()[0].frame_image)
        ref_scene, _ = load_scene(scene, SceneOverrides(
            envmap=str(frame), integrator="path", integrator_props={"max_depth": max_depth}),
            spp=str(reference_spp), **size)
        ref = np.array(mi.render(ref_scene, seed=seed + 1))
    balls = {}
    for name, mask in ball_masks(scene, {**size, "env_res": env_res}).items():
        n = int(mask.sum())
        balls[name] = {"pixels": n, "relative": (float(img[mask].mean() / ref[mask].mean() - 1)
                                                 if n else None)}
    return {"scene": Path(scene).name, "film": list(film), "spp": spp,
            "reference_spp": reference_spp, "max_depth": max_depth, "env_res": env_res,
            "lights": int(ml.emitters()[0].n), "mean": float(img.mean() / ref.mean() - 1),
            "balls": balls, "image": img, "reference": ref}
