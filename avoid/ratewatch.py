"""Rate honesty: say when a stream runs more than 20 % below its nominal rate for 2 s.

Pure logic, clock injected: `RateWatch.update` takes the stream's running count and the time
and returns a line to tell (once when the rate falls, once when it recovers), else None.
"""

from __future__ import annotations

from collections import deque

NS_PER_S = 1_000_000_000


class RateWatch:
    """Watch one stream's rate against ``nominal_hz`` over a sliding ``window_s``.

    The rate is ``(count now - count window_s ago) / window_s``; it is *low* when below
    ``(1 - tolerance) nominal_hz``. `reset` forgets the history (when the stream is meant to
    stop, e.g. OBSTACLE_DISTANCE while the radar is stale).

    Examples
    --------
    >>> w = RateWatch("frames", 30.0)
    >>> [w.update(6 * k, k * NS_PER_S // 5) for k in range(12)][-1]  # 30 frames/s: fine
    >>> w = RateWatch("frames", 30.0)
    >>> [w.update(k, k * NS_PER_S // 5) for k in range(12)][-2:]  # 5 frames/s
    ['frames at 5.0/s, 83 % below the nominal 30.0/s for 2 s', None]
    """

    def __init__(self, name: str, nominal_hz: float, window_s: float = 2.0, tolerance: float = 0.2):
        self.name, self.nominal_hz = name, float(nominal_hz)
        self.window_ns, self.tolerance = round(window_s * NS_PER_S), float(tolerance)
        self.low = False
        self._history: deque[tuple[int, int]] = deque()

    def reset(self) -> None:
        self._history.clear()

    def update(self, count: int, now_ns: int) -> str | None:
        h = self._history
        h.append((now_ns, count))
        while len(h) > 1 and now_ns - h[1][0] >= self.window_ns:
            h.popleft()
        t0, c0 = h[0]
        if now_ns - t0 < self.window_ns:
            return None  # less than a window of history
        rate = (count - c0) * NS_PER_S / (now_ns - t0)
        low = rate < (1.0 - self.tolerance) * self.nominal_hz
        if low == self.low:
            return None
        self.low = low
        if low:
            below = 100.0 * (1.0 - rate / self.nominal_hz)
            return (
                f"{self.name} at {rate:.1f}/s, {below:.0f} % below the nominal "
                f"{self.nominal_hz:.1f}/s for {self.window_ns / NS_PER_S:g} s"
            )
        return f"{self.name} back at {rate:.1f}/s (nominal {self.nominal_hz:.1f}/s)"
