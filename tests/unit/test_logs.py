"""The processes' logging pipe (``wavetele.kit.logs``): never blocks its caller, drops and counts when full,
``-q``/``-v`` choose what stderr shows, and a record's payload becomes the ``foxglove.Log`` the export and view write."""

from __future__ import annotations

import logging
import threading
import time

import msgpack
import pytest
import zenoh

from wavetele.analysis.foxglove import LOG_LEVELS, log_from_payload, log_level
from wavetele.cli import build_parser
from wavetele.kit.log_args import verbosity
from wavetele.kit.logs import PLAIN, STDOUT, LogPipe, SessionLogHandler, close_current, log_payload
from wavetele.recording.layout import kind_of
from wavetele.view.feed import LiveFeed

log = logging.getLogger("wavetele.test")


@pytest.fixture
def pipe_factory():
    close_current()  # an earlier test's run in this process left its pipe on the ``wavetele`` logger
    pipes: list[LogPipe] = []

    def make(verbosity: int = 0, **kw) -> LogPipe:
        p = LogPipe("tester", verbosity, **kw)
        pipes.append(p)
        return p

    yield make
    for p in pipes:
        p.close()


class _Stuck(logging.Handler):
    """A target that holds the listener's thread until released: the queue behind it fills."""

    def __init__(self):
        super().__init__(logging.DEBUG)
        self.go = threading.Event()
        self.seen: list[str] = []

    def emit(self, record):
        self.go.wait(10)
        self.seen.append(record.getMessage())


def test_a_full_queue_drops_and_counts_and_never_blocks_the_caller(pipe_factory):
    pipe = pipe_factory(maxsize=8, console=False)
    stuck = _Stuck()
    pipe.add(stuck)
    n = 2000
    worst = 0
    for i in range(n):
        t0 = time.perf_counter_ns()
        log.info("record %d", i)
        worst = max(worst, time.perf_counter_ns() - t0)
    # the thread holds one record, the queue 8: everything else is dropped, counted, and the caller never waited
    assert pipe.dropped >= n - 8 - 2, pipe.dropped
    assert worst < 50_000_000, f"a log call took {worst / 1e6:.1f} ms"  # no wait on the stuck thread (10 s)
    stuck.go.set()
    assert pipe.flush(5)
    assert len(stuck.seen) + pipe.dropped == n
    assert stuck.seen[0] == "record 0"


@pytest.mark.parametrize(
    ("flags", "shown"),
    [
        ((), {"info", "warning", "error"}),
        (("-q",), {"warning", "error"}),
        (("-qq",), {"error"}),
        (("-v",), {"debug", "info", "warning", "error"}),
    ],
)
def test_quiet_and_verbose_choose_what_stderr_shows(pipe_factory, capsys, flags, shown):
    args = build_parser().parse_args(["record", *flags])
    pipe = pipe_factory(verbosity(args))
    for level in ("debug", "info", "warning", "error"):
        getattr(log, level)("a %s line", level)
    assert pipe.flush(5)
    err = capsys.readouterr().err.splitlines()
    assert {line.rsplit(" ", 2)[-2] for line in err} == shown, err
    assert "tester: error: a error line" in err  # today's format: the role, the level word from warnings up
    assert "tester: warning: a warning line" in err or "warning" not in shown
    assert "tester: a info line" in err or "info" not in shown


def test_a_stdout_line_goes_to_stdout_as_it_is_and_a_plain_one_has_no_level_word(pipe_factory, capsys):
    pipe = pipe_factory()
    log.info("record: a summary", extra=STDOUT)
    log.error("slave died mid-run: killed by SIGKILL", extra=PLAIN)
    assert pipe.flush(5)
    out = capsys.readouterr()
    assert out.out == "record: a summary\n" and out.err == "tester: slave died mid-run: killed by SIGKILL\n"


def test_every_command_has_verbose_and_quiet():
    parser = build_parser()
    for command in ("master", "slave", "netem", "record", "replay", "view", "run", "router", "export", "info", "recover"):
        argv = [command, "-vv", "-q"] + (["x.mcap"] if command in ("replay", "export", "info", "recover") else [])
        assert verbosity(parser.parse_args(argv)) == 1, command


def test_the_session_handler_publishes_each_record_as_msgpack_with_its_fields(pipe_factory):
    pipe = pipe_factory(console=False)
    got: list[bytes] = []
    handler = SessionLogHandler(got.append, "master", logging.INFO, lambda: pipe.dropped)
    pipe.add(handler)
    before = time.time_ns()
    log.debug("not published at info")
    log.warning("peer %s lost", "slave")
    try:
        raise RuntimeError("boom")
    except RuntimeError:
        log.exception("failed")
    assert pipe.flush(5)
    maps = [msgpack.unpackb(b) for b in got]
    assert [m["level"] for m in maps] == [logging.WARNING, logging.ERROR]
    first = maps[0]
    assert first["msg"] == "peer slave lost" and first["name"] == "master" and first["logger"] == "wavetele.test"
    assert before - 10_000_000 <= first["t_ns"] <= time.time_ns() and first["line"] > 0 and first["dropped"] == 0
    assert "RuntimeError: boom" in maps[1]["msg"]  # the traceback travels with the record
    assert len(got[0]) < 200  # compact


def test_a_payload_becomes_foxglove_log_in_the_export_and_the_view():
    rec = logging.LogRecord("wavetele.x", logging.WARNING, "/a/b.py", 12, "dropped %d", (3,), None)
    payload = log_payload(rec, "slave")
    fox = log_from_payload(payload, 1)
    assert fox["level"] == LOG_LEVELS["warning"] and fox["message"] == "dropped 3" and fox["name"] == "slave"
    assert fox["file"] == "/a/b.py" and fox["line"] == 12
    assert fox["timestamp"]["sec"] * 10**9 + fox["timestamp"]["nsec"] == payload["t_ns"]
    assert [log_level(n) for n in (10, 20, 30, 40, 50, 0)] == ["debug", "info", "warning", "error", "fatal", "unknown"]
    assert log_from_payload({"no": "msg"}, 1) is None
    assert kind_of("wavetele/s/log/slave") == "log"
    feed = LiveFeed("s")
    (m,) = feed.sample("wavetele/s/log/slave", 5, msgpack.packb(payload))
    assert m.topic == "/wavetele/s/log" and m.value == fox and m.log_ns == payload["t_ns"]
    assert feed.schemas[m.topic]["title"] == "foxglove.Log"


def test_a_command_run_in_this_process_leaves_no_closed_pipe_for_a_later_run(capfd):
    """``run`` called as a library after a command (the fault tests do) must get a live pipe, not the closed one."""
    from wavetele.cli import main
    from wavetele.kit.logs import current, publish_logs

    assert main(["scenario", "list"]) == 0
    assert current() is None

    conf = zenoh.Config()
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("listen/endpoints", "[]")
    with zenoh.open(conf) as session, publish_logs(session, "wavetele/test/log/run", "run"):
        log.error("slave died mid-run", extra=PLAIN)
    assert current().flush(5)
    assert "run: slave died mid-run" in capfd.readouterr().err
    close_current()
