"""`LocalRayHead`: a throwaway one-node Ray cluster on this machine, started with Ray's own CLI, for trying
`--ray`, for the tests of the Ray path and for its benchmark.

`ray start --head --block` runs in a new session with an authentication token made here (Ray 2.6x refuses to start
without one; the file is named by `RAY_AUTH_TOKEN_PATH`, so the user's `~/.ray/auth_token` is left alone; one token
per process, as Ray's driver reads its token once per process), its own temporary folder and free ports, and no
dashboard. Ray binds its services to the machine's
address even when told 127.0.0.1 (`services.resolve_ip_for_localhost`); the ports are free ones, not the defaults,
so it does not collide with another cluster. `stop()` ends this cluster's processes (those of the head's session
and those that carry its marker variable in their environment) and no others: `ray stop` ends every Ray process of
the machine.
"""

from __future__ import annotations

import atexit
import contextlib
import os
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

#: where Ray writes the address of the cluster it started, inside its temporary folder
ADDRESS_FILE = "ray_current_cluster"
#: set to the head's folder in the environment of its processes (workers included), to tell them from others
MARKER = "GENDRIVE_RAY_HEAD"

_TOKEN: list[Path] = []  # this process's token file, made once


def process_token() -> Path:
    """The token file of the heads this process starts (made on first use, removed at exit): Ray's driver loads
    its token once per process, so a second head with another token could not be joined."""
    if not _TOKEN:
        folder = Path(tempfile.mkdtemp(prefix="gd-ray-token-", dir="/tmp"))
        atexit.register(shutil.rmtree, folder, True)
        token = folder / "auth_token"
        token.write_text(secrets.token_hex(32))
        token.chmod(0o600)
        _TOKEN.append(token)
    return _TOKEN[0]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def ray_executable() -> str:
    """The `ray` CLI of this interpreter's environment (found next to it, else on PATH)."""
    beside = Path(sys.executable).with_name("ray")
    found = str(beside) if beside.exists() else shutil.which("ray")
    if found is None:
        raise RuntimeError("the ray CLI is missing: pip install 'gendrive[ray]'")
    return found


class LocalRayHead:
    """A Ray head node with `num_cpus` CPUs on this machine; use as a context manager or call `start`/`stop`.

    Attributes:
        address: `host:port` of the cluster's GCS, for `--ray` and `ray.init(address=...)` (set by `start`).
        env: the variables a driver needs to connect (the token's path); `start` sets them in this process too.
    """

    def __init__(self, num_cpus: int = 2, timeout_s: float = 120.0) -> None:
        self.num_cpus = num_cpus
        self.timeout_s = timeout_s
        self.folder = Path(tempfile.mkdtemp(prefix="gd-ray-", dir="/tmp"))  # short: Ray's unix sockets live here
        self.address = ""
        self.env: dict[str, str] = {}
        self._process: subprocess.Popen | None = None
        self._session = -1  # the session id of `ray start` and the daemons it starts
        self._saved_env: dict[str, str | None] = {}

    def start(self) -> LocalRayHead:
        """Start the head and wait until it has written its address; raise `RuntimeError` with its log if it
        exits or takes longer than `timeout_s`."""
        self.env = {"RAY_AUTH_TOKEN_PATH": str(process_token())}
        temp = self.folder / "t"
        command = [
            ray_executable(),
            "start",
            "--head",
            "--block",
            "--node-ip-address=127.0.0.1",
            f"--num-cpus={self.num_cpus}",
            "--num-gpus=0",
            f"--port={_free_port()}",
            f"--ray-client-server-port={_free_port()}",
            f"--dashboard-port={_free_port()}",
            "--include-dashboard=false",
            "--disable-usage-stats",
            f"--temp-dir={temp}",
        ]
        log = (self.folder / "head.log").open("w")
        env = {**os.environ, **self.env, MARKER: str(self.folder)}
        self._process = subprocess.Popen(command, env=env, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
        self._session = self._process.pid
        deadline = time.monotonic() + self.timeout_s
        while not (temp / ADDRESS_FILE).exists():
            if self._process.poll() is not None or time.monotonic() > deadline:
                self.stop()
                text = (self.folder / "head.log").read_text()[-4000:]
                raise RuntimeError(f"ray start did not bring up a head node in {self.timeout_s:.0f} s:\n{text}")
            time.sleep(0.2)
        self.address = (temp / ADDRESS_FILE).read_text().strip()
        for key, value in self.env.items():
            self._saved_env[key] = os.environ.get(key)
            os.environ[key] = value
        return self

    def stop(self, grace_s: float = 2.0) -> None:
        """Disconnect this process if it is connected, then end every process of the cluster (SIGTERM, SIGKILL
        after `grace_s`), restore the environment and remove the temporary folder."""
        if sys.modules.get("ray") is not None:
            import ray

            if ray.is_initialized():
                ray.shutdown()
        if self._process is not None:
            self._signal(signal.SIGTERM)
            deadline = time.monotonic() + grace_s
            while self.processes() and time.monotonic() < deadline:
                self._process.poll()  # reap `ray start` itself
                time.sleep(0.2)
            self._signal(signal.SIGKILL)
            self._process.wait()
            deadline = time.monotonic() + grace_s
            while self.processes() and time.monotonic() < deadline:  # killed ones take a moment to go
                time.sleep(0.1)
            self._process = None
        for key, value in self._saved_env.items():
            if value is None:
                os.environ.pop(key, None)
            else:
                os.environ[key] = value
        self._saved_env = {}
        shutil.rmtree(self.folder, ignore_errors=True)

    def processes(self) -> list[int]:
        """The live processes of this cluster, this one excepted: the head's session (its daemons and agents) and
        the workers, which Ray puts in process groups of their own but which inherit `MARKER`."""
        marker = f"{MARKER}={self.folder}".encode()
        found = []
        for name in os.listdir("/proc"):
            if not name.isdigit() or int(name) == os.getpid():
                continue
            try:
                stat = Path(f"/proc/{name}/stat").read_text().rsplit(")", 1)[1].split()
                environ = Path(f"/proc/{name}/environ").read_bytes()
            except OSError:
                continue
            state, session = stat[0], int(stat[3])
            if state != "Z" and (session == self._session or marker in environ.split(b"\0")):
                found.append(int(name))
        return found

    def _signal(self, sig: int) -> None:
        for pid in self.processes():
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, sig)

    def __enter__(self) -> LocalRayHead:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()
