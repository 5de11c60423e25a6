"""Speed of the Dask render farm (issue 16): 2 workers against 1, and the cost of scheduling.

One call of :func:`farm_benchmark` samples the sequence once into a fresh store, then renders the
same frames with a local cluster of each worker count in turn (alternating the order over the
repeats, so a change of load on the machine hits both alike), and once serially in this process
(the reference). Every worker has ``threads_per_worker`` Dr.Jit threads (1: one core each) and is
warmed before the clock starts (scene loaded, one frame rendered and discarded), so a run's time
is the render phase alone: from the first task submitted to the last frame written.

Per run: frames per second, the median time inside a task's frame (render and writing the
files) and, from the start and end of every frame on every worker (one clock: a local cluster),
where the workers' time went besides rendering:

``scheduling_ms`` (the target, <= 50 ms a frame)
    Per frame, the workers' time from the first submission to their last frame that was not
    spent inside a frame: the wait for the first task, the gaps between two frames (a task's
    result sent back, the next task received and started, a worker waiting while the others
    hold the remaining tasks). ``sum over workers (last end - first submission - busy) /
    frames``.
``tail_ms``
    Per frame, the workers' time from their last frame to the end of the run (the last result
    back in the caller): the run cannot end before its slowest frame, so with ``n`` frames on
    ``w`` workers a worker waits up to about one frame at the end. Granularity, not scheduling;
    reported apart. ``scheduling_ms + tail_ms`` is all the time the workers did not render.

``round_trip_ms``: the median of 20 empty tasks submitted one after the other to the same
cluster (the scheduler's cost of one task, for scale). The tasks themselves are runs of frames
(:func:`mi_tspenv.render.farm.runs_of`). Every run's images are compared with the serial
render's, bit for bit; :func:`format_table` gives medians over the repeats.
"""

from __future__ import annotations

import statistics
import tempfile
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path

SCENE = Path(__file__).resolve().parents[2] / "scenes" / "spheres.xml"


@dataclass
class FarmRun:
    """One render of the frames."""

    workers: int  # 0: the serial reference (render_frame in this process)
    threads_per_worker: int | None
    render_s: float
    task_ms: list[float]
    identical: bool
    scheduling_ms: float = 0.0
    tail_ms: float = 0.0
    tasks: int = 0
    round_trip_ms: float | None = None
    phases_ms: dict[str, float] = field(default_factory=dict)

    @property
    def fps(self) -> float:
        """Frames per second of the render phase."""
        return len(self.task_ms) / self.render_s if self.render_s > 0 else 0.0

    @property
    def idle_ms(self) -> float:
        """Milliseconds per frame the workers spent not in a frame (scheduling and tail)."""
        n = max(1, self.workers)
        return (self.render_s * 1e3 * n - sum(self.task_ms)) / max(1, len(self.task_ms))


def timeline(tasks: list[dict], submitted: float, end: float) -> tuple[float, float]:
    """``(scheduling_ms, tail_ms)`` per frame of a farm run (see the module docstring).

    Parameters
    ----------
    tasks
        Per frame: ``pid`` (the worker), ``start`` and ``end`` (``time.time()`` seconds).
    submitted, end
        When the first task was submitted and the last result came back.
    """
    by_worker: dict[int, list[dict]] = {}
    for t in tasks:
        by_worker.setdefault(t["pid"], []).append(t)
    scheduling = tail = 0.0
    for frames in by_worker.values():
        last = max(f["end"] for f in frames)
        busy = sum(f["end"] - f["start"] for f in frames)
        scheduling += last - submitted - busy
        tail += max(0.0, end - last)
    n = max(1, len(tasks))
    return scheduling * 1e3 / n, tail * 1e3 / n


@dataclass
class FarmBench:
    """What :func:`farm_benchmark` measured."""

    sequence: str
    scene: str
    frames: int
    resolution: tuple[int, int]
    spp: int
    env_resolution: tuple[int, int]
    sample_s: float
    runs: list[FarmRun] = field(default_factory=list)

    def median_s(self, workers: int) -> float:
        """Median render time over the runs with ``workers`` workers."""
        return statistics.median(r.render_s for r in self.runs if r.workers == workers)

    def speedup(self, workers: int, base: int = 1) -> float:
        """Median speed of ``workers`` workers over that of ``base`` workers."""
        return self.median_s(base) / self.median_s(workers)

    def to_dict(self) -> dict:
        """JSON-ready, with each run's fps and overhead."""
        d = asdict(self)
        for r, run in zip(d["runs"], self.runs, strict=True):
            r.update(fps=run.fps, idle_ms=run.idle_ms)
        counts = sorted({r.workers for r in self.runs if r.workers > 0})
        d["median_render_s"] = {str(w): self.median_s(w) for w in counts}
        if 1 in counts:
            d["speedup_vs_1"] = {str(w): self.speedup(w) for w in counts}
        d["scheduling_ms_median"] = {str(w): self.median(w, "scheduling_ms") for w in counts}
        d["scheduling_ms_max"] = max((r.scheduling_ms for r in self.runs if r.workers > 0),
                                     default=None)
        d["tail_ms_median"] = {str(w): self.median(w, "tail_ms") for w in counts}
        return d

    def median(self, workers: int, name: str) -> float:
        """Median of a run attribute over the runs with ``workers`` workers."""
        return statistics.median(getattr(r, name) for r in self.runs if r.workers == workers)


