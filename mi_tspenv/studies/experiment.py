"""The study: Section 4 of the paper on this project's sequences and scenes, and beyond it.

For every sequence and scene of a :class:`StudyConfig` it

1. samples the sequence with every light-set method at every budget, timing each frame.
   The budget of frame ``t`` at factor ``k`` is ``round(k * N_t)`` with ``N_t`` the count the
   paper's method (``tsp``, default parameters) chooses for that frame (the paper's protocol at
   ``k = 1``). The baselines get it as their light count. ``tsp`` chooses its own count, so at
   ``k < 1`` the budget is its cap (its least important strata are merged), and at ``k > 1`` it
   is run with the parameters of :data:`TSP_LADDER` (more superpixels, a lower merge threshold
   ``alpha``) whose count on the first frames comes closest to ``k N_t``, capped at ``k N_t``;
   the counts it actually used are reported. Each baseline also runs at a constant budget,
   ``round(k mean(N))`` for every frame (:data:`BUDGET_MODES`, :func:`mode_budgets`; runs
   ``<method>-lights-const-x<k>``), since a count that jumps from frame to frame hurts methods
   that cannot follow it; the tables report both modes and each baseline's better one;
2. renders every run (:mod:`~mi_tspenv.report.pixelcentres`: camera rays through pixel centres,
   so every method shades the same points):

   - light sets (``tsp`` and the baselines, ``lights`` mode): ``manylights`` with
     ``light_set_only`` (every light, one shadow ray each, no BSDF sampling); deterministic;
   - ``tsp`` in ``strata`` mode and Mitsuba's ``envmap``: ``direct`` with ``round(k N_t)``
     samples per pixel (as many light samples per pixel as the light sets have lights), the
     ``envmap`` once with the same seed for every frame and once with the frame index as seed;
   - the reference: ``envmap`` with ``direct``, ``ref_spp`` samples per pixel of a stratified
     (``multijitter``) sampler, one seed for every frame; and a second reference with another
     seed, whose difference to the first is the noise floor of every metric;
3. compares every run with the reference (:mod:`~mi_tspenv.report.evaluate`), draws the charts
   and pictures and writes the results folder and its dashboard.

Time per frame is the sampling time (the sampler's step, plus the emitter's tables: what
``render_seq`` reports as ``sample_ms``; for ``envmap``, setting the frame and rebuilding its
sampling tables) plus the render time, both measured on this machine while the study runs.
"""

from __future__ import annotations

import json
import math
import os
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from .. import methods as registry
from ..lights import FrameLights
from ..resources import scenes_dir

#: The project's scene folder.
SCENES = scenes_dir()
#: Light-set methods of the study, the paper's first.
LIGHTSET_METHODS = registry.names(registry.LIGHTSET_KINDS)
#: ``tsp`` parameters tried for budgets above its own count (fewer merges, more superpixels).
TSP_LADDER: tuple[dict, ...] = tuple(
    {"n_superpixels": s, "alpha": a}
    for s in (300, 600, 1200)
    for a in (0.5, 0.35, 0.25, 0.18, 0.12, 0.08)
)[1:]
#: Frames the ``tsp`` ladder is tried on.
CALIBRATION_FRAMES = 8
#: Seeds of the reference and of the second reference (noise floor).
REFERENCE_SEEDS = (1001, 2002)
#: Budget modes of the baselines: ``frame``, ``k`` times ``tsp``'s count of each frame (the
#: paper's protocol), and ``constant``, ``k`` times its mean over the sequence (a count that
#: jumps from frame to frame hurts methods that cannot follow it).
BUDGET_MODES = ("frame", "constant")


