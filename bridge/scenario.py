"""Scenarios: one TOML file says what boat, what actuators, what sea, what path, what gains.

`load(path_or_name)` validates every key (see docs/scenarios.md) and the rules across
keys (timing, what the telemetry can carry) and returns a frozen `Scenario`; any mistake
raises `bridge.config.ConfigError` naming the file and the key, so nothing runs on a bad
file. A duration or settling time given on the command line meets the same limits
(`with_duration`, `check_settling`). Packaged scenarios live in `bridge/scenarios/`.
"""
from __future__ import annotations

import dataclasses
import inspect
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from autopilot.params import (ActuatorModelParams, BacksteppingGains, EstimatorParams, LosPidParams, RbfParams,
                              TriggerParams)
from autopilot.reference import REFERENCES
from autopilot.variants import VARIANTS
from bridge.config import ConfigError, Field, build, check_value, load_toml, read_table
from bridge.link.wire import TELEMETRY_LIMITS
from plant_sim.coefficients import COEFFICIENT_SETS, Coefficients
from plant_sim.sensors import every
from plant_sim.thrusters import ThrusterParams

PACKAGED = Path(__file__).with_name("scenarios")
DT_MIN = 1e-5  # s: ten ticks of the wire's microsecond clock (bridge.link.wire.usec), so that
# consecutive samples keep distinct time stamps however the simulated time rounds


@dataclass(frozen=True)
class LinkParams:
    """Liveness and timing of the plant-autopilot link (wall-clock seconds)."""

    watchdog_timeout: float = field(default=1.0, metadata={
        "unit": "s", "min": 0.0, "min_exclusive": True, "max": 60.0,
        "doc": "plant: no valid set-point, acknowledgement or heartbeat from the autopilot for this long zeroes the actuators"})
    telemetry_timeout: float = field(default=0.5, metadata={
        "unit": "s", "min": 0.0, "min_exclusive": True, "max": 60.0,
        "doc": "autopilot: no telemetry for this long enters the failsafe (zero command)"})
    heartbeat_rate: float = field(default=4.0, metadata={
        "unit": "Hz", "min": 0.0, "min_exclusive": True, "max": 100.0,
        "doc": "rate of HEARTBEAT on the plant link from each end (real-time clock only)"})


@dataclass(frozen=True)
class Scenario:
    name: str
    file: str
    description: str
    duration: float  # s
    dt: float  # s, physics step
    sensor_every: int  # telemetry (and control) every this many physics steps
    settle_time: float  # s, metrics over t >= settle_time
    model: str
    coefficients: Coefficients
    initial_state: tuple[float, ...]
    current: tuple[float, float] | None  # (speed m/s, direction rad) or None
    bounds_u: tuple[float, float]  # (tau_minus, tau_plus) N
    bounds_r: tuple[float, float]  # (tau_minus, tau_plus) N·m
    sinusoids: tuple[tuple[str, float, float, float], ...]  # (channel, amplitude, omega, phase)
    random: dict[str, Any] | None  # seeded random multisine or None
    reference: dict[str, Any]  # {"kind": ..., **params}
    gains: BacksteppingGains
    rbf: RbfParams
    trigger: TriggerParams
    los_pid: LosPidParams
    link: LinkParams
    sensors: dict[str, Any] = field(default_factory=lambda: {"mode": "truth"})  # [sensors], plain data
    thrusters: tuple[ThrusterParams, ThrusterParams] | None = None  # (surge, yaw) or None: instant
    estimator: EstimatorParams = field(default_factory=EstimatorParams)
    controller: str = "paper"  # the variant `msv-hil run` flies by default
    actuator_model: ActuatorModelParams = field(default_factory=ActuatorModelParams)  # the -aw variants' belief

    @property
    def sensing(self) -> bool:
        """True: the plant sends what sensors measure and the autopilot estimates its state;
        False: ground truth (ODOMETRY)."""
        return self.sensors["mode"] == "sensors"

    @property
    def sensor_period(self) -> float:
        return self.dt * self.sensor_every

    @property
    def samples(self) -> int:
        """Number of telemetry/control samples in the run."""
        return int(round(self.duration / self.sensor_period))

    def with_duration(self, duration: float, settle_time: float | None = None,
                      source: str = "command line") -> Scenario:
        """This scenario cut to `duration` s (and its metrics taken from `settle_time` if
        given), within the file's own limits: ConfigError naming --duration or --settle-time.
        (Whether the metrics still have samples after settling is `check_settling`'s.)"""
        sc = dataclasses.replace(self, duration=check_value(_field("duration"), duration, source, "--duration"))
        if settle_time is not None:
            sc = dataclasses.replace(sc, settle_time=check_value(_field("settle_time"), settle_time, source,
                                                                 "--settle-time"))
        _check_sampling(sc, source, "--duration")
        _check_reference(sc, source, "--duration")
        return sc

    def check_settling(self, source: str, key: str) -> None:
        """ConfigError unless at least one sample comes at or after settle_time (the metrics' span)."""
        if self.duration < self.settle_time + self.sensor_period:
            raise ConfigError(source, key, f"duration {self.duration:g} s must exceed settle_time "
                              f"{self.settle_time:g} s by at least one sample ({self.sensor_period:g} s): "
                              "metrics are taken over t >= settle_time")


