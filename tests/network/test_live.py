"""``safenav up --live`` and ``safenav view`` end to end: real processes, loopback only.

A client of our own (:mod:`services.live.client`: the Foxglove WebSocket protocol
spoken with ``websockets``, not the SDK's client) subscribes to every channel the
SDK server advertises during a run and decodes every message from the advertised
schema. The same run is recorded, so the shipped layout is checked against both:
every topic it names is a channel of the live server and of the recording, with
the same type.
"""

from __future__ import annotations

import json
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from app.stack import Stack
from safenav.procs import ProcessGroup, free_port
from safenav.ros2 import channels
from safenav.topics import Topics
from services.live import client
from tests.network.conftest import Net, StartStack
from tests.scripts.generator import load_script

pytestmark = [pytest.mark.network, pytest.mark.slow, pytest.mark.timeout(300)]

T = Topics("r1")
ROOT = Path(__file__).resolve().parents[2]
LAYOUT = ROOT / "docs" / "foxglove" / "safenav_layout.json"
#: What a viewer must see of a run (the issue's list): the map and the field as grids,
#: the zones, the robot's truth and estimate with ε disc and footprints, u_ref and u_safe as
#: arrows, the path, the filter's status as numbers.
MUST_SHOW = {
    channels.MAP_TOPIC,
    f"/{T.field}/grid",
    f"/{T.zones}/markers",
    f"/{T.pose_true}",
    f"/{T.pose_true}/footprint",
    f"/{T.pose_estimate}",
    f"/{T.pose_estimate}/epsilon",
    f"/{T.pose_estimate}/footprint",
    f"/{T.cmd_ref}/arrow",
    f"/{T.cmd_safe}/arrow",
    f"/{T.path}",
    f"/{T.filter_status}/state",
}


def _url(stack: Stack) -> str:
    assert stack.live is not None
    return f"ws://{stack.live[0]}:{stack.live[1]}"


def _mcap_channels(path: Path) -> dict[str, str]:
    with path.open("rb") as fh:
        summary = make_reader(fh).get_summary()
    assert summary is not None
    return {c.topic: summary.schemas[c.schema_id].name for c in summary.channels.values()}


def _watch_all(url: str, least_s: float) -> client.Report:
    """Watch ``url`` for at least ``least_s`` and until every channel advertised so far has
    delivered a decodable message and every channel a viewer must see is there (at most
    60 s: a loaded machine takes longer, never fewer; a channel that never delivers fails
    the checks after the watch)."""
    t0 = time.monotonic()

    def done(rep: client.Report) -> bool:
        got = rep.by_topic()
        return (
            time.monotonic() - t0 >= least_s
            and set(got) >= MUST_SHOW
            and all(rec.decoded > 0 for _, rec in got.values())
        )

    return client.watch(url, 60.0, until=done)


def _assert_every_channel_decodes(rep: client.Report) -> dict[str, str]:
    """Every advertised channel delivered messages, all decoded from its schema; its types."""
    assert rep.subprotocol == "foxglove.sdk.v1"
    got = rep.by_topic()
    counts = {t: rec.count for t, (_, rec) in got.items()}
    for topic, (ch, rec) in got.items():
        assert (ch.encoding, ch.schema_encoding) == ("cdr", "ros2msg"), topic
        assert rec.count > 0, f"{topic}: advertised, nothing delivered ({counts})"
        assert rec.errors == [], topic
        assert rec.decoded == rec.count, topic
    return {t: ch.schema_name for t, (ch, _) in got.items()}


def test_up_live_serves_every_channel_and_one_layout_fits_the_live_run_and_its_recording(
    start_stack: StartStack, tmp_path: Path
) -> None:
    mcap = tmp_path / "run.mcap"
    stack = start_stack(Net.corridor, live=f"127.0.0.1:{free_port()}", record=mcap)
    Net.wait_moving(stack)
    rep = _watch_all(_url(stack), 8.0)
    live = _assert_every_channel_decodes(rep)
    assert set(live) >= MUST_SHOW, sorted(MUST_SHOW - set(live))
    state = rep.by_topic()[f"/{T.filter_status}/state"][1].last
    assert state.mode == "filtering"
    assert state.epsilon_m == pytest.approx(0.25)  # the scenario's filter
    assert stack.wait_done()
    doc = stack.results()  # stops every process: the recording is finished
    assert doc["outcome"] == "reached"
    assert doc["true_violation"] is False
    recorded = _mcap_channels(mcap)
    assert set(recorded) >= MUST_SHOW
    for topic in set(live) & set(recorded):
        assert live[topic] == recorded[topic], topic  # the same types live and recorded
    layout = json.loads(LAYOUT.read_text())
    named = load_script("make_foxglove_layout").topics_of(layout)
    assert named <= set(live), sorted(named - set(live))
    assert named <= set(recorded), sorted(named - set(recorded))
    assert "live view on ws://127.0.0.1:" in (stack.out / "logs" / "live.log").read_text()


