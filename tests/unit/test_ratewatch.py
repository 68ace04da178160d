"""RateWatch: low after a whole window below 80 % of nominal, once; back once; reset."""

from avoid.ratewatch import NS_PER_S, RateWatch

TICK = NS_PER_S // 10


def feed(watch, rate_hz, start_count, start_ns, seconds):
    out = []
    for k in range(1, int(seconds * 10) + 1):
        out.append(watch.update(start_count + int(rate_hz * k / 10), start_ns + k * TICK))
    return (
        [x for x in out if x],
        start_count + int(rate_hz * seconds),
        start_ns + int(seconds * 10) * TICK,
    )


def test_falls_once_and_recovers_once():
    w = RateWatch("maps", 15.0)
    said, c, t = feed(w, 15.0, 0, 0, 5)
    assert said == [] and not w.low
    said, c, t = feed(w, 11.0, c, t, 5)  # 27 % below: low after the window is mostly slow
    assert len(said) == 1 and said[0].startswith("maps at") and w.low
    said, c, t = feed(w, 15.0, c, t, 5)
    assert len(said) == 1 and said[0].startswith("maps back at") and not w.low


def test_twenty_percent_is_the_limit():
    w = RateWatch("maps", 10.0)
    said, _, _ = feed(w, 8.5, 0, 0, 6)  # 15 % below: within tolerance
    assert said == []


def test_reset_needs_a_new_window():
    w = RateWatch("maps", 15.0)
    feed(w, 15.0, 0, 0, 3)
    w.reset()
    assert w.update(100, 10 * NS_PER_S) is None  # no history: nothing said
