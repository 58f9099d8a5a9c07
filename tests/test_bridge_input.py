"""msv-bridge with the run key takes only the run's own frames: a local process injecting
frames with the run's system id, unsigned or signed with another key (tests/hostile.py:
telemetry 50 m off and 0.9 s ahead, full-surge set-points, heartbeats, wrongly signed
frames), gets nothing published; every one it sent that reached the bridge is counted as a
bad signature. The run's frames, signed as the plant's tap and the autopilot's stream sign
them, are all published."""
from __future__ import annotations

import json
import time

from bridge.link.transport import Tap, free_tcp_ports, socket_queue
from bridge.link.wire import AUTOPILOT_COMPONENT, FEED_LINK_ID, PLANT_COMPONENT, Codec, mavlink, run_key
from bridge.telemetry.session import loopback
from tests.procs import Procs

N = 50


def test_the_bridge_publishes_the_runs_signed_frames_only(tmp_path):
    with Procs() as procs, run_key(tmp_path) as key_file:
        key = bytes.fromhex(key_file.read_text())
        bridge = procs.start("bridge.telemetry.publisher", "--listen", loopback(free_tcp_ports(1)[0]),
                             "--system-ids", "1", "--signing-key", str(key_file), "--queue", "1000000",
                             "--stats", str(tmp_path / "bridge.json"))
        port = int(bridge.wait_for("READY").split()[1])
        hostile = procs.start("tests.hostile", "--port", str(port), "--seconds", "0.5")
        hostile.wait_for("READY")
        plant = Codec(1, PLANT_COMPONENT)  # the plant's link codec, signed as on a UDP run
        plant.sign(key)
        tap = Tap(port, 1, key)  # its stamps signed on the tap's own link id
        feed = Codec(0, 0)
        feed.sign(key, link_id=FEED_LINK_ID)  # the autopilot's stream to the bridge
        autopilot = Codec(1, AUTOPILOT_COMPONENT)  # its ground-station frames: unsigned, the feed signs them
        sent = json.loads(hostile.wait_for("DONE").split(" ", 1)[1])
        while socket_queue(port)[0]:  # the bridge has read what the kernel queued of the flood ...
            time.sleep(0.01)
        # ... so the run's frames are not dropped at a full socket (which would say nothing of the bridge)
        for i in range(N):
            tap.send(plant.odometry(1000 * i, (1.0, 2.0, 0.5, 0.3, 0.0, 0.1)))
            feed_frame = feed.signed_copy(autopilot.heartbeat(mavlink.MAV_TYPE_SURFACE_BOAT,
                                                               mavlink.MAV_AUTOPILOT_GENERIC, custom_mode=10))
            tap.sock.sendto(feed_frame, tap.dest)
        bridge.stop()
        tap.close()
    stats = json.loads((tmp_path / "bridge.json").read_text())
    assert sum(sent.values()) > 1000
    assert stats["published"] == {"msv/1/state": N, "msv/1/heartbeat": N}
    assert stats["rejected"]["bad signature"] > 0
    assert set(stats["rejected"]) <= {"bad signature", "MAVLink 1", "bad prefix", "bad crc", "bad length", "truncated",
                                       "malformed", "bad flags", "unknown message id"}
