"""Speed benchmark: ``tsp`` per stage and every baseline, against the paper's Table 1.

For every built-in sequence and resolution, one worker process times all the sampling methods
on the same frames, frame by frame in turn (so a change of load on the machine hits every
method alike): ``tsp`` per stage (reduce to the working resolution, flow, superpixels,
mapping, merge-and-split, lights; the median over the frames after the first, and the first
frame apart), and the online baselines
(``mediancut``, ``sis``, ``hsw``, ``q2tree``) with ``tsp``'s light count of each frame, as the
paper compares them; ``sts``, offline, is timed over the whole sequence and divided by the
frames. Wall-clock and CPU milliseconds are both kept (CPU time is steadier on a shared
machine). Peak memory is the peak resident set of a fresh process per method, sequence and
resolution (above what the process held once warmed up on a tiny frame, and in all). The
render part times ``manylights`` (every light, one shadow ray each, 1 spp) against Mitsuba's
``envmap`` with the ``direct`` integrator at as many rays per pixel.

Run it with ``python scripts/bench.py`` (``--quick`` for CI); :func:`main` is the entry point.
"""

from __future__ import annotations

import json
import math
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field, fields, is_dataclass
from pathlib import Path

import numpy as np

from ..methods import OFFLINE_KIND, ONLINE_KIND, budget_from_tsp, info, names

#: Resolutions ``(W, H)`` of the full benchmark, and of ``--quick``.
RESOLUTIONS = ((128, 64), (256, 128), (512, 256), (1024, 512), (2048, 1024))
QUICK_RESOLUTIONS = ((128, 64), (256, 128))
#: Built-in sequences benchmarked, and the paper's sequence each stands for (Table 1).
SEQUENCES = ("flame", "room", "sunsky")
PAPER_SEQUENCE = {"flame": "grace_flame", "room": "readingroom"}
#: Methods timed: online ones step frame by frame, offline ones see the whole sequence.
ONLINE = names(ONLINE_KIND)
OFFLINE = names(OFFLINE_KIND)
#: The key of ``tsp`` with other parameters (``run_bench``'s ``tsp_variant``) in the results.
VARIANT = "tsp-variant"
#: ``tsp``'s stages as the benchmark names them -> the keys of its ``timings_ms``.
STAGES = {"reduce": "reduce", "flow": "flow", "superpixels": "refine", "mapping": "mapping",
          "merge_split": "merge_split", "lights": "lights"}
#: The real-time target: ``tsp`` end to end at 512x256, ms per frame.
TARGET_MS = 33.0
#: The memory target at 1024x512, MiB.
TARGET_MIB = 1024.0
#: Issue 12's targets: ``tsp`` ms per frame at 1024x512 and 2048x1024, at most this many times
#: q2-tree's time on the same frames, peak memory at 2048x1024 (MiB), the first frame at most
#: this many steady frames.
TARGET_MS_AT = {(1024, 512): 33.0, (2048, 1024): 66.0}
TARGET_OVER_Q2TREE = 3.0
TARGET_MIB_2048 = 1536.0
TARGET_FIRST_OVER_STEADY = 10.0

#: Table 1 of the paper: seconds for the whole sequence (120 frames), on a 4-core i5 3.0 GHz.
PAPER_TABLE1 = {
    "frames": 120,
    "seconds": {
        "grace_flame": {"sis": 1279.0, "sts": 43.0, "q2tree": 27.0, "hsw": 1328.0,
                        "tsp_flow": 4223.0, "tsp_superpixels": 2028.0, "tsp_sampling": 132.0},
        "readingroom": {"sis": 1837.0, "sts": 41.0, "q2tree": 21.0, "hsw": 1261.0},
    },
    "note": "structured importance sampling (sis) and HSW in Matlab, STS and q2-tree in C/C++; "
            "the paper's tsp: optical flow and TSP in the authors' Matlab code, sampling in C",
}


# -- results -----------------------------------------------------------------------------------
#
# Every result is a dataclass; :func:`to_plain` gives the JSON (field order, a field marked
# ``_OMIT`` left out where None) and each ``from_dict`` reads it back (the workers' output, a
# saved ``bench.json``). Dicts remain only where the keys are data: method, stage, render and
# target names.

_OMIT = {"omit_none": True}


def to_plain(obj):
    """A result as JSON-ready builtins: dataclasses as dicts in field order (fields marked
    ``omit_none`` left out where None), tuples as lists."""
    if is_dataclass(obj):
        return {f.name: to_plain(getattr(obj, f.name)) for f in fields(obj)
                if not (f.metadata.get("omit_none") and getattr(obj, f.name) is None)}
    if isinstance(obj, dict):
        return {k: to_plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_plain(v) for v in obj]
    return obj


@dataclass
class MethodTime:
    """One method's times on one sequence and resolution (:func:`time_methods`).

    ``ms_median``/``cpu_ms_median``: frames after the first (offline methods: the whole run
    over the frames); ``ms_first``: the first frame (online methods). ``tsp`` only:
    ``stages_ms`` (medians; ``other`` the rest), ``stages_first_ms``, and per baseline ``over``
    / ``cpu_over``: the median over the frames after the first of tsp's time over the
    baseline's on the same frame (wall clock / CPU). ``tsp-variant`` (``tsp`` with other
    parameters, timed in the same loop with its own light count) has ``over["tsp"]`` /
    ``cpu_over["tsp"]``: its time over ``tsp``'s on the same frames.
    """

    ms_median: float
    ms_first: float | None = field(metadata=_OMIT)
    cpu_ms_median: float
    lights_median: float
    stages_ms: dict[str, float] | None = field(default=None, metadata=_OMIT)
    stages_first_ms: dict[str, float] | None = field(default=None, metadata=_OMIT)
    over: dict[str, float | None] | None = field(default=None, metadata=_OMIT)
    cpu_over: dict[str, float | None] | None = field(default=None, metadata=_OMIT)

    @classmethod
    def from_dict(cls, d: dict) -> MethodTime:
        return cls(**{**d, "ms_first": d.get("ms_first")})


@dataclass
class Run:
    """Every method's times on one sequence at one resolution."""

    sequence: str
    resolution: list[int]
    pixels: int
    frames: int
    methods: dict[str, MethodTime]

    @classmethod
    def from_dict(cls, d: dict) -> Run:
        return cls(**{**d, "methods": {m: MethodTime.from_dict(v)
                                       for m, v in d["methods"].items()}})


@dataclass
class PeakMemory:
    """Peak resident memory of one run (:func:`peak_memory`), MiB: the process's peak, all
    included, and above what it held before (interpreter, libraries, kernels, frames)."""

    peak_rss_mib: float
    delta_rss_mib: float


@dataclass
class MemoryRun:
    """:class:`PeakMemory` of one method on one sequence at one resolution."""

    sequence: str
    resolution: list[int]
    method: str
    peak_rss_mib: float
    delta_rss_mib: float


@dataclass(kw_only=True)
class RenderSide:
    """One side of :func:`render_times`: ``integrator`` (``envmap`` only), samples per pixel,
    rays per pixel and the median render ms."""

    integrator: str | None = field(default=None, metadata=_OMIT)
    spp: int
    rays_per_pixel: int
    render_ms_median: float


@dataclass
class RenderTimes:
    """:func:`render_times`: ``manylights`` against ``envmap`` at about equal rays."""

    scene: str
    sequence: str
    env_resolution: list[int]
    film: list[int]
    frames: int
    lights_median: int
    manylights: RenderSide
    envmap: RenderSide
    manylights_over_envmap: float | None

    @classmethod
    def from_dict(cls, d: dict) -> RenderTimes:
        return cls(**{**d, "manylights": RenderSide(**d["manylights"]),
                      "envmap": RenderSide(**d["envmap"])})


@dataclass
class FlowRun:
    """One side of :func:`flow_rows_change`: ids kept from frame to frame (plain and
    power-weighted), the median light count and flow ms."""

    ids_kept: float
    ids_kept_power: float
    lights_median: float
    flow_ms_median: float


@dataclass
class FlowRowsChange:
    """:func:`flow_rows_change` on one sequence."""

    sequence: str
    resolution: list[int]
    frames: int
    agreement: float
    agreement_frame_to_frame: float
    before: FlowRun
    after: FlowRun

    @classmethod
    def from_dict(cls, d: dict) -> FlowRowsChange:
        return cls(**{**d, "before": FlowRun(**d["before"]), "after": FlowRun(**d["after"])})


