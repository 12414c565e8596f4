"""``python -m safenav.router --listen tcp/127.0.0.1:7447``: the stack's Zenoh router.

Python's zenoh runs in router mode (there is no zenohd binary in the wheel).
Runs until SIGINT/SIGTERM, then closes the session and exits 0.

Secure mode (docs/design.md §6; see ``docs/security.md``)::

    python -m safenav.router --listen tls/0.0.0.0:7447 --tls-dir certs --acl [--robot r1]

``--tls-dir DIR`` requires every client to present a certificate signed by
``DIR/ca.pem`` (mutual TLS; the router's own is ``DIR/<identity>.pem``,
identity ``router`` by default); ``--acl`` adds the access-control policy of
:mod:`safenav.security.zenoh_config` for each ``--robot`` (deny by default,
subjects by certificate common name; needs ``--tls-dir``). ``--zenoh-config
FILE`` merges raw Zenoh config entries first (JSON/YAML mapping).
"""

from __future__ import annotations

import argparse
import logging
import sys
import threading
from typing import Any

from safenav.bus import run_router
from safenav.errors import ConfigError, SafenavError
from safenav.roster import Roster
from safenav.topics import validate_name

log = logging.getLogger(__name__)
PROG = "python -m safenav.router"


def router_extra(args: argparse.Namespace) -> dict[str, Any]:
    """The Zenoh config entries of the security options; ConfigError names the option."""
    from safenav.runtime.options import load_zenoh_entries  # noqa: PLC0415 (light start)

    extra: dict[str, Any] = load_zenoh_entries(args.zenoh_config) if args.zenoh_config else {}
    if args.acl and not args.tls_dir:
        raise ConfigError("--acl matches certificate names and needs --tls-dir", field="--acl")
    if args.tls_dir:
        from safenav.security.certs import load_identity  # noqa: PLC0415
        from safenav.security.zenoh_config import router_entries  # noqa: PLC0415

        plain = [ep for ep in args.listen if not ep.startswith("tls/")]
        if plain:
            raise ConfigError(
                "with --tls-dir every endpoint must be tls/HOST:PORT",
                field="--listen",
                value=plain[0],
            )
        robots = [validate_name(r, what="--robot") for r in (args.robot or ["r1"])]
        ident = load_identity(args.tls_dir, validate_name(args.identity, what="--identity"))
        extra.update(router_entries(ident, acl=args.acl, robots=robots))
    return extra


def build_parser() -> argparse.ArgumentParser:
    """The router's argument parser."""
    ap = argparse.ArgumentParser(prog=PROG, description=__doc__)
    ap.add_argument("--listen", action="append", required=True, metavar="ENDPOINT")
    ap.add_argument(
        "--connect",
        action="append",
        default=[],
        metavar="ENDPOINT",
        help="another router to mesh with (router to router, e.g. the edge's), repeatable",
    )
    ap.add_argument("--log-level", default="INFO")
    ap.add_argument("--zenoh-config", metavar="FILE", help="JSON/YAML extra Zenoh config entries")
    ap.add_argument("--tls-dir", metavar="DIR", help="mutual TLS with 'safenav certs init' files")
    ap.add_argument("--identity", default=Roster.router.name, help="the router's certificate name")
    ap.add_argument("--acl", action="store_true", help="enforce the per-service access policy")
    ap.add_argument(
        "--robot", action="append", metavar="NAME", help="robot namespace of the ACL (repeatable)"
    )
    return ap


def main(argv: list[str] | None = None) -> int:
    """Run the router until SIGINT/SIGTERM; 0, or 2 on a bad option (one line on stderr)."""
    from safenav.runtime.main import fail, run_until_stopped, signals_stop  # noqa: PLC0415

    args = build_parser().parse_args(argv)
    logging.basicConfig(level=getattr(logging, args.log_level.upper(), logging.INFO))
    with signals_stop(threading.Event(), "router") as stop:
        try:
            router = run_router(args.listen, connect=args.connect, extra=router_extra(args))
        except SafenavError as exc:
            return fail(PROG, exc)
        mode = "mTLS + ACL" if args.acl else ("mTLS" if args.tls_dir else "plain")
        log.info(
            "router listening on %s (%s)%s",
            ", ".join(args.listen),
            mode,
            f", meshed with {', '.join(args.connect)}" if args.connect else "",
        )
        try:
            run_until_stopped(stop)
        finally:
            router.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
