"""A target error that sets the light count: as few lights as keep the irradiance error below it.

``target_error`` asks for what a scene needs instead of a superpixel count and thresholds. The
error of a light set is the relative error of the **irradiance over the sphere of normals**,

    ``e = ||E_lights - E|| / ||E||``,  ``E(n) = integral of Y(w) max(0, n . w) dw``,

over ``N`` near-uniform normals (a Fibonacci sphere), ``E_lights(n) = sum_i P_i max(0, n . d_i)``
with ``P_i`` the luminous power of light ``i`` and ``d_i`` its direction: how well the lights
light a diffuse surface facing any way (no shadows). ``E`` is computed from the input frame's
pixels gathered into the pixels of a map of :data:`REFERENCE_ROWS` rows at most, each such
cell's power at its power's mean direction (:func:`irradiance_cells`; every pixel up to
512x256). (At the cells' centres -- the frame's area average, at 128 rows -- a small bright sun
was off by up to 0.5 %, which made that the floor of the error on ``sunsky``.) The splits rank
and cut strata on the cells of the working frame, the pixels the strata are made of.

After the merge-and-split of a frame, neighbouring strata are merged pairwise, the pair that
changes the irradiance least first, as long as the error stays at or below the target (a greedy
agglomeration: the error is a sum over merges, so the cheapest merges buy the most lights).
Pairs merged on the previous frame are tried first, and a new merge must keep the error below
:data:`NEW_MERGE_MARGIN` times the target, so the merged groups persist from frame to frame; a
group keeps the id of the member that led it on the previous frame while that member is in it
(else its most powerful member's). For the test, a merged light is placed where it will be made
(the centre of the pixel holding the union's luminance-weighted mean direction), and a merge
whose mean direction falls outside the union is not made; the lights themselves are then made
from the merged strata as usual (exact powers, a direction inside each). The merge-and-split's
own strata, and what it leaves for the next frame, are unchanged: the target only decides how
many of them are lit as one.

When those strata are already above the target, they are **split** instead
(:func:`split_to_target`): the stratum whose light is furthest from its own irradiance is cut
in two by a luminance-weighted 2-means of its pixel directions, and so on until the target is
met (at most :data:`SPLIT_LIMIT` times the strata, or ``max_lights``); the larger part keeps
the stratum's id and the other takes the id the same split gave on the previous frame. The
splits stop early where the error stops falling (its floor: :data:`FLOOR_WINDOW`,
:data:`FLOOR_GAIN`); ``stats["target_floor"]`` says so, and a warning when a frame first gets
there. So
the target is reached from either side: ``stats["target_merges"]`` or
``stats["target_splits"]`` says which way, and ``stats["irradiance_error"]`` how close the
lights made are.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field, replace
from functools import cache, cached_property, lru_cache

import numpy as np

from ..lights import LightSet
from ..sphere import (
    LUMINANCE,
    flat_solid_angles,
    label_adjacency,
    pixel_directions,
)
from .superpixels import fibonacci_directions

log = logging.getLogger(__name__)


@cache
def _target_kernels():
    """:mod:`._target_kernels`, imported on the first call (numba loads lazily) and kept."""
    from . import _target_kernels

    return _target_kernels


def _centre_table(centres: np.ndarray | None) -> tuple[np.ndarray, bool]:
    """What the target kernels take for the lights' pixel centres: ``(H * W, 3)`` float64
    directions and True, or a placeholder row and False when the lights keep their mean
    directions (``centres`` None)."""
    if centres is None:
        return np.zeros((1, 3)), False
    return np.ascontiguousarray(centres, np.float64).reshape(-1, 3), True


#: Rows (at most) of the cells the reference irradiance is computed from: every pixel of a
#: frame of up to 512x256 (against every pixel of a 1024x512 frame, cells of 256 rows differ by
#: 0.3e-5 to 3e-5, of 128 rows by 1e-5 to 1e-4, of 64 rows by up to 4e-4).
REFERENCE_ROWS = 256
#: A merge that was not made on the previous frame must keep the error at or below this
#: fraction of the target (one that was: at or below the target), so that a group is not
#: made and unmade from frame to frame by small changes of the error.
NEW_MERGE_MARGIN = 0.9
#: A split makes at most this many times the merge-and-split's strata (unless ``max_lights``).
SPLIT_LIMIT = 4
#: The splits stop at the error's floor: once there are ``n >= FLOOR_WINDOW k`` strata
#: (``k`` the merge-and-split's), when the splits from ``n / FLOOR_WINDOW`` to ``n`` strata
#: lowered the error by less than :data:`FLOOR_GAIN` of it (an error falling more slowly than
#: about ``n^-0.1``; a shorter window stops on the plateaus the curve has on its way down).
FLOOR_WINDOW = 1.5
FLOOR_GAIN = 0.04
#: Times the merges are made again against a lower target when the lights made from them are
#: above the target (see :func:`apply_target`).
ATTEMPTS = 3


@dataclass
class TargetParams:
    """Parameters of the target error.

    Attributes
    ----------
    target_error
        Largest relative irradiance error to keep (e.g. ``0.01``); None: no target, the
        merge-and-split's strata are the lights.
    error_normals
        Number of normals the irradiance error is measured over.
    """

    target_error: float | None = None
    error_normals: int = 256

    def __post_init__(self) -> None:
        if self.target_error is not None and not self.target_error > 0:
            raise ValueError(f"target_error: must be > 0 or None, got {self.target_error}")
        if int(self.error_normals) < 1:
            raise ValueError(f"error_normals: must be >= 1, got {self.error_normals}")


@dataclass
class TargetState:
    """What one frame's merges leave for the next.

    Attributes
    ----------
    group_of
        Stratum id -> id of its merged group.
    goal
        The target the merges or splits were made against (at most the target; see
        :func:`apply_target`).
    children
        Stratum id -> the ids its split parts took, in the order of the splits (the next
        frame's splits of that stratum take them again).
    floor
        The splits stopped at the error's floor (the target was below it).
    """

    group_of: dict[int, int] = field(default_factory=dict)
    goal: float | None = None
    children: dict[int, list[int]] = field(default_factory=dict)
    floor: bool = False


@lru_cache(maxsize=4)
def _cosines(n_normals: int, height: int) -> np.ndarray:
    """``(N, P)`` float32 ``max(0, n . w)`` of every normal and pixel centre of a ``height``
    map (cached, read-only)."""
    normals = fibonacci_directions(n_normals)
    cos = normals @ pixel_directions(height).reshape(-1, 3).T
    cos = np.maximum(cos, 0.0, out=cos).astype(np.float32)
    cos.setflags(write=False)
    return cos


@dataclass
class IrradianceCells:
    """The frame's luminous power gathered into the pixels (cells) of a coarser map, each at
    its power's mean direction: what the irradiance is computed from.

    Attributes
    ----------
    power
        ``(P,)`` ``sum(Y dOmega)`` of the frame's pixels whose centres lie in each cell.
    moments
        ``(P, 3)`` ``sum(Y dOmega w)`` over the same pixels.
    directions
        ``(P, 3)`` unit ``moments`` (the cell's centre where it is black).
    n_normals
        Number of Fibonacci normals of :attr:`cosines`.
    centres_of
        The rows of the map whose pixel centres ``directions`` are (their cosines are
        cached across frames), or None: directions of this frame.
    """

    power: np.ndarray
    moments: np.ndarray
    directions: np.ndarray
    n_normals: int
    centres_of: int | None = None

    @cached_property
    def cosines(self) -> np.ndarray:
        """``(N, P)`` float32 ``max(0, n . d)`` of every normal and cell direction (computed
        on first use: merges need only the moments)."""
        if self.centres_of is not None:
            return _cosines(self.n_normals, self.centres_of)
        normals = fibonacci_directions(self.n_normals).astype(np.float32)
        cos = normals @ self.directions.T.astype(np.float32)
        return np.maximum(cos, 0.0, out=cos)

    def irradiance(self) -> np.ndarray:
        """``(N,)`` the frame's irradiance at each normal."""
        return (self.cosines @ self.power.astype(np.float32)).astype(np.float64)


@lru_cache(maxsize=8)
def _cells_of(big: int, height: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """For the pixels of a ``big``-row map in the cells of a ``height``-row one: each pixel's
    cell ``(P,)``, the pixels in the order of their cells (a stable argsort), and the cells and
    pixel directions in that order, read-only and cached (they depend on the two sizes only;
    the sort was most of the cost of :func:`irradiance_cells` at 512x256)."""
    rows = np.minimum(((np.arange(big) + 0.5) * height / big).astype(np.int64), height - 1)
    cols = np.minimum(((np.arange(2 * big) + 0.5) * height / big).astype(np.int64),
                      2 * height - 1)
    cell = (rows[:, None] * (2 * height) + cols[None, :]).ravel()
    order = np.argsort(cell, kind="stable")
    out = (cell, order, cell[order], pixel_directions(big).reshape(-1, 3)[order])
    for a in out:
        a.setflags(write=False)
    return out


def irradiance_cells(frame: np.ndarray, height: int, n_normals: int) -> IrradianceCells:
    """:class:`IrradianceCells` of a ``height x 2 height`` map for ``frame`` ``(H, 2H, 3)``,
    ``H >= height``.

    Each pixel of the frame falls in the cell holding its centre. A cell's power is placed at
    its power's mean direction, not at the cell's centre: a point of power moved by ``d``
    radians changes the irradiance by about ``d`` relatively, so cell centres 1.4 degrees apart
    (128 rows) cost up to 0.5 % on a small bright sun (``sunsky``), the mean direction 1e-5
    (against every pixel of a 1024x512 frame; ``flame`` 1e-4). At ``H == height`` the cells
    are the pixels.
    """
    from ._strata_kernels import weighted_label_sums

    big = frame.shape[0]
    y = (frame.reshape(-1, 3).astype(np.float64) @ LUMINANCE) * flat_solid_angles(big)
    if big == height:
        dirs = pixel_directions(big).reshape(-1, 3)
        return IrradianceCells(y, y[:, None] * dirs, dirs, int(n_normals), height)
    cell, order, cell_sorted, dirs_sorted = _cells_of(big, height)
    n_cells = 2 * height * height
    power = np.bincount(cell, y, minlength=n_cells)
    moments = weighted_label_sums(cell_sorted, y[order], dirs_sorted, n_cells)
    norm = np.linalg.norm(moments, axis=1, keepdims=True)
    directions = np.where(norm > 0, moments / np.maximum(norm, 1e-300),
                          pixel_directions(height).reshape(-1, 3))
    return IrradianceCells(power, moments, directions, int(n_normals))


def reference_irradiance(frame: np.ndarray, n_normals: int,
                         rows: int = REFERENCE_ROWS) -> np.ndarray:
    """``(N,)`` irradiance of the frame's luminance at each of ``n_normals`` Fibonacci
    normals (from its :class:`IrradianceCells` at ``rows`` rows at most)."""
    return irradiance_cells(frame, min(int(rows), frame.shape[0]), n_normals).irradiance()


def relative_error(e: np.ndarray, ref: np.ndarray) -> float:
    """``||e - ref|| / ||ref||`` (0 for a black reference)."""
    norm = float(np.linalg.norm(ref))
    return float(np.linalg.norm(e - ref) / norm) if norm > 0 else 0.0


def light_set_error(frame: np.ndarray, lights, n_normals: int = 256,
                    rows: int = REFERENCE_ROWS) -> float:
    """Relative irradiance error of a :class:`~mi_tspenv.lights.LightSet` for the frame
    (reference from the frame at ``rows`` rows at most)."""
    normals = fibonacci_directions(int(n_normals))
    e = _lobes(lights.power @ LUMINANCE, lights.directions, normals).sum(axis=0)
    return relative_error(e, reference_irradiance(frame, n_normals, rows))


def _lobes(power: np.ndarray, dirs: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """``(K, N)`` irradiance of each light at each normal."""
    return np.maximum(dirs @ normals.T, 0.0) * power[:, None]


def merge_to_target(labels: np.ndarray, ids: np.ndarray, power: np.ndarray, dirs: np.ndarray,
                    moments: np.ndarray, centres: np.ndarray | None, ref: np.ndarray,
                    params: TargetParams, state: TargetState
                    ) -> tuple[np.ndarray, np.ndarray, dict, TargetState]:
    """Merge strata while the irradiance error stays at or below the target.

    Parameters
    ----------
    labels
        ``(h, w)`` int32 strata ``0 .. K-1``.
    ids
        ``(K,)`` their persistent ids.
    power, dirs
        ``(K,)`` luminous power and ``(K, 3)`` light direction of each.
    moments
        ``(K, 3)`` ``sum(Y dOmega w)`` over the pixels of each: a merged light's direction is
        placed at the centre of the pixel holding the normalised sum of its members' (the
        mean direction :func:`~mi_tspenv.lights.lights_from_labels` picks the pixel closest
        to: a direction changed by a pixel changes the error by up to 4e-3), and a merge
        whose mean direction falls outside the merged stratum is not made (its light would
        not be where the estimate put it).
    centres
        ``(h, w, 3)``: where the light of a stratum whose mean direction falls in each pixel
        is placed (the pixel's centre; above the working resolution, its anchor's:
        :func:`~mi_tspenv.tsp.resolution.anchor_directions`), or None: at the mean direction
        itself (``subpixel_directions``).
    ref
        ``(N,)`` the frame's irradiance at the normals (:func:`reference_irradiance`).
    params
        :class:`TargetParams` (``target_error`` set).
    state
        The previous frame's :class:`TargetState`.

    Returns
    -------
    labels : ndarray
        ``(h, w)`` int32 merged strata ``0 .. M-1``.
    ids : ndarray
        ``(M,)`` the id of each merged stratum (one of its members').
    stats : dict
        ``irradiance_error`` (after the merges), ``irradiance_error_before``,
        ``target_merges``, ``n_strata`` and ``n_strata_before_target``.
    state : TargetState
        For the next frame.
    """
    normals = fibonacci_directions(int(params.error_normals))
    k = ids.size
    own_power = np.asarray(power, np.float64)
    power = own_power.copy()
    mean = np.array(moments, np.float64)
    lobes = _lobes(power, dirs, normals)
    total = lobes.sum(axis=0)
    before = err = relative_error(total, ref)
    target = float(params.target_error)
    parent = np.arange(k)
    merges = 0
    pairs = label_adjacency(labels).astype(np.int64)  # i < j
    if err <= target and pairs.size:
        a, b = pairs[:, 0], pairs[:, 1]
        m = mean[a] + mean[b]
        norm = np.sqrt((m * m).sum(axis=1))
        d = np.where(norm[:, None] > 0, m / np.maximum(norm, 1e-300)[:, None], dirs[b])
        delta = (np.maximum(d @ normals.T, 0.0) * (power[a] + power[b])[:, None]
                 - lobes[a] - lobes[b])
        cost = np.sqrt((delta * delta).sum(axis=1))
        last = np.array([state.group_of.get(int(s), -1 - i)
                         for i, s in enumerate(ids.tolist())], np.int64)
        at, use_centres = _centre_table(centres)
        parent, total, err, merges = _target_kernels().greedy_merge(
            pairs, cost, last, power, mean, lobes, total, err, ref,
            np.ascontiguousarray(normals), labels.ravel().astype(np.int64), labels.shape[0],
            at, use_centres, target, NEW_MERGE_MARGIN)
    while True:  # every stratum to its group's root
        nxt = parent[parent]
        if np.array_equal(nxt, parent):
            break
        parent = nxt
    roots, group = np.unique(parent, return_inverse=True)
    # a group's id: that of its leader on the last frame if still in it, else of its most
    # powerful member (always one of its own members' ids, so unique)
    best = np.full(roots.size, -1)
    for s in np.argsort(-own_power, kind="stable").tolist():
        if best[group[s]] < 0:
            best[group[s]] = s
    led = np.array([state.group_of.get(int(s)) == int(s) for s in ids.tolist()], bool)
    for s in np.flatnonzero(led).tolist():
        lead = best[group[s]]
        if not led[lead] or own_power[s] > own_power[lead]:
            best[group[s]] = s
    new_ids = ids[best]
    new_state = TargetState({int(ids[s]): int(new_ids[group[s]]) for s in range(k)})
    stats = {"irradiance_error": err, "irradiance_error_before": before,
             "target_merges": merges, "target_splits": 0, "target_floor": False,
             "n_strata_before_target": k,
             "n_strata": int(roots.size)}
    return group[labels].astype(np.int32), new_ids, stats, new_state



def split_to_target(labels: np.ndarray, ids: np.ndarray, power: np.ndarray, dirs: np.ndarray,
                    cells: IrradianceCells, centres: np.ndarray | None, ref: np.ndarray,
                    params: TargetParams, state: TargetState, new_id, max_strata: int
                    ) -> tuple[np.ndarray, np.ndarray, dict, TargetState]:
    """Split strata until the irradiance error is at or below the target, or no longer falls.

    The stratum whose own light is furthest from its own irradiance (the norm over the normals
    of ``E_s - E_light``) is cut in two (a luminance-weighted 2-means of its pixel directions,
    started on the plane through their weighted mean across their widest spread, two Lloyd
    steps), each part lit by one light at its mean direction (placed as
    :func:`merge_to_target` places a merged one), and so on while the error is above the
    target, the split lowers it and there are fewer than ``max_strata`` strata. A split that
    does not lower the error is undone and that stratum left whole. The splits stop early
    when the error has reached its floor: when the last third of the strata
    (:data:`FLOOR_WINDOW`) lowered it by less than :data:`FLOOR_GAIN` of itself, more lights
    would not light much better (``stats["target_floor"]``; the splits made are kept).

    Parameters
    ----------
    labels, ids, power, dirs, centres, ref, params, state
        As for :func:`merge_to_target` (``power`` and ``dirs`` of the lights made).
    cells
        :class:`IrradianceCells` of the pixels of ``labels`` (``ref`` their irradiance).
    new_id
        ``new_id() -> int``: a fresh persistent id (for a part that had none on the last frame).
    max_strata
        Most strata to end with.

    Returns
    -------
    labels, ids, stats, state
        As for :func:`merge_to_target`; ``stats["target_splits"]`` counts the splits and
        ``stats["target_floor"]`` says whether they stopped at the error's floor. The part
        with more power keeps its stratum's id, the other takes the id the same split gave on
        the last frame (``state.children``), else a new one.
    """
    normals = fibonacci_directions(int(params.error_normals))
    h, w = labels.shape
    k = ids.size
    flat = labels.ravel()
    order = np.argsort(flat, kind="stable")
    starts = np.searchsorted(flat[order], np.arange(k + 1))
    power = np.asarray(power, np.float64)
    lobes = _lobes(power, dirs, normals)
    total = lobes.sum(axis=0)
    before = err = relative_error(total, ref)
    at, use_centres = _centre_table(centres)
    out, split_of, err, floor = _target_kernels().greedy_split(
        order, starts, power, lobes, total, err, ref, np.ascontiguousarray(normals),
        cells.cosines, cells.power, flat_solid_angles(h), np.ascontiguousarray(cells.directions),
        h, at, use_centres, float(params.target_error), int(max_strata), FLOOR_WINDOW,
        FLOOR_GAIN)
    # the parts' ids, split by split: the one the same split gave on the last frame, else new
    new_ids = [int(s) for s in ids.tolist()]
    used = set(new_ids)
    count = {s: 0 for s in new_ids}
    children: dict[int, list[int]] = {}
    for i in split_of.tolist():
        parent = new_ids[i]
        prev = state.children.get(parent, [])
        n_done = count.get(parent, 0)
        child = prev[n_done] if n_done < len(prev) and prev[n_done] not in used else new_id()
        used.add(child)
        count[parent] = n_done + 1
        children.setdefault(parent, []).append(child)
        new_ids.append(child)
    splits = int(split_of.size)
    stats = {"irradiance_error": err, "irradiance_error_before": before, "target_merges": 0,
             "target_splits": splits, "target_floor": bool(floor), "n_strata_before_target": k,
             "n_strata": len(new_ids)}
    return (out.reshape(h, w), np.array(new_ids, dtype=ids.dtype), stats,
            TargetState({s: s for s in new_ids}, children=children))


def apply_target(frame: np.ndarray, labels: np.ndarray, ids: np.ndarray, params: TargetParams,
                 state: TargetState, make, centres: np.ndarray | None, new_id=None,
                 max_lights: int | None = None, source: np.ndarray | None = None
                 ) -> tuple[np.ndarray, LightSet, dict, TargetState]:
    """:func:`merge_to_target` or :func:`split_to_target` of a frame's strata, checked with the
    lights they make.

    Parameters
    ----------
    frame
        ``(h, 2h, 3)`` the frame the strata are of (the working frame).
    labels, ids
        Its strata and their ids.
    params, state
        :class:`TargetParams` (``target_error`` set) and the previous :class:`TargetState`.
    make
        ``make(labels, ids) -> (labels, LightSet)``: the strata and lights the sampler makes
        of strata of ``frame`` (at the input resolution).
    centres
        Where a light falling in each pixel of ``frame`` is made (see
        :func:`merge_to_target`).
    new_id
        ``new_id() -> int``: a fresh persistent id, for split parts (None: strata are never
        split, only merged).
    max_lights
        Most lights a split may make (None: :data:`SPLIT_LIMIT` times the strata).
    source
        The input frame the lights are made from (``(H, 2H, 3)``, ``H >= h``; None:
        ``frame``): the irradiance is computed from its pixels (:func:`reference_irradiance`),
        and the splits from them gathered into the pixels of ``frame``
        (:func:`irradiance_cells`).

    Returns
    -------
    labels, lights, stats, state
        The strata and lights made, ``stats`` of :func:`merge_to_target` or
        :func:`split_to_target` (with ``irradiance_error`` the error of the lights made) and
        the state for the next frame.

    Notes
    -----
    When the merge-and-split's own lights are at or below the target, strata are merged;
    above it, split. The lights made can light a little differently from the estimate. So
    their error is measured, and when it is above the target the merges or splits are made
    again against a proportionally lower goal (up to :data:`ATTEMPTS` times; then merges are
    not made, and the last splits are kept: the most lights the limit allows). The goal
    carries over to the next frame (and rises back towards the target by 5 % a frame while
    the lights made stay below 90 % of it), so the count does not jump between frames that
    need a lower goal and frames that do not. When the splits stop at the error's floor
    (:func:`split_to_target`), the target is below what the lights can reach: those lights
    are kept, the goal is not lowered, and a frame at the floor after one that was not is
    logged (a warning of the ``mi_tspenv.tsp.target`` logger; ``stats["target_floor"]`` on
    every such frame).
    """
    from ._strata_kernels import weighted_label_sums

    target = float(params.target_error)
    n_normals = int(params.error_normals)
    normals = fibonacci_directions(n_normals)
    h = frame.shape[0]
    source = frame if source is None else source
    cells = irradiance_cells(source, h, n_normals)
    rows = min(REFERENCE_ROWS, source.shape[0])
    ref = (cells if rows == h else irradiance_cells(source, rows, n_normals)).irradiance()
    full, lights = make(labels, ids)
    power = lights.power @ LUMINANCE

    def error(ls: LightSet) -> float:
        return relative_error(_lobes(ls.power @ LUMINANCE, ls.directions, normals).sum(0), ref)

    goal = target if state.goal is None else min(target, state.goal)
    start = error(lights)
    if start > target and new_id is not None:
        fresh: list[int] = []  # the new ids of the first attempt, taken again by the next
        taken = [0]

        def new_id_once() -> int:
            if taken[0] == len(fresh):
                fresh.append(int(new_id()))
            taken[0] += 1
            return fresh[taken[0] - 1]

        limit = SPLIT_LIMIT * int(ids.size) if max_lights is None else int(max_lights)
        for attempt in range(ATTEMPTS):
            taken[0] = 0
            split, new_ids, stats, new_state = split_to_target(
                labels, ids, power, lights.directions, cells, centres, ref,
                replace(params, target_error=goal), state, new_id_once, limit)
            if stats["target_splits"] == 0:
                break
            out, made = make(split, new_ids)
            err = error(made)
            if stats["target_floor"] and err > target:
                stats["irradiance_error"] = err
                new_state.goal, new_state.floor = goal, True
                if not state.floor:
                    log.warning("target_error %g is below the error's floor: the splits "
                                "stopped at %d lights, error %.5f", target, len(made), err)
                return out, made, stats, new_state
            if err <= target or attempt == ATTEMPTS - 1:
                stats["irradiance_error"] = err
                new_state.goal = goal if err > 0.9 * target else min(target, 1.05 * goal)
                return out, made, stats, new_state
            goal *= 0.9 * target / err
    elif start <= target:
        moments = weighted_label_sums(labels.ravel().astype(np.int64),
                                      np.ones(labels.size), cells.moments, ids.size)
        for _ in range(ATTEMPTS):
            merged, new_ids, stats, new_state = merge_to_target(
                labels, ids, power, lights.directions, moments, centres, ref,
                replace(params, target_error=goal), state)
            if stats["target_merges"] == 0:
                break
            out, made = make(merged, new_ids)
            err = error(made)
            if err <= target:
                stats["irradiance_error"] = err
                new_state.goal = goal if err > 0.9 * target else min(target, 1.05 * goal)
                return out, made, stats, new_state
            goal *= 0.9 * target / err
    stats = {"irradiance_error": start, "irradiance_error_before": start,
             "target_merges": 0, "target_splits": 0, "target_floor": False,
             "n_strata_before_target": int(ids.size), "n_strata": int(ids.size)}
    return full, lights, stats, TargetState({int(s): int(s) for s in ids.tolist()}, goal)