def farm_benchmark(frames: int = 24, resolution: tuple[int, int] = (256, 256), spp: int = 16,
                   env_resolution: tuple[int, int] = (256, 128), sequence: str = "flame",
                   scene: str | Path = SCENE, workers: tuple[int, ...] = (1, 2),
                   threads_per_worker: int = 1, repeats: int = 1,
                   work_dir: str | Path | None = None,
                   progress: Callable[[str], None] | None = None) -> FarmBench:
    """Render ``frames`` frames with each worker count of ``workers`` (and serially).

    Parameters
    ----------
    frames, resolution, spp, env_resolution, sequence, scene
        What is rendered (a built-in sequence of ``frames`` frames).
    workers
        Worker counts of the local clusters.
    threads_per_worker
        Dr.Jit threads of each worker.
    repeats
        Runs per worker count (the order alternates between repeats).
    work_dir
        Where the store and outputs go (default: a temporary folder, removed after).
    progress
        Called with a line of text after each run.
    """
    if work_dir is None:
        with tempfile.TemporaryDirectory(prefix="mi_tspenv_farm_bench.") as tmp:
            return farm_benchmark(frames, resolution, spp, env_resolution, sequence, scene,
                                  workers, threads_per_worker, repeats, tmp, progress)
    from ..render.loop import RenderConfig

    work = Path(work_dir)
    cfg = RenderConfig(scene=str(scene), out="", sequence=sequence, n_frames=frames,
                       env_resolution=env_resolution, resolution=resolution, spp=spp,
                       seed="frame", cache_dir=str(work / "store"))
    tic = time.perf_counter()
    _sample(cfg)
    bench = FarmBench(sequence, str(scene), frames, tuple(resolution), spp,
                      tuple(env_resolution), time.perf_counter() - tic)
    ref = work / "serial"
    bench.runs.append(_serial_run(cfg, ref))
    _say(progress, bench.runs[-1])
    for rep in range(repeats):
        for n in (workers if rep % 2 == 0 else tuple(reversed(workers))):
            out = work / f"w{n}-{rep}"
            bench.runs.append(_farm_run(cfg, out, n, threads_per_worker, ref))
            _say(progress, bench.runs[-1])
    return bench


def _say(progress, run: FarmRun) -> None:
    if progress is not None:
        who = f"{run.workers} workers" if run.workers else "serial"
        progress(f"{who}: {run.render_s:.2f} s, {run.fps:.2f} frames/s, scheduling "
                 f"{run.scheduling_ms:.1f} ms/frame, tail {run.tail_ms:.1f} ms/frame, identical "
                 f"{run.identical}")


def _sample(cfg) -> None:
    from ..render.farm import fill_store
    from ..render.loop import plan

    fill_store(cfg, plan(cfg))


def _with_out(cfg, out: Path):
    from dataclasses import replace

    return replace(cfg, out=str(out))


def _serial_run(cfg, out: Path) -> FarmRun:
    """The frames rendered by one process with Dr.Jit's default threads (the reference)."""
    from ..render.loop import open_session, render_frame
    from ..render.outputs import write_frame

    cfg = _with_out(cfg, out)
    session = open_session(cfg)
    frames = session.plan["frames"]
    render_frame(session, frames[0])  # warm: the kernels traced and compiled
    task_ms = []
    tic = time.perf_counter()
    for t in frames:
        t0 = time.perf_counter()
        image, info = render_frame(session, t)
        write_frame(out, t, image, info, cfg.exposure, cfg.tonemap)
        task_ms.append((time.perf_counter() - t0) * 1e3)
    return FarmRun(0, None, time.perf_counter() - tic, task_ms, True)


def _farm_run(cfg, out: Path, n: int, threads: int, ref: Path) -> FarmRun:
    from ..render.farm import FarmConfig, farm_client, render_farm

    cfg = _with_out(cfg, out)
    farm = FarmConfig(workers=n, threads_per_worker=threads)
    with farm_client(farm) as client:
        res = render_farm(cfg, farm, client=client, warm=True)
        trip = _round_trip_ms(client)
    scheduling, tail = timeline(res["tasks"], res["submitted"],
                                res["submitted"] + res["render_s"])
    phases = {k: statistics.median(t["phases"][k] for t in res["tasks"])
              for k in res["tasks"][0]["phases"]}
    return FarmRun(n, threads, res["render_s"], res["task_ms"], _same(ref, out, cfg),
                   scheduling, tail, res["tasks_submitted"], trip, phases)


