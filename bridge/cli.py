"""`msv-hil`: the user's command.

    msv-hil scenarios                       list the packaged scenarios
    msv-hil run [SCENARIO] --out DIR        run one scenario end to end (figures, metrics, CSV, logs)
    msv-hil view [--connect EP | --replay FILE]   live Foxglove view of a run, or of a recorded one
    msv-hil compare SCENARIO --out DIR      run every controller variant, write a table
    msv-hil campaign SPEC.toml --out DIR    thousands of scenario variations on Dask, ideal or realistic boat
    msv-hil bench --out DIR                 run every benchmark beside its floor

Exit status (docs/cli.md): 0 on success; 2 on bad input (scenario, option, output path,
port), nothing left behind; 1 when the run failed (a process died or was stopped) or its
logging did; 128 + the signal's number when SIGINT (130), SIGTERM (143) or SIGHUP (129)
ended it. A run that did not complete leaves `metrics.json` saying `"complete": false`
and why, and no figures.
"""
from __future__ import annotations

import os
import sys

AS_COMMAND = __name__ == "__main__" or os.path.basename(sys.argv[0]) == "msv-hil"
if AS_COMMAND:  # run as the command
    from bridge.stopping import quiet_start_up
    quiet_start_up("msv-hil")  # the imports below take a second: Ctrl-C in it gives one line

import argparse
import dataclasses
import json
import shutil
import threading
from pathlib import Path

from autopilot.gcs_link import parse_endpoint
from autopilot.variants import VARIANTS
from bridge import scenario as scenarios
from bridge.config import ConfigError
from bridge.figures import draw
from bridge.launch import MAX_VESSELS, LaunchError, instance_ids
from bridge.link.transport import LOOPBACK, pick_range
from bridge.progress import Progress
from bridge.results import RunResult, cell, write_csv, write_metrics
from bridge.stopping import interrupt_on_signals, leaving, restore
from bridge.telemetry.session import DEFAULT_PREFIX, concrete_key, config

COMPARISON = "no-sat-comp"
TABLE_KEYS = ("rms_position_error_m", "max_position_error_m", "final_position_error_m", "rms_heading_error_rad",
              "events_u", "events_r", "setpoint_messages", "setpoint_share", "min_inter_event_s",
              "mean_inter_event_s", "max_abs_tau_u_N", "max_abs_tau_r_Nm", "saturated_fraction", "steps_per_s")


def execute(sc, controller: str, transport: str, clock: str, out: Path,
            vessels: int = 1, telemetry=None, faults=None, gcs: tuple[str, ...] | None = None,
            link: str = "udp", first_system_id: int = 1) -> RunResult:
    """One run; if it fails or is interrupted, `out/metrics.json` says it is incomplete and why."""
    progress = Progress(f"{sc.name}/{controller} ({transport})")
    try:
        if transport == "inprocess":
            from bridge import inprocess
            result = inprocess.run(sc, controller, progress)
        else:
            from bridge import launch
            result = launch.run(sc, controller, clock, out, progress, vessels=vessels, telemetry=telemetry,
                                faults=faults, gcs=gcs, link=link, first_system_id=first_system_id)
    except (LaunchError, KeyboardInterrupt) as exc:
        mark_incomplete(out, str(exc) if isinstance(exc, LaunchError) else f"interrupted by {exc}")
        raise
    progress.done(f"in {result.wall_time_s:.2f} s")
    return result


def mark_incomplete(out: Path, reason: str) -> None:
    """`out/metrics.json` for a run that did not complete: no metrics, `"complete": false` and
    the reason (best effort: the disk may be what failed)."""
    path = out / "metrics.json"
    try:
        out.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps({"complete": False, "reason": reason}, indent=2) + "\n")
    except OSError:
        try:
            path.unlink(missing_ok=True)  # a metrics.json cut short would read as neither
        except OSError:
            pass


