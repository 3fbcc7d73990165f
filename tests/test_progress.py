"""The proof of progress behind the PLC heartbeat and the watchdog (a fake clock)."""

from __future__ import annotations

from edge.cell import Progress


class Clock:
    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


def test_a_turning_loop_makes_progress() -> None:
    clock = Clock()
    p = Progress(stall_s=3.0, clock=clock)
    for _ in range(10):
        clock.now += 1.0
        p.turn()
        assert p.stalled() is None


def test_a_loop_that_stops_turning_is_stalled() -> None:
    clock = Clock()
    p = Progress(stall_s=3.0, clock=clock)
    clock.now += 2.9
    assert p.stalled() is None
    clock.now += 0.2
    assert "not turned for 3.1 s" in (p.stalled() or "")


def test_a_stage_within_its_budget_is_progress_even_when_long() -> None:
    clock = Clock()
    p = Progress(stall_s=1.0, clock=clock)
    with p.stage("acquire", budget_s=10.0):
        clock.now += 9.0
        assert p.stalled() is None  # longer than stall_s, within the stage's budget
        clock.now += 1.5
        assert p.stalled() == "stage acquire running for 10.5 s (budget 10 s)"
    assert p.stalled() is None  # it ended: the loop turned


def test_a_stage_that_raises_still_ends() -> None:
    clock = Clock()
    p = Progress(stall_s=1.0, clock=clock)
    try:
        with p.stage("detect", budget_s=0.5):
            clock.now += 0.1
            raise ValueError("boom")
    except ValueError:
        pass
    clock.now += 0.9
    assert p.stalled() is None
    clock.now += 0.2
    assert p.stalled() is not None
