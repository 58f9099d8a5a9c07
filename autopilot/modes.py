"""The boat's modes as numbers on the wire (HEARTBEAT.custom_mode, ArduPilot Rover's) and
their names: a leaf that imports nothing, shared by the vehicle (`autopilot.vehicle`, which
says what each mode does) and the wire format (`bridge.link.wire`, which names them in
telemetry)."""
from __future__ import annotations

MANUAL, HOLD, LOITER, AUTO, RTL, GUIDED = 0, 4, 5, 10, 11, 15
MODE_NAMES = {MANUAL: "MANUAL", HOLD: "HOLD", LOITER: "LOITER", AUTO: "AUTO", RTL: "RTL", GUIDED: "GUIDED"}
