"""The launcher: run a scenario across a real MAVLink UDP link, plant and autopilot as
separate processes on 127.0.0.1 with free ports, and gather what they recorded.

Every process it starts is stopped by it, by process id, on success, on failure and on
a stop signal (`Children`); each child also dies with it however it ends, kill -9
included (`bridge.stopping.die_with_launcher`). Children run in process groups of
their own: a terminal's Ctrl-C reaches the launcher alone, which then stops them. Each
run's UDP plant links are signed with a fresh random key (`bridge.link.wire.run_key`),
removed when the run ends; so are, whatever the link, the plant's tap and the autopilot's
stream to msv-bridge, which takes only frames signed with it.

With `telemetry` (as `msv-hil run` asks by default) it first starts `msv-bridge` (listening on a free
tcp/127.0.0.1 port, plus the endpoints of `Telemetry.listen` / `connect` and the user's
ZENOH_CONFIG) and one `msv-log` recording to DIR/telemetry (always the loopback default,
connected to the bridge's loopback endpoint, so that a user's configuration cannot make it
collide with the bridge), waits until the bridge knows the logger's subscription, says
where to join (stdout, and DIR/telemetry/join.json), optionally starts `msv-hil view`
on it, and gives every plant `--tap` to the bridge;
after the run it stops the bridge, waits for the logger to see the bridge's final
counters, then stops the logger. `vessels` > 1 runs that many plant/autopilot pairs,
system ids S..S+N-1 (S = `first_system_id`, 1 unless an instance moves it; at most 254),
each vessel but the first recording under DIR/vessel-<system id>; each kind of process of
the fleet is started at once and then awaited.

While the run goes, the launcher looks at every plant, autopilot and fault proxy every
POLL_S: one that ended before its plant finished, or was stopped (SIGSTOP), fails the run
(LaunchError) at once. A bridge or logger that dies costs the telemetry, not the run.
"""
from __future__ import annotations

import dataclasses
import json
import os
import queue
import shlex
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Callable

import numpy as np

from autopilot.gcs_link import DEFAULT_ENDPOINT as DEFAULT_GCS_ENDPOINT
from bridge.link.faultproxy import Faults
from bridge.link.transport import LOOPBACK, free_tcp_ports, free_udp_ports
from bridge.link.wire import run_key
from bridge.record import load
from bridge.results import RunResult
from bridge.scenario import Scenario
from bridge.stopping import LAUNCHER_ENV
from bridge.telemetry.session import CONFIG_ENV, DEFAULT_PREFIX, loopback

START_TIMEOUT_S = 20.0
POLL_S = 0.1  # how often the launcher looks at its children during a run
MAX_VESSELS = 254  # MAVLink system ids 1..254 (255 is a ground station's)
GCS_PORT_STEP = 10  # instance N: ground-station port 14550 + 10 N, system id 1 + N (ArduPilot SITL's -I N)


def instance_ids(instance: int) -> tuple[int, int]:
    """(first system id, ground-station UDP port) of rig `instance` on a host, as ArduPilot's
    sim_vehicle.py -I N --auto-sysid gives them: system id 1 + N, MAVLink out on 14550 + 10 N."""
    return 1 + instance, DEFAULT_GCS_ENDPOINT[1] + GCS_PORT_STEP * instance


class LaunchError(RuntimeError):
    """A child failed; `exit_status` is what `msv-hil` exits with (2: a child refused its input)."""

    def __init__(self, message: str, exit_status: int = 1):
        super().__init__(message)
        self.exit_status = exit_status


