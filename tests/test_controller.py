"""Backstepping law, LOS-PID baseline, Autopilot variants, parameters, import hygiene.

Closed-loop checks use a crude stand-in plant written here (first-order surge and yaw,
damped sway, kinematics eq. (5), the erf saturation of eq. (4)); plant_sim is never
imported by these tests.
"""
from __future__ import annotations

import ast
import dataclasses
import math
import re
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from autopilot.backstepping import BacksteppingController
from autopilot.los_pid import LosPid
from autopilot.params import PARAM_CLASSES, BacksteppingGains, LosPidParams, RbfParams, TriggerParams
from autopilot.reference import Circle, Sinusoid, StraightLine, make_reference
from autopilot.variants import VARIANTS, Autopilot, make_autopilot

ROOT = Path(__file__).resolve().parents[1]
BOUNDS_U = (-100.0, 200.0)
BOUNDS_R = (-10.0, 20.0)


# ----------------------------------------------------------------------------- stand-in plant
def _sat(phi: float, lo: float, hi: float) -> float:
    tm = hi if phi >= 0 else lo
    return tm * math.erf(math.sqrt(math.pi) / (2 * tm) * phi)


def standin_step(s, tau_u, tau_r, h, bounds_u=BOUNDS_U, bounds_r=BOUNDS_R):
    """Euler step of a crude boat: not CyberShip II, only enough dynamics to close the loop."""
    x, y, psi, u, v, r = s
    tu = _sat(tau_u, *bounds_u)
    tr = _sat(tau_r, *bounds_r)
    du = (tu - (0.7 + 1.3 * abs(u) + 5.9 * u * u) * u) / 25.8
    dv = (-(0.9 + 36.0 * abs(v)) * v - 25.8 * u * r) / 33.8
    dr = (tr - (1.9 + 0.75 * abs(r)) * r) / 2.76
    return (x + h * (u * math.cos(psi) - v * math.sin(psi)), y + h * (u * math.sin(psi) + v * math.cos(psi)),
            psi + h * r, u + h * du, v + h * dv, r + h * dr)


def run_closed_loop(ap: Autopilot, steps=1000, h=0.05, s0=(0.0, -2.0, 0.0, 0.0, 0.0, 0.0), substeps=5):
    s = s0
    held = (0.0, 0.0)
    outs = []
    for k in range(steps):
        out = ap.step(k * h, s)
        if out is not None:
            held = out
            outs.append(out)
        for _ in range(substeps):
            s = standin_step(s, held[0], held[1], h / substeps)
    return s, outs


@pytest.mark.parametrize("variant", VARIANTS)
def test_each_variant_runs_1000_steps(variant):
    ref = Circle(5.0, 0.3)
    ap = make_autopilot(variant, ref, bounds_u=(-2.0, 4.0), bounds_r=(-1.5, 3.0))
    s, outs = run_closed_loop(ap)
    assert all(math.isfinite(v) for v in s)
    assert all(math.isfinite(a) and math.isfinite(b) for a, b in outs)
    assert all(math.isfinite(v) for v in ap.omega + ap.held)
    assert ap.steps == 1000
    assert 1 <= ap.transmissions <= ap.steps
    assert ap.events_u <= ap.steps and ap.events_r <= ap.steps
    assert max(ap.events_u, ap.events_r) <= ap.transmissions <= ap.events_u + ap.events_r
    assert len(outs) == ap.transmissions
    if variant == "periodic":
        assert ap.transmissions == ap.events_u == ap.events_r == 1000
    else:
        assert ap.transmissions < 1000
    sig = ap.signals
    for key in ("x_r", "y_r", "psi_star", "u_star", "r_star", "x_e", "y_e", "psi_e", "u_e", "r_e", "dhat_u",
                "dhat_r", "W_u_norm", "W_r_norm"):
        assert math.isfinite(sig[key]), key


@pytest.mark.parametrize("variant", ["paper", "no-sat-comp", "los-pid"])
def test_stand_in_closed_loop_reduces_error(variant):
    ref = StraightLine((0.0, 0.0), 0.0, 0.3)
    ap = make_autopilot(variant, ref)
    s, _ = run_closed_loop(ap, steps=1200, s0=(0.0, -2.0, 0.0, 0.0, 0.0, 0.0))
    xr, yr, *_ = ref(1200 * 0.05)
    assert math.hypot(s[0] - xr, s[1] - yr) < 0.5      # started 2 m off the line


