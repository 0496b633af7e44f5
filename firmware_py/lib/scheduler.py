"""Cooperative task scheduler driven by a declarative task table, in simulated time.

Design (after ArduPilot's ``SCHED_TASK`` table and Betaflight's task list)
----------------------------------------------------------------------------
- The whole CPU plan is one table of :class:`TaskSpec` rows: ``name``, ``fn``, ``rate_hz``,
  ``budget_us``, ``priority`` (0 runs first). Nothing else decides when a task runs.
- Time: :meth:`Scheduler.tick` is called once per lockstep step with the firmware clock in
  integer microseconds (the plant's ``time_usec`` in SITL). A task is due when
  ``now_us >= next_due_us``; then ``next_due_us += period_us`` with ``period_us =
  round(1e6 / rate_hz)``. Integer arithmetic keeps the phase exact: at a 400 Hz lockstep a
  100 Hz task runs on every 4th step, 50 Hz on every 8th, forever, whatever the wall clock does.
  If the clock jumps ahead by more than one period (a missed step), the task runs once and is
  re-phased to ``now_us + period_us`` (counted in ``skipped``), never run in a burst.
  Time going backwards is ignored (the tick does nothing and ``backwards`` counts it).
- ``fn(now_s, dt_s)`` gets the clock in seconds and the simulated time since its own previous
  run (its nominal period on the first run), clamped to ``[0, 4 * period]`` as PX4 clamps
  controller dt.
- Measurement: each run is timed with ``time.perf_counter`` (a *measurement* of CPU cost, the
  only wall-clock use here). Per task: run count, mean, max, overruns (runs longer than
  ``budget_us``) and a p99 over the last :data:`RING_SIZE` runs (a fixed preallocated ring, so
  the hot path does not allocate). :meth:`Scheduler.stats` returns :class:`TaskStatsRecord`
  values whose field names are the TASK_STATS message fields (mavlink_defs/asmc.xml).
- ``TaskSpec.after()``: an optional hook of one row, called right after that task ran (not
  timed). The firmware uses it to send the motor output as soon as the attitude task has
  produced it, before the slower tasks of the same step run (they then overlap with the plant's
  physics step). ``tick(now_us, after)`` also takes a hook called after every task as
  ``after(spec)``.
"""

from __future__ import annotations

import heapq
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass

RING_SIZE = 512
_RING_LAST = RING_SIZE - 1
_perf = time.perf_counter


@dataclass(frozen=True)
class TaskSpec:
    """One row of the task table.

    name: <= 16 characters (TASK_STATS.name is char[16]); fn(now_s, dt_s) -> None;
    rate_hz: run rate in simulated time [Hz]; budget_us: CPU time allowed per run [us];
    priority: order within one tick, lower first; after: None or a hook run right after the task.
    """

    name: str
    fn: Callable[[float, float], None]
    rate_hz: float
    budget_us: float
    priority: int = 0
    after: Callable[[], None] | None = None  # called right after each run (not timed)

    def __post_init__(self) -> None:
        if not self.name or len(self.name) > 16:
            raise ValueError(f"task {self.name!r}: name must be 1..16 characters")
        if not (self.rate_hz > 0.0 and self.rate_hz <= 1e6):
            raise ValueError(f"task {self.name}: rate_hz must be in (0, 1e6], got {self.rate_hz!r}")
        if not self.budget_us > 0.0:
            raise ValueError(f"task {self.name}: budget_us must be > 0, got {self.budget_us!r}")


@dataclass(frozen=True)
class TaskStatsRecord:
    """Statistics of one task; field names and units as in the TASK_STATS message."""

    task_index: int
    task_count: int
    name: str
    rate_hz: float
    budget_us: float
    mean_us: float
    max_us: float
    p99_us: float
    run_count: int
    overrun_count: int
    skipped_count: int = 0


class _TaskState:
    __slots__ = ("spec", "fn", "after", "period_us", "next_due_us", "last_run_us", "runs", "overruns",
                 "sum_us", "max_us", "ring", "ring_pos", "skipped", "budget_s", "dt_max_s")

    def __init__(self, spec: TaskSpec) -> None:
        self.spec = spec
        self.fn = spec.fn
        self.after = spec.after
        self.period_us = max(1, int(round(1e6 / spec.rate_hz)))
        self.next_due_us: int | None = None
        self.last_run_us: int | None = None
        self.runs = 0
        self.overruns = 0
        self.skipped = 0
        self.sum_us = 0.0
        self.max_us = 0.0
        self.ring = [0.0] * RING_SIZE
        self.ring_pos = 0
        self.budget_s = spec.budget_us * 1e-6
        self.dt_max_s = 4.0 * self.period_us * 1e-6


