"""The run's signing key: 0600 in a 0700 folder under any umask; a folder left by a launcher
killed with kill -9 is removed at the next start, one whose launcher runs is kept."""
from __future__ import annotations

import os
import stat

import pytest

from bridge.link.wire import load_signing_key, remove_stale_keys, run_key
from tests.gcs_helpers import ROOT
from tests.procs import Procs


@pytest.mark.parametrize("umask", [0o000, 0o022, 0o077, 0o277])
def test_the_key_file_is_0600_whatever_the_umask(tmp_path, umask):
    old = os.umask(umask)
    try:
        with run_key(tmp_path) as path:
            assert stat.S_IMODE(path.stat().st_mode) == 0o600
            assert stat.S_IMODE(path.parent.stat().st_mode) == 0o700
            assert len(load_signing_key(path)) == 32
        assert not path.parent.exists()
    finally:
        os.umask(old)


def test_a_killed_launchers_key_folder_goes_at_the_next_start_a_running_ones_stays(tmp_path):
    with Procs() as procs:
        killed = procs.start("tests.keyholder", str(tmp_path), cwd=ROOT)
        running = procs.start("tests.keyholder", str(tmp_path), cwd=ROOT)
        left = killed.wait_for("KEY").split()[1]
        kept = running.wait_for("KEY").split()[1]
        killed.kill9()  # no finally runs: the folder stays
        assert os.path.exists(left)
        with run_key(tmp_path) as mine:
            assert not os.path.exists(left)
            assert os.path.exists(kept) and mine.exists()
        assert remove_stale_keys(tmp_path) == []  # the running one's is not stale
        (tmp_path / "msv-hil-key-12345678").mkdir()  # named as before (no pid): not ours to judge
        running.kill9()
        assert [p.name for p in remove_stale_keys(tmp_path)] == [os.path.basename(os.path.dirname(kept))]
    assert (tmp_path / "msv-hil-key-12345678").is_dir()