def _check_sampling(sc: Scenario, file, duration_key: str) -> None:
    """The rules of timing across keys: a sample period the link's timeouts can wait for, and
    at least one sample."""
    period = sc.sensor_period
    for name, timeout in (("telemetry_timeout", sc.link.telemetry_timeout),
                          ("watchdog_timeout", sc.link.watchdog_timeout)):
        if not period < timeout:
            raise ConfigError(file, "scenario.sensor_every", f"dt x sensor_every = {period:g} s must be below "
                              f"link.{name} ({timeout:g} s): the link would time out between samples")
    if sc.duration < period:
        raise ConfigError(file, duration_key, f"{sc.duration:g} s holds no sample: expected at least "
                          f"dt x sensor_every = {period:g} s")


_STATE_NAMES = ("x", "y", "psi", "u", "v", "r")
_STATE_UNITS = ("m", "m", "rad", "m/s", "m/s", "rad/s")


def _check_initial_state(state: tuple[float, ...], file) -> None:
    for i, (value, limit) in enumerate(zip(state, TELEMETRY_LIMITS)):
        if abs(value) > limit:
            raise ConfigError(file, f"plant.initial_state[{i}]", f"{value!r} is out of range: expected "
                              f"|{_STATE_NAMES[i]}| <= {limit:g} {_STATE_UNITS[i]} (what the telemetry carries)")


