"""The autopilot's parameter table: every field of the parameter dataclasses as one MAVLink parameter.

Ids are a group prefix plus the upper-cased field name (``BS_K11``, ``NN_N_U``, ``ET_H1_U``,
``LOS_KP_U``; at most 16 characters). The table is fixed at start: its order and count never
change, so ``param_index`` is stable. Each parameter has a wire type (``Param.wire``, its
MAV_PARAM_TYPE): ArduPilot's declared type for the parameters named as ArduPilot's (field
metadata ``wire``), else REAL32 for a float field and the smallest of INT8/INT16/INT32 that
holds an integer field's range. Values travel as ArduPilot sends them, the number cast to
the float field of PARAM_VALUE (not MAVLink's bytewise encoding, which is PX4's): MAVSDK
decodes them so for an ArduPilot vehicle, pymavlink and MAVProxy read the float as it is.
An integer field accepts only integral values.

A write is validated by rebuilding the whole dataclass (range and cross-field checks of
``autopilot.params``); a refused write leaves the table unchanged and says why.

The ``vehicle`` group (``autopilot.params.VehicleParams``: WP_SPEED, FENCE_ACTION, BATT_...)
and the ``compat`` group (``autopilot.params.CompatParams``: RCMAP_*, RCn_*, MODE*, COMPASS_*,
INS_ACCOFFS_*, ARMING_*, FS_*, ...) have no prefix: their ids are ArduPilot Rover's. A table is saved to and loaded from a text file
in MAVProxy's ``param save`` format (``NAME VALUE`` a line, ``#`` comments; commas, as
Mission Planner writes, are read too).

``python3 -m autopilot.parameters`` prints the Markdown table of docs/ground-station.md.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from pathlib import Path

from autopilot.params import (WIRE_TYPES, ActuatorModelParams, BacksteppingGains, CompatParams, LosPidParams,
                              RbfParams, TriggerParams, VehicleParams)

# (group, prefix, dataclass): the groups but "vehicle" are the keywords of make_autopilot /
# Autopilot.retune (CONTROLLER_GROUPS); "vehicle" is the Vehicle's
GROUPS = (("gains", "BS_", BacksteppingGains), ("rbf", "NN_", RbfParams),
          ("trigger", "ET_", TriggerParams), ("los_pid", "LOS_", LosPidParams),
          ("actuators", "AM_", ActuatorModelParams), ("vehicle", "", VehicleParams), ("compat", "", CompatParams))
CONTROLLER_GROUPS = ("gains", "rbf", "trigger", "los_pid", "actuators")
PARAM_ID_LEN = 16


@dataclass(frozen=True)
class Param:
    param_id: str
    group: str
    name: str  # field name in the dataclass
    unit: str
    min: float
    max: float
    min_exclusive: bool
    integer: bool
    doc: str
    wire: str  # INT8, INT16, INT32 or REAL32: PARAM_VALUE.param_type is MAV_PARAM_TYPE_<wire>

    @property
    def param_type(self) -> int:
        return WIRE_TYPES[self.wire]


_INT_RANGES = (("INT8", 1 << 7), ("INT16", 1 << 15), ("INT32", 1 << 31))


def wire_type(metadata, integer: bool) -> str:
    """A field's wire type: ArduPilot's, where given, else REAL32 for a float and the smallest
    signed integer type that holds an integer's range."""
    if "wire" in metadata:
        return metadata["wire"]
    if not integer:
        return "REAL32"
    return next(name for name, half in _INT_RANGES if -half <= metadata["min"] and metadata["max"] < half)


def _params() -> tuple[Param, ...]:
    out = []
    for group, prefix, cls in GROUPS:
        for f in dataclasses.fields(cls):
            m = f.metadata
            integer = isinstance(f.default, int)
            out.append(Param(prefix + f.name.upper(), group, f.name, m["unit"], m["min"], m["max"],
                             bool(m.get("min_exclusive")), integer, m["doc"], wire_type(m, integer)))
    ids = [p.param_id for p in out]
    assert len(set(ids)) == len(ids) and max(map(len, ids)) <= PARAM_ID_LEN
    return tuple(out)


PARAMS = _params()
INDEX = {p.param_id: i for i, p in enumerate(PARAMS)}


