"""`embank relay` and `embank worker` as processes: usage errors, kill and restart, a short run."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys

import pytest
import roslibpy

from embank.bridge.ros_client import STRING_TYPE, RosClient
from embank.bridge.service_link import ServiceRosLink

from .conftest import wait_until

ENV = {**os.environ, "PYTHONUNBUFFERED": "1"}


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _embank(*args: str, **kwargs) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "embank", *args],
        env=ENV,
        stderr=subprocess.PIPE,
        text=True,
        **kwargs,
    )


def _relay(port: int) -> subprocess.Popen:
    proc = _embank("relay", "--port", str(port))

    def listening() -> bool:
        with socket.socket() as s:
            return s.connect_ex(("127.0.0.1", port)) == 0

    if not wait_until(listening, deadline_s=20):
        proc.kill()
        raise RuntimeError("embank relay did not start")
    return proc


@pytest.mark.parametrize(
    ("args", "fragment"),
    [
        (["relay", "--port", "70000"], "--port"),
        (["relay", "--max-frame-mb", "0"], "--max-frame-mb"),
        (["worker", "--rosbridge", "ws://127.0.0.1:9"], "--sim"),
        (["worker", "--service", "http://127.0.0.1:9", "--sim"], "--token"),
        (
            ["worker", "--rosbridge", "ws://127.0.0.1:9", "--sim", "--publish-hz", "0"],
            "--publish-hz",
        ),
        (
            ["worker", "--rosbridge", "ws://127.0.0.1:9", "--sim", "--namespace", "heap1/"],
            "--namespace: namespace must start and not end with '/', got 'heap1/'",
        ),
    ],
)
def test_bad_options_exit_2_with_one_sentence(args, fragment):
    proc = _embank(*args)
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == 2 and fragment in err


def test_a_killed_relay_process_comes_back_and_clients_reconnect(connect):
    port = _free_port()
    relay = _relay(port)
    try:
        a, b = connect(port), connect(port)
        got = []
        roslibpy.Topic(b, "/cli", "std_msgs/Int32").subscribe(lambda m: got.append(m["data"]))
        pub = roslibpy.Topic(a, "/cli", "std_msgs/Int32")
        assert wait_until(lambda: pub.publish({"data": 1}) or got, poll_s=0.2)
        relay.send_signal(signal.SIGKILL)
        relay.wait(10)
        assert wait_until(lambda: not a.is_connected and not b.is_connected, deadline_s=5)
        relay = _relay(port)
        assert wait_until(lambda: a.is_connected and b.is_connected, deadline_s=20)
        assert wait_until(lambda: pub.publish({"data": 2}) or 2 in got, poll_s=0.2, deadline_s=15)
    finally:
        relay.kill()
        relay.wait(10)


def test_worker_process_runs_its_cycles_and_reports_back(relay, small_design):
    original, design = small_design
    surveys = []
    link = ServiceRosLink(relay.url, site="demo", submit_survey=surveys.append).start()
    watcher = RosClient(relay.url).start()
    progress = []
    watcher.subscribe(
        "/excavator/progress", STRING_TYPE[1], lambda m: progress.append(json.loads(m["data"]))
    )
    link.publish_revision(
        design.desired, design.design_line_xy, revision=1, part=design.part, current=original
    )
    worker = _embank(
        "worker", "--rosbridge", relay.url, "--sim", "--publish-hz", "5", "--max-cycles", "3"
    )
    try:
        try:
            _, err = worker.communicate(timeout=120)
        except subprocess.TimeoutExpired:
            worker.kill()
            _, err = worker.communicate()
            pytest.fail(
                f"the worker did not finish 3 cycles in 120 s; its log ends:\n{err[-3000:]}"
            )
        assert worker.returncode == 0, err[-2000:]
        assert wait_until(lambda: progress and progress[-1]["cycles_run"] == 3)
        assert progress[-1]["revision"] == 1
        assert wait_until(lambda: len(surveys) >= 1)
        assert surveys[-1].frame == original.frame
    finally:
        if worker.poll() is None:
            worker.kill()
        watcher.stop()
        link.stop()


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (
            ["--ros-layers", "desired_elevation,bogus"],
            "embank serve: ros_layers (--ros-layers / EMBANK_ROS_LAYERS): layers must be distinct "
            "names from ['desired_elevation', 'part', 'elevation', 'error'] including "
            "'desired_elevation', got ['desired_elevation', 'bogus']",
        ),
        (
            ["--ros-max-message-bytes", "5"],
            "embank serve: setting ros_max_message_bytes: Input should be greater than or equal "
            "to 10000",
        ),
        (
            ["--ros-decimals", "12"],
            "embank serve: setting ros_decimals: Input should be less than or equal to 9",
        ),
    ],
)
def test_serve_refuses_bad_ros_settings_naming_them(tmp_path, args, message):
    db = f"sqlite:///{tmp_path / 'x.db'}"
    proc = _embank("serve", "--db", db, "--insecure-dev", "--rosbridge", "ws://127.0.0.1:1", *args)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 2 and err.strip().splitlines()[-1] == message


def test_serve_refuses_a_ros_version_other_than_1_or_2(tmp_path):
    proc = _embank("serve", "--db", f"sqlite:///{tmp_path / 'x.db'}", "--ros-version", "3")
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 2 and "argument --ros-version: invalid choice: 3" in err