_SCENARIO = [
    Field("name", str, doc="scenario name"),
    Field("description", str, "", doc="one line for `msv-hil scenarios`"),
    Field("duration", float, min=0.0, min_exclusive=True, max=1e6, unit="s", doc="simulated time"),
    Field("dt", float, 0.01, min=DT_MIN, max=0.1, unit="s",
          doc="physics (RK4) step; at least 10 ticks of the wire's microsecond clock"),
    Field("sensor_every", int, 1, min=1, max=1000, doc="telemetry and control every this many physics steps"),
    Field("settle_time", float, 60.0, min=0.0, unit="s", doc="metrics are taken over t >= settle_time"),
    Field("controller", str, "paper", choices=VARIANTS,
          doc="the variant `msv-hil run` flies unless --controller names one"),
]
_PLANT = [
    Field("model", str, "fossen", choices=("fossen", "paper-eq7"), doc="full 3-DOF Fossen model or the paper's eq. (7)"),
    Field("coefficients", str, "B", choices=tuple(COEFFICIENT_SETS), doc="CyberShip II damping set"),
    Field("initial_state", list, [0.0] * 6, length=6, unit="m, m, rad, m/s, m/s, rad/s", doc="x, y, psi, u, v, r at t = 0"),
]
_CURRENT = [
    Field("speed", float, 0.0, min=0.0, max=2.0, unit="m/s", doc="constant current speed (NED)"),
    Field("direction", float, 0.0, min=-2 * math.pi, max=2 * math.pi, unit="rad", doc="direction the current flows towards, from North"),
]
_ACTUATORS = [
    Field("tau_u_minus", float, min=-1e5, max=0.0, max_exclusive=True, unit="N", doc="lower surge force bound (< 0)"),
    Field("tau_u_plus", float, min=0.0, min_exclusive=True, max=1e5, unit="N", doc="upper surge force bound (> 0)"),
    Field("tau_r_minus", float, min=-1e5, max=0.0, max_exclusive=True, unit="N·m", doc="lower yaw moment bound (< 0)"),
    Field("tau_r_plus", float, min=0.0, min_exclusive=True, max=1e5, unit="N·m", doc="upper yaw moment bound (> 0)"),
]
_SINUSOID = [
    Field("channel", str, choices=("u", "v", "r"), doc="surge force, sway force or yaw moment"),
    Field("amplitude", float, min=0.0, max=1e4, unit="N or N·m", doc="amplitude"),
    Field("omega", float, min=0.0, max=100.0, unit="rad/s", doc="angular frequency"),
    Field("phase", float, 0.0, min=-10.0, max=10.0, unit="rad", doc="phase"),
]
_RANDOM = [
    Field("seed", int, 0, min=0, max=2**32 - 1, doc="seed of the random-phase multisine"),
    Field("amplitude", list, [0.0, 0.0, 0.0], length=3, min=0.0, unit="N, N, N·m", doc="bound per channel (u, v, r)"),
    Field("band", list, [0.05, 1.0], length=2, min=0.0, unit="rad/s", doc="frequency band (w_min, w_max)"),
    Field("components", int, 8, min=1, max=200, doc="number of sinusoids"),
]
_SENSORS = [
    Field("mode", str, "truth", choices=("truth", "sensors"),
          doc="truth: the exact state as ODOMETRY; sensors: GNSS, heading and gyro as HIL_GPS and HIL_SENSOR"),
    Field("seed", int, 0, min=0, max=2**32 - 1, doc="seed of every sensor's noise"),
    Field("origin", list, [63.4515, 10.3835], length=2, unit="deg", doc="latitude, longitude of the local origin"),
]
GNSS_GRADES = {  # defaults by receiver grade (docs/plant.md, "Sensors", has the sources)
    "rtk": {"position_std": 0.0085, "drift_std": 0.0},
    "standard": {"position_std": 0.4, "drift_std": 1.2},
}
_GNSS = [
    Field("grade", str, "rtk", choices=tuple(GNSS_GRADES), doc="receiver grade: the fix type sent and the "
          "default position noise"),
    Field("rate", float, 10.0, min=1.0, max=20.0, unit="Hz", doc="navigation rate (the sample rate over an integer)"),
    Field("latency", float, 0.11, min=0.0, max=1.0, unit="s", doc="delay from the time a fix is valid to its delivery"),
    Field("position_std", float, None, min=0.0, max=100.0, unit="m",
          doc="white position noise per horizontal axis (1 sigma; default: the grade's)"),
    Field("drift_std", float, None, min=0.0, max=100.0, unit="m",
          doc="slow (Gauss-Markov) position error per axis (1 sigma; default: the grade's)"),
    Field("drift_time", float, 60.0, min=0.0, min_exclusive=True, max=1e4, unit="s", doc="its correlation time"),
    Field("velocity_std", float, 0.05, min=0.0, max=10.0, unit="m/s", doc="velocity noise per axis (1 sigma)"),
    Field("outage_starts", list, [], min=0.0, unit="s", doc="times at which a GNSS outage begins"),
    Field("outage_duration", float, 0.0, min=0.0, max=1e6, unit="s", doc="length of each outage"),
]
_HEADING = [
    Field("source", str, "gnss", choices=("gnss", "compass"),
          doc="gnss: dual-antenna heading with each fix (HIL_GPS yaw); compass: magnetometer in HIL_SENSOR"),
    Field("rate", float, 10.0, min=0.1, max=200.0, unit="Hz", doc="compass rate (gnss: the GNSS rate)"),
    Field("std", float, 0.005, min=0.0, max=1.0, unit="rad", doc="heading noise (1 sigma)"),
    Field("bias", float, 0.0, min=-1.0, max=1.0, unit="rad", doc="constant heading error"),
]
_IMU = [
    Field("rate", float, 100.0, min=1.0, max=1000.0, unit="Hz", doc="output rate (the sample rate over an integer)"),
    Field("noise_density", float, 1.4e-4, min=0.0, max=1.0, unit="rad/s/sqrt(Hz)", doc="gyro rate noise density"),
    Field("bias0", float, 0.002, min=-1.0, max=1.0, unit="rad/s", doc="gyro bias at start"),
    Field("bias_walk", float, 4e-6, min=0.0, max=1.0, unit="rad/s^2/sqrt(Hz)", doc="gyro bias random walk density"),
    Field("accel_noise_density", float, 6.2e-4, min=0.0, max=10.0, unit="m/s^2/sqrt(Hz)",
          doc="accelerometer noise density"),
    Field("accel_bias0", list, [0.002, -0.001], length=2, min=-1.0, max=1.0, unit="m/s^2",
          doc="accelerometer bias at start (x, y)"),
    Field("accel_bias_walk", float, 1e-5, min=0.0, max=1.0, unit="m/s^3/sqrt(Hz)",
          doc="accelerometer bias random walk density"),
]
_THRUSTER = [
    Field("time_constant", float, 0.0, min=0.0, max=10.0, unit="s", doc="first-order lag, ahead (0: none)"),
    Field("time_constant_reverse", float, None, min=0.0, max=10.0, unit="s",
          doc="first-order lag while the output is astern (default: as ahead)"),
    Field("rate", float, 0.0, min=0.0, max=1e6, unit="N/s or N·m/s", doc="rate limit, ahead (0: none)"),
    Field("rate_reverse", float, None, min=0.0, max=1e6, unit="N/s or N·m/s",
          doc="rate limit while astern (default: as ahead)"),
    Field("deadband", float, 0.0, min=0.0, max=1e4, unit="N or N·m", doc="|command| below this gives no thrust"),
    Field("resolution", float, 0.0, min=0.0, max=1e4, unit="N or N·m", doc="command quantisation step (0: none)"),
    Field("full_scale", float, 2.0, min=0.0, max=100.0, doc="commands clipped to this times the actuator bounds "
          "(an ESC's pulse-width range; 0: no clip)"),
]
_OVERRIDE_POSITIVE = {"m", "I_z"}


