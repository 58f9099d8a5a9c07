"""3-DOF models: regression speeds, energy, set differences, eq. (7), RK4 order, current."""

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp

from plant_sim import (
    MODELS, COEFFICIENT_SETS, Fossen3DOF, NoDisturbance, PaperEq7, Plant,
    RandomMultisine, Sinusoids, Sum, coefficients,
)
from plant_sim.coefficients import SET_A, SET_B

NONE = NoDisturbance()
states = st.tuples(*[st.floats(-3, 3)] * 6)
forces = st.tuples(*[st.floats(-5, 5)] * 5)


def _settle(model, tau_u, tau_r, dt=0.1, steps=3000, state=(0.0,) * 6):
    for k in range(steps):
        state = model.rk4(state, tau_u, tau_r, k * dt, dt, NONE)
    return state


def _energy(c, s, diagonal=False):
    """Kinetic energy 1/2 nu^T M nu (M diagonal for the eq. 7 model)."""
    _, _, _, u, v, r = s
    m23 = 0.0 if diagonal else c.m23
    return 0.5 * (c.m11 * u * u + c.m22 * v * v + 2.0 * m23 * v * r + c.m33 * r * r)


# ---------------------------------------------------------------- coefficients

def test_coefficient_sets_and_lookup():
    assert coefficients() is SET_B and coefficients("A") is SET_A
    assert COEFFICIENT_SETS == {"B": SET_B, "A": SET_A}
    with pytest.raises(ValueError, match="allowed"):
        coefficients("C")
    for c in (SET_A, SET_B):
        assert (c.m11, c.m22, c.m33) == pytest.approx((25.8, 33.8, 2.76))
        assert c.m23 == pytest.approx(1.0948)
        assert "Skjetne" in c.source
    with pytest.raises(dataclasses.FrozenInstanceError):
        SET_B.m = 1.0
    with pytest.raises(ValueError, match="symmetric"):
        dataclasses.replace(SET_B, Y_rdot=-0.5)


# ---------------------------------------------------------- regression speeds

@pytest.mark.parametrize("name", ["B", "A"])
@pytest.mark.parametrize("force, speed", [(1.0, 0.4256), (2.0, 0.5788)])
def test_steady_surge_speed(name, force, speed):
    s = _settle(Fossen3DOF(coefficients(name)), force, 0.0)
    assert s[3] == pytest.approx(speed, abs=1e-4)
    assert s[1] == s[2] == s[4] == s[5] == 0.0  # pure surge stays pure surge


# ---------------------------------------------------------------- energy

velocities = st.tuples(st.floats(-2, 2), st.floats(-1, 1), st.floats(-2, 2), st.floats(-math.pi, math.pi))


@pytest.mark.parametrize("model_cls", [Fossen3DOF, PaperEq7])
@settings(max_examples=40, deadline=None)
@given(velocities)
def test_unforced_boat_loses_energy_monotonically(model_cls, vel):
    u, v, r, psi = vel
    model = model_cls(SET_B)
    diagonal = model_cls is PaperEq7
    s = (0.0, 0.0, psi, u, v, r)
    e = _energy(SET_B, s, diagonal)
    e0 = e
    for k in range(600):
        s = model.rk4(s, 0.0, 0.0, k * 0.05, 0.05, NONE)
        e_next = _energy(SET_B, s, diagonal)
        assert e_next < e or e_next == e < 1e-300  # strict until it underflows
        e = e_next
    assert e <= 0.5 * e0  # slowest mode: sway, m22 / |Y_v| = 39 s


DAMPING = ("X_u", "X_uu", "X_uuu", "Y_v", "Y_vv", "Y_rv", "Y_r", "Y_vr", "Y_rr",
           "N_v", "N_vv", "N_rv", "N_r", "N_vr", "N_rr")