class ParameterTable:
    """Current values of every parameter group; ``set`` validates and replaces a group."""

    def __init__(self, gains: BacksteppingGains, rbf: RbfParams, trigger: TriggerParams, los_pid: LosPidParams,
                 vehicle: VehicleParams = VehicleParams(), compat: CompatParams = CompatParams(),
                 actuators: ActuatorModelParams = ActuatorModelParams()):
        self.groups = {"gains": gains, "rbf": rbf, "trigger": trigger, "los_pid": los_pid, "actuators": actuators,
                       "vehicle": vehicle, "compat": compat}
        self.writes = 0
        self.refused = 0

    def __len__(self) -> int:
        return len(PARAMS)

    def value(self, index: int) -> float:
        p = PARAMS[index]
        return float(getattr(self.groups[p.group], p.name))

    def get(self, param_id: str) -> float:
        return self.value(INDEX[param_id])

    def set(self, param_id: str, value: float) -> str | None:
        """Write one parameter; None on success, else the reason it was refused."""
        index = INDEX.get(param_id)
        if index is None:
            self.refused += 1
            return f"unknown parameter {param_id!r}"
        p = PARAMS[index]
        if not math.isfinite(value) or (p.integer and value != int(value)):
            self.refused += 1
            return f"{param_id}={value:g} refused: not a {'whole ' if p.integer else ''}number"
        try:
            new = dataclasses.replace(self.groups[p.group], **{p.name: int(value) if p.integer else value})
        except ValueError as exc:  # out of range, or a cross-field check (e.g. u_min below u_max)
            self.refused += 1
            lo = "(" if p.min_exclusive else "["
            in_range = (value > p.min if p.min_exclusive else value >= p.min) and value <= p.max
            why = str(exc).rsplit(": ", 1)[-1] if in_range else f"outside {lo}{p.min:g}, {p.max:g}]"
            return f"{param_id}={value:g} refused: {why}"
        self.groups[p.group] = new
        self.writes += 1
        return None

    def controller_groups(self) -> dict:
        """The groups make_autopilot and Autopilot.retune take."""
        return {g: self.groups[g] for g in CONTROLLER_GROUPS}

    def save(self, path: Path) -> None:
        """Write every parameter in MAVProxy's ``param save`` format."""
        lines = [f"{p.param_id:<16s} {self.value(i):.7g}" for i, p in enumerate(PARAMS)]
        Path(path).write_text("# msv-autopilot parameters\n" + "\n".join(lines) + "\n")

    def load(self, path: Path) -> int:
        """Set every parameter a ``param save`` file names; ValueError naming the file, line and
        reason for anything it cannot take (then nothing is changed). Returns the count set."""
        before = dict(self.groups), self.writes, self.refused
        count = 0
        for n, line in enumerate(Path(path).read_text().splitlines(), 1):
            line = line.split("#", 1)[0].replace(",", " ").split()
            if not line:
                continue
            try:
                name, value = line[0], float(line[1])
            except (IndexError, ValueError):
                why = f"expected NAME VALUE, got {' '.join(line)!r}"
            else:
                why = self.set(name, value)
            if why is not None:
                self.groups, self.writes, self.refused = before
                raise ValueError(f"{path} line {n}: {why}")
            count += 1
        return count


def markdown() -> str:
    """The parameter table of docs/ground-station.md (ids, defaults, ranges, units, meaning)."""
    rows = ["| parameter | type | default | range | unit | meaning |", "|---|---|---|---|---|---|"]
    defaults = ParameterTable(BacksteppingGains(), RbfParams(), TriggerParams(), LosPidParams())
    for i, p in enumerate(PARAMS):
        lo = "(" if p.min_exclusive else "["
        rng = f"{lo}{p.min:g}, {p.max:g}]" + (" integer" if p.integer else "")
        doc = p.doc.replace("|", "\\|")
        unit = p.unit.replace("|", "\\|")
        rows.append(f"| `{p.param_id}` | {p.wire} | {defaults.value(i):g} | {rng} | {unit} | {doc} |")
    return "\n".join(rows) + "\n"


if __name__ == "__main__":
    print(markdown(), end="")
