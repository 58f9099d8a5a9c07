"""The autopilot as the runner sees it: a control law plus one event trigger per channel.

``Autopilot.step(t, state)`` is called once per telemetry sample with the measured state
``(x, y, psi, u, v, r)``. It computes the continuous control ``omega = (omega_u, omega_r)``
with the controller (``dt`` = time since the previous call; 0 at the first call, so the
integrators do not move), runs the surge trigger on ``omega_u`` and the yaw trigger on
``omega_r`` against the values the actuator holds, and

* returns the new held command ``(phi_u, phi_r)`` when at least one channel fired: that is
  one transmission (one set-point message carries both channels; a channel that did not
  fire keeps, and re-sends, its held value);
* returns ``None`` otherwise (nothing goes on the wire).

Channels trigger separately (``events_u``, ``events_r`` count per-channel events), but
what goes on the wire is counted by ``transmissions`` (<= events_u + events_r, and at most
one per call). The first call always transmits. There is no reset: build a new
``Autopilot`` per run (``make_autopilot``).

Variants (``VARIANTS``):

=================  ===================================================  =================
variant            control law                                          trigger
=================  ===================================================  =================
``paper``          backstepping, saturation-aware regressor (eq. 16)    dynamic (eq. 21-22)
``no-sat-comp``    backstepping, network over (u, v, r) only            dynamic
``periodic``       as ``paper``                                         every sample
``static-trigger`` as ``paper``                                         static relative+abs
``los-pid``        LOS guidance + surge/heading PID (``los_pid``)       dynamic
``noise-aware``    as ``paper``                                         dynamic, threshold
                                                                        + 3 sigma of noise
``paper-aw``       as ``paper``, plus the anti-windup auxiliary system  dynamic
                   on the autopilot's actuator model
``noise-aware-aw`` as ``paper-aw``                                      as ``noise-aware``
=================  ===================================================  =================

``noise-aware`` is the noise-robust variant (docs/noise-study.md): the paper's dynamic
trigger with its absolute term raised by three standard deviations of the noise measured
on omega (``trigger.NoiseAwareTrigger``); ``paper`` keeps the paper's trigger as it is.

The ``-aw`` variants carry the autopilot's model of its actuators (``actuator_model``,
from ``ActuatorModelParams``) and drive the auxiliary system xi with the force it predicts;
the law works on ``z = e - xi`` (``backstepping``, docs/paper-mapping.md "Anti-windup").
"""
from __future__ import annotations

from typing import Any, Callable, Mapping, Sequence

from autopilot.actuator_model import ActuatorModel
from autopilot.backstepping import BacksteppingController
from autopilot.los_pid import LosPid
from autopilot.params import ActuatorModelParams, BacksteppingGains, LosPidParams, RbfParams, TriggerParams
from autopilot.reference import reference_from
from autopilot.trigger import make_trigger_pair, retune_trigger_pair

__all__ = ["Autopilot", "make_autopilot", "VARIANTS"]

VARIANTS = ("paper", "no-sat-comp", "periodic", "static-trigger", "los-pid", "noise-aware", "paper-aw",
            "noise-aware-aw")
ANTI_WINDUP = ("paper-aw", "noise-aware-aw")
# the trigger of each variant; the rest use the paper's dynamic trigger
TRIGGER_KIND = {"periodic": "periodic", "static-trigger": "static", "noise-aware": "noise-aware",
                "noise-aware-aw": "noise-aware"}


def sample_interval(t_prev: float | None, t: float) -> float:
    """Time since the previous sample: 0 at the first (``t_prev`` None, or NaN as a campaign's
    batch engine, which compiles this function, keeps it), and for a repeated or backwards
    time stamp or NaN (the integrators do not move)."""
    if t_prev is None:
        return 0.0
    dt = t - t_prev
    return dt if dt > 0.0 else 0.0


