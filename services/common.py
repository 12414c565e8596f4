"""Node plumbing shared by the offloaded services: CLI bus options, config loading, run loop.

Every service's ``__main__`` is a thin wrapper around :func:`cli_main`:

- :func:`add_common_args` adds ``--robot NAME``, ``--mode peer|client``,
  ``--connect ENDPOINT`` (repeatable), ``--listen ENDPOINT`` (repeatable),
  ``--fault SPEC`` (repeatable, :meth:`FaultSpec.from_cli`), ``--fault-seed N``
  and ``--log-level LEVEL``. Faults from ``$SAFENAV_FAULTS``
  (:meth:`FaultSpec.from_env`) come first, then the ``--fault`` rules.
  ``--fault-t0 T`` sets the time base of partition windows: ``T`` on the
  monotonic clock (the epoch ``--t0`` uses; the launcher passes its stack
  t0 to every service), default the moment the bus opens.
- Security (all optional; without them nothing changes): ``--zenoh-config
  FILE`` (a JSON/YAML mapping of raw Zenoh config entries ``{"json/path":
  value}``, see :func:`load_zenoh_entries`, merged into
  ``ZenohBusConfig.extra``), ``--tls-dir DIR`` (a ``safenav certs init``
  directory: mutual TLS with this process's certificate; every endpoint must
  then be ``tls/…``) and ``--identity NAME`` (whose certificate; default: the
  service name). TLS entries are applied after the ``--zenoh-config`` ones.
- :func:`run_node` opens the Zenoh bus (wrapped in a :class:`FaultyBus` when
  there are fault rules), builds and starts the node, waits for SIGINT or
  SIGTERM, then closes the node and the bus and returns 0.
- A user-fixable error (:class:`SafenavError`: bad config value, bad map file,
  unusable endpoint) prints ``<prog>: error: <message>`` on one line to stderr
  and exits with status 2.

Nodes implement :class:`Node`: ``start()`` subscribes, publishes and declares
the liveliness token ``Topics(robot).alive(<service>)`` once ready;
``close()`` undeclares everything (idempotent).
"""

from __future__ import annotations

import argparse
import logging
import math
import os
import signal
import sys
import threading
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import FrameType
from typing import Any, Literal, Protocol, TypeVar

import yaml
from pydantic import BaseModel, ValidationError

from safenav.bus import Bus, FaultSpec, wrap
from safenav.errors import ConfigError, RuleError, SafenavError
from safenav.topics import validate_name

log = logging.getLogger(__name__)

#: Robot namespace used when ``--robot`` is not given.
DEFAULT_ROBOT = "r1"
#: Exit status for a configuration error (bad value, bad file).
EXIT_CONFIG = 2
_LOG_LEVELS = ("DEBUG", "INFO", "WARNING", "ERROR", "CRITICAL")

ModelT = TypeVar("ModelT", bound=BaseModel)


class Node(Protocol):
    """What :func:`run_node` drives."""

    def start(self) -> None:
        """Subscribe, publish initial state, declare the liveliness token."""
        ...

    def close(self) -> None:
        """Undeclare everything; idempotent."""
        ...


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
        help="time base of fault partition windows, monotonic-clock s (default: bus start)",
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
    if level not in _LOG_LEVELS:
        raise ConfigError(
            f"must be one of {', '.join(_LOG_LEVELS)}", field="--log-level", value=args.log_level
        )
    faults = FaultSpec.from_env(environ).merged(FaultSpec.from_cli(args.fault))
    fault_t0 = parse_float(getattr(args, "fault_t0", None), "--fault-t0")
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