def _field(name: str) -> Field:
    return next(f for f in _SCENARIO if f.name == name)


def _coefficients(doc: dict, file, base: str) -> Coefficients:
    coeffs = COEFFICIENT_SETS[base]
    overrides = doc.get("overrides", {})
    if not isinstance(overrides, dict):
        raise ConfigError(file, "plant.overrides", "expected a table of coefficient = value")
    names = [f.name for f in dataclasses.fields(Coefficients) if f.name not in ("name", "source")]
    fields = [Field(n, float, getattr(coeffs, n), min=0.0 if n in _OVERRIDE_POSITIVE else -1e6,
                    min_exclusive=n in _OVERRIDE_POSITIVE, max=1e6) for n in names]
    values = read_table(overrides, fields, file, "plant.overrides")
    if not overrides:
        return coeffs
    try:
        return dataclasses.replace(coeffs, name=f"{coeffs.name} (overridden: {', '.join(sorted(overrides))})", **values)
    except ValueError as exc:  # a rule across coefficients (e.g. symmetric added mass)
        raise ConfigError(file, "plant.overrides", str(exc)) from None


# a reference parameter the telemetry could not carry: lengths and coordinates within the
# position limit, speeds within the velocity limit (TELEMETRY_LIMITS); the path over the
# whole run is checked as well (`_check_reference`)
_REFERENCE_BOUNDS = {"speed": (TELEMETRY_LIMITS[3], "m/s"), **{name: (TELEMETRY_LIMITS[0], "m") for name in
                     ("radius", "size", "amplitude", "wavelength", "center", "start")}}
