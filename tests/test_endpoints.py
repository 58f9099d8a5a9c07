"""The link on the endpoints a real board uses (bridge.link.endpoints): TCP, serial, UDP to a
named host. Real sockets, real pseudo-terminals, plant and autopilot as real processes."""
from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import tty

import numpy as np
import pytest

from bridge import inprocess, launch
from bridge.link import budget
from bridge.link.endpoints import DISCARDED, Endpoint, SerialLink, TcpLink, TcpListenLink, open_link
from bridge.link.faultproxy import Faults
from bridge.link.transport import LOOPBACK, UdpLink, free_udp_ports
from bridge.link.wire import Codec
from bridge.scenario import load
from tests.procs import Procs

STATE = (1.0, 2.0, 0.5, 0.3, -0.1, 0.05)


def _frames(n: int, first_usec: int = 10_000) -> list[bytes]:
    codec = Codec(1, 197)
    return [codec.odometry(first_usec + 10_000 * k, STATE) for k in range(n)]


def _receive_all(link, n_bytes: int, timeout: float = 10.0) -> bytes:
    """What `link` hands on until `n_bytes` have come, each recv waiting on the stream."""
    got = b""
    for _ in range(1000):
        data = link.recv(timeout)
        assert data is not None, f"nothing more after {len(got)} of {n_bytes} bytes"
        got += data
        if len(got) >= n_bytes:
            return got
    raise AssertionError("too many pieces")


def _hung_up(sock: socket.socket) -> bool:
    sock.settimeout(5.0)
    try:
        return sock.recv(16) == b""  # closed ...
    except ConnectionResetError:  # ... or reset, its unread bytes thrown away
        return True


@pytest.mark.parametrize("spec, reason", [("tcp:host", "expected one of"), ("ftp:h:1", "expected one of"),
                                          ("tcp:h:0", "port must be 1..65535"), ("serial:/dev/x:12", "baud")])
def test_a_bad_endpoint_is_refused_naming_it(spec, reason):
    with pytest.raises(ValueError, match=reason):
        Endpoint.parse(spec)


def test_endpoint_round_trips_its_text():
    """Only parsed: nothing is opened (192.0.2.0/24 is a documentation range, never routed)."""
    for spec in ("udp:192.0.2.2:14600", "tcp:127.0.0.1:5760", "tcpin:127.0.0.1:0", "serial:/dev/ttyUSB0:57600"):
        assert str(Endpoint.parse(spec)) == spec


def test_tcp_stream_is_cut_into_whole_frames_across_noise_and_split_writes():
    """Bytes of line noise before, between and inside the writes; frames split at odd places:
    the receiver gets exactly the frames, and counts the noise it skipped."""
    server = TcpListenLink(LOOPBACK, 0)
    client = TcpLink(LOOPBACK, server.port)
    try:
        frames = _frames(5)
        noise = b"\x01\x02garbage\x00"
        stream = noise + frames[0] + frames[1] + noise + frames[2] + frames[3] + frames[4]
        assert server.recv(0.5) is None  # accepts the client, nothing sent yet
        for cut in (3, 100, 270, 500, len(stream)):  # raw pieces of the byte stream
            client.conn.sendall(stream[:cut])
            stream = stream[cut:]
            if not stream:
                break
        got = _receive_all(server, sum(map(len, frames)))
        assert got == b"".join(frames)
        assert server.counters.rx["telemetry"] == 5 and server.counters.rx_bytes["telemetry"] == 5 * 245
        assert server.counters.rx_bytes[DISCARDED] == 2 * len(noise)
        assert Codec(1, 1).decode(got)[4].time_usec == 50_000
    finally:
        client.close()
        server.close()


