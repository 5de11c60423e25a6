"""The sample pass: one sequential run of an online sampler that fills the light-set store.

An online sampler must see frames ``0 .. t`` in order before it can give frame ``t``'s lights,
so sampling cannot be split across machines; rendering can. :func:`sample_pass` runs the sampler
once over a sequence and stores every frame's light set in the store every render reads
(:class:`~mi_tspenv.lightstore.SequenceStore`, keyed as the ``tspenvmap`` emitter keys it), after
which any number of render shards (``render_seq --frames A:B``, or the Dask farm of
:mod:`mi_tspenv.render.farm`) read their frames from the store and sample nothing.

The pass is resumable: every ``checkpoint_every`` frames and when it stops it saves the sampler's
state (Ctrl-C lets the frame in progress finish first; after an error inside a sampler step the
last checkpoint stands), and a later pass goes on from the
last checkpoint at or before the first frame missing from the store. Frames already stored are
never rewritten. Offline methods (``sts``) are computed over the whole sequence at once.

For a sequence of files the pass also writes the store's key manifest (frame -> content digest,
store key, file size and times; :meth:`~mi_tspenv.store.SequenceLights.save_manifest`), so that
a render shard of frames ``A:B`` (or a later pass asked for them, ``start=A``) reads frames
``A .. B - 1`` only: frames ``0 .. A - 1`` are not read again while their files are unchanged.

This module is part of the core: it does not import Mitsuba.
"""

from __future__ import annotations

import signal
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

from .lights import FrameLights
from .lightstore import SequenceStore
from .store import AUTO, default_store_dir

#: Default number of frames between two checkpoints of the sampler state.
CHECKPOINT_EVERY = 16


@dataclass
class SampleConfig:
    """What a sample pass samples.

    Attributes
    ----------
    sequence
        A :func:`~mi_tspenv.load_sequence` spec (a built-in name, a pattern, a folder, a file).
    method, params
        The light-set method and its parameters.
    n_lights
        Light budget per frame; None: the method's choice (the others follow ``tsp``'s count).
    env_resolution
        ``(W, H)`` the frames are resampled to (None: as stored).
    n_frames
        Frame count of a built-in sequence (None: its default).
    store
        The store's folder (None: :func:`~mi_tspenv.store.default_store_dir`).
    start, stop
        The store must hold frames ``start .. stop - 1`` (``stop`` None: to the end); the
        sampler runs over frames before ``start`` only when some of them are missing.
    checkpoint_every
        Frames between two checkpoints of the sampler state (and one at the end).
    """

    sequence: str
    method: str = "tsp"
    params: dict = field(default_factory=dict)
    n_lights: int | None = None
    env_resolution: tuple[int, int] | None = None
    n_frames: int | None = None
    store: str | None = None
    stop: int | None = None
    checkpoint_every: int = CHECKPOINT_EVERY
    start: int = 0


@dataclass
class SampleResult:
    """What a sample pass did.

    Attributes
    ----------
    store
        The folder of the sequence's and method's light sets.
    frames
        Frames the store now holds of ``start .. stop - 1`` (all of them).
    computed
        Sampler steps run (frames already stored but needed to reach later ones included).
    written
        Frames written to the store by this pass.
    resumed_from
        The first frame this pass stepped (0 without a usable checkpoint).
    checkpoints
        Checkpoints written.
    wall_s
        Wall time of the pass.
    """

    store: str
    frames: int
    computed: int
    written: int
    resumed_from: int
    checkpoints: int
    wall_s: float


#: ``on_frame(t, frame, result, sampler, ms)``: called after each sampler step.
FrameHook = Callable[[int, object, FrameLights, object, float], None]
#: ``progress(done, total, info)``: frames stored so far of ``total``.
ProgressHook = Callable[[int, int, dict | None], None]


def load_config_sequence(cfg: SampleConfig):
    """The sequence of ``cfg``, loaded as the ``tspenvmap`` emitter loads it."""
    from .generators import GENERATORS
    from .sequence import load_sequence

    extra = {"n_frames": int(cfg.n_frames)} if cfg.n_frames and cfg.sequence in GENERATORS else {}
    return load_sequence(cfg.sequence, cfg.env_resolution, **extra)


def open_store(cfg: SampleConfig, seq=None) -> SequenceStore:
    """The store ``cfg`` fills (``seq``: the sequence if already loaded)."""
    seq = load_config_sequence(cfg) if seq is None else seq
    root = Path(cfg.store) if cfg.store is not None else default_store_dir()
    return SequenceStore(seq, cfg.method, cfg.params, cfg.n_lights or AUTO, root)


