"""The missed-deadline warning: one line at the first miss, then counts at growing intervals."""

from __future__ import annotations

from quadinv_mav.offboard.deadline import DeadlineMonitor, LateLog


def test_a_steady_stream_of_misses_logs_a_few_lines_not_one_per_second() -> None:
    log = LateLog(first_s=2.0, max_s=60.0)
    lines: list[tuple[int, str]] = []
    for second in range(100):  # one more miss every wall second, checked ten times a second
        for tenth in range(10):
            note = log.note(second + 1, 0.006, second + tenth / 10)
            if note is not None:
                lines.append((second, note))
    # at 0 s, then after 2, 4, 8, 16 and 32 s more: 0, 2, 6, 14, 30, 62
    assert [s for s, _ in lines] == [0, 2, 6, 14, 30, 62]
    assert lines[0][1] == ("setpoint stream late: 1 missed deadline (deadline 6.0 ms); further "
                           "misses are counted and reported at growing intervals")
    assert lines[-1][1] == ("setpoint stream late: 32 more missed deadlines in the last 32 s "
                            "(63 in total)")
    assert log.reported == 63


def test_nothing_new_is_never_logged_and_the_interval_is_capped() -> None:
    log = LateLog(first_s=2.0, max_s=5.0)
    assert log.note(0, 0.004, 0.0) is None
    assert log.note(3, 0.004, 0.0) is not None
    assert log.note(3, 0.004, 100.0) is None  # no new miss: silent however long
    times = [t for t in range(100, 200) if log.note(t, 0.004, float(t)) is not None]
    assert times == [100, 104, 109, 114, 119, 124, 129, 134, 139, 144, 149, 154, 159, 164,
                     169, 174, 179, 184, 189, 194, 199]


def test_the_monitor_counts_misses_on_its_clock_and_notes_them_on_the_wall() -> None:
    mon = DeadlineMonitor(0.004, 1.5)
    mon.record_send(0.0, 0.0)
    mon.record_send(0.020, 0.020)  # a 20 ms gap: 4 missed periods
    assert mon.missed == 4
    assert mon.late_note(0.020) is not None and mon.late_note(0.5) is None
