"""Rendering a sequence on a Dask cluster: the sample pass once, then every frame a task.

:func:`render_farm` first runs the sample pass (:func:`mi_tspenv.sample_pass.sample_pass`) in
the calling process, so the light-set store holds every frame to render (frames already stored
cost nothing); then it submits one task per frame not yet complete in ``cfg.out`` to a Dask
``distributed`` cluster: a :class:`~distributed.LocalCluster` of ``workers`` processes on this
machine, or an existing scheduler (``scheduler="tcp://host:8786"``, e.g. one that
`dask-jobqueue <https://jobqueue.dask.org>`_ started on Slurm or PBS).

A task (:func:`render_farm_frame`) renders its frame with
:func:`~mi_tspenv.render.loop.render_frame`, the frame renderer of the serial loop, on a scene
each worker process loads once per configuration (a module-level cache keyed by the
configuration); it only reads light sets from the store (a frame missing there is an error, not
a silent re-sampling), and writes the frame's EXR, PNG and JSON atomically, the JSON last. A
task is idempotent, so a worker killed mid-frame loses nothing: the scheduler runs its frames
again elsewhere, and a frame whose JSON exists is not rendered twice. The images are
bit-identical to a serial render (:func:`~mi_tspenv.render.loop.render_sequence`) of the same
configuration. Progress counts the frames done across all workers.

Dask is an optional dependency (``pip install 'mi-tspenv[farm]'``); it is imported only here.
"""

from __future__ import annotations

import json
import logging
import os
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import asdict, dataclass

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
    """Run the sample pass for the frames ``p`` renders (see :func:`plan`); returns its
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
    """The task of frame ``t``: render it from the store and write its files (idempotent).

    Returns
    -------
    dict
        The frame's JSON, plus ``task_ms`` (time in this task) and ``pid`` (the worker
        process); ``skipped`` True when the frame was already complete.

    Raises
    ------
    FrameNotStored
        When the store has no light set for frame ``t``.
    """
    from ..lightstore import stored_lights

    tic = time.perf_counter()
    session = worker_session(cfg, threads)
    folder = session.folder
    if folder.done(t, session.key(t)):
        info = json.loads(folder.marker(t).read_text())
        return {**info, "skipped": True, "task_ms": 0.0, "pid": os.getpid()}
    lights = None
    if session.env is not None:
        lights = stored_lights(session.env.lights, t)
        if lights is None:
            raise FrameNotStored(f"frame {t}: no light set in the store "
                                 f"{session.env.cache_dir} (run the sample pass first)")
    image, info = render_frame(session, t, lights)
    info = write_frame(folder.path, t, image, info, cfg.exposure, cfg.tonemap)
    return {**info, "skipped": False, "task_ms": (time.perf_counter() - tic) * 1e3,
            "pid": os.getpid()}


def _warm(cfg: RenderConfig, threads: int | None) -> float:
    """Load the session on a worker and render its first frame (discarded, nothing written):
    the scene loaded and the kernels compiled. Returns the milliseconds it took."""
    tic = time.perf_counter()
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
        the last frame), ``task_ms`` (per rendered frame, in frame order), ``workers`` (pids)
        and ``warm_ms``.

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
    out, frames = session.folder.path, p["frames"]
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
        infos, render_s = _run_tasks(c, cfg, todo, threads, progress, done, total)
    rendered = [i for i in infos if not i["skipped"]]
    return {"out": str(out), "rendered": len(rendered), "skipped": total - len(rendered),
            "frames": total, "wall_s": time.perf_counter() - wall0,
            "mp4": write_sequence_mp4(cfg, frames),
            "sample": asdict(sampled) if sampled is not None else None,
            "render_s": render_s,
            "task_ms": [i["task_ms"] for i in sorted(rendered, key=lambda i: i["frame"])],
            "workers": sorted({i["pid"] for i in infos}), "warm_ms": warm_ms}


@contextmanager
def _client_for(client, farm: FarmConfig) -> Iterator[object]:
    if client is not None:
        yield client
        return
    with farm_client(farm) as c:
        yield c


def _run_tasks(client, cfg: RenderConfig, todo: list[int], threads: int | None, progress,
               done: int, total: int) -> tuple[list[dict], float]:
    """Submit one task per frame; returns their infos (as they finished) and the seconds from
    the first submission to the last result."""
    from distributed import as_completed

    tic = time.perf_counter()
    futures = [client.submit(render_farm_frame, cfg, t, threads, key=f"frame-{t:05d}-{id(cfg)}",
                             pure=False) for t in todo]
    infos = []
    for fut in as_completed(futures):
        info = fut.result()
        infos.append(info)
        done += 1
        if progress is not None:
            progress(done, total, None if info["skipped"] else info)
    return infos, time.perf_counter() - tic
