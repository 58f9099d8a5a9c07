"""MAVLink 2 signing with a key file: autopilot and plant sign what they send and refuse
unsigned or wrongly signed commands, set-points and parameter writes, and count them."""
from __future__ import annotations

import json
import os

from bridge.link.wire import Codec, load_signing_key, read_telemetry
from tests.gcs_helpers import command, connect, mavutil, start_boat, start_signed_plant, wait_for
from tests.procs import Procs

mavlink = mavutil.mavlink


def _key_file(tmp_path):
    path = tmp_path / "signing.key"
    path.write_text("correct horse battery staple\n")
    return path


def test_unsigned_arm_and_parameter_write_change_nothing_signed_ones_work(tmp_path):
    key_file = _key_file(tmp_path)
    key = load_signing_key(key_file)
    with Procs() as procs:
        gcs_port, ap, plant, _ = start_boat(procs, tmp_path, "--disarmed", "--signing-key", str(key_file),
                                            plant_args=("--signing-key", str(key_file)))
        conn, hb = connect(gcs_port)  # reading needs no key
        assert hb.get_header().incompat_flags & mavlink.MAVLINK_IFLAG_SIGNED  # the boat signs what it sends
        assert not hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED

        conn.mav.command_long_send(1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
        conn.mav.param_set_send(1, 1, b"BS_K11", 0.5, mavlink.MAV_PARAM_TYPE_REAL32)
        conn.mav.param_request_read_send(1, 1, b"BS_K11", -1)  # reads are allowed unsigned: answered
        assert abs(wait_for(conn, "PARAM_VALUE", lambda m: m.param_id == "BS_K11").param_value - 0.1) < 1e-7
        first = wait_for(conn, "HEARTBEAT")
        later = wait_for(conn, "HEARTBEAT")  # sent after the refused arm had been read
        for m in (first, later):
            assert not m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED

        wrong = os.urandom(32)
        conn.setup_signing(wrong, sign_outgoing=True)
        conn.mav.command_long_send(1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
        conn.mav.signing.secret_key = key  # now the right key
        conn.mav.signing.stream_timestamps.clear()
        assert command(conn, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == mavlink.MAV_RESULT_ACCEPTED
        wait_for(conn, "HEARTBEAT", lambda m: m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
        conn.mav.param_set_send(1, 1, b"BS_K11", 0.5, mavlink.MAV_PARAM_TYPE_REAL32)
        assert wait_for(conn, "PARAM_VALUE", lambda m: m.param_id == "BS_K11").param_value == 0.5
        ap.stop()
        plant.stop()
    gcs = json.loads((tmp_path / "ap" / "autopilot.json").read_text())["gcs"]
    assert gcs["rejected"]["bad signature"] == 3  # unsigned arm, unsigned write, wrongly signed arm
    assert gcs["parameter_writes"] == 1
    plant_info = json.loads((tmp_path / "plant" / "plant.json").read_text())["plant"]
    assert plant_info["setpoints_applied"] > 0 and not plant_info["rejected"]  # the signed plant link works


def test_plant_refuses_an_unsigned_setpoint_and_applies_a_signed_one(tmp_path):
    key_file = _key_file(tmp_path)
    key = load_signing_key(key_file)
    signed, unsigned = Codec(1, 1), Codec(1, 1)
    signed.sign(key)
    with Procs() as procs:
        plant, link = start_signed_plant(procs, tmp_path, key_file)

        def samples(n):
            """The next n telemetry samples; each must carry a valid signature (the codec refuses others)."""
            out = []
            while len(out) < n:
                data = link.recv(5.0)
                assert data is not None, "no telemetry from the plant"
                out += [read_telemetry(m) for m in signed.decode(data) if m.get_type() == "ODOMETRY"]
            return out

        t_us = samples(1)[-1].time_usec
        link.send(unsigned.setpoint(t_us, -1000.0, 0.0, 1000.0, 100.0, False))  # full astern, unsigned
        after = samples(50)
        assert all(s.state[3] > -0.05 for s in after)  # surge speed: not driven astern
        link.send(signed.setpoint(after[-1].time_usec, 1000.0, 0.0, 1000.0, 100.0, False))  # full ahead, signed
        assert any(s.state[3] > 0.3 for s in samples(200))
        plant.stop()
    link.close()
    info = json.loads((tmp_path / "plant" / "plant.json").read_text())["plant"]
    assert info["setpoints_applied"] == 1
    assert info["rejected"] == {"bad signature": 1}
    assert signed.rejected == {}  # every telemetry frame was signed with the key