def test_tcp_listener_serves_one_peer_and_a_stranger_changes_nothing():
    server = TcpListenLink(LOOPBACK, 0)
    peer = TcpLink(LOOPBACK, server.port)
    try:
        assert server.recv(0.5) is None and server.peers == 1  # the first connection is the peer
        with socket.create_connection((LOOPBACK, server.port)) as stranger:
            stranger.sendall(_frames(1, first_usec=990_000)[0])
            peer.send(_frames(1)[0])
            got = server.recv(5.0)
            assert [m.time_usec for m in Codec(1, 1).decode(got)] == [10_000]
            assert server.recv(0.3) is None  # the stranger's frame never comes through ...
            assert _hung_up(stranger)  # ... it was hung up on
        assert server.strangers == 1
        server.send(b"reply")
        assert peer.conn.recv(16) == b"reply"
        peer.close()
        server.recv(0.5)  # the peer's hang-up
        with socket.create_connection((LOOPBACK, server.port)) as restarted:
            restarted.sendall(_frames(1)[0])
            assert server.recv(5.0) is not None  # after the peer, the next connection is served
        assert server.peers == 2
    finally:
        server.close()


def test_udp_to_a_named_host_lets_only_that_host_port_in():
    a_port, b_port = free_udp_ports(2)
    a = UdpLink(a_port, b_port, host=LOOPBACK)  # the named-host path, with loopback as the host
    b = UdpLink(b_port, a_port, host=LOOPBACK)
    stranger = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        stranger.sendto(b"\xfdnot the peer", (LOOPBACK, a_port))
        frame = _frames(1)[0]
        b.send(frame)
        assert a.recv(5.0) == frame
        assert a.recv(0.2) is None  # the stranger's datagram was never delivered
        assert a.counters.rx_datagrams == 1 and b.counters.tx["telemetry"] == 1
    finally:
        stranger.close()
        a.close()
        b.close()


def test_serial_link_on_a_pseudo_terminal_resynchronises_after_a_cut_frame():
    """A frame cut off (a reset board, a pulled cable): its bytes and those its length field
    claimed are skipped and counted (pymavlink's parser, as MAVLink's C parser, drops a frame
    whose CRC fails, so the frame after a cut one can go with it); the next frames get through."""
    master, slave = os.openpty()
    tty.setraw(slave)
    link = SerialLink(os.ttyname(slave), 115200)
    try:
        frames = _frames(4)
        os.write(master, frames[0][:100])
        os.write(master, frames[1] + frames[2][:7])
        os.write(master, frames[2][7:] + frames[3])
        got = b""
        while len(Codec(1, 1).decode(got)) < 2:
            data = link.recv(5.0)
            assert data is not None, "the frames after the cut never came"
            got += data
        assert [m.time_usec for m in Codec(1, 1).decode(got)] == [30_000, 40_000]
        assert link.counters.rx["telemetry"] == 2 and link.counters.rx_bytes[DISCARDED] == 100 + 245
        link.send(frames[0])
        assert os.read(master, 4096) == frames[0]
    finally:
        link.close()
        os.close(master)
        os.close(slave)


def test_without_link_or_peer_port_a_process_refuses_with_exit_2(tmp_path):
    for args, said in ((["--link", "tcp:nowhere"], "--link 'tcp:nowhere'"), ([], "--link SPEC")):
        r = subprocess.run([sys.executable, "-m", "plant_sim.process", "--scenario", "paper", "--out", str(tmp_path),
                            *args], capture_output=True, text=True, timeout=60)
        assert r.returncode == 2 and said in r.stderr and "Traceback" not in r.stderr


def test_open_link_defaults_to_loopback_udp():
    port, peer = free_udp_ports(2)
    link = open_link(None, port, peer)
    try:
        assert link.sock.getsockname() == (LOOPBACK, port) and link.peer == (LOOPBACK, peer)
    finally:
        link.close()


def _assert_equals_inprocess(r, sc):
    ref = inprocess.run(sc, "paper")
    for key in ("t", "x", "y", "psi", "u", "v", "r", "tau_u", "tau_r"):
        np.testing.assert_array_equal(r.states[key], ref.states[key], err_msg=key)


