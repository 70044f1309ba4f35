"""A real ROS 1 graph for tests: roscore + rosbridge_server through the shared start script.

``RealRos1`` runs ``rosbridge-ros1 start`` on free ports in its own directory, reads the env
file the script prints, and runs rospy nodes (``tests/support/rospy_nodes``) with Debian's
``/usr/bin/python3`` under that environment, never the project's venv. The script path is
``$EMBANK_ROS1_SCRIPT`` or ``/work/shared/ros/rosbridge-ros1``.

rosbridge loads a message type only from a package rospack finds; the script gives a manifest
to the packages it names, and ``$ROS_ROOT`` (rospkg searches it before ``/usr/share``, the
script leaves it as it is) holds one for each package of EXTRA_PACKAGES (Debian installs
tf2_msgs without one).
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys
from pathlib import Path

SCRIPT = Path(os.environ.get("EMBANK_ROS1_SCRIPT", "/work/shared/ros/rosbridge-ros1"))
NODES = Path(__file__).resolve().parent / "rospy_nodes"
SYSTEM_PYTHON = "/usr/bin/python3"
EXTRA_PACKAGES = ("tf2_msgs",)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def read_env_file(path: Path) -> dict[str, str]:
    """The ``export NAME=value`` lines of the script's env file."""
    env = {}
    for line in path.read_text().splitlines():
        if line.startswith("export ") and "=" in line:
            name, value = line[len("export ") :].split("=", 1)
            env[name] = value
    return env


class RealRos1:
    """roscore + the real rosbridge_server on free ports, started once, stopped once."""

    def __init__(self, directory: Path) -> None:
        self.directory = Path(directory)
        self.ws_port = free_port()
        self.master_port = free_port()
        self.env: dict[str, str] = {}

    @property
    def url(self) -> str:
        return f"ws://127.0.0.1:{self.ws_port}"

    def start(self) -> RealRos1:
        args = ["--ws-port", str(self.ws_port), "--master-port", str(self.master_port)]
        done = subprocess.run(
            [str(SCRIPT), "start", *args, "--dir", str(self.directory)],
            capture_output=True,
            text=True,
            timeout=900,
            env={**os.environ, "ROS_ROOT": str(self._manifests())},
        )
        if done.returncode != 0:
            raise RuntimeError(
                f"{SCRIPT} start failed ({done.returncode}): {done.stderr.strip()[-2000:]}"
            )
        self.env = read_env_file(Path(done.stdout.strip().splitlines()[-1]))
        return self

    def _manifests(self) -> Path:
        """A folder with a package.xml for each of EXTRA_PACKAGES."""
        root = self.directory / "extra_pkgs"
        for name in EXTRA_PACKAGES:
            (root / name).mkdir(parents=True, exist_ok=True)
            (root / name / "package.xml").write_text(
                f'<?xml version="1.0"?><package format="2"><name>{name}</name>'
                f"<version>0.0.0</version><description>{name}</description>"
                '<maintainer email="tests@example.com">tests</maintainer>'
                "<license>BSD</license></package>\n"
            )
        return root

    def stop(self) -> None:
        subprocess.run(
            [str(SCRIPT), "stop", "--dir", str(self.directory)], capture_output=True, timeout=60
        )

    def log(self) -> str:
        """What rosbridge_server logged so far (its refusals are only in its log and /rosout)."""
        path = self.directory / "rosbridge.log"
        return path.read_text(errors="replace") if path.exists() else ""

    def node_env(self) -> dict[str, str]:
        keep = {k: v for k, v in os.environ.items() if k in ("PATH", "HOME", "LANG", "TMPDIR")}
        return {**keep, **self.env}

    def node(self, name: str, *args: str, **popen) -> subprocess.Popen:
        """Start rospy node ``rospy_nodes/<name>.py`` on Debian's python3 with the ROS env."""
        return subprocess.Popen(
            [SYSTEM_PYTHON, str(NODES / f"{name}.py"), *args],
            env=self.node_env(),
            stdout=popen.pop("stdout", subprocess.PIPE),
            stderr=popen.pop("stderr", subprocess.PIPE),
            text=True,
            **popen,
        )

    def command(self, *argv: str, timeout_s: float = 30) -> subprocess.CompletedProcess:
        """Run a ROS command line tool (rostopic, ...) under the ROS env."""
        return subprocess.run(
            list(argv), env=self.node_env(), capture_output=True, text=True, timeout=timeout_s
        )


def unavailable_reason() -> str | None:
    """Why the real server cannot run here at all (None when it can)."""
    if not SCRIPT.exists():
        return f"the ROS 1 start script {SCRIPT} is not on this machine"
    if not Path(SYSTEM_PYTHON).exists():
        return f"{SYSTEM_PYTHON} is missing"
    if sys.platform != "linux":
        return "the ROS 1 graph runs on Debian Linux only"
    return None
