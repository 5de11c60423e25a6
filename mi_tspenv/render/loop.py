"""Rendering a whole environment sequence: the scene is loaded once and the environment emitter
is moved from frame to frame through ``mi.traverse``.

With a light-set method the scene's ``tspenvmap`` emitter changes frame (``params["env.frame"]``);
with ``method="envmap"`` it is replaced by Mitsuba's own ``envmap`` whose ``data`` is set to each
frame (the Monte Carlo peer). Each frame is written as ``frame_%04d.exr`` (linear),
``frame_%04d.png`` (tone-mapped) and ``frame_%04d.json`` (written last: its presence means the
frame is complete), so a rerun into the same folder skips finished frames and a killed run loses
at most the frame in flight. ``run.json`` holds every parameter of the run.
"""

from __future__ import annotations

import os
import platform
import tempfile
import time
from collections.abc import Callable
from contextlib import nullcontext
from dataclasses import asdict, dataclass, field
from pathlib import Path

import drjit as dr
import mitsuba as mi
import numpy as np

from ..sequence import clean_frame, load_sequence, write_exr
from .options import parse_resolution
from .outputs import frame_done, write_frame, write_json, write_mp4
from .scene import (
    SceneOverrides,
    emitter_properties,
    envmap_data,
    integrator_type,
    load_scene,
)

#: Integrators ``render_sequence`` accepts.
INTEGRATORS = ("manylights", "direct", "path", "volpath")
#: What a rerun into the same folder must share with the run that made it.
RUN_KEY = ("scene", "sequence", "n_frames", "method", "mode", "integrator", "resolution", "spp",
           "env_resolution", "seed", "n_lights", "params", "max_depth", "exposure", "tonemap",
           "variant", "scale")


@dataclass
class RenderConfig:
    """Parameters of a sequence render. None means "as the scene file says".

    Attributes
    ----------
    scene
        Scene XML with a ``tspenvmap`` emitter.
    out
        Output folder.
    sequence, method, mode
        Override the emitter's ``filename``, ``method`` and ``mode``.
    integrator
        Integrator name; None: the scene's in ``lights`` mode, ``direct`` in ``strata`` mode and
        for ``envmap``.
    frames
        Half-open ``(start, stop)``; ``stop`` None: to the end of the sequence.
    resolution, spp
        Film ``(width, height)`` and samples per pixel.
    env_resolution
        ``(W, H)`` the frames are resampled to.
    seed
        Render seed: an int for every frame, or ``"frame"`` for the frame index.
    n_lights, params, n_frames, cache_dir
        The emitter's light budget, method parameters, built-in frame count and cache folder.
    max_depth
        ``max_depth`` of ``path``/``volpath``.
    exposure, tonemap
        PNG tone mapping (see :func:`~mi_tspenv.render.outputs.tonemap`).
    mp4, fps
        Also write ``sequence.mp4`` of the frames rendered or found.
    variant
        Mitsuba variant in use (recorded).
    """

    scene: str
    out: str
    sequence: str | None = None
    method: str | None = None
    mode: str | None = None
    integrator: str | None = None
    frames: tuple[int, int | None] = (0, None)
    resolution: tuple[int, int] | None = None
    spp: int | None = None
    env_resolution: tuple[int, int] | None = None
    seed: int | str = 0
    n_lights: int | None = None
    params: dict = field(default_factory=dict)
    n_frames: int | None = None
    cache_dir: str | None = None
    max_depth: int | None = None
    exposure: float = 0.0
    tonemap: str = "reinhard"
    mp4: bool = False
    fps: float = 24.0
    variant: str | None = None


class RunMismatch(ValueError):
    """The output folder holds a run made with other parameters."""


def _emitter_overrides(cfg: RenderConfig) -> dict:
    ov: dict = {}
    if cfg.sequence is not None:
        ov["filename"] = str(cfg.sequence)
    if cfg.method is not None and cfg.method != "envmap":
        ov["method"] = cfg.method
    if cfg.mode is not None:
        ov["mode"] = cfg.mode
    if cfg.env_resolution is not None:
        ov["resolution"] = f"{cfg.env_resolution[0]}x{cfg.env_resolution[1]}"
    if cfg.n_lights is not None:
        ov["n_lights"] = int(cfg.n_lights)
    if cfg.params:
        ov["params"] = ",".join(f"{k}={v}" for k, v in sorted(cfg.params.items()))
    if cfg.n_frames is not None:
        ov["n_frames"] = int(cfg.n_frames)
    ov["frame"] = int(cfg.frames[0])
    return ov


def _load_env_sequence(props: dict):
    """The sequence an emitter's properties name (for the ``envmap`` peer)."""
    from ..generators import GENERATORS
    from .emitter import resolve_spec

    spec = resolve_spec(props["filename"])
    n_frames = int(props.get("n_frames", "0") or 0)
    extra = {"n_frames": n_frames} if n_frames and spec in GENERATORS else {}
    return load_sequence(spec, parse_resolution(props.get("resolution", "")), **extra)


