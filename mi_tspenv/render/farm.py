"""Rendering a sequence on a Dask cluster: the sample pass once, then the frames as tasks.

:func:`render_farm` first runs the sample pass (:func:`mi_tspenv.sample_pass.sample_pass`) in
the calling process, so the light-set store holds every frame to render (frames already stored
cost nothing; with the store's key manifest the frames before the first are not even read), then
submits the frames not yet complete in ``cfg.out`` to a Dask ``distributed`` cluster: a
:class:`~distributed.LocalCluster` of ``workers`` processes on this machine, or an existing
scheduler (``scheduler="tcp://host:8786"``, e.g. one that `dask-jobqueue
<https://jobqueue.dask.org>`_ started on Slurm or PBS).

A task (:func:`render_farm_frames`) is a run of consecutive frames (:func:`runs_of`: long runs
first, single frames at the end, so scheduler round trips are few and no worker waits long for
the last frames of another). Each frame (:func:`render_farm_frame`) is rendered with
:func:`~mi_tspenv.render.loop.render_frame`, the frame renderer of the serial loop, on a session
each worker process opens once per configuration (scene loaded, kernels compiled: a
module-level cache); it only reads light sets from the store (a frame missing there is an
error, not a silent re-sampling), writes the frame's EXR, PNG and JSON atomically, the JSON last,
and returns only that JSON (no image goes back to the caller). Frames are idempotent, so a
worker killed mid-frame loses nothing: the scheduler runs its task again elsewhere, which skips
the frames already complete; the killed worker's temporary file is removed at the end
(:meth:`~mi_tspenv.runfolder.RunFolder.clean_litter`). The images are bit-identical to a serial
render (:func:`~mi_tspenv.render.loop.render_sequence`) of the same configuration. Progress
counts frames across all workers, as tasks return them and, inside a running task, as their JSON
appears in the output folder.

Dask is an optional dependency (``pip install 'mi-tspenv[farm]'``); it is imported only here.
"""

from __future__ import annotations

import json
import logging
import os
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import asdict, dataclass
from pathlib import Path

from .loop import (
    RenderConfig,
    RenderSession,
    open_session,
    plan,
    render_frame,
    write_sequence_mp4,
)
from .outputs import write_frame


