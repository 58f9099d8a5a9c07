"""The paper's seven figures, drawn from run results (PNG).

As in the paper, the controller under study is dashed and the comparison ("the method
without considering asymmetric input saturation") solid; any further runs get their
own colours. Plots use the marine convention: East to the right, North up.
"""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from autopilot.reference import reference_from  # noqa: E402
from bridge.results import RunResult  # noqa: E402

FIGURES = ("fig1_trajectory", "fig2_position_heading", "fig3_velocity_tracking", "fig4_tracking_errors",
           "fig5_velocity_errors", "fig6_control_inputs", "fig7_inter_event")
_STYLE = {"paper": dict(ls="--", color="tab:blue"), "no-sat-comp": dict(ls="-", color="tab:red")}
_OTHER = ["tab:green", "tab:purple", "tab:orange", "tab:brown"]


def _style(results: list[RunResult]) -> list[dict]:
    out, i = [], 0
    for r in results:
        st = _STYLE.get(r.controller)
        if st is None:
            st = dict(ls="-.", color=_OTHER[i % len(_OTHER)])
            i += 1
        out.append(dict(st, lw=1.2, label=r.controller))
    return out


def _reference_xy(result: RunResult, t: np.ndarray) -> np.ndarray:
    reference = reference_from(result.scenario.reference)
    return np.array([reference.interpreted(ti)[:2] for ti in t])