@pytest.mark.parametrize("model_cls", [Fossen3DOF, PaperEq7])
def test_coriolis_conserves_energy(model_cls):
    c = dataclasses.replace(SET_B, **dict.fromkeys(DAMPING, 0.0))
    model = model_cls(c)
    s = (0.0, 0.0, 0.0, 0.6, -0.3, 0.8)
    e0 = _energy(c, s, model_cls is PaperEq7)
    for k in range(2000):
        s = model.rk4(s, 0.0, 0.0, k * 0.01, 0.01, NONE)
    assert _energy(c, s, model_cls is PaperEq7) == pytest.approx(e0, rel=1e-9)


@given(states, forces, st.sampled_from("AB"))
def test_fossen_matches_the_matrix_form(state, f, name):
    # independent evaluation of M nu' = tau + d - C(nu) nu - D(nu) nu, eta' = R(psi) nu
    c = coefficients(name)
    _, _, psi, u, v, r = state
    tau_u, tau_r, d_u, d_v, d_r = f
    M = np.array([[c.m11, 0, 0], [0, c.m22, c.m23], [0, c.m23, c.m33]])
    c13, c23 = -(c.m22 * v + c.m23 * r), c.m11 * u
    C = np.array([[0, 0, c13], [0, 0, c23], [-c13, -c23, 0]])
    au, av, ar = abs(u), abs(v), abs(r)
    D = -np.array([[c.X_u + c.X_uu * au + c.X_uuu * u * u, 0, 0],
                   [0, c.Y_v + c.Y_vv * av + c.Y_rv * ar, c.Y_r + c.Y_vr * av + c.Y_rr * ar],
                   [0, c.N_v + c.N_vv * av + c.N_rv * ar, c.N_r + c.N_vr * av + c.N_rr * ar]])
    nu = np.array([u, v, r])
    nu_dot = np.linalg.solve(M, np.array([tau_u + d_u, d_v, tau_r + d_r]) - C @ nu - D @ nu)
    eta_dot = [u * math.cos(psi) - v * math.sin(psi), u * math.sin(psi) + v * math.cos(psi), r]
    got = Fossen3DOF(c).derivative(state, tau_u, tau_r, d_u, d_v, d_r)
    np.testing.assert_allclose(got, np.concatenate([eta_dot, nu_dot]), rtol=1e-10, atol=1e-10)


def test_set_a_damping_is_not_dissipative():
    # Set A's Y_r = -7.25 makes the symmetric part of D(nu) indefinite near nu = 0:
    # nu^T D nu < 0 for (v, r) ~ (0.1, -0.087), so the unforced energy rises.
    s = (0.0, 0.0, 0.0, 0.0, 0.1, -0.087)
    for c in (SET_A, SET_B):
        s1 = Fossen3DOF(c).rk4(s, 0.0, 0.0, 0.0, 0.01, NONE)
        rising = _energy(c, s1) > _energy(c, s)
        assert rising == (c is SET_A)


def test_sets_differ_in_sway_and_yaw():
    turn = {n: _settle(Fossen3DOF(coefficients(n)), 1.0, 0.3, steps=1500) for n in "AB"}
    a, b = turn["A"], turn["B"]
    assert abs(a[4] - b[4]) > 0.1 * abs(b[4])  # steady sway (measured -0.191 vs -0.143)
    assert abs(a[5] - b[5]) > 0.1 * abs(b[5])  # steady yaw rate (0.144 vs 0.172)
    straight = {n: _settle(Fossen3DOF(coefficients(n)), 1.0, 0.0)[3] for n in "AB"}
    assert straight["A"] == pytest.approx(straight["B"], abs=1e-5)


# ---------------------------------------------------------------- eq. (7)

