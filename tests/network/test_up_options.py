"""``safenav up`` options that shape the command lines (no processes started)."""

from __future__ import annotations

import json
import socket
from pathlib import Path

import pytest
import yaml

from app.stack import LIVE, RECORDER, ROUTER, SERVICES, Stack
from safenav.bus import FaultSpec
from safenav.errors import ConfigError, SafenavError
from sim.scenario import SCENARIO_DIR

CORRIDOR = SCENARIO_DIR / "net_corridor.yaml"


def _scenario_with_faults(tmp_path: Path, faults: object) -> Path:
    data = yaml.safe_load(CORRIDOR.read_text())
    data["faults"] = faults
    p = tmp_path / "faulty.yaml"
    p.write_text(yaml.safe_dump(data))
    return p


def test_every_service_takes_the_runs_start_as_its_time_base(tmp_path: Path) -> None:
    st = Stack(CORRIDOR, tmp_path)
    st.endpoint = "tcp/127.0.0.1:7447"
    for name in SERVICES:
        _module, args = st.command(name)
        assert args[args.index("--fault-t0") + 1] == "run"  # RunStart, once all are alive
        if name in ("sim", "external_sensor"):
            assert args[args.index("--t0") + 1] == "run"
    assert "--fault-t0" not in st.command(ROUTER)[1]


def test_scenario_fault_rules_reach_their_service_before_the_environments(
    tmp_path: Path,
) -> None:
    path = _scenario_with_faults(
        tmp_path, {"planner": [{"key_expr": "safenav/**", "partitions": [[10.0, 15.0]]}]}
    )
    st = Stack(
        path,
        tmp_path / "out",
        service_env={"planner": {"SAFENAV_FAULTS": '[{"key_expr": "safenav/**", "drop_p": 0.1}]'}},
    )
    env = st.process_env("planner")
    spec = FaultSpec.from_dict(json.loads(env["SAFENAV_FAULTS"]))
    assert [r.partitions for r in spec.rules] == [((10.0, 15.0),), ()]
    assert [r.drop_p for r in spec.rules] == [0.0, 0.1]
    assert "SAFENAV_FAULTS" not in st.process_env("edf_server")


@pytest.mark.parametrize(
    ("faults", "where"),
    [
        ({"plannr": []}, "faults.plannr"),
        ({"planner": [{"key_expr": "safenav/**", "partitions": [[5.0, 1.0]]}]}, "faults.planner"),
    ],
)
def test_a_bad_scenario_fault_section_fails_before_anything_runs(
    tmp_path: Path, faults: object, where: str
) -> None:
    with pytest.raises(ConfigError, match=where):
        Stack(_scenario_with_faults(tmp_path, faults), tmp_path / "out")


def test_secure_command_lines_use_tls_everywhere(tmp_path: Path) -> None:
    st = Stack(CORRIDOR, tmp_path, secure=tmp_path / "certs", robot="r7")
    st.endpoint = "tls/127.0.0.1:7447"
    router = st.command(ROUTER)[1]
    assert router[:2] == ["--listen", "tls/127.0.0.1:7447"]
    assert router[router.index("--tls-dir") + 1] == str(tmp_path / "certs")
    assert "--acl" in router
    assert router[router.index("--robot") + 1] == "r7"
    for name in SERVICES:
        args = st.command(name)[1]
        assert args[args.index("--tls-dir") + 1] == str(tmp_path / "certs")
        assert args[args.index("--connect") + 1] == "tls/127.0.0.1:7447"


def test_record_starts_the_mcap_recorder_as_a_client_of_the_router(tmp_path: Path) -> None:
    st = Stack(CORRIDOR, tmp_path, record=tmp_path / "run.mcap")
    st.endpoint = "tcp/127.0.0.1:7447"
    module, args = st.command(RECORDER)
    assert module == "services.recorder"
    assert args == [
        "--robot",
        "r1",
        "--mode",
        "client",
        "--connect",
        "tcp/127.0.0.1:7447",
        "--out",
        str(tmp_path / "run.mcap"),
    ]


