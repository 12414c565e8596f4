"""Zenoh config entries for mTLS and the router's access control, from one policy table.

Every entry is a ``{"json/path": value}`` pair for
:attr:`safenav.bus.zenoh_bus.ZenohBusConfig.extra`.

TLS (docs/design.md §6: ``tls/HOST:PORT`` endpoints work in the wheel):

- :func:`tls_entries` for a service that *connects*: the CA, its own
  certificate and key as the client certificate, ``enable_mtls`` and name
  verification of the router.
- :func:`router_tls_entries` for the router that *listens*: the CA, its
  certificate and key, ``enable_mtls`` (a client without a certificate signed
  by the CA is refused during the handshake).

Access control (:func:`acl_config`): ``default_permission: deny``; each
identity (the certificate's CN, matched by ``cert_common_names``) gets only
the messages of :data:`POLICY`, which is derived from the topic table of
:class:`safenav.topics.Topics`:

=================  ===================================  ==========================================
identity           publishes (put)                      subscribes to
=================  ===================================  ==========================================
external_sensor    zones                                —
edf_server         field (+ answers field_query)        zones
planner            path                                 map, goal, zones, pose_estimate
path_follower      cmd_ref                              path, pose_estimate
safety_filter      cmd_safe, filter_status, announce    field, pose_estimate, cmd_ref, velocity,
                                                        every robot's announce (queries
                                                        field_query)
sim                pose_estimate, pose_true,            cmd_safe, every robot's world_status
                   velocity, world_status
launcher           goal, map                            world_status, filter_status, cmd_safe,
                                                        pose_true, path, field, zones
recorder           —                                    everything of the robot and its site
                                                        (``<robot>/**``, ``<site>/**``,
                                                        the latched topics' caches;
                                                        read-only: the MCAP recorder and
                                                        the live view)
=================  ===================================  ==========================================

Every identity may declare its own liveliness token ``alive/<identity>``
and watch ``alive/*``. Latched topics go through zenoh-ext advanced
publishers/subscribers, whose cache queryable and publisher-detection tokens
live under ``<key>/@adv/**``; the publisher of a latched key may declare those
and answer queries there, its subscribers may query them and watch their
tokens. Everything not listed is dropped by the router (silently: a put is
not delivered, a declaration is not propagated).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Final

from safenav.roster import ONBOARD_SERVICES, SITE_SERVICES, Roster
from safenav.security.certs import Identity
from safenav.topics import ALIVE_ALL, Topic, Topics, grants, identity

#: Suffix under which zenoh-ext advanced publishers keep their cache and tokens.
ADV_SUFFIX: Final = "@adv/**"


@dataclass(frozen=True)
class Grant:
    """What one identity may do, as ``Topics`` attribute names."""

    publishes: tuple[str, ...] = ()
    subscribes: tuple[str, ...] = ()
    latched_publishes: tuple[str, ...] = ()
    latched_subscribes: tuple[str, ...] = ()
    queryables: tuple[str, ...] = ()
    queries: tuple[str, ...] = ()
    extra_keys: dict[str, tuple[str, ...]] = field(default_factory=dict)


#: The access policy of the stack by identity (CN), derived from the one topic table
#: (:class:`safenav.topics.Topics`: who publishes / subscribes each topic), plus the
#: recorder's read-only view of the whole namespace (``Topics.all`` = safenav/<robot>/**),
#: with the latched topics' caches (the live view, which attaches late, takes this
#: identity too).
POLICY: Final[Mapping[str, Grant]] = {
    **{
        name: Grant(
            publishes=g.get("publishes", ()),
            subscribes=g.get("subscribes", ()),
            latched_publishes=g.get("latched_publishes", ()),
            latched_subscribes=g.get("latched_subscribes", ()),
            queryables=g.get("queryables", ()),
            queries=g.get("queries", ()),
        )
        for name, g in grants().items()
    },
    Roster.recorder.name: Grant(
        subscribes=("all", "site_all"),
        latched_subscribes=tuple(t.name for t in Topics.declared() if t.latched),
    ),
}

_ING: Final = ["ingress"]
_EGR: Final = ["egress"]


def tls_entries(ident: Identity, *, verify_name: bool = True) -> dict[str, Any]:
    """Entries for a service using mTLS with ``ident``'s certificate.

    The certificate is presented when connecting (client or peer) and, for a
    peer that also listens on ``tls/…``, when accepting. ``verify_name``:
    the peer's certificate must name the host connected to (SAN).
    """
    return {
        "transport/link/tls/root_ca_certificate": str(ident.ca),
        "transport/link/tls/enable_mtls": True,
        "transport/link/tls/connect_certificate": str(ident.cert),
        "transport/link/tls/connect_private_key": str(ident.key),
        "transport/link/tls/listen_certificate": str(ident.cert),
        "transport/link/tls/listen_private_key": str(ident.key),
        "transport/link/tls/verify_name_on_connect": verify_name,
    }


def router_tls_entries(ident: Identity) -> dict[str, Any]:
    """Entries for the router listening on ``tls/…`` endpoints, requiring client certificates."""
    return {
        "transport/link/tls/root_ca_certificate": str(ident.ca),
        "transport/link/tls/enable_mtls": True,
        "transport/link/tls/listen_certificate": str(ident.cert),
        "transport/link/tls/listen_private_key": str(ident.key),
    }


def _rule(
    rid: str, messages: Sequence[str], flows: Sequence[str], keys: Sequence[str]
) -> dict[str, Any]:
    return {
        "id": rid,
        "messages": list(messages),
        "flows": list(flows),
        "permission": "allow",
        "key_exprs": sorted(set(keys)),
    }


def grant_rules(
    name: str, grant: Grant, topics: Topics, *, every_robot: bool = False
) -> list[dict[str, Any]]:
    """The allow rules of identity ``name`` on ``topics``' robot (ids ``<name>-<robot>-…``);
    ``every_robot``: the robot's keys as ``safenav/*/…`` (an edge service serving all)."""

    def key(attr: str) -> str:
        spec = getattr(Topics, attr, None)
        if every_robot and isinstance(spec, Topic) and spec.scope == "robot":
            return topics.every_robot(spec)
        return str(getattr(topics, attr))

    def keys(attrs: Sequence[str]) -> list[str]:
        return [key(a) for a in attrs]

    def read_keys(attrs: Sequence[str]) -> list[str]:
        """A subscriber's keys: a ``fleet`` topic's on every robot of the site."""
        specs = [getattr(Topics, a, None) for a in attrs]
        return [
            topics.every_robot(s) if isinstance(s, Topic) and s.readers == "fleet" else key(a)
            for a, s in zip(attrs, specs, strict=True)
        ]

    def adv(attrs: Sequence[str]) -> list[str]:
        return [f"{k}/{ADV_SUFFIX}" for k in keys(attrs)]

    lp, ls = grant.latched_publishes, grant.latched_subscribes
    pub = keys((*grant.publishes, *lp))
    sub = read_keys((*grant.subscribes, *ls))
    rules: list[dict[str, Any]] = []

    def add(suffix: str, messages: Sequence[str], flows: Sequence[str], ks: Sequence[str]) -> None:
        if ks:
            rules.append(_rule(f"{name}-{topics.robot}-{suffix}", messages, flows, ks))

    add("put", ["put", "delete"], _ING, pub)
    add("sub", ["declare_subscriber"], _ING, sub)
    add("recv", ["put", "delete"], _EGR, sub)
    # A cache answers with samples on the topic's own key.
    add("cache-reply", ["reply"], _ING, keys(lp))
    add("cache-recv", ["reply"], _EGR, keys(ls))
    # Advanced publisher: a cache queryable and a detection token under <key>/@adv/**.
    add("adv-pub", ["declare_queryable", "liveliness_token", "reply"], _ING, adv(lp))
    add("adv-pub-q", ["query"], _EGR, adv(lp))
    # Advanced subscriber: queries the caches, watches the publishers' tokens.
    add(
        "adv-sub",
        ["query", "declare_liveliness_subscriber", "liveliness_query", "declare_subscriber"],
        _ING,
        adv(ls),
    )
    add("adv-sub-r", ["reply", "liveliness_token", "put", "delete"], _EGR, adv(ls))
    add("qbl", ["declare_queryable", "reply"], _ING, keys(grant.queryables))
    add("qbl-q", ["query"], _EGR, keys(grant.queryables))
    add("query", ["query"], _ING, keys(grant.queries))
    add("query-r", ["reply"], _EGR, keys(grant.queries))
    add("alive", ["liveliness_token"], _ING, [topics.token(grant_service(name))])
    watch = [topics.alive_any, topics.site_alive_any, ALIVE_ALL]
    add("alive-watch", ["declare_liveliness_subscriber", "liveliness_query"], _ING, watch)
    add("alive-see", ["liveliness_token", "reply"], _EGR, watch)
    for suffix, ks in grant.extra_keys.items():
        add(suffix, ["put"], _ING, ks)
    return rules


