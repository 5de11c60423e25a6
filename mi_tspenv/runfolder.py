"""The output folder of a resumable run: its key, its completed frames, and what it may not touch.

A run folder holds ``run.json`` (every parameter of the run) and, per frame ``t``, files ending
with ``frame_%04d.json`` (written last: its presence means the frame is complete). That JSON
records the frame's *key*: a digest of everything the frame's files depend on (for a light-set
method the store key of its light set, which covers the pixels of every frame up to ``t``; the
scene's fingerprint; the run's parameters). A rerun into the same folder

- is refused (:class:`RunMismatch`) when ``run.json`` holds other values of the run's key
  fields (``--spp`` ...), or when a complete frame was made from other input (a frame file or
  the scene changed since): the folder never mixes results of two inputs;
- skips the frames complete with the same key, and redoes the others.

Every file is written atomically (:mod:`mi_tspenv.fileio`), so a writer killed mid-write leaves
at most a hidden temporary file (``.frame_0007.exr.<host>-<pid>.<random>.exr``);
:meth:`RunFolder.open` removes those of writers that are gone (:meth:`RunFolder.clean_litter`),
and nothing else.

Before anything is written, :meth:`RunFolder.check_place` refuses a folder that is a file, lies
under a file or cannot be written, and one that holds the run's own input files (the sequence's
frames, the scene), which the outputs could overwrite.
"""

from __future__ import annotations

import json
import os
import re
from collections.abc import Iterable, Sequence
from pathlib import Path

from .fileio import stale_temps, write_json

#: The files of a run folder whose temporary files :meth:`RunFolder.clean_litter` removes.
RUN_FILES = re.compile(r"frame_[0-9]{4,}\.(?:exr|png|json)|run\.json|sequence\.mp4")


class RunMismatch(ValueError):
    """The output folder holds a run made with other parameters or from other input."""


def check_writable_folder(path: str | os.PathLike, flag: str = "--out") -> Path:
    """``path`` as a folder that exists or can be made and written, else ``ValueError``."""
    path = Path(path)
    probe = path
    while not probe.exists():
        if probe.is_symlink():
            raise ValueError(f"{flag}: {path}: {probe} is a broken link")
        if probe.parent == probe:
            break
        probe = probe.parent
    if probe.exists() and not probe.is_dir():
        where = "is a file" if probe == path else f"lies under the file {probe}"
        raise ValueError(f"{flag}: {path} {where}")
    if not os.access(probe, os.W_OK | os.X_OK):
        raise ValueError(f"{flag}: {path}: cannot write in {probe}")
    return path


class RunFolder:
    """A resumable run's output folder (see the module docstring).

    Parameters
    ----------
    path
        The folder.
    record
        What goes to ``run.json``.
    key_fields
        The entries of ``record`` a rerun must share.
    flag
        The option that named the folder (for messages).
    """

    def __init__(self, path: str | os.PathLike, record: dict, key_fields: Sequence[str],
                 flag: str = "--out") -> None:
        self.path = Path(path)
        self.record = record
        self.key_fields = tuple(key_fields)
        self.flag = flag

    def marker(self, t: int) -> Path:
        """The JSON whose presence marks frame ``t`` complete."""
        return self.path / f"frame_{t:04d}.json"

    def check_place(self, inputs: Iterable[str | os.PathLike] = ()) -> None:
        """Refuse a folder that cannot hold this run (before anything is written).

        Parameters
        ----------
        inputs
            The run's input files: none of them may lie directly in the folder (its outputs
            could overwrite them, and a folder of inputs is no place for outputs).

        Raises
        ------
        ValueError
            When the folder is a file, under a file, not writable, or holds an input.
        """
        check_writable_folder(self.path, self.flag)
        here = self.path.resolve()
        for f in inputs:
            f = Path(f)
            if f.resolve().parent == here:
                raise ValueError(f"{self.flag}: {self.path} holds the input file {f.name}; "
                                 "outputs could overwrite it (use another folder)")

    def check_record(self) -> None:
        """Refuse a folder whose ``run.json`` holds a run with other key fields.

        Raises
        ------
        RunMismatch
            Naming the first field that differs.
        """
        old = self._old_record()
        if old is None:
            return
        for k in self.key_fields:
            a, b = old.get(k), self.record.get(k)
            if json.dumps(a, sort_keys=True, default=str) != json.dumps(b, sort_keys=True,
                                                                          default=str):
                raise RunMismatch(f"{self.flag}: {self.path} holds a run with other parameters "
                                  f"({k}: {a!r} there, {b!r} now); use another {self.flag} or "
                                  "remove it")

    def _old_record(self) -> dict | None:
        try:
            old = json.loads((self.path / "run.json").read_text())
        except (OSError, ValueError):
            return None
        return old if isinstance(old, dict) else None

    def open(self) -> None:
        """Create the folder, remove the litter of killed writers (:meth:`clean_litter`) and
        write ``run.json`` (``ValueError`` naming the folder if the system refuses)."""
        try:
            self.path.mkdir(parents=True, exist_ok=True)
            self.clean_litter()
            write_json(self.path / "run.json", self.record)
        except OSError as e:
            raise ValueError(f"{self.flag}: cannot write {self.path} ({e.strerror or e})") from None

    def clean_litter(self) -> list[Path]:
        """Remove the temporary files that writers of this folder's own files (:data:`RUN_FILES`)
        left when they were killed mid-write (:func:`~mi_tspenv.fileio.stale_temps`: their
        process is gone, or another host's file is an hour old); returns them. Writes in flight
        and every other file are left alone."""
        removed = []
        for p in stale_temps(self.path, RUN_FILES):
            try:
                p.unlink()
            except FileNotFoundError:
                continue  # another run removed it first
            removed.append(p)
        return removed

    def done(self, t: int, key: str) -> bool:
        """Whether frame ``t`` is complete with ``key``.

        Raises
        ------
        RunMismatch
            When frame ``t`` is complete from other input.
        """
        try:
            info = json.loads(self.marker(t).read_text())
        except FileNotFoundError:
            return False
        except (OSError, ValueError):
            return False  # damaged: made again
        old = info.get("key") if isinstance(info, dict) else None
        if old != key:
            raise RunMismatch(f"{self.flag}: {self.path} holds frame {t} made from other input "
                              "(a frame or the scene changed since, or an older version made "
                              f"it); use another {self.flag} or remove it")
        return True
