"""`co2ta` commands as subprocesses of a test: each in its own session (so that a test can SIGKILL a
whole process tree), its output in a log file that failures show; `co2ta serve` on a free loopback port."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import httpx

from app.process.procfs import child_pids, command_line

CO2TA = [sys.executable, "-m", "app.cli"]


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


class ServiceProcess:
    """One `co2ta …` command (or, with ``program`` empty, any command) in its own session, in ``cwd``; its
    output goes to a log file that failures show."""

    def __init__(
        self,
        arguments: list[str],
        environment: dict[str, str],
        log_path: Path,
        *,
        program: list[str] = CO2TA,
        cwd: Path | None = None,
    ):
        self.log_path = log_path
        with log_path.open("ab") as log:
            self.process = subprocess.Popen(
                [*program, *arguments],
                env=environment,
                cwd=cwd,
                stdout=log,
                stderr=log,
                start_new_session=True,
            )

    def log(self) -> str:
        return self.log_path.read_text(errors="replace")[-5000:]

    def worker_processes(self) -> list[int]:
        """Pids of the pool's worker processes: the children of its fork server (started by the pool's
        threads), which forks them."""
        fork_servers = [pid for pid in child_pids(self.process.pid) if b"forkserver" in command_line(pid)]
        return [pid for server in fork_servers for pid in child_pids(server)]

    def kill_group(self) -> None:
        """SIGKILL the whole process tree (the machine lost power, as far as the service can tell)."""
        try:
            os.killpg(self.process.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        self.process.wait(30)

    def stop(self, timeout_seconds: float = 60) -> None:
        if self.process.poll() is None:
            os.killpg(self.process.pid, signal.SIGTERM)
            try:
                self.process.wait(timeout_seconds)
            except subprocess.TimeoutExpired:
                self.kill_group()


def start_api(
    environment: dict[str, str], log_path: Path, concurrency: int, port: int | None = None
) -> tuple[ServiceProcess, str]:
    """`co2ta serve` with ``concurrency`` embedded workers and its default submission processes, once its
    /readyz answers; its base URL."""
    port = port or free_port()
    environment = {key: value for key, value in environment.items() if key != "CO2TA_VALIDATION_PROCESSES"}
    service = ServiceProcess(
        ["serve", "--port", str(port), "--concurrency", str(concurrency)], environment, log_path
    )
    url = f"http://127.0.0.1:{port}"
    try:
        wait_until(lambda: _ready(url, service), 60, f"the API at {url}", service)
    except AssertionError:
        service.kill_group()  # no stray server for the next tests
        raise
    return service, url


def _ready(url: str, service: ServiceProcess) -> bool:
    assert service.process.poll() is None, f"the service exited:\n{service.log()}"
    try:
        return httpx.get(f"{url}/readyz", timeout=5).status_code == 200
    except httpx.TransportError:
        return False


def wait_until(condition, timeout_seconds: float, what: str, service: ServiceProcess | None = None):
    deadline = time.monotonic() + timeout_seconds
    while time.monotonic() < deadline:
        if value := condition():
            return value
        time.sleep(0.1)
    log = f"\nservice log:\n{service.log()}" if service else ""
    raise AssertionError(f"timed out after {timeout_seconds} s waiting for {what}{log}")
