"""The link budget: what the plant-autopilot link sends per second, against a serial line's rate.

Frame sizes are those our own codec puts on the wire (measured by encoding a frame, not
read from a table): ODOMETRY 245 B, HIL_ACTUATOR_CONTROLS 93 B, TIMESYNC at most 28 B
(MAVLink 2 trims the zero high bytes of its last field, so 20-28 B), HEARTBEAT 21 B;
signing adds 13 B to each. Per direction, per second:

- plant -> autopilot: ODOMETRY at the sensor rate (ground truth), or with sensors
  (`[sensors] mode = "sensors"`) HIL_SENSOR (73 B) at the sensor rate and HIL_GPS (51 B)
  at the GNSS rate; HEARTBEAT at `link.heartbeat_rate`;
- autopilot -> plant: at worst a set-point every sample (the `periodic` controller does;
  the event trigger sends fewer), a TIMESYNC every sample in lockstep, HEARTBEAT.

`check` says whether that fits a line at `baud` (8N1: baud/10 bytes a second).
"""
from __future__ import annotations

from dataclasses import dataclass, replace

from bridge.link.serialline import bytes_per_second
from bridge.link.wire import Codec, mavlink
from bridge.scenario import Scenario

SIGNATURE_BYTES = 13  # MAVLink 2 signature block: link id, 6-byte timestamp, 6-byte signature


def frame_sizes() -> dict[str, int]:
    """Bytes on the wire of each kind of frame, unsigned, at its largest, as our codec packs it."""
    codec = Codec(1, 1)
    state = (1.0, 2.0, 0.5, 0.3, -0.1, 0.05)
    return {"ODOMETRY": len(codec.odometry(10**9, state)),
            "HIL_SENSOR": len(codec.sensors(10**9, -0.05, (0.01, -0.02), 0.3)),
            "HIL_GPS": len(codec.gnss(10**9, mavlink.GPS_FIX_TYPE_RTK_FIXED, 3.0, 4.0, 0.2, -0.1, 1.0, (63.4, 10.4))),
            "HIL_ACTUATOR_CONTROLS": len(codec.setpoint(10**9, 1.0, 1.0, 1.0, 1.0, True)),
            "TIMESYNC": len(codec.step_ack(10**9, -1)),  # -1: all eight bytes of ts1 set
            "HEARTBEAT": len(codec.heartbeat(mavlink.MAV_TYPE_SURFACE_BOAT, mavlink.MAV_AUTOPILOT_GENERIC,
                                             0xFF, 0xFFFFFFFF))}


def frame_bytes_per_step() -> int:
    """A lockstep step's frames at their largest: ODOMETRY, a set-point and its acknowledgement."""
    size = frame_sizes()
    return size["ODOMETRY"] + size["HIL_ACTUATOR_CONTROLS"] + size["TIMESYNC"]


@dataclass(frozen=True)
class Plan:
    """Bytes a second each direction needs (worst case) and the sample rate they come from."""

    sample_rate_hz: float
    to_autopilot: float
    to_plant: float
    per_step: int  # lockstep: bytes down and up every step waits for (telemetry, ack; a set-point adds its own)


def plan(sc: Scenario, clock: str, signed: bool = False) -> Plan:
    size = {k: n + (SIGNATURE_BYTES if signed else 0) for k, n in frame_sizes().items()}
    f_s, f_hb = 1.0 / sc.sensor_period, sc.link.heartbeat_rate
    ack = size["TIMESYNC"] if clock == "lockstep" else 0
    if sc.sensing:  # the sample's HIL_SENSOR, and a HIL_GPS at the GNSS rate (with the step it rides on)
        f_gnss = sc.sensors["gnss"]["rate"]
        down, step = size["HIL_SENSOR"] * f_s + size["HIL_GPS"] * f_gnss, size["HIL_SENSOR"] + size["HIL_GPS"]
    else:
        down, step = size["ODOMETRY"] * f_s, size["ODOMETRY"]
    return Plan(f_s, down + size["HEARTBEAT"] * f_hb,
                (size["HIL_ACTUATOR_CONTROLS"] + ack) * f_s + size["HEARTBEAT"] * f_hb,
                step + size["TIMESYNC"])


def check(sc: Scenario, clock: str, baud: int, signed: bool = False) -> str | None:
    """None if the plan fits a line at `baud`; else why not, in one line naming the rates."""
    p, line = plan(sc, clock, signed), bytes_per_second(baud)
    if _fits(p, line):
        return None
    over = [f"{name} needs {need:,.0f} B/s" for name, need in
            (("plant->autopilot", p.to_autopilot), ("autopilot->plant (a set-point every sample)", p.to_plant))
            if need > line]
    fits_every = next((k for k in range(sc.sensor_every + 1, 1001) if _fits(plan(replace(sc, sensor_every=k),
                                                                                  clock, signed), line)), None)
    lower = f"sensor_every >= {fits_every} in the scenario" if fits_every else "a lower sensor rate"
    return (f"telemetry at {p.sample_rate_hz:g} Hz does not fit {baud} baud ({line:,.0f} B/s, 8N1): "
            f"{'; '.join(over)}; raise the baud rate or lower the rate: {lower}")


def _fits(p: Plan, line: float) -> bool:
    return p.to_autopilot <= line and p.to_plant <= line


def lockstep_ceiling(sc: Scenario, baud: int, signed: bool = False) -> float:
    """About the most lockstep steps a second a line at `baud` carries: each step waits for its
    ODOMETRY to go down and its TIMESYNC to come up (steps with a set-point take longer)."""
    return bytes_per_second(baud) / plan(sc, "lockstep", signed).per_step
