"""Running one SUMO simulation of a town and reading back what it recorded.

The simulation is described by a `.sumocfg` written next to the network and the demand (so that it can be
reloaded later: `sumo -c town.sumocfg` replays exactly the same traffic, SUMO being deterministic for a given
`--seed`, sumo.dlr.de/docs/Simulation/Randomness.html). It runs at `step-length` 0.1 s with the sublane model
(`--lateral-resolution`, sumo.dlr.de/docs/Simulation/SublaneModel.html), so lane changes are continuous lateral
movements instead of jumps. Vehicles stuck for `time_to_teleport` seconds are removed (not teleported across the
network), and so are vehicles that collide (`--collision.action remove`, junction collisions checked).

The recording is taken from SUMO's own outputs, which are written by the simulator itself and read back in bulk:
floating-car data for vehicles and persons as Parquet (`--fcd-output x.parquet`, SUMO >= 1.24,
sumo.dlr.de/docs/TabularOutputs.html; each row: time, id, x, y, angle, speed, type, lane or edge) and the traffic
light states whenever they switch (`<timedEvent type="SaveTLSSwitchStates">`,
sumo.dlr.de/docs/Simulation/Output/Traffic_Lights.html). FCD positions are the centre of the front bumper and
angles are compass headings in degrees (0 = north, clockwise; sumo.dlr.de/docs/Simulation/Output/FCDOutput.html);
`gendrive.data.synth.tracks` converts them.

Why a `sumo` subprocess and not libsumo: for recording, libsumo in-process (subscriptions for every vehicle and
person, read each step) took as long as the subprocess writing Parquet (11.9 s against 10.9 s plus 0.3 s of
reading, for 400 s of a grid with about 300 vehicles), needs a Python loop over agents every step, and prints a
pyarrow-version warning on import (it bundles its own Arrow for its Parquet output; pyarrow kept working beside it
in that test). Driving an ego in closed loop (`gendrive.sim.agents.sumo_agents`) uses libsumo or TraCI; recording
does not.

The run can also save SUMO's state at given times (`--save-state.times`, sumo.dlr.de/docs/Simulation/SaveAndLoad.html:
vehicles, persons with `--save-state.transportables`, the random number generators with `--save-state.rng`,
positions at 8 decimals with `--save-state.precision`), so that a closed-loop simulation starts from the town at a
scenario's start without simulating the time before it again. SUMO writes them as plain XML; its "generated on"
header is removed and the file gzip-compressed without a timestamp (`save_state_file`), so the same seed gives
byte-identical state files.
"""

from __future__ import annotations

import gzip
import tempfile
import xml.etree.ElementTree as ET
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

from gendrive.data.errors import ReadError
from gendrive.data.synth.sumo import run_tool, strip_generated_header

STEP_LENGTH = 0.1  # [s], gendrive's 10 Hz
#: decimals of positions and speeds in saved states (SUMO's default, 2, moves vehicles by up to 5 mm)
STATE_PRECISION = 8


@dataclass(frozen=True)
class SimConfig:
    """Simulation settings written into the `.sumocfg`.

    Attributes:
        lateral_resolution: sublane width [m] (SUMO's `--lateral-resolution`).
        time_to_teleport: a vehicle waiting longer than this [s] is removed.
        max_depart_delay: a vehicle that cannot enter the network for this long [s] is dropped.
    """

    lateral_resolution: float = 0.8
    time_to_teleport: float = 90.0
    max_depart_delay: float = 60.0


def write_sumocfg(
    folder: Path, net: Path, routes: Path, additional: Path, end: float, seed: int, config: SimConfig = SimConfig()
) -> Path:
    """The `.sumocfg` that reproduces the simulation (paths relative to `folder`)."""
    cfg = folder / net.name.replace(".net.xml", ".sumocfg")
    options = {
        "input": {"net-file": net.name, "route-files": routes.name, "additional-files": additional.name},
        "time": {"begin": "0", "end": f"{end:g}", "step-length": f"{STEP_LENGTH:g}"},
        "processing": {
            "lateral-resolution": f"{config.lateral_resolution:g}",
            "time-to-teleport": f"{config.time_to_teleport:g}",
            "time-to-teleport.remove": "true",
            "max-depart-delay": f"{config.max_depart_delay:g}",
            "collision.action": "remove",
            "collision.check-junctions": "true",
            "ignore-route-errors": "true",
        },
        "random_number": {"seed": str(seed)},
        "report": {"no-step-log": "true", "no-warnings": "true", "duration-log.disable": "true"},
    }
    lines = ["<configuration>"]
    for section, values in options.items():
        lines.append(f"    <{section}>")
        lines += [f'        <{k} value="{v}"/>' for k, v in values.items()]
        lines.append(f"    </{section}>")
    cfg.write_text("\n".join([*lines, "</configuration>", ""]))
    return cfg


