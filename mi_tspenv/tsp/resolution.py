"""A working resolution for ``tsp``: the same strata and light count whatever the resolution the
environment was stored at, and exact light powers at that resolution.

The flow, the temporal superpixels and the merge-and-split depend on the pixel grid: at more
pixels there are more births by contrast and more parts a split can make, so the same content
got very different counts at different resolutions (``flame``: 152 lights at 256x128, 414 at
512x256). A frame taller than ``work_rows`` is therefore

1. **reduced** to ``work_rows x 2 work_rows`` by area averaging (OpenCV ``INTER_AREA``: the mean
   of the pixels each working pixel covers), and the flow, the superpixels and the strata are
   computed there, exactly as for a frame stored at that resolution;
2. **brought back** to the input resolution (:func:`full_resolution_lights`): every input pixel
   takes the stratum of the working pixel it lies in, except near stratum boundaries, where it
   is decided again at full resolution: it takes the stratum of the nearest of the 3 x 3
   working pixels around it in space and log intensity (a joint bilateral choice), so boundaries
   follow the content at full resolution instead of the working pixels' staircase (only where
   the intensity varies: a boundary through a smooth area has nothing to follow);
3. **lit at full resolution**: each light's power is the sum of ``L dOmega`` over its stratum's
   input pixels (exact, the powers sum to the frame's integral) and its direction is one of those
   pixels' (:func:`~mi_tspenv.lights.lights_from_labels`).

Frames at or below ``work_rows`` rows are sampled as before, bit for bit.

The default, 128 rows (256x128), is chosen by cost and by agreement with the frames stored at
256x128: a frame of 2048x1024 costs about as much as one of 256x128 plus a few passes over its
pixels, and the same content at 256x128, 512x256, 1024x512 and 2048x1024 gets the same strata
(``results/RESOLUTION.md``, ``python scripts/resolution_study.py``).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from ..lights import LightSet, lights_from_labels
from ..sphere import (
    direction_to_pixel,
    luminance,
    pixel_solid_angles,
    row_solid_angles,
    uv_to_direction,
)

#: Spatial and intensity scales of the boundary decision (working pixels; log intensity).
SIGMA_SPACE = 1.0
SIGMA_RANGE = 0.5
#: Boundary pixels are decided again only where the log intensity around their working pixel
#: spans more than this (about 30 %): a boundary through a smooth area stays where the
#: working resolution put it, since intensity could not move it there.
REFINE_CONTRAST = 0.25


@dataclass
class ResolutionParams:
    """Parameters of the working resolution.

    Attributes
    ----------
    work_rows
        Frames with more rows are sampled at ``work_rows x 2 work_rows`` (None: at their own
        resolution, as before this parameter existed).
    refine_boundaries
        Decide the input pixels near stratum boundaries again at full resolution (else every
        input pixel takes the stratum of the working pixel it lies in).
    """

    work_rows: int | None = 128
    refine_boundaries: bool = True

    def __post_init__(self) -> None:
        if self.work_rows is not None and int(self.work_rows) < 1:
            raise ValueError(f"work_rows: must be >= 1 or None, got {self.work_rows}")


def working_frame(frame: np.ndarray, params: ResolutionParams) -> np.ndarray:
    """The frame to sample: ``frame`` itself at or below ``work_rows`` rows, else its area
    average at ``work_rows x 2 work_rows`` (float32)."""
    h = frame.shape[0]
    if params.work_rows is None or h <= int(params.work_rows):
        return frame
    import cv2

    rows = int(params.work_rows)
    small = cv2.resize(frame, (2 * rows, rows), interpolation=cv2.INTER_AREA)
    return np.ascontiguousarray(small, dtype=np.float32)


def full_resolution_lights(labels: np.ndarray, ids: np.ndarray, small: np.ndarray,
                           frame: np.ndarray, refine: bool = True
                           ) -> tuple[np.ndarray, LightSet]:
    """Strata and lights of the input pixels from the strata of the working resolution.

    Parameters
    ----------
    labels
        ``(h, 2h)`` int32 strata ``0 .. N-1`` of the working frame.
    ids
        ``(N,)`` their persistent ids.
    small
        ``(h, 2h, 3)`` the working frame (:func:`working_frame`).
    frame
        ``(H, 2H, 3)`` float32 input frame, ``H > h``.
    refine
        Decide the pixels near boundaries again (see the module docstring); else nearest.

    Returns
    -------
    labels : ndarray
        ``(H, 2H)`` int32; every stratum keeps at least one pixel (the input pixel at the
        centre of each working pixel keeps that pixel's stratum).
    lights : LightSet
        Powers and solid angles summed over the input pixels of each stratum (exact); each
        direction is that of the input pixel at the centre of the working pixel that
        :func:`~mi_tspenv.lights.lights_from_labels` chooses on the working frame, so it lies
        inside the stratum at the input resolution too.
    """
    from ._resolution_kernels import upsample_labels

    h, big_h = small.shape[0], frame.shape[0]
    coarse = lights_from_labels(small, labels, ids)
    lum = luminance(small)
    mean_lum = max(float(lum.mean()), 1e-12)
    full, power, solid_angle = upsample_labels(
        np.ascontiguousarray(labels, np.int32), np.log1p(lum / mean_lum),
        np.ascontiguousarray(frame, np.float32), row_solid_angles(big_h), int(ids.size),
        mean_lum, 0.5 / SIGMA_SPACE**2, 0.5 / SIGMA_RANGE**2,
        REFINE_CONTRAST if refine else np.inf)
    r, c = direction_to_pixel(coarse.directions, h)
    return full, LightSet(ids, anchor_directions(h, big_h)[r, c], power, solid_angle)


@lru_cache(maxsize=8)
def anchor_directions(height: int, big_height: int) -> np.ndarray:
    """``(h, 2h, 3)``: for every working pixel of an ``height``-row map, the direction of the
    input pixel (of a ``big_height``-row map) that holds its centre, its anchor: the light of
    a stratum whose direction is working pixel ``(r, c)`` is placed there (cached,
    read-only)."""
    scale = height / big_height
    ar = np.minimum(((np.arange(height) + 0.5) / scale).astype(np.int64), big_height - 1)
    ac = np.minimum(((np.arange(2 * height) + 0.5) / scale).astype(np.int64),
                    2 * big_height - 1)
    out = uv_to_direction((ac[None, :] + 0.5) / (2 * big_height),
                          (ar[:, None] + 0.5) / big_height)
    out.setflags(write=False)
    return out


def nearest_labels(labels: np.ndarray, height: int) -> np.ndarray:
    """A label map resampled to ``height x 2 height`` rows by nearest pixel centres."""
    h, w = labels.shape
    rows = np.minimum(((np.arange(height) + 0.5) * h / height).astype(np.int64), h - 1)
    cols = np.minimum(((np.arange(2 * height) + 0.5) * w / (2 * height)).astype(np.int64), w - 1)
    return labels[rows[:, None], cols[None, :]]


def strata_agreement(a: np.ndarray, b: np.ndarray) -> float:
    """Fraction of the sphere (solid angle) on which two stratifications agree.

    The coarser label map is resampled (nearest) to the finer's resolution; each stratum of one
    is matched to the stratum of the other it overlaps most, both ways, and the smaller of the
    two matched fractions is returned (1: the same strata).
    """
    if a.shape[0] < b.shape[0]:
        a = nearest_labels(a, b.shape[0])
    elif b.shape[0] < a.shape[0]:
        b = nearest_labels(b, a.shape[0])
    sa = pixel_solid_angles(a.shape[0]).ravel()
    _, ia = np.unique(a.ravel(), return_inverse=True)
    _, ib = np.unique(b.ravel(), return_inverse=True)
    nb = int(ib.max()) + 1
    ov = np.bincount(ia.astype(np.int64) * nb + ib, sa,
                     minlength=(int(ia.max()) + 1) * nb).reshape(-1, nb)
    return float(min(ov.max(1).sum(), ov.max(0).sum()) / sa.sum())
