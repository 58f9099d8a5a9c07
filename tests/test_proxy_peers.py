"""The fault proxy takes datagrams from its two peers only: a hostile local process
(tests/hostile.py) flooding both of its ports gets nothing forwarded and nothing counted;
`--admit PORT` lets one more sender in (the fuzzer of tests/test_fuzz.py), filtered.
Line noise (`--ber`) costs the damaged frames only."""
from __future__ import annotations

import json
import socket

from bridge.link.faultproxy import Direction, Faults
from bridge.link.transport import LOOPBACK, UdpLink, free_udp_ports
from bridge.link.wire import AUTOPILOT_COMPONENT, PLANT_COMPONENT, Codec
from tests.procs import Procs

N = 200


def _proxy(procs, tmp_path, *extra):
    plant_port, ap_port, plant_side, ap_side = free_udp_ports(4)
    proxy = procs.start("bridge.link.faultproxy", "--plant-port", str(plant_port), "--autopilot-port", str(ap_port),
                        "--plant-side-port", str(plant_side), "--autopilot-side-port", str(ap_side),
                        "--stats", str(tmp_path / "faults.json"), *extra)
    proxy.wait_for("READY")
    return proxy, UdpLink(plant_port, plant_side), UdpLink(ap_port, ap_side)  # the test is both peers


def _relay(src: UdpLink, dst: UdpLink, tag: bytes, n: int) -> list[bytes]:
    """Send n tagged datagrams from src; what dst receives until the last of them is in."""
    got = []
    for i in range(n):
        src.send(tag + b"%d" % i)
    last = tag + b"%d" % (n - 1)
    while not got or got[-1] != last:
        data = dst.recv(10.0)
        assert data is not None, f"{tag!r}: the proxy forwarded {len(got)} datagrams, then nothing"
        got.append(data)
    return got


def test_a_hostile_flood_into_both_proxy_ports_is_not_forwarded_nor_counted(tmp_path):
    with Procs() as procs:
        proxy, plant, ap = _proxy(procs, tmp_path)
        ports = [str(plant.peer[1]), str(ap.peer[1])]
        hostile = procs.start("tests.hostile", "--port", ports[0], "--port", ports[1], "--seconds", "1.5")
        hostile.wait_for("READY")
        to_ap = _relay(plant, ap, b"P", N)  # while the flood goes on
        to_plant = _relay(ap, plant, b"A", N)
        sent = json.loads(hostile.wait_for("DONE").split(" ", 1)[1])
        to_ap += _relay(plant, ap, b"P-after-", 1)  # the proxy's queues read to their end
        to_plant += _relay(ap, plant, b"A-after-", 1)
        proxy.stop()
    plant.close()
    ap.close()
    assert sum(sent.values()) > 1000  # the flood was real
    assert to_ap == [b"P%d" % i for i in range(N)] + [b"P-after-0"]  # the plant's, and nothing else
    assert to_plant == [b"A%d" % i for i in range(N)] + [b"A-after-0"]
    stats = json.loads((tmp_path / "faults.json").read_text())
    assert stats["plant_to_autopilot"]["received"] == stats["autopilot_to_plant"]["received"] == N + 1


def test_an_admitted_port_gets_in_and_any_other_is_dropped_and_counted(tmp_path):
    admitted, other = (socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(2))
    for s in (admitted, other):
        s.bind((LOOPBACK, 0))
    with Procs() as procs:
        proxy, plant, ap = _proxy(procs, tmp_path, "--admit", str(admitted.getsockname()[1]))
        other.sendto(b"stranger", plant.peer)
        admitted.sendto(b"fuzz", plant.peer)  # into the plant's side: on to the autopilot
        assert ap.recv(10.0) == b"fuzz"
        assert _relay(plant, ap, b"P", 3) == [b"P0", b"P1", b"P2"]
        proxy.stop()
    for s in (admitted, other, plant, ap):
        s.close()
    stats = json.loads((tmp_path / "faults.json").read_text())
    assert stats["plant_to_autopilot"]["received"] == 4 and stats["plant_to_autopilot"]["foreign"] == 1


def test_line_noise_flips_bits_at_the_rate_asked_seeded():
    faults = Faults(ber=1e-4, seed=5)
    a, b = Direction(faults, "x"), Direction(faults, "x")
    data = bytes(1250)  # 10,000 bits
    noisy = [a.noise(data) for _ in range(100)]
    assert noisy == [b.noise(data) for _ in range(100)]  # seeded
    flipped = sum(bin(x).count("1") for d in noisy for x in d)
    assert flipped == a.counts["bits flipped"] and 70 <= flipped <= 130  # 100 expected (1e6 bits)
    assert a.counts["corrupted"] == sum(d != data for d in noisy)
    assert Direction(Faults(), "x").noise(data) is data


def test_a_noisy_signed_link_loses_the_damaged_frames_only(tmp_path):
    """Line noise at 2e-4 (a flipped bit in about one 258-byte datagram in three): every damaged
    datagram is refused, every intact one taken; before the signing fix one flipped bit
    in a timestamp locked the stream out for good."""
    key = bytes(range(32))
    with Procs() as procs:
        proxy, plant, ap = _proxy(procs, tmp_path, "--ber", "2e-4", "--seed", "2")
        tx, rx = Codec(1, PLANT_COMPONENT), Codec(1, AUTOPILOT_COMPONENT, v2_only=True)
        tx.sign(key)
        rx.sign(key)
        taken, n = 0, 1000
        for i in range(n):
            plant.send(tx.odometry(1000 * i, (1.0, 2.0, 0.5, 0.3, 0.0, 0.1)))
            data = ap.recv(10.0)
            assert data is not None
            taken += len(rx.decode(data))
        proxy.stop()
    plant.close()
    ap.close()
    corrupted = json.loads((tmp_path / "faults.json").read_text())["plant_to_autopilot"]["corrupted"]
    assert 100 <= corrupted <= n - 100
    assert taken == n - corrupted
    assert sum(rx.rejected.values()) == corrupted
