"""Spatio-temporal sampling of environment sequences (Wan, Mak, Wong, Leung 2011), offline.

The whole sequence is one volume, space (the sphere, through the equal-area octahedral map of
:mod:`.q2tree`) times time (the frames). The volume is stratified by a kd-tree: the cell of
largest importance is split, across time where its content changes and across space otherwise.
A cell is a spatial region held over a range of frames; it is one light in each of those frames,
with the same direction and the same id throughout, and the power of each frame's integral over
the region (energy is conserved per frame). A light that can keep its place over many frames is
what makes the method temporally coherent; it needs the whole sequence (offline).

Choices where the paper is silent, or where this implementation departs from it:

- Space: the binary equal-area tree of the q2-tree (quadtree levels as two half steps, a pixel
  belonging to the cell of its centre, a cell split only when both halves hold a pixel).
- Importance of a cell: its energy per frame (luminance times solid angle, averaged over its
  frames); the cell of largest importance is taken first.
- Content change: the cell's four sub-cells two half-levels down are its coarse content, taken
  as their *shares* of the cell's energy in each frame (``change="shape"``); the relative mean
  absolute deviation over time of the shares, ``V``, is compared with ``temporal_threshold``
  (0.1). Above it the cell is split in time at the frame that best separates the content (the
  two-segment least-squares change point of the shares); below it, in space. A static run of
  frames has ``V = 0`` and is never cut inside. A change confined to one spatial half (the
  other half's ``V`` is under the threshold) is split in space first, so the static half keeps
  its lights across the change and the cut in time is made lower down, around the change.
- Why shares, and 0.1 (tuned to the paper's intent: strata that persist over segments of
  time). A light's power is each frame's exact integral over its region, so a region whose
  radiance only scales (a fire flickering, a lamp dimming) keeps a good light without a cut; a
  cut is needed where the distribution *inside* the cell moves. The earlier reading compared
  the sub-cells' energies themselves (``change="energy"``) with 0.05: any flicker above 5 %
  cut every cell in time, and on ``flame`` (128x64, 24-30 frames, tsp's per-frame counts) a
  cell lasted 1.5 frames on average, re-stratifying almost every frame. Measured there with
  ``mean_cell_frames`` (the mean over frames of the mean span of the frame's cells; per-frame
  / constant budget): energy 0.05: 1.6 / 1.5 (flame), 4.0 / 4.1 (room), 1.5 / 1.6 (sunsky);
  shares 0.1: 5.5 / 5.6, 9.5 / 10.5, 2.5 / 3.8. Against one light per pixel (E(t), RMSE, tsp's
  constant budget) 0.1 lowered E(t) on all three (flame 0.0016 -> 0.0014, room 0.0092 ->
  0.0073, sunsky 0.0059 -> 0.0049) for an RMSE 5-7 % higher; 0.2 lasts longer still but
  costs more RMSE on ``room`` and more E(t) there; 0.4 breaks ``room``
  (``python scripts/coherence_study.py`` reports the old setting beside the new one).
- Importance of a cell is not changed by that tuning: the text of Wan et al. 2011 was not at
  hand here to check its exact importance metric, so this is our choice, stated as such.
- Budgets: ``n_lights`` is a per-frame list (or an int for every frame; None: ``default_lights``
  = 64). A spatial split adds a light to every frame of the cell, so it is made only while all
  of them are under budget; a cell whose frames are partly at budget is first split in time at a
  boundary between full and not-full frames (the one that best separates the content). Every
  frame gets exactly its budget (unless it runs out of pixels). Per-frame budgets that vary
  therefore cost temporal coherence.
- Frames with no energy, or a budget of 0, get no light (labels None) and cut the sequence: no
  cell spans them.
- Direction of a cell: the pixel of its region closest to the luminance-weighted mean direction
  over all its frames, so it is inside the region in every frame and constant over the cell.
- Ids: one per cell, given in order of the cells' first frame and position, persistent over the
  cell's frames, never reused.
- Timings: the build is one pass over the whole sequence; each frame's ``timings_ms`` holds its
  share of it (``build``, the total divided by the number of frames) and its own ``lights``.
"""

