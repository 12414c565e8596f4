"""Development PKI, the mTLS entries and the access policy table (no network)."""

from __future__ import annotations

import logging
import re
import stat

import pytest
from cryptography import x509

from safenav.errors import ConfigError
from safenav.ratelog import RateLimitedLog
from safenav.security.certs import IDENTITIES, common_name, init_certs, load_identity, main
from safenav.security.zenoh_config import POLICY, acl_config, router_entries, tls_entries
from safenav.topics import Topics

T = Topics("r1")


def test_certs_init_makes_one_ca_signed_certificate_per_service(tmp_path) -> None:
    made = init_certs(tmp_path, hosts=("router",))
    assert [i.name for i in made] == list(IDENTITIES)
    ca = x509.load_pem_x509_certificate((tmp_path / "ca.pem").read_bytes())
    for ident in made:
        cert = x509.load_pem_x509_certificate(ident.cert.read_bytes())
        cert.verify_directly_issued_by(ca)
        assert common_name(ident.cert) == ident.name
        san = cert.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
        assert "router" in san.get_values_for_type(x509.DNSName)
        assert stat.S_IMODE(ident.key.stat().st_mode) == 0o600
    with pytest.raises(ConfigError, match="already holds a CA"):
        init_certs(tmp_path)


def test_cli_and_missing_identity_errors(tmp_path, capsys) -> None:
    assert main(["init", str(tmp_path / "c")]) == 0
    assert main(["init", str(tmp_path / "c")]) == 2
    assert "already holds a CA" in capsys.readouterr().err
    with pytest.raises(ConfigError, match=r"nobody\.pem: tls: file not found"):
        load_identity(tmp_path / "c", "nobody")


def test_tls_entries_name_the_identity_files(tmp_path) -> None:
    init_certs(tmp_path)
    e = tls_entries(load_identity(tmp_path, "safety_filter"))
    assert e["transport/link/tls/enable_mtls"] is True
    assert e["transport/link/tls/connect_certificate"].endswith("safety_filter.pem")
    r = router_entries(load_identity(tmp_path, "router"))
    assert r["transport/link/tls/listen_certificate"].endswith("router.pem")
    assert r["access_control"]["default_permission"] == "deny"


def _puts(acl: dict, cn: str) -> set[str]:
    policy = next(p for p in acl["policies"] if p["subjects"] == [f"cn-{cn}"])
    rules = {r["id"]: r for r in acl["rules"]}
    return {
        k
        for rid in policy["rules"]
        for k in rules[rid]["key_exprs"]
        if "put" in rules[rid]["messages"] and rules[rid]["flows"] == ["ingress"]
    }


def test_only_the_owner_may_put_the_safety_critical_keys() -> None:
    acl = acl_config(("r1", "r2"))
    owners = {
        T.cmd_safe: "safety_filter",
        T.cmd_ref: "path_follower",
        T.zones: "external_sensor",
        T.field: "edf_server",
        T.pose_estimate: "sim",
    }
    for key, owner in owners.items():
        assert [cn for cn in POLICY if key in _puts(acl, cn)] == [owner]
    assert Topics("r2").cmd_safe in _puts(acl, "safety_filter.r2")


def test_rate_limited_log_writes_one_line_per_period_and_counts_the_rest(caplog) -> None:
    now = [0.0]
    rl = RateLimitedLog(logging.getLogger("t"), period_s=1.0, clock=lambda: now[0])
    with caplog.at_level(logging.WARNING):
        assert rl.warning("pose", "rejected %s", "a")
        assert not rl.warning("pose", "rejected %s", "b")
        assert rl.warning("ref", "rejected %s", "c")  # another key is independent
        now[0] = 1.5
        assert rl.warning("pose", "rejected %s", "d")
    assert [r.getMessage() for r in caplog.records] == [
        "rejected a",
        "rejected c",
        "rejected d (+1 similar suppressed)",
    ]


def test_a_robots_identities_drive_only_that_robot() -> None:
    """The fleet's policy: safety_filter.r3 may put r3's cmd_vel/safe, not r5's."""
    acl = acl_config(("r1", "r3", "r5"))
    r3, r5 = Topics("r3"), Topics("r5")
    assert r3.cmd_safe in _puts(acl, "safety_filter.r3")
    assert r5.cmd_safe not in _puts(acl, "safety_filter.r3")
    assert r5.cmd_safe in _puts(acl, "safety_filter.r5")
    assert r3.pose_estimate in _puts(acl, "sim.r3")
    assert r5.pose_estimate not in _puts(acl, "sim.r3")
    assert r3.cmd_ref not in _puts(acl, "path_follower")  # r1's follower, not r3's
    for ident in ("safety_filter.r3", "path_follower.r5", "sim.r3"):
        assert not any(k.startswith("safenav/r1/") for k in _puts(acl, ident)), ident
    # the edge serves every robot of the site: one planner, paths for all
    assert "safenav/*/path" in _puts(acl, "planner")
    assert T.field in _puts(acl, "edf_server")


def _reads(acl: dict, cn: str) -> set[str]:
    policy = next(p for p in acl["policies"] if p["subjects"] == [f"cn-{cn}"])
    rules = {r["id"]: r for r in acl["rules"]}
    return {
        k
        for rid in policy["rules"]
        for k in rules[rid]["key_exprs"]
        if "declare_subscriber" in rules[rid]["messages"] and rules[rid]["flows"] == ["ingress"]
    }


def _covers(patterns: set[str], key: str) -> bool:
    """Whether a key expression of ``patterns`` (``*``: one chunk) covers ``key``."""

    def rx(p: str) -> str:
        return "^" + "/".join("[^/]+" if c == "*" else re.escape(c) for c in p.split("/")) + "$"

    return any(re.match(rx(p), key) for p in patterns)


def test_a_robots_filter_reads_every_announcement_and_puts_only_its_own() -> None:
    """r1's filter subscribes to r2's announcement and cannot put one as r2 (nor r2's
    world one as r1's)."""
    acl = acl_config(("r1", "r2", "r3"))
    r1, r2 = Topics("r1"), Topics("r2")
    assert _covers(_reads(acl, "safety_filter"), r2.announce)  # r1's filter: plain name
    assert _covers(_reads(acl, "safety_filter.r2"), r1.announce)
    assert r1.announce in _puts(acl, "safety_filter")
    assert not _covers(_puts(acl, "safety_filter"), r2.announce)
    assert not _covers(_puts(acl, "safety_filter.r3"), r2.announce)
    for ident in ("path_follower", "sim.r2", "planner", "edf_server"):
        assert not _covers(_puts(acl, ident), r2.announce), ident
    # the worlds hear each other's status (a world waits for its fleet), put only their own
    assert _covers(_reads(acl, "sim.r2"), r1.world_status)
    assert not _covers(_puts(acl, "sim.r2"), r1.world_status)


def test_certs_for_a_fleet_give_each_robots_nodes_their_own(tmp_path) -> None:
    assert main(["init", str(tmp_path), "--robot", "r1", "--robot", "r3"]) == 0
    for ident in ("safety_filter", "safety_filter.r3", "path_follower.r3", "sim.r3", "planner"):
        assert common_name(tmp_path / f"{ident}.pem") == ident
    assert not (tmp_path / "safety_filter.r1.pem").exists()  # r1 keeps the plain names