class Scheduler:
    """Runs the due tasks of a task table once per :meth:`tick`."""

    def __init__(self, tasks: Iterable[TaskSpec]) -> None:
        specs = list(tasks)
        names = [t.name for t in specs]
        dup = {n for n in names if names.count(n) > 1}
        if dup:
            raise ValueError(f"task table: duplicate task names {sorted(dup)}")
        if not specs:
            raise ValueError("task table: no tasks")
        self.table: tuple[TaskSpec, ...] = tuple(specs)
        # run order: priority, then table order (stable sort)
        self._states = [_TaskState(s) for s in specs]
        self._order = sorted(self._states, key=lambda st: st.spec.priority)
        self._last_now_us: int | None = None
        self.backwards = 0
        self.ticks = 0

    def tick(self, now_us: int, after: Callable[[TaskSpec], None] | None = None) -> int:
        """Run every task due at ``now_us`` (priority order); returns how many ran."""
        last = self._last_now_us
        if last is not None and now_us < last:
            self.backwards += 1
            return 0
        self._last_now_us = now_us
        self.ticks += 1
        now_s = now_us * 1e-6
        ran = 0
        perf = _perf
        for st in self._order:
            nd = st.next_due_us
            if nd is None:
                nd = now_us
            elif now_us < nd:
                continue
            lr = st.last_run_us
            if lr is None:
                dt_s = st.period_us * 1e-6
            else:
                dt_s = (now_us - lr) * 1e-6
                if dt_s > st.dt_max_s:
                    dt_s = st.dt_max_s
            t0 = perf()
            st.fn(now_s, dt_s)
            el = perf() - t0
            st.last_run_us = now_us
            nd += st.period_us
            if nd <= now_us:  # fell behind by more than a period: re-phase, no burst
                st.skipped += 1
                nd = now_us + st.period_us
            st.next_due_us = nd
            us = el * 1e6
            st.runs += 1
            st.sum_us += us
            if us > st.max_us:
                st.max_us = us
            if el > st.budget_s:
                st.overruns += 1
            p = st.ring_pos
            st.ring[p] = us
            st.ring_pos = p + 1 if p < _RING_LAST else 0
            ran += 1
            if st.after is not None:
                st.after()
            if after is not None:
                after(st.spec)
        return ran

    def stats(self, index: int | None = None) -> list[TaskStatsRecord]:
        """Per-task statistics, in table order (``index``: only that task's, a list of one)."""
        n = len(self._states)
        which = range(n) if index is None else (index,)
        return [self._record(i, n) for i in which]

    def _record(self, i: int, n: int) -> TaskStatsRecord:
        st = self._states[i]
        k = min(st.runs, RING_SIZE)
        if k:
            # the element at index min(k - 1, int(0.99 k)) of the sorted window, found as the
            # (k - index)-th largest: a small heap instead of sorting 512 values (TASK_STATS
            # streams these several times a second)
            top = k - min(k - 1, int(0.99 * k))
            p99 = heapq.nlargest(top, st.ring[:k] if st.runs < RING_SIZE else st.ring)[-1]
        else:
            p99 = 0.0
        return TaskStatsRecord(
            task_index=i, task_count=n, name=st.spec.name, rate_hz=st.spec.rate_hz,
            budget_us=st.spec.budget_us, mean_us=(st.sum_us / st.runs) if st.runs else 0.0,
            max_us=st.max_us, p99_us=p99, run_count=st.runs, overrun_count=st.overruns,
            skipped_count=st.skipped,
        )


def format_stats(records: Sequence[TaskStatsRecord]) -> str:
    """A fixed-width table of task statistics (for logs and the benchmark). ``mean_us`` and
    ``max_us`` cover every run; ``p99_last`` is the p99 of the last :data:`RING_SIZE` runs only
    (after a landing those are idle runs, so it can be far below the mean)."""
    lines = [f"{'task':<12}{'rate_hz':>8}{'budget':>9}{'runs':>9}{'mean_us':>9}{'p99_last':>9}"
             f"{'max_us':>10}{'overrun':>9}"]
    for r in records:
        lines.append(f"{r.name:<12}{r.rate_hz:>8.0f}{r.budget_us:>9.0f}{r.run_count:>9d}{r.mean_us:>9.1f}"
                     f"{r.p99_us:>9.1f}{r.max_us:>10.1f}{r.overrun_count:>9d}")
    return "\n".join(lines)