def test_lockstep_over_tcp_equals_inprocess_and_frames_have_the_budgets_sizes(tmp_path):
    sc = load("paper").with_duration(2.0)
    r = launch.run(sc, "paper", "lockstep", tmp_path, gcs=(), link="tcp")
    _assert_equals_inprocess(r, sc)
    plant_end, sizes = r.counts["link_plant_end"], budget.frame_sizes()
    assert plant_end["tx"]["telemetry"] == sc.samples
    assert plant_end["tx_bytes"]["telemetry"] == sizes["ODOMETRY"] * sc.samples  # 245 B each
    assert plant_end["rx_bytes"]["setpoint"] == sizes["HIL_ACTUATOR_CONTROLS"] * plant_end["rx"]["setpoint"]
    assert plant_end["rx_bytes"]["ack"] <= sizes["TIMESYNC"] * plant_end["rx"]["ack"]
    assert plant_end["tx_bytes"]["heartbeat"] == sizes["HEARTBEAT"] * plant_end["tx"]["heartbeat"]
    assert r.counts["resends"] == 0


def test_lockstep_between_two_pseudo_terminals_through_the_baud_model_equals_inprocess(tmp_path):
    """Plant and autopilot on `serial:` links, each on its own pseudo-terminal, the fault proxy
    relaying the bytes through a 921600-baud line: the run completes and is the in-process one,
    and every byte crossed the line, an ODOMETRY taking its 245 * 10 / 921600 s."""
    sc = load("paper").with_duration(2.0)
    r = launch.run(sc, "paper", "lockstep", tmp_path, gcs=(), link="serial", faults=Faults(baud=921600))
    _assert_equals_inprocess(r, sc)
    line = r.counts["faults"]["line"]
    down = line["plant_to_autopilot"]
    assert down["frames"] >= sc.samples and down["dropped (buffer full)"] == 0
    plant_end = r.counts["link_plant_end"]
    assert plant_end["tx"]["telemetry"] == sc.samples
    sent = plant_end["tx_bytes"]  # every ODOMETRY crossed the line (its acknowledgement came); at most
    assert sent["telemetry"] <= down["bytes"] <= sum(sent.values())  # the last HEARTBEAT was still on its way
    assert down["max_delay_ms"] >= 245 * 10 / 921600 * 1e3  # an ODOMETRY takes its 2.66 ms on the line
    smallest_step = 245 + 21  # ODOMETRY down, the shortest TIMESYNC up: the line cannot go faster
    assert sc.samples / r.wall_time_s <= 921600 / 10 / smallest_step


def test_a_client_written_to_the_docs_drives_the_plant_over_tcp_with_mavutil(tmp_path):
    """An outsider's autopilot, as docs/interfaces.md says: pymavlink's mavutil connects to
    `msv-plant --link tcpin:127.0.0.1:0` (its port on the READY line) as system 1, component 1,
    and acknowledges each ODOMETRY with a TIMESYNC (tc1 = its time_usec, ts1 = -1); the plant
    steps through the scenario and ends."""
    os.environ.setdefault("MAVLINK20", "1")
    from pymavlink import mavutil

    with Procs() as procs:
        plant = procs.start("plant_sim.process", "--scenario", "paper", "--duration", "0.3", "--link",
                            "tcpin:127.0.0.1:0", "--out", str(tmp_path))
        port = int(plant.wait_for("READY").split()[1])
        client = mavutil.mavlink_connection(f"tcp:127.0.0.1:{port}", source_system=1, source_component=1)
        try:
            seen = []
            while len(seen) < 30:
                m = client.recv_match(type="ODOMETRY", blocking=True, timeout=10)
                assert m is not None, f"no ODOMETRY after {len(seen)}"
                if not seen or m.time_usec != seen[-1]:
                    seen.append(m.time_usec)
                client.mav.timesync_send(m.time_usec, -1)
            plant.wait_for("DONE")
        finally:
            client.close()
        assert plant.p.wait(timeout=30) == 0
    assert seen == [10_000 * k for k in range(30)]