def test_step_returns_command_only_on_events():
    ap = make_autopilot("paper", Circle(5.0, 0.3))
    s = (0.0, -1.0, 0.0, 0.0, 0.0, 0.0)
    first = ap.step(0.0, s)
    assert first is not None and ap.fired_u and ap.fired_r and ap.held == first
    assert ap.transmissions == 1
    # first call integrates nothing (dt = 0): adaptive states untouched
    assert all(w == 0.0 for w in ap.controller.W_u) and ap.controller.dhat_u == 0.0
    for k in range(1, 200):
        held_before = ap.held
        out = ap.step(k * 0.05, s)
        if out is None:
            assert ap.held == held_before and not (ap.fired_u or ap.fired_r)
        else:
            assert ap.fired_u or ap.fired_r
            assert out[0] == (ap.omega[0] if ap.fired_u else held_before[0])
            assert out[1] == (ap.omega[1] if ap.fired_r else held_before[1])


# ----------------------------------------------------------------------------- the control law
def _controller(**kw):
    gains = kw.pop("gains", BacksteppingGains())
    return BacksteppingController(gains, RbfParams(), kw.pop("reference", Circle(5.0, 0.3)),
                                  saturation_aware=kw.pop("saturation_aware", True),
                                  bounds_u=BOUNDS_U, bounds_r=BOUNDS_R)


@pytest.mark.parametrize("aware", [True, False])
def test_phi_r_correction_minus_psi_e(aware):
    """eq. (17) as corrected: at psi_e != 0 and r_e = 0 (W = 0, dhat = 0, first sample so
    r*' = 0) phi_r reduces to -m_r psi_e; the paper's printed '- psi*'' would give 0."""
    ref = StraightLine((0.0, 0.0), 0.0, 0.3)
    state = (0.0, 0.0, 0.8, 0.3, 0.0, 0.0)           # on the line, heading 0.8 rad off
    probe = _controller(reference=ref, saturation_aware=aware)
    probe.compute(0.0, state, 0.0, (0.0, 0.0))
    sig = probe.signals
    psi_e, r_star = sig["psi_e"], sig["r_star"]
    assert psi_e == pytest.approx(0.8)
    assert sig["r_star_dot"] == 0.0 and sig["u_star_dot"] == 0.0
    ctrl = _controller(reference=ref, saturation_aware=aware)
    _, phi_r = ctrl.compute(0.0, state[:5] + (r_star,), 0.0, (0.0, 0.0))
    assert ctrl.signals["r_e"] == pytest.approx(0.0, abs=1e-15)
    assert phi_r == pytest.approx(-ctrl.gains.m_r * psi_e, rel=1e-12)


def test_phi_u_at_zero_errors_is_zero():
    ref = StraightLine((0.0, 0.0), 0.0, 0.3)
    ctrl = _controller(reference=ref)
    phi_u, phi_r = ctrl.compute(0.0, (0.0, 0.0, 0.0, 0.3, 0.0, 0.0), 0.0, (0.0, 0.0))
    assert ctrl.signals["u_e"] == pytest.approx(0.0, abs=1e-15)
    assert phi_u == pytest.approx(0.0, abs=1e-12) and phi_r == pytest.approx(0.0, abs=1e-12)