@dataclass
class Recording:
    """What one simulation recorded from `begin` on, every `dt` seconds, in long format (one row per agent and
    step, sorted by step).

    Attributes:
        begin: simulation time of step 0 [s]. dt: step [s]. num_steps: T.
        ids: (A,) agent ids (SUMO vehicle and person ids). is_person: (A,) bool. vtype: (A,) vType ids.
        step, agent: (R,) int32 row step and agent index.
        x, y: (R,) float64 front-bumper position [m]. angle: (R,) float32 compass heading [deg].
        speed: (R,) float32 [m/s].
        place: (R,) int32 index into `places` (-1 when SUMO gives none).
        places: (P,) lane ids (vehicles) and edge ids (persons).
        tls: traffic-light id -> (switch steps (K,) int64, link states (K,) str), states at and after each
            switch; steps before `begin` are clipped to 0.
    """

    begin: float
    dt: float
    num_steps: int
    ids: np.ndarray
    is_person: np.ndarray
    vtype: np.ndarray
    step: np.ndarray
    agent: np.ndarray
    x: np.ndarray
    y: np.ndarray
    angle: np.ndarray
    speed: np.ndarray
    place: np.ndarray
    places: np.ndarray
    tls: dict[str, tuple[np.ndarray, np.ndarray]]

    def rows(self, start: int, stop: int) -> slice:
        """The rows of steps [start, stop) (rows are sorted by step)."""
        lo, hi = np.searchsorted(self.step, [start, stop], side="left")
        return slice(int(lo), int(hi))


def save_state_args(times: list[float], files: list[Path]) -> list[str]:
    """SUMO options that save the full state (vehicles, persons, random number generators) at `times` [s] into
    plain-XML `files`."""
    return [
        "--save-state.times", ",".join(f"{t:g}" for t in times),
        "--save-state.files", ",".join(str(f) for f in files),
        "--save-state.rng", "true",
        "--save-state.transportables", "true",
        "--save-state.precision", str(STATE_PRECISION),
    ]  # fmt: skip


def save_state_file(xml: Path, dest: Path) -> None:
    """A state SUMO wrote as plain XML, without its dated header, gzip-compressed into `dest` (`.xml.gz`, which
    SUMO loads) with no timestamp in the gzip header."""
    strip_generated_header(xml)
    dest.parent.mkdir(parents=True, exist_ok=True)
    dest.write_bytes(gzip.compress(xml.read_bytes(), mtime=0))


def run_simulation(
    cfg: Path, begin: float, end: float, workdir: Path | None = None, states: Mapping[float, Path] | None = None
) -> Recording:
    """Run `sumo -c cfg` until `end` and read the states recorded from `begin` [s] on.

    Args:
        cfg: the `.sumocfg`.
        begin, end: recording window [s].
        workdir: where the temporary outputs go (default: the system's).
        states: simulation time [s] -> `.xml.gz` file to save SUMO's state at that time into (`save_state_file`).
    """
    states = dict(states or {})
    with tempfile.TemporaryDirectory(dir=workdir) as tmp:
        tmp = Path(tmp).resolve()  # SUMO runs in the config's folder: output paths must not be relative
        tls_add = tmp / "tls_output.add.xml"
        tls_out = tmp / "tls_states.xml"
        tls_add.write_text(f'<additional><timedEvent type="SaveTLSSwitchStates" dest="{tls_out}"/></additional>\n')
        additional = ET.parse(cfg).getroot().find("input/additional-files").get("value")
        plain = [tmp / f"state-{k}.xml" for k in range(len(states))]
        run_tool(
            "sumo",
            [
                "-c", cfg.name,
                "--end", f"{end:g}",
                "--additional-files", f"{additional},{tls_add}",
                "--fcd-output", str(tmp / "fcd.parquet"),
                "--person-fcd-output", str(tmp / "person_fcd.parquet"),
                "--fcd-output.attributes", "x,y,angle,speed,type,lane,edge",
                "--device.fcd.begin", f"{begin:g}",
                *(save_state_args(list(states), plain) if states else []),
            ],
            cwd=cfg.parent,
        )  # fmt: skip
        for xml, dest in zip(plain, states.values(), strict=True):
            save_state_file(xml, dest)
        return _read_outputs(tmp, begin, end)


