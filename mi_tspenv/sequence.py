"""Environment sequences: lat-long HDR frames from files or from the built-in generators.

``load_sequence(spec)`` accepts a built-in name (``"flame"``, ``"room"``, ``"sunsky"``, ...), a
printf pattern (``"dir/f_%04d.exr"``), a directory of ``.exr``/``.hdr`` frames (sorted by name)
or one file (a one-frame sequence). Frames are ``float32 (H, 2H, 3)`` linear RGB radiance.

The sequence owns its identity: the spec is parsed here only, and :func:`frame_digest` is the
content digest every key (light-set store, output folders) is made of. Files are read by
:mod:`mi_tspenv.frameio`; the generators are only called from here (they import nothing of
this module).
"""

from __future__ import annotations

import hashlib
import os
import re
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from .frameio import FRAME_SUFFIXES, read_frame, resample
from .sphere import check_frame

__all__ = ["FRAME_SUFFIXES", "EnvSequence", "FrameIndexError", "check_resolution",
           "clean_frame", "frame_digest", "load_sequence", "read_frame", "resample"]


def clean_frame(frame: np.ndarray) -> tuple[np.ndarray, int]:
    """Replace NaN, infinite and negative radiance by 0.

    Returns
    -------
    frame : ndarray
        The cleaned frame (the input itself when nothing needed cleaning).
    n_bad : int
        Number of pixels that had at least one bad channel.
    """
    if frame.size == 0:
        return frame, 0
    low, high = frame.min(), frame.max()  # two reductions: NaN, -inf, inf or < 0 show here
    if low >= 0 and np.isfinite(high):
        return frame, 0
    bad = ~np.isfinite(frame) | (frame < 0)
    out = np.where(bad, 0.0, frame).astype(np.float32)
    return out, int(bad.any(axis=-1).sum())


def frame_digest(frame: np.ndarray) -> str:
    """Content digest of a frame: blake2b (128 bits) of its shape and float32 pixels.

    Two frames have the same digest exactly when they hold the same pixels, wherever they were
    read from; a frame rewritten with other pixels (whatever its file's size and time) does not.
    """
    a = np.ascontiguousarray(frame, dtype=np.float32)
    h = hashlib.blake2b(digest_size=16)
    h.update(repr(a.shape).encode())
    h.update(memoryview(a).cast("B"))
    return h.hexdigest()


def spec_name(spec: str) -> str:
    """A sequence spec as one file-name component (for output folders and figure names).

    A built-in name (``flame``) is kept; a path or pattern (``/data/f_%04d.exr``) becomes its
    file name's letters and digits and a digest of the whole spec, so two specs never share a
    name and the name never leaves the folder it is joined to.
    """
    if re.fullmatch(r"[A-Za-z0-9_.-]+", spec) and spec not in (".", ".."):
        return spec
    stem = re.sub(r"[^A-Za-z0-9_]+", "_", Path(spec).stem).strip("_") or "sequence"
    return f"{stem}_{hashlib.blake2b(spec.encode(), digest_size=4).hexdigest()}"


class FrameIndexError(IndexError, ValueError):
    """A frame index outside a sequence: a ``ValueError`` for callers, and an ``IndexError``
    so that iterating over a sequence stops at its end."""


