"""Campaign throughput: ``python -m sitl.campaign bench [--flights N] [--workers-max W] [--json]``.

Flies the same N flights (square trajectory, 3 s segments, 0.5 kg, light gusts, seeds 0..N-1) on
an embedded LocalCluster of 1, 2, ... W single-threaded worker processes and prints, for each,
flights per minute and aggregate simulated seconds per wall second, and the ratio of each to the
1-worker figure (the floor of issue 11: 2 workers >= 1.7x). The cluster is started and every
worker has imported the simulator before the clock starts. A measurement on a shared machine is
only as good as the idle cores it had: run it on an otherwise idle machine.
"""

from __future__ import annotations

import argparse
import json
import os
import time

from sitl.campaign import fly_case, normalise_case


def bench_cases(n: int) -> list[dict]:
    return [normalise_case({"trajectory": "square", "segment_s": 3.0, "gust_sigma_n": 0.05, "seed": i,
                            "group": "bench"}) for i in range(n)]


def _warm() -> bool:
    import sitl.sim  # noqa: F401 - the first flight of a fresh worker would pay the imports

    return True


def measure(n_flights: int, workers: int) -> dict:
    """Wall time of ``n_flights`` on a fresh embedded cluster of ``workers`` processes."""
    from distributed import Client, LocalCluster, wait

    cases = bench_cases(n_flights)
    cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None)
    with cluster as cl, Client(cl) as client:
        client.wait_for_workers(workers)
        client.run(_warm)
        load = os.getloadavg()[0]
        t0 = time.perf_counter()
        futs = [client.submit(fly_case, c, pure=False) for c in cases]
        wait(futs)
        wall_s = time.perf_counter() - t0
        rows = client.gather(futs)
    bad = [r for r in rows if r["status"] != "ok"]
    if bad:
        raise RuntimeError(f"bench: {len(bad)} flights failed: {bad[0]['error']}")
    sim_s = sum(r["sim_s"] for r in rows)
    return {"workers": workers, "flights": n_flights, "wall_s": wall_s,
            "flights_per_min": 60.0 * n_flights / wall_s,
            "sim_s_per_wall_s": sim_s / wall_s, "sim_s": sim_s, "cores": os.cpu_count(),
            "load_avg_1min_before": load}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m sitl.campaign bench", description=__doc__.split("\n")[0])
    ap.add_argument("--flights", type=int, default=12, help="flights per measurement (default 12)")
    ap.add_argument("--workers-max", type=int, default=2, help="measure 1..W workers (default 2)")
    ap.add_argument("--json", action="store_true", help="also print the results as one JSON line")
    a = ap.parse_args(argv)
    if a.flights < 1 or a.workers_max < 1:
        raise ValueError("--flights and --workers-max must be >= 1")
    res = []
    for w in range(1, a.workers_max + 1):
        m = measure(a.flights, w)
        m["ratio_to_1"] = m["flights_per_min"] / res[0]["flights_per_min"] if res else 1.0
        res.append(m)
        print(f"bench: {w} worker(s): {m['flights']} flights in {m['wall_s']:.1f} s wall: "
              f"{m['flights_per_min']:.1f} flights/min, {m['sim_s_per_wall_s']:.1f} simulated s per wall s, "
              f"{m['ratio_to_1']:.2f}x of 1 worker (load average before: {m['load_avg_1min_before']:.2f} "
              f"on {m['cores']} cores)", flush=True)
    if len(res) >= 2:
        r2 = res[1]["ratio_to_1"]
        print(f"bench: 2 workers / 1 worker = {r2:.2f}x (floor 1.7x: {'met' if r2 >= 1.7 else 'MISSED'})")
    if a.json:
        print(json.dumps(res))
    return 0