@dataclass
class PaperRatio:
    """The paper's ms per frame over ours, per stage and method (:func:`paper_ratios`)."""

    sequence: str
    paper_sequence: str
    resolution: list[int]
    speedup: dict[str, float]


@dataclass
class MethodRatio:
    """``tsp``'s ms per frame over each baseline's, ours and the paper's
    (:func:`method_ratios`)."""

    sequence: str
    resolution: list[int]
    tsp_over: dict[str, float]
    paper_tsp_over: dict[str, float]


@dataclass
class Growth:
    """Growth exponents of one method's ms per frame against pixels: per sequence, their
    median, between consecutive resolutions (median over the sequences) and fitted over
    512x256 and above (median over the sequences)."""

    per_sequence: dict[str, float]
    median: float
    local: list[float]
    above_512x256: float | None = None  # None also in files from before it was measured


@dataclass
class Summary:
    """:func:`summarize`: growth per method and the targets (name -> value or met)."""

    growth: dict[str, Growth]
    targets: dict[str, float | bool | None]

    @classmethod
    def from_dict(cls, d: dict) -> Summary:
        return cls({m: Growth(**g) for m, g in d["growth"].items()}, dict(d["targets"]))


@dataclass
class BenchConfig:
    """What :func:`run_bench` timed."""

    resolutions: list[list[int]]
    sequences: list[str]
    frames: int
    methods: list[str]
    tsp_variant: dict | None = field(default=None, metadata=_OMIT)


@dataclass
class BenchResult:
    """What :func:`run_bench` returns and ``bench.json`` holds."""

    version: int
    created: str
    machine: dict[str, object]
    config: BenchConfig
    paper_table1: dict
    runs: list[Run]
    memory: list[MemoryRun]
    render: RenderTimes | None
    flow_rows_change: list[FlowRowsChange] | None
    paper_ratios: list[PaperRatio]
    method_ratios: list[MethodRatio]
    summary: Summary

    @classmethod
    def from_dict(cls, d: dict) -> BenchResult:
        """Read back :func:`to_plain` of a result (a saved ``bench.json``)."""
        return cls(
            version=d["version"], created=d["created"], machine=dict(d["machine"]),
            config=BenchConfig(**d["config"]), paper_table1=d["paper_table1"],
            runs=[Run.from_dict(r) for r in d["runs"]],
            memory=[MemoryRun(**m) for m in d["memory"]],
            render=RenderTimes.from_dict(d["render"]) if d["render"] else None,
            flow_rows_change=([FlowRowsChange.from_dict(r) for r in d["flow_rows_change"]]
                              if d["flow_rows_change"] is not None else None),
            paper_ratios=[PaperRatio(**r) for r in d["paper_ratios"]],
            method_ratios=[MethodRatio(**r) for r in d["method_ratios"]],
            summary=Summary.from_dict(d["summary"]))


@dataclass
class WallCpu:
    """Median wall-clock and CPU milliseconds."""

    wall_ms: float
    cpu_ms: float


@dataclass
class ShadowRays:
    """:func:`shadow_rays_alone`: rays traced (unoccluded), median ms, ns per ray (wall); the
    same loop without its ``ray_test`` and the same rays compacted (medians of the same rounds,
    None in files written before they were measured)."""

    rays: int
    unoccluded: int
    wall_ms: float
    cpu_ms: float
    ns_per_ray: float
    no_rays: WallCpu | None = None
    compacted: WallCpu | None = None

    @classmethod
    def from_dict(cls, d: dict) -> ShadowRays:
        return cls(**{**d, **{k: WallCpu(**d[k]) for k in ("no_rays", "compacted")
                              if d.get(k) is not None}})


@dataclass
class EqualError:
    """:func:`equal_error_spp`: the ``envmap`` sample count at a target error (None below the
    reference's noise), the fit's ``A`` and ``C``, whether it is outside the measured range,
    and (:func:`manylights_speed`) the ms a linear fit of the times gives there."""

    spp: float | None
    variance_constant: float
    reference_mse: float
    extrapolated: bool
    wall_ms: float | None = None


@dataclass
class ManylightsFrame:
    """One frame of :func:`manylights_speed` (``times``, ``relative_mse`` and the ns per light
    and sample by render name)."""

    frame: int
    lights: int
    times: dict[str, WallCpu]
    relative_mse: dict[str, float]
    ns_per_light_sample: dict[str, float]
    ns_per_light_sample_cpu: dict[str, float]
    shadow_rays_alone: ShadowRays
    shadow_ray_share: float
    envmap_equal_error: EqualError
    envmap_over_manylights: float | None

    @classmethod
    def from_dict(cls, d: dict) -> ManylightsFrame:
        return cls(**{**d, "times": {k: WallCpu(**v) for k, v in d["times"].items()},
                      "shadow_rays_alone": ShadowRays.from_dict(d["shadow_rays_alone"]),
                      "envmap_equal_error": EqualError(**d["envmap_equal_error"])})


@dataclass
class ManylightsSpeed:
    """What :func:`manylights_speed` returns and ``bench_manylights.json`` holds."""

    scene: str
    film: list[int]
    spp: int
    frames: list[int]
    repeats: int
    envmap_spp: list[int]
    reference_spp: int
    machine: dict[str, object]
    created: str
    rows: list[ManylightsFrame]

    @classmethod
    def from_dict(cls, d: dict) -> ManylightsSpeed:
        """Read back :func:`to_plain` of a result (a saved ``bench_manylights.json``)."""
        return cls(**{**d, "rows": [ManylightsFrame.from_dict(r) for r in d["rows"]]})


# -- measuring (runs in a worker process) ------------------------------------------------------


@dataclass
class ColdStart:
    """Seconds a fresh process takes to import ``tsp``'s sampler and run its first frames
    (:func:`cold_start`): ``cold_s`` with numba's kernel cache empty, as on the first run on a
    machine (every kernel compiled), ``warm_s`` with the cache that run filled (every later
    run); each list is the import, then frame after frame."""

    sequence: str
    resolution: list[int]
    cold_s: list[float]
    warm_s: list[float]


def _frames(spec: str, resolution: tuple[int, int], n: int) -> np.ndarray:
    from ..sequence import load_sequence

    seq = load_sequence(spec, resolution=tuple(resolution), n_frames=120)
    return np.stack([seq[i] for i in range(min(n, len(seq)))])


def _rss_mib() -> tuple[float, float]:
    """This process's resident memory now and its peak (MiB).

    The peak is Linux's ``VmHWM`` of this process image (``ru_maxrss`` would also count the
    parent's memory at the fork), else ``ru_maxrss``.
    """
    try:
        status = Path("/proc/self/status").read_text().split("\n")
        kib = {ln.split(":")[0]: float(ln.split()[1]) for ln in status
               if ln.startswith(("VmRSS:", "VmHWM:"))}
        return kib["VmRSS"] / 1024.0, kib["VmHWM"] / 1024.0
    except (OSError, KeyError, IndexError, ValueError):
        peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
        return peak, peak


def _reset_peak() -> None:
    """Reset the peak resident memory to the current one (Linux), where allowed."""
    try:
        Path("/proc/self/clear_refs").write_text("5")
    except OSError:
        pass


