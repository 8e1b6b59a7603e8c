"""The real-time clock's schedule: absolute deadlines, no drift, bounded catch-up (no sockets,
no wall clock: the times are passed in)."""

from __future__ import annotations

import pytest

from sim_bridge.bridge import RealtimeSchedule


def test_quanta_are_due_at_absolute_deadlines_without_drift() -> None:
    s = RealtimeSchedule(0.004, t0=100.0)
    assert s.due(100.0039) == 0
    assert s.next_deadline == pytest.approx(100.004)
    # every wake-up 0.7 ms late: the lateness does not accumulate into the schedule
    for k in range(1, 10_001):
        assert s.due(100.0 + k * 0.004 + 0.0007) == 1
    assert s.next_deadline == pytest.approx(100.0 + 10_001 * 0.004)


def test_a_late_wakeup_runs_the_missed_quanta_at_once() -> None:
    s = RealtimeSchedule(0.004, t0=0.0)
    assert s.due(0.0121) == 3
    assert s.due(0.0122) == 0
    assert s.next_deadline == pytest.approx(0.016)


def test_a_backlog_beyond_the_bound_is_dropped_and_the_schedule_reanchored() -> None:
    s = RealtimeSchedule(0.004, t0=0.0, max_backlog=200)
    assert s.due(2.0) == 200  # 500 quanta late: 200 run, 300 dropped
    assert s.dropped == 300
    assert s.next_deadline == pytest.approx(2.004)
    assert s.due(2.0041) == 1


def test_yielding_before_the_deadline_only_for_long_quanta() -> None:
    assert RealtimeSchedule(0.004, 0.0).spin_s == RealtimeSchedule.SPIN_S  # speed 1
    assert RealtimeSchedule(0.002, 0.0).spin_s == 0.0  # speed 2: sleeps only