from __future__ import annotations

import heapq
import time

import numpy as np

from ..lights import FrameLights, LightSet, lights_from_labels
from ..methods import register_offline
from ..sphere import luminance, pixel_directions, row_solid_angles
from ._common import OCTA_DEPTH, IdSource, OctaTree, check_budget

Node = tuple[int, int]


def _children(node: Node) -> tuple[Node, Node]:
    d, p = node
    return (d + 1, 2 * p), (d + 1, 2 * p + 1)


def _sub_nodes(tree: OctaTree, node: Node) -> list[Node]:
    """The node's descendants two half-levels down (fewer at the depth limit)."""
    d, p = node
    if d + 2 <= OCTA_DEPTH:
        return [(d + 2, 4 * p + i) for i in range(4)]
    if d + 1 <= OCTA_DEPTH:
        return list(_children(node))
    return [node]


def _change_point(x: np.ndarray, allowed: np.ndarray | None = None) -> tuple[int, float]:
    """Best two-segment least-squares split of a ``(T, K)`` series.

    Returns
    -------
    k : int
        Split index in ``1 .. T-1`` (the second segment starts at ``k``).
    cost : float
        Its within-segment sum of squares.
    """
    t = x.shape[0]
    c1 = np.cumsum(x, axis=0)
    c2 = np.cumsum(x * x, axis=0)
    k = np.arange(1, t)
    n_left = k[:, None].astype(np.float64)
    n_right = (t - k)[:, None].astype(np.float64)
    s_left, q_left = c1[:-1], c2[:-1]
    s_right, q_right = c1[-1] - c1[:-1], c2[-1] - c2[:-1]
    cost = ((q_left - s_left**2 / n_left) + (q_right - s_right**2 / n_right)).sum(axis=1)
    cost = np.maximum(cost, 0.0)
    if allowed is not None:
        cost = np.where(allowed, cost, np.inf)
    i = int(np.argmin(cost))
    return int(k[i]), float(cost[i])


