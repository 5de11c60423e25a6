"""``manylights`` against Mitsuba's ``path`` + ``envmap`` on a scene with a mirror and glass.

The check behind issue 11's target: ``scenes/reading_room_spheres.xml`` (the reading room with a
mirror and a glass sphere on the floor) rendered by ``manylights`` with the frame's light set,
and by ``path`` (the same ``max_depth``) with Mitsuba's ``envmap`` of the same frame (the
emitter's cleaned frame, written to an EXR), at many more samples. Reported: the relative
difference of the image means, and of the means over each sphere's pixels (found from an
``aov`` position render: pixels whose first hit lies on the sphere).

Run it with ``python -m mi_tspenv.cli.pathcheck`` (``--help`` for the sizes).

:func:`glossy_noise` (``python -m mi_tspenv.cli.pathcheck --glossy``) is the low-spp check of
glossy lobes: the default ``manylights`` (MIS of the light set with BSDF sampling) against the
light set alone, on ``scenes/spheres.xml`` (a rough-gold and a rough-plastic sphere) at 1 spp,
both against one light per environment pixel rendered the same way: RMSE and E(t) over a few
frames of ``flame``, the stability study's protocol.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np

#: The scene of the check.
SPHERES_SCENE = Path(__file__).resolve().parents[2] / "scenes" / "reading_room_spheres.xml"
#: The scene of the low-spp glossy check.
GLOSSY_SCENE = SPHERES_SCENE.parent / "spheres.xml"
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


def render_frames(scene: Path, integrator_props: dict, method: str, frames: int,
                  film: tuple[int, int], spp: int, env_res: str, sequence: str,
                  n_lights: int | None = None, seed: int = 0) -> list[np.ndarray]:
    """The first ``frames`` frames of ``sequence`` rendered by ``manylights``, one seed for all."""
    import mitsuba as mi

    from ..render.scene import SceneOverrides, load_scene

    emitter = {"filename": sequence, "method": method, "resolution": env_res,
               "n_frames": frames, "cache_dir": "none"}
    if n_lights is not None:
        emitter["n_lights"] = n_lights
    scene, env_id = load_scene(scene, SceneOverrides(
        emitter=emitter, integrator="manylights", integrator_props=integrator_props),
        spp=str(spp), width=str(film[0]), height=str(film[1]))
    params = mi.traverse(scene)
    images = []
    for t in range(frames):
        params[f"{env_id}.frame"] = t
        params.update()
        images.append(np.array(mi.render(scene, seed=seed)))
    return images


def glossy_noise(scene: Path = GLOSSY_SCENE, sequence: str = "flame", method: str = "tsp",
                 film: tuple[int, int] = (48, 48), env_res: str = "64x32", frames: int = 10,
                 spp: int = 1) -> dict:
    """``manylights``' default against ``light_set_only`` at low spp (see the module docs).

    The reference is ``mediancut`` with one light per environment pixel, rendered by the
    default ``manylights`` with the same seed (so the pixel positions' noise cancels).

    Returns
    -------
    dict
        Per integrator setting (``default``, ``light_set_only``): ``rmse`` and ``et`` (mean
        RMSE and E(t) over the frames), and the sizes.
    """
    from ..metrics import rmse, temporal_inconsistency

    w, h = (int(x) for x in env_res.split("x"))
    common = {"frames": frames, "film": film, "spp": spp, "env_res": env_res,
              "sequence": sequence}
    ref = render_frames(scene, {}, "mediancut", n_lights=w * h, **common)
    out = {"scene": Path(scene).name, "sequence": sequence, "method": method,
           "film": list(film), "env_res": env_res, "frames": frames, "spp": spp}
    for name, props in (("default", {}), ("light_set_only", {"light_set_only": True})):
        images = render_frames(scene, props, method, **common)
        out[name] = {"rmse": float(np.mean([rmse(a, b) for a, b in zip(images, ref,
                                                                          strict=True)])),
                     "et": float(np.mean(temporal_inconsistency(images, ref)))}
    return out