def test_paper_eq7_runs_and_its_surge_speed():
    model = PaperEq7()
    p = Plant(model, 0.05, (-1.0, 2.0), (-0.75, 1.5))
    p.set_command(1.0, 0.5)
    for _ in range(1000):
        p.step()
    assert all(map(math.isfinite, p.state)) and p.state[5] > 0.0
    # pure surge: X_u u + X_|u|u u^2 + tau = 0 (eq. 7 has no cubic surge term)
    c = SET_B
    root = (c.X_u + math.sqrt(c.X_u ** 2 - 4.0 * c.X_uu * 1.0)) / (-2.0 * c.X_uu)
    assert _settle(model, 1.0, 0.0)[3] == pytest.approx(root, abs=1e-9)
    # ... which is Fossen's speed once X_uuu = 0, and faster than the full model
    no_cubic = dataclasses.replace(c, X_uuu=0.0)
    assert _settle(Fossen3DOF(no_cubic), 1.0, 0.0)[3] == pytest.approx(root, abs=1e-9)
    assert root > 0.6 > 0.4256



@given(states, forces, st.sampled_from("AB"))
def test_eq7_equals_fossen_without_xg_and_cubic_surge(state, f, name):
    # where they should agree: M diagonal (x_g = 0 => m23 = 0) and no X_uuu term
    c = dataclasses.replace(coefficients(name), x_g=0.0, X_uuu=0.0)
    a = Fossen3DOF(c).derivative(state, *f)
    b = PaperEq7(c).derivative(state, *f)
    np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12)


def test_models_registry():
    assert MODELS == {"fossen": Fossen3DOF, "paper-eq7": PaperEq7}
    s = (1.0, 2.0, 0.3, 0.4, -0.1, 0.2)
    da = Fossen3DOF().derivative(s, 1.0, 0.2, 0.0, 0.0, 0.0)
    db = PaperEq7().derivative(s, 1.0, 0.2, 0.0, 0.0, 0.0)
    assert da[:3] == db[:3]  # same kinematics eq. (5)
    assert da[3:] != db[3:]  # different dynamics


# ------------------------------------------------------ RK4 against DOP853

DIST = Sum(
    Sinusoids([("u", 0.2, 0.7, 0.2), ("v", 0.05, 1.1, 0.0), ("r", 0.05, 0.9, 1.0)]),
    RandomMultisine(7, amplitude=(0.1, 0.05, 0.05), band=(0.3, 3.0), n_components=4),
)
BOUNDS_U, BOUNDS_R = (-1.0, 2.0), (-0.75, 1.5)
# (duration s, phi_u N, phi_r N m): commands 25x and 13x beyond the bounds, sign
# alternating, so tau jumps between tau_minus and tau_plus (bang-bang ZOH input)
MANOEUVRE = [(1.8, 50.0, 20.0), (0.2, -50.0, -20.0)] * 6
STATE0 = (0.0, 0.0, 0.0, 0.5, -0.1, 0.4)


def _rk4_run(model, dt):
    p = Plant(model, dt, BOUNDS_U, BOUNDS_R, disturbance=DIST, state0=STATE0)
    for duration, phi_u, phi_r in MANOEUVRE:
        p.set_command(phi_u, phi_r)
        for _ in range(round(duration / dt)):
            p.step()
    return np.array(p.state), p.t


def _reference(model):
    """DOP853 piecewise over each constant-command segment (segment ends are step
    ends for every dt used), so the zero-order hold is exact."""
    y, t = np.array(STATE0), 0.0
    p = Plant(model, 1.0, BOUNDS_U, BOUNDS_R)
    for duration, phi_u, phi_r in MANOEUVRE:
        p.set_command(phi_u, phi_r)
        tau_u, tau_r = p.tau
        assert tau_u in (pytest.approx(2.0, abs=1e-9), pytest.approx(-1.0, abs=1e-9))
        sol = solve_ivp(lambda tt, s: model.derivative(s, tau_u, tau_r, *DIST(tt)),
                        (t, t + duration), y, method="DOP853", rtol=1e-12, atol=1e-12)
        y, t = sol.y[:, -1], t + duration
    return y, t


@pytest.mark.parametrize("model", [Fossen3DOF(SET_B), Fossen3DOF(SET_A), PaperEq7(SET_B),
                                   Fossen3DOF(SET_B, current=(0.2, 1.0))], ids=repr)
