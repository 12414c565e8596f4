"""The base's dynamics, as a scenario's ``plant`` section and the filter node's ``plant``.

What the simulator integrates (:mod:`sim.plant`) and what the filter's options model
(``sampled_data``'s inertia margins, the ``braking`` check): one model, in the core,
since both sides read it.

YAML::

    plant:
      model: first_order_lag     # or single_integrator (the paper's ẋ = u, the default)
      tau_s: 0.6                 # velocity lag τ, s (≥ 0)
      accel_max_mps2: 0.3        # ‖v̇‖ limit, m/s² (> 0), or null: none
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field

__all__ = ["SINGLE_INTEGRATOR", "FirstOrderLagSpec", "PlantSpec", "SingleIntegratorSpec"]

PosFloat = Annotated[float, Field(gt=0.0, allow_inf_nan=False)]
NonNegFloat = Annotated[float, Field(ge=0.0, allow_inf_nan=False)]


class _Frozen(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")


class SingleIntegratorSpec(_Frozen):
    """The paper's model ``ẋ = u`` (no inertia)."""

    model: Literal["single_integrator"] = "single_integrator"

    @property
    def has_inertia(self) -> bool:
        return False


class FirstOrderLagSpec(_Frozen):
    """Inertia: the velocity tracks the command with lag ``tau_s`` (s) and
    ``‖v̇‖ ≤ accel_max_mps2`` (m/s², null: no limit)."""

    model: Literal["first_order_lag"]
    tau_s: NonNegFloat
    accel_max_mps2: PosFloat | None = None

    @property
    def has_inertia(self) -> bool:
        return self.tau_s > 0.0 or self.accel_max_mps2 is not None


#: The base's dynamics: what the simulator integrates and what the filter's options model.
PlantSpec = Annotated[SingleIntegratorSpec | FirstOrderLagSpec, Field(discriminator="model")]
SINGLE_INTEGRATOR = SingleIntegratorSpec()
