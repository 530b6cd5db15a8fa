"""``wavetele.bench.floor``: the /proc process-tree meter on real processes, its window arithmetic, and a short floor run."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import pytest

from wavetele.bench.floor import (
    SHAPE_STREAMS,
    ProcessTree,
    floor,
    process_name,
    rounds_summary,
    summary_rows,
    window_cores,
)

BUSY_CPU_S = 0.5
# a parent that starts a busy and a sleeping child and reports, from wait4, what each really used
PARENT = f"""
import json, os, subprocess, sys, time
codes = {{"busy": "import time\\nwhile time.process_time() < {BUSY_CPU_S}: pass", "sleepy": "import time; time.sleep(1.0)"}}
kids = {{}}
for role, code in codes.items():
    t = time.monotonic()
    kids[subprocess.Popen([sys.executable, "-c", code]).pid] = (role, t)
out = {{}}
while kids:
    pid, _, ru = os.wait4(-1, 0)
    role, t = kids.pop(pid)
    out[role] = {{"pid": pid, "cpu_s": ru.ru_utime + ru.ru_stime, "wall_s": time.monotonic() - t}}
print(json.dumps(out))
"""


def test_tree_finds_the_grandchildren_and_their_cpu():
    root = subprocess.Popen([sys.executable, "-c", PARENT], stdout=subprocess.PIPE, start_new_session=True)
    tree = ProcessTree([root.pid], names={root.pid: "parent"})
    try:
        deadline = time.monotonic() + 30
        while root.poll() is None:
            tree.poll()
            assert time.monotonic() < deadline, "the test's processes did not finish"
            time.sleep(0.02)
        truth = json.loads(root.stdout.read())
    finally:
        if root.poll() is None:
            os.killpg(root.pid, signal.SIGKILL)
            root.wait()
        root.stdout.close()
    by_pid = {s.pid: s for s in tree.seen.values()}
    assert by_pid[root.pid].name == "parent"
    assert {truth["busy"]["pid"], truth["sleepy"]["pid"]} <= set(by_pid), "a grandchild was not found"
    busy, sleepy = by_pid[truth["busy"]["pid"]], by_pid[truth["sleepy"]["pid"]]
    assert "process_time" in busy.argv[-1] and "sleep" in sleepy.argv[-1]
    # CPU seconds: what the kernel charged it, less at most the last poll interval and a clock tick
    assert BUSY_CPU_S - 0.05 <= busy.cpu_s <= BUSY_CPU_S + 0.3
    assert abs(busy.cpu_s - truth["busy"]["cpu_s"]) <= 0.05
    # cores over its lifetime: as its parent saw it (the share the scheduler gave it on a shared machine)
    busy_cores = busy.cpu_s / (busy.last - busy.born)
    assert 0.0 < busy_cores <= 1.1
    assert abs(busy_cores - truth["busy"]["cpu_s"] / truth["busy"]["wall_s"]) <= 0.15
    if truth["busy"]["cpu_s"] / truth["busy"]["wall_s"] > 0.7:  # it had a core to itself: the brief's bound holds
        assert busy_cores >= 0.5
    sleepy_cores = sleepy.cpu_s / (sleepy.last - sleepy.born)
    assert sleepy_cores < 0.15
    names = tree.cpu_s_by_name()
    assert names["parent"] >= 0.0
    assert sum(names.values()) == pytest.approx(sum(s.cpu_s for s in tree.seen.values()))


def test_window_cores_arithmetic():
    a, b, c, d, e = (1, 100), (2, 100), (3, 100), (4, 100), (5, 100)  # (pid, start)
    names = {a: "master", b: "master", c: "netem", d: "record", e: "probe"}
    samples = [
        (0.0, {a: 0.0, c: 0.0}),
        (1.0, {a: 1.0, b: 0.0, c: 0.5, d: 0.2}),  # window starts here; b was born at 0.5 s
        (2.0, {a: 1.5, b: 0.25, c: 1.0, d: 0.4}),
        (3.0, {a: 2.0, b: 0.5, c: 1.5, e: 0.3}),  # d died after its 0.4 s reading; e was born in the window
        (4.0, {a: 9.0, b: 9.0, c: 9.0}),  # after the window
    ]
    w = window_cores(samples, names, 0.9, 3.5)
    assert w is not None
    assert (w["from"], w["to"]) == (1.0, 3.0)
    assert w["cores"] == pytest.approx({"master": (1.0 + 0.5) / 2, "netem": 0.5, "record": 0.1, "probe": 0.15})
    assert window_cores(samples, names, 1.5, 2.5) is None  # one sample is no window
    assert window_cores([], names, 0.0, 1.0) is None


@pytest.mark.parametrize(
    ("argv", "name"),
    [
        (["/x/.venv/bin/python", "-m", "wavetele.cli", "master", "sc.toml", "--duration", "4"], "master"),
        (["/x/.venv/bin/python", "-m", "wavetele.cli", "run", "paper-fig9", "--quiet"], "run"),
        (["/x/.venv/bin/python", "-m", "wavetele.kit.probe", "--rate-hz", "1000"], "probe"),
        (["/x/.venv/bin/wavetele", "record", "--out", "run.mcap"], "record"),
        (["python3", "tool.py", "--flag"], "tool"),
        (["python3", "-c", "while True: pass"], "python3.11"),
        ([], "python3.11"),
    ],
)
def test_process_name(argv, name):
    assert process_name(argv, "python3.11") == name


@pytest.mark.integration
@pytest.mark.timeout(60)
def test_floor_moves_the_packets_and_costs_something():
    res = floor(3.0)
    pk = res["packets"]
    assert pk["master"]["sent"] > 0 and pk["slave"]["sent"] > 0
    assert pk["master"]["received"] >= 0.8 * pk["slave"]["sent"]
    assert pk["slave"]["received"] >= 0.8 * pk["master"]["sent"]
    assert res["received_share"]["master"] >= 0.8 and res["received_share"]["slave"] >= 0.8
    assert all(res["cores"][role] > 0 for role in ("master", "slave", "relay"))
    assert res["cores"]["total"] == pytest.approx(sum(res["cores"][r] for r in ("master", "slave", "relay")))
    assert 100 <= res["payload_bytes"] <= 160  # the real encoder's wave packet
    row = summary_rows({"floor": res})[0]
    assert row["ratio"] == 1.0 and row["body"].startswith("m ") and " s " in row["body"]  # the empty body's transport calls


@pytest.mark.integration
@pytest.mark.timeout(90)
def test_the_shape_floor_records_every_batch_holds_every_packet_and_runs_the_probe():
    res = floor(3.0, shape=True)
    assert all(res["cores"][role] > 0 for role in ("master", "slave", "relay", "record", "probe"))
    pk, sh = res["packets"], res["shape"]
    # the relay drains what it holds at its stop: every packet sent is released (the stations may stop listening first)
    assert pk["relay"] == {"m2s": pk["master"]["sent"], "s2m": pk["slave"]["sent"]}
    assert pk["slave"]["received"] >= 0.8 * pk["master"]["sent"]  # not ahead of the sends: each was held 50 ms
    out = sh["outboxes"]
    assert out["master"]["records"] == pk["master"]["sent"] and out["slave"]["records"] == pk["slave"]["sent"]
    assert out["relay"]["records"] == pk["relay"]["m2s"] + pk["relay"]["s2m"]  # a truth row a packet
    assert all(o["refused"] == 0 and o["waiting"] == 0 for o in out.values())
    recorded = {r: sh["recorded"].get(k) for r, k in SHAPE_STREAMS.items()}
    assert recorded == {r: out[r]["batches"] for r in SHAPE_STREAMS}  # every batch in the recorder's file
    assert sh["probe_loop"]["ticks"] == 3000
    rows = summary_rows({"floor": res, "floor, the shape": res})
    assert rows[1]["ratio"] == pytest.approx(1.0) and rows[1]["missing"].endswith(" packets, 0 batches")


def _floor_result(total: float) -> dict:
    pk = {"master": {"sent": 10, "received": 10}, "slave": {"sent": 10, "received": 10}, "relay": {"m2s": 10, "s2m": 10}}
    return {"cores": {"master": total / 2, "slave": total / 2, "total": total}, "packets": pk, "loops": {}}


def _stack_result(total: float, missing: int = 0) -> dict:
    return {"cores": {"netem": total, "total": total}, "exit_code": 0, "missing": {"m2s/sent": missing}, "timing": {}}


def test_rounds_summary_takes_each_case_against_its_own_rounds_floor():
    rounds = [
        {"floor": _floor_result(0.5), "stack": _stack_result(0.70)},  # 1.40
        {"floor": _floor_result(0.4), "stack": _stack_result(0.60, missing=3)},  # 1.50
        {"floor": _floor_result(0.6), "stack": _stack_result(0.60)},  # 1.00
    ]
    floor_row, stack_row = rounds_summary(rounds)
    assert floor_row["total"] == 0.5 and floor_row["ratios"] == "1.00–1.00 (3)"  # the median floor
    assert stack_row["ratio"] == pytest.approx(1.4) and stack_row["total"] == 0.70  # the median round, whole
    assert stack_row["ratios"] == "1.00–1.50 (3)"
    assert stack_row["missing"] == "0 / 3"  # what any round lost shows
    assert rounds_summary(rounds[:1])[1]["ratios"] == "1.40 (1)"
