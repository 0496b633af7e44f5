"""Run a list of cases on Dask distributed; rows appended to ``results.jsonl`` as they finish.

By default an embedded ``LocalCluster`` (one single-threaded worker process per core, or
``workers``); with ``scheduler`` (``tcp://HOST:PORT``) an existing Dask cluster. Each flight is
one task (``sitl.campaign.fly_case``): a flight that raises comes back as an error row; a worker
that dies has its task re-run elsewhere by the scheduler (``distributed.scheduler.allowed-failures``,
:data:`ALLOWED_FAILURES` on the embedded cluster), and a task that kills workers every time becomes
an error row too. ``resume`` runs only the
cases whose id is not in the results file yet.
"""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path

from sitl.campaign import case_id, error_row, fly_case, succeeded

RESULTS = "results.jsonl"
#: how many worker deaths a flight may cause before it is given up (``KilledWorker``, an error row):
#: Dask's ``distributed.scheduler.allowed-failures``, set explicitly on the embedded cluster; an
#: external scheduler uses its own configuration (docs/campaigns.md: start it with
#: ``DASK_DISTRIBUTED__SCHEDULER__ALLOWED_FAILURES=3``)
ALLOWED_FAILURES = 3


def read_rows(path: Path) -> list[dict]:
    """The rows of a results file (a torn last line, from a killed campaign, is skipped)."""
    rows = []
    p = Path(path)
    if not p.exists():
        return rows
    for line in p.read_text().splitlines():
        line = line.strip()
        if not line:
            continue
        try:
            rows.append(json.loads(line))
        except json.JSONDecodeError:
            continue
    return rows


def _repair_tail(path: Path) -> None:
    """Cut a torn last line (a campaign killed while writing) so that appends start on a new line."""
    data = path.read_bytes()
    if data and not data.endswith(b"\n"):
        path.write_bytes(data[: data.rfind(b"\n") + 1])


def _fmt_s(s: float) -> str:
    s = int(round(s))
    return f"{s // 3600}h{s % 3600 // 60:02d}m" if s >= 3600 else f"{s // 60}m{s % 60:02d}s"


class Progress:
    """One stderr line per finished flight (at most one a second, and the last): flights done,
    failed (error rows, diverged or not completed; of which errors), flights/min, ETA."""

    def __init__(self, total: int, stream=sys.stderr, min_interval_s: float = 1.0) -> None:
        self.total, self.done, self.failed, self.errors = total, 0, 0, 0
        self.t0 = time.perf_counter()
        self.stream, self.min_interval_s, self._last = stream, min_interval_s, -1e9

    def update(self, row: dict) -> None:
        self.done += 1
        self.failed += 0 if succeeded(row) else 1
        self.errors += 1 if row.get("status") == "error" else 0
        now = time.perf_counter()
        if now - self._last < self.min_interval_s and self.done < self.total:
            return
        self._last = now
        el = now - self.t0
        rate = self.done / el if el > 0 else 0.0
        eta = (self.total - self.done) / rate if rate > 0 else float("nan")
        print(f"campaign: {self.done}/{self.total} flights done, {self.failed} failed "
              f"({self.errors} errors), "
              f"{60 * rate:.1f} flights/min, elapsed {_fmt_s(el)}, ETA {_fmt_s(eta) if eta == eta else '?'}",
              file=self.stream, flush=True)


def make_client(workers: int | None = None, scheduler: str | None = None):
    """A Dask client: on ``scheduler`` if given, else on a new embedded LocalCluster."""
    from distributed import Client, LocalCluster

    if scheduler:
        return Client(scheduler, timeout="30s"), None
    import dask

    n = workers or os.cpu_count() or 1
    with dask.config.set({"distributed.scheduler.allowed-failures": ALLOWED_FAILURES}):
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None)
    return Client(cluster), cluster


def run_cases(cases: list[dict], out_dir: Path, *, workers: int | None = None, scheduler: str | None = None,
              resume: bool = False, progress: bool = True, client=None) -> dict:
    """Fly ``cases`` on Dask, appending each row to ``out_dir/results.jsonl`` as it finishes.

    Returns ``{"flown", "skipped", "failed" (error rows), "wall_s"}``. Without ``resume`` an existing,
    non-empty results file is refused (so two campaigns are never mixed by accident)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / RESULTS
    if path.exists() and path.stat().st_size > 0:
        if not resume:
            raise FileExistsError(f"{path} exists: use --resume to complete it, or another --out")
        _repair_tail(path)
    done = {r["id"] for r in read_rows(path)}
    todo = [c for c in cases if case_id(c) not in done]
    stats = {"flown": 0, "skipped": len(cases) - len(todo), "failed": 0, "wall_s": 0.0}
    if not todo:
        return stats
    t0 = time.perf_counter()
    own = client is None
    cluster = None
    if own:
        client, cluster = make_client(workers, scheduler)
    try:
        from distributed import as_completed

        futs = {client.submit(fly_case, c, key=f"flight-{case_id(c)}", pure=False): c for c in todo}
        prog = Progress(len(todo)) if progress else None
        with open(path, "a") as f:
            for fut in as_completed(futs):
                try:
                    row = fut.result()
                except Exception as e:  # noqa: BLE001 - e.g. KilledWorker: the flight killed its workers
                    row = error_row(futs[fut], e)
                f.write(json.dumps(row) + "\n")
                f.flush()
                stats["flown"] += 1
                stats["failed"] += 0 if row["status"] == "ok" else 1
                if prog is not None:
                    prog.update(row)
                fut.release()
    finally:
        if own:
            client.close()
            if cluster is not None:
                cluster.close()
    stats["wall_s"] = time.perf_counter() - t0
    return stats
