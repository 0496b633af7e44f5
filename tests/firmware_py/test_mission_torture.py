"""Mission uploads through the fault-injecting proxy against the real vehicle (``python -m sitl``).

A smaller, seeded version of ``tests/support/torture_missions.py`` (which runs 200 trials per profile and
prints the figures): each trial uploads a new plan through tests/support/faultlink.py with the
spec-following client and classifies the stored mission, downloaded over a second clean link,
as exact / clean failure / corrupt (see torture_missions' docstring). Floors of issue 9: never a
corrupt mission, and under 30 % drop both ways nearly every upload exact. The proxy itself is
checked first: its faults happen at the configured rates and only on 127.0.0.1.
"""

from __future__ import annotations

import random
import socket
import time

import pytest
from faultlink import FaultLink, FaultProfile
from torture_missions import PROFILES, Bench, random_plan, run_trials, same_plan


def _echo_server() -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
    s.bind(("127.0.0.1", 0))
    s.settimeout(0.05)
    return s


def _pump(link: FaultLink, server: socket.socket, n: int, size: int = 40) -> tuple[list[bytes], list[bytes]]:
    """Send n numbered datagrams client -> server, echo each back; return (at server, at client)."""
    cli = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    cli.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
    cli.bind(("127.0.0.1", 0))
    cli.settimeout(0.3)
    at_server: list[bytes] = []
    at_client: list[bytes] = []
    try:
        for i in range(n):
            cli.sendto(i.to_bytes(4, "big") + bytes(size - 4), ("127.0.0.1", link.client_port))
            time.sleep(0.0005)
        server.settimeout(0.3)
        while True:
            try:
                data, addr = server.recvfrom(2048)
            except TimeoutError:
                break
            at_server.append(data)
            server.sendto(data, addr)
            time.sleep(0.0003)  # paced, as the sender was: the test is about faults, not buffers
        while True:
            try:
                at_client.append(cli.recv(2048))
            except TimeoutError:
                break
    finally:
        cli.close()
    return at_server, at_client


def test_faultlink_drops_duplicates_corrupts_reorders_at_the_configured_rates() -> None:
    server = _echo_server()
    prof = FaultProfile(drop=0.2, duplicate=0.1, corrupt=0.1, reorder=0.2, reorder_hold_s=0.01)
    with FaultLink(up=prof, down=FaultProfile(), seed=7, server_addr=server.getsockname()) as link:
        at_server, at_client = _pump(link, server, 1000)
        st = link.stats["up"]
    server.close()
    assert st.received == 1000
    assert 150 <= st.dropped <= 250 and 50 <= st.duplicated <= 130 and 60 <= st.corrupted <= 140
    assert len(at_server) == st.delivered == 1000 - st.dropped + st.duplicated
    seqs = [int.from_bytes(d[:4], "big") for d in at_server]
    assert any(b < a for a, b in zip(seqs, seqs[1:], strict=False))  # something was overtaken
    clean_payload = bytes(36)
    flipped = sum(1 for d in at_server if d[4:] != clean_payload or int.from_bytes(d[:4], "big") >= 1000)
    assert flipped >= st.corrupted * 0.8  # bit flips land somewhere in the datagram
    assert len(at_client) >= len(at_server) * 0.99  # the down direction was configured clean


def test_faultlink_outages_and_seeded_reproducibility() -> None:
    server = _echo_server()
    prof = FaultProfile(outage_every_s=0.2, outage_s=0.1)
    with FaultLink(up=prof, down=FaultProfile(), seed=1, server_addr=server.getsockname()) as link:
        _pump(link, server, 400)
        st = link.stats["up"]
    server.close()
    assert 0.3 * st.received <= st.dropped_outage <= 0.7 * st.received and st.dropped == 0
    a, b = FaultProfile(drop=0.5), FaultProfile(drop=0.5)
    drops = []
    for _ in range(2):
        server = _echo_server()
        with FaultLink(up=a, down=b, seed=42, server_addr=server.getsockname()) as link:
            _pump(link, server, 200)
            drops.append((link.stats["up"].dropped, link.stats["up"].received))
        server.close()
    assert drops[0] == drops[1]  # same seed, same faults
    assert FaultProfile(outage_every_s=25.0, outage_s=9.0).scaled(0.1).outage_s == pytest.approx(0.9)
    with pytest.raises(ValueError):
        FaultLink(up=a, down=b, seed=0, host="0.0.0.0")


@pytest.fixture(scope="module")
def drop30_bench():
    up, down = PROFILES["drop30"]
    bench = Bench.start(up, down, seed=3)
    yield bench
    assert bench.close() == 0


@pytest.mark.heavy  # started first under xdist (tests/conftest.py)
@pytest.mark.slow
def test_drop30_uploads_exact_never_corrupt(drop30_bench: Bench) -> None:
    s = run_trials(drop30_bench, "drop30", 24, seed=11)
    print(s.line())
    assert s.corrupt == 0, [t.detail for t in s.trials if t.kind == "corrupt"]
    # The floor is >= 90 % exact over 200 trials (tests/support/torture_missions.py measured 199/200); here
    # the same floor on 24 trials: at the measured 99.5 %, fewer than 22 exact has p < 1e-3.
    assert s.exact >= 22, s.line()
    st = drop30_bench.link.stats
    assert 0.25 <= st["up"].dropped / st["up"].received <= 0.35  # the faults really happened
    assert 0.25 <= st["down"].dropped / st["down"].received <= 0.35


@pytest.mark.slow
def test_download_through_the_lossy_link_matches_the_clean_one(drop30_bench: Bench) -> None:
    plan = random_plan(random.Random(5), 10, 10)
    ok, why = drop30_bench.clean.upload(plan)
    assert ok, why
    got = drop30_bench.lossy.download(timeout_s=0.25, retries=10)
    assert same_plan(got, plan)


@pytest.mark.slow
@pytest.mark.parametrize("profile", ["chaos", "outage"])
def test_faulty_links_never_corrupt(profile: str) -> None:
    up, down = PROFILES[profile]
    bench = Bench.start(up, down, seed=5)
    st = bench.link.stats
    try:
        s = run_trials(bench, profile, 12, seed=21)
        # the outages are timed (0.9 s every 2.5 s, the directions 0.3 s apart): 12 fast uploads
        # (median 0.12 s) can fall between them in one direction, so upload on until both have met
        # one -- every extra trial judged as the others
        extra = 0
        while profile == "outage" and min(st["up"].dropped_outage, st["down"].dropped_outage) == 0 \
                and extra < 40:
            more = run_trials(bench, profile, 1, seed=100 + extra)
            assert more.corrupt == 0, [t.detail for t in more.trials if t.kind == "corrupt"]
            extra += 1
    finally:
        rc = bench.close()
    print(s.line())
    assert rc == 0
    assert s.corrupt == 0, [t.detail for t in s.trials if t.kind == "corrupt"]
    assert s.exact >= 10, s.line()  # 200-trial figures: chaos 100 %, outage 99 % exact
    if profile == "outage":
        assert st["up"].dropped_outage > 0 and st["down"].dropped_outage > 0
    else:
        assert min(st["up"].duplicated, st["up"].reordered, st["up"].corrupted, st["down"].corrupted) > 0
