"""Shape checks shared by the scenario tests and their distributed twins (positions
(N, 3) [m])."""

from __future__ import annotations

import math

import numpy as np


def angular_gaps(p, centre=(0.0, 0.0)):
    """The angles between neighbours around ``centre`` in the x-y plane [rad], (N,)."""
    a = np.sort(np.arctan2(p[:, 1] - centre[1], p[:, 0] - centre[0]))
    return np.diff(np.concatenate([a, [a[0] + 2 * math.pi]]))


def cluster(p, link: float) -> tuple[float, int]:
    """(the largest nearest-neighbour distance [m], how many agents agent 0 reaches through
    links shorter than ``link``): one cluster when the first is < link and the second N."""
    d = np.linalg.norm(p[:, None] - p[None], axis=-1)
    np.fill_diagonal(d, np.inf)
    seen, todo = {0}, [0]
    while todo:
        for j in np.nonzero(d[todo.pop()] < link)[0]:
            if int(j) not in seen:
                seen.add(int(j))
                todo.append(int(j))
    return float(d.min(axis=1).max()), len(seen)
