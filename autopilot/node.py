"""The autopilot as a MAVLink endpoint: telemetry in, set-points out only at trigger events.

Transport-agnostic: `handle(datagram)` returns the frames to send back. The controller
runs on the telemetry's clock (`time_usec`), so the same node gives the same answers
behind the in-process channel and behind UDP (autopilot.process).
"""
from __future__ import annotations

import math

from autopilot.backstepping import position_gain
from autopilot.estimator import Estimator
from autopilot.parameters import ParameterTable
from autopilot.reference import reference_from
from autopilot.variants import Autopilot, make_autopilot
from autopilot.vehicle import AUTO, Vehicle
from bridge.record import Recorder
from bridge.scenario import Scenario
from bridge.link.wire import (AUTOPILOT_COMPONENT, MSG_GNSS, MSG_HEARTBEAT, MSG_ODOMETRY, MSG_SENSORS,
                              VESSEL_SYSTEM_ID, Codec, GnssFix, mavlink, phi_scale, read_gnss, read_sensors,
                              read_telemetry)

SIGNALS = ("x_r", "y_r", "psi_star", "u_star", "r_star", "x_e", "y_e", "psi_e", "u_e", "r_e")
# an older sample within this of the newest is a late copy (refused); further back, or after
# the failsafe, the plant restarted
REORDER_WINDOW_USEC = 1_000_000
ESTIMATE = ("x_hat", "y_hat", "psi_hat", "u_hat", "v_hat", "r_hat", "sd_x", "sd_y", "sd_psi")
# mode: the vehicle's custom mode at the sample; on_scenario: 1 when it tracked the scenario's reference
COLUMNS = ("t", "omega_u", "omega_r", "held_u", "held_r", "fired_u", "fired_r") + SIGNALS + ESTIMATE + \
    ("mode", "on_scenario")
_EXACT = (0.0, 0.0, 0.0)  # standard deviations of ground truth
REALTIME_ACK_USEC = 50_000  # real time: acknowledge a sample at most this often (the plant's watchdog feeds on them)


def scenario_reference(scenario: Scenario):
    return reference_from(scenario.reference)


def build_autopilot(scenario: Scenario, variant: str, reference=None,
                    parameters: ParameterTable | None = None) -> Autopilot:
    """A fresh controller for ``scenario`` (its reference and parameters unless given)."""
    groups = parameters.controller_groups() if parameters is not None else dict(
        gains=scenario.gains, rbf=scenario.rbf, trigger=scenario.trigger, los_pid=scenario.los_pid,
        actuators=scenario.actuator_model)
    return make_autopilot(variant, scenario_reference(scenario) if reference is None else reference, **groups,
                          bounds_u=scenario.bounds_u, bounds_r=scenario.bounds_r)


def warm_up(scenario: Scenario, variant: str) -> None:
    """Start numba and load the compiled kernels ``variant`` runs, on a throwaway controller:
    the first kernel call of a process takes up to a second (autopilot.jit), which must come
    before the link goes live, not as a silence the plant's watchdog would see."""
    ap = build_autopilot(scenario, variant)
    ap.step(0.0, scenario.initial_state)
    ap.step(scenario.sensor_period, scenario.initial_state)


