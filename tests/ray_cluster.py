"""
A real 2-node Ray cluster on loopback for the cluster tests: a head on 127.0.0.2 and a second
node on 127.0.0.3, 1 CPU each, each with its own temp dir and a token of its own. Stopped by
PID: the processes whose command line names the cluster's temp dirs or its port, and their
children (``ray stop`` would end every Ray process of the machine, not only these).
"""

import os
import random
import secrets
import signal
import socket
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

HEAD_IP, NODE_IP = "127.0.0.2", "127.0.0.3"


def _free_port(host: str) -> int:
    # Above Ray's default worker ports (10002-19999)
    for _ in range(100):
        port = random.randint(20000, 30000)
        with socket.socket() as s:
            try:
                s.bind((host, port))
                return port
            except OSError:
                continue
    raise RuntimeError("no free port")


def _processes() -> dict[int, tuple[int, str]]:
    """:return: pid -> (parent pid, command line) of every process"""
    table = {}
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            cmdline = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
            parent = int((entry / "stat").read_text().rsplit(")", 1)[1].split()[1])
        except (OSError, ValueError, IndexError):
            continue
        table[int(entry.name)] = (parent, cmdline)
    return table


def descendants(roots: set[int], table: dict[int, tuple[int, str]]) -> set[int]:
    found, frontier = set(roots), set(roots)
    while frontier:
        frontier = {pid for pid, (parent, _) in table.items() if parent in frontier} - found
        found |= frontier
    return found


@dataclass
class RayCluster:
    """A head and a second node, started by :meth:`start`, stopped by :meth:`stop`."""

    root: Path
    port: int = 0
    env: dict[str, str] = field(default_factory=dict)

    @property
    def address(self) -> str:
        return f"{HEAD_IP}:{self.port}"

    def start(self) -> "RayCluster":
        token = self.root / "token"
        token.write_text(secrets.token_hex(32))
        # Quick detection of a lost node; no usage stats sent anywhere
        self.env = {**os.environ, "RAY_AUTH_TOKEN_PATH": str(token), "RAY_USAGE_STATS_ENABLED": "0",
                    "RAY_health_check_initial_delay_ms": "0", "RAY_health_check_period_ms": "1000",
                    "RAY_health_check_timeout_ms": "1000", "RAY_health_check_failure_threshold": "3"}
        self.port = _free_port(HEAD_IP)
        ray = str(Path(sys.executable).parent / "ray")
        for name in ("head", "node"):
            (self.root / name).mkdir()
        common = ["--num-cpus", "1", "--disable-usage-stats"]
        subprocess.run([ray, "start", "--head", "--node-ip-address", HEAD_IP, "--port", str(self.port), "--include-dashboard",
                        "false", "--ray-client-server-port", str(_free_port(HEAD_IP)), "--temp-dir", str(self.root / "head"),
                        *common], env=self.env, check=True, capture_output=True, timeout=120)
        subprocess.run([ray, "start", "--address", self.address, "--node-ip-address", NODE_IP, "--temp-dir",
                        str(self.root / "node"), *common], env=self.env, check=True, capture_output=True, timeout=120)
        return self

    def _pids(self, *marks: str) -> set[int]:
        table = _processes()
        roots = {pid for pid, (_, cmdline) in table.items() if any(mark in cmdline for mark in marks)} - {os.getpid()}
        return descendants(roots, table)

    def kill_second_node(self) -> set[int]:
        """SIGKILL the second node: its raylet and everything under it (workers, their training runs)."""
        pids = self._pids(str(self.root / "node"))
        _kill(pids)
        return pids

    def stop(self) -> None:
        _kill(self._pids(str(self.root), f"{HEAD_IP}:{self.port}"))


def _kill(pids: set[int]) -> None:
    for pid in pids:
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    time.sleep(0.5)
