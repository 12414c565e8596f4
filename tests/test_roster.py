"""The one table of the stack's processes (safenav.roster) against what cannot import it.

Every declared service has its folder and answers to its declared name; every
identity has a certificate and its grants; the topic table names only declared
identities; and the compose files (YAML: they cannot import Python) run exactly
the services the table says compose runs — each with the module and the
options of its declaration, under ``--secure`` with its own certificate, in the
fleet file once per robot for an onboard one.
"""

from __future__ import annotations

import importlib
import importlib.util
import re
from pathlib import Path
from typing import Any

import pytest
import yaml

from safenav.roster import IDENTITIES, ONBOARD_SERVICES, PLACEHOLDERS, SITE_SERVICES, Roster
from safenav.security.zenoh_config import POLICY
from safenav.topics import Topics
from sim.scenario import DEFAULT_SCENARIO

ROOT = Path(__file__).resolve().parents[1]
SERVICES = [s for s in Roster.declared() if s.kind != "router" and s.module]
#: What every service folder holds (docs/design.md §3).
FOLDER = ("__main__.py", "config.py", "core.py", "node.py")


@pytest.mark.parametrize("service", SERVICES, ids=lambda s: s.name)
def test_every_service_has_its_folder_and_answers_to_its_name(service: Any) -> None:
    folder = ROOT.joinpath(*service.module.split("."))
    assert (folder / "__main__.py").is_file(), f"{service.name}: no {folder}/__main__.py"
    if service.module.split(".")[0] in ("services", "robot"):
        missing = [f for f in FOLDER if not (folder / f).is_file()]
        assert not missing, f"{service.name}: {folder} lacks {', '.join(missing)}"
    main = importlib.import_module(f"{service.module}.__main__")
    assert service.name == main.SERVICE  # the name its bus session, token and logs use


def test_the_router_is_a_module() -> None:
    assert importlib.util.find_spec(Roster.router.module) is not None


def test_every_template_uses_known_placeholders() -> None:
    for s in Roster.declared():
        for a in s.args:
            used = set(re.findall(r"{(\w+)}", a))
            assert used <= PLACEHOLDERS, (s.name, a)


def test_identities_certificates_and_grants_come_from_the_table() -> None:
    assert set(IDENTITIES) == {s.name for s in Roster.declared() if s.identity}
    # every identity but the router's has its grants in the access policy, nothing else has
    assert set(POLICY) == set(IDENTITIES) - {Roster.router.name}
    for t in Topics.declared():
        for who in (*t.publishers, *t.subscribers):
            assert who in IDENTITIES, (t.name, who)
    assert set(SITE_SERVICES) == {"edf_server", "planner", "external_sensor"}
    assert set(ONBOARD_SERVICES) == {"safety_filter", "path_follower", "sim"}


# --- the compose files -------------------------------------------------------------------


def _compose(name: str) -> dict[str, Any]:
    doc: dict[str, Any] = yaml.safe_load((ROOT / name).read_text(encoding="utf-8"))
    return doc["services"]


def _command(container: dict[str, Any]) -> str:
    """A container's command line as one string (a list, or ``sh -c "exec python …"``)."""
    cmd = container.get("command", [])
    return " ".join(cmd) if isinstance(cmd, list) else str(cmd)


def _module(container: dict[str, Any]) -> str | None:
    m = re.search(r"python -m ([\w.]+)", _command(container))
    return m.group(1) if m else None


def _robot(container: dict[str, Any]) -> str | None:
    m = re.search(r"--robot (\S+)", _command(container))
    return m.group(1) if m else None


COMPOSED = [s for s in Roster.declared() if s.compose]
BY_MODULE = {s.module: s for s in COMPOSED}


def _flags(service: Any) -> list[str]:
    return [a for a in service.args if a.startswith("--")]


def _passes(container: dict[str, Any], flag: str) -> bool:
    """Whether the command passes ``flag`` (also inside ``${VAR:+--flag $VAR}``)."""
    return re.search(rf"(?<![\w-]){re.escape(flag)}(?![\w-])", _command(container)) is not None