def check_config(cfg: SampleConfig, n: int) -> int:
    """Check ``cfg`` against a sequence of ``n`` frames; returns the resolved ``stop``.

    Raises
    ------
    ValueError
        Naming the parameter: an unknown method, bad method parameters, a bad ``stop`` or
        ``checkpoint_every``.
    """
    from . import methods
    from .params import check_method_params

    methods._load_methods()
    if cfg.method not in methods.ONLINE and cfg.method not in methods.OFFLINE:
        names = [m for m in methods.method_names() if m not in methods.RENDER_ONLY]
        raise ValueError(f"method: unknown {cfg.method!r} (choose from {', '.join(names)})")
    check_method_params(cfg.method, cfg.params)
    stop = n if cfg.stop is None else int(cfg.stop)
    if not 0 <= int(cfg.start) < stop <= n:
        raise ValueError(f"frames: {cfg.start}:{stop} is outside the sequence {cfg.sequence!r} "
                         f"(frames 0:{n})")
    if int(cfg.checkpoint_every) < 1:
        raise ValueError(f"checkpoint_every: must be >= 1, got {cfg.checkpoint_every}")
    return stop


def sample_pass(cfg: SampleConfig, on_frame: FrameHook | None = None,
                progress: ProgressHook | None = None) -> SampleResult:
    """Fill the store with the light sets of frames ``cfg.start .. cfg.stop - 1``.

    Parameters
    ----------
    cfg
        What to sample.
    on_frame
        Called after each sampler step (for pictures of the strata or reports).
    progress
        Called as ``progress(done, total, info)`` with the frames stored so far.

    Returns
    -------
    SampleResult

    Raises
    ------
    FileNotFoundError, ValueError
        On a missing sequence or bad parameters (see :func:`check_config`).
    """
    wall0 = time.perf_counter()
    seq = load_config_sequence(cfg)
    stop = check_config(cfg, len(seq))
    store = open_store(cfg, seq)
    start = int(cfg.start)
    missing = store.missing(range(start, stop))
    stats = {"computed": 0, "written": 0, "resumed_from": 0, "checkpoints": 0}
    if progress is not None:
        progress(stop - start - len(missing), stop - start, None)
    if missing and store.offline:
        store.compute_all()
        stats["computed"] = stats["written"] = len(seq)
    elif missing:
        _run_online(cfg, seq, store, missing, stats, on_frame, progress, start, stop)
    store.save_manifest(len(seq) if store.offline else stop)
    return SampleResult(store=str(store.dir), frames=stop - start,
                        wall_s=time.perf_counter() - wall0, **stats)


@contextmanager
def _interrupt_between_frames() -> Iterator[list]:
    """Defer Ctrl-C (SIGINT) to the end of the frame in progress.

    Yields a list that holds a value once SIGINT arrived; the caller raises
    ``KeyboardInterrupt`` between two frames. Outside the main thread nothing is deferred.
    """
    flag: list = []
    if threading.current_thread() is not threading.main_thread():
        yield flag
        return
    old = signal.signal(signal.SIGINT, lambda signum, frame: flag.append(signum))
    try:
        yield flag
    finally:
        signal.signal(signal.SIGINT, old)


def _run_online(cfg: SampleConfig, seq, store: SequenceStore, missing: list[int], stats: dict,
                on_frame: FrameHook | None, progress: ProgressHook | None, start: int,
                stop: int) -> None:
    """Step the sampler from the best checkpoint to the last missing frame."""
    from .methods import OnlineSampler

    saved = store.load_checkpoint(before=missing[0])
    if saved is not None:
        nxt, sampler = saved
    else:
        nxt, sampler = 0, OnlineSampler(cfg.method, **cfg.params)
    stats["resumed_from"] = last_saved = nxt
    done = stop - start - len(missing)
    every = int(cfg.checkpoint_every)
    clean = True  # False while a step is in progress: its sampler may be half-updated
    try:
        with _interrupt_between_frames() as interrupted:
            for t in range(nxt, missing[-1] + 1):
                frame = seq[t]
                clean = False
                tic = time.perf_counter()
                res = sampler.step(frame, n_lights=store.budget(t))
                ms = (time.perf_counter() - tic) * 1e3
                clean, nxt = True, t + 1
                stats["computed"] += 1
                wrote = not store.has(t)
                if wrote:
                    store.save(t, res)
                    stats["written"] += 1
                    done += t >= start
                if on_frame is not None:
                    on_frame(t, frame, res, sampler, ms)
                if nxt % every == 0 and store.save_checkpoint(nxt, sampler):
                    stats["checkpoints"] += 1
                    last_saved = nxt
                if progress is not None and wrote and t >= start:
                    progress(done, stop - start, {"frame": t, "lights": len(res.lights),
                                                  "sample_ms": ms})
                if interrupted:
                    raise KeyboardInterrupt
    finally:
        if clean and nxt > last_saved and store.save_checkpoint(nxt, sampler):
            stats["checkpoints"] += 1