def ground_stations(args) -> tuple[str, ...] | None:
    """The --gcs/--no-gcs choice for launch.run, each endpoint checked; refuses options the
    transport cannot honour."""
    if args.transport == "inprocess" and (args.clock != "lockstep" or args.gcs or args.no_gcs):
        raise ConfigError("command line", "--transport inprocess",
                          "runs in lockstep with no ground-station link: drop --clock realtime, --gcs, --no-gcs")
    if args.no_gcs and args.gcs:
        raise ConfigError("command line", "--no-gcs", "not together with --gcs")
    for endpoint in args.gcs or ():
        try:
            parse_endpoint(endpoint)
        except ValueError as exc:
            raise ConfigError("command line", "--gcs", str(exc)) from None
    return () if args.no_gcs else (tuple(args.gcs) if args.gcs else None)


def scenario_of(args):
    """The scenario with --duration and --settle-time applied, checked as its file is."""
    sc = scenarios.load(args.scenario)
    if args.duration is not None or args.settle_time is not None:
        sc = sc.with_duration(sc.duration if args.duration is None else args.duration, args.settle_time)
    sc.check_settling("command line", "--duration" if args.duration is not None else "--settle-time")
    return sc


class Output:
    """The --out directory: checked and made before anything runs (ConfigError naming --out),
    and, if the run is refused later (exit 2), `discard` removes what the run added."""

    def __init__(self, text: str):
        if not text.strip():
            raise ConfigError("command line", "--out", "expected a directory, got an empty path")
        self.path = Path(text)
        made = self.path
        while not _lexists(made.parent) and made.parent != made:
            made = made.parent
        self.made = None if _lexists(self.path) else made  # the topmost directory this run makes
        try:
            self.path.mkdir(parents=True, exist_ok=True)
            probe = self.path / ".msv-hil-probe"
            probe.write_bytes(b"")
            probe.unlink()
        except FileExistsError:
            raise ConfigError("command line", "--out", f"{text}: is a file, expected a directory") from None
        except NotADirectoryError:
            self.discard()
            raise ConfigError("command line", "--out", f"{text}: lies under a file, expected a directory") from None
        except OSError as exc:
            self.discard()
            raise ConfigError("command line", "--out", f"{text}: cannot be written: {exc.strerror or exc}") from None
        self.before = set(self.path.iterdir())

    def discard(self) -> None:
        if self.made is not None:
            shutil.rmtree(self.made, ignore_errors=True)
        elif self.path.is_dir() and hasattr(self, "before"):
            for entry in set(self.path.iterdir()) - self.before:
                shutil.rmtree(entry, ignore_errors=True) if entry.is_dir() else entry.unlink(missing_ok=True)

    def keep_unless_refused(self, job):
        """job(); on a refusal (ConfigError, or a child refusing its input: exit 2) nothing is left."""
        try:
            return job()
        except ConfigError:
            self.discard()
            raise
        except LaunchError as exc:
            if exc.exit_status == 2:
                self.discard()
            raise


def _lexists(p: Path) -> bool:
    try:
        p.lstat()
        return True
    except OSError:
        return False


def _save(result: RunResult, out: Path) -> dict:
    out.mkdir(parents=True, exist_ok=True)
    write_csv(result, out / "timeseries.csv")
    return write_metrics(result, out / "metrics.json", {"complete": True})


def cmd_run(args) -> int:
    sc = scenario_of(args)
    args.controller = args.controller or sc.controller  # the scenario's choice unless the command line names one
    args.say_instance = args.instance is not None  # an instance asked for is said at start
    args.instance = args.instance or 0
    if not 0 <= args.instance < MAX_VESSELS:
        raise ConfigError("command line", "--instance", f"{args.instance}: expected 0..{MAX_VESSELS - 1} "
                          "(system id 1 + N)")
    first, port = instance_ids(args.instance)
    if not 1 <= args.vessels <= MAX_VESSELS - args.instance:
        raise ConfigError("command line", "--vessels", f"{args.vessels}: expected 1..{MAX_VESSELS - args.instance} "
                          f"(one MAVLink system id each, from {first})")
    if args.vessels > 1 and args.transport != "mavlink":
        raise ConfigError("command line", "--vessels", "a fleet needs --transport mavlink")
    if args.link != "udp" and args.transport != "mavlink":
        raise ConfigError("command line", f"--link {args.link}", "a link between processes needs --transport mavlink")
    if args.instance and args.transport != "mavlink":
        raise ConfigError("command line", "--instance", "a rig's ports and system id need --transport mavlink")
    gcs = ground_stations(args)
    if args.transport == "mavlink" and gcs is None:
        gcs = (f"{LOOPBACK}:{port}",)  # the default endpoint: the instance's
    faults = fault_options(args)
    if faults is not None and faults.baud:
        line_budget(sc, args.clock, faults.baud)
    telemetry = telemetry_options(args)
    out = Output(args.out)
    return out.keep_unless_refused(lambda: _run(args, sc, gcs, faults, telemetry, out.path))