class Autopilot:
    """Controller + per-channel triggers. See the module docstring."""

    __slots__ = ("variant", "controller", "trigger_u", "trigger_r", "held", "omega", "fired_u", "fired_r",
                 "events_u", "events_r", "transmissions", "steps", "_t_prev")

    def __init__(self, controller, trigger_u, trigger_r, variant: str = ""):
        self.variant = variant
        self.controller = controller
        self.trigger_u = trigger_u
        self.trigger_r = trigger_r
        self.held = (0.0, 0.0)
        self.omega = (0.0, 0.0)
        self.fired_u = False
        self.fired_r = False
        self.events_u = 0
        self.events_r = 0
        self.transmissions = 0
        self.steps = 0
        self._t_prev: float | None = None

    def step(self, t: float, state: Sequence[float]) -> tuple[float, float] | None:
        dt = sample_interval(self._t_prev, t)
        self._t_prev = t
        self.steps += 1
        held = self.held
        ou, orr = self.controller.compute(t, state, dt, held)
        self.omega = (ou, orr)
        fu = self.trigger_u.check(ou, held[0], t, dt)
        fr = self.trigger_r.check(orr, held[1], t, dt)
        self.fired_u = fu
        self.fired_r = fr
        if fu or fr:
            if fu:
                self.events_u += 1
            if fr:
                self.events_r += 1
            new = (ou if fu else held[0], orr if fr else held[1])
            self.held = new
            self.transmissions += 1
            return new
        return None

    def retune(self, gains: BacksteppingGains, rbf: RbfParams | None, trigger: TriggerParams,
               los_pid: LosPidParams, actuators: ActuatorModelParams | None = None) -> None:
        """New parameters from the next ``step`` on (``rbf`` not None: rebuild the networks;
        ``actuators``: the -aw variants' new actuator model, keeping its believed outputs)."""
        if isinstance(self.controller, LosPid):
            self.controller.retune(los_pid)
        else:
            old = self.controller.actuator_model
            if actuators is not None and old is not None:
                new = ActuatorModel(actuators, self.controller.bounds_u, self.controller.bounds_r)
                new.surge.f, new.yaw.f = old.surge.f, old.yaw.f
                self.controller.actuator_model = new
            self.controller.retune(gains, rbf)
        retune_trigger_pair(self.trigger_u, self.trigger_r, trigger)

    @property
    def signals(self):
        """The controller's intermediate signals of the last step (a dict)."""
        return self.controller.signals

    @property
    def eta(self) -> tuple[float, float]:
        """Dynamic trigger variables (eta_u, eta_r); 0 for static/periodic triggers."""
        return (self.trigger_u.eta, self.trigger_r.eta)


def _reference(reference: Callable | Mapping[str, Any]):
    if callable(reference):
        return reference
    if isinstance(reference, Mapping):
        return reference_from(reference)
    raise TypeError("reference: expected a callable ref(t) or a mapping {'kind': ..., **params}")


def make_autopilot(variant: str, reference: Callable | Mapping[str, Any], gains: BacksteppingGains | None = None,
                   rbf: RbfParams | None = None, trigger: TriggerParams | None = None,
                   los_pid: LosPidParams | None = None, bounds_u=(-100.0, 200.0),
                   bounds_r=(-10.0, 20.0), actuators: ActuatorModelParams | None = None) -> Autopilot:
    """A fresh Autopilot of ``variant`` (one of ``VARIANTS``) for one run; ``actuators`` is the
    actuator model of the -aw variants (default: instant actuators, the erf saturation only)."""
    ref = _reference(reference)
    if variant not in VARIANTS:
        raise ValueError(f"unknown variant {variant!r}; expected one of {', '.join(VARIANTS)}")
    if variant == "los-pid":
        ctrl = LosPid(los_pid, ref, bounds_u, bounds_r)
    elif variant in ANTI_WINDUP:
        ctrl = BacksteppingController(gains, rbf, ref, saturation_aware=True, bounds_u=bounds_u,
                                      bounds_r=bounds_r, actuator_model=ActuatorModel(actuators, bounds_u, bounds_r))
    else:
        ctrl = BacksteppingController(gains, rbf, ref, saturation_aware=(variant != "no-sat-comp"),
                                      bounds_u=bounds_u, bounds_r=bounds_r)
    tu, tr = make_trigger_pair(TRIGGER_KIND.get(variant, "dynamic"), trigger)
    return Autopilot(ctrl, tu, tr, variant)
