"""Event triggers for one actuator channel, eq. (20)-(22).

The actuator holds the last transmitted command ``held = omega(t_k)``; the transmission
error is ``e = held - omega``. Every trigger has ``check(omega, held, t, dt) -> bool``,
called once per control sample with the continuous control ``omega`` computed at this
sample, the value the actuator currently holds, the sample time and the time since the
previous sample. ``True`` means: transmit ``omega`` now (the caller updates ``held``).
The first call always fires (nothing has been transmitted yet).

DynamicTrigger -- eq. (21)-(22) with the sign corrected, following Girard, "Dynamic
triggering mechanisms for event-triggered control", IEEE TAC 60(7), 2015. With

    g(omega, e) = h2 |omega| + a - h3 |e|        (a = abs_threshold > 0)
    eta' = -h1 eta + g,   eta(0) = eta0 >= 0

the channel fires when ``eta + h4 g < 0``. The paper prints ``>= 0``, which holds at
every event instant (e = 0) and would fire continuously. The absolute term ``a`` (not in
the paper; its ``omega - delta <= l`` bound implies one) keeps the threshold positive
as omega -> 0, and ``dwell`` is a hard minimum time between two events of the channel.
Equivalently: fire when ``|e| > (h2 |omega| + a + eta / h4) / h3``.

Discrete time. At each call: (1) eta is integrated over the past step exactly for g held
at its value after the previous decision (zero-order hold), ``eta <- eta e^{-h1 dt} +
g (1 - e^{-h1 dt}) / h1``; (2) the firing test is evaluated with the current e; (3) on an
event e becomes 0, so g is re-evaluated with e = 0 for the next step. Between events
``g >= -eta/h4``, hence ``eta_k >= eta_{k-1} (e^{-h1 dt}(1 + h1 h4) - 1)/(h1 h4) >= 0``
whenever ``dt <= ln(1 + h1 h4) / h1`` (``max_dt``; h4 when h1 = 0): Girard's property
eta >= 0 holds exactly at the samples. eta is floored at 0: during a dwell the test may
fail without an event (eta may then want to go negative), and a too-long step could
violate the bound; the latter is counted in ``clamps`` (0 in a correct configuration).

StaticTrigger -- relative threshold without the dynamic variable: fire when
``|e| > relative |omega| + abs_threshold`` (and the dwell has passed).

NoiseAwareTrigger -- the dynamic trigger with a noise-aware absolute term: the noise of
omega is estimated online from its sample-to-sample increments (white measurement noise
passed through the control law makes increments of variance 2 sigma^2; the smooth part's
increments are far smaller at the sample rate), ``sigma^2 <- EWMA(d^2 / 2)`` with time
constant ``NOISE_TC``, and the channel's absolute threshold is ``abs + NOISE_K sigma``: the
trigger ignores what it cannot tell from noise and behaves as the paper's without noise.

PeriodicTrigger -- fires at every sample (the time-triggered baseline).
"""
from __future__ import annotations

import math

import numpy as np

from autopilot.jit import kernel

__all__ = ["DynamicTrigger", "NoiseAwareTrigger", "StaticTrigger", "PeriodicTrigger", "make_trigger_pair",
           "retune_trigger_pair", "dynamic_decide", "noise_aware_decide", "static_decide"]

_DWELL_TOL = 1e-9  # s: float noise in sample times must not block an event exactly at the dwell
NOISE_K = 3.0  # noise-aware trigger: standard deviations of omega's noise added to the threshold
NOISE_TC = 1.0  # s, its averaging time constant

# the dynamic trigger's constants and state, one float array each per channel (BASE_ABS:
# the noise-aware trigger's configured absolute term, ABS the one in use)
H1, H2, H3, H4, ABS, DWELL, BASE_ABS = range(7)
# (state: STARTED, ETA, G, FORCED, T_LAST, CLAMPS, and the step factors E, F with the dt
# they belong to, DT_EF < 0: stale)
STARTED, ETA, G, FORCED, T_LAST, CLAMPS, DT_EF, E, F, NOISE_VAR, PREV, HAS_PREV = range(12)
# the static trigger's constants (its state: STARTED, T_LAST as above)
RELATIVE = 0
# each trigger class's code (``code``), by which a campaign's batch loop picks its kernel
DYNAMIC, NOISE_AWARE, STATIC, PERIODIC = range(4)