REFERENCE_CHECKS = 101  # points of the run at which the reference must be one the telemetry carries


def _reference(table: Any, file) -> dict[str, Any]:
    if not isinstance(table, dict) or "kind" not in table:
        raise ConfigError(file, "reference.kind", f"missing value: expected one of {', '.join(map(repr, REFERENCES))}")
    kind = check_value(Field("kind", str, choices=tuple(REFERENCES)), table["kind"], file, "reference.kind")
    sig = inspect.signature(REFERENCES[kind])
    fields = []
    for p in sig.parameters.values():
        default = p.default
        limit, unit = _REFERENCE_BOUNDS.get(p.name, (None, ""))
        bounds = {} if limit is None else {"min": -limit, "max": limit, "unit": unit}
        if isinstance(default, tuple):
            fields.append(Field(p.name, list, list(default), length=len(default), **bounds))
        elif default is inspect.Parameter.empty:
            fields.append(Field(p.name, float, **bounds))
        else:
            fields.append(Field(p.name, float, float(default), **bounds))
    params = read_table({k: v for k, v in table.items() if k != "kind"}, fields, file, "reference")
    params = {k: tuple(v) if isinstance(v, list) else v for k, v in params.items()}
    try:
        REFERENCES[kind](**params)
    except ValueError as exc:
        raise ConfigError(file, "reference", str(exc)) from None
    return {"kind": kind, **params}


_SECTIONS = {"scenario", "plant", "actuators", "disturbance", "reference", "controller", "rbf",
             "trigger", "los_pid", "link", "sensors", "thrusters", "estimator", "autopilot"}


def _autopilot(doc: Any, file) -> ActuatorModelParams:
    """`[autopilot]`: what the autopilot believes of the boat, today only `[autopilot.actuators]`."""
    head, subs = _subtables(doc, file, "autopilot", ("actuators",))
    if head:
        raise ConfigError(file, f"autopilot.{next(iter(head))}", "unknown key; allowed tables: actuators")
    return build(ActuatorModelParams, subs.get("actuators"), file, "autopilot.actuators")


def _subtables(doc: Any, file, section: str, names: tuple[str, ...]) -> tuple[dict, dict[str, Any]]:
    """`[section]` split into its keys and its sub-tables `[section.name]` (only `names`)."""
    if not isinstance(doc, dict):
        raise ConfigError(file, section, "expected a table")
    subs = {k: v for k, v in doc.items() if isinstance(v, dict)}
    for k in subs:
        if k not in names:
            raise ConfigError(file, f"{section}.{k}", f"unknown table; allowed: {', '.join(names)}")
    return {k: v for k, v in doc.items() if k not in subs}, subs


def _sensors(doc: Any, file, sample_period: float) -> dict[str, Any]:
    head, subs = _subtables(doc, file, "sensors", ("gnss", "heading", "imu"))
    out = read_table(head, _SENSORS, file, "sensors")
    gnss = read_table(subs.get("gnss", {}), _GNSS, file, "sensors.gnss")
    for key, value in GNSS_GRADES[gnss["grade"]].items():
        if gnss[key] is None:
            gnss[key] = value
    if gnss["outage_starts"] and gnss["outage_duration"] <= 0:
        raise ConfigError(file, "sensors.gnss.outage_duration", "must be > 0 s when outage_starts are given")
    out["gnss"] = gnss
    out["heading"] = read_table(subs.get("heading", {}), _HEADING, file, "sensors.heading")
    out["imu"] = read_table(subs.get("imu", {}), _IMU, file, "sensors.imu")
    rated = [("gnss", out["gnss"]), ("imu", out["imu"])] if out["mode"] == "sensors" else []
    if rated and out["heading"]["source"] == "compass":
        rated.append(("heading", out["heading"]))
    for name, table in rated:  # only a scenario that uses its sensors must have rates that fit its samples
        try:
            every(table["rate"], sample_period, "")
        except ValueError as exc:
            raise ConfigError(file, f"sensors.{name}.rate", str(exc)) from None
    return out


