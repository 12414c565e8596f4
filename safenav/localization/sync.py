"""Association of two trajectories by timestamp (nearest stamp within ``max_diff_s``).

Same rule as evo's ``associate_trajectories`` (nearest-time): the trajectory
with fewer poses is the base (the estimate when both have as many); each of
its stamps is paired with the nearest stamp of the other if
``|Δt| ≤ max_diff_s`` (a tie goes to the earlier stamp). A pose of the longer
trajectory may be used more than once.

Repeated timestamps (two poses at one time) are paired as evo pairs them:
a repeated base stamp makes two pairs; in the other trajectory a stamp equal
to or after the repeated time goes to the later of the two poses, a stamp
before it to the earlier one (binary search with ``side="right"``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from safenav.errors import TrajectoryError
from safenav.localization.trajectory import Trajectory

IntArray = NDArray[np.int64]

MIN_PAIRS = 3


@dataclass(frozen=True)
class Association:
    """Index pairs: ``reference[i_ref[k]]`` goes with ``estimate[i_est[k]]``."""

    i_ref: IntArray
    i_est: IntArray
    max_diff_s: float

    def __len__(self) -> int:
        return int(self.i_ref.size)


def nearest_indices(
    base_s: NDArray[np.float64], other_s: NDArray[np.float64], max_diff_s: float
) -> tuple[IntArray, IntArray]:
    """For each ``base_s[k]`` the nearest ``other_s[j]`` with ``|Δt| ≤ max_diff_s``.

    Both arrays sorted. Returns the kept base indices and their partners.
    """
    j = np.searchsorted(other_s, base_s, side="right")
    j = np.minimum(j, other_s.size - 1)
    d_ub = other_s[j] - base_s
    jl = np.maximum(j - 1, 0)
    d_lb = np.where(j > 0, base_s - other_s[jl], np.inf)
    use_ub = (d_ub <= max_diff_s) & (d_ub < d_lb) & (d_ub >= 0)
    use_lb = ~use_ub & (d_lb <= max_diff_s) & (d_lb <= np.abs(d_ub))
    # Past the last stamp (j clamped, d_ub < 0): |d_ub| is the distance to the last.
    past = (d_ub < 0) & (-d_ub <= max_diff_s)
    partner = np.where(use_ub | past, j, jl)
    keep = use_ub | use_lb | past
    return np.flatnonzero(keep).astype(np.int64), partner[keep].astype(np.int64)


def associate(reference: Trajectory, estimate: Trajectory, max_diff_s: float = 0.01) -> Association:
    """Pair poses by time; raises if the two do not overlap or too few pairs remain."""
    if not max_diff_s >= 0:
        raise TrajectoryError(f"max time difference must be ≥ 0 s (got {max_diff_s!r})")
    r0, r1 = float(reference.t_s[0]), float(reference.t_s[-1])
    e0, e1 = float(estimate.t_s[0]), float(estimate.t_s[-1])
    if e0 > r1 + max_diff_s or r0 > e1 + max_diff_s:
        raise TrajectoryError(
            f"no overlap in time: {estimate.source} spans [{e0:.6f}, {e1:.6f}] s, "
            f"{reference.source} spans [{r0:.6f}, {r1:.6f}] s "
            "(different clocks? shift the stamps to a common time base)"
        )
    if len(estimate) <= len(reference):  # evo: the reference is the base only if shorter
        i_est, i_ref = nearest_indices(estimate.t_s, reference.t_s, max_diff_s)
    else:
        i_ref, i_est = nearest_indices(reference.t_s, estimate.t_s, max_diff_s)
    if i_ref.size < MIN_PAIRS:
        raise TrajectoryError(
            f"too few associated poses: {i_ref.size} pairs between {estimate.source} "
            f"({len(estimate)} poses) and {reference.source} ({len(reference)} poses) "
            f"with max time difference {max_diff_s} s; needs at least {MIN_PAIRS} "
            "(raise --max-diff?)"
        )
    return Association(i_ref, i_est, max_diff_s)