class EnvSequence(Sequence):
    """A sequence of lat-long HDR frames, read or generated on demand.

    ``seq[i]`` is frame ``i`` cleaned (:func:`clean_frame`: NaN, infinite and negative
    radiance set to 0), the one place where frames of a sequence are cleaned;
    :meth:`bad_pixels` says how many pixels that changed, :meth:`raw` gives the frame as read.

    Parameters
    ----------
    name
        What the sequence was loaded from (for messages and ``run.json``).
    n_frames
        Number of frames.
    get
        ``get(i) -> (H, W, 3)`` array for frame ``i``.
    resolution
        Optional ``(W, H)`` every frame is resampled to.
    frame_names
        Optional name of every frame (its file), used in error messages.
    """

    def __init__(
        self,
        name: str,
        n_frames: int,
        get: Callable[[int], np.ndarray],
        resolution: tuple[int, int] | None = None,
        frame_names: Sequence[str] | None = None,
    ) -> None:
        if resolution is not None:
            resolution = check_resolution(resolution)
        self.name = name
        self._n = int(n_frames)
        self._get = get
        self._frame_names = frame_names
        self.resolution = resolution
        self._shape: tuple[int, int] | None = None
        self._cache: tuple[int, np.ndarray] | None = None
        self._bad: dict[int, int] = {}

    def __len__(self) -> int:
        return self._n

    @property
    def files(self) -> list[str]:
        """The files the frames are read from (empty for a generated sequence)."""
        return list(self._frame_names or [])

    def _index(self, i) -> int:
        i = int(i)
        if i < 0:
            i += self._n
        if not 0 <= i < self._n:
            raise FrameIndexError(
                f"frame {i} is outside the sequence {self.name!r} (0..{self._n - 1})")
        return i

    def __getitem__(self, i):  # type: ignore[override]
        if isinstance(i, slice):
            return [self[j] for j in range(*i.indices(self._n))]
        i = self._index(i)
        if self._cache is not None and self._cache[0] == i:
            return self._cache[1]
        frame, self._bad[i] = clean_frame(self.raw(i))
        frame.setflags(write=False)
        self._cache = (i, frame)
        return frame

    def bad_pixels(self, i: int) -> int:
        """How many pixels of frame ``i`` had a NaN, infinite or negative channel (set to 0 in
        ``seq[i]``)."""
        i = self._index(i)
        if i not in self._bad:
            self[i]
        return self._bad[i]

    def raw(self, i: int) -> np.ndarray:
        """Frame ``i`` as read (resampled and checked), before cleaning: NaN, infinite and
        negative values kept (for studies of what samplers do with them)."""
        i = self._index(i)
        frame = self._get(i)
        if self.resolution is not None:
            frame = resample(np.asarray(frame, dtype=np.float32), self.resolution)
        label = (f"{self._frame_names[i]} (frame {i})" if self._frame_names is not None
                 else f"{self.name} frame {i}")
        frame = check_frame(frame, label)
        if self._shape is None:
            self._shape = frame.shape[:2]
        elif frame.shape[:2] != self._shape:
            raise ValueError(
                f"{label}: resolution {frame.shape[1]}x{frame.shape[0]} differs "
                f"from the sequence's {self._shape[1]}x{self._shape[0]} (pass resolution=)"
            )
        frame.setflags(write=False)
        return frame

    def __repr__(self) -> str:
        return f"EnvSequence({self.name!r}, {self._n} frames)"


def check_resolution(resolution) -> tuple[int, int]:
    """``(W, H)`` of a lat-long resolution, ``ValueError`` unless two integers with W == 2 H."""
    try:
        w, h = (int(x) for x in resolution)
    except (TypeError, ValueError):
        raise ValueError(f"resolution: expected (W, H), got {resolution!r}") from None
    if h < 1 or w != 2 * h:
        raise ValueError(f"resolution: a lat-long resolution must be 2:1 (W == 2 H), got {w}x{h}")
    return w, h


def _generated_sequence(name: str, resolution: tuple[int, int] | None = None,
                        n_frames: int | None = None, **params) -> EnvSequence:
    """The sequence of a built-in generator (:data:`mi_tspenv.generators.GENERATORS`).

    Parameters
    ----------
    name
        A key of ``GENERATORS``.
    resolution
        ``(W, H)``, default ``DEFAULT_RESOLUTION``; frames are generated at it directly.
        Ignored by a generator with a ``native_resolution`` (``tiny``).
    n_frames
        Number of frames (default ``DEFAULT_FRAMES``).
    **params
        Passed to the generator.
    """
    from .generators import DEFAULT_FRAMES, DEFAULT_RESOLUTION, GENERATORS

    gen = GENERATORS[name]
    w, h = check_resolution(getattr(gen, "native_resolution", None) or resolution
                            or DEFAULT_RESOLUTION)
    n_frames = DEFAULT_FRAMES if n_frames is None else int(n_frames)
    if n_frames < 1:
        raise ValueError(f"n_frames: must be >= 1, got {n_frames}")
    seq = EnvSequence(name, n_frames, lambda i: gen(i, n_frames, h, **params))
    seq.resolution = (w, h)
    return seq


def _file_sequence(name: str, files: list[Path], resolution) -> EnvSequence:
    return EnvSequence(name, len(files), lambda i: read_frame(files[i]), resolution,
                       frame_names=[str(f) for f in files])


