"""The light-set store as the sample pass and the render farm see it.

One small class, :class:`SequenceStore`, is the only place where the sample pass
(:mod:`mi_tspenv.sample_pass`) and the farm (:mod:`mi_tspenv.render.farm`) touch the on-disk
store: which frames it holds, reading and writing a frame's light set, the light budget of a
frame, and the sampler checkpoint the sequential pass resumes from. It opens the store exactly
as the ``tspenvmap`` emitter does (through :func:`mi_tspenv.store.sequence_lights`, with the same
keys: frame content and configuration), so what the sample pass writes is what every render
reads. Checkpoints are npz + JSON (:mod:`mi_tspenv.state`), never pickles.
"""

from __future__ import annotations

import os
from pathlib import Path

from .lights import FrameLights
from .store import AUTO, LightStore, SequenceLights, sequence_lights


class SequenceStore:
    """The per-frame light sets of one sequence and method, on disk.

    Parameters
    ----------
    seq
        The loaded :class:`~mi_tspenv.sequence.EnvSequence`.
    method, params, n_lights
        The method, its parameters and the light budget (:data:`~mi_tspenv.store.AUTO`: the
        method's choice, the others following ``tsp``'s count).
    root
        The store's folder.

    Raises
    ------
    ValueError
        When ``root`` is None (a store in memory cannot be shared between processes).
    """

    def __init__(self, seq, method: str, params: dict | None = None,
                 n_lights: int | None = AUTO, root: str | os.PathLike | None = None) -> None:
        if root is None:
            raise ValueError("store: a light-set store folder is needed (not 'none')")
        self.provider: SequenceLights = sequence_lights(seq, method, params, n_lights,
                                                        LightStore(root))
        self._store: LightStore = self.provider.store
        self._checkpoint: str | None = None

    @property
    def dir(self) -> Path:
        """The store's folder."""
        return self._store.root

    @property
    def offline(self) -> bool:
        """Whether the method needs the whole sequence at once."""
        return self.provider.offline

    def path(self, t: int) -> Path:
        """The file of frame ``t``'s light set."""
        return self._store.entry_path(self.provider.key(t))

    def has(self, t: int) -> bool:
        """Whether frame ``t`` is stored."""
        return self._store.has(self.provider.key(t))

    def missing(self, frames) -> list[int]:
        """The frames of ``frames`` that are not stored, in order."""
        return [t for t in frames if not self.has(t)]

    def load(self, t: int) -> FrameLights | None:
        """Frame ``t``'s light set, or None when it is not stored."""
        return self._store.get(self.provider.key(t))

    def save(self, t: int, res: FrameLights) -> None:
        """Store frame ``t``'s light set (atomically)."""
        self._store.put(self.provider.key(t), res)

    def budget(self, t: int) -> int | None:
        """Light budget of frame ``t`` (None: the method's own choice)."""
        return self.provider.budget(t)

    def compute_all(self) -> None:
        """Run an offline method over the whole sequence and store every frame."""
        self.provider[0]

    def load_checkpoint(self, before: int | None = None) -> tuple[int, object] | None:
        """``(next_frame, sampler)`` of the latest checkpoint with ``next_frame <= before``
        (None: the whole sequence), or None."""
        n = len(self.provider) if before is None else min(int(before), len(self.provider))
        for t in range(n - 1, -1, -1):
            key = self.provider.key(t)
            if self._store.has_checkpoint(key):
                sampler = self._store.load_checkpoint(key, self.provider.method,
                                                      self.provider.params)
                if sampler is not None:
                    self._checkpoint = key
                    return t + 1, sampler
        return None

    def save_manifest(self, stop: int) -> bool:
        """Write the key manifest of frames ``0 .. stop - 1`` (see
        :meth:`~mi_tspenv.store.SequenceLights.save_manifest`); False if nothing was written."""
        return self.provider.save_manifest(stop)

    def save_checkpoint(self, next_frame: int, sampler) -> bool:
        """Save a sampler that has seen frames ``0 .. next_frame - 1``; False if it cannot be.
        The checkpoint it supersedes (loaded or saved through this object) is removed."""
        key = self.provider.key(int(next_frame) - 1)
        if not self._store.save_checkpoint(key, sampler):
            return False
        if self._checkpoint not in (None, key):
            self._store.drop_checkpoint(self._checkpoint)
        self._checkpoint = key
        return True


def stored_lights(lights: SequenceLights, t: int) -> FrameLights | None:
    """Frame ``t``'s light set from the store behind an emitter's light sets
    (``TspEnvmap.lights``), or None when the store lacks it (or is in memory only)."""
    return lights.store.get(lights.key(t)) if lights.store is not None else None