def grant_service(ident: str) -> str:
    """The service an identity is (``safety_filter.r3`` → ``safety_filter``)."""
    return ident.split(".", 1)[0]


def acl_config(
    robots: Sequence[str] = ("r1",), *, policy: Mapping[str, Grant] = POLICY
) -> dict[str, Any]:
    """The router's ``access_control`` object for the fleet ``robots`` (deny by default).

    One subject per identity (``cert_common_names``), one policy per identity
    binding it to its rules. An onboard node's identity (:func:`identity`: one
    per robot) gets its grant on its robot's keys only, so ``safety_filter.r3``
    can drive only r3; the edge services get theirs on every robot's keys
    (``safenav/*/…``: they serve the whole site), the launcher and the recorder
    on each robot of the fleet. Declarations flowing *to* a client (egress
    ``declare_subscriber`` / ``declare_queryable``) are allowed for every
    identity on ``safenav/**``: they only tell it which keys exist.
    """
    rules: list[dict[str, Any]] = []
    subjects: list[dict[str, Any]] = []
    policies: list[dict[str, Any]] = []

    def bind(ident: str, rs: list[dict[str, Any]]) -> None:
        rules.extend(rs)
        subjects.append({"id": f"cn-{ident}", "cert_common_names": [ident]})
        policies.append(
            {"id": f"policy-{ident}", "rules": [r["id"] for r in rs], "subjects": [f"cn-{ident}"]}
        )

    for name, grant in policy.items():
        if name in ONBOARD_SERVICES:
            for robot in robots:
                ident = identity(name, robot)
                bind(ident, grant_rules(ident, grant, Topics(robot)))
        elif name in SITE_SERVICES:
            bind(name, grant_rules(name, grant, Topics(robots[0]), every_robot=True))
        else:
            bind(name, [r for robot in robots for r in grant_rules(name, grant, Topics(robot))])
    everyone = [s["id"] for s in subjects]
    rules.append(
        _rule(
            "declarations-to-clients",
            ["declare_subscriber", "declare_queryable", "declare_liveliness_subscriber"],
            _EGR,
            ["safenav/**"],
        )
    )
    policies.append(
        {"id": "policy-declarations", "rules": ["declarations-to-clients"], "subjects": everyone}
    )
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    }


def router_entries(
    ident: Identity | None, *, acl: bool = True, robots: Sequence[str] = ("r1",)
) -> dict[str, Any]:
    """All secure entries of the router: mTLS (if ``ident``) and the ACL (if ``acl``)."""
    out: dict[str, Any] = {} if ident is None else router_tls_entries(ident)
    if acl:
        out["access_control"] = acl_config(robots)
    return out