def load_sequence(spec, resolution: tuple[int, int] | None = None, **params) -> EnvSequence:
    """Load an environment sequence.

    Parameters
    ----------
    spec
        A built-in name (see :data:`mi_tspenv.generators.GENERATORS`), a printf pattern
        (``"dir/f_%04d.exr"``, frames counted from the first index that exists), a directory of
        ``.exr``/``.hdr`` files (sorted by name), one file, or an :class:`EnvSequence`.
    resolution
        Optional ``(W, H)`` to resample every frame to. Built-in sequences are generated at it.
    **params
        Parameters of a built-in generator (``n_frames``, ...).

    Raises
    ------
    FileNotFoundError
        When files named by ``spec`` do not exist.
    ValueError
        When ``spec`` or ``resolution`` is malformed.
    """
    from .generators import GENERATORS

    if isinstance(spec, EnvSequence):
        return spec if resolution is None else EnvSequence(spec.name, len(spec), spec.raw,
                                                           resolution)
    if not isinstance(spec, (str, os.PathLike)):
        raise ValueError(f"sequence: expected a name, pattern or path, got {type(spec).__name__}")
    text = os.fspath(spec)
    if text in GENERATORS:
        return _generated_sequence(text, resolution, **params)
    if params:
        raise ValueError(f"sequence {text!r}: parameters {sorted(params)} apply to built-ins only")
    if re.search(r"%0?\d*d", text):
        return _pattern_sequence(text, resolution)
    path = Path(text)
    if path.is_dir():
        files = sorted(p for p in path.iterdir()
                       if p.suffix.lower() in FRAME_SUFFIXES and not p.name.startswith("."))
        if not files:
            raise FileNotFoundError(f"{path}: directory holds no .exr or .hdr frames")
        return _file_sequence(text, files, resolution)
    if path.is_file():
        return _file_sequence(text, [path], resolution)
    if path.suffix.lower() in FRAME_SUFFIXES or os.sep in text:
        raise FileNotFoundError(f"{text}: no such file or directory")
    raise ValueError(
        f"sequence {text!r}: not a built-in ({', '.join(sorted(GENERATORS))}) nor a path"
    )


#: Widest frame number a pattern may ask for (``%010d``).
MAX_PATTERN_WIDTH = 10


def _check_pattern(pattern: str) -> re.Match:
    """The one ``%d`` field of a frame pattern; ``ValueError`` for any other ``%`` field."""
    fields = list(re.finditer(r"%(?:%|(0?)(\d*)d|[^%]?)", pattern))
    numbers = [m for m in fields if m.group(0).endswith("d") and m.group(0) != "%%"]
    others = [m.group(0) for m in fields if m.group(0) != "%%" and m not in numbers]
    if len(numbers) != 1 or others:
        raise ValueError(f"sequence {pattern!r}: a frame pattern needs exactly one %d field "
                         "(such as %04d) and no other % field (write %% for a percent sign)")
    width = int(numbers[0].group(2) or 0)
    if width > MAX_PATTERN_WIDTH:
        raise ValueError(f"sequence {pattern!r}: frame numbers of {width} digits (at most "
                         f"{MAX_PATTERN_WIDTH})")
    return numbers[0]


def _pattern_sequence(pattern: str, resolution) -> EnvSequence:
    field = _check_pattern(pattern)
    first = next((i for i in range(2) if Path(pattern % i).is_file()), None)
    if first is None:
        raise FileNotFoundError(f"{pattern}: no frame {pattern % 0} or {pattern % 1}")
    files = []
    i = first
    while Path(pattern % i).is_file():
        files.append(Path(pattern % i))
        i += 1
    later = _later_frames(pattern, field, i)
    if later:
        raise ValueError(f"sequence {pattern!r}: frame {pattern % i} is missing, but "
                         f"{len(later)} later frames exist (first {later[0]}): fill the gap or "
                         "use a folder of frames")
    return _file_sequence(pattern, files, resolution)


def _later_frames(pattern: str, field: re.Match, after: int) -> list[str]:
    """Files that the pattern names with a frame number above ``after``, in order."""
    folder = Path(pattern).parent
    name = Path(pattern).name
    if "%" not in name or not folder.is_dir():
        return []
    head, tail = pattern[:field.start()], pattern[field.end():]
    rx = re.compile(re.escape(Path(head.replace("%%", "%")).name) + r"(\d+)"
                    + re.escape(tail.replace("%%", "%")) + "$")
    found = []
    for p in folder.iterdir():
        m = rx.match(p.name)
        if m and int(m.group(1)) > after and Path(pattern % int(m.group(1))) == p:
            found.append((int(m.group(1)), str(p)))
    return [f for _, f in sorted(found)]