@dataclass
class FarmConfig:
    """Where the frames are rendered.

    Attributes
    ----------
    workers
        Worker processes of a local cluster on this machine (one frame at a time each).
    scheduler
        Address of an existing Dask scheduler (instead of ``workers``).
    threads_per_worker
        Dr.Jit threads of each worker; None: the cores divided among the local workers, or
        Dr.Jit's default on an existing scheduler.
    """

    workers: int | None = None
    scheduler: str | None = None
    threads_per_worker: int | None = None

    def check(self) -> None:
        """Raise ValueError naming the flag on a bad combination."""
        if (self.workers is None) == (self.scheduler is None):
            raise ValueError("workers: give either a worker count or a scheduler address")
        if self.workers is not None and int(self.workers) < 1:
            raise ValueError(f"workers: must be >= 1, got {self.workers}")
        if self.threads_per_worker is not None and int(self.threads_per_worker) < 1:
            raise ValueError(f"threads-per-worker: must be >= 1, got {self.threads_per_worker}")

    def threads(self) -> int | None:
        """Dr.Jit threads per worker."""
        if self.threads_per_worker is not None:
            return int(self.threads_per_worker)
        if self.workers is not None:
            return max(1, (os.cpu_count() or 1) // int(self.workers))
        return None


#: Seconds between two looks at the output folder for frames finished inside running tasks.
PROGRESS_POLL_S = 0.5
#: The most frames a task renders (:func:`runs_of`).
LONGEST_RUN = 16


class FrameNotStored(RuntimeError):
    """A farm task found no light set for its frame in the store."""


@contextmanager
def farm_client(farm: FarmConfig) -> Iterator[object]:
    """A ``distributed.Client`` for ``farm``: a local cluster it starts and stops, or a
    connection to an existing scheduler."""
    from distributed import Client, LocalCluster

    farm.check()
    if farm.scheduler is not None:
        with Client(farm.scheduler) as client:
            yield client
        return
    with LocalCluster(n_workers=int(farm.workers), threads_per_worker=1, processes=True,
                      host="127.0.0.1",
                      dashboard_address=":0", silence_logs=logging.ERROR) as cluster, \
            Client(cluster) as client:
        yield client


def fill_store(cfg: RenderConfig, p: dict, progress=None):
    """Run the sample pass for the frames ``p`` renders (see :func:`plan`: with the store's key
    manifest, frames before the first are not read while their files are unchanged); returns its
    :class:`~mi_tspenv.sample_pass.SampleResult` (None for ``envmap``, which has no light set).

    Raises
    ------
    ValueError
        With ``cache_dir`` ``none``: shards share light sets only through a store.
    """
    from ..sample_pass import SampleConfig, sample_pass
    from ..store import default_store_dir
    from .emitter import resolve_spec
    from .options import parse_params, parse_resolution

    if p["method"] == "envmap":
        return None
    props = p["props"]
    store = default_store_dir() if cfg.cache_dir is None else cfg.cache_dir
    if store is None or str(store).lower() == "none":
        raise ValueError("cache-dir: farm rendering reads light sets from a store; 'none' has "
                         "none")
    scfg = SampleConfig(
        sequence=resolve_spec(props["filename"]),
        method=p["method"],
        params=parse_params(props.get("params", "")),
        n_lights=int(props.get("n_lights", "0") or 0) or None,
        env_resolution=parse_resolution(props.get("resolution", "")),
        n_frames=int(props.get("n_frames", "0") or 0) or None,
        store=str(store),
        start=p["frames"][0],
        stop=p["frames"][-1] + 1,
    )
    return sample_pass(scfg, progress=progress)


#: The sessions of this (worker) process, by configuration: a worker loads a scene once.
_SESSIONS: dict[str, RenderSession] = {}


def _config_key(cfg: RenderConfig) -> str:
    return json.dumps(asdict(cfg), sort_keys=True, default=str)


def worker_session(cfg: RenderConfig, threads: int | None = None) -> RenderSession:
    """This process's session for ``cfg``, loading the scene the first time (only the latest
    configuration's scene is kept)."""
    key = _config_key(cfg)
    session = _SESSIONS.get(key)
    if session is None:
        import drjit as dr

        import mi_tspenv

        if cfg.variant:
            mi_tspenv.set_variant(cfg.variant)
        if threads:
            dr.set_thread_count(int(threads))
        _SESSIONS.clear()
        session = _SESSIONS[key] = open_session(cfg)
    return session


def render_farm_frame(cfg: RenderConfig, t: int, threads: int | None = None) -> dict:
    """Frame ``t`` on a worker: render it from the store and write its files (idempotent).

    Returns
    -------
    dict
        The frame's JSON, plus ``task_ms`` (time spent on the frame), ``pid`` (the worker
        process) and ``skipped`` (True when the frame was already complete); for a rendered
        frame also ``start`` and ``end`` (``time.time()``) and ``phases`` (ms: ``session``
        looked up, ``key``: the frame read and digested and the folder checked, ``read``: the
        light set read from the store, ``render``, ``write``: EXR, PNG and JSON).

    Raises
    ------
    FrameNotStored
        When the store has no light set for frame ``t``.
    """
    with _FRAME_LOCK:  # one scene per process: a worker with several threads renders in turn
        return _render_farm_frame(cfg, t, threads)


#: Held while a frame is rendered: the session's scene and emitter hold one frame at a time.
_FRAME_LOCK = threading.Lock()


def _render_farm_frame(cfg: RenderConfig, t: int, threads: int | None) -> dict:
    from ..lightstore import stored_lights

    start, tic = time.time(), time.perf_counter()
    phases = {}
    session = worker_session(cfg, threads)
    folder = session.folder
    phases["session_ms"], tic = _lap(tic)
    key = session.key(t)
    complete = folder.done(t, key)
    phases["key_ms"], tic = _lap(tic)
    if complete:
        info = json.loads(folder.marker(t).read_text())
        return {**info, "skipped": True, "task_ms": 0.0, "pid": os.getpid()}
    lights = None
    if session.env is not None:
        lights = stored_lights(session.env.lights, t)
        if lights is None:
            raise FrameNotStored(f"frame {t}: no light set in the store "
                                 f"{session.env.cache_dir} (run the sample pass first)")
    phases["read_ms"], tic = _lap(tic)
    image, info = render_frame(session, t, lights)
    phases["render_ms"], tic = _lap(tic)
    info = write_frame(folder.path, t, image, info, cfg.exposure, cfg.tonemap)
    phases["write_ms"], tic = _lap(tic)
    end = time.time()
    return {**info, "skipped": False, "task_ms": (end - start) * 1e3, "pid": os.getpid(),
            "start": start, "end": end, "phases": phases}


def _lap(tic: float) -> tuple[float, float]:
    now = time.perf_counter()
    return (now - tic) * 1e3, now


def render_farm_frames(cfg: RenderConfig, frames: list[int], threads: int | None = None
                       ) -> list[dict]:
    """The task of a run of frames: :func:`render_farm_frame` for each, in order.

    Each frame's files are complete when the next one starts, so a worker killed in the middle
    of a run loses only the frame in flight: the scheduler runs the task again elsewhere and it
    skips the frames already written.
    """
    return [render_farm_frame(cfg, t, threads) for t in frames]


def runs_of(frames: list[int], workers: int, longest: int | None = None) -> list[list[int]]:
    """Split ``frames`` into the runs submitted as tasks, longest first ("guided" scheduling).

    Each run takes ``ceil(left / (2 * workers))`` of the frames left, at most ``longest``
    (default :data:`LONGEST_RUN`: workers that join later, as dask-jobqueue's do, still find
    work), so the first tasks are long (few scheduler round trips per frame) and the last ones
    single frames (no worker waits at the end for more than about one frame of another's).
    """
    longest = LONGEST_RUN if longest is None else max(1, int(longest))
    out, i, n = [], 0, len(frames)
    while i < n:
        size = min(longest, max(1, -(-(n - i) // (2 * max(1, int(workers))))))
        out.append(frames[i:i + size])
        i += size
    return out


def _warm(cfg: RenderConfig, threads: int | None) -> float:
    """Load the session on a worker and render its first frame (discarded, nothing written):
    the scene loaded and the kernels compiled. Returns the milliseconds it took."""
    tic = time.perf_counter()
    with _FRAME_LOCK:
        session = worker_session(cfg, threads)
        render_frame(session, session.plan["frames"][0])
    return (time.perf_counter() - tic) * 1e3


def render_farm(cfg: RenderConfig, farm: FarmConfig | None = None,
                progress: Callable[[int, int, dict | None], None] | None = None,
                client=None, sample_progress=None, warm: bool = False) -> dict:
    """Render the frames of ``cfg`` into ``cfg.out`` on a Dask cluster.

    Parameters
    ----------
    cfg
        The configuration (as for :func:`~mi_tspenv.render.loop.render_sequence`).
    farm
        The cluster to start or join (ignored when ``client`` is given, except its
        ``threads_per_worker``).
    progress
        ``progress(done, total, info)``: once at the start with 0, then per frame as workers
        finish them (``info`` None for frames already complete).
    client
        An existing ``distributed.Client`` to use.
    sample_progress
        Progress of the sample pass that runs first.
    warm
        Load the scene and render one frame (discarded) on every worker before the frames are
        submitted, so the render phase's time, ``render_s``, holds no scene loading or kernel
        compilation.

    Returns
    -------
    dict
        ``out``, ``rendered``, ``skipped``, ``frames``, ``wall_s``, ``mp4``, ``sample`` (the
        sample pass's result as a dict, or None), ``render_s`` (from the first submission to
        the last frame), ``task_ms`` (per rendered frame, in frame order), ``workers`` (pids),
        ``warm_ms``, ``tasks`` (per rendered frame: ``frame``, ``pid``, ``start`` and ``end``
        as ``time.time()``, ``phases`` in ms), ``submitted`` (``time.time()`` of the first
        submission) and ``tasks_submitted`` (the runs of frames, see :func:`runs_of`).

    Raises
    ------
    FileNotFoundError, ValueError
        On bad input, :class:`~mi_tspenv.render.loop.RunMismatch`, or :class:`FrameNotStored`.
    """
    wall0 = time.perf_counter()
    farm = farm or FarmConfig(workers=1)
    p = plan(cfg)
    sampled = fill_store(cfg, p, sample_progress)
    session = open_session(cfg, p)  # checks the folder and records the run as a serial run does
    try:
        complete = session.done()
        session.folder.open()
    finally:
        session.close()
    folder, frames = session.folder, p["frames"]
    del session
    todo = [t for t in frames if t not in complete]
    total, done = len(frames), len(frames) - len(todo)
    if progress is not None:
        progress(0, total, None)
        for i in range(done):
            progress(i + 1, total, None)
    with _client_for(client, farm) as c:
        threads = farm.threads() if client is None or farm.threads_per_worker else None
        warm_ms = c.run(_warm, cfg, threads) if warm else {}
        infos, submitted, finished, n_tasks = _run_tasks(c, cfg, todo, threads, progress, done,
                                                         total)
    folder.clean_litter()  # what workers killed mid-write during the run left
    rendered = [i for i in infos if not i["skipped"]]
    return {"out": str(folder.path), "rendered": len(rendered), "skipped": total - len(rendered),
            "frames": total, "wall_s": time.perf_counter() - wall0,
            "mp4": write_sequence_mp4(cfg, frames),
            "sample": asdict(sampled) if sampled is not None else None,
            "render_s": finished - submitted,
            "task_ms": [i["task_ms"] for i in sorted(rendered, key=lambda i: i["frame"])],
            "workers": sorted({i["pid"] for i in infos}), "warm_ms": warm_ms,
            "tasks": [{k: i[k] for k in ("frame", "pid", "start", "end", "phases")}
                      for i in sorted(rendered, key=lambda i: i["frame"])],
            "submitted": submitted, "tasks_submitted": n_tasks}


@contextmanager
def _client_for(client, farm: FarmConfig) -> Iterator[object]:
    if client is not None:
        yield client
        return
    with farm_client(farm) as c:
        yield c


def _run_tasks(client, cfg: RenderConfig, todo: list[int], threads: int | None, progress,
               done: int, total: int) -> tuple[list[dict], float, float, int]:
    """Submit the runs of ``todo`` (:func:`runs_of`, sized for the workers connected now);
    returns the frames' infos, the times (``time.time()``) of the first submission and of the
    last result, and the number of tasks.

    Progress is counted per frame: a frame is done when its task returned it or, while its
    run is still going, when its JSON marker appeared in the output folder.
    """
    from distributed import as_completed

    workers = max(1, len(client.scheduler_info().get("workers", {})))
    tag = f"{os.getpid()}-{id(cfg)}-{time.time_ns()}"
    submitted = time.time()
    futures = {client.submit(render_farm_frames, cfg, run, threads, pure=False,
                             key=f"frames-{run[0]:05d}-{run[-1]:05d}-{tag}"): run
               for run in runs_of(todo, workers)}
    counter = _Counter(progress, done, total)
    watch = threading.Thread(target=counter.watch, args=(Path(cfg.out), todo), daemon=True)
    watch.start()
    infos: list[dict] = []
    try:
        for fut in as_completed(futures):
            for info in fut.result():
                infos.append(info)
                counter.count(info["frame"], None if info["skipped"] else info)
    finally:
        counter.stop.set()
        watch.join()
    return infos, submitted, time.time(), len(futures)


class _Counter:
    """Frames done, counted once each, from task results and (while tasks run) from the JSON
    markers appearing in the output folder."""

    def __init__(self, progress, done: int, total: int) -> None:
        self.progress, self.done, self.total = progress, done, total
        self.seen: set[int] = set()
        self.lock = threading.Lock()
        self.stop = threading.Event()

    def count(self, t: int, info: dict | None) -> None:
        with self.lock:
            if t in self.seen:
                return
            self.seen.add(t)
            self.done += 1
            if self.progress is not None:
                self.progress(self.done, self.total, info)

    def watch(self, out: Path, frames: list[int]) -> None:
        """Count the frames whose marker appeared, every :data:`PROGRESS_POLL_S` seconds (one
        listing of the folder each time)."""
        while not self.stop.wait(PROGRESS_POLL_S):
            try:
                names = {e.name for e in os.scandir(out)}
            except OSError:
                continue
            for t in frames:
                name = f"frame_{t:04d}.json"
                if t not in self.seen and name in names:
                    info = _marker_info(out / name)
                    if info is not None:
                        self.count(t, info)


def _marker_info(path: Path) -> dict | None:
    """The JSON of a frame written meanwhile, or None."""
    try:
        info = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    return info if isinstance(info, dict) else None