def _thrusters(doc: Any, file) -> tuple[ThrusterParams, ThrusterParams]:
    head, subs = _subtables(doc, file, "thrusters", ("surge", "yaw"))
    if head:
        raise ConfigError(file, f"thrusters.{next(iter(head))}", "unknown key; allowed tables: surge, yaw")
    out = []
    for channel in ("surge", "yaw"):
        t = read_table(subs.get(channel, {}), _THRUSTER, file, f"thrusters.{channel}")
        for key in ("time_constant", "rate"):
            if t[f"{key}_reverse"] is None:
                t[f"{key}_reverse"] = t[key]
        out.append(ThrusterParams(**t))
    return out[0], out[1]


def resolve(name_or_path: str | Path) -> Path:
    """A packaged scenario name ('paper') or a path to a TOML file."""
    p = Path(name_or_path)
    if p.suffix == ".toml" or p.exists():
        return p
    packaged = PACKAGED / f"{name_or_path}.toml"
    if packaged.exists():
        return packaged
    raise ConfigError(name_or_path, "(file)", f"no such scenario; packaged: {', '.join(packaged_names())}")


def packaged_names() -> list[str]:
    return sorted(p.stem for p in PACKAGED.glob("*.toml"))


def load(name_or_path: str | Path) -> Scenario:
    path = resolve(name_or_path)
    return from_document(load_toml(path), str(path))


def from_document(doc: dict[str, Any], file: str) -> Scenario:
    """A scenario from its parsed TOML document (`load` reads the file; a campaign builds
    documents); every key validated, errors naming ``file`` and the key."""
    for section in doc:
        if section not in _SECTIONS:
            raise ConfigError(file, section, f"unknown section; allowed: {', '.join(sorted(_SECTIONS))}")
    head = read_table(doc.get("scenario", {}), _SCENARIO, file, "scenario")
    plant_doc = dict(doc.get("plant", {}))
    current_doc = plant_doc.pop("current", None)
    overrides_doc = plant_doc.pop("overrides", None)
    plant = read_table(plant_doc, _PLANT, file, "plant")
    coeffs = _coefficients({"overrides": overrides_doc or {}}, file, plant["coefficients"])
    current = None
    if current_doc is not None:
        c = read_table(current_doc, _CURRENT, file, "plant.current")
        current = (c["speed"], c["direction"]) if c["speed"] > 0 else None
    act = read_table(doc.get("actuators", {}), _ACTUATORS, file, "actuators")
    dist = doc.get("disturbance", {})
    if not isinstance(dist, dict):
        raise ConfigError(file, "disturbance", "expected a table")
    for key in dist:
        if key not in ("sinusoid", "random"):
            raise ConfigError(file, f"disturbance.{key}", "unknown key; allowed: random, sinusoid")
    sinus_list = dist.get("sinusoid", [])
    if not isinstance(sinus_list, list):
        raise ConfigError(file, "disturbance.sinusoid", "expected an array of tables [[disturbance.sinusoid]]")
    sinusoids = []
    for i, s in enumerate(sinus_list):
        v = read_table(s, _SINUSOID, file, f"disturbance.sinusoid[{i}]")
        sinusoids.append((v["channel"], v["amplitude"], v["omega"], v["phase"]))
    random = None
    if "random" in dist:
        random = read_table(dist["random"], _RANDOM, file, "disturbance.random")
        if random["band"][0] >= random["band"][1]:
            raise ConfigError(file, "disturbance.random.band", "expected w_min < w_max")
    _check_initial_state(plant["initial_state"], file)
    sc = Scenario(
        name=head["name"], file=file, description=head["description"],
        duration=head["duration"], dt=head["dt"], sensor_every=head["sensor_every"],
        settle_time=head["settle_time"], model=plant["model"], coefficients=coeffs,
        initial_state=tuple(plant["initial_state"]), current=current,
        bounds_u=(act["tau_u_minus"], act["tau_u_plus"]), bounds_r=(act["tau_r_minus"], act["tau_r_plus"]),
        sinusoids=tuple(sinusoids), random=random,
        reference=_reference(doc.get("reference"), file),
        gains=build(BacksteppingGains, doc.get("controller"), file, "controller"),
        rbf=build(RbfParams, doc.get("rbf"), file, "rbf"),
        trigger=build(TriggerParams, doc.get("trigger"), file, "trigger"),
        los_pid=build(LosPidParams, doc.get("los_pid"), file, "los_pid"),
        link=build(LinkParams, doc.get("link"), file, "link"),
        sensors=_sensors(doc.get("sensors", {}), file, head["dt"] * head["sensor_every"]),
        thrusters=_thrusters(doc["thrusters"], file) if "thrusters" in doc else None,
        estimator=build(EstimatorParams, doc.get("estimator"), file, "estimator"),
        actuator_model=_autopilot(doc.get("autopilot", {}), file),
        controller=head["controller"],
    )
    _check_sampling(sc, file, "scenario.duration")
    sc.check_settling(file, "scenario.settle_time")
    _check_reference(sc, file)
    return sc