@kernel(inline=True)
def dynamic_decide(p, st, omega, held, t, dt):
    """eq. (21)-(22) corrected, one channel, one sample: True to transmit ``omega`` now."""
    h2a = p[H2] * abs(omega) + p[ABS]
    if st[STARTED] == 0.0:
        st[STARTED] = 1.0
        st[T_LAST] = t
        st[G] = h2a
        return True
    if dt > 0.0:
        if dt != st[DT_EF]:
            st[DT_EF] = dt
            h1 = p[H1]
            if h1 > 0.0:
                st[E] = math.exp(-h1 * dt)
                st[F] = -math.expm1(-h1 * dt) / h1
            else:
                st[E] = 1.0
                st[F] = dt
        eta = st[ETA] * st[E] + st[G] * st[F]
        if eta < 0.0:
            if st[FORCED] == 0.0:
                st[CLAMPS] += 1.0
            eta = 0.0
        st[ETA] = eta
    else:
        eta = st[ETA]
    g = h2a - p[H3] * abs(held - omega)
    violated = eta + p[H4] * g < 0.0
    if violated and t - st[T_LAST] >= p[DWELL] - _DWELL_TOL:
        st[T_LAST] = t
        st[G] = h2a
        st[FORCED] = 0.0
        return True
    st[G] = g
    st[FORCED] = 1.0 if violated else 0.0
    return False


@kernel(inline=True)
def noise_aware_decide(p, st, omega, held, t, dt):
    """The noise-aware trigger: omega's noise variance from its increments (EWMA of d^2/2 over
    NOISE_TC), the absolute term raised by NOISE_K of its standard deviations, then
    ``dynamic_decide``."""
    if st[HAS_PREV] != 0.0 and dt > 0.0:
        d = omega - st[PREV]
        st[NOISE_VAR] += -math.expm1(-dt / NOISE_TC) * (0.5 * d * d - st[NOISE_VAR])
        p[ABS] = p[BASE_ABS] + NOISE_K * math.sqrt(st[NOISE_VAR])
    st[PREV] = omega
    st[HAS_PREV] = 1.0
    return dynamic_decide(p, st, omega, held, t, dt)


@kernel(inline=True)
def static_decide(p, st, omega, held, t):
    """Fire when ``|held - omega| > relative |omega| + abs`` and the dwell has passed."""
    if st[STARTED] == 0.0:
        st[STARTED] = 1.0
    elif not (abs(held - omega) > p[RELATIVE] * abs(omega) + p[ABS] and t - st[T_LAST] >= p[DWELL] - _DWELL_TOL):
        return False
    st[T_LAST] = t
    return True


def _nonneg(name: str, value: float, positive: bool = False) -> float:
    value = float(value)
    if not math.isfinite(value) or value < 0.0 or (positive and value == 0.0):
        raise ValueError(f"{name} must be a finite number {'> 0' if positive else '>= 0'}, got {value!r}")
    return value


class _Base:
    __slots__ = ("events", "t_last", "min_gap", "fired", "constants", "state")

    def _init_counters(self) -> None:
        self.events = 0
        self.t_last: float | None = None
        self.min_gap = math.inf
        self.fired = False
        self.state = np.zeros(12)
        self.state[DT_EF] = -1.0

    def _outcome(self, fired: bool, t: float) -> bool:
        """Count an event at ``t`` (and its gap) when the channel fired; returns ``fired``."""
        if fired:
            if self.t_last is not None:
                gap = t - self.t_last
                if gap < self.min_gap:
                    self.min_gap = gap
            self.t_last = t
            self.events += 1
        self.fired = fired
        return fired

    @property
    def abs_threshold(self) -> float:
        return float(self.constants[ABS])

    @abs_threshold.setter
    def abs_threshold(self, value: float) -> None:
        self.constants[ABS] = value

    @property
    def dwell(self) -> float:
        return float(self.constants[DWELL])


class DynamicTrigger(_Base):
    """Girard-type dynamic trigger, eq. (21)-(22) corrected; see the module docstring."""

    __slots__ = ("eta0",)
    code = DYNAMIC

    def __init__(self, h1: float, h2: float, h3: float, h4: float, eta0: float = 0.0,
                 abs_threshold: float = 0.0, dwell: float = 0.0):
        self.constants = np.zeros(7)
        self.retune(h1, h2, h3, h4, abs_threshold, dwell)
        self.eta0 = _nonneg("DynamicTrigger.eta0", eta0)
        self._init_counters()
        self.state[ETA] = self.eta0

    def retune(self, h1: float, h2: float, h3: float, h4: float, abs_threshold: float, dwell: float) -> None:
        """New constants from the next check on; eta and the event history are kept."""
        a = _nonneg("DynamicTrigger.abs_threshold", abs_threshold)
        self.constants[:] = (_nonneg("DynamicTrigger.h1", h1), _nonneg("DynamicTrigger.h2", h2),
                             _nonneg("DynamicTrigger.h3", h3, positive=True),
                             _nonneg("DynamicTrigger.h4", h4, positive=True), a,
                             _nonneg("DynamicTrigger.dwell", dwell), a)
        if hasattr(self, "state"):
            self.state[DT_EF] = -1.0  # the cached factors belong to the old h1

    h1 = property(lambda self: float(self.constants[H1]))
    h2 = property(lambda self: float(self.constants[H2]))
    h3 = property(lambda self: float(self.constants[H3]))
    h4 = property(lambda self: float(self.constants[H4]))

    eta = property(lambda self: float(self.state[ETA]))
    clamps = property(lambda self: int(self.state[CLAMPS]))

    @property
    def max_dt(self) -> float:
        """Longest sample step for which eta >= 0 between events is guaranteed."""
        if self.h1 == 0.0:
            return self.h4
        return math.log1p(self.h1 * self.h4) / self.h1

    def threshold(self, omega: float) -> float:
        """|e| above which the channel fires now (dwell aside)."""
        return (self.h2 * abs(omega) + self.abs_threshold + self.eta / self.h4) / self.h3

    def check(self, omega: float, held: float, t: float, dt: float) -> bool:
        return self._outcome(dynamic_decide(self.constants, self.state, float(omega), float(held), float(t), float(dt)), t)