@dataclass
class StudyConfig:
    """What a study renders.

    Attributes
    ----------
    name
        ``quick`` or ``full`` (or any label).
    combos
        ``(sequence, scene)`` pairs: a built-in sequence name and a scene XML (a file name of the
        project's ``scenes/`` or a path).
    n_frames
        Frames of each sequence.
    film
        Film ``(width, height)``.
    env_res
        Environment ``(W, H)``.
    subpixels
        Camera rays of a pixel through the centres of a ``subpixels x subpixels`` grid of it,
        the pixel their mean (:func:`~mi_tspenv.report.pixelcentres.render_centres`); 1: its
        centre.
    budgets
        Budget factors ``k`` (1: ``tsp``'s own count).
    methods
        Light-set methods.
    budget_modes
        Budget modes of the baselines (:data:`BUDGET_MODES`).
    strata
        Also render ``tsp`` in ``strata`` mode.
    envmap
        Also render Mitsuba's ``envmap`` (fixed and per-frame seed).
    ref_spp
        Samples per pixel of the reference.
    ref_sampler
        Sampler of the reference.
    floor_frames
        Frames of the second reference (0: all).
    figure_frames
        Frames shown in the pictures (side by side, SSIM maps, strata).
    """

    name: str
    combos: tuple[tuple[str, str], ...]
    n_frames: int
    film: tuple[int, int]
    env_res: tuple[int, int]
    subpixels: int = 1
    budgets: tuple[float, ...] = (0.5, 1.0, 2.0, 4.0)
    methods: tuple[str, ...] = LIGHTSET_METHODS
    budget_modes: tuple[str, ...] = BUDGET_MODES
    strata: bool = True
    envmap: bool = True
    ref_spp: int = 2048
    ref_sampler: str = "multijitter"
    floor_frames: int = 0
    figure_frames: tuple[int, ...] = ()

    def sequences(self) -> list[str]:
        """The sequences, in order of first appearance."""
        return list(dict.fromkeys(s for s, _ in self.combos))


#: The CI configuration: one sequence on one scene, tiny images, two budgets (well under 2 min).
QUICK = StudyConfig(
    name="quick",
    combos=(("flame", "spheres.xml"),),
    n_frames=4,
    film=(32, 32),
    env_res=(64, 32),
    budgets=(1.0, 2.0),
    ref_spp=256,
    figure_frames=(1, 3),
)

#: The configuration of ``results/``: three sequences on two scenes each.
FULL = StudyConfig(
    name="full",
    combos=(("flame", "grace_flame.xml"), ("flame", "spheres.xml"),
            ("room", "reading_room.xml"), ("room", "spheres.xml"),
            ("sunsky", "spheres.xml"), ("sunsky", "reading_room.xml")),
    n_frames=30,
    film=(64, 64),
    env_res=(128, 64),
    budgets=(0.5, 1.0, 2.0, 4.0),
    ref_spp=2048,
    floor_frames=0,
    figure_frames=(8, 16, 24),
)


def _log(msg: str) -> None:
    print(f"[experiment {time.strftime('%H:%M:%S')}] {msg}", file=sys.stderr, flush=True)


def mode_budgets(counts: Sequence[int], k: float, mode: str = "frame") -> list[int]:
    """Per-frame light budgets at factor ``k`` of ``tsp``'s ``counts`` in a budget ``mode``.

    ``frame``: ``round(k N_t)`` for every frame ``t``; ``constant``: ``round(k mean(N))`` for
    every frame. Never below 1 (a budget of 1 lets every method light a black frame with none).

    Raises
    ------
    ValueError
        For a mode not in :data:`BUDGET_MODES`.
    """
    if mode == "frame":
        return [max(1, int(round(k * c))) for c in counts]
    if mode == "constant":
        b = max(1, int(round(k * float(np.mean(counts))))) if len(counts) else 1
        return [b] * len(counts)
    raise ValueError(f"budget mode: {mode!r} is not one of {', '.join(BUDGET_MODES)}")


def budget_label(k: float) -> str:
    """``0.5 -> "x0.5"``, ``1.0 -> "x1"``."""
    return f"x{k:g}"


def scene_path(scene: str) -> Path:
    """A scene name of ``scenes/`` or a path."""
    p = Path(scene)
    if p.is_file():
        return p
    q = SCENES / scene
    if q.is_file():
        return q
    raise FileNotFoundError(f"scene: {scene}: not a file nor one of {SCENES}")


def combo_name(sequence: str, scene: str) -> str:
    """A folder name for a (sequence, scene) pair: ``("flame", "grace_flame.xml") ->
    "flame-grace_flame"``.

    A sequence given as a path or pattern is named by :func:`~mi_tspenv.sequence.spec_name`
    (one path component: the renders stay under ``--out``).
    """
    from ..sequence import spec_name

    return f"{spec_name(sequence)}-{Path(scene).stem}"