def _check_reference(sc: Scenario, file, key: str = "reference") -> None:
    """The reference's position and velocity stay ones the telemetry carries over the whole
    run (checked at REFERENCE_CHECKS points): else the boat could only be refused as it followed."""
    from autopilot.reference import reference_from
    ref = reference_from(sc.reference)
    l_pos, l_vel = TELEMETRY_LIMITS[0], TELEMETRY_LIMITS[3]
    n = REFERENCE_CHECKS - 1
    for i in range(n + 1):
        x, y, xd, yd = ref.interpreted(sc.duration * i / n)[:4]
        if abs(x) <= l_pos and abs(y) <= l_pos and abs(xd) <= l_vel and abs(yd) <= l_vel:
            continue  # NaN fails too
        t = sc.duration * i / n
        for what, value, limit, unit in (("x", x, l_pos, "m"), ("y", y, l_pos, "m"),
                                         ("North speed", xd, l_vel, "m/s"), ("East speed", yd, l_vel, "m/s")):
            if not abs(value) <= limit:
                raise ConfigError(file, key, f"the reference's {what} reaches {value:.4g} {unit} at t = {t:g} s, "
                                  f"beyond the +-{limit:g} {unit} the telemetry carries; the run is {sc.duration:g} s")


def schema() -> list[tuple[str, list[Field]]]:
    """Every section and key a scenario may hold (the reference table depends on its kind)."""
    from bridge.config import fields_of
    return [("scenario", _SCENARIO), ("plant", _PLANT), ("plant.current", _CURRENT), ("actuators", _ACTUATORS),
            ("[disturbance.sinusoid]", _SINUSOID), ("disturbance.random", _RANDOM),
            ("controller", fields_of(BacksteppingGains)), ("rbf", fields_of(RbfParams)),
            ("trigger", fields_of(TriggerParams)), ("los_pid", fields_of(LosPidParams)),
            ("link", fields_of(LinkParams)), ("sensors", _SENSORS), ("sensors.gnss", _GNSS),
            ("sensors.heading", _HEADING), ("sensors.imu", _IMU), ("thrusters.surge", _THRUSTER),
            ("thrusters.yaw", _THRUSTER), ("estimator", fields_of(EstimatorParams)),
            ("autopilot.actuators", fields_of(ActuatorModelParams))]