_FCD_SCHEMA = pa.schema(
    [
        ("time", pa.float64()),
        ("id", pa.string()),
        ("x", pa.float64()),
        ("y", pa.float64()),
        ("angle", pa.float32()),
        ("speed", pa.float32()),
        ("type", pa.string()),
        ("place", pa.string()),
    ]
)


def _read_fcd(path: Path, prefix: str) -> pa.Table:
    """One FCD Parquet file as a table of `_FCD_SCHEMA` (the lane for vehicles, the edge for persons as `place`).

    SUMO writes columns `timestep_time` and `<prefix>_<attribute>`; a file without any `<prefix>` rows (no
    persons in the simulation) has no such columns and gives an empty table.
    """
    try:
        table = pq.read_table(path)
    except (pa.ArrowInvalid, OSError) as exc:
        raise ReadError(path, f"unreadable SUMO fcd output ({exc})") from exc
    if f"{prefix}_id" not in table.column_names:
        return _FCD_SCHEMA.empty_table()
    source = {"time": "timestep_time", "place": f"{prefix}_{'lane' if prefix == 'vehicle' else 'edge'}"}
    columns = []
    for fld in _FCD_SCHEMA:
        name = source.get(fld.name, f"{prefix}_{fld.name}")
        if name in table.column_names:
            columns.append(table.column(name).cast(fld.type))
        else:
            columns.append(pa.nulls(len(table), fld.type))
    out = pa.Table.from_arrays(columns, schema=_FCD_SCHEMA)
    return out.filter(pc.is_valid(out.column("id")))


def _read_outputs(folder: Path, begin: float, end: float) -> Recording:
    vehicles = _read_fcd(folder / "fcd.parquet", "vehicle")
    persons = _read_fcd(folder / "person_fcd.parquet", "person")
    both = pa.concat_tables([vehicles, persons])
    n_veh = len(vehicles)
    time = both.column("time").to_numpy()
    step = np.rint((time - begin) / STEP_LENGTH).astype(np.int32)
    ids, agent = np.unique(both.column("id").to_numpy(zero_copy_only=False).astype(str), return_inverse=True)
    is_person_row = np.arange(len(both)) >= n_veh
    is_person = np.zeros(len(ids), bool)
    is_person[agent[is_person_row]] = True
    types = both.column("type").to_numpy(zero_copy_only=False).astype(str)
    vtype = np.empty(len(ids), dtype=types.dtype)
    vtype[agent] = types
    place_col = both.column("place").combine_chunks().dictionary_encode()
    places = np.asarray(place_col.dictionary.to_pylist(), dtype=str)
    place = np.asarray(place_col.indices.fill_null(-1).to_numpy(zero_copy_only=False), dtype=np.int32)
    order = np.lexsort((agent, step))
    return Recording(
        begin=begin,
        dt=STEP_LENGTH,
        num_steps=int(np.rint((end - begin) / STEP_LENGTH)),
        ids=ids,
        is_person=is_person,
        vtype=vtype,
        step=step[order],
        agent=agent[order].astype(np.int32),
        x=both.column("x").to_numpy()[order],
        y=both.column("y").to_numpy()[order],
        angle=both.column("angle").to_numpy()[order].astype(np.float32),
        speed=both.column("speed").to_numpy()[order].astype(np.float32),
        place=place[order],
        places=places,
        tls=_read_tls_states(folder / "tls_states.xml", begin),
    )


def _read_tls_states(path: Path, begin: float) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    if not path.exists():
        return {}
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as exc:
        raise ReadError(path, f"unreadable SUMO traffic-light output ({exc})") from exc
    switches: dict[str, list[tuple[int, str]]] = {}
    for el in root.iter("tlsState"):
        step = max(int(np.rint((float(el.attrib["time"]) - begin) / STEP_LENGTH)), 0)
        switches.setdefault(el.attrib["id"], []).append((step, el.attrib["state"]))
    out = {}
    for tl, items in switches.items():
        steps = np.array([s for s, _ in items], dtype=np.int64)
        # several switches clipped to step 0: keep the last one
        keep = np.concatenate([steps[1:] != steps[:-1], [True]])
        out[tl] = (steps[keep], np.array([state for _, state in items])[keep])
    return out