def _run(args, sc, gcs, faults, telemetry, out: Path) -> int:
    first = instance_ids(args.instance)[0]
    if args.say_instance and args.transport == "mavlink":  # said once the command line is taken, as the run starts
        last = first + args.vessels - 1
        print(f"msv-hil: instance {args.instance}: system id {first}" + (f"..{last}" if last > first else "")
              + (f", ground station udp {', '.join(gcs)}" if gcs else ", no ground-station link"), file=sys.stderr,
              flush=True)
    main = execute(sc, args.controller, args.transport, args.clock, out, args.vessels, telemetry,
                   faults, gcs, args.link, first)
    m = _save(main, out)
    runs = [main]
    compare = args.compare or ("none" if args.clock == "realtime" else COMPARISON)  # a real-time run is one run
    if compare != "none" and compare != args.controller:
        other = execute(sc, compare, args.transport, args.clock, out / "comparison" / compare, gcs=gcs,
                        link=args.link, first_system_id=first)
        _save(other, out / "comparison" / compare)
        runs.append(other)
    figs = draw(runs, out / "figures")
    print(f"scenario {sc.name}, controller {args.controller}, transport {args.transport}"
          + (f" ({args.clock})" if args.transport == "mavlink" else ""))
    print(f"  rms position error {cell(m['rms_position_error_m'])} m after {sc.settle_time:g} s, "
          f"max {cell(m['max_position_error_m'])} m; final {cell(m['final_position_error_m'])} m; "
          f"set-points {m['setpoint_messages']} of {m['steps']} steps")
    flown = {k: v for k, v in m["modes"].items() if k != "AUTO scenario"}
    if flown:  # the operator flew it otherwise part of the time: how each mode went
        print("  modes:    " + "; ".join(_mode_summary(k, v) for k, v in flown.items()))
    print(f"  metrics:  {out / 'metrics.json'}")
    print(f"  series:   {out / 'timeseries.csv'}")
    print(f"  figures:  {out / 'figures'} ({len(figs)} PNG)")
    for log in sorted(out.glob("*.tlog")):
        print(f"  log:      {log}")
    t = main.counts.get("telemetry") or {}
    if "samples" in t:
        print(f"  telemetry: {out / 'telemetry'} ({t['samples']} zenoh samples over {len(t['keys'])} keys, "
              f"{t['gaps']} missing; {args.vessels} vessel{'s' if args.vessels > 1 else ''})")
    failed = [f"telemetry: {t['error']}"] if "error" in t else []
    failed += main.counts.get("logging_errors", [])
    if failed:
        print(f"msv-hil: logging failed, the run did not: {'; '.join(failed)}", file=sys.stderr)
        return 1
    return 0


def telemetry_options(args):
    """The launcher's telemetry settings from `msv-hil run`'s options; None with --no-telemetry."""
    from bridge.launch import Telemetry
    asked = args.zenoh_listen or args.zenoh_connect or args.view or args.ros2 or args.key_prefix != DEFAULT_PREFIX
    if args.no_telemetry:
        if asked:
            raise ConfigError("command line", "--no-telemetry",
                              "not together with --zenoh-listen, --zenoh-connect, --key-prefix, --view or --ros2")
        return None
    if "/" in args.key_prefix or not concrete_key(args.key_prefix):
        raise ConfigError("command line", "--key-prefix", f"{args.key_prefix!r} cannot be part of a zenoh key")
    if args.transport == "inprocess" and asked:
        raise ConfigError("command line", "--transport inprocess", "has no telemetry: use --transport mavlink")
    if not 0 <= args.view_port <= 65535:
        raise ConfigError("command line", "--view-port", f"{args.view_port}: must be 0..65535")
    config(args.zenoh_listen, args.zenoh_connect, options=("--zenoh-listen", "--zenoh-connect"))  # checks each
    return Telemetry(tuple(args.zenoh_listen), tuple(args.zenoh_connect), args.key_prefix, args.view, args.view_port,
                     args.ros2)


