"""Failover of a fleet: PostgreSQL, three omnid replicas on it and HAProxy in front, robots running
episodes of an A/B experiment through the load balancer; one replica is SIGKILLed mid-run.

Pinned: the killed replica's robots resume within 2 s (their sessions reopen through HAProxy to a
surviving replica and re-send the history), robots on the other replicas are not moved, no
acknowledged outcome is lost, an episode reported twice (to two replicas) counts once, and the
surviving replicas give the same experiment report."""
from __future__ import annotations

import json
import random
import signal
import threading
import time

import numpy as np
import pytest

from fleet import HAProxy, Postgres, have_fleet_tools, replica_config
from omnid_testing import DATA, Server

grpc = pytest.importorskip("grpc")

ROBOTS = 9
KILL_AFTER_S = 4.0
RUN_S = 9.0


@pytest.fixture(scope="module")
def fleet(tmp_path_factory):
    missing = have_fleet_tools()
    if missing:
        pytest.skip("not installed: " + missing)
    root = tmp_path_factory.mktemp("fleet")
    pg = Postgres()
    replicas = []
    try:
        for i in range(3):
            replicas.append(Server(replica_config(root / f"r{i}", pg.dsn, DATA / "experiments" / "gab_bandit.yaml")))
        lb = HAProxy(root, replicas)
        time.sleep(1.5)  # health checks rise
        yield pg, replicas, lb
        lb.stop()
    finally:
        for r in replicas:
            if r.proc.poll() is None:
                r.stop()
        pg.stop()


def robot_loop(address, i, stop, log, acked, lock):
    from omnid_client import PolicyClient
    c = PolicyClient(address, timeout=5)
    rng = random.Random(i)
    robot = f"robot-{i}"
    k = 0
    with c.session("gab", robot_id=robot, episode_id="", reconnect_s=5.0, experiment="gab_bandit") as s:
        while not stop.is_set():
            episode = f"{robot}-ep{k}"
            ok = True
            for step in range(3):
                try:
                    s.predict(dict(proprio=np.full(4, 0.01 * step, np.float32)), episode_id=episode, seed=k * 10 + step)
                    with lock:
                        log[i].append(("ok", time.monotonic(), s.reconnects))
                except grpc.RpcError as e:
                    with lock:
                        log[i].append(("err", time.monotonic(), f"{e.code()} {e.details()}"))
                    ok = False
                    break
            if ok:
                success = rng.random() < 0.5
                for _ in range(20):  # a report is retried until acknowledged (it is idempotent)
                    try:
                        c.report_outcome("gab_bandit", robot_id=robot, episode_id=episode, success=success)
                        with lock:
                            acked[(robot, episode)] = success
                        break
                    except grpc.RpcError:
                        time.sleep(0.1)
            k += 1
    c.close()


def report_counts(address):
    from omnid_client import PolicyClient
    c = PolicyClient(address, timeout=10)
    r = c.get_experiment("gab_bandit")
    c.close()
    return {name: (a["episodes"], a["successes"], round(a["success_rate"], 9), round(a["traffic_share"], 9))
            for name, a in r["arms"].items()}


def test_a_replica_killed_mid_run_loses_no_acknowledged_outcome(fleet):
    pg, replicas, lb = fleet
    stop = threading.Event()
    lock = threading.Lock()
    log = {i: [] for i in range(ROBOTS)}
    acked = {}
    threads = [threading.Thread(target=robot_loop, args=(lb.address, i, stop, log, acked, lock)) for i in range(ROBOTS)]
    t0 = time.monotonic()
    for t in threads:
        t.start()
    time.sleep(KILL_AFTER_S)
    victim = replicas[0]
    t_kill = time.monotonic()
    victim.proc.send_signal(signal.SIGKILL)
    victim.proc.wait(timeout=10)
    time.sleep(RUN_S - KILL_AFTER_S)
    stop.set()
    for t in threads:
        t.join(timeout=60)

    # Who moved: the robots whose session had to reconnect after the kill.
    moved, resume = [], []
    for i, events in log.items():
        after = [e for e in events if e[1] > t_kill]
        reconnected = any(e[0] == "ok" and e[2] > 0 for e in after)
        assert after and after[-1][0] == "ok", f"robot {i} did not run to the end: {events[-3:]}"
        if reconnected:
            moved.append(i)
            first_ok = min(e[1] for e in after if e[0] == "ok" and e[2] > 0)  # on its new replica
            resume.append(first_ok - t_kill)
        assert not any(e[0] == "err" for e in events), f"robot {i} saw an error: {[e for e in events if e[0] == 'err'][:2]}"
    assert moved, "no robot was on the killed replica"
    assert len(moved) < ROBOTS, "every robot moved: the hash did not keep robots on their replicas"
    assert max(resume) < 2.0, resume
    survivors = replicas[1:]
    reports = [report_counts(r.address) for r in survivors]
    assert reports[0] == reports[1], reports
    episodes = sum(v[0] for v in reports[0].values())
    successes = sum(v[1] for v in reports[0].values())
    assert episodes == len(acked), (episodes, len(acked))  # 0 acknowledged outcomes lost
    assert successes == sum(acked.values())
    summary = {"robots": ROBOTS, "moved": len(moved), "resume_s_max": round(max(resume), 3),
               "acknowledged": len(acked), "counted": episodes, "reports_agree": reports[0] == reports[1],
               "run_s": round(time.monotonic() - t0, 1)}
    print("\nfailover: " + json.dumps(summary))


def test_an_episode_reported_to_two_replicas_counts_once(fleet):
    from omnid_client import PolicyClient
    pg, replicas, lb = fleet
    alive = [r for r in replicas if r.proc.poll() is None]
    a, b = (PolicyClient(r.address, timeout=10) for r in alive[:2])
    a.predict("gab", [dict(proprio=np.zeros(4, np.float32))] * 2, robot_id="dup-robot", episode_id="dup-ep",
              experiment="gab_bandit")
    before = sum(v[0] for v in report_counts(alive[1].address).values())
    first = a.report_outcome("gab_bandit", robot_id="dup-robot", episode_id="dup-ep", success=True)
    second = b.report_outcome("gab_bandit", robot_id="dup-robot", episode_id="dup-ep", success=True)
    assert first["duplicate"] is False and second["duplicate"] is True
    assert first["arm"] == second["arm"]
    # The other replica's report sees the outcome at once (reports read the shared store).
    assert sum(v[0] for v in report_counts(alive[1].address).values()) == before + 1
    a.close()
    b.close()
