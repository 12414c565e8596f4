"""The one node lifecycle: subscriptions, timers, the liveliness token and ``close()``.

Every node of the stack (the services, the onboard nodes, the simulated
world, the ROS 2 adapter, the recorder) is a :class:`NodeBase`: it declares
what it owns through the base — :meth:`~NodeBase.subscribe`,
:meth:`~NodeBase.queryable`, :meth:`~NodeBase.every` (a periodic timer),
:meth:`~NodeBase.later` (a one-shot timer in a named slot: arming a slot again
cancels the previous one, so a re-armed heartbeat never piles up timers),
:meth:`~NodeBase.declare_alive`, :meth:`~NodeBase.on_run_start` (the run's t0 from the
launcher) — and the base undoes all of it on
:meth:`~NodeBase.close` (idempotent): timers cancelled, declarations undone in
reverse order, then :meth:`~NodeBase.on_close` for what the node itself holds
(a worker thread, a record to write). :meth:`~NodeBase.start` runs
:meth:`~NodeBase.on_start` once. Callbacks that may still run after close
check :attr:`~NodeBase.closed`.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import ClassVar

from safenav.bus import Bus, Closeable, QueryHandler, SampleCallback
from safenav.clock import TimerHandle
from safenav.errors import MessageError
from safenav.messages import RunStart, decode
from safenav.topics import DEFAULT_ROBOT, Topics

log = logging.getLogger(__name__)


class NodeBase:
    """Base of every node on a :class:`~safenav.bus.Bus` (see the module docstring).

    ``SERVICE`` is the node's name: its liveliness token is
    ``Topics(robot).alive(SERVICE)`` and its identity in the access policy.
    """

    SERVICE: ClassVar[str] = ""

    def __init__(self, bus: Bus, *, robot: str = DEFAULT_ROBOT) -> None:
        self.bus = bus
        self.clock = bus.clock
        self.topics = Topics(robot)
        self._handles: list[Closeable] = []
        self._timers: list[TimerHandle] = []
        self._slots: dict[str, TimerHandle] = {}
        self._started = False
        self._closed = False

    @property
    def closed(self) -> bool:
        """True once :meth:`close` was called."""
        return self._closed

    # --- lifecycle ------------------------------------------------------------------

    def start(self) -> None:
        """Run :meth:`on_start` once (not after :meth:`close`)."""
        if self._started or self._closed:
            return
        self._started = True
        self.on_start()

    def on_start(self) -> None:
        """Subscribe, arm timers, publish the first state, declare liveliness."""

    def close(self) -> None:
        """Cancel the timers, undo every declaration (newest first), then :meth:`on_close`."""
        if self._closed:
            return
        self._closed = True
        for t in (*self._timers, *self._slots.values()):
            t.cancel()
        self._timers.clear()
        self._slots.clear()
        for h in reversed(self._handles):
            h.close()
        self._handles.clear()
        self.on_close()

    def on_close(self) -> None:
        """Release what the node holds beyond its declarations (idempotent by the base)."""

    # --- what a node owns -----------------------------------------------------------

    def subscribe(self, key_expr: str, callback: SampleCallback, *, history: bool = False) -> None:
        """A subscription undone on close (``history``: latched samples too)."""
        self._handles.append(self.bus.subscribe(key_expr, callback, history=history))

    def queryable(self, key_expr: str, handler: QueryHandler) -> None:
        """A queryable undone on close (``handler`` may run on a transport thread)."""
        self._handles.append(self.bus.declare_queryable(key_expr, handler))

    def on_run_start(self, fn: Callable[[float], None]) -> None:
        """Call ``fn(t0_s)`` once, when the launcher's RunStart arrives (latched: also if it
        came before this node started); later ones with another t0 are logged and ignored."""
        state: dict[str, float] = {}

        def on_sample(_key: str, payload: bytes) -> None:
            try:
                msg = decode(payload, RunStart)
            except MessageError as exc:
                log.warning("%s: rejected run start: %s", self.SERVICE, exc)
                return
            if "t0" in state:
                if msg.t0_s != state["t0"]:
                    log.warning(
                        "%s: ignored a second run start (t0 %.3f, have %.3f)",
                        self.SERVICE,
                        msg.t0_s,
                        state["t0"],
                    )
                return
            state["t0"] = msg.t0_s
            log.info("%s: the run starts at t0 = %.3f (in %.2f s)", self.SERVICE, msg.t0_s,
                     msg.t0_s - self.clock.now())  # fmt: skip
            fn(msg.t0_s)

        self.subscribe(self.topics.run_start, on_sample, history=True)

    def declare_alive(self) -> None:
        """The node's liveliness token ``alive/<SERVICE>`` (in the site's namespace for an
        edge service, else its robot's: :meth:`Topics.token`), undone on close."""
        self._handles.append(self.bus.declare_liveliness(self.topics.token(self.SERVICE)))

    def every(self, period_s: float, fn: Callable[[], None]) -> TimerHandle:
        """A periodic timer on the bus clock, cancelled on close."""
        t = self.clock.call_every(period_s, fn)
        self._timers.append(t)
        return t

    def later(self, slot: str, delay_s: float, fn: Callable[[], None]) -> TimerHandle | None:
        """A one-shot timer in ``slot`` (cancels the slot's previous one); None after close."""
        self.cancel(slot)
        if self._closed:
            return None
        t = self.clock.call_later(delay_s, fn)
        self._slots[slot] = t
        return t

    def cancel(self, slot: str) -> None:
        """Cancel the one-shot timer of ``slot``, if armed."""
        t = self._slots.pop(slot, None)
        if t is not None:
            t.cancel()