def _mode_summary(mode: str, v: dict) -> str:
    text = f"{mode} {v['samples']} samples"
    if "rms_tracking_error_m" in v:
        text += f", rms {cell(v['rms_tracking_error_m'])} m"
    if "rms_cross_track_m" in v:
        text += f", cross-track rms {cell(v['rms_cross_track_m'])} m"
    return text


def fault_options(args):
    """The fault proxy's settings from `msv-hil run`'s options; None when no option asks for a fault."""
    from bridge.link.faultproxy import Faults
    given = {f.name: getattr(args, f.name) for f in dataclasses.fields(Faults) if getattr(args, f.name) is not None}
    if not given:
        return None
    if args.transport != "mavlink" or args.link == "tcp":
        raise ConfigError("command line", "--" + next(iter(given)).replace("_", "-"),
                          "faults are injected on the UDP or serial link: use --transport mavlink, --link udp or serial")
    try:
        return Faults(**given)
    except ValueError as exc:  # its message starts with the field's name
        name = str(exc).split()[0]
        option = "--" + ("fault-seed" if name == "seed" else name.replace("_", "-")) if name in given else "faults"
        raise ConfigError("command line", option, str(exc)) from None


def line_budget(sc, clock: str, baud: int) -> None:
    """The telemetry plan against the serial line (docs/interfaces.md, "Link budget"): in
    realtime a plan that does not fit is refused (the queue would grow without end); in
    lockstep each step waits for the line, so the run only goes slower: a warning says how slow."""
    from bridge.link import budget
    reason = budget.check(sc, clock, baud)
    if reason is None:
        return
    if clock == "realtime":
        raise ConfigError("command line", f"--baud {baud}", reason)
    print(f"msv-hil: warning: {reason}; lockstep goes on, at most "
          f"{budget.lockstep_ceiling(sc, baud):.0f} steps/s on this line", file=sys.stderr)


def cmd_compare(args) -> int:
    sc = scenario_of(args)
    gcs = ground_stations(args)
    out = Output(args.out)
    return out.keep_unless_refused(lambda: _compare(args, sc, gcs, out.path))


def _compare(args, sc, gcs, out: Path) -> int:
    results, rows = [], []
    for variant in VARIANTS:
        r = execute(sc, variant, args.transport, args.clock, out / variant, gcs=gcs)
        rows.append(_save(r, out / variant))
        results.append(r)
    draw([r for r in results if r.controller in ("paper", COMPARISON)], out / "figures")  # overlaid as the paper does
    table = compare_table(rows)
    (out / "compare.md").write_text(table)
    print(table)
    return 0


def compare_table(rows: list[dict]) -> str:
    head = "| metric | " + " | ".join(r["controller"] for r in rows) + " |\n"
    head += "|---|" + "---|" * len(rows) + "\n"
    estimated = [k for k in rows[0] if k.startswith("rms_est_") and any(r.get(k) is not None for r in rows)]
    body = "".join(f"| {k} | " + " | ".join(cell(r.get(k)) for r in rows) + " |\n" for k in TABLE_KEYS + tuple(estimated))
    sc = rows[0]
    return (f"Scenario `{sc['scenario']}`, {sc['duration_s']:g} s at dt = {sc['dt_s']:g} s ({sc['steps']} steps), "
            f"coefficients {sc['coefficients']}, transport {sc['transport']}; errors over t >= {sc['settle_time_s']:g} s.\n\n"
            + head + body)


def cmd_scenarios(args) -> int:
    for name in scenarios.packaged_names():
        sc = scenarios.load(name)
        print(f"{name:<16} {sc.duration:>7g} s  {sc.description}")
    return 0