def _check_method(method: str, props: dict) -> None:
    """Fail early (ValueError) on an unknown method or method parameter."""
    from .. import methods
    from .options import parse_params

    names = methods.method_names()
    if method not in names:
        raise ValueError(f"method: unknown {method!r} (choose from {', '.join(names)})")
    params = parse_params(props.get("params", ""))
    if method in methods.ONLINE:
        try:
            methods.OnlineSampler(method, **params)
        except TypeError as e:
            raise ValueError(f"params: {e}") from None


def plan(cfg: RenderConfig) -> dict:
    """Resolve a configuration against its scene without loading the scene.

    Returns
    -------
    dict
        ``props`` (the emitter's effective properties), ``method``, ``mode``, ``integrator``
        (the name used), ``integrator_override`` (the name to put in the scene, None to keep the
        scene's element), ``integrator_props``, ``sequence`` (the loaded
        :class:`~mi_tspenv.EnvSequence`) and ``frames`` (the list of frame indices).

    Raises
    ------
    FileNotFoundError, ValueError
        On a missing scene or sequence, or frames outside the sequence.
    """
    scene = Path(cfg.scene)
    props = emitter_properties(scene, SceneOverrides(emitter=_emitter_overrides(cfg)))
    if not props.get("filename"):
        raise ValueError(f"scene: the tspenvmap emitter of {scene} has no filename")
    method = cfg.method or props.get("method", "tsp")
    mode = props.get("mode", "lights")
    integrator = cfg.integrator
    if integrator is None and (method == "envmap" or mode == "strata"):
        integrator = "direct"
    if method != "envmap":
        _check_method(method, props)
    if method == "envmap" and integrator == "manylights":
        raise ValueError("integrator: manylights sums a light set; --method envmap has none "
                         "(use direct or path)")
    override = integrator  # None: keep the scene's integrator element as it is
    if integrator is None:
        integrator = integrator_type(scene) or "path"
    integrator_props: dict = {}
    if cfg.max_depth is not None and integrator in ("path", "volpath"):
        integrator_props["max_depth"] = int(cfg.max_depth)
        override = integrator
    mi.file_resolver().prepend(str(scene.resolve().parent))
    try:
        seq = _load_env_sequence(props)
    except (FileNotFoundError, ValueError) as e:
        raise type(e)(f"sequence: {e}") from None
    start, stop = cfg.frames
    n = len(seq)
    stop = n if stop is None else stop
    if not (0 <= start < stop <= n):
        raise ValueError(f"frames: {start}:{stop} is outside the sequence {props['filename']!r} "
                         f"(frames 0:{n})")
    return {"props": props, "method": method, "mode": mode, "integrator": integrator,
            "integrator_override": override, "integrator_props": integrator_props,
            "sequence": seq,
            "frames": list(range(start, stop))}