# --------------------------------------------------------------------------------------------
# Sampling
# --------------------------------------------------------------------------------------------


@dataclass
class Sampled:
    """The light sets of one method at one budget, with the sampling time of every frame."""

    method: str
    budget: float
    results: list[FrameLights]
    sample_ms: list[float]
    params: dict = field(default_factory=dict)
    #: Per frame, what the pictures of Figures 2 and 3 need (``tsp`` at ``k = 1`` only).
    pictures: dict = field(default_factory=dict)
    #: Budget mode (:data:`BUDGET_MODES`; ``tsp`` chooses its own count: ``frame``).
    mode: str = "frame"

    @property
    def run_name(self) -> str:
        """The render folder: ``<method>-lights[-const]-x<k>``."""
        const = "const-" if self.mode == "constant" else ""
        return f"{self.method}-lights-{const}{budget_label(self.budget)}"


def sample_timed(method: str, frames: Sequence[np.ndarray], budgets: Sequence[int] | None,
                 params: dict | None = None, capture: Sequence[int] = ()) -> Sampled:
    """Sample ``frames`` with ``method``, timing every frame.

    Online methods are stepped frame by frame and each step is timed; an offline method (``sts``)
    is timed as a whole and each frame gets its share. ``capture`` frames keep the ``tsp``
    sampler's intermediate strata (for pictures).
    """
    from ..methods import OFFLINE, OnlineSampler, sample_sequence

    params = dict(params or {})
    n = len(frames)
    pictures: dict = {}
    if method in OFFLINE:
        t0 = time.perf_counter()
        res = sample_sequence(list(frames), method, n_lights=list(budgets) if budgets else None,
                              **params)
        ms = (time.perf_counter() - t0) * 1e3 / n
        return Sampled(method, 1.0, res, [ms] * n, params)
    sampler = OnlineSampler(method, **params)
    out, times = [], []
    for t in range(n):
        t0 = time.perf_counter()
        r = sampler.step(frames[t], n_lights=None if budgets is None else int(budgets[t]))
        times.append((time.perf_counter() - t0) * 1e3)
        out.append(r)
        if t in capture:
            impl = sampler._impl
            pictures[t] = {"strata": getattr(impl, "last_strata", None),
                           "superpixels": getattr(impl, "last_superpixels", None)}
    return Sampled(method, 1.0, out, times, params, pictures)


def calibrate_tsp(frames: Sequence[np.ndarray], counts: Sequence[int], k: float,
                  probe: int = CALIBRATION_FRAMES) -> tuple[dict, float]:
    """The :data:`TSP_LADDER` parameters whose ``tsp`` count is closest to ``k`` times ``counts``.

    Returns
    -------
    params : dict
        The chosen parameters.
    ratio : float
        Their mean light count over ``counts`` on the probe frames.
    """
    from ..methods import sample_sequence

    sub = list(frames[:probe])
    base = float(np.mean(counts[:probe]))
    best: tuple[float, dict, float] | None = None
    for params in TSP_LADDER:
        c = [len(r.lights) for r in sample_sequence(sub, "tsp", **params)]
        ratio = float(np.mean(c)) / max(base, 1.0)
        # a ladder step that falls short counts double: the cap can only lower the count
        score = abs(math.log(max(ratio, 1e-6) / k)) * (2.0 if ratio < k else 1.0)
        if best is None or score < best[0]:
            best = (score, params, ratio)
    assert best is not None
    return dict(best[1]), best[2]