def test_the_up_command_takes_secure_and_record() -> None:
    from app.cli import build_parser

    args = build_parser().parse_args(["up", "--secure", "--record", "r.mcap"])
    assert args.secure == "out/certs"
    assert args.record == "r.mcap"
    args = build_parser().parse_args(["up", "fig1_room", "--secure", "my/certs"])
    assert (args.scenario, args.secure, args.record) == ("fig1_room", "my/certs", None)


def test_a_secure_recording_uses_the_recorder_identity(tmp_path: Path) -> None:
    st = Stack(CORRIDOR, tmp_path, secure=tmp_path / "certs", record=tmp_path / "run.mcap")
    st.endpoint = "tls/127.0.0.1:7447"
    module, args = st.command(RECORDER)
    assert module == "services.recorder"
    assert args[args.index("--connect") + 1] == "tls/127.0.0.1:7447"
    assert args[args.index("--tls-dir") + 1] == str(tmp_path / "certs")
    assert "--identity" not in args  # its default is "recorder"


def test_live_starts_the_live_view_as_a_client_of_the_router_watching_the_robots(
    tmp_path: Path,
) -> None:
    st = Stack(CORRIDOR, tmp_path, live="127.0.0.1:8800")
    st.endpoint = "tcp/127.0.0.1:7447"
    module, args = st.command(LIVE)
    assert module == "services.live"
    assert args == [
        "--mode",
        "client",
        "--connect",
        "tcp/127.0.0.1:7447",
        "--live",
        "127.0.0.1:8800",
        "--watch",
        "r1",
    ]
    secure = Stack(CORRIDOR, tmp_path, live="0.0.0.0:9000", secure=tmp_path / "certs")
    secure.endpoint = "tls/127.0.0.1:7447"
    args = secure.command(LIVE)[1]
    assert args[args.index("--identity") + 1] == RECORDER  # a read-only observer
    with pytest.raises(ConfigError, match="--live"):
        Stack(CORRIDOR, tmp_path, live="8765")
    with socket.socket() as taken:  # a port in use is refused before anything runs
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        with pytest.raises(ConfigError, match="listens there already"):
            Stack(CORRIDOR, tmp_path, live=f"127.0.0.1:{port}")


def test_the_up_command_takes_live_and_the_view_command_its_stack() -> None:
    from app.cli import build_parser

    assert build_parser().parse_args(["up", "--live"]).live == "127.0.0.1:8765"
    assert build_parser().parse_args(["up", "--live", "0.0.0.0:9"]).live == "0.0.0.0:9"
    assert build_parser().parse_args(["up"]).live is None
    args = build_parser().parse_args(["view"])
    assert (args.stack, args.router, args.live) == ("out/up", None, "127.0.0.1:8765")
    args = build_parser().parse_args(["view", "--router", "tcp/10.0.0.2:7447", "--live", "h:1"])
    assert (args.router, args.live) == ("tcp/10.0.0.2:7447", "h:1")


def test_view_needs_a_running_stack_or_a_router(tmp_path: Path) -> None:
    from app.view import read_stack_file, view_argv

    with pytest.raises(SafenavError, match="no running stack"):
        read_stack_file(tmp_path)
    (tmp_path / "stack.json").write_text('{"router": "tcp/127.0.0.1:7447", "robots": ["r1"]}')
    path, doc = read_stack_file(tmp_path)
    assert path == tmp_path / "stack.json"
    assert doc["router"] == "tcp/127.0.0.1:7447"
    (tmp_path / "stack.json").write_text("{}")
    with pytest.raises(SafenavError, match="not a stack file"):
        read_stack_file(tmp_path)
    argv = view_argv("tls/h:1", "127.0.0.1:2", tls_dir="c", robots=["r1", "r2"])
    assert argv == [
        "--mode", "client", "--connect", "tls/h:1", "--live", "127.0.0.1:2",
        "--watch", "r1", "--watch", "r2", "--tls-dir", "c", "--identity", "recorder",
    ]  # fmt: skip
