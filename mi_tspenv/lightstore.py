"""The light-set store as the sample pass and the render farm see it.

One small class, :class:`SequenceStore`, is the only place where the sample pass
(:mod:`mi_tspenv.sample_pass`) and the farm (:mod:`mi_tspenv.render.farm`) touch the on-disk
store: which frames it holds, reading and writing a frame's light set, the light budget of a
frame, and the sampler checkpoint the sequential pass resumes from. It opens the store exactly
as the ``tspenvmap`` emitter does (through :func:`mi_tspenv.cache.sequence_lights`, with the same
key), so what the sample pass writes is what every render reads.

Today it is backed by :mod:`mi_tspenv.cache` (whose sampler state is still a pickle, written only
at checkpoints here); when the content-keyed store of issue 13 lands, only this module changes.
"""

from __future__ import annotations

import os
from pathlib import Path

from .cache import AUTO, SequenceLights, sequence_lights
from .lights import FrameLights


class SequenceStore:
    """The per-frame light sets of one sequence and method, on disk.

    Parameters
    ----------
    seq
        The loaded :class:`~mi_tspenv.sequence.EnvSequence`.
    method, params, n_lights
        The method, its parameters and the light budget (:data:`~mi_tspenv.cache.AUTO`: the
        method's choice, the others following ``tsp``'s count).
    root
        The store's folder.
    spec, n_frames
        The spec ``seq`` was loaded from and a built-in's frame count, as the emitter passes them.

    Raises
    ------
    ValueError
        When ``root`` is None (a store in memory cannot be shared between processes).
    """

    def __init__(self, seq, method: str, params: dict | None = None,
                 n_lights: int | None = AUTO, root: str | os.PathLike | None = None,
                 spec: str | None = None, n_frames: int | None = None) -> None:
        if root is None:
            raise ValueError("store: a light-set store folder is needed (not 'none')")
        self.provider: SequenceLights = sequence_lights(seq, method, params, n_lights, root,
                                                        spec=spec, n_frames=n_frames)
        self._cache = self.provider.cache

    @property
    def dir(self) -> Path:
        """The folder holding this sequence's and method's light sets."""
        return self._cache.dir

    @property
    def offline(self) -> bool:
        """Whether the method needs the whole sequence at once."""
        return self.provider.offline

    def has(self, t: int) -> bool:
        """Whether frame ``t`` is stored."""
        return self._cache.has(t)

    def missing(self, frames) -> list[int]:
        """The frames of ``frames`` that are not stored, in order."""
        return [t for t in frames if not self.has(t)]

    def load(self, t: int) -> FrameLights | None:
        """Frame ``t``'s light set, or None when it is not stored."""
        return self._cache.load(t)

    def save(self, t: int, res: FrameLights) -> None:
        """Store frame ``t``'s light set (atomically)."""
        self._cache.save(t, res)

    def budget(self, t: int) -> int | None:
        """Light budget of frame ``t`` (None: the method's own choice)."""
        return self.provider.budget(t)

    def compute_all(self) -> None:
        """Run an offline method over the whole sequence and store every frame."""
        self.provider[0]

    def load_checkpoint(self) -> tuple[int, object] | None:
        """``(next_frame, sampler)`` of the last checkpoint, or None."""
        return self._cache.load_state()

    def save_checkpoint(self, next_frame: int, sampler) -> bool:
        """Save a sampler that has seen frames ``0 .. next_frame - 1``; False if it cannot be."""
        return self._cache.save_state(next_frame, sampler)
