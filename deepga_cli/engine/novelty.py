"""Novelty: how far a behaviour is from what the search has already seen (Lehman & Stanley 2011).

Such et al. 2018 (Sec. 4.3, SI Algorithm 2): a policy's behaviour
characteristic (BC) is a short vector, on the Hard Maze its final (x, y);
behavioural distance is the squared Euclidean distance; the novelty of a
policy is the mean distance to its k (25) nearest neighbours among the current
population and the archive, itself excluded.  Exact nearest neighbours come
from scipy's k-d tree, so the cost stays O(n log n) at the paper's 20,000
individuals and an archive of thousands.
"""

from __future__ import annotations

import numpy as np


def novelty(points: np.ndarray, archive: np.ndarray, k: int) -> np.ndarray:
    """Novelty of each row of `points` against `points` and `archive` (float64, one value per point).

    Args:
        points: (n, d) behaviours of the population (the carried-over
            individual included); each is scored against all the others.
        archive: (a, d) archived behaviours (a may be 0).
        k: neighbours averaged; with fewer than k others, all of them.

    Squared Euclidean distances; a point's own entry is excluded once (a
    duplicate behaviour elsewhere still counts, at distance 0).
    """
    points = np.asarray(points, dtype=np.float64)
    archive = np.asarray(archive, dtype=np.float64).reshape(-1, points.shape[1])
    every = np.concatenate([points, archive])
    others = len(every) - 1
    if others <= 0:
        return np.zeros(len(points))
    kk = min(k, others) + 1  # +1: the query point finds itself at distance 0
    from scipy.spatial import cKDTree

    dist, _ = cKDTree(every).query(points, k=kk)
    dist = np.asarray(dist, dtype=np.float64).reshape(len(points), kk)
    # Sorted ascending, so column 0 is a zero: the point itself (or an equal twin, the same distance).
    return np.mean(dist[:, 1:] ** 2, axis=1)
