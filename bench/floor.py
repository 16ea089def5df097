"""The enumeration floor the benches compare a run with: eq. (2) evaluated once on every
3-subset of a band, in one parallel numba pass, nothing else (no validity, no pruning)."""
import numpy as np
from numba import njit, prange

from pipeline.search.measure import FASTMATH, pair_squares, row_of


@njit(parallel=True, cache=True, fastmath=FASTMATH)
def floor_pass(points):
    """The enumeration floor: evaluate eq. (2) on every 3-subset once, nothing else.

    Returns the largest value so the work cannot be optimised away.
    """
    n = points.shape[0]
    x = np.ascontiguousarray(points[:, 0])
    y = np.ascontiguousarray(points[:, 1])
    z = np.ascontiguousarray(points[:, 2])
    best = np.zeros(n)
    for t in prange((n + 1) // 2):
        for side in range(2):
            i = row_of(np.int64(t), side, np.int64(n))
            if i < 0:
                continue
            m = 0.0
            for j in range(i + 1, n):
                ax, ay, az = pair_squares(x, y, z, i, j)
                for k in range(j + 1, n):
                    dxik = x[i] - x[k]
                    dyik = y[i] - y[k]
                    dzik = z[i] - z[k]
                    dxjk = x[j] - x[k]
                    dyjk = y[j] - y[k]
                    dzjk = z[j] - z[k]
                    vx = ax + dxik * dxik + dxjk * dxjk
                    vy = ay + dyik * dyik + dyjk * dyjk
                    vz = az + dzik * dzik + dzjk * dzjk
                    v = np.sqrt(vx * vx + vy * vy + vz * vz) * (1.0 / 9.0)
                    m = max(m, v)
            best[i] = m
    return best.max()