def draw(results: list[RunResult], out_dir: Path) -> list[Path]:
    out_dir.mkdir(parents=True, exist_ok=True)
    styles = _style(results)
    base = results[0]
    sc = base.scenario
    t0 = base.states["t"]
    ref = _reference_xy(base, t0)
    logs = [r.aligned_log() for r in results]
    title = f"{sc.name}: {sc.coefficients.name.split(' ')[0]} coefficients, {base.transport}"
    paths = []

    def save(fig, name):
        fig.tight_layout()
        p = out_dir / f"{name}.png"
        fig.savefig(p, dpi=110)
        plt.close(fig)
        paths.append(p)

    # Fig. 1 trajectory
    fig, ax = plt.subplots(figsize=(6, 5.5))
    ax.plot(ref[:, 1], ref[:, 0], color="k", lw=2.5, alpha=0.35, label="reference")
    for r, st in zip(results, styles):
        ax.plot(r.states["y"], r.states["x"], **st)
    ax.plot(base.states["y"][0], base.states["x"][0], "ko", ms=4, label="start")
    ax.set_xlabel("East y (m)")
    ax.set_ylabel("North x (m)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.legend(fontsize=8)
    fig.suptitle(f"Fig. 1 Trajectory ({title})")
    save(fig, FIGURES[0])

    # Fig. 2 position and heading
    fig, axs = plt.subplots(3, 1, figsize=(7, 7), sharex=True)
    axs[0].plot(t0, ref[:, 0], color="k", lw=2.5, alpha=0.35, label="x_r")
    axs[1].plot(t0, ref[:, 1], color="k", lw=2.5, alpha=0.35, label="y_r")
    for r, lg, st in zip(results, logs, styles):
        axs[0].plot(r.states["t"], r.states["x"], **st)
        axs[1].plot(r.states["t"], r.states["y"], **st)
        axs[2].plot(r.states["t"], np.unwrap(r.states["psi"]), **st)
        axs[2].plot(r.states["t"], np.unwrap(np.nan_to_num(lg["psi_star"])), color=st["color"], lw=0.6,
                    alpha=0.5, label=f"psi* ({r.controller})")
    for a, lab in zip(axs, ("x (m)", "y (m)", "psi (rad)")):
        a.set_ylabel(lab)
        a.legend(fontsize=7, loc="best")
    axs[-1].set_xlabel("t (s)")
    fig.suptitle("Fig. 2 Tracking curves of position and heading")
    save(fig, FIGURES[1])

    # Fig. 3 surge speed and yaw rate tracking
    fig, axs = plt.subplots(2, 1, figsize=(7, 5.5), sharex=True)
    for r, lg, st in zip(results, logs, styles):
        axs[0].plot(r.states["t"], r.states["u"], **st)
        axs[0].plot(r.states["t"], lg["u_star"], color=st["color"], lw=0.6, alpha=0.6, label=f"u* ({r.controller})")
        axs[1].plot(r.states["t"], r.states["r"], **st)
        axs[1].plot(r.states["t"], lg["r_star"], color=st["color"], lw=0.6, alpha=0.6, label=f"r* ({r.controller})")
    axs[0].set_ylabel("u (m/s)")
    axs[1].set_ylabel("r (rad/s)")
    axs[1].set_xlabel("t (s)")
    for a in axs:
        a.legend(fontsize=7)
    fig.suptitle("Fig. 3 Tracking curves of surge velocity and yaw rate")
    save(fig, FIGURES[2])

    # Fig. 4 tracking errors
    fig, axs = plt.subplots(3, 1, figsize=(7, 7), sharex=True)
    for r, lg, st in zip(results, logs, styles):
        axs[0].plot(r.states["t"], lg["x_e"], **st)
        axs[1].plot(r.states["t"], lg["y_e"], **st)
        axs[2].plot(r.states["t"], lg["psi_e"], **st)
    for a, lab in zip(axs, ("x_e (m)", "y_e (m)", "psi_e (rad)")):
        a.set_ylabel(lab)
        a.axhline(0, color="k", lw=0.5)
        a.legend(fontsize=7)
    axs[-1].set_xlabel("t (s)")
    fig.suptitle("Fig. 4 Tracking errors of reference trajectory")
    save(fig, FIGURES[3])

    # Fig. 5 velocity errors
    fig, axs = plt.subplots(2, 1, figsize=(7, 5.5), sharex=True)
    for r, lg, st in zip(results, logs, styles):
        axs[0].plot(r.states["t"], lg["u_e"], **st)
        axs[1].plot(r.states["t"], lg["r_e"], **st)
    for a, lab in zip(axs, ("u_e (m/s)", "r_e (rad/s)")):
        a.set_ylabel(lab)
        a.axhline(0, color="k", lw=0.5)
        a.legend(fontsize=7)
    axs[-1].set_xlabel("t (s)")
    fig.suptitle("Fig. 5 Tracking errors of ship velocity")
    save(fig, FIGURES[4])

    # Fig. 6 commanded phi (held) and applied tau against the asymmetric bounds
    fig, axs = plt.subplots(2, 1, figsize=(7, 6), sharex=True)
    for r, st in zip(results, styles):
        s = r.states
        axs[0].plot(s["t"], s["phi_u"], color=st["color"], lw=0.6, alpha=0.5, label=f"phi_u ({r.controller})")
        axs[0].plot(s["t"], s["tau_u"], **dict(st, label=f"tau_u ({r.controller})"))
        axs[1].plot(s["t"], s["phi_r"], color=st["color"], lw=0.6, alpha=0.5, label=f"phi_r ({r.controller})")
        axs[1].plot(s["t"], s["tau_r"], **dict(st, label=f"tau_r ({r.controller})"))
    for a, (lo, hi), lab in zip(axs, (sc.bounds_u, sc.bounds_r), ("surge force (N)", "yaw moment (N·m)")):
        a.axhline(hi, color="k", lw=0.8, ls=":", label="tau+ / tau-")
        a.axhline(lo, color="k", lw=0.8, ls=":")
        span = hi - lo
        a.set_ylim(lo - 0.15 * span, hi + 0.15 * span)
        a.set_ylabel(lab)
        a.legend(fontsize=7, ncol=2)
    axs[-1].set_xlabel("t (s)")
    fig.suptitle("Fig. 6 Held command phi and applied tau against the asymmetric bounds")
    save(fig, FIGURES[5])

    # Fig. 7 inter-event intervals
    fig, axs = plt.subplots(2, 1, figsize=(7, 5.5), sharex=True)
    for r, st in zip(results, styles):
        for a, ch in zip(axs, ("fired_u", "fired_r")):
            t_ev = r.log["t"][r.log[ch] > 0.5]
            if len(t_ev) > 1:
                a.plot(t_ev[1:], np.diff(t_ev), marker=".", ms=3, ls="none", color=st["color"],
                       label=f"{r.controller} ({len(t_ev)} events)")
    for a, lab in zip(axs, ("interval, phi_u (s)", "interval, phi_r (s)")):
        a.set_ylabel(lab)
        a.set_yscale("log")
        a.legend(fontsize=7)
    axs[-1].set_xlabel("t (s)")
    fig.suptitle("Fig. 7 Event-trigger intervals of the inputs phi_u and phi_r")
    save(fig, FIGURES[6])
    return paths