def test_alpha_zero_holds_heading_no_nan():
    ref = StraightLine((1.0, 2.0), 0.0, 0.0)     # a fixed point: p_r' = 0
    ctrl = _controller(reference=ref)
    for k in range(20):                           # boat sits on it, v = 0: alpha = 0 exactly
        phi = ctrl.compute(k * 0.05, (1.0, 2.0, 0.7, 0.0, 0.0, 0.0), 0.0 if k == 0 else 0.05, (0.0, 0.0))
        assert all(math.isfinite(p) for p in phi)
        sig = ctrl.signals
        assert sig["u_star_c"] == 0.0
        assert sig["psi_star_c"] == pytest.approx(0.7)    # held: the measured heading
        assert all(math.isfinite(v) for v in sig.values())
    # alpha passes through zero later: the previous psi* is held, not atan2(0, 0) = 0
    ctrl2 = _controller(reference=ref)
    ctrl2.compute(0.0, (0.0, 2.0, 0.0, 0.0, 0.0, 0.0), 0.0, (0.0, 0.0))  # 1 m south: psi* = 0 (North)
    ctrl2.compute(0.05, (1.0, 3.0, 0.0, 0.0, 0.0, 0.0), 0.05, (0.0, 0.0))  # 1 m east: psi* = -pi/2
    ctrl2.compute(0.10, (1.0, 2.0, 0.0, 0.0, 0.0, 0.0), 0.05, (0.0, 0.0))  # on it: alpha = 0
    assert ctrl2.signals["psi_star_c"] == pytest.approx(-math.pi / 2)


def test_psi_e_wrapped():
    ref = StraightLine((0.0, 0.0), math.pi, 0.3)   # reference heads South: psi* = pi
    ctrl = _controller(reference=ref)
    for psi in (-3.1, 3.1, 100.0, -1e7):
        ctrl.compute(0.0, (0.0, 0.0, psi, 0.3, 0.0, 0.0), 0.0, (0.0, 0.0))
        assert -math.pi < ctrl.signals["psi_e"] <= math.pi


finite = st.floats(allow_nan=False, allow_infinity=False)
states = st.tuples(finite, finite, finite, finite, finite, finite)
modest = st.floats(-1e3, 1e3, allow_nan=False)


@settings(max_examples=300, deadline=None)
@given(seq=st.lists(st.tuples(states, st.floats(0.0, 10.0), st.tuples(finite, finite)), min_size=1, max_size=8),
       aware=st.booleans(), t=st.floats(-1e6, 1e6))
def test_bounded_finite_output_for_finite_input(seq, aware, t):
    ctrl = _controller(saturation_aware=aware)
    lim_u = ctrl.gains.phi_clip * 200.0
    lim_r = ctrl.gains.phi_clip * 20.0
    for state, dt, held in seq:
        phi_u, phi_r = ctrl.compute(t, state, dt, held)
        assert math.isfinite(phi_u) and math.isfinite(phi_r)
        assert abs(phi_u) <= lim_u and abs(phi_r) <= lim_r
        t += dt
    assert all(math.isfinite(w) for w in ctrl.W_u + ctrl.W_r)
    assert math.isfinite(ctrl.dhat_u) and math.isfinite(ctrl.dhat_r)


@settings(max_examples=100, deadline=None)
@given(seq=st.lists(st.tuples(st.tuples(modest, modest, modest, modest, modest, modest), st.floats(0.0, 1.0)),
                    min_size=1, max_size=30))
def test_los_pid_bounded_finite_output(seq):
    ctrl = LosPid(LosPidParams(), Sinusoid(1.0, 10.0, 0.3), BOUNDS_U, BOUNDS_R)
    t = 0.0
    for state, dt in seq:
        phi_u, phi_r = ctrl.compute(t, state, dt, (0.0, 0.0))
        assert math.isfinite(phi_u) and math.isfinite(phi_r)
        assert abs(phi_u) <= 1000.0 and abs(phi_r) <= 100.0
        t += dt


