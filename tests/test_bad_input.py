"""Every way a scenario file, a command-line value or an output path can be wrong: one line
naming the file, key or option and what is accepted, exit status 2, no traceback, nothing
left behind, nothing started. (Each key of the schema is in tests/test_scenario.py.)"""
from __future__ import annotations

import socket
import subprocess
import sys
import time

import pytest

from bridge import cli
from bridge.launch import LaunchError
from bridge.scenario import resolve
from tests.disks import tmpfs


def _paper(tmp_path, *changes: str):
    """The paper scenario with each (old, new) pair of `changes` replaced, as tmp_path/bad.toml."""
    text = resolve("paper").read_text()
    for old, new in zip(changes[::2], changes[1::2]):
        assert old in text
        text = text.replace(old, new, 1)
    p = tmp_path / "bad.toml"
    p.write_text(text)
    return p


def _binary(tmp_path):
    p = tmp_path / "binary.toml"
    p.write_bytes(bytes(range(256)) * 4)
    return p


def _latin1(tmp_path):
    p = tmp_path / "latin1.toml"
    p.write_bytes(resolve("paper").read_text().replace("# ", "# Å ", 1).encode("latin-1", "replace"))
    return p


def _huge(tmp_path):
    p = tmp_path / "huge.toml"
    with p.open("wb") as fh:  # 100 MB, sparse: cheap to make, as costly as any to read
        fh.truncate(100 * 2**20)
    return p


def _directory(tmp_path):
    p = tmp_path / "dir.toml"
    p.mkdir()
    return p


def _loop(tmp_path):
    a, b = tmp_path / "a.toml", tmp_path / "b.toml"
    a.symlink_to(b)
    b.symlink_to(a)
    return a


SCENARIO_FILES = [  # (make the file, what the message must say)
    (_binary, "not UTF-8 text"),
    (_latin1, "not UTF-8 text"),
    (_huge, "at most 1048576 bytes"),
    (_directory, "is a directory"),
    (_loop, "Too many levels of symbolic links"),
    (lambda t: _paper(t, "initial_state = [0.0", "initial_state = [1e308"), "plant.initial_state[0]"),
    (lambda t: _paper(t, "dt = 0.01", "dt = 0.1", "sensor_every = 1", "sensor_every = 1000"),
     "link.telemetry_timeout"),
    (lambda t: _paper(t, "dt = 0.01", "dt = 1e-9"), ">= 1e-05"),
    (lambda t: _paper(t, "settle_time = 60.0", "settle_time = 200.0"), "scenario.settle_time"),
    (lambda t: _paper(t, "speed = 0.3", "speed = 1e300"), "reference.speed"),  # before: accepted
    (lambda t: _paper(t, 'kind = "circle"\nradius = 5.0\nspeed = 0.3', 'kind = "figure_eight"\nsize = 1000.0\n'
                      'period = 10.0'), "reference: the reference's North speed reaches 628.3 m/s"),  # the path, over the run
]


@pytest.mark.parametrize("make,said", SCENARIO_FILES,
                         ids=["binary", "latin-1", "100 MB", "directory", "symlink loop", "x = 1e308",
                              "sensor period 100 s", "dt 1e-9", "settle after the end", "reference.speed 1e300",
                              "figure eight at 628 m/s"])
