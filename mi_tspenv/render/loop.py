"""Rendering a whole environment sequence: the scene is loaded once and the environment emitter
is moved from frame to frame through ``mi.traverse``.

With a light-set method the scene's ``tspenvmap`` emitter changes frame (``params["env.frame"]``);
with ``method="envmap"`` it is replaced by Mitsuba's own ``envmap`` whose ``data`` is set to each
frame (the Monte Carlo peer). Each frame is written as ``frame_%04d.exr`` (linear),
``frame_%04d.png`` (tone-mapped) and ``frame_%04d.json`` (written last: its presence means the
frame is complete, and records the frame's key), so a rerun into the same folder skips finished
frames and a killed run loses at most the frame in flight. ``run.json`` holds every parameter of
the run. The folder is a :class:`~mi_tspenv.runfolder.RunFolder`: a rerun with other parameters,
or after a frame of the sequence or the scene (or a file it names) changed, is refused instead of
mixing old and new frames, and a folder that holds the run's inputs is refused before anything is
written. Every option is checked before the first frame.
"""

from __future__ import annotations

import os
import platform
import tempfile
import time
from collections.abc import Callable, Iterator
from contextlib import nullcontext
from dataclasses import asdict, dataclass, field
from pathlib import Path

import drjit as dr
import mitsuba as mi
import numpy as np

from ..frameio import write_exr
from ..lights import check_light_extent
from ..sequence import clean_frame, load_sequence
from .options import parse_resolution
from .outputs import write_frame, write_mp4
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
RUN_KEY = ("scene", "scene_digest", "sequence", "n_frames", "method", "mode", "integrator",
           "resolution", "spp", "env_resolution", "seed", "n_lights", "params", "max_depth",
           "exposure", "tonemap", "variant", "scale", "integrator_props")
#: Largest film side and environment height accepted (memory, not taste).
MAX_FILM_SIDE = 16384
MAX_ENV_HEIGHT = 8192


@dataclass
class RenderConfig:
    """Parameters of a sequence render. None means "as the scene file says".

    Attributes
    ----------
    scene
        Scene XML with a ``tspenvmap`` emitter.
    out
        Output folder; None: the frames are rendered in memory only (:func:`render_frames`,
        :func:`render_frame`), nothing is written.
    sequence, method, mode
        Override the emitter's ``filename``, ``method`` and ``mode``.
    integrator
        Integrator name; None: the scene's, except ``direct`` where the scene's is
        ``manylights`` and the mode is ``strata`` or the method ``envmap`` (which it cannot
        render).
    frames
        Half-open ``(start, stop)`` or ``(start, stop, step)`` (every ``step``-th frame);
        ``stop`` None: to the end of the sequence.
    resolution, spp
        Film ``(width, height)`` and samples per pixel.
    env_resolution
        ``(W, H)`` the frames are resampled to.
    seed
        Render seed: an int for every frame, or ``"frame"`` for the frame index.
    n_lights, params, n_frames, cache_dir
        The emitter's light budget, method parameters, built-in frame count and cache folder.
    max_depth
        ``max_depth`` of ``path``/``volpath``/``manylights``.
    integrator_props
        Further properties of the integrator (e.g. ``manylights``' ``light_set_only``).
    exposure, tonemap
        PNG tone mapping (see :func:`~mi_tspenv.render.outputs.tonemap`).
    mp4, fps
        Also write ``sequence.mp4`` of the frames rendered or found.
    variant
        Mitsuba variant in use (recorded).
    overwrite
        Replace the outputs of an earlier run in ``out`` (:func:`clear_outputs`) instead of
        refusing a run with other parameters or input; without it earlier outputs are never
        touched.
    """

    scene: str
    out: str | None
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
    integrator_props: dict = field(default_factory=dict)
    exposure: float = 0.0
    tonemap: str = "reinhard"
    mp4: bool = False
    fps: float = 24.0
    variant: str | None = None
    overwrite: bool = False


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
    """Fail early (ValueError) on an unknown method or a bad method parameter."""
    from .. import methods
    from ..params import check_method_params
    from .options import parse_params

    names = methods.method_names()
    if method not in names:
        raise ValueError(f"method: unknown {method!r} (choose from {', '.join(names)})")
    check_method_params(method, parse_params(props.get("params", "")))