def cmd_view(args) -> int:
    from bridge.telemetry import view
    return view.serve(args)


def cmd_campaign(args) -> int:
    from bridge.campaign import report, runner, spec
    if args.workers < 1:
        raise ConfigError("command line", "--workers", f"expected at least 1, got {args.workers}")
    camp = spec.load(args.campaign)
    out = Path(args.out)
    files = runner.run(camp, out, workers=args.workers, scheduler=args.scheduler, resume=args.resume)
    res = report.write(camp, files, out)
    print(f"campaign {camp.name}: {camp.runs} runs x {len(camp.controllers)} controllers")
    print(res["markdown"], end="")
    print(f"  runs:     {out / 'runs.parquet'} (one row per run)")
    print(f"  summary:  {out / 'summary.md'}, {out / 'summary.csv'}")
    print(f"  figures:  {out / 'figures'} ({len(res['figures'])} PNG)")
    print(f"  worst runs, each re-run by one command ({out / 'worst' / 'commands.txt'}):")
    for c in res["commands"]:
        print(f"    {c}")
    return 0


def cmd_bench(args) -> int:
    from bridge.benchmarks import suite
    return suite.main(Path(args.out), quick=args.quick)


class OneLineParser(argparse.ArgumentParser):
    """A usage error is one line naming the argument (and where the usage is), exit 2: not the
    whole usage first. Its sub-command parsers are of this class too."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: {message}; see {self.prog} --help\n")


def parser() -> argparse.ArgumentParser:
    p = OneLineParser(prog="msv-hil", description=__doc__.split("\n")[0])
    sub = p.add_subparsers(dest="command", required=True)

    def common(sp, scenario_default):
        if scenario_default is None:
            sp.add_argument("scenario", help="packaged scenario name or TOML file")
        else:
            sp.add_argument("scenario", nargs="?", default=scenario_default, help="packaged scenario name or TOML file")
        sp.add_argument("--out", required=True, help="output directory")
        sp.add_argument("--duration", type=float, help="override the scenario's duration (s)")
        sp.add_argument("--settle-time", type=float, help="override the scenario's settle_time: metrics over "
                        "t >= this (s); --duration must exceed it")
        sp.add_argument("--transport", choices=("mavlink", "inprocess"), default="mavlink",
                        help="mavlink: plant and autopilot as processes on UDP; inprocess: one process, same frames")
        sp.add_argument("--clock", choices=("lockstep", "realtime"), default="lockstep",
                        help="mavlink transport only (the in-process loop is lockstep by nature)")
        sp.add_argument("--gcs", action="append", metavar="HOST:PORT",
                        help="ground-station endpoint each autopilot streams to (repeatable; default 127.0.0.1:14550)")
        sp.add_argument("--no-gcs", action="store_true", help="no ground-station link")

    r = sub.add_parser("run", help="run one scenario end to end")
    common(r, "paper")
    r.add_argument("--controller", choices=VARIANTS, default=None,
                   help="controller variant (docs/paper-mapping.md; default: the scenario's scenario.controller)")
    from bridge.link.faultproxy import add_fault_options
    add_fault_options(r, defaults=False, prefix="link fault: ", seed_flag="fault-seed")
    r.add_argument("--link", choices=("udp", "tcp", "serial"), default="udp",
                   help="plant-autopilot link on 127.0.0.1: UDP, TCP, or serial between two pseudo-terminals "
                        "through the fault proxy (with --baud, its line model)")
    r.add_argument("--vessels", type=int, default=1,
                   help=f"run N plant/autopilot pairs, system ids 1..N (from 1 + the instance), "
                        f"N <= {MAX_VESSELS} (mavlink)")
    r.add_argument("--instance", type=int, default=None, metavar="N",
                   help="rig N of several on one host (ArduPilot SITL's -I N): system id 1 + N and the "
                        "ground-station endpoint 127.0.0.1:14550 + 10 N (unless --gcs); said at start when given")
    r.add_argument("--no-telemetry", action="store_true",
                   help="do not start msv-bridge and msv-log (zenoh telemetry into DIR/telemetry)")
    r.add_argument("--zenoh-listen", action="append", default=[], metavar="ENDPOINT",
                   help="another zenoh endpoint for the bridge to listen on, e.g. tcp/127.0.0.1:7447; "
                        "another interface only as you name it (repeatable)")
    r.add_argument("--zenoh-connect", action="append", default=[], metavar="ENDPOINT",
                   help="a zenoh endpoint (router or peer) for the bridge to connect to (repeatable)")
    r.add_argument("--key-prefix", default=DEFAULT_PREFIX, metavar="PREFIX",
                   help=f"first part of every telemetry key (default {DEFAULT_PREFIX}; one per rig on a network)")
    r.add_argument("--view", action="store_true", help="serve a live Foxglove view of the run (port printed)")
    r.add_argument("--view-port", type=int, default=0, metavar="PORT",
                   help="the live view's WebSocket port on 127.0.0.1 (default: a free one)")
    r.add_argument("--ros2", action="store_true",
                   help="also record a ROS 2 bag (rosbag2 in MCAP, CDR, standard messages) to DIR/telemetry/rosbag2")
    r.add_argument("--compare", choices=VARIANTS + ("none",),
                   help=f"second controller overlaid in the figures (default {COMPARISON} in lockstep, none with "
                        "--clock realtime: a real-time run is watched, and runs once; 'none' to skip)")
    r.set_defaults(func=cmd_run)
    c = sub.add_parser("compare", help="run every controller variant and tabulate")
    common(c, None)
    c.set_defaults(func=cmd_compare)
    s = sub.add_parser("scenarios", help="list packaged scenarios")
    s.set_defaults(func=cmd_scenarios)
    from bridge.telemetry.view import parser as view_parser
    view = view_parser()
    v = sub.add_parser("view", parents=[view], add_help=False, help=view.description, description=view.description)
    v.set_defaults(func=cmd_view)
    k = sub.add_parser("campaign", help="run a campaign of scenario variations, every controller, the ideal or the "
                       "realistic boat (docs/robustness.md)")
    k.add_argument("campaign", help="campaign TOML file (bridge/campaigns/ holds the packaged ones)")
    k.add_argument("--out", required=True, help="output directory")
    k.add_argument("--workers", type=int, default=2, help="worker processes of the local Dask cluster")
    k.add_argument("--scheduler", metavar="ADDRESS", help="a running Dask scheduler (tcp://HOST:PORT) instead")
    k.add_argument("--resume", action="store_true",
                   help="continue the campaign in --out: chunk files that verify are kept, the others run (again)")
    k.set_defaults(func=cmd_campaign)
    b = sub.add_parser("bench", help="run every benchmark beside its floor")
    b.add_argument("--out", required=True)
    b.add_argument("--quick", action="store_true", help="fewer repeats (for tests)")
    b.set_defaults(func=cmd_bench)
    return p


def main(argv: list[str] | None = None) -> int:
    status = command(argv)
    return leaving(status) if AS_COMMAND else status  # the process ends now (not a caller's, as in the tests)


def command(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    handlers = interrupt_on_signals() if threading.current_thread() is threading.main_thread() else {}
    try:
        pick_range()  # a malformed MSV_HIL_PORTS is bad input: refused before anything is made
        return args.func(args)
    except ConfigError as exc:
        print(f"msv-hil: {exc}", file=sys.stderr)
        return 2
    except LaunchError as exc:
        print(f"msv-hil: {exc}", file=sys.stderr)
        return exc.exit_status
    except KeyboardInterrupt as exc:
        print(f"msv-hil: interrupted{f' by {exc}' if str(exc) else ''}; every process it started is stopped, "
              "the run is incomplete", file=sys.stderr)
        return getattr(exc, "status", 130)
    except OSError as exc:
        if "port" in str(exc) or "bind" in str(exc):
            print(f"msv-hil: {exc}", file=sys.stderr)
            return 2
        print(f"msv-hil: cannot write the results: {exc.strerror or exc}"
              + (f" ({exc.filename})" if exc.filename else ""), file=sys.stderr)
        return 1
    finally:
        restore(handlers)


if __name__ == "__main__":
    sys.exit(main())
