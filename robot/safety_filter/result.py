"""What a filter step returns: its status and its result (shared by the solver and the kernels).

:class:`SolveStatus` is the one list of statuses: the compiled kernels
(:mod:`robot.safety_filter.fast`) return a status as its position in this enum
(:data:`STATUS_BY_CODE`), their status codes are generated from its names.
"""

from __future__ import annotations

import enum
import math
from typing import NamedTuple

import numpy as np
import numpy.typing as npt

__all__ = ["STATUS_BY_CODE", "FilterResult", "SolveStatus", "stop_result"]


class SolveStatus(enum.Enum):
    """What the filter did with a reference."""

    OK = "ok"  #: constraint inactive: u = u_ref (clipped to v_max if set)
    ACTIVE = "active"  #: constraint binding, satisfied without slack
    RELAXED = "relaxed"  #: constraint satisfied only with slack > 0
    INFEASIBLE = "infeasible"  #: hard constraints (slack=False) cannot hold: u = 0
    INVALID_INPUT = "invalid_input"  #: NaN/inf or malformed input: u = 0
    SOLVER_ERROR = "solver_error"  #: solver failed or not optimal: u = 0


#: The status of each code of the compiled kernels: its position in :class:`SolveStatus`.
STATUS_BY_CODE: tuple[SolveStatus, ...] = tuple(SolveStatus)


class FilterResult(NamedTuple):
    """Result of one filter step.

    ``u`` — the safe velocity (m/s, shape (2,)); ``slack`` — δ ≥ 0 used (m/s,
    the largest one for several barriers); ``status``; ``h`` — barrier value
    ``d − m_f − γ`` (m, the smallest for several barriers, NaN if not
    defined); ``multiplier`` — λ of the robust constraint (the largest for
    several barriers; 0 when inactive); ``residual`` — ``∇h·u − β‖u‖ −
    εL_α + α(h)`` without the slack (m/s, the smallest for several
    barriers): the robust constraint holds iff ``residual + slack ≥ 0``;
    ``certified`` — with the braking check (robot/safety_filter/braking.py):
    whether the applied u is covered by its theorem (None without the check);
    ``contact`` — an obstacle source's reading is within its error of the footprint: the
    step stopped (docs/robust_constraint.md § 11).
    """

    u: npt.NDArray[np.float64]
    slack: float
    status: SolveStatus
    h: float
    multiplier: float
    residual: float
    certified: bool | None = None
    contact: bool = False


def stop_result(status: SolveStatus, h: float = math.nan, slack: float = 0.0) -> FilterResult:
    """A stop (u = 0) with ``status``, the barrier value ``h`` if known, and ``slack``."""
    return FilterResult(np.zeros(2), slack, status, h, 0.0, math.nan)
