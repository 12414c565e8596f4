"""The live view's pure parts: the bounded hand-off from the bus to the server's worker.

Bus callbacks must never wait (they run on the bus's dispatch thread, and a
subscriber that stops reading would, through the router, hold back what it
forwards): :meth:`Handoff.put` only stores the sample and returns. The worker
(:meth:`Handoff.get`) converts and serves at its own pace. What waits is the
newest sample of each key, in the order the keys first arrived: a newer sample
of a key still waiting replaces the older one (counted ``replaced``: the worker
fell behind and that frame is dropped), and at most ``max_keys`` keys wait (a
sample of another key is then refused, counted ``refused``). So the memory
held is one sample per key, whatever the rates, and a burst of one topic
cannot starve the others: each waiting key is served once per pass.
"""

from __future__ import annotations

import threading
from collections import Counter, OrderedDict
from typing import NamedTuple


class Sample(NamedTuple):
    """One bus sample: its key, payload and arrival time (ns since the epoch)."""

    key: str
    payload: bytes
    t_ns: int


class Handoff:
    """Newest sample per key, first-arrival order, at most ``max_keys`` waiting."""

    def __init__(self, max_keys: int) -> None:
        if max_keys < 1:
            raise ValueError(f"max_keys must be >= 1 (got {max_keys})")
        self.max_keys = max_keys
        self.counts: Counter[str] = Counter()
        self._waiting: OrderedDict[str, Sample] = OrderedDict()
        self._cond = threading.Condition()
        self._closed = False

    def put(self, key: str, payload: bytes, t_ns: int) -> None:
        """Store a sample; never blocks (beyond a dictionary update under the lock)."""
        with self._cond:
            if self._closed:
                return
            if key in self._waiting:
                self.counts["replaced"] += 1
            elif len(self._waiting) >= self.max_keys:
                self.counts["refused"] += 1
                return
            self._waiting[key] = Sample(key, payload, t_ns)  # an existing key keeps its place
            self.counts["put"] += 1
            self._cond.notify()

    def get(self, timeout_s: float | None = None) -> Sample | None:
        """The oldest waiting key's newest sample, or None on timeout or once closed."""
        with self._cond:
            if not self._waiting and not self._closed:
                self._cond.wait(timeout_s)
            if self._closed or not self._waiting:
                return None
            _, sample = self._waiting.popitem(last=False)
            return sample

    def waiting(self) -> int:
        """How many keys wait."""
        with self._cond:
            return len(self._waiting)

    def close(self) -> None:
        """Drop what waits and wake the worker; later puts are ignored."""
        with self._cond:
            self._closed = True
            self._waiting.clear()
            self._cond.notify_all()
