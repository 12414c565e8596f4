"""The onboard filter step: field query at ``x̂`` plus the RCBF solve.

Pure and allocation-light: it holds the last valid distance field, the filter's
configuration and the base's plant; ``step`` never raises. No field means stop
(u = 0) with the status ``NO_FIELD``; the node adds the staleness rules around it.

With every option off (:attr:`FilterConfig.is_paper`) the step is the paper's filter
exactly: one field query at x̂ and :func:`~robot.safety_filter.rcbf.solve`. Other
options (the "ball" and "local_beta" constraints, latency-aware ε, sampled-data and
inertia margins, the braking gate) run in the compiled step of
:mod:`robot.safety_filter.variants`. Build the core with
:func:`robot.safety_filter.build.build_filter`.
"""

from __future__ import annotations

import dataclasses
import logging
import math
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from robot.safety_filter.local_field import LocalField
from robot.safety_filter.rcbf import FilterResult, SolveStatus, solve, stop_result
from robot.safety_filter.variants import filter_step, rcbf_params
from safenav.errors import FieldReachError
from safenav.plantspec import SINGLE_INTEGRATOR

if TYPE_CHECKING:
    from robot.safety_filter.config import FilterConfig
    from safenav.field import DistanceField
    from safenav.plantspec import FirstOrderLagSpec, SingleIntegratorSpec

_log = logging.getLogger(__name__)


class SafetyFilterCore:
    """``step(x̂, u_ref) → u_safe`` of ``config`` on a base with dynamics ``plant``, against
    the last swapped-in field.

    ``params`` are the solver's parameters of ``config``; their ``field_margin_m`` always is
    the field's ``margin`` (set with the field).
    """

    def __init__(
        self,
        config: FilterConfig,
        plant: SingleIntegratorSpec | FirstOrderLagSpec = SINGLE_INTEGRATOR,
        field: DistanceField | None = None,
        *,
        max_pose_age_s: float = math.inf,
        max_velocity_age_s: float | None = None,
    ) -> None:
        self.config = config
        self.plant = plant
        #: The oldest pose a step is given (s; the node's pose timeout): the reach's age.
        self.max_pose_age_s = max_pose_age_s
        #: The oldest measured velocity a step is given (s; the node's velocity timeout).
        self.max_velocity_age_s = (
            max_pose_age_s if max_velocity_age_s is None else max_velocity_age_s
        )
        self.params = rcbf_params(config, 0.0)
        #: Every option off: the paper's filter (one query, the closed form).
        self.is_paper = config.is_paper
        #: Whether a step reads the base's measured velocity (braking, inertia margins).
        self.needs_velocity = config.needs_velocity(plant)
        self.field: DistanceField | None = None
        #: Braking check: the last applied command was certified on this field.
        self.brake_certified = False
        #: The compiled step's buffers (robot.safety_filter.variants), made on first use.
        self.kernel_plan: object | None = None
        #: The last local field of each obstacle source (config order; None: none yet).
        self.local_fields: list[LocalField | None] = [None] * len(config.sources)
        self._source_index = {s.name: i for i, s in enumerate(config.sources)}
        if field is not None:
            self.set_field(field)

    def set_local_field(self, local: LocalField) -> None:
        """Take a source's new local field (:class:`~robot.safety_filter.local_field.LocalField`,
        built for this config's footprint and sectors). KeyError for a source the config does
        not have; ValueError for one with more rows than the config's sectors."""
        i = self._source_index[local.source]
        if len(local.rows) > self.config.obstacle_sectors:
            raise ValueError(
                f"source {local.source}: {len(local.rows)} rows, more than the"
                f" {self.config.obstacle_sectors} sectors of this filter"
            )
        self.local_fields[i] = local

    def reach_m(self, field: DistanceField) -> float:
        """This filter's reach on ``field`` (m, :meth:`FilterConfig.reach_m`): it reads no
        distance beyond it."""
        return self.config.reach_m(
            self.plant,
            max_pose_age_s=self.max_pose_age_s,
            field_margin_m=field.margin,
            lipschitz_defect_m=field.lipschitz_defect_m,
            max_velocity_age_s=self.max_velocity_age_s,
        )

    def neighbour_joined(self) -> None:
        """A robot was heard for the first time: the braking check never checked against it,
        its certificate lapses (as with a new field)."""
        self.brake_certified = False

    def set_field(self, field: DistanceField) -> None:
        """Swap in a new field whole, with the solver's margin for it (``field.margin``).

        A new field may hold new obstacles: the braking check's certificate lapses.

        Raises:
            FieldReachError: the field was built for a smaller reach than this filter's
                (:attr:`DistanceField.reach_m`); the field in use is kept.
        """
        if math.isfinite(field.reach_m) and field.reach_m < self.reach_m(field):
            raise FieldReachError(
                f"field built for a reach of {field.reach_m:.3f} m; this filter reads up to"
                f" {self.reach_m(field):.3f} m ({self.config.label()}): refused"
            )
        if field.margin != self.params.field_margin_m:
            self.params = dataclasses.replace(self.params, field_margin_m=field.margin)
        self.field = field
        self.brake_certified = False

    def step(
        self,
        x_m: float,
        y_m: float,
        u_ref: tuple[float, float],
        pose_age_s: float = 0.0,
        v_now: tuple[float, float] | None = None,
        *,
        v_now_age_s: float = 0.0,
        neighbours: npt.NDArray[np.float64] | None = None,
        yaw_rad: float = 0.0,
        source_ages_s: tuple[float, ...] = (),
    ) -> FilterResult:
        """Filter ``u_ref`` (m/s) at the estimate ``(x_m, y_m)`` (map frame, m).

        ``pose_age_s`` — age of the estimate (s; used by latency_aware);
        ``v_now`` — the plant's measured velocity (m/s; used by the inertia
        margin and the braking check), ``v_now_age_s`` how old it is (s; 0: exact, as
        in the in-process simulator); ``neighbours`` — the other robots' rows
        (:class:`robot.safety_filter.neighbours.NeighbourTable`; used by the
        ``neighbours`` option). All are ignored by the paper's filter. ``yaw_rad`` — the
        estimate's yaw (a polygon footprint, the sources); ``source_ages_s`` — the age of
        each source's local field (s, config order): a source without one, or without its
        age, is a stop (invalid_input; the node stops before, in mode stale_source).
        Without a field a filter with sources runs against them alone. Never raises.
        """
        field = self.field
        no_field = field is None and not self.config.sources
        if no_field or not (math.isfinite(x_m) and math.isfinite(y_m)):
            return stop_result(SolveStatus.INVALID_INPUT)
        if self.is_paper:
            assert field is not None
            d, grad = field.query(x_m, y_m)
            return solve(u_ref, d, grad, self.params)
        try:
            return filter_step(
                self,
                x_m,
                y_m,
                u_ref,
                pose_age_s=pose_age_s,
                v_now=v_now,
                v_now_age_s=v_now_age_s,
                neighbours=neighbours,
                yaw_rad=yaw_rad,
                source_ages_s=source_ages_s,
            )
        except Exception:  # never raise on the hot path
            _log.exception("filter variant step failed")
            return stop_result(SolveStatus.SOLVER_ERROR)
