"""The ground-station cost benchmark runs and says the link costs the loop next to nothing."""
from __future__ import annotations

from bridge.benchmarks.gcs import CASES, lockstep_with_and_without_gcs


def test_gcs_benchmark_side_by_side():
    r = lockstep_with_and_without_gcs(duration=10.0, repeats=1)
    assert set(r["steps_per_s"]) == set(CASES) and all(v > 100 for v in r["steps_per_s"].values())
    attached = r["runs"]["gcs_attached"][0]
    assert attached["client_messages"] > 0  # the ground station really was fed
    assert r["runs"]["no_gcs"][0]["gcs_frames_sent"] is None
    # serving the link takes a small share of the loop's time (about 0.3 % measured here, more in short runs)
    assert 0 < r["gcs_service_share"]["gcs_attached"] < 0.05