def _run_record(cfg: RenderConfig, p: dict, scene, env) -> dict:
    sensor = scene.sensors()[0]
    size = sensor.film().crop_size()
    props = p["props"]
    return {
        "scene": str(Path(cfg.scene).resolve()),
        "sequence": props["filename"],
        "n_frames": len(p["sequence"]),
        "method": p["method"],
        "mode": p["mode"] if p["method"] != "envmap" else None,
        "integrator": p["integrator"],
        "resolution": [int(size[0]), int(size[1])],
        "spp": int(sensor.sampler().sample_count()),
        "env_resolution": list(p["sequence"][0].shape[1::-1]),
        "seed": cfg.seed,
        "n_lights": int(props.get("n_lights", "0") or 0),
        "params": props.get("params", ""),
        "max_depth": cfg.max_depth,
        "exposure": cfg.exposure,
        "tonemap": cfg.tonemap,
        "variant": mi.variant(),
        "scale": float(props.get("scale", "1") or 1),
        "frames": [p["frames"][0], p["frames"][-1] + 1],
        "cache_dir": str(env.cache_dir) if getattr(env, "cache_dir", None) else None,
        "emitter": props,
        "config": {k: v for k, v in asdict(cfg).items()},
        "versions": {"mitsuba": mi.__version__, "drjit": dr.__version__,
                     "mi_tspenv": _version(), "python": platform.python_version()},
        "host": platform.node(),
        "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    }


def _version() -> str:
    from .. import __version__

    return __version__


def _check_run(out: Path, record: dict) -> None:
    import json

    path = out / "run.json"
    if not path.is_file():
        return
    try:
        old = json.loads(path.read_text())
    except (OSError, ValueError):
        return
    for k in RUN_KEY:
        a, b = old.get(k), record.get(k)
        if json.dumps(a, sort_keys=True) != json.dumps(b, sort_keys=True):
            raise RunMismatch(f"out: {out} holds a run with other parameters ({k}: {a!r} there, "
                              f"{b!r} now); use another --out or remove it")


def render_sequence(cfg: RenderConfig,
                    progress: Callable[[int, int, dict | None], None] | None = None) -> dict:
    """Render the frames of ``cfg`` into ``cfg.out``.

    Parameters
    ----------
    cfg
        The configuration.
    progress
        Called as ``progress(done, total, info)`` after each frame (``info`` None for a frame
        skipped because it is complete) and once as ``progress(0, total, None)`` at the start.

    Returns
    -------
    dict
        ``out``, ``rendered``, ``skipped``, ``frames``, ``wall_s`` and ``mp4`` (path or None).

    Raises
    ------
    FileNotFoundError, ValueError
        On bad input (see :func:`plan`), or :class:`RunMismatch`.
    """
    wall0 = time.perf_counter()
    p = plan(cfg)
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    method, frames = p["method"], p["frames"]
    envmap_file = None
    if method == "envmap":
        fd, envmap_file = tempfile.mkstemp(dir=out, prefix=".envmap_init.", suffix=".exr")
        os.close(fd)
        write_exr(envmap_file, clean_frame(p["sequence"][frames[0]])[0])
    try:
        ov = SceneOverrides(emitter=_emitter_overrides(cfg), integrator=p["integrator_override"],
                            integrator_props=p["integrator_props"], resolution=cfg.resolution,
                            spp=cfg.spp, envmap=envmap_file)
        load0 = time.perf_counter()
        with _store_dir(cfg.cache_dir):
            scene, env_id = load_scene(cfg.scene, ov)
        load_ms = (time.perf_counter() - load0) * 1e3
    finally:
        if envmap_file is not None:
            Path(envmap_file).unlink(missing_ok=True)
    params = mi.traverse(scene)
    env = next((e for e in scene.emitters() if _is_tspenvmap(e)), None)
    record = _run_record(cfg, p, scene, env)
    _check_run(out, record)
    record["load_ms"] = load_ms
    write_json(out / "run.json", record)

    total = len(frames)
    if progress is not None:
        progress(0, total, None)
    rendered = skipped = 0
    for done, t in enumerate(frames, start=1):
        if frame_done(out, t):
            skipped += 1
            if progress is not None:
                progress(done, total, None)
            continue
        info = _render_frame(scene, params, env, env_id, p, cfg, t, record)
        write_frame(out, t, info.pop("_image"), info, cfg.exposure, cfg.tonemap)
        rendered += 1
        if progress is not None:
            progress(done, total, info)
    mp4 = None
    if cfg.mp4:
        pngs = [out / f"frame_{t:04d}.png" for t in frames]
        pngs = [png for png in pngs if png.is_file()]
        mp4 = out / "sequence.mp4"
        write_mp4(mp4, pngs, cfg.fps)
    return {"out": str(out), "rendered": rendered, "skipped": skipped, "frames": total,
            "wall_s": time.perf_counter() - wall0, "mp4": str(mp4) if mp4 else None}


def _store_dir(cache_dir: str | None):
    """The light-set store folder for the emitters made inside (None: the default)."""
    from ..store import use_store_dir

    return nullcontext() if cache_dir is None else use_store_dir(cache_dir)


def _is_tspenvmap(e) -> bool:
    from .emitter import is_tspenvmap

    return is_tspenvmap(e)


def _render_frame(scene, params, env, env_id: str, p: dict, cfg: RenderConfig, t: int,
                  record: dict) -> dict:
    """Move the environment to frame ``t``, render, and describe the result."""
    if env is not None:
        if env.frame_index != t:
            params[f"{env_id}.frame"] = t
            params.update()
        sample_ms = env.last_load_ms  # light set computed or read, emitter tables built
        fl = env.frame_lights
        extra = {"lights": len(fl.lights), "from_cache": env.last_steps == 0,
                 "sampler_ms": fl.timings_ms.get("total"),
                 "total_power": [float(x) for x in env.total_power()]}
    else:
        t0 = time.perf_counter()
        frame = clean_frame(p["sequence"][t])[0]
        params[f"{env_id}.data"] = envmap_data(frame)
        params.update()
        dr.eval()
        sample_ms = (time.perf_counter() - t0) * 1e3
        extra = {"lights": 0}
    seed = t if cfg.seed == "frame" else int(cfg.seed)
    t1 = time.perf_counter()
    img = mi.render(scene, seed=seed)
    image = np.array(img, dtype=np.float32)
    render_ms = (time.perf_counter() - t1) * 1e3
    return {"frame": t, "sample_ms": sample_ms, "render_ms": render_ms, "seed": seed,
            "method": record["method"], "mode": record["mode"],
            "integrator": record["integrator"], "spp": record["spp"],
            "resolution": record["resolution"], **extra, "_image": image}