def test_non_finite_input_returns_last_output():
    ctrl = _controller()
    good = ctrl.compute(0.0, (0.0, 0.0, 0.0, 0.1, 0.0, 0.0), 0.0, (0.0, 0.0))
    for bad in ((math.nan, 0, 0, 0, 0, 0), (0, 0, math.inf, 0, 0, 0), (0, 0, 0, 0, 0, -math.inf)):
        assert ctrl.compute(0.1, bad, 0.1, (0.0, 0.0)) == good
    assert ctrl.compute(math.nan, (0.0, 0.0, 0.0, 0.1, 0.0, 0.0), 0.1, (0.0, 0.0)) == good
    assert ctrl.faults == 4
    ap = make_autopilot("paper", Circle(5.0, 0.3))
    ap.step(0.0, (0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
    ap.step(0.05, (math.nan,) * 6)
    assert all(math.isfinite(v) for v in ap.held + ap.omega)


def test_weights_bounded_by_leakage():
    """Exact ZOH integration of eq. (18): each weight stays within max(|W(0)|, 1/lambda)."""
    gains = BacksteppingGains(gamma_wu=50.0, lambda_wu=2.0, gamma_wr=50.0, lambda_wr=0.5)
    ctrl = _controller(gains=gains, reference=Circle(5.0, 0.3))
    for k in range(300):
        ctrl.compute(k * 0.5, (20.0 * math.sin(k), 10.0, k * 0.3, 3.0 * math.cos(k), 1.0, -2.0 * math.sin(2 * k)),
                     0.0 if k == 0 else 0.5, (50.0 * math.sin(k), -5.0))
    assert max(abs(w) for w in ctrl.W_u) <= 1 / 2.0 + 1e-12
    assert max(abs(w) for w in ctrl.W_r) <= 1 / 0.5 + 1e-12
    assert max(abs(w) for w in ctrl.W_u) > 0.01  # it did adapt


def test_adaptive_law_first_order_matches_euler():
    """For a small step the exact update equals the explicit Euler step of eq. (18)-(19)."""
    ctrl = _controller(saturation_aware=False)
    state = (0.0, -1.0, 0.2, 0.1, 0.02, 0.05)
    ctrl.compute(0.0, state, 0.0, (0.0, 0.0))
    W0, d0 = list(ctrl.W_u), ctrl.dhat_u
    dt = 1e-6
    ctrl.compute(dt, state, dt, (0.0, 0.0))
    sig = ctrl.signals
    ue = sig["u_e"]
    S = ctrl.network.activations((0.1, 0.02, 0.05))
    g = ctrl.gains
    euler = [w + dt * g.gamma_wu * (ue * s - g.lambda_wu * abs(ue) * w) for w, s in zip(W0, S)]
    assert ctrl.W_u == pytest.approx(euler, rel=1e-5, abs=1e-15)
    d_euler = d0 + dt * g.gamma_du * (math.tanh(ue / g.w_u) * ue - g.lambda_du * d0)
    assert ctrl.dhat_u == pytest.approx(d_euler, rel=1e-5, abs=1e-18)


def test_saturation_aware_regressor():
    paper = _controller(saturation_aware=True)
    plain = _controller(saturation_aware=False)
    p = RbfParams()
    n = p.n_u * p.n_v * p.n_r
    assert len(plain.W_u) == n and len(paper.W_u) == n + p.n_phi
    # p = held / |tau_M(held)|: +-1 exactly at the asymmetric bounds
    assert paper.normalised_command((200.0, 20.0)) == (1.0, 1.0)
    assert paper.normalised_command((-100.0, -10.0)) == (-1.0, -1.0)
    assert paper.normalised_command((100.0, -5.0)) == (0.5, -0.5)
    assert paper.normalised_command((math.nan, 1e300)) == (0.0, 1e6)
    # the held command changes the paper law's output but not the no-sat-comp one
    st_ = (0.0, -1.0, 0.1, 0.2, 0.0, 0.0)
    outs = {}
    for name, held in (("a", (0.0, 0.0)), ("b", (150.0, 15.0))):
        for aware in (True, False):
            c = _controller(saturation_aware=aware)
            c.compute(0.0, st_, 0.0, held)
            outs[name, aware] = c.compute(0.1, st_, 0.1, held)
    assert outs["a", False] == outs["b", False]
    assert outs["a", True] != outs["b", True]


def test_make_autopilot_variants_and_reference_mapping():
    ap = make_autopilot("paper", {"kind": "circle", "radius": 5.0, "speed": 0.3})
    assert isinstance(ap.controller, BacksteppingController) and ap.controller.saturation_aware
    assert not make_autopilot("no-sat-comp", Circle(5.0, 0.3)).controller.saturation_aware
    assert isinstance(make_autopilot("los-pid", Circle(5.0, 0.3)).controller, LosPid)
    assert type(make_autopilot("periodic", Circle(5.0, 0.3)).trigger_u).__name__ == "PeriodicTrigger"
    assert type(make_autopilot("static-trigger", Circle(5.0, 0.3)).trigger_r).__name__ == "StaticTrigger"
    assert type(make_autopilot("paper", Circle(5.0, 0.3)).trigger_r).__name__ == "DynamicTrigger"
    with pytest.raises(ValueError):
        make_autopilot("pid", Circle(5.0, 0.3))
    with pytest.raises(ValueError):
        make_autopilot("paper", Circle(5.0, 0.3), bounds_u=(1.0, 2.0))
    ap = make_autopilot("paper", make_reference("sinusoid", amplitude=1.0, wavelength=10.0, speed=0.3),
                        gains=BacksteppingGains(k11=0.3), trigger=TriggerParams(dwell=0.5))
    assert ap.controller.gains.k11 == 0.3 and ap.trigger_u.dwell == 0.5


# ----------------------------------------------------------------------------- parameters
_MAV_ID = re.compile(r"^[A-Z][A-Z0-9_]{0,15}$")


def test_params_metadata_and_names():
    names = []
    for cls in PARAM_CLASSES:
        obj = cls()
        for f in dataclasses.fields(cls):
            meta = f.metadata
            assert {"unit", "min", "max", "doc"} <= set(meta), (cls.__name__, f.name)
            assert isinstance(meta["min"], float) and isinstance(meta["max"], float)
            assert meta["doc"], f.name
            assert len(f.name) <= 12 and _MAV_ID.match(f.name.upper()), f.name
            value = getattr(obj, f.name)
            assert type(value) in (int, float) and type(value) is type(f.default)
            assert meta["min"] <= value <= meta["max"]
            names.append(f.name)
    assert len(names) == len(set(names)), "field names must be unique across the parameter classes"


def test_paper_gains_are_defaults():
    g = BacksteppingGains()
    assert (g.k11, g.k12, g.k21, g.k22, g.k31, g.k32, g.k41, g.k42) == (0.1, 0.1, 0.2, 0.1, 0.2, 0.05, 0.4, 0.05)
    assert (g.m_u, g.m_r) == (25.8, 2.76)
    assert g.delta == 0.5 and g.gamma_wu == g.lambda_wu == g.gamma_du == g.lambda_du == 1.0
    assert g.sway_form == 1 and g.r_star_max == 0.3   # robustness deviations, docs/paper-mapping.md


def test_params_out_of_range_rejected():
    with pytest.raises(ValueError):
        BacksteppingGains(delta=0.0)
    with pytest.raises(ValueError):
        BacksteppingGains(lambda_wu=-1.0)
    with pytest.raises(ValueError):
        TriggerParams(h3_u=0.0)
    with pytest.raises(ValueError):
        RbfParams(u_min=1.0, u_max=0.0)
    with pytest.raises(ValueError):
        RbfParams(n_u=2.5)
    with pytest.raises(ValueError):
        LosPidParams(lookahead=float("nan"))


# ----------------------------------------------------------------------------- import hygiene
def _imports_plant_sim(tree: ast.AST) -> list[str]:
    bad = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            bad += [a.name for a in node.names if a.name.split(".")[0] == "plant_sim"]
        elif isinstance(node, ast.ImportFrom):
            if node.module and node.module.split(".")[0] == "plant_sim":
                bad.append(node.module)
        elif isinstance(node, ast.Call):
            fn = node.func
            name = fn.attr if isinstance(fn, ast.Attribute) else getattr(fn, "id", "")
            if name in ("import_module", "__import__") and node.args and isinstance(node.args[0], ast.Constant) \
                    and str(node.args[0].value).split(".")[0] == "plant_sim":
                bad.append(str(node.args[0].value))
    return bad


def test_autopilot_never_imports_plant_sim():
    files = sorted((ROOT / "autopilot").rglob("*.py"))
    assert len(files) >= 8
    for path in files:
        tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
        assert not _imports_plant_sim(tree), f"{path} imports plant_sim"
    # the checker itself catches the forms it claims to
    probe = ast.parse("import plant_sim.model\nfrom plant_sim import x\nimportlib.import_module('plant_sim.a')")
    assert len(_imports_plant_sim(probe)) == 3


def test_step_stays_plain_floats_and_its_work_does_not_grow():
    """The hot path: Python floats into the compiled law and triggers (autopilot.jit) and back;
    one paper-variant step calls no numpy, returns floats,
    and makes as many calls late in a run as early (an O(n) slip would show). Counted with
    sys.setprofile, not timed: its cost is in docs/benchmarks.md, measured beside its floor."""
    import sys

    ap = make_autopilot("paper", Circle(5.0, 0.3))

    def step(i):
        return ap.step(i * 0.01, (0.1 + 1e-4 * i, 5.0, 1.5 + 1e-4 * i, 0.3, 0.01, 0.06))

    def calls(i):
        seen = []

        def profile(frame, event, arg):
            if event == "call":
                seen.append(frame.f_code.co_filename)
            elif event == "c_call":
                seen.append(getattr(arg, "__module__", None) or type(getattr(arg, "__self__", None)).__module__)
        sys.setprofile(profile)
        try:
            step(i)
        finally:
            sys.setprofile(None)
        return seen

    for i in range(600):
        step(i)
    early = calls(600)
    for i in range(601, 5600):
        step(i)
    late = calls(5600)
    assert not any("numpy" in str(m) for m in early + late)
    assert 0 < len(late) <= len(early) + 10 and len(early) < 200
    assert all(type(x) is float for x in ap.omega)


@settings(max_examples=100, deadline=None)
@given(xe=st.floats(-5.0, 5.0), ye=st.floats(-5.0, 5.0), v=st.floats(-0.2, 0.2), u=st.floats(0.0, 1.0))
def test_sway_form_1_agrees_with_printed_form_at_psi_star(xe, ye, v, u):
    """sway_form = 1 (default) evaluates -v g_v at psi* and solves exactly; where psi = psi*
    the printed form (sway_form = 0) gives the same psi* and u*."""
    ref = StraightLine((0.0, 0.0), 0.3, 0.3)
    crab = _controller(reference=ref, gains=BacksteppingGains(sway_form=1, r_star_max=1e3))
    crab.compute(0.0, (xe, ye, 0.0, u, v, 0.0), 0.0, (0.0, 0.0))
    sig = crab.signals
    if sig["u_star_c"] < 1e-3:
        return
    psi_star = sig["psi_star_c"]
    printed = _controller(reference=ref, gains=BacksteppingGains(sway_form=0, r_star_max=1e3))
    printed.compute(0.0, (xe, ye, psi_star, u, v, 0.0), 0.0, (0.0, 0.0))
    assert printed.signals["psi_star_c"] == pytest.approx(psi_star, abs=1e-9)
    assert printed.signals["u_star_c"] == pytest.approx(sig["u_star_c"], rel=1e-9)


def test_r_star_max_clamps_desired_yaw_rate():
    ref = StraightLine((0.0, 0.0), 0.0, 0.3)
    ctrl = _controller(reference=ref, gains=BacksteppingGains(r_star_max=0.05, k31=1.0))
    ctrl.compute(0.0, (0.0, 0.0, 2.0, 0.3, 0.0, 0.0), 0.0, (0.0, 0.0))
    assert ctrl.signals["r_star_c"] == pytest.approx(-0.05)
    free = _controller(reference=ref, gains=BacksteppingGains(k31=1.0, r_star_max=1e3))
    free.compute(0.0, (0.0, 0.0, 2.0, 0.3, 0.0, 0.0), 0.0, (0.0, 0.0))
    assert free.signals["r_star_c"] < -1.0


def test_printed_guidance_depends_on_heading_crab_form_does_not():
    """The mechanism behind the spin-up: with the printed sway term psi* moves with psi
    (positive feedback through psi*' -> r*); the crab form's psi* does not depend on psi."""
    ref = StraightLine((0.0, 0.0), 0.0, 0.1)
    out = {}
    for form in (0, 1):
        vals = []
        for psi in (0.0, 0.5):
            c = _controller(reference=ref, gains=BacksteppingGains(sway_form=form, r_star_max=1e3))
            c.compute(0.0, (0.0, 0.0, psi, 0.05, -0.08, 0.0), 0.0, (0.0, 0.0))
            vals.append(c.signals["psi_star_c"])
        out[form] = vals[1] - vals[0]
    assert abs(out[0]) > 0.1      # psi* turned with the boat (0.18 rad for 0.5 rad)
    assert out[1] == pytest.approx(0.0, abs=1e-12)
