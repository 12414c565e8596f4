"""A running safety filter (in-process, memory bus, simulated clock) under hostile input.

Random and mutated payloads go to its three inputs (pose, reference, field),
interleaved with valid ones and with fields whose outer checksum is right but
whose inner bytes are mutated. Checked: nothing escapes, every u_safe it
publishes is finite and within v_max, every rejection is counted (the
expected number is computed independently with ``decode`` and
``DistanceField.from_bytes``), and a rejected field never replaces the good one.
"""

from __future__ import annotations

import logging
import math
import random
from collections import Counter

from mutate import FIELD_BYTES, N, mutate_bytes, payloads, seeds

from robot.safety_filter.config import SafetyFilterConfig
from robot.safety_filter.node import SafetyFilterNode
from safenav.bus import MemoryNetwork
from safenav.errors import FieldFormatError, MessageError
from safenav.field import DistanceField
from safenav.messages import FieldMsg, Pose2D, VelocityCommand, decode, encode
from safenav.topics import Topics

log = logging.getLogger(__name__)
T = Topics("r1")
V_MAX = 0.6
CONFIG = SafetyFilterConfig(
    rate_hz=100.0, status_rate_hz=10.0, pose_timeout_s=0.1, ref_timeout_s=0.2, v_max_mps=V_MAX
)


class _Held:
    """The field a filter holds, by the documented rule (safenav.versions), kept here on its
    own: a higher version, or another origin's once the held origin was silent 3 s."""

    def __init__(self, version: int) -> None:
        self.origin, self.version, self.heard_s = "", version, 0.0

    def rejected(self, payload: bytes, now_s: float) -> bool:
        """Whether the filter must count ``payload`` rejected; takes it if it must."""
        try:
            msg = decode(payload, FieldMsg)
        except MessageError:
            return True
        if msg.origin == self.origin:
            self.heard_s = now_s
        silent = now_s - self.heard_s >= CONFIG.field_origin_timeout_s
        if not (msg.version > self.version or (msg.origin != self.origin and silent)):
            return False  # older, or a re-send: ignored, not rejected
        try:
            DistanceField.from_bytes(msg.data)
        except (FieldFormatError, Exception):
            return True
        self.origin, self.version, self.heard_s = msg.origin, msg.version, now_s
        return False


def test_a_running_filter_survives_hostile_input_and_counts_every_rejection() -> None:
    net = MemoryNetwork()
    clock = net.clock
    probe = net.bus("probe")
    out: list[VelocityCommand] = []
    probe.subscribe(T.cmd_safe, lambda _k, p: out.append(decode(p, VelocityCommand)))
    node = SafetyFilterNode(net.bus("filter"), CONFIG, robot="r1")
    node.start()
    good_field = encode(FieldMsg.from_data(1, FIELD_BYTES, seq=1))
    probe.publish_latched(T.field, good_field)
    clock.advance(0.0)
    assert node.field_version == 1
    rng = random.Random(7)
    corpus = [m for m in seeds() if isinstance(m, Pose2D | VelocityCommand | FieldMsg)]
    expected: Counter[str] = Counter()
    held = _Held(1)
    seq = 10
    for i, payload in enumerate(payloads(N, seed=2, corpus=corpus)):
        r = rng.random()
        if r < 0.45:
            topic = T.pose_estimate
            try:
                pose = decode(payload, Pose2D)
                bad = pose.frame != "map"
            except MessageError:
                bad = True
            expected["rejected"] += bad
        elif r < 0.9:
            topic = T.cmd_ref
            try:
                decode(payload, VelocityCommand)
            except MessageError:
                expected["rejected"] += 1
        else:
            topic = T.field
            if rng.random() < 0.3:  # outer checksum right, inner bytes mutated
                inner = mutate_bytes(FIELD_BYTES, rng) or b"\x00"
                payload = encode(FieldMsg.from_data(held.version + 1, inner))  # noqa: PLW2901
            expected["rejected"] += held.rejected(payload, clock.now())
        probe.publish(topic, payload)
        if i % 4 == 0:  # keep good inputs flowing: the filter must keep working
            seq += 1
            x, y = rng.uniform(-4.0, 1.9), rng.uniform(-4.0, 4.0)
            probe.publish(T.pose_estimate, encode(Pose2D(x_m=x, y_m=y, seq=seq)))
            vx, vy = rng.uniform(-19.0, 19.0), rng.uniform(-5.0, 5.0)
            probe.publish(T.cmd_ref, encode(VelocityCommand(vx_mps=vx, vy_mps=vy, seq=seq)))
        clock.advance(0.002)
    clock.advance(0.05)
    speeds = [math.hypot(c.vx_mps, c.vy_mps) for c in out]
    counts = dict(node.counts)
    log.warning(
        "filter fuzz: %d payloads, %d u_safe, max |u| %.4f m/s, counts %s, expected rejected %d",
        N,
        len(out),
        max(speeds),
        counts,
        expected["rejected"],
    )
    assert len(out) >= int(N * 0.002 * CONFIG.rate_hz * 0.9)  # it kept its own rate
    assert all(math.isfinite(c.vx_mps) and math.isfinite(c.vy_mps) for c in out)
    assert max(speeds) <= V_MAX + 1e-9
    assert counts["rejected"] == expected["rejected"]
    assert counts["rejected"] > N // 2
    assert node.field_version == held.version  # only fields that passed every check
    assert node.field is not None
    node.close()