def check_options(cfg: RenderConfig) -> None:
    """Refuse options that could only fail (or write nonsense) later, naming the option.

    Raises
    ------
    ValueError
        On a film or environment resolution beyond :data:`MAX_FILM_SIDE` /
        :data:`MAX_ENV_HEIGHT`, a non-finite exposure, a frame rate <= 0 with ``mp4``, or an
        unknown tone mapping.
    """
    import math

    from .outputs import TONEMAPS

    if cfg.resolution is not None and max(cfg.resolution) > MAX_FILM_SIDE:
        raise ValueError(f"res: {cfg.resolution[0]}x{cfg.resolution[1]} is too large (at most "
                         f"{MAX_FILM_SIDE} pixels a side)")
    if cfg.env_resolution is not None and cfg.env_resolution[1] > MAX_ENV_HEIGHT:
        raise ValueError(f"env-res: {cfg.env_resolution[0]}x{cfg.env_resolution[1]} is too "
                         f"large (at most {2 * MAX_ENV_HEIGHT}x{MAX_ENV_HEIGHT})")
    if not math.isfinite(cfg.exposure):
        raise ValueError(f"exposure: must be a finite number of stops, got {cfg.exposure}")
    if cfg.mp4 and not (math.isfinite(cfg.fps) and cfg.fps > 0):
        raise ValueError(f"fps: the MP4 frame rate must be > 0, got {cfg.fps}")
    if cfg.tonemap not in TONEMAPS:
        raise ValueError(f"tonemap: unknown {cfg.tonemap!r} (choose from {', '.join(TONEMAPS)})")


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
    if (integrator is None and (method == "envmap" or mode == "strata")
            and integrator_type(scene) == "manylights"):
        integrator = "direct"  # manylights sums a light set: it cannot render these
    if method != "envmap":
        _check_method(method, props)
    if method == "envmap" and integrator == "manylights":
        raise ValueError("integrator: manylights sums a light set; --method envmap has none "
                         "(use direct or path)")
    override = integrator  # None: keep the scene's integrator element as it is
    if integrator is None:
        integrator = integrator_type(scene) or "path"
    integrator_props: dict = dict(cfg.integrator_props)
    if cfg.max_depth is not None and integrator in ("path", "volpath", "manylights"):
        integrator_props["max_depth"] = int(cfg.max_depth)
    _check_light_extent(integrator, integrator_props)
    if integrator_props:
        override = integrator
    mi.file_resolver().prepend(str(scene.resolve().parent))
    try:
        seq = _load_env_sequence(props)
    except (FileNotFoundError, ValueError) as e:
        raise type(e)(f"sequence: {e}") from None
    start, stop, *rest = cfg.frames
    step = int(rest[0]) if rest else 1
    n = len(seq)
    stop = n if stop is None else stop
    if not (0 <= start < stop <= n):
        raise ValueError(f"frames: {start}:{stop} is outside the sequence {props['filename']!r} "
                         f"(frames 0:{n})")
    if step < 1:
        raise ValueError(f"frames: the step must be >= 1, got {step}")
    first = seq[start]  # read now: a bad first frame fails before anything is written
    if first.shape[0] < 2:
        raise ValueError(f"sequence: frames of {first.shape[1]}x{first.shape[0]} pixels are too "
                         "small (at least 4x2; resample them with env-res)")
    return {"props": props, "method": method, "mode": mode, "integrator": integrator,
            "integrator_override": override, "integrator_props": integrator_props,
            "sequence": seq,
            "frames": list(range(start, stop, step))}


def _check_light_extent(integrator: str, integrator_props: dict) -> None:
    """Refuse a ``light_extent`` the run cannot use, before anything is written.

    Raises
    ------
    ValueError
        When it is given for another integrator than ``manylights`` (only it renders a light
        set) or names no extent of :data:`~mi_tspenv.lights.LIGHT_EXTENTS`.
    """
    if "light_extent" not in integrator_props:
        return
    if integrator != "manylights":
        raise ValueError(f"light_extent: only the manylights integrator renders a light set "
                         f"with it (this run uses {integrator})")
    check_light_extent(integrator_props["light_extent"])