def sample_study(frames: Sequence[np.ndarray], cfg: StudyConfig,
                 log: Callable[[str], None] = _log) -> dict[str, Sampled]:
    """Every light-set run of one sequence: ``"<method>-x<k>"`` (``"<method>-const-x<k>"`` at a
    constant budget) -> :class:`Sampled`."""
    capture = set(cfg.figure_frames) | {t - 1 for t in cfg.figure_frames if t > 0}
    base = sample_timed("tsp", frames, None, {}, capture=sorted(capture))
    counts = [registry.budget_from_tsp(r) for r in base.results]
    out: dict[str, Sampled] = {}
    for k in cfg.budgets:
        budgets = mode_budgets(counts, k, "frame")
        for m in cfg.methods:
            if m == "tsp" and k == 1.0:
                s = base
            elif m == "tsp":
                params: dict = {}
                if k > 1.0:
                    params, ratio = calibrate_tsp(frames, counts, k)
                    log(f"tsp at {budget_label(k)}: {params} (x{ratio:.2f} on the first frames)")
                s = sample_timed("tsp", frames, budgets, params)
            else:
                for mode in cfg.budget_modes:
                    s = sample_timed(m, frames, mode_budgets(counts, k, mode))
                    s.budget, s.mode = k, mode
                    const = "const-" if mode == "constant" else ""
                    out[f"{m}-{const}{budget_label(k)}"] = s
                continue
            s.budget = k
            out[f"{m}-{budget_label(k)}"] = s
    return out


