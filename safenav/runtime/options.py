"""The bus options every node takes, and the bus they open.

:func:`add_common_args` adds ``--robot NAME``, ``--mode peer|client``,
``--connect ENDPOINT`` (repeatable), ``--listen ENDPOINT`` (repeatable),
``--fault SPEC`` (repeatable, :meth:`FaultSpec.from_cli`), ``--fault-seed N``
and ``--log-level LEVEL``. Faults from ``$SAFENAV_FAULTS``
(:meth:`FaultSpec.from_env`) come first, then the ``--fault`` rules.
``--fault-t0 T`` sets the time base of partition windows: ``T`` on the
monotonic clock (the epoch ``--t0`` uses), default the moment the bus opens;
``--fault-t0 run`` (what the launcher passes) is the run's start, told on the
bus once every node is alive (RunStart; no window is open before it).

Security (all optional; without them nothing changes): ``--zenoh-config
FILE`` (a JSON/YAML mapping of raw Zenoh config entries ``{"json/path":
value}``, see :func:`load_zenoh_entries`, merged into
``ZenohBusConfig.extra``), ``--tls-dir DIR`` (a ``safenav certs init``
directory: mutual TLS with this process's certificate; every endpoint must
then be ``tls/…``) and ``--identity NAME`` (whose certificate; default: the
service name). TLS entries are applied after the ``--zenoh-config`` ones.

:func:`open_bus` opens the Zenoh bus of the options (wrapped in a
:class:`~safenav.bus.FaultyBus` when there are fault rules).
"""

from __future__ import annotations

import argparse
import logging
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from safenav.bus import Bus, FaultSpec, wrap
from safenav.errors import ConfigError
from safenav.runtime.config import load_yaml_mapping, parse_t0
from safenav.topics import DEFAULT_ROBOT, validate_name

log = logging.getLogger(__name__)

LOG_LEVELS = ("DEBUG", "INFO", "WARNING", "ERROR", "CRITICAL")


@dataclass(frozen=True)
class CommonOptions:
    """The validated bus options every service takes."""

    robot: str = DEFAULT_ROBOT
    mode: Literal["peer", "client"] = "peer"
    connect: tuple[str, ...] = ()
    listen: tuple[str, ...] = ()
    faults: FaultSpec = field(default_factory=FaultSpec)
    fault_seed: int = 0
    fault_t0_s: float | None = None
    log_level: str = "INFO"
    zenoh_extra: Mapping[str, Any] = field(default_factory=dict)
    tls_dir: Path | None = None
    identity: str | None = None


def add_common_args(parser: argparse.ArgumentParser) -> None:
    """Add the bus, fault and logging options shared by every service."""
    g = parser.add_argument_group("bus")
    g.add_argument("--robot", default=DEFAULT_ROBOT, help="robot namespace (default %(default)s)")
    g.add_argument(
        "--mode", default="peer", help="Zenoh session mode: peer or client (default %(default)s)"
    )
    g.add_argument(
        "--connect",
        action="append",
        default=[],
        metavar="ENDPOINT",
        help="Zenoh endpoint to connect to, e.g. tcp/127.0.0.1:7447 (repeatable)",
    )
    g.add_argument(
        "--listen",
        action="append",
        default=[],
        metavar="ENDPOINT",
        help="Zenoh endpoint to listen on (repeatable)",
    )
    g.add_argument(
        "--fault",
        action="append",
        default=[],
        metavar="SPEC",
        help="fault rule KEY_EXPR:opt=value,... (repeatable; $SAFENAV_FAULTS is merged in)",
    )
    g.add_argument("--fault-seed", default="0", metavar="N", help="seed of the fault RNG")
    g.add_argument(
        "--fault-t0",
        metavar="T",
        help="time base of fault partition windows, monotonic-clock s, or 'run': the run's"
        " start, told on the bus by the launcher (default: bus start)",
    )
    g.add_argument("--log-level", default="INFO", help="DEBUG, INFO, WARNING or ERROR")
    add_security_args(parser)


def add_security_args(parser: argparse.ArgumentParser, *, default_identity: str = "") -> None:
    """``--zenoh-config FILE``, ``--tls-dir DIR`` and ``--identity NAME``."""
    g = parser.add_argument_group("security")
    g.add_argument(
        "--zenoh-config",
        metavar="FILE",
        help='JSON/YAML mapping of extra Zenoh config entries {"json/path": value}',
    )
    g.add_argument(
        "--tls-dir",
        metavar="DIR",
        help="mutual TLS with the certificates of 'safenav certs init DIR' (tls/ endpoints)",
    )
    g.add_argument(
        "--identity",
        default=default_identity or None,
        metavar="NAME",
        help="whose certificate in --tls-dir to use (default: the service name)",
    )