def _run_record(cfg: RenderConfig, p: dict, scene, env) -> dict:
    sensor = scene.sensors()[0]
    size = sensor.film().crop_size()
    props = p["props"]
    # only when set: the key of a run without them is what it was before they existed
    extra = {"integrator_props": cfg.integrator_props} if cfg.integrator_props else {}
    return {
        "scene": str(Path(cfg.scene).resolve()),
        "scene_digest": scene_digest(cfg.scene, {props.get("filename", "")}),
        "sequence": props["filename"],
        "n_frames": len(p["sequence"]),
        "method": p["method"],
        "mode": p["mode"] if p["method"] != "envmap" else None,
        "integrator": p["integrator"],
        "resolution": [int(size[0]), int(size[1])],
        "spp": int(sensor.sampler().sample_count()),
        "env_resolution": list(p["sequence"][p["frames"][0]].shape[1::-1]),
        "seed": cfg.seed,
        "n_lights": int(props.get("n_lights", "0") or 0),
        "params": props.get("params", ""),
        "max_depth": cfg.max_depth,
        "exposure": cfg.exposure,
        "tonemap": cfg.tonemap,
        "variant": mi.variant(),
        "scale": float(props.get("scale", "1") or 1),
        **extra,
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


def scene_digest(path: str | Path, skip: set[str] | None = None) -> str:
    """Content digest of a scene: its XML and every file its ``filename`` properties name.

    Parameters
    ----------
    path
        The scene XML.
    skip
        ``filename`` values left out (the environment sequence, keyed by content elsewhere).
    """
    import hashlib
    import xml.etree.ElementTree as ET

    path = Path(path)
    h = hashlib.blake2b(path.read_bytes(), digest_size=16)
    for elem in ET.parse(path).getroot().iter():
        value = elem.get("value")
        if elem.get("name") != "filename" or not value or value in (skip or set()):
            continue
        f = Path(value) if Path(value).is_absolute() else path.parent / value
        if f.is_file():
            h.update(value.encode())
            h.update(hashlib.blake2b(f.read_bytes(), digest_size=16).digest())
    return h.hexdigest()


def _frame_keys(record: dict, env, seq):
    """``t -> key`` of frame ``t``'s files: the run's parameters, the scene, and the light set's
    store key (frames 0..t) or, for ``envmap``, frame ``t``'s pixels."""
    import json

    from ..sequence import frame_digest
    from ..store import chain_key

    run = chain_key(json.dumps({k: record[k] for k in RUN_KEY if k in record}, sort_keys=True,
                               default=str))
    if env is not None:
        return lambda t: chain_key(run, env.lights.key(t))
    return lambda t: chain_key(run, frame_digest(seq[t]))


@dataclass
class RenderSession:
    """A configuration's scene, loaded once, ready to render any of its frames in memory.

    Attributes
    ----------
    cfg, plan
        The configuration and its :func:`plan`.
    scene, params, env, env_id
        The loaded scene, its ``mi.traverse`` parameters, its ``tspenvmap`` emitter (None with
        ``method="envmap"``) and the environment emitter's id.
    record
        What ``run.json`` holds (:data:`RUN_KEY` and the rest).
    folder
        The output folder (:class:`~mi_tspenv.runfolder.RunFolder`; checked, not yet opened);
        None for a render in memory (``cfg.out`` None).
    key
        ``t -> key`` of frame ``t``'s files (recorded in its JSON).
    """

    cfg: RenderConfig
    plan: dict
    scene: object
    params: object
    env: object
    env_id: str
    record: dict
    folder: object
    key: Callable[[int], str]

    def done(self) -> set[int]:
        """The frames complete in the folder with their current key.

        Raises
        ------
        RunMismatch
            When a complete frame was made from other input.
        """
        frames = self.plan["frames"]
        if self.folder is None or not any(self.folder.marker(t).is_file() for t in frames):
            return set()
        return {t for t in frames if self.folder.done(t, self.key(t))}

    def close(self) -> None:
        """Let the emitter's light sets go (the sampler's checkpoint, the store's size bound)."""
        if self.env is not None:
            self.env.lights.close()


def open_session(cfg: RenderConfig, p: dict | None = None) -> RenderSession:
    """Check ``cfg`` and its output folder, and load its scene for :func:`render_frame`.

    Nothing is written (``session.folder.open()`` writes ``run.json``).

    Parameters
    ----------
    cfg
        The configuration.
    p
        Its :func:`plan`, if already made.

    Raises
    ------
    FileNotFoundError, ValueError
        On bad input (see :func:`plan` and :func:`check_options`), or
        :class:`~mi_tspenv.runfolder.RunMismatch`.
    """
    from ..runfolder import RunFolder

    check_options(cfg)
    p = plan(cfg) if p is None else p
    folder = None
    if cfg.out is not None:
        folder = RunFolder(cfg.out, {}, RUN_KEY, flag="out")
        folder.check_place([*p["sequence"].files, cfg.scene])
    scene, env_id, env, load_ms = _load(cfg, p)
    try:
        record = _run_record(cfg, p, scene, env)
        record["load_ms"] = load_ms
        if folder is not None:
            folder.record = record
            folder.check_record()
        key = _frame_keys(record, env, p["sequence"])
    except BaseException:
        if env is not None:
            env.lights.close()
        raise
    return RenderSession(cfg, p, scene, mi.traverse(scene), env, env_id, record, folder, key)


def render_frame(session: RenderSession, t: int, lights=None, *, image: np.ndarray | None = None,
                 seed: int | None = None,
                 render: Callable[[object, int], np.ndarray] | None = None
                 ) -> tuple[np.ndarray, dict]:
    """Render frame ``t`` of a session in memory: the one frame renderer of every driver.

    Parameters
    ----------
    session
        The loaded scene (:func:`open_session`).
    t
        The frame.
    lights
        Frame ``t``'s :class:`~mi_tspenv.lights.FrameLights` to render with (handed to the
        emitter through ``set_frame_lights``); None: the emitter reads or computes them.
    image
        Frame ``t``'s pixels, if the caller holds them (shown by the emitter, or set as the
        ``envmap``'s data); None: read from the sequence.
    seed
        The render seed; None: the configuration's.
    render
        ``render(scene, seed) -> (H, W, 3) image`` in place of ``mi.render`` (e.g.
        :func:`~mi_tspenv.report.pixelcentres.render_centres` at a sample count of the
        caller's); timed as the render.

    Returns
    -------
    image
        ``(H, W, 3)`` float32 linear radiance.
    info
        What the frame's JSON holds (frame, key, lights, timings, seed, ...).
    """
    s = session
    info = _render_frame(s.scene, s.params, s.env, s.env_id, s.plan, s.cfg, t, s.record, lights,
                         image, seed, render)
    info["key"] = s.key(t)
    return info.pop("_image"), info


def render_frames(cfg: RenderConfig) -> Iterator[tuple[int, np.ndarray, dict]]:
    """Render the frames of ``cfg`` in order, in memory: ``(t, image, info)`` per frame, as
    :func:`render_frame` gives them. Nothing is written (``cfg.out`` may be None; a folder
    given is only checked).

    Raises
    ------
    FileNotFoundError, ValueError
        On bad input, before the first frame (see :func:`open_session`).
    """
    session = open_session(cfg)
    try:
        for t in session.plan["frames"]:
            image, info = render_frame(session, t)
            yield t, image, info
    finally:
        session.close()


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
        On bad input (see :func:`plan` and :func:`check_options`), or
        :class:`~mi_tspenv.runfolder.RunMismatch`; nothing is written then.
    """
    wall0 = time.perf_counter()
    if cfg.out is None:
        raise ValueError("out: render_sequence writes the frames into a folder; render_frames "
                         "renders them in memory")
    if cfg.overwrite:
        clear_outputs(cfg)
    session = open_session(cfg)
    folder, frames = session.folder, session.plan["frames"]
    try:
        done = session.done()
        folder.open()
        if progress is not None:
            progress(0, len(frames), None)
        rendered = 0
        for n_done, t in enumerate(frames, start=1):
            if t in done:
                if progress is not None:
                    progress(n_done, len(frames), None)
                continue
            image, info = render_frame(session, t)
            write_frame(folder.path, t, image, info, cfg.exposure, cfg.tonemap)
            rendered += 1
            if progress is not None:
                progress(n_done, len(frames), info)
    finally:
        session.close()
    return {"out": str(folder.path), "rendered": rendered, "skipped": len(done),
            "frames": len(frames), "wall_s": time.perf_counter() - wall0,
            "mp4": write_sequence_mp4(cfg, frames)}


def config(scene: str | os.PathLike, out: str | os.PathLike, **options) -> RenderConfig:
    """A :class:`RenderConfig` from keyword options, as :func:`mi_tspenv.render_sequence`
    takes them.

    ``frames`` may be ``"A:B:S"`` (as ``--frames``), a ``range``, or a tuple
    ``(start, stop[, step])``; ``resolution`` and ``env_resolution`` a ``(W, H)`` pair or
    ``"WxH"``; ``params`` a dict.

    Raises
    ------
    ValueError
        For an option that is not a field of :class:`RenderConfig` (naming the valid ones) or
        a frame range or resolution that cannot be read.
    """
    from dataclasses import fields

    valid = [f.name for f in fields(RenderConfig) if f.name not in ("scene", "out")]
    unknown = sorted(set(options) - set(valid))
    if unknown:
        raise ValueError(f"render_sequence: unknown option(s) {', '.join(unknown)} "
                         f"(valid: {', '.join(valid)})")
    frames = options.get("frames")
    if isinstance(frames, str):
        options["frames"] = _frame_range(frames)
    elif isinstance(frames, range):
        options["frames"] = (frames.start, frames.stop, frames.step)
    elif frames is not None:
        options["frames"] = tuple(frames)
    for key in ("resolution", "env_resolution"):
        if isinstance(options.get(key), str):
            options[key] = parse_resolution(options[key], key)
        elif options.get(key) is not None:
            options[key] = tuple(int(v) for v in options[key])
    return RenderConfig(scene=str(scene), out=str(out), **options)


def _frame_range(text: str) -> tuple[int, int | None, int]:
    """``"A:B:S"`` (``"A:B"``, ``"A:"``, ``"N"``) -> ``(start, stop, step)``."""
    parts = text.strip().split(":")
    try:
        if len(parts) == 1:
            return int(parts[0]), int(parts[0]) + 1, 1
        if len(parts) > 3:
            raise ValueError
        start = int(parts[0]) if parts[0].strip() else 0
        stop = int(parts[1]) if parts[1].strip() else None
        step = int(parts[2]) if len(parts) == 3 and parts[2].strip() else 1
    except ValueError:
        raise ValueError(f"frames: expected A:B or A:B:S, got {text!r}") from None
    return start, stop, step


def clear_outputs(cfg: RenderConfig, p: dict | None = None) -> int:
    """Remove an earlier run's outputs from ``cfg.out`` (``--overwrite``); their count.

    Only what a render writes goes: ``run.json``, ``sequence.mp4`` and ``frame_NNNN.exr``,
    ``.png`` and ``.json``; any other file stays. The options and the folder are checked
    first (:func:`check_options`, :func:`plan`, a folder that holds the inputs is refused),
    so bad input removes nothing.

    Raises
    ------
    FileNotFoundError, ValueError
        On bad input, before anything is removed.
    """
    import re

    from ..runfolder import RunFolder

    check_options(cfg)
    p = plan(cfg) if p is None else p
    folder = RunFolder(cfg.out, {}, RUN_KEY, flag="out")
    folder.check_place([*p["sequence"].files, cfg.scene])
    out = Path(cfg.out)
    if not out.is_dir():
        return 0
    ours = re.compile(r"(run\.json|sequence\.mp4|frame_\d{4,}\.(exr|png|json))")
    removed = 0
    for f in sorted(out.iterdir()):
        if f.is_file() and ours.fullmatch(f.name):
            f.unlink()
            removed += 1
    return removed


def write_sequence_mp4(cfg: RenderConfig, frames: list[int]) -> str | None:
    """``cfg.out/sequence.mp4`` of the frames' PNGs found, when ``cfg.mp4``; its path or None."""
    if not cfg.mp4:
        return None
    out = Path(cfg.out)
    pngs = [out / f"frame_{t:04d}.png" for t in frames]
    mp4 = out / "sequence.mp4"
    write_mp4(mp4, [png for png in pngs if png.is_file()], cfg.fps)
    return str(mp4)


def _load(cfg: RenderConfig, p: dict):
    """Load the scene with the overrides; ``(scene, env_id, tspenvmap emitter or None, ms)``.

    With ``envmap`` the scene's Mitsuba ``envmap`` starts from the first frame, written to a
    temporary folder outside the output folder (nothing is left behind on failure).
    """
    with tempfile.TemporaryDirectory(prefix="mi_tspenv_envmap.") as tmp:
        envmap_file = None
        if p["method"] == "envmap":
            envmap_file = os.path.join(tmp, "first_frame.exr")
            write_exr(envmap_file, p["sequence"][p["frames"][0]])
        ov = SceneOverrides(emitter=_emitter_overrides(cfg), integrator=p["integrator_override"],
                            integrator_props=p["integrator_props"], resolution=cfg.resolution,
                            spp=cfg.spp, envmap=envmap_file)
        load0 = time.perf_counter()
        with _store_dir(cfg.cache_dir):
            scene, env_id = load_scene(cfg.scene, ov)
        load_ms = (time.perf_counter() - load0) * 1e3
    if not scene.sensors():
        raise ValueError(f"scene: {cfg.scene} has no <sensor> (a camera to render from)")
    env = next((e for e in scene.emitters() if _is_tspenvmap(e)), None)
    return scene, env_id, env, load_ms


def _store_dir(cache_dir: str | None):
    """The light-set store folder for the emitters made inside (None: the default)."""
    from ..store import use_store_dir

    return nullcontext() if cache_dir is None else use_store_dir(cache_dir)


def _is_tspenvmap(e) -> bool:
    from .emitter import is_tspenvmap

    return is_tspenvmap(e)


def _render_frame(scene, params, env, env_id: str, p: dict, cfg: RenderConfig, t: int,
                  record: dict, lights=None, image=None, seed=None, render=None) -> dict:
    """Move the environment to frame ``t``, render, and describe the result."""
    if env is not None:
        if lights is not None:
            env.set_frame_lights(t, lights, image)
        elif env.frame_index != t:
            params[f"{env_id}.frame"] = t
            params.update()
        sample_ms = env.last_load_ms  # light set computed or read, emitter tables built
        fl = env.frame_lights
        extra = {"lights": len(fl.lights), "from_cache": env.last_steps == 0,
                 "sampler_ms": fl.timings_ms.get("total"),
                 "total_power": [float(x) for x in env.total_power()]}
    else:
        t0 = time.perf_counter()
        frame = p["sequence"][t] if image is None else clean_frame(image)[0]
        params[f"{env_id}.data"] = envmap_data(frame)
        params.update()
        dr.eval()
        sample_ms = (time.perf_counter() - t0) * 1e3
        extra = {"lights": 0}
    if seed is None:
        seed = t if cfg.seed == "frame" else int(cfg.seed)
    t1 = time.perf_counter()
    img = mi.render(scene, seed=seed) if render is None else render(scene, seed)
    image = np.array(img, dtype=np.float32)
    render_ms = (time.perf_counter() - t1) * 1e3
    return {"frame": t, "sample_ms": sample_ms, "render_ms": render_ms, "seed": seed,
            "method": record["method"], "mode": record["mode"],
            "integrator": record["integrator"], "spp": record["spp"],
            "resolution": record["resolution"], **extra, "_image": image}