def _default(f: Field) -> str:
    from bridge.config import REQUIRED
    if f.default is REQUIRED:
        return "required"
    if f.default is None:
        return "see meaning"
    if isinstance(f.default, str):
        return f'"{f.default}"'
    if isinstance(f.default, bool):
        return str(f.default).lower()
    if isinstance(f.default, list):
        if not f.default:
            return "[]"
        return "[" + ", ".join(f"{v:g}" for v in f.default) + "]"
    return f"{f.default:g}"


def markdown() -> str:
    """docs/scenarios.md, generated from the schema so that it cannot drift from the code."""
    lines = ["# Writing a scenario", "",
             "A scenario is one TOML file. `msv-hil run FILE.toml --out DIR` runs it; `msv-hil scenarios` lists",
             "the packaged ones (`bridge/scenarios/`). Every key below is checked when the file loads: an unknown",
             "key, a missing required value, a wrong type or a value out of range stops the run before anything",
             "starts, with a message that names the file, the key and what is allowed (exit status 2).",
             "", "The file is UTF-8 TOML of at most 1 MiB. Rules across keys: dt x sensor_every (the sample",
             "period) must be below `link.telemetry_timeout` and `link.watchdog_timeout`; `duration` must",
             "exceed `settle_time` by at least one sample; each `initial_state` value must be one the",
             "telemetry carries (" + ", ".join(f"|{n}| <= {lim:.4g} {u}" for n, lim, u in
                                             zip(_STATE_NAMES, TELEMETRY_LIMITS, _STATE_UNITS)) + ").",
             "`msv-hil run --duration` and `--settle-time` meet the same limits.",
             "", "This page is generated from the code (`python -m bridge.scenario > docs/scenarios.md`);",
             "a test keeps it in step.", "",
             "Units: SI throughout; angles in rad; NED axes (x North, y East, heading from North).", ""]
    for section, fields in schema():
        title = f"[{section}]" if not section.startswith("[") else f"[{section}] (repeat for each sinusoid)"
        lines += [f"## `{title}`", "", "| key | default | allowed | unit | meaning |", "|---|---|---|---|---|"]
        for f in fields:
            allowed = f.allowed().replace("|", "\\|")
            lines.append(f"| `{f.name}` | {_default(f)} | {allowed} | {f.unit.replace('|', '/')} | "
                         f"{f.doc.replace('|', '/')} |")
        lines.append("")
    lines += ["## `[reference]`", "",
              "`kind` picks the trajectory; the other keys are its parameters (numbers; pairs as `[x, y]`).",
              f"What the telemetry carries bounds them: `speed` within +-{TELEMETRY_LIMITS[3]:g} m/s; `radius`, `size`,",
              f"`amplitude`, `wavelength` and each coordinate of `center` and `start` within +-{TELEMETRY_LIMITS[0]:g} m;",
              f"and the path itself, checked at {REFERENCE_CHECKS} points of the run, keeps |x|, |y| <= {TELEMETRY_LIMITS[0]:g} m",
              f"and each speed component within +-{TELEMETRY_LIMITS[3]:g} m/s (else the boat following it would be refused).", "",
              "| kind | keys (default) |", "|---|---|"]
    for kind, cls in REFERENCES.items():
        params = []
        for p in inspect.signature(cls).parameters.values():
            d = p.default
            params.append(f"`{p.name}`" + ("" if d is inspect.Parameter.empty else f" ({d})"))
        doc = (cls.__doc__ or "").strip().splitlines()[0]
        lines.append(f"| `{kind}` | {', '.join(params)}. {doc} |")
    lines += ["", "## `[plant.overrides]`", "",
              "Any CyberShip II coefficient (see docs/plant.md) may be overridden by name, e.g. `m = 24.5`;",
              "`m` and `I_z` must be > 0. The result records the coefficient set as overridden.", ""]
    return "\n".join(lines)


if __name__ == "__main__":
    print(markdown(), end="")