def time_methods(frames: np.ndarray, methods: list[str],
                 tsp_variant: dict | None = None) -> dict[str, MethodTime]:
    """Time the methods on the same frames, in turn frame by frame.

    Parameters
    ----------
    frames
        ``(T, H, W, 3)`` frames.
    methods
        Method names; ``tsp`` is needed (the others take its light count of each frame).
    tsp_variant
        Optional ``tsp`` parameters: ``tsp`` with them is timed too, as ``tsp-variant``, in
        the same loop with its own light count (a parameter's cost, same frames, same load).

    Returns
    -------
    dict
        Method -> :class:`MethodTime` (``tsp``'s ``over``: the two ran one after the other on
        each frame, so a change of load hits both; ``tsp-variant``'s ``over["tsp"]``: its time
        over ``tsp``'s).
    """
    from ..methods import OnlineSampler, sample_sequence

    online = [m for m in methods if m not in OFFLINE]
    samplers = {m: OnlineSampler(m) for m in online}
    if tsp_variant is not None:
        online.append(VARIANT)
        samplers[VARIANT] = OnlineSampler("tsp", **tsp_variant)
    wall: dict[str, list[float]] = {m: [] for m in online}
    cpu: dict[str, list[float]] = {m: [] for m in online}
    lights: dict[str, list[int]] = {m: [] for m in online}
    stages: list[dict] = []
    budgets: list[int] = []
    for t, frame in enumerate(frames):
        order = online[t % len(online):] + online[: t % len(online)]
        order = ["tsp"] + [m for m in order if m != "tsp"]  # the others need tsp's count
        for m in order:
            n = None if m in ("tsp", VARIANT) else budgets[-1]
            c0, w0 = time.process_time(), time.perf_counter()
            res = samplers[m].step(frame, n_lights=n)
            wall[m].append((time.perf_counter() - w0) * 1e3)
            cpu[m].append((time.process_time() - c0) * 1e3)
            lights[m].append(len(res.lights))
            if m == "tsp":
                budgets.append(budget_from_tsp(res))
                stages.append({k: float(res.timings_ms.get(v, 0.0)) for k, v in STAGES.items()})
    out: dict[str, MethodTime] = {}
    rest = slice(1, None) if len(frames) > 1 else slice(None)
    for m in online:
        out[m] = MethodTime(ms_median=float(np.median(wall[m][rest])), ms_first=wall[m][0],
                            cpu_ms_median=float(np.median(cpu[m][rest])),
                            lights_median=float(np.median(lights[m])))
    if "tsp" in out:
        tsp = out["tsp"]
        later = stages[1:] if len(stages) > 1 else stages
        med = {k: float(np.median([s[k] for s in later])) for k in STAGES}
        med["other"] = max(0.0, tsp.ms_median - sum(med.values()))
        tsp.stages_ms, tsp.stages_first_ms = med, stages[0]
        tsp.over, tsp.cpu_over = {}, {}
        for m in online:
            if m in ("tsp", VARIANT):  # the variant's own over["tsp"] says it, below
                continue
            for ratios, times in ((tsp.over, wall), (tsp.cpu_over, cpu)):
                ratios[m] = _median_ratio(times["tsp"][rest], times[m][rest])
        if VARIANT in out:
            out[VARIANT].over = {"tsp": _median_ratio(wall[VARIANT][rest], wall["tsp"][rest])}
            out[VARIANT].cpu_over = {"tsp": _median_ratio(cpu[VARIANT][rest], cpu["tsp"][rest])}
    for m in methods:
        if m in OFFLINE:
            c0, w0 = time.process_time(), time.perf_counter()
            res = sample_sequence(list(frames), m, n_lights=budgets)
            n = len(frames)
            out[m] = MethodTime(ms_median=(time.perf_counter() - w0) * 1e3 / n, ms_first=None,
                                cpu_ms_median=(time.process_time() - c0) * 1e3 / n,
                                lights_median=float(np.median([len(r.lights) for r in res])))
    return out


def _median_ratio(a: list[float], b: list[float]) -> float | None:
    """The median over the frames of ``a / b`` on the same frame (None if no ``b`` > 0)."""
    r = [x / y for x, y in zip(a, b, strict=True) if y > 0]
    return float(np.median(r)) if r else None


def warm_up(methods: list[str], tsp_variant: dict | None = None) -> None:
    """Run every method on three small frames of a built-in sequence: imports done, compiled
    kernels loaded, so no method's first timed frame pays numba's loading of them from the
    cache (20-40 ms a kernel). For ``tsp`` also at a working resolution below the frames'
    (the path frames above ``work_rows`` take: without it the first such frame paid their
    loading, 0.1-1.5 s), on frames with content the flow follows (constant frames re-seed and
    never warp the labels nor fill holes: those kernels loaded on the first timed frames), and
    for ``tsp`` on ``flame`` at 128x64, whose first frame gives birth to superpixels (without
    it the first timed frame of a sequence with births compiled ``group_by_label``: 0.3-1.5 s
    with an empty cache), with the paper's preset (the sampler and coherence studies run it;
    it sums with another signature of ``weighted_label_sums``), and with
    ``smooth_compactness`` off and on, whichever the default is (on: the colour weights'
    kernel and the refinement's signature with a weight per label, which a run with the
    other setting would otherwise load on its first timed frame), and with ``spread_split``
    (the kernels of its cuts); and ``tsp`` with ``tsp_variant``'s parameters if given."""
    from ..methods import sample_sequence
    from ..sequence import load_sequence

    seq = load_sequence("flame", resolution=(64, 32), n_frames=3)
    small = [np.array(seq[i]) for i in range(3)]
    for m in methods:
        sample_sequence(small, m, n_lights=None if m == "tsp" else 8)
        if m == "tsp":
            sample_sequence(small, m, work_rows=16)
            sample_sequence(small, m, preset="paper")
            for smooth in (None, 2.0):  # one colour weight for every label, one per label
                sample_sequence(small, m, smooth_compactness=smooth)
            sample_sequence(small, m, spread_split=1.2)
            births = load_sequence("flame", resolution=(128, 64), n_frames=1)
            sample_sequence([np.array(births[0])], m)
            if tsp_variant is not None:
                sample_sequence(small, m, **tsp_variant)


def first_frames(sequence: str, resolution: tuple[int, int], n_frames: int) -> list[float]:
    """Seconds, in this process, to import ``tsp``'s sampler (after the package), then to
    sample each of the first ``n_frames`` frames of a built-in sequence (the frames are made
    before their clock runs)."""
    t0 = time.perf_counter()
    from ..tsp.sampler import TSPSampler

    out = [time.perf_counter() - t0]
    from ..sequence import load_sequence

    seq = load_sequence(sequence, resolution=resolution, n_frames=n_frames)
    frames = [np.array(seq[i]) for i in range(n_frames)]
    sampler = TSPSampler()
    for frame in frames:
        tic = time.perf_counter()
        sampler.step(frame)
        out.append(time.perf_counter() - tic)
    return out


def cold_start(sequence: str = "flame", resolution: tuple[int, int] = (256, 128),
               n_frames: int = 3, timeout: float = 1800.0) -> ColdStart:
    """:func:`first_frames` in a fresh process with numba's kernel cache empty (a new
    temporary ``NUMBA_CACHE_DIR``: every kernel is compiled), then in a second one with the
    cache the first filled; the package's own cache is neither read nor changed."""
    job = {"kind": "first_frames", "sequence": sequence, "resolution": list(resolution),
           "frames": n_frames}
    with tempfile.TemporaryDirectory(prefix="mi_tspenv_cold_") as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache}
        cold = _run_worker(job, timeout, env)
        warm = _run_worker(job, timeout, env)
    return ColdStart(sequence, list(resolution), cold, warm)


def format_cold_start(result: ColdStart) -> str:
    """The table :func:`cold_start`'s figures print as."""
    w, h = result.resolution
    lines = [f"tsp in a fresh process, {result.sequence} {w}x{h} (seconds)",
             "  kernel cache   import  " + "  ".join(f"frame {i}" for i in
                                                      range(len(result.cold_s) - 1))]
    for name, row in (("empty", result.cold_s), ("filled", result.warm_s)):
        lines.append(f"  {name:<12} " + "  ".join(f"{x:7.2f}" for x in row))
    return "\n".join(lines)


def peak_memory(frames: np.ndarray, method: str, n_lights: int | None) -> PeakMemory:
    """Peak resident memory of running one method on the frames (this process, MiB), with
    ``n_lights`` lights a frame (``tsp``: None, its own count)."""
    from ..methods import sample_sequence

    _reset_peak()
    before = _rss_mib()[0]
    sample_sequence(list(frames), method, n_lights=n_lights)
    peak = _rss_mib()[1]
    return PeakMemory(peak_rss_mib=peak, delta_rss_mib=max(0.0, peak - before))


