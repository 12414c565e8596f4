"""``safenav up`` options that shape the command lines (no processes started)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml

from app.stack import RECORDER, ROUTER, SERVICES, Stack
from safenav.bus import FaultSpec
from safenav.errors import ConfigError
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
