"""Greedy k-center (farthest-point) partition of directions on the sphere.

This is the 2-approximation of the k-center problem that structured importance sampling
(Agarwal et al. 2003) and the paper's split step (Eq. 7) cite as Hochbaum and Shmoys (1985):
pick a first center, then repeatedly the point farthest from every center chosen so far, and
give each point to its nearest center. (Hochbaum-Shmoys' own algorithm reaches the same bound
through bottleneck thresholding; the farthest-point form, Gonzalez 1985, is the one graphics
papers use and the one written here.)

Choices the papers leave open:

- Distance: the chord (equivalently the angle: both are monotone in ``1 - a.b``), so with no
  weights the greedy step is ``argmin`` of the best dot product.
- Weights: the greedy step maximises ``weight * chord distance`` (the weighted k-center
  objective); when every remaining weighted distance is 0 it falls back to the plain distance.
- First center: the point closest to the (weighted) mean direction, among the points of positive
  weight when weights are given -- deterministic and central, where Hochbaum-Shmoys take an
  arbitrary point; seeds, when given, come first instead.
- Ties: the lowest point index; a point equidistant from two centers goes to the earlier one.
"""

from __future__ import annotations

import numpy as np


def kcenter_partition(
    dirs: np.ndarray,
    weights: np.ndarray | None,
    k: int,
    seeds: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Partition directions into ``k`` clusters by greedy farthest-point k-center.

    Parameters
    ----------
    dirs
        ``(P, 3)`` unit vectors.
    weights
        ``(P,)`` non-negative weights, or None for the plain (geometric) k-center.
    k
        Number of clusters wanted (at least 1).
    seeds
        ``(m, 3)`` optional directions to start from: each is snapped to the nearest point of
        ``dirs`` and used as a center, in order, before any farthest point is added (duplicates
        are skipped; at most ``k`` are used). Useful to keep the centers of the last frame.

    Returns
    -------
    assignment : ndarray
        ``(P,)`` int64: for each point, the index (into ``centers``) of its nearest center.
    centers : ndarray
        ``(k',)`` int64 indices into ``dirs`` of the centers, in the order chosen; ``k' = k``
        unless ``dirs`` holds fewer than ``k`` distinct directions. Each center is assigned to
        itself.

    Raises
    ------
    ValueError
        When ``dirs`` is empty or ``k < 1``.
    """
    pts = np.ascontiguousarray(np.asarray(dirs, dtype=np.float64).reshape(-1, 3))
    n_pts = pts.shape[0]
    if n_pts == 0:
        raise ValueError("kcenter_partition: no points")
    if int(k) < 1:
        raise ValueError(f"kcenter_partition: k must be >= 1, got {k}")
    k = min(int(k), n_pts)
    w = None if weights is None else np.maximum(np.asarray(weights, dtype=np.float64), 0.0)
    seeds = (np.empty((0, 3)) if seeds is None
             else np.ascontiguousarray(np.asarray(seeds, dtype=np.float64).reshape(-1, 3)))
    from ._kcenter_kernels import partition

    return partition(pts, np.empty(0) if w is None else np.ascontiguousarray(w), w is not None,
                     k, seeds)