class _Run:
    """The kd-tree over one run of active frames."""

    def __init__(
        self,
        tree: OctaTree,
        energy_sorted: np.ndarray,
        budgets: np.ndarray,
        temporal_threshold: float,
        change: str = "shape",
    ) -> None:
        self.tree = tree
        self.cs = np.zeros((energy_sorted.shape[0], energy_sorted.shape[1] + 1))
        np.cumsum(energy_sorted, axis=1, out=self.cs[:, 1:])
        self.budgets = budgets
        self.count = np.ones(budgets.size, dtype=np.int64)
        self.tau = float(temporal_threshold)
        self.change = change
        self.stats = {"time_splits": 0, "forced_time_splits": 0, "space_splits": 0}

    def node_energy(self, node: Node, t0: int, t1: int) -> np.ndarray:
        lo, hi = self.tree.span(node)
        return self.cs[t0:t1, hi] - self.cs[t0:t1, lo]

    def sub_energy(self, node: Node, t0: int, t1: int) -> np.ndarray:
        """``(frames, 4)`` energies of the node's sub-cells two half-levels down."""
        subs = _sub_nodes(self.tree, node)
        return np.stack([self.node_energy(s, t0, t1) for s in subs], axis=1)

    def content(self, node: Node, t0: int, t1: int) -> np.ndarray:
        """``(frames, 4)`` content of the node's sub-cells: their energies (``change="energy"``)
        or their shares of the node's energy in each frame (``"shape"``; a frame with no energy
        in the node has no share)."""
        sub = self.sub_energy(node, t0, t1)
        if self.change == "energy":
            return sub
        tot = sub.sum(axis=1, keepdims=True)
        return np.divide(sub, tot, out=np.zeros_like(sub), where=tot > 0.0)

    def variation(self, node: Node, t0: int, t1: int) -> float:
        """Relative mean absolute deviation over time of the sub-cells' content."""
        sub = self.content(node, t0, t1)
        tot = float(sub.sum())
        return float(np.abs(sub - sub.mean(axis=0)).sum() / tot) if tot > 0.0 else 0.0

    def priority(self, cell) -> tuple:
        t0, t1, node = cell
        e = float(self.node_energy(node, t0, t1).mean())
        return (-e, t0, node[0], node[1], t1)

    def run(self) -> list[tuple[int, int, Node]]:
        n_frames = self.budgets.size
        heap = []
        root = (0, n_frames, (0, 0))
        heapq.heappush(heap, (self.priority(root), root))
        final: list[tuple[int, int, Node]] = []
        while heap:
            _, cell = heapq.heappop(heap)
            t0, t1, node = cell
            span = t1 - t0
            full = self.count[t0:t1] >= self.budgets[t0:t1]
            can_split = not full.any() and self.tree.splittable(node)
            if span >= 2 and self.variation(node, t0, t1) > self.tau:
                # a change confined to one half is left to that half: split in space first
                localized = (
                    can_split
                    and min(self.variation(ch, t0, t1) for ch in _children(node)) <= self.tau
                )
                if not localized:
                    k, _ = _change_point(self.content(node, t0, t1))
                    self._push_time(heap, cell, t0 + k)
                    self.stats["time_splits"] += 1
                    continue
            if can_split:
                self.count[t0:t1] += 1
                for ch in _children(node):
                    c = (t0, t1, ch)
                    heapq.heappush(heap, (self.priority(c), c))
                self.stats["space_splits"] += 1
                continue
            if not full.any():
                final.append(cell)
                continue
            if full.all():
                final.append(cell)
                continue
            # split in time between full and not-full frames
            allowed = full[1:] != full[:-1]
            k, _ = _change_point(self.content(node, t0, t1), allowed)
            self._push_time(heap, cell, t0 + k)
            self.stats["forced_time_splits"] += 1
        return final

    def _push_time(self, heap, cell, k: int) -> None:
        t0, t1, node = cell
        for c in ((t0, k, node), (k, t1, node)):
            heapq.heappush(heap, (self.priority(c), c))


def _budgets(n_lights, n_frames: int, default_lights: int) -> np.ndarray:
    if n_lights is None:
        return np.full(n_frames, check_budget(default_lights, "default_lights"), dtype=np.int64)
    if np.isscalar(n_lights):
        return np.full(n_frames, check_budget(n_lights), dtype=np.int64)
    b = [int(x) for x in n_lights]
    if len(b) != n_frames:
        raise ValueError(f"n_lights: {len(b)} budgets for {n_frames} frames")
    if any(x < 0 for x in b):
        raise ValueError("n_lights: budgets must be >= 0")
    return np.asarray(b, dtype=np.int64)