class AutopilotNode:
    """Runs one controller variant on the telemetry it is sent."""

    def __init__(self, scenario: Scenario, variant: str, lockstep: bool,
                 system_id: int = VESSEL_SYSTEM_ID, armed: bool = True, mode: int = AUTO):
        self.scenario = scenario
        self.parameters = ParameterTable(scenario.gains, scenario.rbf, scenario.trigger, scenario.los_pid,
                                         actuators=scenario.actuator_model)
        self.vehicle = Vehicle(scenario_reference(scenario), self.parameters.groups["vehicle"], armed=armed, mode=mode)
        self.variant = variant
        self.lockstep = lockstep
        self.system_id = system_id
        self.scale_u = phi_scale(scenario.bounds_u)
        self.scale_r = phi_scale(scenario.bounds_r)
        self.codec = Codec(system_id, AUTOPILOT_COMPONENT, v2_only=True)
        self.autopilot = build_autopilot(scenario, variant, self.vehicle.reference, self.parameters)
        # paths are steered by line of sight through the backstepping law (autopilot.guidance); LOS-PID has its own
        self.vehicle.law = None if variant == "los-pid" else self._law_gain
        self.zeroed = False  # inactive (disarmed, MANUAL) and the zero set-point sent
        self.log = Recorder(COLUMNS)
        self.last_usec = -1
        self.setpoints_sent = 0
        self.last_setpoint_usec = -1
        self.last_answer: list[tuple] = []  # (encoder, args) of each frame, packed afresh if the sample comes again
        self.acks_sent = 0
        self.last_ack_usec = -REALTIME_ACK_USEC
        self.telemetry_received = 0
        self.restarts = 0  # plant restarts seen (telemetry clock went backwards)
        self.refused = {"wrong system id": 0, "non-finite or out-of-range telemetry": 0, "repeated telemetry": 0,
                        "stale telemetry": 0, "unexpected message": 0}
        self.peer_lost = False  # the failsafe fired: a clock going backwards now means a restart
        self.estimator = Estimator(scenario.estimator)
        self.origin = tuple(scenario.sensors["origin"])
        self.fixes: list = []  # GNSS fixes of the datagram being read, fused at its HIL_SENSOR
        self.receiver: GnssFix | None = None  # the last HIL_GPS read: its fix type for GPS_RAW_INT
        self.estimate_failsafes = 0  # times the estimate went unhealthy and the boat was stopped
        self.estimate_ok = True

    def handle(self, datagram: bytes) -> list[bytes]:
        out: list[bytes] = []
        for m in self.codec.decode(datagram):
            if m.get_srcSystem() != self.system_id:
                self.refused["wrong system id"] += 1
                continue
            mid = m.get_msgId()
            if mid == MSG_ODOMETRY:
                out.extend(self._on_telemetry(m))
            elif mid == MSG_GNSS:
                fix = read_gnss(m, self.origin)
                if fix is None:
                    self.refused["non-finite or out-of-range telemetry"] += 1
                else:
                    self.fixes.append(fix)
                    self.receiver = fix
            elif mid == MSG_SENSORS:
                out.extend(self._on_sensors(m))
            elif mid != MSG_HEARTBEAT:
                self.refused["unexpected message"] += 1
        return out

    def _on_telemetry(self, m) -> list[bytes]:
        tel = read_telemetry(m)
        if tel is None:
            self.refused["non-finite or out-of-range telemetry"] += 1
            return []
        return self._on_sample(tel.time_usec, lambda t: (tel.state, _EXACT))

    def _on_sensors(self, m) -> list[bytes]:
        sample = read_sensors(m)
        fixes, self.fixes = self.fixes, []
        if sample is None:
            self.refused["non-finite or out-of-range telemetry"] += 1
            return []

        def estimate(t):
            est = self.estimator
            est.sample(t, None if sample.gyro is None else (sample.gyro, *sample.accel), sample.compass,
                       ((f.time_usec * 1e-6, f.valid, f.x, f.y, f.vn, f.ve, f.heading) for f in fixes))
            if not self._estimate_health(est.healthy):
                return None
            P = est.P
            return est.state, (math.sqrt(P[0, 0]), math.sqrt(P[1, 1]), math.sqrt(P[2, 2]))
        return self._on_sample(sample.time_usec, estimate)

    def _estimate_health(self, healthy: bool) -> bool:
        """Say when the estimate goes bad or comes back; True while it is good."""
        if healthy != self.estimate_ok and self.estimator.ready:
            self.estimate_ok = healthy
            if healthy:
                self.vehicle.notices.append((mavlink.MAV_SEVERITY_NOTICE, "Estimate healthy: control resumed"))
            else:
                self.estimate_failsafes += 1
                self.vehicle.notices.append((mavlink.MAV_SEVERITY_CRITICAL, "ESTIMATE FAILSAFE: commanding zero"))
        return healthy

    def _on_sample(self, tel_usec: int, measure) -> list[bytes]:
        """One telemetry sample at `tel_usec`; `measure(t)` gives (state, standard deviations
        of x, y, psi), or None while the estimate is not good enough to steer by."""
        if tel_usec == self.last_usec:  # a resend (our answer was lost): answer the same again
            self.refused["repeated telemetry"] += 1
            return [encode(*args) for encode, args in self.last_answer]  # new seq and signature: not a replay
        if tel_usec < self.last_usec:
            if not self.peer_lost and self.last_usec - tel_usec <= REORDER_WINDOW_USEC:
                self.refused["stale telemetry"] += 1  # a late or duplicated copy of an older sample
                return []
            self.restarts += 1  # the plant restarted: start the reference and the controller afresh
            self.vehicle.restart()
            self.autopilot = build_autopilot(self.scenario, self.variant, self.vehicle.reference, self.parameters)
            self.estimator = Estimator(self.scenario.estimator)
            self.estimate_ok = True
        self.last_usec = tel_usec
        self.peer_lost = False
        self.telemetry_received += 1
        ap = self.autopilot
        t = tel_usec * 1e-6
        measured = measure(t)
        if measured is None:  # no estimate yet, or a bad one: stop the boat
            return self._idle(tel_usec)
        state, sd = measured
        vehicle = self.vehicle
        vehicle.observe(t, state, self._applied(ap.held))
        if not vehicle.active:
            return self._idle(tel_usec)
        self.zeroed = False
        if ap.controller.reference is not vehicle.reference:
            ap.controller.reference = vehicle.reference
        command = ap.step(t, state)
        s = ap.controller.signals
        self.log.add((t, *ap.omega, *ap.held, ap.fired_u, ap.fired_r,
                      *(s.get(k, math.nan) for k in SIGNALS), *state, *sd, vehicle.mode,
                      float(vehicle.reference is vehicle.scenario_reference)))
        out = []
        if command is not None:
            out.append((self.codec.setpoint, (tel_usec, command[0], command[1],
                                              self.scale_u, self.scale_r, self.lockstep)))
            self.setpoints_sent += 1
            self.last_setpoint_usec = tel_usec
        return self._answer(tel_usec, out)

    def _law_gain(self, distance: float) -> float | None:
        """The backstepping law's position gain c(|z_e|) (eq. 12) at ``distance``, with its present gains."""
        return position_gain(self.autopilot.controller.arrays.constants, distance * distance)

    def _applied(self, held: tuple[float, float]) -> tuple[float, float]:
        """What the thrusters delivered since the last sample, as a fraction (-1..1) of the
        actuator bound on that side (the battery's load)."""
        return tuple(max(-1.0, min(1.0, h / (hi if h > 0 else -lo)))
                     for h, (lo, hi) in zip(held, (self.scenario.bounds_u, self.scenario.bounds_r)))

    def _idle(self, time_usec: int) -> list[bytes]:
        """Disarmed or MANUAL: one zero set-point, then nothing but acknowledgements."""
        out = []
        if not self.zeroed:
            out.append((self.codec.setpoint, (time_usec, 0.0, 0.0, self.scale_u, self.scale_r, self.lockstep)))
            self.setpoints_sent += 1
            self.last_setpoint_usec = time_usec
            self.autopilot.held = (0.0, 0.0)  # what the actuators hold: the triggers compare against it
            self.zeroed = True
        return self._answer(time_usec, out)

    def _answer(self, time_usec: int, out: list[tuple]) -> list[bytes]:
        """Lockstep: acknowledge every sample; real time: one every REALTIME_ACK_USEC of
        telemetry time, to tell the plant the loop is at work."""
        if self.lockstep or not 0 <= time_usec - self.last_ack_usec < REALTIME_ACK_USEC:
            out.append((self.codec.step_ack, (time_usec, self.last_setpoint_usec)))
            self.acks_sent += 1
            self.last_ack_usec = time_usec
        self.last_answer = out
        return [encode(*args) for encode, args in out]

    def apply_parameters(self, rebuild_networks: bool) -> None:
        """The parameter table's values take effect from the next control step."""
        g = self.parameters.groups
        self.autopilot.retune(g["gains"], g["rbf"] if rebuild_networks else None, g["trigger"], g["los_pid"],
                              g["actuators"])
        self.vehicle.settings = g["vehicle"]

    def failsafe_setpoint(self) -> bytes:
        """A zero command, newer than anything sent (telemetry lost: stop the boat)."""
        self.last_usec += 1
        self.peer_lost = True
        self.setpoints_sent += 1
        self.last_setpoint_usec = self.last_usec
        return self.codec.setpoint(self.last_usec, 0.0, 0.0, self.scale_u, self.scale_r, self.lockstep)

    def counts(self) -> dict:
        ap = self.autopilot
        return {"telemetry_received": self.telemetry_received, "setpoints_sent": self.setpoints_sent,
                "acks_sent": self.acks_sent, "events_u": ap.events_u, "events_r": ap.events_r,
                "restarts": self.restarts, "refused": dict(self.refused),
                "rejected": dict(self.codec.rejected),
                "estimator": {**self.estimator.counts, "failsafes": self.estimate_failsafes}}
