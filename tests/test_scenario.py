"""Scenario files: every packaged one loads; a bad one names the file and the key, and nothing runs."""
from __future__ import annotations

import subprocess
import sys

import pytest

from bridge.config import ConfigError
from bridge.scenario import load, packaged_names, resolve


def test_packaged_scenarios_load():
    names = packaged_names()
    assert {"paper", "cs2-realistic"} <= set(names)
    for n in names:
        sc = load(n)
        assert sc.samples > 0 and sc.bounds_u[0] < 0 < sc.bounds_u[1]


def _variant(tmp_path, old: str, new: str):
    text = resolve("paper").read_text()
    assert old in text
    p = tmp_path / "bad.toml"
    p.write_text(text.replace(old, new, 1))
    return p


@pytest.mark.parametrize("old,new,key", [
    ("tau_u_minus = -100.0", "tau_u_minus = 5.0", "actuators.tau_u_minus"),
    ("tau_u_plus = 200.0", "tau_u_plus = -1.0", "actuators.tau_u_plus"),
    ("tau_r_minus = -10.0", "", "actuators.tau_r_minus"),
    ("dt = 0.01", "dt = 0.0", "scenario.dt"),
    ("dt = 0.01", "dt = \"fast\"", "scenario.dt"),
    ("dt = 0.01", "dtt = 0.01", "scenario.dtt"),
    ("coefficients = \"B\"", "coefficients = \"C\"", "plant.coefficients"),
    ("[actuators]", "[plant.overrides]\nm = -23.8\n[actuators]", "plant.overrides.m"),
    ("kind = \"circle\"", "kind = \"spiral\"", "reference.kind"),
    ("radius = 5.0", "radius = 5.0\nradiuss = 1", "reference.radiuss"),
    ("[reference]", "[controller]\nk11 = -1.0\n[reference]", "controller"),
])
def test_bad_scenario_names_file_and_key(tmp_path, old, new, key):
    p = _variant(tmp_path, old, new)
    with pytest.raises(ConfigError) as err:
        load(p)
    assert str(p) in str(err.value)
    assert key in str(err.value)


def test_bad_scenario_exits_2_and_writes_nothing(tmp_path):
    p = _variant(tmp_path, "tau_u_minus = -100.0", "tau_u_minus = 5.0")
    out = tmp_path / "out"
    r = subprocess.run([sys.executable, "-m", "bridge.cli", "run", str(p), "--out", str(out),
                        "--transport", "inprocess"], capture_output=True, text=True)
    assert r.returncode == 2
    assert "actuators.tau_u_minus" in r.stderr and str(p) in r.stderr
    assert not (out / "metrics.json").exists()