def test_a_stalled_client_does_not_delay_the_filter(start_stack: StartStack) -> None:
    """A Foxglove client that subscribes to everything and then stops reading for the whole
    drive: the filter keeps filtering on time (no stale input, no silent drive), the robot
    reaches its goal, and a client that reads meanwhile still gets fresh frames."""
    stack = start_stack(Net.corridor, live=f"127.0.0.1:{free_port()}")
    url = _url(stack)
    stalled: list[client.Report] = []
    slow = threading.Thread(
        target=lambda: stalled.append(client.watch(url, 2.0, stall_s=25.0)), daemon=True
    )
    slow.start()
    Net.wait_moving(stack)
    t_moving = stack.monitor.pose_history[-1][0]
    reader = client.watch(url, 3.0, topics=[f"/{T.pose_true}"])
    assert stack.wait_done()
    slow.join(60.0)
    assert stalled
    late = [t for r in stalled[0].received.values() for t in r.arrivals_s]
    assert max(np.diff(sorted(late))) > 20.0, stalled[0].closed  # it did stop reading (25 s)
    fresh = next(iter(reader.received.values()))
    assert fresh.decoded > 30, fresh.count  # ≈ 30 a second for 3 s while the other stalls
    statuses = Net.driving_statuses(stack, t_moving)
    assert statuses
    assert all(Net.filtering(s) for s in statuses), [s.mode.value for s in statuses]
    rec = stack.record()
    # The drive never went silent, as the base saw it (not as this test's process heard
    # the commands: a loaded machine delays its callbacks, not the world's): no watchdog
    # stop, no gap near the 25 s stall. A starved machine may still deliver a command past
    # its start-by (20 ms after its stamp): the base drops it and brakes at the previous
    # one's deadline, the certified behaviour (seen once in 837 ticks at a load of about 4
    # on 2 cores). A filter the stalled client held up would miss start-bys all along.
    counts, commands = rec["counts"], len(rec["cmd_rx_t_s"])
    assert commands > 100, counts
    assert rec["max_cmd_gap_s"] < 1.0, rec["max_cmd_gap_s"]
    assert counts["watchdog"] == 0, counts
    assert counts.get("deadline", 0) <= max(2, commands // 100), (counts, commands)
    Net.assert_safe(rec)
    assert rec["outcome"] == "reached"


def test_view_attaches_to_a_running_stack_through_its_router(
    start_stack: StartStack, tmp_path: Path
) -> None:
    """``safenav view`` finds the router in the stack's stack.json, serves the same channels
    (the latched ones — field, map, path — too, though they were published before it came),
    and stops with the stack."""
    stack = start_stack(Net.corridor)
    assert json.loads(stack.stack_file.read_text())["router"] == stack.endpoint
    Net.wait_moving(stack)
    port = free_port()
    with ProcessGroup(tmp_path / "view-logs") as group:
        argv = ["view", str(stack.out), "--live", f"127.0.0.1:{port}"]
        view = group.start("view", "app.cli", argv)
        client.connect_when_up(f"ws://127.0.0.1:{port}", Net.wait_s)
        rep = _watch_all(f"ws://127.0.0.1:{port}", 4.0)
        live = _assert_every_channel_decodes(rep)
        assert set(live) >= MUST_SHOW, sorted(MUST_SHOW - set(live))
        stack.stop()  # the stack's stack.json goes: the view stops by itself
        assert view.proc.wait(timeout=30.0) == 0
    out = (tmp_path / "view-logs" / "view.log").read_text()
    assert f"attached to the stack at {stack.endpoint}" in out
    assert "the stack stopped" in out
    assert not (stack.out / "stack.json").exists()


def test_up_secure_live_serves_every_channel_through_the_access_controlled_router(
    start_stack: StartStack, tmp_path: Path
) -> None:
    """With mTLS and access control the live view is the read-only identity ``recorder``:
    the router lets it hear every topic of the robot and its site (the latched topics'
    caches too) and nothing else."""
    stack = start_stack(Net.corridor, live=f"127.0.0.1:{free_port()}", secure=tmp_path / "certs")
    Net.wait_moving(stack)
    live = _assert_every_channel_decodes(_watch_all(_url(stack), 4.0))
    assert set(live) >= MUST_SHOW, sorted(MUST_SHOW - set(live))
    assert "mutual TLS as 'recorder'" in (stack.out / "logs" / "live.log").read_text()