class StaticTrigger(_Base):
    """Fire when ``|held - omega| > relative |omega| + abs_threshold`` and the dwell has passed."""

    __slots__ = ()
    eta = 0.0
    code = STATIC

    def __init__(self, relative: float, abs_threshold: float = 0.0, dwell: float = 0.0):
        self.constants = np.zeros(6)
        self.retune(relative, abs_threshold, dwell)
        self._init_counters()

    def retune(self, relative: float, abs_threshold: float, dwell: float) -> None:
        self.constants[RELATIVE] = _nonneg("StaticTrigger.relative", relative)
        self.constants[ABS] = _nonneg("StaticTrigger.abs_threshold", abs_threshold)
        self.constants[DWELL] = _nonneg("StaticTrigger.dwell", dwell)

    @property
    def relative(self) -> float:
        return float(self.constants[RELATIVE])

    def threshold(self, omega: float) -> float:
        return self.relative * abs(omega) + self.abs_threshold

    def check(self, omega: float, held: float, t: float, dt: float) -> bool:
        return self._outcome(static_decide(self.constants, self.state, float(omega), float(held), float(t)), t)


class PeriodicTrigger(_Base):
    """Fires at every sample."""

    __slots__ = ()
    eta = 0.0
    code = PERIODIC

    def __init__(self):
        self.constants = np.zeros(6)
        self._init_counters()

    def threshold(self, omega: float) -> float:
        return 0.0

    def check(self, omega: float, held: float, t: float, dt: float) -> bool:
        return self._outcome(True, t)


def retune_trigger_pair(trigger_u, trigger_r, p) -> None:
    """Give a running pair (from ``make_trigger_pair``) the constants of TriggerParams ``p``."""
    if isinstance(trigger_u, DynamicTrigger):
        trigger_u.retune(p.h1_u, p.h2_u, p.h3_u, p.h4_u, p.abs_u, p.dwell)
        trigger_r.retune(p.h1_r, p.h2_r, p.h3_r, p.h4_r, p.abs_r, p.dwell)
    elif isinstance(trigger_u, StaticTrigger):
        trigger_u.retune(p.static_rel, p.abs_u, p.dwell)
        trigger_r.retune(p.static_rel, p.abs_r, p.dwell)


class NoiseAwareTrigger(DynamicTrigger):
    """DynamicTrigger whose absolute term grows with omega's measured noise; see the module docstring."""

    __slots__ = ()
    code = NOISE_AWARE

    base_abs = property(lambda self: float(self.constants[BASE_ABS]))
    noise_var = property(lambda self: float(self.state[NOISE_VAR]))

    def check(self, omega: float, held: float, t: float, dt: float) -> bool:
        return self._outcome(noise_aware_decide(self.constants, self.state, float(omega), float(held), float(t), float(dt)), t)


def make_trigger_pair(kind: str, params=None):
    """(trigger_u, trigger_r) of ``kind`` in {"dynamic", "noise-aware", "static", "periodic"} from
    TriggerParams."""
    from autopilot.params import TriggerParams

    p = params if params is not None else TriggerParams()
    if kind in ("dynamic", "noise-aware"):
        cls = DynamicTrigger if kind == "dynamic" else NoiseAwareTrigger
        return (cls(p.h1_u, p.h2_u, p.h3_u, p.h4_u, p.eta0_u, p.abs_u, p.dwell),
                cls(p.h1_r, p.h2_r, p.h3_r, p.h4_r, p.eta0_r, p.abs_r, p.dwell))
    if kind == "static":
        return (StaticTrigger(p.static_rel, p.abs_u, p.dwell), StaticTrigger(p.static_rel, p.abs_r, p.dwell))
    if kind == "periodic":
        return PeriodicTrigger(), PeriodicTrigger()
    raise ValueError(f"unknown trigger kind {kind!r}; expected dynamic, static or periodic")