def test_signed_lockstep_over_tcp_carries_13_more_bytes_a_frame_and_rejects_nothing(tmp_path):
    key = tmp_path / "key.hex"
    key.write_text("ab" * 32)
    common = ["--scenario", "paper", "--duration", "1", "--signing-key", str(key)]
    with Procs() as procs:
        ap = procs.start("autopilot.process", *common, "--link", "tcpin:127.0.0.1:0", "--no-gcs",
                         "--out", str(tmp_path / "ap"))
        port = ap.wait_for("READY").split()[1]
        plant = procs.start("plant_sim.process", *common, "--link", f"tcp:127.0.0.1:{port}",
                            "--out", str(tmp_path / "plant"))
        assert plant.p.wait(timeout=120) == 0
    info = json.loads((tmp_path / "plant" / "plant.json").read_text())
    link, sizes = info["link"], budget.frame_sizes()
    assert link["tx_bytes"]["telemetry"] == (sizes["ODOMETRY"] + budget.SIGNATURE_BYTES) * 100
    assert link["rx_bytes"]["setpoint"] == (sizes["HIL_ACTUATOR_CONTROLS"] + budget.SIGNATURE_BYTES) * link["rx"]["setpoint"]
    assert link["rx"]["ack"] == 100 and info["plant"]["rejected"] == {} and info["resends"] == 0


def test_free_ports_lie_below_the_kernels_ephemeral_range_and_are_never_handed_out_twice():
    """The ports the launcher and the tests give their children are picked below the range the
    kernel hands to unbound sockets (so no send socket or connect of any process takes one
    between the pick and the child's bind), distinct, free at the pick, and not repeated
    within a process."""
    from bridge.link import transport
    low = transport._ephemeral_low()
    if low is None:
        pytest.skip("the kernel does not say its ephemeral range here")
    udp = [p for _ in range(20) for p in free_udp_ports(5)]
    tcp = [p for _ in range(20) for p in transport.free_tcp_ports(5)]
    for ports, kind in ((udp, socket.SOCK_DGRAM), (tcp, socket.SOCK_STREAM)):
        assert len(set(ports)) == len(ports) == 100
        assert all(transport.PICK_FLOOR <= p < low for p in ports), ports
        s = socket.socket(socket.AF_INET, kind)
        try:
            s.bind((LOOPBACK, ports[-1]))  # still free: nothing held it
        finally:
            s.close()


def test_msv_hil_ports_narrows_the_pick_and_a_malformed_one_is_refused_by_name(monkeypatch, tmp_path):
    """MSV_HIL_PORTS=LOW-HIGH (docs/interfaces.md): every free port is picked there, by the tests
    and by msv-hil for its children; a malformed range is an error naming the variable, before
    any process starts."""
    from bridge.link import transport
    monkeypatch.setenv(transport.PORTS_ENV, "24950-24999")
    ports = free_udp_ports(5) + transport.free_tcp_ports(5)
    assert all(24950 <= p <= 24999 for p in ports), ports
    for bad in ("24950", "a-b", "24999-24950", "80-90", "24950-70000"):
        monkeypatch.setenv(transport.PORTS_ENV, bad)
        with pytest.raises(OSError, match=f"{transport.PORTS_ENV}={bad!r}: expected LOW-HIGH"):
            free_udp_ports(1)
    r = subprocess.run([sys.executable, "-m", "bridge.cli", "run", "paper", "--no-gcs", "--duration", "2",
                        "--settle-time", "1", "--compare", "none", "--out", str(tmp_path / "out")],
                       capture_output=True, text=True, timeout=120)  # MSV_HIL_PORTS is still the last bad one
    assert r.returncode == 2, r.stderr
    assert f"msv-hil: [Errno 22] {transport.PORTS_ENV}='24950-70000': expected LOW-HIGH" in r.stderr
    assert not (tmp_path / "out").exists()  # bad input leaves nothing behind (docs/cli.md)