def render_times(sequence: str, env_resolution: tuple[int, int], film: tuple[int, int],
                 n_frames: int, scene: Path) -> RenderTimes:
    """Render ms per frame of ``manylights`` (tsp lights) and of ``envmap`` at equal rays.

    ``manylights`` traces one shadow ray to each of the ``N`` lights per pixel (1 spp);
    ``envmap`` renders with the ``direct`` integrator at ``ceil(N / 2)`` spp (one emitter and
    one BSDF sample each), so both trace about ``N`` rays per pixel besides the camera's.
    Medians over the frames after the first (the first compiles the kernels).
    """
    from ..render.loop import RenderConfig, render_frames

    def run(**kw) -> list[dict]:
        """Each frame's info, rendered in memory."""
        return [info for _, _, info in render_frames(RenderConfig(
            scene=str(scene), out=None, sequence=sequence, frames=(0, n_frames),
            resolution=film, env_resolution=env_resolution, n_frames=120, **kw))]

    ml = run(method="tsp", mode="lights", integrator="manylights", spp=1, cache_dir="none")
    n = int(np.median([f["lights"] for f in ml]))
    spp = max(1, math.ceil(n / 2))
    em = run(method="envmap", integrator="direct", spp=spp)

    def med(rows: list[dict]) -> float:
        rows = rows[1:] if len(rows) > 1 else rows
        return float(np.median([r["render_ms"] for r in rows]))

    ml_ms, em_ms = med(ml), med(em)
    return RenderTimes(
        scene=scene.name, sequence=sequence, env_resolution=list(env_resolution),
        film=list(film), frames=n_frames, lights_median=n,
        manylights=RenderSide(spp=1, rays_per_pixel=n, render_ms_median=ml_ms),
        envmap=RenderSide(integrator="direct", spp=spp, rays_per_pixel=2 * spp,
                          render_ms_median=em_ms),
        manylights_over_envmap=ml_ms / em_ms if em_ms > 0 else None)


# -- manylights: ns per light per sample, and time against envmap at equal error (issue 11) ---

#: The scene of :func:`manylights_speed`.
MANYLIGHTS_SCENE = Path(__file__).resolve().parents[2] / "scenes" / "reading_room.xml"


def equal_error_spp(spp, mse, target_mse: float) -> EqualError:
    """The ``envmap`` sample count whose error equals ``target_mse``.

    The measured ``mse`` (against a reference that has noise of its own) is fitted as
    ``A / spp + C`` by least squares: ``A / spp`` is the estimator's own variance, ``C`` the
    reference's noise. The target is corrected by the same ``C`` (its renders are compared with
    the same reference), so the answer is ``A / (target_mse - C)``.

    Returns
    -------
    EqualError
        ``spp`` (None where the target is below the reference's noise), ``variance_constant``
        (``A``), ``reference_mse`` (``C``), ``extrapolated`` (outside the measured range).
    """
    s = np.asarray(spp, dtype=np.float64)
    m = np.asarray(mse, dtype=np.float64)
    design = np.stack([1.0 / s, np.ones_like(s)], axis=1)
    (a, c), *_ = np.linalg.lstsq(design, m, rcond=None)
    c = max(float(c), 0.0)
    left = target_mse - c
    spp_eq = float(a / left) if a > 0 and left > 0 else None
    return EqualError(spp=spp_eq, variance_constant=float(a), reference_mse=c,
                      extrapolated=spp_eq is None or not s.min() <= spp_eq <= s.max())


def _timed_renders(scenes: dict, repeats: int,
                   progress=None) -> tuple[dict[str, WallCpu], dict]:
    """Wall and CPU ms of each scene's render, repeated in turn; medians after the first."""
    import drjit as dr
    import mitsuba as mi

    wall: dict = {k: [] for k in scenes}
    cpu: dict = {k: [] for k in scenes}
    images = {}
    for _ in range(repeats + 1):
        for k, scene in scenes.items():
            t, c = time.perf_counter(), time.process_time()
            img = mi.render(scene, seed=0)
            dr.eval(img)
            dr.sync_thread()
            wall[k].append((time.perf_counter() - t) * 1e3)
            cpu[k].append((time.process_time() - c) * 1e3)
            images[k] = np.array(img)
        if progress:
            progress("manylights speed: one round of renders")
    med = {k: WallCpu(wall_ms=float(np.median(wall[k][1:])), cpu_ms=float(np.median(cpu[k][1:])))
           for k in scenes}
    return med, images


def manylights_speed(scene: Path = MANYLIGHTS_SCENE, film: tuple[int, int] = (256, 256),
                     spp: int = 4, frames=(0, 60), repeats: int = 4,
                     envmap_spp=(4, 16, 64, 256), reference_spp: int = 1024,
                     progress=None) -> ManylightsSpeed:
    """``manylights`` ns per light per sample, and ``envmap`` + ``direct`` at equal error.

    Per frame of the scene's sequence, in one process and in turn (so load hits all alike):
    ``manylights`` (the default, ``max_depth`` 2), ``manylights`` with ``light_set_only``,
    ``direct`` with the light set (the issue's baseline), and Mitsuba's ``envmap`` of the same
    frame with ``direct`` at each of ``envmap_spp``. The error of each image is its mean squared
    difference from ``envmap`` + ``direct`` at ``reference_spp`` (another seed), relative to the
    reference's mean squared; :func:`equal_error_spp` then gives the ``envmap`` sample count,
    and a linear fit of its times the milliseconds, at which ``envmap`` has ``manylights``'
    error. Times are medians over ``repeats`` renders after a first one (compilation), wall
    clock and process CPU time (steadier on a shared machine).
    """
    with tempfile.TemporaryDirectory(prefix="mi_tspenv_bench_") as tmp:
        rows = [_manylights_frame(Path(scene), t, film, spp, repeats, tuple(envmap_spp),
                                  reference_spp, Path(tmp), progress) for t in frames]
    return ManylightsSpeed(scene=Path(scene).name, film=list(film), spp=spp, frames=list(frames),
                           repeats=repeats, envmap_spp=list(envmap_spp),
                           reference_spp=reference_spp, machine=machine(),
                           created=time.strftime("%Y-%m-%dT%H:%M:%S%z"), rows=rows)


_LIGHT_RENDERS = {"manylights": ("manylights", {}),
                  "manylights_light_set_only": ("manylights", {"light_set_only": True}),
                  "direct_lights": ("direct", {})}


#: (sample, light) pairs per chunk of :func:`shadow_rays_alone`'s compacted rays.
COMPACT_PAIRS = 1 << 23