def _round_trip_ms(client, n: int = 20) -> float:
    """Median milliseconds of an empty task submitted and its result back, one at a time."""
    import os

    times = []
    for _ in range(n):
        tic = time.perf_counter()
        client.submit(os.getpid, pure=False).result()
        times.append((time.perf_counter() - tic) * 1e3)
    return statistics.median(times)


def _same(a: Path, b: Path, cfg) -> bool:
    import numpy as np

    from ..frameio import read_frame

    return all(np.array_equal(read_frame(a / f"frame_{t:04d}.exr"),
                              read_frame(b / f"frame_{t:04d}.exr"))
               for t in range(int(cfg.n_frames)))


def format_table(bench: FarmBench) -> str:
    """Markdown: the runs, where the time inside a frame went, and the targets (medians over
    the repeats)."""
    lines = [f"{bench.frames} frames of `{bench.sequence}` at {bench.resolution[0]}x"
             f"{bench.resolution[1]}, {bench.spp} spp (environment {bench.env_resolution[0]}x"
             f"{bench.env_resolution[1]}), `{Path(bench.scene).name}`; sample pass "
             f"{bench.sample_s:.1f} s", "",
             "| run | Dr.Jit threads per worker | render s | frames/s | tasks | median frame ms "
             "| scheduling ms/frame | idle tail ms/frame | empty task round trip ms "
             "| identical to serial |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for r in bench.runs:
        who = f"{r.workers} workers" if r.workers else "serial (1 process)"
        farm = r.workers > 0
        lines.append(f"| {who} | {r.threads_per_worker or 'default'} | {r.render_s:.2f} | "
                     f"{r.fps:.2f} | {r.tasks if farm else '-'} | "
                     f"{statistics.median(r.task_ms):.0f} | "
                     f"{f'{r.scheduling_ms:.1f}' if farm else '-'} | "
                     f"{f'{r.tail_ms:.1f}' if farm else '-'} | "
                     f"{f'{r.round_trip_ms:.1f}' if farm else '-'} | "
                     f"{'yes' if r.identical else 'NO'} |")
    farms = [r for r in bench.runs if r.workers > 0]
    if farms:
        names = list(farms[0].phases_ms)
        lines += ["", "Inside a frame on a worker (median ms): "
                  + ", ".join(f"{k.removesuffix('_ms')} "
                              f"{statistics.median(r.phases_ms[k] for r in farms):.1f}"
                              for k in names)]
    counts = sorted({r.workers for r in farms})
    if counts:
        lines.append("")
        for w in counts:
            if w > 1 and 1 in counts:
                lines.append(f"{w} workers / 1 worker (median render time): "
                             f"{bench.speedup(w):.2f}x (target >= 1.7x)")
        for w in counts:
            lines.append(f"{w} workers: scheduling overhead {bench.median(w, 'scheduling_ms'):.1f}"
                         f" ms/frame (median of {sum(r.workers == w for r in farms)}), idle "
                         f"tail {bench.median(w, 'tail_ms'):.1f} ms/frame")
        worst = max(r.scheduling_ms for r in farms)
        lines.append(f"worst scheduling overhead of any run: {worst:.1f} ms/frame "
                     "(target <= 50 ms)")
    return "\n".join(lines)


def run_cli(quick: bool, out: str | None, frames: int | None, repeats: int,
            progress: Callable[[str], None] | None = None) -> int:
    """``scripts/bench.py --farm``: run, print the table, write the JSON and the table (``.md``
    beside it).

    ``quick``: 8 frames at 64x64, 4 spp, into a temporary JSON unless ``out`` is given; else the
    issue's 24 frames at 256x256, 16 spp, into ``results/farm_bench.json``.
    """
    from ..fileio import atomic_write_bytes, write_json

    size = ({"frames": 8, "resolution": (64, 64), "spp": 4, "env_resolution": (64, 32)} if quick
            else {"frames": 24, "resolution": (256, 256), "spp": 16})
    if frames is not None:
        size["frames"] = frames
    bench = farm_benchmark(**size, repeats=repeats, progress=progress)
    if out:
        path = Path(out)
    elif quick:
        path = Path(tempfile.gettempdir()) / "mi_tspenv_bench" / "farm_bench.json"
    else:
        path = Path("results") / "farm_bench.json"
    table = format_table(bench)
    write_json(path, bench.to_dict())
    atomic_write_bytes(path.with_suffix(".md"), (table + "\n").encode())
    print(table)
    print(f"\nwrote {path} and {path.with_suffix('.md')}")
    return 0
