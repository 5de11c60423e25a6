"""Where a render's error comes from: a run's lights kept in one band of rows of the map, one
light per pixel everywhere else (the coherence study's ``--error-bands``).

Rendering is linear in the lights, and one light per pixel is the coherence study's exact
reference (``pixels``). So a light set made of a run's own lights that lie in a band of rows
(each with its whole stratum, wherever the stratum reaches) and of the exact lights of every
other pixel renders with only those lights' error: its RMSE against ``pixels`` says how much
of the run's error they hold. Every light lies in one row, so bands that do not overlap split
a run's lights; the RMSE of a sum is not the sum of the RMSEs, so the bands' values do not add
up to the run's; nor do the E(t). The study scores ``tsp`` and its rivals against ``pixels``
(the baseline runs of its RMSE and E(t) targets,
:func:`~mi_tspenv.studies.coherence_study.check_targets`) this way.

Measured with it through pixel centres (Dec 25, main 7ab88f7, before the study's 4 x 4 grid of
rays a pixel, ``coherence_study.DEFAULT_SUBPIXELS``; ``python scripts/coherence_study.py --data
../shared/data --cases sunsky-spheres,hall-2deg --error-bands 0:28,28:32,32:36,36:64
--subpixels 1 --out results/coherence_bands``; rows of the 64-row map, the horizon between rows
31 and 32): on ``sunsky-spheres`` ``tsp``'s lights in the sky above row 28 score an RMSE of
0.0100 against STS's 0.0189 (its rival there) and those below row 36 0.0011 against 0.0071,
but those in the four rows on either side of the horizon 0.0145 and 0.0183 against 0.0086 and
0.0072. The RMSE target ``tsp`` misses there
(0.0292 against 0.0225) is lost at the horizon alone, where STS has more lights (88 a frame in
rows 28-35 against 74) in cells half as wide (3.0 columns against 5.4-5.7): what the glossy
spheres' rims, which reflect the horizon, resolve. On ``hall.hdr`` turning 2 degrees a frame,
whose E(t) target ``tsp`` meets by 5 % (0.00249 against STS's 0.00262), the four rows above
the horizon are the one band where the baselines flicker less (0.00116 against 0.00096 and
0.00108), again with cells narrower than ``tsp``'s (2.0 columns against 3.1). Through the
grid, which averages a rim pixel over the lights it reflects, ``tsp`` meets both targets
(``sunsky-spheres`` 0.01153 against STS's 0.01377; ``hall.hdr`` 0.00169 against 0.00217).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..lights import FrameLights, LightSet
from ..sphere import direction_to_pixel


def parse_bands(text: str, option: str = "--error-bands") -> tuple[tuple[int, int], ...]:
    """Bands of rows ``a:b`` (rows ``a .. b-1`` of the map, ``0 <= a < b``), comma-separated.

    Raises
    ------
    ValueError
        One line naming ``option`` for text that is not such a list, or a band twice.
    """
    bands = []
    for part in text.split(","):
        a, sep, b = part.partition(":")
        try:
            band = (int(a), int(b))
        except ValueError:
            band = None
        if not sep or band is None or not 0 <= band[0] < band[1]:
            raise ValueError(f"{option}: bands of rows a:b with 0 <= a < b, got {part!r}")
        if band in bands:
            raise ValueError(f"{option}: the band {part!r} is given twice")
        bands.append(band)
    return tuple(bands)


def band_name(band: tuple[int, int]) -> str:
    """``"a:b"``."""
    return f"{band[0]}:{band[1]}"


def check_bands(bands: Sequence[tuple[int, int]], height: int,
                option: str = "--error-bands") -> None:
    """Raise a one-line ValueError naming ``option`` when a band ends below a map of
    ``height`` rows."""
    for band in bands:
        if band[1] > height:
            raise ValueError(f"{option}: the band {band_name(band)} ends below the map's "
                             f"{height} rows")


def band_lights(frame: np.ndarray, fl: FrameLights, band: tuple[int, int]) -> FrameLights:
    """``fl``'s own lights that lie in rows ``band[0] .. band[1]-1`` (each light's direction
    in a pixel of those rows), with their strata, and one light per pixel
    (:func:`~mi_tspenv.studies.experiment.pixel_lights`) for every pixel of the other strata.
    Every light lies in one row, so bands that do not overlap split a run's lights.

    Parameters
    ----------
    frame
        ``(H, W, 3)`` radiance of the frame ``fl`` was sampled from.
    fl
        A run's lights of that frame, with their ``labels``.
    band
        ``(a, b)``: the rows, ``0 <= a < b <= H``.

    Returns
    -------
    FrameLights
        The kept strata first (their ids, directions, powers and solid angles as in ``fl``),
        then one light per remaining pixel in row-major order, ids after ``fl``'s largest;
        ``labels`` index them. Its total power is the frame's.

    Raises
    ------
    ValueError
        When ``fl`` has no labels (a method without regions).
    """
    from .experiment import pixel_lights

    if fl.labels is None:
        raise ValueError("band_lights: the run's lights have no strata (labels)")
    labels = np.asarray(fl.labels)
    lights = fl.lights
    keep = in_band(fl, band)
    kept = keep[labels]
    index = np.full(len(lights), -1, np.int64)
    index[keep] = np.arange(int(keep.sum()))
    rest = np.flatnonzero(~kept.ravel())
    exact = pixel_lights(frame).lights
    out = np.empty(labels.size, np.int32)
    out[kept.ravel()] = index[labels.ravel()[kept.ravel()]]
    out[rest] = int(keep.sum()) + np.arange(rest.size)
    first = int(lights.ids.max()) + 1 if len(lights) else 0
    ids = np.concatenate([lights.ids[keep], first + exact.ids[rest]])
    ls = LightSet(ids, np.concatenate([lights.directions[keep], exact.directions[rest]]),
                  np.concatenate([lights.power[keep], exact.power[rest]]),
                  np.concatenate([lights.solid_angle[keep], exact.solid_angle[rest]]))
    return FrameLights(ls, out.reshape(labels.shape))


def in_band(fl: FrameLights, band: tuple[int, int]) -> np.ndarray:
    """``(N,)`` bool: which of ``fl``'s lights lie in rows ``band[0] .. band[1]-1`` of a map
    of ``fl.labels``' rows (the row of the pixel holding each light's direction)."""
    row = direction_to_pixel(fl.lights.directions, fl.labels.shape[0])[0]
    return (row >= band[0]) & (row < band[1])


def band_shape(fl: FrameLights, band: tuple[int, int]) -> tuple[int, float]:
    """How many of ``fl``'s lights lie in the band (:func:`in_band`), and the mean number of
    the map's columns their strata span (0.0 for none)."""
    keep = in_band(fl, band)
    if not keep.any():
        return 0, 0.0
    labels = np.asarray(fl.labels)
    lab = labels.ravel()
    cols = np.broadcast_to(np.arange(labels.shape[1]), labels.shape).ravel()
    mine = keep[lab]
    pairs = np.unique(lab[mine] * labels.shape[1] + cols[mine])
    spans = np.bincount(pairs // labels.shape[1], minlength=keep.size)[keep]
    return int(keep.sum()), float(spans.mean())


def has_strata(results: Sequence[FrameLights]) -> bool:
    """Whether every frame of a run has strata (``labels``): a run without them (``hsw``'s
    points, a black frame's empty set) has no lights of a band to keep apart from the
    others' pixels, so the study leaves it out of the bands."""
    return all(r.labels is not None for r in results)


def band_runs(runs: dict[str, dict], names: Sequence[str], frames: Sequence[np.ndarray],
              band: tuple[int, int]) -> dict[str, dict]:
    """The runs ``names`` of ``runs`` with each frame's lights made by :func:`band_lights`,
    named ``<run>@<a:b>``."""
    out = {}
    for name in names:
        run = runs[name]
        out[f"{name}@{band_name(band)}"] = {
            **run, "variant": True,
            "results": [band_lights(f, r, band) for f, r in zip(frames, run["results"],
                                                                   strict=True)]}
    return out


def band_table(rows: Sequence[dict]) -> list[str]:
    """The report's section: per case, band and run (``tsp`` and its rivals against
    ``pixels``), the RMSE and E(t) against ``pixels`` with only that band's lights the run's
    own (``all``: the runs themselves). Empty without rows."""
    if not rows:
        return []
    out = ["## Error by band of rows", "",
           "RMSE and E(t) against one light per pixel of `tsp` and of its rivals for those "
           "targets, each with its own lights only where they lie in the band's rows of the "
           "map (with their strata) and one light per pixel elsewhere "
           "(`mi_tspenv/studies/error_bands.py`): how much of the run's error those lights "
           "hold (`all`: the run itself; the bands' values do not add up to it; a rival "
           "without strata, HSW, is left out). `lights`: "
           "the run's lights a frame in the band (`all`: in all), `columns`: the mean number "
           "of the map's columns their strata span (means over the frames).", "",
           "| case | rows | run | RMSE | E(t) | lights | columns |",
           "|---|---|---|---|---|---|---|"]
    for r in rows:
        cells = [f"{r[k]:.4g}" if r.get(k) is not None else "-" for k in ("rmse", "E")]
        cells += [f"{r[k]:.1f}" if r.get(k) is not None else "-" for k in ("lights", "columns")]
        out.append(f"| {r['case']} | {r['band']} | {r['run']} | {' | '.join(cells)} |")
    return [*out, ""]
