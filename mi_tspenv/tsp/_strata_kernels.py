"""Compiled kernels (numba) of :mod:`mi_tspenv.tsp.strata`: per-label weighted sums.

The rules every kernel module follows (bit for bit what the numpy code it replaced computed,
imported lazily, cached on disk) are in ``docs/architecture.md``.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def weighted_label_sums(lab: np.ndarray, w: np.ndarray, vals: np.ndarray,
                        n: int) -> np.ndarray:
    """``(n, 3)`` sums of ``w * vals[:, j]`` per label: ``numpy.bincount(lab, w * vals[:, j],
    minlength=n)`` for every column ``j`` of ``vals`` ``(P, 3)`` in one pass.

    A run of pixels of one label is summed in registers, onto that label's running sum, so
    the additions are those of ``bincount``, in its order.
    """
    out = np.zeros((n, 3))
    if lab.size == 0:
        return out
    cur = lab[0]
    s0 = s1 = s2 = 0.0
    for i in range(lab.size):
        lb = lab[i]
        if lb != cur:
            out[cur, 0], out[cur, 1], out[cur, 2] = s0, s1, s2
            cur = lb
            s0, s1, s2 = out[cur, 0], out[cur, 1], out[cur, 2]
        wi = w[i]
        s0 += wi * vals[i, 0]
        s1 += wi * vals[i, 1]
        s2 += wi * vals[i, 2]
    out[cur, 0], out[cur, 1], out[cur, 2] = s0, s1, s2
    return out
