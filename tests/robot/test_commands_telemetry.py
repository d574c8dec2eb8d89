"""Velocity commands (TCP JSON lines, schedules) and 25 Hz / 2.5 s telemetry batching."""

import json
import socket
import time

import pytest

from robot.clock import SimClock
from robot.commands import CommandBounds, ScheduleSource, TcpCommandSource, VelocityCommand, parse_line
from robot.errors import CommandError, CommandLost
from robot.telemetry import MemorySink, TcpTelemetrySink, Telemetry

B = CommandBounds()


def test_parse_line_accepts_valid_and_refuses_the_rest():
    assert parse_line(b'{"vx": 0.5, "vy": -0.1, "yaw": 0.2}', B) == VelocityCommand(0.5, -0.1, 0.2)
    bad = {
        b"not json": "not JSON",
        b"[1, 2, 3]": "expected an object",
        b'{"vx": 0.5, "vy": 0}': "missing yaw",
        b'{"vx": 0.7, "vy": 0, "yaw": 0}': r"vx = 0.7 outside \[-0.6, 0.6\]",
        b'{"vx": 0, "vy": -0.9, "yaw": 0}': "vy = -0.9 outside",
        b'{"vx": "fast", "vy": 0, "yaw": 0}': "finite number",
        b'{"vx": true, "vy": 0, "yaw": 0}': "finite number",
        b'{"vx": NaN, "vy": 0, "yaw": 0}': "finite number",
        b'{"vx": 0, "vy": 0, "yaw": 0, "z": 1}': "unknown key",
        b"\xff\xfe": "UTF-8",
        b"{" + b" " * 2000 + b"}": "longer than",
    }
    for line, message in bad.items():
        with pytest.raises(CommandError, match=message):
            parse_line(line, B)


def test_schedule_piecewise_constant_and_end():
    text = """
    [[schedule]]
    t = 0.0
    vx = 0.5
    vy = 0.0
    yaw = 0.0
    [[schedule]]
    t = 2.0
    vx = 0.0
    vy = 0.0
    yaw = 0.3
    [[schedule]]
    t = 4.0
    vx = 0.0
    vy = 0.0
    yaw = 0.0
    """
    s = ScheduleSource.from_toml(text, B)
    s.start(10.0)
    assert s.current(10.0).vx == 0.5 and s.current(11.99).vx == 0.5
    assert s.current(12.0) == VelocityCommand(0.0, 0.0, 0.3)
    assert not s.finished(13.9) and s.finished(14.0)


def test_schedule_refusals_name_the_entry():
    ok = "[[schedule]]\nt = 0\nvx = 0\nvy = 0\nyaw = 0\n"
    with pytest.raises(CommandError, match=r"schedule\[1\]: vx = 2.0 outside"):
        ScheduleSource.from_toml(ok + "[[schedule]]\nt = 1\nvx = 2.0\nvy = 0\nyaw = 0\n", B)
    with pytest.raises(CommandError, match=r"schedule\[1\]: t = 0 does not increase"):
        ScheduleSource.from_toml(ok + ok, B)
    with pytest.raises(CommandError, match="needs a"):
        ScheduleSource.from_toml("title = 'x'\n", B)
    with pytest.raises(CommandError, match="malformed TOML"):
        ScheduleSource.from_toml("[[schedule]\n", B)
    assert ScheduleSource.from_toml(ok.replace("schedule", "command"), B).entries[0].t == 0.0


def _wait(pred, timeout=2.0):
    t0 = time.monotonic()
    while not pred():
        if time.monotonic() - t0 > timeout:
            raise AssertionError("condition not met in time")
        time.sleep(0.005)


def test_tcp_source_counts_refusals_keeps_last_good_and_times_out():
    clock = SimClock()
    src = TcpCommandSource(B, timeout_s=0.5, clock=clock, first_message_s=1.0)
    try:
        assert src.current(0.5) == VelocityCommand()  # before the first message: stand
        with socket.create_connection(("127.0.0.1", src.port)) as c:
            c.sendall(b'{"vx": 0.3, "vy": 0.0, "yaw": 0.1}\ngarbage\n{"vx": 9, "vy": 0, "yaw": 0}\n\n')
            _wait(lambda: src.accepted + src.refused == 3)
        assert (src.accepted, src.refused) == (1, 2)
        assert "vx = 9" in src.last_error
        assert src.current(0.2) == VelocityCommand(0.3, 0.0, 0.1)
        with pytest.raises(CommandLost, match="no valid command"):
            src.current(0.51)
    finally:
        src.close()


def test_tcp_source_lost_without_first_message():
    src = TcpCommandSource(B, timeout_s=0.5, clock=SimClock(), first_message_s=1.0)
    try:
        with pytest.raises(CommandLost, match="within 1.0 s"):
            src.current(1.01)
    finally:
        src.close()


def test_telemetry_25hz_batches_every_2_5s():
    sink = MemorySink()
    tel = Telemetry([sink], rate_hz=25.0, batch_s=2.5)
    for k in range(251):  # 0 .. 5.0 s of a 50 Hz loop
        t = k * 0.02
        tel.offer(t, {"t": t})
    # every other tick (25 Hz); batches leave at 2.5 s (0.00..2.48) and 5.0 s (2.52..5.00), queue emptied
    assert [len(b) for b in sink.batches] == [63, 63]
    times = [s["t"] for s in sink.samples]
    assert times[:3] == pytest.approx([0.0, 0.04, 0.08]) and times[-1] == pytest.approx(5.0)
    assert tel.queue == []


def test_telemetry_tcp_client_receives_json_lines():
    sink = TcpTelemetrySink("127.0.0.1", 0)
    try:
        with socket.create_connection(("127.0.0.1", sink.port), timeout=2.0) as c:
            _wait(lambda: sink.client_count == 1)
            tel = Telemetry([sink], rate_hz=25.0, batch_s=0.1)
            for k in range(10):
                tel.offer(k * 0.02, {"t": k * 0.02, "q": [0.0] * 12})
            buf = b""
            while buf.count(b"\n") < 3:
                buf += c.recv(65536)
        lines = [json.loads(x) for x in buf.split(b"\n") if x]
        assert lines[0]["t"] == 0.0 and len(lines[0]["q"]) == 12
        assert lines[1]["t"] == pytest.approx(0.04)
    finally:
        sink.close()


def test_schedule_from_steps_compresses_runs_and_checks_bounds():
    steps = [(0.5, 0.0, 0.0)] * 750 + [(0.0, 0.0, 0.0)] * 750 + [(0.5, 0.0, 0.0)] * 750
    s = ScheduleSource.from_steps(steps, 0.02, B, "task1")
    assert [e.t for e in s.entries] == pytest.approx([0.0, 15.0, 30.0])
    assert s.end_s == pytest.approx(45.0)
    s.start(0.0)
    assert s.current(14.99).vx == 0.5 and s.current(15.0).vx == 0.0 and not s.finished(44.9)
    with pytest.raises(CommandError, match="task1: step 2: vx = 0.9 outside"):
        ScheduleSource.from_steps([(0, 0, 0), (0, 0, 0), (0.9, 0, 0)], 0.02, B, "task1")