def test_a_bad_scenario_file_is_one_line_with_exit_2(tmp_path, capsys, make, said):
    path = make(tmp_path)
    out = tmp_path / "out"
    assert cli.main(["run", str(path), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and str(path) in err and said in err, err
    assert not out.exists()


OPTIONS = [  # (options, what the message must say)
    (["--duration", "1e-9"], "--duration"),
    (["--duration", "1e9"], "<= 1e+06"),
    (["--duration", "nan"], "--duration"),
    (["--duration", "30"], "settle_time 60"),  # shorter than settling: no metrics would be left
    (["--duration", "30", "--settle-time", "30"], "settle_time 30"),
    (["--settle-time", "-1"], "--settle-time"),
    (["--vessels", "255"], "1..254"),
    (["--gcs", "10.0.0.1:14550"], "loopback"),
    (["--gcs", "127.0.0.1:0"], "1..65535"),
    (["--gcs", "nowhere"], "HOST:PORT"),
    (["--loss", "2"], "loss"),
    (["--zenoh-connect", "tcp/127.0.0.1:notaport"], "port 'notaport'"),  # before: accepted, exit 0
    (["--zenoh-listen", "tcp/127.0.0.1:99999"], "0..65535"),  # before: 2 lines with Rust source paths
    (["--zenoh-listen", "foo"], "PROTOCOL/ADDRESS"),
    (["--zenoh-connect", "tcp/127.0.0.1:0"], "1..65535"),
    (["--zenoh-listen", "serial-ish/x"], "unknown protocol"),
]


@pytest.mark.parametrize("options,said", OPTIONS, ids=[" ".join(o) for o, _ in OPTIONS])
def test_a_bad_option_is_one_line_with_exit_2_and_nothing_started(tmp_path, capsys, options, said):
    out = tmp_path / "out"
    t0 = time.monotonic()
    assert cli.main(["run", "paper", "--out", str(out), *options]) == 2
    assert time.monotonic() - t0 < 5.0  # refused before anything started (a bad --gcs took 13-19 s)
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and options[0] in err and said in err, err
    assert not out.exists()


def test_a_duration_the_reference_cannot_be_flown_for_is_refused(tmp_path, capsys):
    path = _paper(tmp_path, 'kind = "circle"\nradius = 5.0\nspeed = 0.3\ncenter = [5.0, 0.0]',
                  'kind = "straight_line"\nspeed = 0.3')
    assert cli.main(["run", str(path), "--duration", "400000", "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err  # 0.3 m/s for 400,000 s: 120 km, beyond the telemetry's 100 km
    assert err.count("\n") == 1 and "--duration: the reference's x reaches" in err, err
    assert not (tmp_path / "out").exists()


def test_compare_takes_the_same_limits(tmp_path, capsys):
    assert cli.main(["compare", "paper", "--duration", "30", "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--duration" in err and "settle_time 60" in err, err
    assert not (tmp_path / "out").exists()


@pytest.fixture
def read_only(tmp_path):
    """A read-only file system (root writes anywhere else)."""
    with tmpfs(tmp_path / "ro", "ro,size=64k") as where:
        yield where


def test_out_at_a_file_under_a_file_empty_or_unwritable(tmp_path, capsys, read_only):
    a_file = tmp_path / "file"
    a_file.write_text("mine")
    for out, said in [(a_file, "is a file"), (a_file / "sub", "under a file"), ("", "empty path"),
                      ("   ", "empty path"), (read_only / "out", "cannot be written: Read-only file system")]:
        assert cli.main(["run", "paper", "--transport", "inprocess", "--out", str(out)]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "--out" in err and said in err, err
    assert a_file.read_text() == "mine" and sorted(p.name for p in tmp_path.iterdir()) == ["file", "ro"]
    assert list(read_only.iterdir()) == []


def test_an_existing_out_gets_nothing_new_when_a_child_refuses(tmp_path):
    """A refusal after --out was made (a child refusing its input: exit 2) leaves the directory
    as it was: what existed stays, what the run added goes."""
    out = tmp_path / "out"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    output = cli.Output(str(out))

    def refused():
        (out / "records").mkdir()
        (out / "records" / "plant.json").write_text("{}")
        (out / "hil.tlog").write_bytes(b"x")
        raise LaunchError("msv-plant exited before it was ready (status 2)", 2)

    with pytest.raises(LaunchError):
        output.keep_unless_refused(refused)
    assert sorted(p.name for p in out.iterdir()) == ["notes.txt"]
    fresh = cli.Output(str(tmp_path / "new" / "deeper"))
    with pytest.raises(LaunchError):
        fresh.keep_unless_refused(lambda: (_ for _ in ()).throw(LaunchError("refused", 2)))
    assert not (tmp_path / "new").exists()


@pytest.mark.parametrize("module", ["plant_sim.process", "autopilot.process"])
@pytest.mark.parametrize("options,said", [(["--duration", "1e9"], "<= 1e+06"), (["--duration", "0"], "--duration")])
def test_the_processes_take_the_files_limits_too(tmp_path, module, options, said):
    r = subprocess.run([sys.executable, "-m", module, "--scenario", "paper", "--out", str(tmp_path / "rec"),
                        "--autopilot-port" if module.startswith("plant") else "--plant-port", "9", *options],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and said in r.stderr, r.stderr
    assert not (tmp_path / "rec").exists()


@pytest.mark.parametrize("args,said", [
    (["run", "--duration", "abc"], "argument --duration: invalid float value: 'abc'"),
    (["run", "--vessels", "two"], "argument --vessels: invalid int value: 'two'"),
    (["run", "--clock", "wall"], "argument --clock: invalid choice: 'wall'"),
    (["campaign", "c.toml", "--workers", "x"], "argument --workers: invalid int value"),
    (["nonsense"], "invalid choice: 'nonsense'"),
])
def test_a_malformed_argument_is_one_line_with_exit_2(tmp_path, capsys, args, said):
    """argparse's own errors: before, the whole usage (15 lines) came first."""
    with pytest.raises(SystemExit) as stop:
        cli.main([*args, "--out", str(tmp_path / "out")] if args[0] != "nonsense" else args)
    assert stop.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and said in err and "--help" in err, err
    assert not (tmp_path / "out").exists()


def test_a_bad_zenoh_configuration_is_one_line_without_rust_paths(tmp_path):
    """A zenoh error as msv-bridge says it: one line naming the file (or the option), none of
    the Rust source paths zenoh's messages carry."""
    bad = tmp_path / "zenoh.json5"
    bad.write_text('{mode: "nonsense"}')
    for options, said in [(["--zenoh-config", str(bad)], f"{bad}: zenoh: unknown variant `nonsense`"),
                          (["--listen", "tcp/127.0.0.1:x"], "--listen: 'tcp/127.0.0.1:x': port 'x'")]:
        r = subprocess.run([sys.executable, "-m", "bridge.telemetry.publisher", *options],
                           capture_output=True, text=True, timeout=60)
        assert r.returncode == 2 and r.stderr.count("\n") == 1 and said in r.stderr, r.stderr
        assert ".rs:" not in r.stderr and "cargo" not in r.stderr, r.stderr


def test_a_zenoh_listen_port_in_use_is_one_line_before_anything_starts(tmp_path, capsys):
    """Before: msv-bridge's line with Rust paths and the launcher's `exited before it was ready`."""
    out = tmp_path / "out"
    with socket.create_server(("127.0.0.1", 0)) as busy:
        endpoint = f"tcp/127.0.0.1:{busy.getsockname()[1]}"
        assert cli.main(["run", "paper", "--no-gcs", "--zenoh-listen", endpoint, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--zenoh-listen" in err and "Address already in use" in err, err
    assert not out.exists()
