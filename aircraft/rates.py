"""The one rate meter: how often something happens, from the time stamps of its events.

Used for a source's sample rate (source clock), a MAVLink message type's arrival rate, the loop's
tick rate and the dashboard's refresh rate. Pure bookkeeping: the caller passes the stamps (any
clock, any unit); nothing here reads a clock.
"""

from __future__ import annotations

import collections
import threading


class RateMeter:
    """The recent rate of events from their time stamps, and the mean rate over all of them.

    - ``size``: keep the newest ``size`` stamps (None: no count limit);
    - ``window``: keep only stamps within ``window`` of the newest one (None: no time limit);
    - ``per_second``: stamps per second of the clock (1 for seconds, 1e9 for nanoseconds).

    ``rate_hz()`` is ``(n - 1) / (newest - oldest)`` over the kept stamps (0 with fewer than two or
    no time between them); ``rate_hz(now)`` first drops the stamps older than ``window`` before
    ``now`` and measures the span up to ``now`` at least, so a stream that stopped reads slower and
    slower. ``mean_rate_hz()``: ``(count - 1) / (latest - earliest)`` over every stamp ever added
    (None when undefined). One thread adds, any thread reads.
    """

    __slots__ = ("_t", "_window", "_per_second", "_lock", "count", "earliest", "latest")

    def __init__(self, size: int | None = 64, *, window: float | None = None, per_second: float = 1.0) -> None:
        if size is not None and size < 2:
            raise ValueError(f"size must be >= 2 (a rate needs two stamps), got {size!r}")
        if window is not None and not window > 0:
            raise ValueError(f"window must be > 0, got {window!r}")
        self._t: collections.deque = collections.deque(maxlen=size)
        self._window = window
        self._per_second = per_second
        self._lock = threading.Lock()
        self.count = 0
        self.earliest: float | None = None
        self.latest: float | None = None

    def add(self, t) -> None:
        with self._lock:
            self._t.append(t)
            if self._window is not None:
                while self._t[0] < t - self._window:
                    self._t.popleft()
            self.count += 1
            if self.earliest is None or t < self.earliest:
                self.earliest = t
            if self.latest is None or t > self.latest:
                self.latest = t

    def rate_hz(self, now=None) -> float:
        with self._lock:
            t = list(self._t)
        if now is not None and self._window is not None:
            t = [x for x in t if x >= now - self._window]
        if len(t) < 2 or t[-1] <= t[0]:
            return 0.0
        span = t[-1] - t[0]
        if now is not None:
            span = max(span, now - t[0])
        return (len(t) - 1) * self._per_second / span

    def mean_rate_hz(self) -> float | None:
        if self.count < 2 or self.earliest is None or self.latest is None or not self.latest > self.earliest:
            return None
        return (self.count - 1) * self._per_second / (self.latest - self.earliest)