@register_offline("sts")
def sts(
    frames: list[np.ndarray],
    n_lights: list[int] | int | None = None,
    *,
    default_lights: int = 64,
    temporal_threshold: float = 0.1,
    change: str = "shape",
) -> list[FrameLights]:
    """Spatio-temporal sampling of a whole sequence.

    Parameters
    ----------
    frames
        The frames, ``(H, 2H, 3)`` each, all of one resolution.
    n_lights
        Per-frame budgets (a list), one budget for all frames (an int), or None
        (``default_lights`` for every frame).
    default_lights
        The budget when ``n_lights`` is None.
    temporal_threshold
        Relative content change of a cell above which it is split in time.
    change
        What a cell's content is: ``"shape"`` (default), the shares of its sub-cells in its
        energy, frame by frame; ``"energy"``, their energies.

    Returns
    -------
    list of FrameLights
        One per frame; see the module docstring.

    Raises
    ------
    ValueError
        When the frames differ in resolution or the budgets are malformed.
    """
    t_start = time.perf_counter()
    n_frames = len(frames)
    if n_frames == 0:
        return []
    h = frames[0].shape[0]
    for i, f in enumerate(frames):
        if f.shape != frames[0].shape:
            raise ValueError(
                f"frame {i}: resolution {f.shape[1]}x{f.shape[0]} differs from "
                f"frame 0's {frames[0].shape[1]}x{frames[0].shape[0]}"
            )
    budgets = _budgets(n_lights, n_frames, default_lights)
    if change not in ("shape", "energy"):
        raise ValueError(f"change: {change!r} is not 'shape' or 'energy'")
    tree = OctaTree(h)
    sa = row_solid_angles(h)
    energy = np.empty((n_frames, tree.n_pixels))
    for i, f in enumerate(frames):
        energy[i] = (np.maximum(luminance(f), 0.0) * sa[:, None]).ravel()[tree.order]
    active = (energy.sum(axis=1) > 0.0) & (budgets > 0)
    # runs of active frames
    runs = []
    t = 0
    while t < n_frames:
        if not active[t]:
            t += 1
            continue
        t1 = t
        while t1 < n_frames and active[t1]:
            t1 += 1
        runs.append((t, t1))
        t = t1
    cells: list[tuple[int, int, Node]] = []
    run_stats = {"time_splits": 0, "forced_time_splits": 0, "space_splits": 0}
    for r0, r1 in runs:
        run = _Run(tree, energy[r0:r1], budgets[r0:r1], temporal_threshold, change)
        for c0, c1, node in run.run():
            cells.append((c0 + r0, c1 + r0, node))
        for k, v in run.stats.items():
            run_stats[k] += v
    # ids and directions, once per cell
    cells.sort(key=lambda c: (c[0], c[2][1] << (OCTA_DEPTH - c[2][0]), c[1]))
    ids = IdSource().take(len(cells))
    dirs_sorted = pixel_directions(h).reshape(-1, 3)[tree.order]
    directions = np.zeros((len(cells), 3))
    for i, (c0, c1, node) in enumerate(cells):
        lo, hi = tree.span(node)
        wgt = energy[c0:c1, lo:hi].sum(axis=0)
        d = dirs_sorted[lo:hi]
        if not wgt.sum() > 0.0:
            wgt = sa[tree.order[lo:hi] // (2 * h)]
        mean = wgt @ d
        norm = np.linalg.norm(mean)
        j = int(np.argmax(d @ (mean / norm))) if norm > 1e-12 else 0
        directions[i] = d[j]
    build_ms = (time.perf_counter() - t_start) * 1e3
    out: list[FrameLights] = []
    starts = np.array([c[0] for c in cells], dtype=np.int64)
    ends = np.array([c[1] for c in cells], dtype=np.int64)
    for t in range(n_frames):
        t0 = time.perf_counter()
        if not active[t]:
            out.append(
                FrameLights(
                    LightSet.empty(),
                    None,
                    {"black_frame": bool(energy[t].sum() <= 0.0), "n_cells": 0},
                    {"build": build_ms / n_frames},
                )
            )
            continue
        sel = np.flatnonzero((starts <= t) & (ends > t))
        nodes = [cells[i][2] for i in sel]
        labels = tree.labels(nodes)
        lights = lights_from_labels(frames[t], labels, ids[sel], directions[sel])
        spans = ends[sel] - starts[sel]
        stats = {
            "n_cells": int(sel.size),
            "cells_total": len(cells),
            "mean_cell_frames": float(spans.mean()),
            **run_stats,
        }
        lights_ms = (time.perf_counter() - t0) * 1e3
        timings = {
            "build": build_ms / n_frames,
            "lights": lights_ms,
            "total": build_ms / n_frames + lights_ms,
        }
        out.append(FrameLights(lights, labels, stats, timings))
    return out