def pixel_lights(frame: np.ndarray, block: int = 1) -> FrameLights:
    """One light per ``block x block`` pixels of ``frame`` (``block = 1``: per pixel).

    The limit of every light-set method as its count grows (the paper's ground truth was
    "100,000 uniform light samples"): each light has the exact power of its pixels, its direction
    is a pixel centre inside them (:func:`~mi_tspenv.lights.lights_from_labels`).
    """
    from ..lights import lights_from_labels

    h, w = frame.shape[:2]
    rows = np.arange(h) // block
    cols = np.arange(w) // block
    labels = (rows[:, None] * (-(-w // block)) + cols[None, :]).astype(np.int32)
    n = int(labels.max()) + 1
    return FrameLights(lights_from_labels(frame, labels, np.arange(n)), labels)


# --------------------------------------------------------------------------------------------
# Rendering
# --------------------------------------------------------------------------------------------

#: The scenes of a (sequence, scene) pair: ``kind -> (method, mode, integrator, its
#: properties)``. Light sets alone (``light_set_only``: every light, one shadow ray each, no
#: BSDF sampling mixed in on glossy lobes), deterministic, as the paper's protocol compares
#: them (``texel``: the same with ``manylights``' ``light_extent="texel"``, each light one tap
#: of its four pixel centres per sample, the tap of a pixel class with its weight as a factor,
#: ``tap_choice="class"``; ``texel-weight``: drawn with its weight as the probability,
#: ``tap_choice="weight"``); ``tsp`` in ``strata`` mode and Mitsuba's ``envmap`` with
#: ``direct``.
KINDS = {"lights": ("tsp", "lights", "manylights", {"light_set_only": True}),
         "texel": ("tsp", "lights", "manylights",
                   {"light_set_only": True, "light_extent": "texel", "tap_choice": "class"}),
         "texel-weight": ("tsp", "lights", "manylights",
                          {"light_set_only": True, "light_extent": "texel",
                           "tap_choice": "weight"}),
         "strata": ("tsp", "strata", "direct", {}),
         "envmap": ("envmap", None, "direct", {})}
#: Samples per pixel of the untimed first render of each kind (the JIT compiles there).
WARM_SPP = {"lights": 1, "texel": 1, "texel-weight": 1, "strata": 4, "envmap": 4}


class StudyScenes:
    """The render sessions (:func:`~mi_tspenv.render.loop.open_session`) of one (sequence,
    scene) pair, opened once each and rendered in memory with
    :func:`~mi_tspenv.render.loop.render_frame`: the light sets are handed to the emitter, the
    frames to the emitter or the ``envmap``, every image rendered through pixel centres
    (:func:`~mi_tspenv.report.pixelcentres.render_centres`).

    Parameters
    ----------
    xml
        The scene.
    sequence
        The sequence the emitter is loaded with (its frames are the study's, handed in).
    cfg
        The study (film, environment resolution, frame count).
    """

    def __init__(self, xml: Path, sequence: str, cfg: StudyConfig) -> None:
        self.xml, self.sequence, self.cfg = xml, sequence, cfg
        self._open: dict[str, object] = {}

    def get(self, kind: str):
        """The session of ``lights``, ``strata`` or ``envmap`` (opened and warmed once)."""
        from ..render.loop import RenderConfig, open_session
        from ..report.pixelcentres import render_centres

        if kind not in self._open:
            method, mode, integrator, props = KINDS[kind]
            cfg = RenderConfig(scene=str(self.xml), out=None, sequence=self.sequence,
                               method=method, mode=mode, integrator=integrator,
                               integrator_props=props, resolution=tuple(self.cfg.film), spp=1,
                               env_resolution=tuple(self.cfg.env_res),
                               n_frames=self.cfg.n_frames, cache_dir="none")
            session = open_session(cfg)
            render_centres(session.scene, WARM_SPP[kind], 0, subpixels=self.cfg.subpixels)
            self._open[kind] = session
        return self._open[kind]

    def render(self, kind: str, t: int, image: np.ndarray, lights: FrameLights | None = None,
               spp: int = 1, seed: int = 0, sampler: str = "independent"
               ) -> tuple[np.ndarray, dict]:
        """Frame ``t`` (pixels ``image``, light set ``lights``) rendered by the session of
        ``kind`` at ``spp`` samples per pixel: ``(image, info)`` as
        :func:`~mi_tspenv.render.loop.render_frame` gives them."""
        from ..render.loop import render_frame
        from ..report.pixelcentres import render_centres

        def centres(scene, s: int) -> np.ndarray:
            return render_centres(scene, spp, s, sampler=sampler, subpixels=self.cfg.subpixels)

        return render_frame(self.get(kind), t, lights, image=image, seed=seed, render=centres)

    def close(self) -> None:
        """Close every session opened."""
        for session in self._open.values():
            session.close()
        self._open.clear()


def _lights_digest(fl: FrameLights) -> str:
    """Content digest of a light set (ids, directions, powers, solid angles)."""
    import hashlib

    ls = fl.lights
    h = hashlib.blake2b(digest_size=16)
    for a in (ls.ids, ls.directions, ls.power, ls.solid_angle):
        a = np.ascontiguousarray(a)
        h.update(f"{a.dtype}{a.shape}".encode())
        h.update(a.tobytes())
    return h.hexdigest()


class StudyRun:
    """One run's folder of the study: a :class:`~mi_tspenv.runfolder.RunFolder` whose key is
    the run's description ``info``, and whose frame ``t`` is complete when its JSON records the
    key of what it was rendered from (the light set or frame, samples and seed).

    A rerun skips the frames complete with the same key; a folder holding a run of other
    parameters, or a frame made from other input (a changed light set or frame), is refused
    (:class:`~mi_tspenv.runfolder.RunMismatch`): nothing a user rendered before is deleted.
    """

    def __init__(self, path: Path, info: dict) -> None:
        from ..runfolder import RunFolder
        from ..store import chain_key

        self.folder = RunFolder(path, info, tuple(sorted(info)), flag="--out")
        self.folder.check_place()
        self.folder.check_record()
        self.folder.open()
        self._run = chain_key(json.dumps(info, sort_keys=True, default=str))
        self.path = Path(path)

    def key(self, t: int, content: str, spp: int, seed: int) -> str:
        """Frame ``t``'s key: the run, what was rendered (a digest), samples and seed."""
        from ..store import chain_key

        return chain_key(self._run, str(t), content, str(spp), str(seed))

    def done(self, t: int, key: str) -> bool:
        """Whether frame ``t`` is complete with ``key`` (RunMismatch: from other input)."""
        return self.folder.done(t, key)

    def write(self, t: int, image: np.ndarray, info: dict, key: str) -> None:
        """Write frame ``t`` (EXR, PNG, then the JSON with its key)."""
        from ..render.outputs import write_frame

        write_frame(self.path, t, image, {**info, "key": key})


def render_combo(sequence: str, scene: str, frames: Sequence[np.ndarray],
                 sampled: dict[str, Sampled], cfg: StudyConfig, root: Path,
                 log: Callable[[str], None] = _log) -> list[Path]:
    """Render every run of one (sequence, scene) pair into ``root``; the run folders.

    ``root/reference`` and ``root/reference2`` hold the two references. Each run folder is a
    :class:`StudyRun` (resumable, never cleared); the renders go through the render loop
    (:class:`StudyScenes`).
    """
    from ..sequence import frame_digest

    xml = scene_path(scene)
    n = len(frames)
    common = {"sequence": sequence, "scene": str(xml.name), "film": list(cfg.film),
              "env_res": list(cfg.env_res), "n_frames": n, "renderer": "pixel-centres",
              "study": cfg.name}
    runs: list[Path] = []
    combo = combo_name(sequence, scene)
    scenes = StudyScenes(xml, sequence, cfg)
    try:
        def render_run(path: Path, info: dict, kind: str, count: int, frame) -> None:
            """Frames ``0..count-1`` of one run; ``frame(t) -> (lights, spp, seed, extra)``."""
            run = StudyRun(path, info)
            t_start = time.perf_counter()
            sampler = info.get("sampler", "independent")
            for t in range(count):
                lights, spp, seed, extra, content = frame(t)
                key = run.key(t, content, spp, seed)
                if run.done(t, key):
                    continue
                img, r = scenes.render(kind, t, frames[t], lights, spp, seed, sampler)
                sampler_ms = extra.pop("sampler_ms", None)
                row = {"frame": t, "lights": extra.pop("lights"),
                       "sample_ms": (sampler_ms or 0.0) + r["sample_ms"]}
                if sampler_ms is not None:
                    row["sampler_ms"] = sampler_ms
                row.update({"render_ms": r["render_ms"], "spp": spp, "seed": seed, **extra})
                run.write(t, img, row, key)
            log(f"{combo}: {path.name} ({time.perf_counter() - t_start:.1f} s)")

        # light sets: manylights, deterministic
        for s in sampled.values():
            path = root / s.run_name
            info = {**common, "run": path.name, "kind": "lights", "method": s.method,
                    "mode": "lights", "budget": s.budget, "budget_mode": s.mode, "seed": 0,
                    "spp": 1, "integrator": "manylights", "params": s.params}
            render_run(path, info, "lights", n, lambda t, s=s: (
                s.results[t], 1, 0, {"lights": len(s.results[t].lights),
                                     "sampler_ms": s.sample_ms[t], "budget": s.budget},
                _lights_digest(s.results[t])))
            runs.append(path)

        # one light per pixel (and per 2 x 2 pixels): the discrete reference of the light sets
        for which, block in (("pixels", 1), ("pixels2", 2)):
            path = root / which
            info = {**common, "run": which, "kind": "pixels", "method": "pixels",
                    "mode": "lights", "block": block, "seed": 0, "spp": 1,
                    "integrator": "manylights"}

            def pixels(t: int, block=block):
                t0 = time.perf_counter()
                fl = pixel_lights(frames[t], block)
                ms = (time.perf_counter() - t0) * 1e3
                return fl, 1, 0, {"lights": len(fl.lights), "sampler_ms": ms}, \
                    frame_digest(frames[t])

            render_run(path, info, "lights", n, pixels)
            if which == "pixels":
                runs.append(path)

        # tsp in strata mode: direct, as many samples per pixel as tsp has lights
        if cfg.strata and "tsp" in cfg.methods:
            for k in cfg.budgets:
                s = sampled[f"tsp-{budget_label(k)}"]
                path = root / f"tsp-strata-{budget_label(k)}"
                info = {**common, "run": path.name, "kind": "strata", "method": "tsp",
                        "mode": "strata", "budget": k, "seed": 0, "integrator": "direct",
                        "spp": "lights", "params": s.params}

                def strata(t: int, s=s, k=k):
                    spp = max(1, len(s.results[t].lights))
                    return s.results[t], spp, 0, {"lights": spp, "sampler_ms": s.sample_ms[t],
                                                  "budget": k}, _lights_digest(s.results[t])

                render_run(path, info, "strata", n, strata)
                runs.append(path)

        counts = [max(1, len(r.lights)) for r in sampled["tsp-x1"].results] \
            if "tsp-x1" in sampled else [1] * n
        if cfg.envmap:
            for k in cfg.budgets:
                for seed_mode in ("fixed", "frame"):
                    path = root / f"envmap-{seed_mode}-{budget_label(k)}"
                    info = {**common, "run": path.name, "kind": "envmap", "method": "envmap",
                            "mode": None, "budget": k, "integrator": "direct",
                            "seed": 0 if seed_mode == "fixed" else "frame",
                            "spp": "round(k * tsp lights)"}

                    def envmap(t: int, k=k, seed_mode=seed_mode):
                        spp = max(1, int(round(k * counts[t])))
                        return None, spp, 0 if seed_mode == "fixed" else t, \
                            {"lights": spp, "budget": k}, frame_digest(frames[t])

                    render_run(path, info, "envmap", n, envmap)
                    runs.append(path)

        # the references
        floor_n = n if cfg.floor_frames <= 0 else min(n, cfg.floor_frames)
        for which, seed, count in (("reference", REFERENCE_SEEDS[0], n),
                                   ("reference2", REFERENCE_SEEDS[1], floor_n)):
            info = {**common, "run": which, "kind": "reference", "method": "envmap",
                    "mode": None, "integrator": "direct", "spp": cfg.ref_spp,
                    "sampler": cfg.ref_sampler, "seed": seed}
            render_run(root / which, info, "envmap", count, lambda t, seed=seed: (
                None, cfg.ref_spp, seed, {"lights": cfg.ref_spp}, frame_digest(frames[t])))
    finally:
        scenes.close()
    return runs


# --------------------------------------------------------------------------------------------
# The whole study
# --------------------------------------------------------------------------------------------


def load_frames(sequence: str, cfg: StudyConfig) -> list[np.ndarray]:
    """The cleaned frames of a built-in sequence (or any spec) at the study's resolution."""
    from ..generators import GENERATORS
    from ..sequence import load_sequence

    extra = {"n_frames": cfg.n_frames} if sequence in GENERATORS else {}
    seq = load_sequence(sequence, tuple(cfg.env_res), **extra)
    n = min(len(seq), cfg.n_frames)
    return [np.array(seq[t]) for t in range(n)]


def run_study(cfg: StudyConfig, out: str | Path, results: str | Path | None = None,
              command: str | None = None, log: Callable[[str], None] = _log) -> dict:
    """Run the whole study.

    Parameters
    ----------
    cfg
        The configuration (:data:`QUICK`, :data:`FULL` or another).
    out
        Work folder: ``out/renders/<sequence>-<scene>/<run>/`` (EXR, PNG, JSON per frame).
    results
        Results folder (default ``out/results``): ``frames.csv``, ``summary.csv``,
        ``summary.json``, ``charts/*.svg``, ``figures/*.png``, ``README.md`` and
        ``dashboard.html``.
    command
        The command line that ran the study (recorded in the results).

    Returns
    -------
    dict
        The study summary (what ``summary.json`` holds).
    """
    from ..report import dashboard, pictures, tables
    from ..report.evaluate import evaluate_runs

    out = Path(out)
    results = Path(results) if results is not None else out / "results"
    t_study = time.perf_counter()
    combos_out = []
    all_rows: list[dict] = []
    figures: dict[str, list[str]] = {}
    for sequence in cfg.sequences():
        t0 = time.perf_counter()
        frames = load_frames(sequence, cfg)
        local = replace(cfg, n_frames=len(frames))
        sampled = sample_study(frames, local, log)
        log(f"{sequence}: sampled {len(sampled)} light-set runs in "
            f"{time.perf_counter() - t0:.1f} s")
        for seq_name, scene in cfg.combos:
            if seq_name != sequence:
                continue
            combo = combo_name(sequence, scene)
            root = out / "renders" / combo
            runs = render_combo(sequence, scene, frames, sampled, local, root, log)
            ev = evaluate_runs(runs, root / "reference", root / "reference2")
            lightsets = [p for p in runs if p.name.split("-")[1:2] == ["lights"]]
            ev_px = evaluate_runs(lightsets, root / "pixels", root / "pixels2")
            for rows, ref in ((ev["rows"], "envmap"), (ev_px["rows"], "pixels")):
                for r in rows:
                    r["combo"], r["reference"] = combo, ref
                all_rows.extend(rows)
            entry = {"combo": combo, "sequence": sequence, "scene": Path(scene).stem,
                     "reference": ev["reference"], "floor": ev["floor"], "runs": ev["runs"],
                     "pareto": ev["pareto"], "frames_s": frames_seconds(root),
                     "pixels": {"reference": ev_px["reference"], "floor": ev_px["floor"],
                                "runs": ev_px["runs"], "pareto": ev_px["pareto"]}}
            combos_out.append(entry)
            figures[combo] = pictures.combo_figures(entry, root, frames, sampled, local,
                                                    results / "figures")
            log(f"{combo}: evaluated {len(runs)} runs")
    summary = {
        "config": asdict(cfg),
        "command": command,
        "wall_s": time.perf_counter() - t_study,
        "frames_s": sum(c["frames_s"] for c in combos_out),
        "host": {"cpus": os.cpu_count(), "platform": sys.platform},
        "reference": {"integrator": "direct", "emitter": "envmap", "spp": cfg.ref_spp,
                      "sampler": cfg.ref_sampler, "seeds": list(REFERENCE_SEEDS),
                      "renderer": "pixel-centres",
                      "pixels": "manylights, one light per environment pixel (floor: one "
                                "light per 2 x 2 pixels)"},
        "combos": combos_out,
        "figures": figures,
    }
    write_results(summary, all_rows, results)
    tables.write_readme(summary, results / "README.md")
    dashboard.build_dashboard(results, results / "dashboard.html")
    log(f"study {cfg.name}: {len(combos_out)} scenes in {summary['wall_s']:.0f} s -> {results}")
    return summary


def frames_seconds(root: Path) -> float:
    """Seconds of sampling and rendering recorded in the frame JSONs of every run under
    ``root`` (references included): the cost of the renders, whether made by this invocation
    or by an earlier one that a rerun resumed."""
    total = 0.0
    for js in root.glob("*/frame_*.json"):
        try:
            d = json.loads(js.read_text())
        except ValueError:
            continue
        total += float(d.get("sample_ms") or 0.0) + float(d.get("render_ms") or 0.0)
    return total / 1e3


#: Columns of the study's ``frames.csv``.
STUDY_FRAME_COLUMNS = ("combo", "reference", "run", "frame", "lights", "sample_ms",
                       "render_ms", "time_ms", "rmse", "ssim", "pu_psnr", "pu_ssim", "E",
                       "E_norm")
#: Columns of the study's ``summary.csv``.
SUMMARY_COLUMNS = ("combo", "sequence", "scene", "reference", "run", "method", "mode", "budget",
                   "seed", "frames", "lights", "sample_ms", "render_ms", "time_ms", "rmse",
                   "ssim", "pu_psnr", "pu_ssim", "E", "E_norm", "pareto_rmse", "pareto_pu_ssim",
                   "pareto_E")


def summary_rows(summary: dict) -> list[dict]:
    """One row per reference, run and scene (the floors as runs ``reference2`` and
    ``pixels2``), for ``summary.csv``."""
    rows = []
    for c in summary["combos"]:
        for ref, part in (("envmap", c), ("pixels", c.get("pixels"))):
            if not part:
                continue
            entries = list(part["runs"]) + ([part["floor"]] if part.get("floor") else [])
            for e in entries:
                row = {"combo": c["combo"], "sequence": c["sequence"], "scene": c["scene"],
                       "reference": ref, **e}
                for m, names in part["pareto"].items():
                    row[f"pareto_{m}"] = int(e["run"] in names)
                rows.append(row)
    return rows


def write_results(summary: dict, rows: list[dict], results: Path) -> None:
    """``frames.csv``, ``summary.csv``, ``summary.json`` and the charts of a study."""
    from ..report import charts
    from ..report.evaluate import _jsonable, write_csv

    results.mkdir(parents=True, exist_ok=True)
    write_csv(results / "frames.csv", rows, STUDY_FRAME_COLUMNS)
    write_csv(results / "summary.csv", summary_rows(summary), SUMMARY_COLUMNS)
    (results / "summary.json").write_text(json.dumps(_jsonable(summary), indent=1) + "\n")
    chart_dir = results / "charts"
    chart_dir.mkdir(parents=True, exist_ok=True)
    for name, svg in charts.study_charts(summary, rows).items():
        (chart_dir / f"{name}.svg").write_text(svg)
