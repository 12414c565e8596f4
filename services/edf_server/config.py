"""EDF server configuration (frozen, validated at start).

YAML (``--config FILE``)::

    map:                       # see safenav.mapspec (file and/or polygons)
      file: maps/lab.yaml
    republish_period_s: 1.0    # also re-send the current field every N s (repairs a lost
                               # update; the filter ignores the same version); null: only on change
    zone_wait_s: 5.0           # at start, wait up to N s for the external sensor's latched zone
                               # list before publishing the first field (0: publish at once)

``--scenario FILE`` reads only the scenario's ``map`` section; ``--map FILE``
is a ROS map_server YAML. A relative ``map.file`` is resolved against the
directory of the file that names it.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

from pydantic import BaseModel, ConfigDict, Field

from safenav.errors import ConfigError
from safenav.mapspec import MapSpec
from safenav.runtime.config import load_yaml_mapping, model_from_dict

PosFloat = Annotated[float, Field(gt=0.0, allow_inf_nan=False)]
NonNegFloat = Annotated[float, Field(ge=0.0, allow_inf_nan=False)]


class EdfServerConfig(BaseModel):
    """Validated EDF server settings."""

    model_config = ConfigDict(frozen=True, extra="forbid")
    map: MapSpec
    republish_period_s: PosFloat | None = 1.0
    zone_wait_s: NonNegFloat = 5.0

    @classmethod
    def from_dict(
        cls, data: Any, *, source: str | Path | None = None, base_dir: Path | None = None
    ) -> EdfServerConfig:
        """Validate a mapping; a relative ``map.file`` is made absolute against ``base_dir``."""
        cfg = model_from_dict(cls, data, source=source)
        return cfg.model_copy(update={"map": resolve_map_file(cfg.map, base_dir)})


def resolve_map_file(spec: MapSpec, base_dir: Path | None) -> MapSpec:
    """``spec`` with ``file`` made absolute against ``base_dir`` (if relative)."""
    if spec.file is None or base_dir is None or Path(spec.file).is_absolute():
        return spec
    return spec.model_copy(update={"file": str((base_dir / spec.file).resolve())})


def load_config(
    *,
    config: str | None = None,
    scenario: str | None = None,
    map_yaml: str | None = None,
    overrides: dict[str, Any] | None = None,
) -> EdfServerConfig:
    """Build the config from exactly one of ``config`` / ``scenario`` / ``map_yaml``."""
    given = [
        n for n, v in (("--config", config), ("--scenario", scenario), ("--map", map_yaml)) if v
    ]
    if len(given) != 1:
        raise ConfigError(
            "give exactly one of --config, --scenario, --map", field="map", value=given or None
        )
    data: dict[str, Any]
    source: str
    if config is not None:
        data, source = load_yaml_mapping(config), config
    elif scenario is not None:
        scn = load_yaml_mapping(scenario)
        if "map" not in scn:
            raise ConfigError("scenario has no map section", source=scenario, field="map")
        data, source = {"map": scn["map"]}, scenario
    else:
        assert map_yaml is not None
        data, source = {"map": {"file": str(Path(map_yaml).resolve()), "walls": False}}, map_yaml
    data = {**data, **(overrides or {})}
    return EdfServerConfig.from_dict(data, source=source, base_dir=Path(source).parent)