def load_zenoh_entries(path: str | Path) -> dict[str, Any]:
    """Raw Zenoh config entries from a JSON, JSON5 or YAML file (a mapping of path → value).

    Keys are Zenoh config paths (``"transport/link/tls/enable_mtls"``) or
    top-level sections (``"access_control"``). JSON5 needs the ``json5``
    package; JSON and YAML always work. ConfigError names the file.
    """
    p = Path(path)
    if p.suffix == ".json5":
        try:
            import json5  # type: ignore[import-not-found]  # noqa: PLC0415
        except ImportError:
            raise ConfigError(
                "JSON5 needs the json5 package; write the file as JSON or YAML", source=p
            ) from None
        try:
            data = json5.loads(p.read_text(encoding="utf-8"))
        except (OSError, ValueError) as exc:
            raise ConfigError(f"not valid JSON5: {exc}", source=p) from None
        if not isinstance(data, dict):
            raise ConfigError("top level must be a mapping", source=p)
    else:
        data = load_yaml_mapping(p)  # YAML is a superset of JSON
    for key in data:
        if not isinstance(key, str) or not key or key.startswith("/"):
            raise ConfigError("keys must be Zenoh config paths", source=p, field=str(key))
    return dict(data)


def common_options(
    args: argparse.Namespace, environ: Mapping[str, str] | None = None
) -> CommonOptions:
    """Validate the parsed common options; ConfigError names the option."""
    robot = validate_name(args.robot, what="--robot")
    if args.mode not in ("peer", "client"):
        raise ConfigError("must be peer or client", field="--mode", value=args.mode)
    for ep in [*args.connect, *args.listen]:
        proto, sep, addr = ep.partition("/")
        if not sep or not proto or not addr:
            raise ConfigError(
                "endpoint must look like tcp/127.0.0.1:7447", field="--connect/--listen", value=ep
            )
    try:
        seed = int(args.fault_seed)
    except ValueError:
        raise ConfigError(
            "must be an integer", field="--fault-seed", value=args.fault_seed
        ) from None
    level = str(args.log_level).upper()
    if level not in LOG_LEVELS:
        raise ConfigError(
            f"must be one of {', '.join(LOG_LEVELS)}", field="--log-level", value=args.log_level
        )
    faults = FaultSpec.from_env(environ).merged(FaultSpec.from_cli(args.fault))
    fault_t0 = parse_t0(getattr(args, "fault_t0", None), "--fault-t0")
    zenoh_config = getattr(args, "zenoh_config", None)
    tls_dir = getattr(args, "tls_dir", None)
    identity = getattr(args, "identity", None)
    if identity is not None:
        validate_name(identity, what="--identity")
    extra = load_zenoh_entries(zenoh_config) if zenoh_config else {}
    if tls_dir:
        plain = [ep for ep in [*args.connect, *args.listen] if not ep.startswith("tls/")]
        if plain:
            raise ConfigError(
                "with --tls-dir every endpoint must be tls/HOST:PORT",
                field="--connect/--listen",
                value=plain[0],
            )
    return CommonOptions(
        robot=robot,
        mode=args.mode,
        connect=tuple(args.connect),
        listen=tuple(args.listen),
        faults=faults,
        fault_seed=seed,
        fault_t0_s=fault_t0,
        log_level=level,
        zenoh_extra=extra,
        tls_dir=Path(tls_dir) if tls_dir else None,
        identity=identity,
    )


def open_bus(
    opts: CommonOptions,
    *,
    service: str | None = None,
    dispatch: Literal["clock", "direct"] = "clock",
) -> Bus:
    """A Zenoh bus for ``opts`` (wall clock), wrapped in a FaultyBus if there are faults.

    With ``opts.tls_dir`` the session uses mutual TLS with the certificate of
    ``opts.identity`` (default ``service``). ``dispatch``: where sample callbacks run
    (``ZenohBusConfig.dispatch``: the clock's thread, or Zenoh's own threads for a node
    whose callbacks only hand samples over).
    """
    from safenav.bus.zenoh_bus import ZenohBus, ZenohBusConfig  # noqa: PLC0415 (heavy import)

    extra = dict(opts.zenoh_extra)
    if opts.tls_dir is not None:
        from safenav.security.certs import load_identity  # noqa: PLC0415
        from safenav.security.zenoh_config import tls_entries  # noqa: PLC0415

        name = opts.identity or service
        if not name:
            raise ConfigError("--tls-dir needs --identity", field="--identity")
        extra.update(tls_entries(load_identity(opts.tls_dir, name)))
        log.info("mutual TLS as %r (%s)", name, opts.tls_dir)
    config = ZenohBusConfig.from_dict(
        {
            "mode": opts.mode,
            "connect": list(opts.connect),
            "listen": list(opts.listen),
            "extra": extra,
            "dispatch": dispatch,
        },
        source="bus options",
    )
    bus = ZenohBus.open(config)
    if opts.faults.rules:
        log.info("fault injection: %d rule(s), seed %d", len(opts.faults.rules), opts.fault_seed)
    return wrap(bus, opts.faults, opts.fault_seed, t0_s=opts.fault_t0_s)
