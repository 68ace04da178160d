"""The service's latency window: bounded memory, chronological order, percentiles."""

import numpy as np

from service.runner import LatencyWindow, RunStats


def test_window_keeps_the_latest_values_oldest_first():
    w = LatencyWindow(size=4)
    assert len(w) == 0 and np.asarray(w).size == 0
    for v in range(1, 4):
        w.append(v)
    assert np.asarray(w).tolist() == [1, 2, 3]
    for v in range(4, 11):
        w.append(v)
    assert len(w) == 4
    assert np.asarray(w).tolist() == [7, 8, 9, 10]
    w.clear()
    assert len(w) == 0


def test_status_percentiles_come_from_the_latest_frames():
    stats = RunStats()
    assert np.isnan(stats.latency_ms(99))
    for _ in range(20_000):
        stats.latency_ns.append(5_000_000)  # 5 ms, older than the last 10,000
    for _ in range(10_000):
        stats.latency_ns.append(1_000_000)
    assert stats.latency_ms(99) == 1.0