def open_bus(opts: CommonOptions, *, service: str | None = None) -> Bus:
    """A Zenoh bus for ``opts`` (wall clock), wrapped in a FaultyBus if there are faults.

    With ``opts.tls_dir`` the session uses mutual TLS with the certificate of
    ``opts.identity`` (default ``service``).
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
        },
        source="bus options",
    )
    bus = ZenohBus.open(config)
    if opts.faults.rules:
        log.info("fault injection: %d rule(s), seed %d", len(opts.faults.rules), opts.fault_seed)
    return wrap(bus, opts.faults, opts.fault_seed, t0_s=opts.fault_t0_s)


def load_yaml_mapping(path: str | Path) -> dict[str, Any]:
    """Read a YAML file whose top level is a mapping; ConfigError names the file."""
    p = Path(path)
    if not p.is_file():
        raise ConfigError("file not found", source=p)
    try:
        data = yaml.safe_load(p.read_text(encoding="utf-8"))
    except (OSError, yaml.YAMLError) as exc:
        raise ConfigError(f"not valid YAML: {exc}".replace("\n", " "), source=p) from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError("top level must be a mapping", source=p, value=type(data).__name__)
    return data


def model_from_dict(cls: type[ModelT], data: object, *, source: str | Path | None) -> ModelT:
    """Validate ``data`` as ``cls``; the first problem becomes a ConfigError naming the field."""
    try:
        return cls.model_validate(data)
    except ValidationError as exc:
        raise config_error(exc, data, source=source) from None


def config_error(exc: ValidationError, data: object, *, source: str | Path | None) -> ConfigError:
    """The first problem of a pydantic ValidationError (of ``data``) as a ConfigError.

    The field is the dotted location (list indices as ``name[i]``) as the user
    wrote it: the tags pydantic adds for the members of a union (the
    discriminator's value, a ``...Spec`` class name) are left out; a
    :class:`RuleError` raised by a model's cross-field rule adds the field it
    names.
    """
    err = exc.errors(include_url=False)[0]
    parts: list[str] = []
    node: object = data
    for p in err["loc"]:
        if isinstance(node, dict) and p not in node:
            continue  # a union member's tag, not a key of the input
        if isinstance(p, int) and parts:
            parts[-1] = f"{parts[-1]}[{p}]"
        else:
            parts.append(str(p))
        node = _child(node, p)
    problem = err["msg"]
    value = err.get("input")
    shown = not isinstance(value, dict) and "input" in err
    rule = (err.get("ctx") or {}).get("error")
    if isinstance(rule, RuleError):
        parts.append(rule.field)
        problem, value, shown = rule.problem, rule.value, True
    return ConfigError(
        problem,
        source=source,
        field=".".join(parts) or None,
        value=value if shown else None,
        has_value=shown,
    )


def _child(node: object, key: int | str) -> object:
    """``node[key]`` for a mapping or a list, or None when there is no such item."""
    if isinstance(node, dict):
        return node.get(key)
    if isinstance(node, list) and isinstance(key, int) and -len(node) <= key < len(node):
        return node[key]
    return None


def run_node(
    service: str,
    opts: CommonOptions,
    make_node: Callable[[Bus], Node],
    *,
    stop: threading.Event | None = None,
) -> int:
    """Open the bus, start the node, run until SIGINT/SIGTERM (or ``stop``), close; return 0."""
    stop = stop if stop is not None else threading.Event()

    def on_signal(signum: int, _frame: FrameType | None) -> None:
        log.info("%s: signal %d, stopping", service, signum)
        stop.set()

    previous = {}
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            previous[sig] = signal.signal(sig, on_signal)
    bus = open_bus(opts, service=service)
    node: Node | None = None
    try:
        node = make_node(bus)
        node.start()
        log.info("%s: running for robot %s", service, opts.robot)
        while not stop.wait(0.5):
            pass
    finally:
        if node is not None:
            node.close()
        bus.close()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    log.info("%s: stopped", service)
    return 0


def setup_logging(level: str) -> None:
    """Log to stderr at ``level`` with the service name in each line."""
    logging.basicConfig(
        level=getattr(logging, level, logging.INFO),
        format="%(asctime)s %(levelname)s %(name)s: %(message)s",
        stream=sys.stderr,
    )


def cli_main(
    prog: str,
    argv: Sequence[str] | None,
    parser: argparse.ArgumentParser,
    run: Callable[[argparse.Namespace, CommonOptions], int],
    *,
    environ: Mapping[str, str] | None = None,
) -> int:
    """Parse ``argv``, validate the common options, call ``run``; errors → one line, exit 2."""
    args = parser.parse_args(list(argv) if argv is not None else None)
    try:
        opts = common_options(args, os.environ if environ is None else environ)
        setup_logging(opts.log_level)
        return run(args, opts)
    except SafenavError as exc:
        one_line = " ".join(str(exc).split())
        print(f"{prog}: error: {one_line}", file=sys.stderr)
        return EXIT_CONFIG


def parse_float(text: str | None, name: str) -> float | None:
    """A CLI number as a finite float (None stays None); ConfigError names the option."""
    if text is None:
        return None
    try:
        value = float(text)
    except ValueError:
        raise ConfigError("must be a number", field=name, value=text) from None
    if not math.isfinite(value):
        raise ConfigError("must be finite", field=name, value=text)
    return value


def parse_point(text: str | None, name: str) -> tuple[float, float] | None:
    """A CLI point ``X,Y`` (m) as floats (None stays None); ConfigError names the option."""
    if text is None:
        return None
    parts = text.split(",")
    if len(parts) != 2:
        raise ConfigError("must be X,Y (metres)", field=name, value=text)
    x = parse_float(parts[0], name)
    y = parse_float(parts[1], name)
    assert x is not None
    assert y is not None
    return (x, y)