@pytest.mark.parametrize("file", ["docker-compose.yml", "docker-compose.secure.yml"])
def test_the_compose_files_run_what_the_table_says(file: str) -> None:
    containers = _compose(file)
    runs = {name: c for name, c in containers.items() if _module(c) is not None}
    assert set(runs) == {s.name for s in COMPOSED}, file
    for name, c in runs.items():
        service = Roster.get(name)
        assert _module(c) == service.module, (file, name)
        for flag in _flags(service):
            assert _passes(c, flag), (file, name, flag)
        for default in re.findall(r"\$\{SCENARIO:-([\w.-]+)\}", _command(c)):
            assert default == DEFAULT_SCENARIO, (file, name)  # the launcher's default


def test_under_secure_every_container_uses_its_own_certificate() -> None:
    base, secure = _compose("docker-compose.yml"), _compose("docker-compose.secure.yml")
    certs = secure["certs"]
    assert "safenav certs init /certs" in _command(certs)  # one leaf per IDENTITIES
    for key in re.findall(r"/certs/([\w.-]+)\.(?:key|pem)", _command(certs)):
        assert key == "ca" or key in IDENTITIES, key  # e.g. the world's key handed to its user
    for s in COMPOSED:
        c = secure[s.name]
        assert s.identity, s.name  # a composed service must have a certificate
        assert "certs:/certs:ro" in c["volumes"], s.name
        words = _command(c).split()
        assert words[words.index("--tls-dir") + 1] == "/certs", s.name
        assert "--identity" not in words  # its identity is its name: one of IDENTITIES
        assert "tls/" in _command(c), s.name  # the router listens, every other connects
        assert "tcp/" not in _command(c), s.name
        assert s.name in base


def test_the_fleet_file_runs_each_edge_service_once_and_each_onboard_one_per_robot() -> None:
    containers = _compose("docker-compose.fleet.yml")
    count: dict[tuple[str, str | None], int] = {}
    for c in containers.values():
        module = _module(c)
        assert module in BY_MODULE, module  # nothing runs that the table does not declare
        service = BY_MODULE[module]
        for flag in _flags(service):
            assert _passes(c, flag), (service.name, flag)
        key = (service.name, _robot(c) if service.per_robot else None)
        count[key] = count.get(key, 0) + 1
    robots = {r for (_n, r) in count if r is not None}
    assert len(robots) >= 2
    want = {(s.name, r) for s in COMPOSED if s.per_robot for r in robots}
    want |= {(s.name, None) for s in COMPOSED if not s.per_robot and s.kind != "router"}
    assert set(count) - {(Roster.router.name, None)} == want
    assert all(n == 1 for k, n in count.items() if k[0] != Roster.router.name)
    assert count[(Roster.router.name, None)] == 2  # the edge's router and the robots'


def test_the_fleet_files_robots_see_each_other_through_their_own_router() -> None:
    """Every filter of the fleet file reads the others' announcements (``--neighbours``)
    and is a client of the robots' router, not the edge's: announcements travel robot to
    robot, and a cut link to the edge does not blind them. Each filter's fleet (who it
    waits for) is the robots: list of the scenario it reads, which holds the file's robots."""
    containers = _compose("docker-compose.fleet.yml")
    filters = [c for c in containers.values() if _module(c) == Roster.safety_filter.module]
    robots = {_robot(c) for c in filters}
    assert len(robots) >= 2
    for c in filters:
        assert _passes(c, "--neighbours"), _robot(c)
        assert "tcp/robot-router:" in _command(c), _robot(c)
        m = re.search(r"--scenario /app/(\S+?)[\s\"]", _command(c) + " ")
        assert m is not None
        scn = yaml.safe_load((ROOT / m.group(1)).read_text(encoding="utf-8"))
        assert {r["name"] for r in scn["robots"]} == robots
        assert scn["filter"]["v_max_mps"] > 0  # what an announcement needs: V
