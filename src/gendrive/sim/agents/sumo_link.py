"""A SUMO simulation driven step by step from Python: libsumo in-process where it is importable, else TraCI over a
local socket to a `sumo` subprocess.

Both expose the same API (sumo.dlr.de/docs/Libsumo.html: "the same function signatures as the TraCI Python
client"): `link.vehicle`, `link.person`, `link.simulation`, `link.simulationStep()`, and run the same SUMO release
(libsumo is only used where its version is the `sumo` binary's), so a scenario gives the same trajectories through
either (`tests/sim/agents/test_sumo_agents.py`) wherever SUMO repeats itself: continuing some loaded states, SUMO
1.28 itself picks one of two outcomes from run to run, through either backend (`benchmarks/sumo_in_loop.py` counts
the scenarios). The `eclipse-sumo` wheel does not bundle libsumo (it ships as the separate `libsumo` wheel, the
`libsumo` extra). libsumo saves the subprocess, the socket round trips and the decoding of every subscription
result in Python, but runs one simulation per process: a second one at the same time, a libsumo of another version
than the `sumo` binary, or no libsumo at all make `backend="auto"` fall back to TraCI, with a log line saying why.

The TraCI server is started on a free loopback port (`--remote-port`) and the client connects as soon as it
listens; TraCI's connection retries print to stdout, which is silenced. A `sumo` that exits (bad configuration,
unreadable state) raises `SumoError` with the last lines of its error output.
"""

from __future__ import annotations

import contextlib
import io
import logging
import os
import socket
import subprocess
import tempfile
from functools import cache, lru_cache
from typing import Any

from gendrive.data.synth.sumo import SumoError, sumo_home, sumo_version, tool_path

log = logging.getLogger(__name__)

#: how SUMO is driven: `auto` (libsumo where it can be used, else TraCI), or either one by name
SUMO_BACKENDS = ("auto", "libsumo", "traci")

#: connection attempts while `sumo` loads the network (every `_RETRY_S` seconds)
_RETRIES = 3000
_RETRY_S = 0.01

#: whether this process's libsumo simulation is running (libsumo holds one at a time)
_libsumo_busy = False


@lru_cache(maxsize=1)
def _libsumo() -> tuple[Any | None, str]:
    """The libsumo module (None where it cannot be used) and why not."""
    try:
        with contextlib.redirect_stdout(io.StringIO()):  # its import prints a notice on pyarrow's version
            import libsumo
    except ImportError as exc:
        return None, f"libsumo is not importable ({exc}; pip install libsumo=={sumo_version()})"
    if libsumo.__version__ != sumo_version():
        return None, f"libsumo {libsumo.__version__} is not the version of the sumo binary ({sumo_version()})"
    return libsumo, ""


def libsumo_problem() -> str:
    """Why libsumo cannot be used in this process (empty where it can)."""
    why = _libsumo()[1]
    if not why and _libsumo_busy:
        why = "this process's libsumo already runs a simulation (one per process)"
    return why


def resolve_backend(requested: str = "auto") -> str:
    """The backend a `SumoLink` asked for `requested` (one of `SUMO_BACKENDS`) uses: `libsumo` or `traci`.

    Raises:
        SumoError: `libsumo` asked for where it cannot be used (the message says why).
    """
    if requested not in SUMO_BACKENDS:
        raise ValueError(f"SUMO backend must be one of {', '.join(SUMO_BACKENDS)}, got {requested!r}")
    if requested == "traci":
        return "traci"
    why = libsumo_problem()
    if why:
        if requested == "libsumo":
            raise SumoError(f"the libsumo SUMO backend cannot be used: {why}")
        _log_fallback(why)
        return "traci"
    return "libsumo"


@cache
def _log_fallback(why: str) -> None:
    """Say once per process and reason that SUMO runs over TraCI."""
    log.warning("SUMO in the loop runs over TraCI (a sumo subprocess, slower than libsumo): %s", why)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class SumoLink:
    """One running SUMO simulation (module docstring); `close()` ends it.

    Args:
        args: `sumo` command-line options (e.g. `-c town.sumocfg --begin 62`).
        backend: one of `SUMO_BACKENDS`.
    """

    def __init__(self, args: list[str], backend: str = "auto") -> None:
        global _libsumo_busy
        self.backend = resolve_backend(backend)
        self._proc: subprocess.Popen | None = None
        self._log = None
        if self.backend == "libsumo":
            self._api = _libsumo()[0]
            try:
                self._api.start([str(tool_path("sumo")), *args])
            except Exception as exc:  # libsumo.TraCIException and friends
                with contextlib.suppress(Exception):
                    self._api.close()
                raise SumoError(f"sumo (libsumo) failed: {exc}") from exc
            _libsumo_busy = True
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
    def error(self) -> type[Exception]:
        """The exception a failed command raises (libsumo's or TraCI's `TraCIException`)."""
        if self.backend == "libsumo":
            return self._api.TraCIException
        import traci

        return traci.TraCIException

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
        global _libsumo_busy
        api, self._api = self._api, None
        if api is not None:
            with contextlib.suppress(Exception):  # a server that already died has nothing to close
                api.close()
            if self.backend == "libsumo":
                _libsumo_busy = False
        if self._proc is not None:
            if self._proc.poll() is None:
                self._proc.kill()
            self._proc.wait()
        if self._log is not None:
            self._log.close()
            self._log = None