def test_rk4_fourth_order_against_dop853(model):
    ref, t_end = _reference(model)
    y1, t1 = _rk4_run(model, 0.1)
    y2, t2 = _rk4_run(model, 0.05)
    assert t1 == pytest.approx(t_end) and t2 == pytest.approx(t_end)
    e1, e2 = np.abs(y1 - ref).max(), np.abs(y2 - ref).max()
    assert e2 < 2.5e-7  # measured 7e-8 .. 1e-7 at T = 24 s, dt = 0.05
    assert 10.0 < e1 / e2 < 22.0  # measured 15.8 .. 17.7


# ---------------------------------------------------------------- current

@given(states, forces, st.floats(-math.pi, math.pi))
def test_zero_current_is_the_plain_model_exactly(state, f, beta):
    for cls in (Fossen3DOF, PaperEq7):
        assert cls(SET_B, current=(0.0, beta)).derivative(state, *f) == cls(SET_B).derivative(state, *f)


@given(st.floats(0.0, 1.0), st.floats(-math.pi, math.pi), st.floats(-math.pi, math.pi))
def test_boat_moving_with_the_current_stays_so(speed, beta, psi):
    model = Fossen3DOF(current=(speed, beta))
    uc = speed * math.cos(beta - psi)  # nu_c = R(psi)^T V_c
    vc = speed * math.sin(beta - psi)
    d = model.derivative((0.0, 0.0, psi, uc, vc, 0.0), 0.0, 0.0, 0.0, 0.0, 0.0)
    np.testing.assert_allclose(d, (speed * math.cos(beta), speed * math.sin(beta), 0, 0, 0, 0),
                               atol=1e-15)


def test_current_is_galilean():
    # In a frame drifting with a constant irrotational current the relative motion
    # is the plain model's: x = x_plain + V_x t, nu - nu_c(psi) = nu_plain.
    speed, beta, dt, n = 0.25, 2.0, 0.02, 1500
    vx, vy = speed * math.cos(beta), speed * math.sin(beta)
    s0 = (0.0, 0.0, 0.4, 0.3, -0.05, 0.1)

    def nu_c(psi):
        return (vx * math.cos(psi) + vy * math.sin(psi), -vx * math.sin(psi) + vy * math.cos(psi))

    c0 = nu_c(s0[2])
    plain = Plant(Fossen3DOF(), dt, BOUNDS_U, BOUNDS_R, disturbance=DIST, state0=s0)
    drift = Plant(Fossen3DOF(), dt, BOUNDS_U, BOUNDS_R, disturbance=DIST,
                  state0=s0[:3] + (s0[3] + c0[0], s0[4] + c0[1], s0[5]), current=(speed, beta))
    for p in (plain, drift):
        p.set_command(1.5, 0.4)
        for _ in range(n):
            p.step()
    x, y, psi, u, v, r = drift.state
    uc, vc = nu_c(psi)
    t = n * dt
    np.testing.assert_allclose((x - vx * t, y - vy * t, psi, u - uc, v - vc, r), plain.state,
                               atol=1e-8)


def test_unforced_boat_drifts_with_the_current():
    speed, beta = 0.2, 1.0
    model = Fossen3DOF(current=(speed, beta))
    s = _settle(model, 0.0, 0.0, dt=0.2, steps=3000, state=(0.0, 0.0, 0.3, 0.0, 0.0, 0.0))
    xd, yd = model.derivative(s, 0.0, 0.0, 0.0, 0.0, 0.0)[:2]
    assert (xd, yd) == pytest.approx((speed * math.cos(beta), speed * math.sin(beta)), abs=1e-6)


def test_current_validation_and_with_current():
    with pytest.raises(ValueError):
        Fossen3DOF(current=(-0.1, 0.0))
    with pytest.raises(ValueError):
        Fossen3DOF(current=(math.nan, 0.0))
    m = PaperEq7(SET_A).with_current((0.1, 0.5))
    assert type(m) is PaperEq7 and m.coeffs is SET_A and m.current == (0.1, 0.5)
