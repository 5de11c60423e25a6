"""``turntable``: a captured (or any) lat-long map turning slowly about the vertical axis.

The camera of a real capture turns; this sequence makes that motion from one still map, so a
real HDR map can be used where a sequence is needed (the persistence measurement of the README
turns a captured museum map this way, ``results/SAMPLER.md``).

Parameters: ``source`` (path of an ``.exr``/``.hdr`` map, required), ``degrees_per_frame``
(default 0.5), ``start_deg`` (default 0). The map is resampled to the requested resolution
once, then shifted in longitude by a fractional number of pixels (linear interpolation).
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from . import register
from ._util import shift_u


@lru_cache(maxsize=4)
def _source(path: str, height: int) -> np.ndarray:
    from ..frameio import read_frame, resample

    img = resample(read_frame(path), (2 * height, height))
    img.setflags(write=False)
    return img


@register("turntable")
def turntable(i: int, n_frames: int, height: int, *, source: str | None = None,
              degrees_per_frame: float = 0.5, start_deg: float = 0.0) -> np.ndarray:
    """Frame ``i``: the ``source`` map turned by ``start_deg + i * degrees_per_frame``.

    Raises
    ------
    ValueError
        When no ``source`` is given.
    FileNotFoundError
        When ``source`` does not exist.
    """
    if not source:
        raise ValueError("turntable: needs source= (the path of an .exr or .hdr map)")
    frame = shift_u(_source(str(source), int(height)), (start_deg + degrees_per_frame * i) / 360)
    return np.ascontiguousarray(frame, dtype=np.float32)
