"""The recording's Foxglove channels and MCAP layout, in process (msv-log's TelemetryLog and the
scene it draws with, fed samples as the bridge publishes them): rates on real-time recordings,
one transform channel per vessel, every Foxglove message valid against Foxglove's published JSON
Schemas, and a chunked, indexed MCAP with its run record that a time-window query reads a small
part of. Cheap: no process, no sleep."""
from __future__ import annotations

import json
import time
from pathlib import Path

import pytest
from mcap.reader import make_reader

from bridge.scenario import load
from bridge.telemetry.logger import TelemetryLog
from bridge.telemetry.scene import Scene
from tests import foxglove_json

JSON = "application/json"


def sample(kind: str, sysid: int, seq: int, t_sim: float | None, **fields) -> bytes:
    """A sample as msv-bridge publishes it (envelope and fields)."""
    return json.dumps({"seq": seq, "sysid": sysid, "compid": 197, "msg": kind.upper(), "t_wall": time.time(),
                       "t_sim": t_sim, "t_plant_wall": None, **fields}).encode()


def state(sysid: int, k: int, t_sim: float) -> bytes:
    return sample("odometry", sysid, k, t_sim, x=0.1 * k, y=0.05 * k, psi=0.01 * k, u=1.0, v=0.0, r=0.0)


def read_all(path: Path):
    with open(path, "rb") as f:
        return list(make_reader(f).iter_messages(log_time_order=False))


def test_realtime_recording_keeps_its_foxglove_channels_at_20_hz():
    """Real time: log_time is the receipt time and the first state's t_sim is 0.0 (a time, not a
    missing one); 30 s of 100 Hz states give fix, pose and tf every 50 ms, track every 0.5 s."""
    scene = Scene(load("paper"), every=0.05)
    t0 = time.time_ns()
    stamps: dict[str, list[int]] = {}
    for k in range(3000):
        s = json.loads(state(1, k, k * 0.01))
        for topic, _ in scene.messages("msv/1/state", s, t0 + k * 10_000_000 + (k * 7919) % 3_000_000):
            stamps.setdefault(topic, []).append(k)
    for topic in ("/msv/1/fix", "/msv/1/pose", "/msv/1/tf"):
        assert stamps[topic] == list(range(0, 3000, 5)), topic  # 600 in 30 s: 20 Hz exactly
    assert stamps["/msv/1/track"] == list(range(0, 3000, 50))


@pytest.fixture(scope="module")
def fleet_log(tmp_path_factory):
    """Three lockstep vessels on simulated time, each at its own pace (interleaved as they arrive),
    with an event each and the autopilot's tracking error."""
    out = tmp_path_factory.mktemp("fleet")
    log = TelemetryLog(out, sim_time=True, scene=Scene(load("paper"), every=0.05),
                       run={"scenario": "paper", "controller": "paper", "seed_disturbance": "7",
                            "command": "msv-hil run paper"}, scenario_file=load("paper").file)
    for k in range(600):
        for sysid, pace in ((1, 1.0), (2, 0.6), (3, 0.3)):
            n = int(k * pace)
            log.write(f"msv/{sysid}/state", JSON, state(sysid, k, n * 0.01), time.time_ns())
        if k == 300:
            for sysid in (1, 2, 3):
                log.write(f"msv/{sysid}/event", JSON, sample("statustext", sysid, 0, None, text="WATCHDOG tripped",
                                                                 severity="MAV_SEVERITY_CRITICAL"), time.time_ns())
                log.write(f"msv/{sysid}/tracking/TRK_ERR", JSON,
                          sample("named_value_float", sysid, 0, 3.0, value=0.25), time.time_ns())
    log.close()
    return out / "telemetry.mcap"


def test_fleet_has_one_transform_channel_per_vessel_each_monotonic(fleet_log):
    times: dict[str, list[int]] = {}
    for schema, channel, m in read_all(fleet_log):
        times.setdefault(channel.topic, []).append(m.log_time)
    assert "/tf" not in times
    for sysid in (1, 2, 3):
        for topic in (f"/msv/{sysid}/tf", f"/msv/{sysid}/tf_static", f"/msv/{sysid}/fix"):
            assert len(times[topic]) >= 4 and times[topic] == sorted(times[topic]), topic
    for topic, t in times.items():  # every channel of the file, each vessel on its own clock
        assert t == sorted(t), topic


def test_every_foxglove_message_fits_foxglove_json_schemas(fleet_log):
    checked = set()
    for schema, channel, m in read_all(fleet_log):
        if channel.message_encoding == "protobuf":
            foxglove_json.validate(schema.name, schema.data, m.data)
            checked.add(schema.name)
    assert checked == {"foxglove.LocationFix", "foxglove.PoseInFrame", "foxglove.FrameTransform",
                       "foxglove.SceneUpdate", "foxglove.Log"}


def test_mcap_has_indexes_a_run_record_the_scenario_and_units(fleet_log):
    with open(fleet_log, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary.chunk_indexes and all(ci.message_index_offsets for ci in summary.chunk_indexes)
        assert summary.statistics.message_count == sum(1 for _ in reader.iter_messages())
        (record,) = [m for m in reader.iter_metadata() if m.name == "msv-hil run"]
        (attachment,) = list(reader.iter_attachments())
        trk = [s for s in summary.schemas.values() if s.name == "msv.tracking.TRK_ERR"]
    assert record.metadata["scenario"] == "paper" and record.metadata["controller"] == "paper"
    assert record.metadata["seed_disturbance"] == "7" and record.metadata["command"] == "msv-hil run paper"
    assert record.metadata["version"] and "logger_command" in record.metadata
    assert attachment.name == Path(load("paper").file).name
    assert attachment.data == Path(load("paper").file).read_bytes()
    assert json.loads(trk[0].data)["properties"]["value"]["unit"] == "m"


class CountingFile:
    """A file object that counts the bytes read through it."""

    def __init__(self, f):
        self.f = f
        self.read_bytes = 0

    def read(self, n=-1):
        data = self.f.read(n)
        self.read_bytes += len(data)
        return data

    def __getattr__(self, name):
        return getattr(self.f, name)


def test_ten_second_window_of_a_200_s_recording_reads_under_a_quarter_of_it(tmp_path):
    log = TelemetryLog(tmp_path, sim_time=True, scene=Scene(load("paper"), every=0.05))
    for k in range(20000):  # 200 s at 100 Hz, flushed every 0.5 s of samples as msv-log does in real time
        log.write("msv/1/state", JSON, state(1, k, k * 0.01), time.time_ns())
        if k % 50 == 49:
            log.flush()
    log.close()
    path = tmp_path / "telemetry.mcap"
    with open(path, "rb") as raw:
        f = CountingFile(raw)
        got = [m.log_time for _, c, m in make_reader(f).iter_messages(
            topics=["msv/1/state"], starting_at=100 * 10**9, ending_before=110 * 10**9)]
    assert got == [10**9 * 100 + 10_000_000 * k for k in range(1000)]
    assert f.read_bytes < path.stat().st_size / 4, (f.read_bytes, path.stat().st_size)