def shadow_rays_alone(scene, film, spp: int, repeats: int) -> ShadowRays:
    """Time of ``manylights``' shadow rays alone, for the profile of :func:`manylights_speed`.

    The same camera samples' first hits (``spp`` per pixel at fixed positions), then one
    symbolic loop over the lights as in the integrator's, but with no BSDF: a shadow ray to
    each light above the shading horizon (where the scene's BSDFs, which reflect only, can be
    non-zero). Returns the rays traced (and how many were unoccluded), the median wall and CPU
    ms over ``repeats`` runs after a first, and ns per ray (wall). In the same rounds, in turn:
    the loop with its ``ray_test`` replaced by arithmetic on the same rays (what the loop costs
    without Embree), and Embree's floor for these rays: the same rays built beforehand,
    compacted (only the rays the loop casts), in light-major order (a SIMD packet's lanes go to
    one light from adjacent samples) and traced as flat wavefronts of at most
    ``COMPACT_PAIRS`` pairs, the ``ray_test`` calls alone timed.
    """
    import drjit as dr
    import mitsuba as mi

    from ..render.integrator import find_lightset_emitter, light_rows

    w, h = film
    env = find_lightset_emitter(scene)
    dirs, _, count, n = env.light_tables()
    rows = light_rows(env)
    size = w * h * spp
    idx = dr.arange(mi.UInt32, size)
    pix = idx // spp
    jitter = mi.Float(idx % spp) / spp + 0.5 / spp
    pos = mi.Point2f((mi.Float(pix % w) + jitter) / w, (mi.Float(pix // w) + 0.5) / h)
    ray, _ = scene.sensors()[0].sample_ray(0.0, 0.5, pos, mi.Point2f(0.5))
    si = scene.ray_intersect(ray)
    hit = si.is_valid()
    dr.eval(si, hit)

    def loop(trace: bool):
        def body(i, rays, visible):
            d = mi.Vector3f(dr.gather(mi.Vector4f, rows, 2 * i, hit).xyz)  # as light_loop
            lit = hit & (si.to_local(d).z * si.wi.z > 0.0)
            rays += dr.select(lit, 1, 0)
            r = si.spawn_ray(d)
            free = ~scene.ray_test(r, lit) if trace else r.o.x + r.d.x < 1e30
            visible += dr.select(lit & free, 1, 0)
            return i + 1, rays, visible

        _, rays, visible = dr.while_loop(state=(mi.UInt32(0), mi.UInt32(0), mi.UInt32(0)),
                                         cond=lambda i, *_: hit & (i < count), body=body)
        return int(dr.sum(rays)[0]), int(dr.sum(visible)[0])

    chunk = max(1, min(n, COMPACT_PAIRS // size))
    wavefronts = []
    for first in range(0, n, chunk):
        j = dr.arange(mi.UInt32, size * min(chunk, n - first))
        k = j % size
        d = dr.gather(mi.Vector3f, dirs, first + j // size)
        wi_z = dr.gather(mi.Float, si.wi.z, k)
        frame = dr.gather(mi.Frame3f, si.sh_frame, k)
        keep = dr.compress(dr.gather(mi.Bool, hit, k) & (frame.to_local(d).z * wi_z > 0.0))
        it = dr.zeros(mi.SurfaceInteraction3f)
        it.p = dr.gather(mi.Point3f, si.p, dr.gather(mi.UInt32, k, keep))
        it.n = dr.gather(mi.Normal3f, si.n, dr.gather(mi.UInt32, k, keep))
        wavefronts.append(it.spawn_ray(dr.gather(mi.Vector3f, d, keep)))
        dr.eval(wavefronts[-1])

    def compacted():
        occluded = [scene.ray_test(r) for r in wavefronts]
        dr.eval(occluded)
        m = sum(dr.width(r.o.x) for r in wavefronts)
        return m, m - sum(int(dr.count(o)[0]) for o in occluded)

    variants = {"loop": lambda: loop(True), "no_rays": lambda: loop(False),
                "compacted": compacted}
    times = {k: ([], []) for k in variants}
    counts = {}
    for _ in range(repeats + 1):
        for name, run in variants.items():
            t, c = time.perf_counter(), time.process_time()
            counts[name] = run()
            times[name][0].append((time.perf_counter() - t) * 1e3)
            times[name][1].append((time.process_time() - c) * 1e3)
    if counts["compacted"] != counts["loop"]:
        raise RuntimeError(f"shadow_rays_alone: compacted rays {counts['compacted']} differ "
                           f"from the loop's {counts['loop']}")
    med = {k: WallCpu(wall_ms=float(np.median(v[0][1:])), cpu_ms=float(np.median(v[1][1:])))
           for k, v in times.items()}
    rays, visible = counts["loop"]
    traced = med["loop"]
    return ShadowRays(rays=rays, unoccluded=visible, wall_ms=traced.wall_ms, cpu_ms=traced.cpu_ms,
                      ns_per_ray=traced.wall_ms * 1e6 / max(rays, 1), no_rays=med["no_rays"],
                      compacted=med["compacted"])


def _manylights_frame(scene: Path, t: int, film, spp: int, repeats: int, envmap_spp: tuple,
                      reference_spp: int, tmp: Path, progress) -> ManylightsFrame:
    """One frame of :func:`manylights_speed`."""
    import mitsuba as mi

    from ..frameio import write_exr
    from ..render.scene import SceneOverrides, load_scene

    w, h = film
    size = {"width": str(w), "height": str(h)}
    scenes = {k: load_scene(scene, SceneOverrides(integrator=i, integrator_props=p),
                            spp=str(spp), frame=str(t), **size)[0]
              for k, (i, p) in _LIGHT_RENDERS.items()}
    env = scenes["manylights"].emitters()[0]
    n = int(env.n)
    path = tmp / f"frame_{t}.exr"
    write_exr(path, env.frame_image)
    envmap = SceneOverrides(envmap=str(path), integrator="direct")
    for s in envmap_spp:
        scenes[f"envmap_{s}"] = load_scene(scene, envmap, spp=str(s), **size)[0]
    times, images = _timed_renders(scenes, repeats, progress)
    rays = shadow_rays_alone(scenes["manylights"], film, spp, repeats)
    ref = np.array(mi.render(load_scene(scene, envmap, spp=str(reference_spp), **size)[0],
                             seed=1))
    norm = float(ref.mean()) ** 2
    errors = {k: float(np.mean((v - ref) ** 2) / norm) for k, v in images.items()}
    eq = equal_error_spp(envmap_spp, [errors[f"envmap_{s}"] for s in envmap_spp],
                         errors["manylights"])
    em_ms = [times[f"envmap_{s}"].wall_ms for s in envmap_spp]
    slope, offset = np.polyfit(np.asarray(envmap_spp, dtype=np.float64), em_ms, 1)
    eq.wall_ms = float(offset + slope * eq.spp) if eq.spp else None
    ml_ms = times["manylights"].wall_ms
    per = w * h * spp * max(n, 1)
    if progress:
        progress(f"manylights speed: frame {t}, {n} lights, {ml_ms:.0f} ms")
    return ManylightsFrame(
        frame=int(t), lights=n, times=times, relative_mse=errors,
        ns_per_light_sample={k: times[k].wall_ms * 1e6 / per for k in _LIGHT_RENDERS},
        ns_per_light_sample_cpu={k: times[k].cpu_ms * 1e6 / per for k in _LIGHT_RENDERS},
        shadow_rays_alone=rays,
        shadow_ray_share=rays.cpu_ms / max(times["manylights_light_set_only"].cpu_ms, 1e-9),
        envmap_equal_error=eq,
        envmap_over_manylights=eq.wall_ms / ml_ms if eq.wall_ms and ml_ms > 0 else None)


def _share(t: WallCpu | None, cpu_ms: float) -> str:
    """``t``'s CPU ms and its ratio to ``cpu_ms`` (``-`` when not measured)."""
    return "-" if t is None else f"{t.cpu_ms:.0f} ms, {t.cpu_ms / max(cpu_ms, 1e-9):.2f}"


def format_manylights(result: ManylightsSpeed) -> str:
    """Markdown table of :func:`manylights_speed`'s result."""
    lines = [f"`{result.scene}`, {result.film[0]}x{result.film[1]}, "
             f"{result.spp} spp; medians of {result.repeats} renders (wall / CPU ms); "
             f"error: relative MSE against `envmap` + `direct` at {result.reference_spp} "
             f"spp; shadow rays alone: share of `light_set_only`'s CPU time; its loop without "
             f"the rays and the same rays compacted (trace only): CPU time over the loop's.", "",
             "| frame | lights | manylights ms | ns/light/sample | light_set_only ms | "
             "ns/light/sample | direct (lights) ms | shadow rays alone: rays, ms, share | "
             "loop without rays | compacted rays | "
             "manylights rel. MSE | envmap spp at equal error | envmap ms there | "
             "envmap / manylights |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in result.rows:
        t, ns, eq = r.times, r.ns_per_light_sample, r.envmap_equal_error
        cpu, rays = r.ns_per_light_sample_cpu, r.shadow_rays_alone
        ml, lso, dl = t["manylights"], t["manylights_light_set_only"], t["direct_lights"]
        spp = f"{eq.spp:.0f}" + (" (extrapolated)" if eq.extrapolated else "") \
            if eq.spp else "-"
        lines.append(
            f"| {r.frame} | {r.lights} | {ml.wall_ms:.0f} / {ml.cpu_ms:.0f} | "
            f"{ns['manylights']:.2f} / {cpu['manylights']:.2f} | "
            f"{lso.wall_ms:.0f} / {lso.cpu_ms:.0f} | "
            f"{ns['manylights_light_set_only']:.2f} / {cpu['manylights_light_set_only']:.2f} | "
            f"{dl.wall_ms:.0f} / {dl.cpu_ms:.0f} | "
            f"{rays.rays / 1e6:.1f} M, {rays.wall_ms:.0f} / {rays.cpu_ms:.0f}, "
            f"{r.shadow_ray_share:.0%} | "
            f"{_share(rays.no_rays, rays.cpu_ms)} | {_share(rays.compacted, rays.cpu_ms)} | "
            f"{r.relative_mse['manylights']:.2e} | {spp} | "
            f"{_fmt(eq.wall_ms)} | {_fmt(r.envmap_over_manylights)} |")
    return "\n".join(lines)


def flow_rows_change(sequences=SEQUENCES, resolution: tuple[int, int] = (512, 256),
                     n_frames: int = 30) -> list[FlowRowsChange]:
    """What ``flow_rows`` (the one speed change that changes results) does to ``tsp``.

    Runs ``tsp`` with ``flow_rows=None`` (the flow at the preset's own levels, as before the
    parameter existed) and with the default on the same frames, and compares: the fraction of
    the sphere (solid angle) on which the two runs' strata agree (each stratum matched to the
    one it overlaps most, both ways, the smaller), next to the same agreement between
    consecutive frames of one run (how much the strata change anyway); the fraction of lights
    whose id was on the previous frame too (plain and power-weighted); the light counts.
    """
    from ..methods import OnlineSampler
    from ..sphere import luminance, pixel_solid_angles

    sa = pixel_solid_angles(resolution[1])

    def agreement(a: np.ndarray, b: np.ndarray) -> float:
        nb = int(b.max()) + 1
        ov = np.bincount(a.ravel().astype(np.int64) * nb + b.ravel(), sa.ravel(),
                         minlength=(int(a.max()) + 1) * nb).reshape(-1, nb)
        return float(min(ov.max(1).sum(), ov.max(0).sum()) / sa.sum())

    def kept(res: list) -> tuple[float, float]:
        k, kw = [], []
        for a, b in zip(res[1:], res[:-1], strict=False):
            same = np.isin(a.lights.ids, b.lights.ids)
            y = luminance(a.lights.power)
            k.append(same.mean())
            kw.append((y * same).sum() / max(y.sum(), 1e-300))
        return float(np.mean(k)), float(np.mean(kw))

    out = []
    for s in sequences:
        frames = _frames(s, resolution, n_frames)
        runs = {}
        for name, params in (("before", {"flow_rows": None}), ("after", {})):
            sampler = OnlineSampler("tsp", **params)
            runs[name] = [sampler.step(f) for f in frames]
        old, new = runs["before"], runs["after"]
        sides = {}
        for name, res in runs.items():
            k, kw = kept(res)
            sides[name] = FlowRun(
                ids_kept=k, ids_kept_power=kw,
                lights_median=float(np.median([len(r.lights) for r in res])),
                flow_ms_median=float(np.median([r.timings_ms["flow"] for r in res[1:]])))
        out.append(FlowRowsChange(
            sequence=s, resolution=list(resolution), frames=len(frames),
            agreement=float(np.mean([agreement(a.labels, b.labels)
                                     for a, b in zip(old[1:], new[1:], strict=True)])),
            agreement_frame_to_frame=float(np.mean(
                [agreement(a.labels, b.labels) for a, b in zip(old[1:], old[:-1], strict=True)])),
            **sides))
    return out


def worker(job: dict):
    """One measurement in this process: ``job["kind"]`` is ``time``, ``memory``,
    ``render``, ``flow_rows`` or ``first_frames`` (see :func:`time_methods`,
    :func:`peak_memory`, :func:`render_times`, :func:`flow_rows_change`,
    :func:`first_frames`); their result, to print as JSON
    (:func:`to_plain`)."""
    if job["kind"] == "first_frames":  # the sampler alone: no Mitsuba
        return first_frames(job["sequence"], tuple(job["resolution"]), int(job["frames"]))
    import mi_tspenv  # noqa: F401 - variant and plugins, before any Dr.Jit use

    if job["kind"] == "flow_rows":
        return flow_rows_change(job["sequences"], tuple(job["resolution"]), int(job["frames"]))
    if job["kind"] == "render":
        return render_times(job["sequence"], tuple(job["env_resolution"]), tuple(job["film"]),
                            int(job["frames"]), Path(job["scene"]))
    frames = np.load(job["frames_file"])
    methods = list(job["methods"])
    variant = job.get("tsp_variant") if job["kind"] == "time" else None
    warm_up(methods, variant)
    if job["kind"] == "time":
        return time_methods(frames, methods, variant)
    return peak_memory(frames, methods[0], job.get("n_lights"))


def _run_worker(job: dict, timeout: float, env: dict[str, str] | None = None):
    """Run :func:`worker` in a fresh Python process (environment ``env``, default this
    process's) and return its result as JSON data."""
    cmd = [sys.executable, "-m", "mi_tspenv.studies.bench", json.dumps(job)]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=env)
    if proc.returncode != 0:
        tail = (proc.stderr or proc.stdout).strip().splitlines()[-1:] or ["(no output)"]
        raise RuntimeError(f"bench worker {job['kind']} failed: {tail[0]}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


# -- analysis ----------------------------------------------------------------------------------


def growth_exponent(pixels: list[float], ms: list[float]) -> float | None:
    """Slope of ``log(ms)`` against ``log(pixels)`` (least squares): 1 is linear growth."""
    if len(pixels) < 2:
        return None
    return float(np.polyfit(np.log(pixels), np.log(ms), 1)[0])


def paper_ratios(runs: list[Run]) -> list[PaperRatio]:
    """Per sequence that stands for one of the paper's and resolution: the paper's ms per
    frame (Table 1 / 120 frames) divided by ours, per stage and per method."""
    frames = PAPER_TABLE1["frames"]
    out = []
    for run in runs:
        paper = PAPER_SEQUENCE.get(run.sequence)
        if paper is None:
            continue
        sec = PAPER_TABLE1["seconds"][paper]
        ours = run.methods
        speedup: dict[str, float] = {}
        flame_sec = PAPER_TABLE1["seconds"]["grace_flame"]
        tsp = ours.get("tsp")
        if tsp is not None:
            st = tsp.stages_ms
            paper_total = sum(flame_sec[k] for k in ("tsp_flow", "tsp_superpixels",
                                                     "tsp_sampling"))
            sampling = st["mapping"] + st["merge_split"] + st["lights"]
            speedup["tsp"] = paper_total * 1e3 / frames / tsp.ms_median
            speedup["tsp_flow"] = flame_sec["tsp_flow"] * 1e3 / frames / st["flow"]
            speedup["tsp_superpixels"] = (flame_sec["tsp_superpixels"] * 1e3 / frames
                                          / st["superpixels"])
            speedup["tsp_sampling"] = flame_sec["tsp_sampling"] * 1e3 / frames / sampling
        for m in sec:  # the methods the paper timed
            if m in ours and ours[m].ms_median > 0:
                speedup[m] = sec[m] * 1e3 / frames / ours[m].ms_median
        out.append(PaperRatio(run.sequence, paper, run.resolution, speedup))
    return out


def method_ratios(runs: list[Run]) -> list[MethodRatio]:
    """``tsp``'s ms per frame over each baseline's, per sequence and resolution, next to the
    paper's (grace_flame: its tsp pipeline over each baseline's)."""
    sec = PAPER_TABLE1["seconds"]["grace_flame"]
    paper_tsp = sec["tsp_flow"] + sec["tsp_superpixels"] + sec["tsp_sampling"]
    out = []
    for run in runs:
        ours = run.methods
        if "tsp" not in ours:
            continue
        row = MethodRatio(run.sequence, run.resolution, {}, {})
        for m, r in ours.items():
            if m not in ("tsp", VARIANT) and r.ms_median > 0:
                row.tsp_over[m] = ours["tsp"].ms_median / r.ms_median
                if m in sec:
                    row.paper_tsp_over[m] = paper_tsp / sec[m]
        out.append(row)
    return out


def summarize(runs: list[Run], memory: list[MemoryRun]) -> Summary:
    """Growth exponents and the targets: tsp at 512x256 (issue 6), at 1024x512 and 2048x1024,
    against q2-tree on the same frames, its growth above 512x256, its first frame and its
    memory at 1024x512 and 2048x1024 (issue 12)."""
    growth: dict[str, Growth] = {}
    for m in ONLINE + OFFLINE:
        per_seq, local, above = {}, [], {}
        for s in sorted({r.sequence for r in runs}):
            rows = sorted((r for r in runs if r.sequence == s and m in r.methods),
                          key=lambda r: r.pixels)
            px = [r.pixels for r in rows]
            ms = [r.methods[m].ms_median for r in rows]
            e = growth_exponent(px, ms)
            if e is not None:
                per_seq[s] = e
                local.append([growth_exponent(px[i:i + 2], ms[i:i + 2])
                              for i in range(len(px) - 1)])
            big = [i for i, p in enumerate(px) if p >= 512 * 256]
            e = growth_exponent([px[i] for i in big], [ms[i] for i in big])
            if e is not None:
                above[s] = e
        if per_seq:
            growth[m] = Growth(
                per_sequence=per_seq, median=float(np.median(list(per_seq.values()))),
                # between consecutive resolutions, the median over the sequences
                local=[float(np.median(c)) for c in zip(*local, strict=True)],
                # fit over 512x256 and above, the median over the sequences
                above_512x256=float(np.median(list(above.values()))) if above else None)

    tsps = [(r, r.methods["tsp"]) for r in runs if "tsp" in r.methods]

    def tsp_at(wh):
        return [t.ms_median for r, t in tsps if tuple(r.resolution) == wh]

    def peak(wh):
        return [m.peak_rss_mib for m in memory
                if m.method == "tsp" and tuple(m.resolution) == wh]

    at512, mem1024, mem2048 = tsp_at((512, 256)), peak((1024, 512)), peak((2048, 1024))
    over = [t.over["q2tree"] for _, t in tsps if (t.over or {}).get("q2tree")]
    first = [t.ms_first / t.ms_median for r, t in tsps
             if t.ms_median > 0 and r.pixels >= 512 * 256]
    g_tsp = growth.get("tsp")
    above = g_tsp.above_512x256 if g_tsp else None
    targets = {
        "tsp_ms_512x256": max(at512) if at512 else None,
        "tsp_ms_512x256_met": (max(at512) <= TARGET_MS) if at512 else None,
        "tsp_growth_exponent": g_tsp.median if g_tsp else None,
        "tsp_growth_met": (g_tsp.median <= 1.0) if g_tsp else None,
        "tsp_peak_mib_1024x512": max(mem1024) if mem1024 else None,
        "tsp_peak_mib_1024x512_met": (max(mem1024) < TARGET_MIB) if mem1024 else None,
    }
    for wh, limit in TARGET_MS_AT.items():
        ms = tsp_at(wh)
        key = f"tsp_ms_{wh[0]}x{wh[1]}"
        targets[key] = max(ms) if ms else None
        targets[key + "_met"] = (max(ms) <= limit) if ms else None
    targets.update({
        "tsp_over_q2tree_max": max(over) if over else None,
        "tsp_over_q2tree_met": (max(over) <= TARGET_OVER_Q2TREE) if over else None,
        "tsp_growth_above_512x256": above,
        "tsp_growth_above_512x256_met": (above <= 1.0) if above is not None else None,
        "tsp_first_over_steady_max": max(first) if first else None,
        "tsp_first_over_steady_met": (max(first) <= TARGET_FIRST_OVER_STEADY) if first
        else None,
        "tsp_peak_mib_2048x1024": max(mem2048) if mem2048 else None,
        "tsp_peak_mib_2048x1024_met": (max(mem2048) <= TARGET_MIB_2048) if mem2048 else None,
    })
    return Summary(growth, targets)


# -- report ------------------------------------------------------------------------------------


def _res(wh) -> str:
    return f"{wh[0]}x{wh[1]}"


def format_table(result: BenchResult) -> str:
    """A plain-text report of a benchmark result."""
    lines = []
    baselines = [m for m in ONLINE + OFFLINE if m != "tsp"]
    for s in result.config.sequences:
        lines.append(f"\n{s}: ms per frame (median, wall clock; tsp per stage)")
        head = (["res", "reduce", "flow", "superpx", "mapping", "merge", "lights", "other", "tsp",
                 "tsp cpu", "tsp 1st", "lights#"] + baselines)
        lines.append(" ".join(f"{h:>9s}" for h in head))
        for r in (r for r in result.runs if r.sequence == s):
            t = r.methods["tsp"]
            vals = [t.stages_ms[k] for k in (*STAGES, "other")] + [
                t.ms_median, t.cpu_ms_median, t.ms_first, t.lights_median]
            vals += [r.methods[m].ms_median if m in r.methods else float("nan")
                     for m in baselines]
            lines.append(f"{_res(r.resolution):>9s} " + " ".join(f"{v:9.1f}" for v in vals))
    lines.append("\nspeed-up over the paper's Table 1 (its ms per frame / ours)")
    for row in result.paper_ratios:
        items = ", ".join(f"{k} {v:,.0f}x" for k, v in row.speedup.items())
        lines.append(f"  {row.sequence:6s} {_res(row.resolution):>9s}: {items}")
    lines.append("\ntsp's time over each baseline's (ours; the paper's in brackets)")
    for row in result.method_ratios:
        items = ", ".join(
            f"{m} {v:.2f}" + (f" [{row.paper_tsp_over[m]:.0f}]" if m in row.paper_tsp_over
                              else "")
            for m, v in row.tsp_over.items())
        lines.append(f"  {row.sequence:6s} {_res(row.resolution):>9s}: {items}")
    if result.memory:
        lines.append("\npeak memory (MiB, resident; above the warmed-up process in brackets)")
        for m in result.memory:
            lines.append(f"  {m.method:9s} {m.sequence:6s} {_res(m.resolution):>9s}: "
                         f"{m.peak_rss_mib:7.0f} [{m.delta_rss_mib:6.0f}]")
    same = [r for r in result.runs if r.methods["tsp"].over]
    if same:
        lines.append("\ntsp's time over each online baseline's on the same frames (median of "
                     "per-frame ratios, wall clock; CPU time in brackets)")
        for r in same:
            t = r.methods["tsp"]
            items = ", ".join(f"{m} {v:.2f} [{t.cpu_over[m]:.2f}]"
                              for m, v in t.over.items() if v is not None)
            lines.append(f"  {r.sequence:6s} {_res(r.resolution):>9s}: {items}; first frame "
                         f"{t.ms_first / t.ms_median:.1f}x a steady one")
    if result.config.tsp_variant is not None:
        params = ",".join(f"{k}={v}" for k, v in result.config.tsp_variant.items())
        lines.append(f"\ntsp-variant ({params}) against tsp on the same frames: ms per frame, "
                     "lights, and its time over tsp's (median of per-frame ratios, wall "
                     "clock; CPU time in brackets)")
        for r in (r for r in result.runs if VARIANT in r.methods):
            v, t = r.methods[VARIANT], r.methods["tsp"]
            lines.append(f"  {r.sequence:6s} {_res(r.resolution):>9s}: {v.ms_median:.1f} ms "
                         f"(tsp {t.ms_median:.1f}), {v.lights_median:.0f} lights (tsp "
                         f"{t.lights_median:.0f}), over tsp {v.over['tsp']:.3f} "
                         f"[{v.cpu_over['tsp']:.3f}]")
    g = result.summary.growth
    lines.append("\ngrowth exponent of ms per frame against pixels (1 = linear; between "
                 "consecutive resolutions in brackets): "
                 + ", ".join(f"{m} {v.median:.2f} ["
                             + " ".join(f"{x:.2f}" for x in v.local) + "]"
                             for m, v in g.items()))
    if result.render:
        r = result.render
        lines.append(f"\nrender {r.scene} {_res(r.film)}, "
                     f"{r.lights_median} lights: manylights "
                     f"{r.manylights.render_ms_median:.1f} ms "
                     f"({r.manylights.rays_per_pixel} shadow rays/px), envmap direct "
                     f"{r.envmap.render_ms_median:.1f} ms ({r.envmap.spp} spp, "
                     f"{r.envmap.rays_per_pixel} rays/px)")
    if result.flow_rows_change:
        from ..tsp.flow import FLOW_ROWS

        lines.append(f"\nflow_rows={FLOW_ROWS} (default) against None (the flow before it): "
                     "strata agreement, ids kept (plain/power), lights, flow ms")
        for r in result.flow_rows_change:
            b, a = r.before, r.after
            lines.append(
                f"  {r.sequence:6s} {_res(r.resolution)}: agree "
                f"{r.agreement:.3f} (frame to frame {r.agreement_frame_to_frame:.3f}); "
                f"ids {b.ids_kept:.3f}/{b.ids_kept_power:.3f} -> "
                f"{a.ids_kept:.3f}/{a.ids_kept_power:.3f}; lights "
                f"{b.lights_median:.0f} -> {a.lights_median:.0f}; flow "
                f"{b.flow_ms_median:.1f} -> {a.flow_ms_median:.1f} ms")
    tg = result.summary.targets
    lines.append("\ntargets: " + ", ".join(f"{k} = {_fmt(v)}" for k, v in tg.items()))
    return "\n".join(lines)


def _fmt(v) -> str:
    return f"{v:.2f}" if isinstance(v, float) else str(v)


def chart_svg(result: BenchResult, width: int = 640, height: int = 420) -> str:
    """An SVG chart of ms per frame against pixels (log-log), one line per method (median
    over the sequences), with the 33 ms real-time line."""
    colours = {m: info(m).colour for m in ONLINE + OFFLINE}
    res = sorted({tuple(r.resolution) for r in result.runs}, key=lambda r: r[0] * r[1])
    series = {}
    for m in colours:
        pts = []
        for wh in res:
            v = [r.methods[m].ms_median for r in result.runs
                 if tuple(r.resolution) == wh and m in r.methods]
            if v:
                pts.append((wh[0] * wh[1], float(np.median(v))))
        if pts:
            series[m] = pts
    xs = [p for pts in series.values() for p, _ in pts]
    ys = [v for pts in series.values() for _, v in pts] + [TARGET_MS]
    lx0, lx1 = math.log10(min(xs)) - 0.1, math.log10(max(xs)) + 0.1
    ly0, ly1 = math.floor(math.log10(max(min(ys), 1e-3))), math.ceil(math.log10(max(ys)))
    left, right, top, bottom = 70, 130, 30, 50

    def px(x: float) -> float:
        return left + (math.log10(x) - lx0) / (lx1 - lx0) * (width - left - right)

    def py(y: float) -> float:
        return height - bottom - (math.log10(y) - ly0) / (ly1 - ly0) * (height - top - bottom)

    out = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{width}" height="{height}" '
           f'font-family="sans-serif" font-size="12">',
           f'<rect width="{width}" height="{height}" fill="white"/>',
           f'<text x="{left}" y="18" font-size="14">ms per frame against resolution '
           f'(median over {", ".join(result.config.sequences)})</text>']
    for e in range(ly0, ly1 + 1):
        y = py(10.0**e)
        out.append(f'<line x1="{left}" x2="{width - right}" y1="{y:.1f}" y2="{y:.1f}" '
                   f'stroke="#ddd"/><text x="{left - 8}" y="{y + 4:.1f}" '
                   f'text-anchor="end">{10.0**e:g}</text>')
    for wh in res:
        x = px(wh[0] * wh[1])
        out.append(f'<line x1="{x:.1f}" x2="{x:.1f}" y1="{top}" y2="{height - bottom}" '
                   f'stroke="#eee"/><text x="{x:.1f}" y="{height - bottom + 16}" '
                   f'text-anchor="middle">{wh[0]}x{wh[1]}</text>')
    y = py(TARGET_MS)
    out.append(f'<line x1="{left}" x2="{width - right}" y1="{y:.1f}" y2="{y:.1f}" '
               f'stroke="#555" stroke-dasharray="5,4"/><text x="{left + 6}" '
               f'y="{y - 5:.1f}" fill="#555">{TARGET_MS:g} ms: 30 frames a second</text>')
    for i, (m, pts) in enumerate(series.items()):
        path = " ".join(f"{px(x):.1f},{py(v):.1f}" for x, v in pts)
        out.append(f'<polyline fill="none" stroke="{colours[m]}" stroke-width="2" '
                   f'points="{path}"/>')
        out += [f'<circle cx="{px(x):.1f}" cy="{py(v):.1f}" r="3" fill="{colours[m]}"/>'
                for x, v in pts]
        ly = top + 20 + 18 * i
        out.append(f'<line x1="{width - right + 6}" x2="{width - right + 26}" y1="{ly}" '
                   f'y2="{ly}" stroke="{colours[m]}" stroke-width="2"/>'
                   f'<text x="{width - right + 30}" y="{ly + 4}">{m}</text>')
    out.append(f'<text x="{(left + width - right) / 2:.0f}" y="{height - 12}" '
               f'text-anchor="middle">frame resolution (pixels, log)</text>')
    out.append(f'<text x="16" y="{(top + height - bottom) / 2:.0f}" text-anchor="middle" '
               f'transform="rotate(-90 16 {(top + height - bottom) / 2:.0f})">'
               f'ms per frame (log)</text></svg>')
    return "\n".join(out) + "\n"


# -- driver ------------------------------------------------------------------------------------


def machine() -> dict:
    """What the numbers were measured on."""
    import cv2
    import numba

    model = platform.processor()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {"cpu": model, "cpus": os.cpu_count(), "python": platform.python_version(),
            "numpy": np.__version__, "numba": numba.__version__, "opencv": cv2.__version__,
            "platform": platform.platform()}


def run_bench(resolutions=RESOLUTIONS, sequences=SEQUENCES, n_frames: int = 30,
              methods=ONLINE + OFFLINE, memory=ONLINE + OFFLINE, render: dict | None = None,
              flow_rows: dict | None = None, progress=None,
              timeout: float = 1800.0, tsp_variant: dict | None = None) -> BenchResult:
    """Run the benchmark; returns the result that ``bench`` saves as JSON (:func:`to_plain`).

    Parameters
    ----------
    resolutions, sequences
        What to time: every sequence at every resolution.
    n_frames
        Frames per sequence (the first is reported apart).
    methods
        Method names (``tsp`` included).
    memory
        The methods whose peak memory to measure, one fresh process per method, sequence and
        resolution (3 frames each; the baselines with ``tsp``'s median light count).
    render
        Keyword arguments of :func:`render_times` (``sequence``, ``env_resolution``, ``film``,
        ``n_frames``, ``scene``), or None to skip the render part.
    flow_rows
        Keyword arguments of :func:`flow_rows_change` (``sequences``, ``resolution``,
        ``frames``), or None to skip measuring what ``flow_rows`` changes.
    progress
        Called with a line of text as each measurement ends.
    timeout
        Seconds each worker process may take.
    tsp_variant
        Optional ``tsp`` parameters: ``tsp`` with them is timed in the same loop as the
        others (:func:`time_methods`), as the method ``tsp-variant`` (no memory run).
    """
    methods = list(methods)
    if "tsp" not in methods:
        raise ValueError("methods: tsp is needed (the baselines take its light count)")
    runs: list[Run] = []
    mem: list[MemoryRun] = []
    with tempfile.TemporaryDirectory(prefix="mi_tspenv_bench_") as tmp:
        for s in sequences:
            for wh in resolutions:
                frames = _frames(s, wh, n_frames)
                path = Path(tmp) / f"{s}_{wh[0]}.npy"
                np.save(path, frames)
                res = {m: MethodTime.from_dict(v) for m, v in _run_worker(
                    {"kind": "time", "frames_file": str(path), "methods": methods,
                     "tsp_variant": tsp_variant}, timeout).items()}
                runs.append(Run(s, list(wh), wh[0] * wh[1], int(frames.shape[0]), res))
                if progress:
                    progress(f"{s} {_res(wh)}: tsp {res['tsp'].ms_median:.1f} ms/frame"
                             + (f", tsp-variant / tsp {res[VARIANT].cpu_over['tsp']:.3f} (CPU)"
                                if VARIANT in res else ""))
                np.save(path, frames[:3])
                for m in (m for m in memory if m in methods):
                    n = None if m == "tsp" else max(1, int(res["tsp"].lights_median))
                    r = PeakMemory(**_run_worker({"kind": "memory", "frames_file": str(path),
                                                  "methods": [m], "n_lights": n}, timeout))
                    mem.append(MemoryRun(s, list(wh), m, r.peak_rss_mib, r.delta_rss_mib))
                path.unlink()
    created, host = time.strftime("%Y-%m-%dT%H:%M:%S%z"), machine()
    render_result = None
    if render is not None:
        job = {"kind": "render", **render, "scene": str(render["scene"])}
        render_result = RenderTimes.from_dict(_run_worker(job, timeout))
        if progress:
            progress("render done")
    flow = None
    if flow_rows is not None:
        job = {"kind": "flow_rows", **flow_rows}
        flow = [FlowRowsChange.from_dict(r) for r in _run_worker(job, timeout)]
        if progress:
            progress("flow_rows change measured")
    return BenchResult(
        version=1, created=created, machine=host,
        config=BenchConfig([list(r) for r in resolutions], list(sequences), n_frames, methods,
                           tsp_variant),
        paper_table1=PAPER_TABLE1, runs=runs, memory=mem, render=render_result,
        flow_rows_change=flow, paper_ratios=paper_ratios(runs),
        method_ratios=method_ratios(runs), summary=summarize(runs, mem))


if __name__ == "__main__":  # a worker: python -m mi_tspenv.studies.bench JOB_JSON
    print(json.dumps(to_plain(worker(json.loads(sys.argv[1])))))