class Children:
    """Processes started by the launcher; `stop_all` ends each by its pid (TERM, then KILL)."""

    def __init__(self):
        self.procs: list[subprocess.Popen] = []

    def start(self, args: list[str], drop_env: tuple[str, ...] = (), **kw) -> subprocess.Popen:
        """`python -m args...` in a process group of its own, told to die with this process,
        without the environment variables named in `drop_env`."""
        env = {k: v for k, v in os.environ.items() if k not in drop_env}
        env.update(PYTHONUNBUFFERED="1", **{LAUNCHER_ENV: str(os.getpid())})
        p = subprocess.Popen([sys.executable, "-m", *args], stdout=subprocess.PIPE, text=True, env=env,
                             process_group=0, **kw)
        self.procs.append(p)
        return p

    @staticmethod
    def stop(p: subprocess.Popen, timeout: float = 5.0) -> None:
        """End `p` by its pid: TERM, then KILL if it has not ended after `timeout` s."""
        Children.stop_many([p], timeout)

    @staticmethod
    def stop_many(procs: list[subprocess.Popen], timeout: float = 5.0) -> None:
        """TERM (and CONT, for one that was stopped) to each at once, then KILL to those
        that have not ended after `timeout` s."""
        for p in procs:
            if p.poll() is None:
                _signal(p, signal.SIGTERM)
                _signal(p, signal.SIGCONT)
        deadline = time.monotonic() + timeout
        for p in procs:
            try:
                p.wait(max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                _signal(p, signal.SIGKILL)
                p.wait()

    def stop_all(self) -> None:
        self.stop_many(list(reversed(self.procs)))

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        try:
            self.stop_all()
        except KeyboardInterrupt:  # a stop signal in the middle of stopping: finish (later ones are ignored)
            self.stop_all()
            raise


def _signal(p: subprocess.Popen, sig: int) -> None:
    try:
        os.kill(p.pid, sig)
    except ProcessLookupError:  # ended meanwhile (not yet reaped: a zombie takes signals too)
        pass


def stopped(p: subprocess.Popen) -> bool:
    """Whether `p` is stopped (SIGSTOP, SIGTSTP, a debugger), read from /proc/PID/stat."""
    try:
        state = Path(f"/proc/{p.pid}/stat").read_text().rpartition(")")[2].split()[0]
    except (OSError, IndexError):
        return False
    return state in ("T", "t")


def trouble(p: subprocess.Popen) -> str | None:
    """Why `p` is no longer doing its work (ended, or stopped), or None."""
    status = p.poll()
    if status is not None:
        return ended(status)
    return "was stopped (SIGSTOP)" if stopped(p) else None


def ended(status: int) -> str:
    if status < 0:
        return f"ended with status {status} ({signal.Signals(-status).name})"
    return f"ended with status {status}"


def wait_ready(p: subprocess.Popen, name: str) -> int:
    """The port of the child's `READY <port>` line; LaunchError if it exits first or hangs."""
    return int(ready_words(p, name)[0])


def ready_words(p: subprocess.Popen, name: str) -> list[str]:
    """The words after `READY` in the child's READY line; LaunchError if it exits first or hangs."""
    line = wait_line(p, "READY")
    if line is not None:
        return line.split()[1:]
    try:
        status = p.wait(timeout=1.0)  # its stdout ended: it is exiting
    except subprocess.TimeoutExpired:
        raise LaunchError(f"{name} not ready after {START_TIMEOUT_S:g} s") from None
    raise LaunchError(f"{name} exited before it was ready (status {status})", 2 if status == 2 else 1)


def wait_line(p: subprocess.Popen, prefix: str, timeout: float = START_TIMEOUT_S) -> str | None:
    """The child's next stdout line starting with `prefix`, or None after `timeout` s or at its exit."""
    found: list[str] = []

    def read():
        for line in p.stdout:
            if line.startswith(prefix):
                found.append(line)
                return

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    reader.join(timeout)
    return found[0] if found else None


@dataclasses.dataclass(frozen=True)
class Telemetry:
    """How the run's telemetry is joined: extra zenoh endpoints of the bridge (non-loopback
    ones only when the user names them), the key prefix, and whether to start the live view."""
    listen: tuple[str, ...] = ()
    connect: tuple[str, ...] = ()
    key_prefix: str = DEFAULT_PREFIX
    view: bool = False
    view_port: int = 0
    ros2: bool = False  # msv-log --ros2: a ROS 2 bag beside the MCAP


def run_meta(sc: Scenario, controller: str, clock: str, vessels: int) -> list[str]:
    """msv-log's --meta options: what the MCAP's run record says about this run."""
    seeds = {"seed_disturbance": (sc.random or {}).get("seed"), "seed_sensors": sc.sensors.get("seed")}
    fields = {"scenario": sc.name, "controller": controller, "clock": clock, "vessels": vessels,
              **{k: v for k, v in seeds.items() if v is not None},
              "command": shlex.join(sys.argv)}  # the launching process's command line
    return [a for k, v in fields.items() for a in ("--meta", f"{k}={v}")]


def start_telemetry(kids: Children, out: Path, sc: Scenario, clock: str, tel: Telemetry,
                    vessels: int = 1, first_system_id: int = 1, key: Path | None = None,
                    controller: str = "paper") -> tuple[subprocess.Popen, subprocess.Popen, int]:
    """msv-bridge (publishing the fleet's system ids, and with `key` only frames signed with
    it) and one msv-log on a free loopback endpoint (and the view, if asked); returns the
    bridge, the logger and the bridge's UDP port."""
    endpoint = loopback(free_tcp_ports(1)[0])
    (out / "telemetry").mkdir(parents=True, exist_ok=True)
    prefix = ["--key-prefix", tel.key_prefix]
    extra = [a for e in tel.listen for a in ("--listen", e)] + [a for e in tel.connect for a in ("--connect", e)]
    subscribers = 2 if tel.view else 1  # the logger and the view: each must see every sample from seq 0
    bridge = kids.start(["bridge.telemetry.publisher", "--listen", endpoint, *extra, *prefix, "--await-loggers",
                         str(subscribers), "--system-ids", f"{first_system_id}-{first_system_id + vessels - 1}",
                         *(("--signing-key", str(key)) if key else ()),
                         "--stats", str(out / "telemetry" / "bridge.json")])
    zenoh_line = wait_line(bridge, "ZENOH")
    tap_port = wait_ready(bridge, "msv-bridge")
    logger = kids.start(["bridge.telemetry.logger", "--connect", endpoint, *prefix, "--out", str(out / "telemetry"),
                         "--scenario", sc.file, "--log-time", "sim" if clock == "lockstep" else "wall",
                         *run_meta(sc, controller, clock, vessels), *(("--ros2",) if tel.ros2 else ())],
                        drop_env=(CONFIG_ENV,))
    join = {"endpoints": json.loads(zenoh_line.split(" ", 1)[1]) if zenoh_line else [endpoint],
            "loopback_endpoint": endpoint, "key_prefix": tel.key_prefix, "keys": f"{tel.key_prefix}/**",
            "zenoh_config": os.environ.get(CONFIG_ENV) or None}
    if tel.view:  # its channels advertised before any sample: a client that connects at once gets seq 0
        view = kids.start(["bridge.telemetry.view", "--connect", endpoint, *prefix, "--scenario", sc.file,
                           "--port", str(tel.view_port), "--system-ids", f"{first_system_id}-{first_system_id + vessels - 1}"], drop_env=(CONFIG_ENV,))
        line = wait_line(view, "VIEW")
        if line is None:
            raise LaunchError("msv-hil view did not start", 2 if view.poll() == 2 else 1)
        join["view"] = line.split()[1]
    if wait_line(logger, "READY") is None or wait_line(bridge, "LOGGERS") is None:
        raise LaunchError("msv-bridge did not see the logger" + (" and the view" if tel.view else "") + " subscribe")
    (out / "telemetry" / "join.json").write_text(json.dumps(join, indent=2))
    print(f"msv-hil: telemetry on zenoh {', '.join(join['endpoints'])}, keys {join['keys']}"
          + (f"; live view {join['view']}" if "view" in join else ""), file=sys.stderr, flush=True)
    return bridge, logger, tap_port


def stop_telemetry(kids: Children, bridge: subprocess.Popen, logger: subprocess.Popen, out: Path) -> dict:
    """Stop the bridge, let the logger record its final counters, stop the logger; its summary.
    A bridge or logger that died costs the telemetry, not the run: the summary (if the logger
    lived to write one) then says so under `error`."""
    kids.stop(bridge)
    final = bridge.returncode == 0 and wait_line(logger, "BRIDGE FINAL", 10.0) is not None
    kids.stop(logger)
    if logger.returncode != 0:
        return {"error": f"msv-log ended with status {logger.returncode}"}
    try:
        summary = json.loads((out / "telemetry" / "telemetry-summary.json").read_text())
    except (OSError, ValueError) as exc:
        return {"error": f"msv-log's summary cannot be read: {exc}"}
    if not final:
        summary["error"] = (f"msv-bridge ended with status {bridge.returncode} "
                            "before its final counters reached the logger")
    return summary


def start_link(link: str, faults: Faults | None, kids: Children, stats: Path, ports) -> "LinkPlan":
    """Start (not await) the fault proxy that `link` (udp, tcp or serial, on 127.0.0.1)
    needs, and plan the link options of a plant and of its autopilot (`await_link` completes
    a plan whose ends are only known from the proxy's READY line). `ports`: an iterator of
    free UDP ports, distinct across the fleet."""
    if link == "tcp":  # the autopilot listens, the plant connects
        if faults is not None:
            raise ValueError("the fault proxy sits on the udp or serial link, not on tcp")
        port = free_tcp_ports(1)[0]
        return LinkPlan(["--link", f"tcp:{LOOPBACK}:{port}"], ["--link", f"tcpin:{LOOPBACK}:{port}"])
    if link == "serial":  # two pseudo-terminals, the proxy (and its baud model) between them
        faults = faults or Faults()
        return LinkPlan([], [], _faultproxy(kids, faults, ["--pty"], stats), str(faults.baud or 921600))
    plant_port, autopilot_port = next(ports), next(ports)
    if faults is None:
        return LinkPlan(["--port", str(plant_port), "--autopilot-port", str(autopilot_port)],
                        ["--port", str(autopilot_port), "--plant-port", str(plant_port)])
    plant_side, autopilot_side = next(ports), next(ports)  # where each end sends: the proxy's sides
    proxy = _faultproxy(kids, faults, ["--plant-port", str(plant_port), "--autopilot-port", str(autopilot_port),
                                       "--plant-side-port", str(plant_side),
                                       "--autopilot-side-port", str(autopilot_side)], stats)
    return LinkPlan(["--port", str(plant_port), "--autopilot-port", str(plant_side)],
                    ["--port", str(autopilot_port), "--plant-port", str(autopilot_side)], proxy)


@dataclasses.dataclass
class LinkPlan:
    """The link options of a plant and of its autopilot, and the fault proxy between them if any.
    `serial_baud`: set while the pseudo-terminals are not yet known (the proxy names them)."""

    plant: list[str]
    autopilot: list[str]
    proxy: subprocess.Popen | None = None
    serial_baud: str | None = None


def _faultproxy(kids: Children, faults: Faults, ends: list[str], stats: Path) -> subprocess.Popen:
    return kids.start(["bridge.link.faultproxy", *faults.args(), *ends, "--stats", str(stats)])


def await_link(plan: LinkPlan) -> None:
    """Wait for the plan's fault proxy to be ready; on a serial link its READY line names the
    plant's and the autopilot's pseudo-terminals (a pseudo-terminal takes any rate: the
    proxy's line model is the one that counts)."""
    if plan.proxy is None:
        return
    words = ready_words(plan.proxy, "fault proxy")
    if plan.serial_baud is not None:
        plant_dev, ap_dev = words[:2]
        plan.plant = ["--link", f"serial:{plant_dev}:{plan.serial_baud}"]
        plan.autopilot = ["--link", f"serial:{ap_dev}:{plan.serial_baud}"]


def process_args(sc: Scenario) -> list[str]:
    return ["--scenario", sc.file, "--duration", repr(sc.duration)]


def vessel_dir(out: Path, system_id: int, lead: bool) -> Path:
    """Where vessel `system_id` leaves its records and .tlog: DIR for the fleet's first (`lead`),
    DIR/vessel-<system id> for the others."""
    where = out if lead else out / f"vessel-{system_id}"
    where.mkdir(parents=True, exist_ok=True)
    return where


@dataclasses.dataclass
class Vessel:
    """One plant/autopilot pair of a run, with what the launcher watches of it."""

    system_id: int
    where: Path
    lead: bool = True  # the fleet's first: its records are the run's, its progress the run's
    link: LinkPlan | None = None
    autopilot: subprocess.Popen | None = None
    plant: subprocess.Popen | None = None
    done: bool = False  # the plant said DONE: every sample ran

    def watched(self) -> list[tuple[str, subprocess.Popen]]:
        """The processes whose end or stop fails the run, before the plant is done."""
        procs = [("msv-autopilot", self.autopilot), ("fault proxy", self.link and self.link.proxy),
                 ("msv-plant", self.plant)]
        suffix = "" if self.lead else f" of vessel {self.system_id}"
        return [(name + suffix, p) for name, p in procs if p is not None]


def run(sc: Scenario, controller: str, clock: str, out: Path,
        progress: Callable[[float], None] | None = None, cpus: tuple[int, int] | None = None,
        vessels: int = 1, telemetry: Telemetry | bool | None = None, faults: Faults | None = None,
        gcs: tuple[str, ...] | None = None, link: str = "udp", first_system_id: int = 1) -> RunResult:
    """Run `sc` with plant and autopilot as processes; `cpus` pins (plant, autopilot) to CPUs.
    Returns the first vessel's result; with telemetry, `counts.telemetry` holds the logger's summary
    (and `error` if the bridge or the logger died: the run itself goes on without them).
    With `faults`, a fault proxy (bridge.link.faultproxy) sits between each plant and its
    autopilot; `counts.faults` holds what it did. `gcs`: the ground-station endpoints each
    autopilot streams to ("HOST:PORT"); None: the default, UDP 127.0.0.1:14550; (): none.
    `link`: udp (loopback UDP), tcp (loopback TCP, no fault proxy) or serial (two
    pseudo-terminals with the fault proxy and its baud model between them).
    `telemetry`: a `Telemetry` (True: the default one; None or False: none).
    LaunchError if a child fails, ends or is stopped before the run is over."""
    if not (1 <= vessels and 1 <= first_system_id and first_system_id + vessels - 1 <= MAX_VESSELS):
        raise ValueError(f"vessels {vessels} from system id {first_system_id}: ids must be 1..{MAX_VESSELS}")
    telemetry = Telemetry() if telemetry is True else telemetry or None
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    rec = out / "records"
    with Children() as kids, run_key() as key:  # the plant link is signed with a fresh key per run

        def signed(option: str) -> tuple[str, ...]:
            """UDP is signed (any local process can write to a port); a tcp or serial link is one
            connection or one line to its peer, unsigned, so its frames have their budget's sizes."""
            return (option, str(key)) if link == "udp" else ()

        endpoints = ["%s:%d" % DEFAULT_GCS_ENDPOINT] if gcs is None else list(gcs)
        tap = ()
        gcs_args = [a for e in endpoints for a in ("--gcs", e)] or ["--no-gcs"]
        if telemetry:  # the plant taps its link to the bridge; the autopilot's ground-station streams go there too
            bridge, logger, tap_port = start_telemetry(kids, out, sc, clock, telemetry, vessels, first_system_id, key,
                                                       controller)
            # the tap and the bridge stream are signed with the run key whatever the link: the bridge takes no other
            tap = ("--tap", str(tap_port), "--tap-key", str(key))
            gcs_args += ["--bridge", f"{LOOPBACK}:{tap_port}", "--bridge-key", str(key)]  # send-only: takes no command
        ids = range(first_system_id, first_system_id + vessels)
        fleet = [Vessel(k, vessel_dir(out, k, k == first_system_id), k == first_system_id) for k in ids]
        ports = iter(free_udp_ports(4 * vessels if faults is not None else 2 * vessels))  # all distinct
        for v in fleet:  # every proxy at once, then every autopilot, then each awaited
            seed = faults and dataclasses.replace(faults, seed=faults.seed + v.system_id - first_system_id)
            v.link = start_link(link, seed,
                                kids, v.where / "records" / "faults.json", ports)
        for v in fleet:
            await_link(v.link)
            v.autopilot = kids.start(["autopilot.process", *process_args(sc), "--controller", controller,
                                      "--clock", clock, *v.link.autopilot,
                                      "--out", str(v.where / "records"), "--system-id", str(v.system_id),
                                      "--gcs-tlog", str(v.where / "gcs.tlog"), *gcs_args, *signed("--link-key"),
                                      *(("--cpu", str(cpus[1])) if cpus else ())])
        for v in fleet:
            wait_ready(v.autopilot, "msv-autopilot")
        t0 = time.perf_counter()
        for v in fleet:
            v.plant = kids.start(["plant_sim.process", *process_args(sc), "--clock", clock, *v.link.plant,
                                  "--out", str(v.where / "records"), "--tlog", str(v.where / "hil.tlog"),
                                  "--system-id", str(v.system_id), *signed("--signing-key"), *tap,
                                  *(("--cpu", str(cpus[0])) if cpus else ())])
        for v in fleet:
            wait_ready(v.plant, "msv-plant")
        watch_run(fleet, progress)
        kids.stop_many([v.autopilot for v in fleet])  # at once: none waits for telemetry that will not come
        for v in fleet:
            status = v.plant.wait()
            if status != 0:
                raise LaunchError(f"msv-plant of vessel {v.system_id} {ended(status)} after its run, "
                                  "writing its records")
        wall = time.perf_counter() - t0
        for v in fleet:
            if v.autopilot.returncode not in (0, -signal.SIGTERM):
                raise LaunchError(f"msv-autopilot of vessel {v.system_id} {ended(v.autopilot.returncode)} "
                                  "writing its records")
        log_summary = stop_telemetry(kids, bridge, logger, out) if telemetry else None
        kids.stop_all()  # the fault proxies write what they did on the way out
    result = collect(sc, controller, clock, rec, wall)
    if faults is not None or link == "serial":
        result.counts["faults"] = json.loads((rec / "faults.json").read_text())
    if log_summary is not None:
        result.counts["telemetry"] = log_summary
    return result


def watch_run(fleet: list[Vessel], progress: Callable[[float], None] | None) -> None:
    """Follow the plants' output (vessel 1's PROGRESS to `progress`) until every plant said
    DONE; every POLL_S look at each process of the fleet. LaunchError, naming the process
    and how far the run got, as soon as one ended or was stopped before its plant was done."""
    lines: queue.SimpleQueue = queue.SimpleQueue()
    for v in fleet:
        threading.Thread(target=_pump, args=(v, lines), daemon=True).start()
    fraction = 0.0
    next_look = 0.0
    while not all(v.done for v in fleet):
        try:
            v, line = lines.get(timeout=POLL_S)
        except queue.Empty:
            v, line = None, ""
        if v is not None and line is None and not v.done:  # its output ended before DONE: it is ending
            try:
                status = v.plant.wait(1.0)
            except subprocess.TimeoutExpired:
                status = None
            raise LaunchError(f"msv-plant{'' if v.lead else f' of vessel {v.system_id}'} "
                              f"{ended(status) if status is not None else 'closed its output'} "
                              f"at {100 * fraction:.0f} % of the run: the run is incomplete",
                              2 if status == 2 else 1)
        if line and line.startswith("PROGRESS") and v.lead:
            k, n = map(int, line.split()[1:])
            fraction = k / n
            if progress is not None:
                progress(fraction)
        elif line and line.startswith("DONE"):
            v.done = True
        now = time.monotonic()
        if now < next_look:
            continue
        next_look = now + POLL_S
        for u in fleet:
            for name, p in u.watched():
                if u.done:
                    break
                # a plant's end is read from its output (above), so that its last lines are not lost
                why = ("was stopped (SIGSTOP)" if stopped(p) else None) if p is u.plant else trouble(p)
                if why is not None:
                    raise LaunchError(f"{name} {why} at {100 * fraction:.0f} % of the run: the run is incomplete")


def _pump(v: Vessel, lines: queue.SimpleQueue) -> None:
    for line in v.plant.stdout:
        lines.put((v, line))
    lines.put((v, None))


def collect(sc: Scenario, controller: str, clock: str, rec: Path, wall: float) -> RunResult:
    """The run recorded in `rec` by msv-plant and msv-autopilot, with both ends' counters;
    `logging_errors` lists each .tlog that failed, if any did."""
    plant_info = json.loads((rec / "plant.json").read_text())
    ap_info = json.loads((rec / "autopilot.json").read_text())
    latency = np.load(rec / "latency_ns.npy") / 1e3
    states = load(rec / "plant.npz")
    counts = {"plant": plant_info["plant"], "autopilot": ap_info["autopilot"],
              "link_plant_end": plant_info["link"], "link_autopilot_end": ap_info["link"],
              "watchdog_trips": plant_info["watchdog_trips"],
              "failsafe_entries": ap_info["failsafe_entries"],
              "overruns": plant_info["overruns"], "resends": plant_info["resends"], "gcs": ap_info["gcs"],
              "peak_rss_kib": {"plant": plant_info["peak_rss_kib"], "autopilot": ap_info["peak_rss_kib"]},
              "launch_wall_time_s": wall}
    failed = [f"{log['path']}: {log['error']} ({log['records']} records kept, {log['lost']} lost)"
              for log in (plant_info.get("tlog"), ap_info.get("gcs_tlog")) if log and log["error"]]
    if failed:
        counts["logging_errors"] = failed
    return RunResult(sc, controller, "mavlink", clock, states, load(rec / "plant_setpoints.npz"),
                     load(rec / "autopilot.npz"), counts, wall_time_s=plant_info["loop_seconds"], latency_us=latency)
