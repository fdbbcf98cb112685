"""A SUMO simulation driven step by step from Python: libsumo in-process where it is importable, else TraCI over a
local socket to a `sumo` subprocess.

Both expose the same API (sumo.dlr.de/docs/Libsumo.html: "the same function signatures as the TraCI Python
client"): `link.vehicle`, `link.person`, `link.simulation`, `link.simulationStep()`. The `eclipse-sumo` wheel does
not bundle libsumo (it ships as the separate `libsumo` wheel); libsumo runs one simulation per process, which suits
the evaluation's one scenario at a time per worker.

The TraCI server is started on a free loopback port (`--remote-port`) and the client connects as soon as it
listens; TraCI's connection retries print to stdout, which is silenced. A `sumo` that exits (bad configuration,
unreadable state) raises `SumoError` with the last lines of its error output.
"""

from __future__ import annotations

import contextlib
import io
import os
import socket
import subprocess
import tempfile
from typing import Any

from gendrive.data.synth.sumo import SumoError, sumo_home, tool_path

#: connection attempts while `sumo` loads the network (every `_RETRY_S` seconds)
_RETRIES = 3000
_RETRY_S = 0.01


def _libsumo() -> Any | None:
    try:
        import libsumo
    except ImportError:
        return None
    return libsumo


def backend() -> str:
    """`libsumo` where it is importable, else `traci`."""
    return "libsumo" if _libsumo() is not None else "traci"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class SumoLink:
    """One running SUMO simulation (module docstring); `close()` ends it.

    Args:
        args: `sumo` command-line options (e.g. `-c town.sumocfg --begin 62`).
    """

    def __init__(self, args: list[str]) -> None:
        self.backend = backend()
        self._proc: subprocess.Popen | None = None
        self._log = None
        if self.backend == "libsumo":
            self._api = _libsumo()
            try:
                self._api.start([str(tool_path("sumo")), *args])
            except Exception as exc:  # libsumo.TraCIException and friends
                raise SumoError(f"sumo (libsumo) failed: {exc}") from exc
        else:
            self._api = self._connect(args)

    def _connect(self, args: list[str]) -> Any:
        import traci

        port = _free_port()
        self._log = tempfile.TemporaryFile(mode="w+")  # noqa: SIM115 (open while sumo runs, closed in close())
        env = dict(os.environ, SUMO_HOME=str(sumo_home()))
        command = [str(tool_path("sumo")), *args, "--remote-port", str(port)]
        self._proc = subprocess.Popen(command, stdout=self._log, stderr=subprocess.STDOUT, env=env)
        try:
            with contextlib.redirect_stdout(io.StringIO()):
                return traci.connect(port, _RETRIES, "127.0.0.1", self._proc, _RETRY_S)
        except (traci.TraCIException, traci.FatalTraCIError) as exc:
            self._proc.wait()
            raise SumoError(f"sumo failed (exit {self._proc.returncode}): {self.error_tail() or exc}") from exc

    def error_tail(self, lines: int = 8) -> str:
        """The last lines `sumo` printed (TraCI only; empty with libsumo)."""
        if self._log is None:
            return ""
        self._log.seek(0)
        return "\n".join(self._log.read().strip().splitlines()[-lines:])

    @property
    def vehicle(self) -> Any:
        return self._api.vehicle

    @property
    def person(self) -> Any:
        return self._api.person

    @property
    def simulation(self) -> Any:
        return self._api.simulation

    def simulationStep(self, time: float = 0.0) -> None:  # noqa: N802 (TraCI's name)
        """Advance one step (`time` 0) or up to `time` [s]."""
        self._api.simulationStep(time)

    def close(self) -> None:
        """End the simulation (and the `sumo` process); safe to call twice."""
        api, self._api = self._api, None
        if api is not None:
            with contextlib.suppress(Exception):  # a server that already died has nothing to close
                api.close()
        if self._proc is not None:
            if self._proc.poll() is None:
                self._proc.kill()
            self._proc.wait()
        if self._log is not None:
            self._log.close()
            self._log = None
