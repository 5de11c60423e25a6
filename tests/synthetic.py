"""Synthetic environment frames for tests: small bright lights on a dim background.

Fake data, by design: the tests need lights at exact places (on the seam, at a pole) and exact
motions, which no captured map provides. Where a test wants a captured map (``museum.exr``,
``hall.hdr``), :func:`real_map` and :func:`captured_map_file` give it when the folder of maps
is named by ``$MI_TSPENV_TEST_DATA`` (a developer's opt-in; nothing outside the checkout is
read otherwise) and otherwise a generated map of the same character at the same size and in
the same format: a frame of the built-in ``room`` (HDR, sunlit windows, lamps, a dim interior;
about 3 % of its pixels ten times the median, as in both maps). Unset, empty or ``none``: the
stand-ins, as every clone and CI run the suite.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from mi_tspenv.sphere import pixel_directions, uv_to_direction

#: Captured map -> ((W, H), frame of ``room``): its generated stand-in.
STAND_INS = {"museum.exr": ((512, 256), 60), "hall.hdr": ((1024, 512), 90)}


def data_dir() -> Path | None:
    """The folder of captured maps named by ``$MI_TSPENV_TEST_DATA``, or None (the stand-ins)."""
    value = os.environ.get("MI_TSPENV_TEST_DATA", "")
    return None if value.strip().lower() in ("", "none") else Path(value)


def stand_in(name: str) -> np.ndarray:
    """The generated map standing in for the captured map ``name`` (same size)."""
    import mi_tspenv

    size, t = STAND_INS[name]
    return mi_tspenv.load_sequence("room", resolution=size)[t]


def captured_map_file(name: str, folder: Path) -> Path:
    """The captured map ``name`` when present, else its stand-in written into ``folder`` in
    the same format (``.exr`` or ``.hdr``)."""
    folder_of_maps = data_dir()
    if folder_of_maps is not None and (folder_of_maps / name).is_file():
        return folder_of_maps / name
    path = Path(folder) / name
    if not path.is_file():
        frame = stand_in(name)
        if path.suffix == ".hdr":
            import cv2

            assert cv2.imwrite(str(path), np.ascontiguousarray(frame[..., ::-1]))
        else:
            from mi_tspenv.frameio import write_exr

            write_exr(path, frame)
    return path


def disc_frame(height: int, discs, background: float = 0.05, sky: float = 0.1) -> np.ndarray:
    """A frame with a dim ground, a slightly brighter sky and bright discs.

    Parameters
    ----------
    height
        Frame height (width is twice it).
    discs
        Iterable of ``(u, v, radius_radians, rgb_or_scalar)``.
    """
    d = pixel_directions(height)
    frame = np.empty(d.shape, np.float32)
    frame[...] = np.where(d[..., 1:2] > 0, sky, background)
    for u, v, radius, value in discs:
        c = uv_to_direction(np.array(u), np.array(v))
        frame[(d @ c) > np.cos(radius)] += np.asarray(value, np.float32)
    return frame


def real_map(name: str, resolution: tuple[int, int]) -> np.ndarray:
    """The captured map ``name`` (or its stand-in, see the module docstring) resampled to
    ``(W, H)``."""
    from mi_tspenv.frameio import read_frame, resample

    folder_of_maps = data_dir()
    if folder_of_maps is not None and (folder_of_maps / name).is_file():
        return resample(read_frame(folder_of_maps / name), resolution)
    return resample(stand_in(name), resolution)


def turned(frame: np.ndarray, degrees: float) -> np.ndarray:
    """The frame turned about the vertical axis by ``degrees`` (linear interpolation)."""
    shift = degrees / 360.0 * frame.shape[1]
    i = int(np.floor(shift))
    f = shift - i
    a = np.roll(frame, -i, axis=1)
    b = np.roll(frame, -i - 1, axis=1)
    return ((1 - f) * a + f * b).astype(np.float32)
