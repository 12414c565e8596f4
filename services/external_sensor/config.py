"""External sensor configuration (frozen, validated at start).

YAML (``--config FILE``)::

    zones:                      # the timeline
      - zone_id: pallet         # [A-Za-z0-9_.:/-], unique
        polygon: [[2.0, 1.0], [2.6, 1.0], [2.6, 1.6], [2.0, 1.6]]   # map frame, m, >= 3
        appear_s: 5.0           # s since t0 (default 0)
        expire_s: null          # s since t0, > appear_s; null: never
    republish_period_s: 1.0     # re-send the active set this often (s)

Time 0 is the node's start on its clock, or ``--t0`` (a ``time.monotonic()``
value shared by every process on the host).
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any, Self

from pydantic import BaseModel, ConfigDict, Field, model_validator

from safenav.messages import MAX_ZONES, Zone
from safenav.runtime.config import load_yaml_mapping, model_from_dict

Finite = Annotated[float, Field(allow_inf_nan=False)]
PosFloat = Annotated[float, Field(gt=0.0, allow_inf_nan=False)]


class ExternalSensorConfig(BaseModel):
    """Validated external sensor settings."""

    model_config = ConfigDict(frozen=True, extra="forbid")
    zones: Annotated[tuple[Zone, ...], Field(max_length=MAX_ZONES)] = ()
    republish_period_s: PosFloat = 1.0

    @model_validator(mode="after")
    def _unique_ids(self) -> Self:
        seen: set[str] = set()
        for z in self.zones:
            if z.zone_id in seen:
                raise ValueError(f"zone_id {z.zone_id!r} appears twice")
            seen.add(z.zone_id)
        return self

    @classmethod
    def from_dict(cls, data: Any, *, source: str | Path | None = None) -> ExternalSensorConfig:
        """Validate a mapping; ConfigError names the bad field (e.g. ``zones[1].expire_s``)."""
        return model_from_dict(cls, data, source=source)


def load_config(path: str, overrides: dict[str, Any] | None = None) -> ExternalSensorConfig:
    """Read ``path`` (YAML) and apply ``overrides`` (CLI values)."""
    data = {**load_yaml_mapping(path), **(overrides or {})}
    return ExternalSensorConfig.from_dict(data, source=path)
