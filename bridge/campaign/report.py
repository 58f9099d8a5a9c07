"""What a campaign leaves behind: runs.parquet (one row per run), summary.md / summary.csv
(one row per controller), figures, and the worst runs as scenario files with the command
that re-runs each.

Definitions (docs/robustness.md):

* RMS: ``rms_position_error_m`` of the run (after the scenario's settle time);
* holds 1 cm / 2 cm / 5 cm: RMS <= 0.01 m / 0.02 m / 0.05 m;
* lost the track: the boat ends more than LOST_FINAL_ERROR_M (1 m, about a boat length)
  from its reference, or its telemetry left the wire's limits (``diverged``);
* set-point share: set-point messages per physics step; saturated fraction: share of
  samples with an actuator at >= 90 % of its bound;
* on the realistic boat, what the controller saw: ``rms_est_track_m``, the RMS of its
  estimated position against the reference it tracked (the truth's error is this and the
  estimate's own, ``rms_est_x_m`` and ``rms_est_y_m``).
"""
from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np

from bridge.campaign import spec as specs
from bridge.campaign.runner import LOST_FINAL_ERROR_M
from bridge.campaign.toml_out import dumps
from bridge.results import SEEN_KEY, cell

HOLDS = (0.01, 0.02, 0.05)  # m: the RMS a run holds to (summary and tables)
SUMMARY_KEYS = ("runs", "rms_median_m", "rms_p95_m", "rms_max_m", *(f"holds_{100 * h:.0f}cm" for h in HOLDS),
                "lost_track", "setpoint_share_median", "saturated_fraction_median")
SHARES = {f"holds_{100 * h:.0f}cm" for h in HOLDS} | {"lost_track", "setpoint_share_median",
                                                     "saturated_fraction_median"}
SHOWN_MAX_M = 10.0  # figures draw a run above this, or one whose RMS is not finite, at this value
SPLIT_SHARE = 0.5  # a categorical input explaining this share of the variance of log RMS splits the page
WORST_PER_CONTROLLER = 3
TOP_NUMERIC = 3  # the page breaks the RMS down by this many most influential numeric inputs
FIGURES = (("rms_cdf.png", "CDF of RMS per controller"),
           ("rms_by_category.png", "RMS per category (coefficient set, path, GNSS grade) and controller"),
           ("rms_vs_setpoint_share.png", "RMS against set-point share"),
           ("rms_over_inputs.png", "Median RMS over the most influential numeric inputs"))


def _table(table) -> dict[str, np.ndarray]:
    return {name: np.asarray(table.column(name).to_pylist(), dtype=object) for name in table.column_names}


def _num(col) -> np.ndarray:
    return np.array([np.nan if v is None else float(v) for v in col])


def _rms(rows: dict, sel) -> np.ndarray:
    """The RMS of the selected runs, a run that lost its number (not finite) as infinite."""
    rms = _num(rows["rms_position_error_m"][sel])
    return np.where(np.isfinite(rms), rms, np.inf)


def summary(rows: dict, controllers) -> list[dict]:
    out = []
    for c in controllers:
        sel = rows["controller"] == c
        lost = rows["lost_track"][sel].astype(bool)
        finite = _rms(rows, sel)
        out.append({
            "controller": c, "runs": int(sel.sum()),
            "rms_median_m": float(np.median(finite)), "rms_p95_m": float(np.percentile(finite, 95)),
            "rms_max_m": float(np.max(finite)),
            **{f"holds_{100 * h:.0f}cm": float(np.mean(finite <= h)) for h in HOLDS},
            "lost_track": float(np.mean(lost)),
            "setpoint_share_median": float(np.median(_num(rows["setpoint_share"][sel]))),
            "saturated_fraction_median": float(np.median(_num(rows["saturated_fraction"][sel]))),
        })
    return out


def summary_markdown(table: list[dict]) -> str:
    head = "| controller | " + " | ".join(SUMMARY_KEYS) + " |\n|---|" + "---|" * len(SUMMARY_KEYS) + "\n"
    return head + "".join(f"| {r['controller']} | " + " | ".join(_fmt(k, r[k]) for k in SUMMARY_KEYS) + " |\n"
                          for r in table)


def _fmt(key: str, v) -> str:
    if key in SHARES:
        return f"{100 * v:.1f} %"
    return cell(v if not isinstance(v, float) or np.isfinite(v) else None)


def input_names(rows: dict) -> list[str]:
    return sorted(k for k in rows if k.startswith("in."))


def _numeric(col) -> bool:
    return all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in col if v is not None)


def categorical_inputs(rows: dict) -> list[str]:
    """The drawn inputs that are categories (strings, e.g. a coefficient set, a path's kind, a
    GNSS grade), not numbers, and take more than one value."""
    return [k for k in input_names(rows) if not _numeric(rows[k])
            and len({str(v) for v in rows[k] if v is not None}) > 1]


def _as_number(col) -> np.ndarray | None:
    """A numeric input column, or a categorical one as codes; None when constant or empty."""
    vals = [v for v in col if v is not None]
    if not vals:
        return None
    if _numeric(vals):
        x = _num(col)
    else:
        cats = sorted({str(v) for v in vals})
        x = np.array([np.nan if v is None else float(cats.index(str(v))) for v in col])
    return x if np.nanstd(x) > 0 else None


def _rank(x: np.ndarray) -> np.ndarray:
    order = np.argsort(x, kind="stable")
    r = np.empty(len(x))
    r[order] = np.arange(len(x))
    return r


def influence(rows: dict, controller: str, where=True) -> list[tuple[str, float]]:
    """|Spearman rank correlation| of each input with the RMS of ``controller`` (over the rows
    ``where`` selects), largest first."""
    sel = (rows["controller"] == controller) & where
    rms = _rms(rows, sel)
    rms = np.where(np.isfinite(rms), rms, np.max(rms[np.isfinite(rms)]) * 10 if np.isfinite(rms).any() else 1.0)
    out = []
    for name in input_names(rows):
        x = _as_number(rows[name][sel])
        if x is None or np.isnan(x).any():
            continue
        rho = np.corrcoef(_rank(x), _rank(rms))[0, 1]
        out.append((name, float(abs(rho))))
    return sorted(out, key=lambda p: -p[1])


def split_of(rows: dict, controller: str) -> str | None:
    """The categorical input that decides ``controller``'s RMS, if one does: the one whose
    categories explain the largest share (at least SPLIT_SHARE) of the variance of log RMS.
    The page's tables and the numeric figure are then drawn per category of it."""
    sel = rows["controller"] == controller
    y = np.log(np.clip(_rms(rows, sel), 1e-6, SHOWN_MAX_M))
    total = np.sum((y - y.mean()) ** 2)
    best, share = None, SPLIT_SHARE
    for name in categorical_inputs(rows):
        labels = np.asarray(rows[name][sel]).astype(str)
        between = sum(np.sum(labels == v) * (y[labels == v].mean() - y.mean()) ** 2 for v in set(labels))
        if total > 0 and between / total >= share:
            best, share = name, between / total
    return best


def subsets(rows: dict, controller: str) -> list[tuple[str, object]]:
    """(title, selection) per category of split_of, or one subset of every run."""
    name = split_of(rows, controller)
    if name is None:
        return [("", True)]
    short = "set" if name == "in.plant.coefficients" else name.removeprefix("in.")
    labels = np.asarray(rows[name]).astype(str)
    return [(f" ({short} {v})", labels == v) for v in sorted(set(labels))]


def top_numeric(rows: dict, controller: str, n: int, where=True) -> list[str]:
    """The ``n`` numeric inputs of most influence on ``controller``'s RMS, each once (an input
    drawn with another, ``also``, has the same ranks and is left out behind it), seeds left out."""
    sel = (rows["controller"] == controller) & where
    categories = categorical_inputs(rows)
    out, ranks = [], []
    for name, _ in influence(rows, controller, where):
        if name in categories or name.endswith(".seed"):  # a seed's value has no order to follow
            continue
        r = _rank(_num(rows[name][sel]))
        if not any(np.array_equal(r, q) for q in ranks):
            out.append(name)
            ranks.append(r)
    return out[:n]


def figures(rows: dict, controllers, out: Path) -> list[Path]:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for c in controllers:
        rms = np.sort(_num(rows["rms_position_error_m"][rows["controller"] == c]))
        rms = np.where(np.isfinite(rms), rms, 1e3)
        ax.step(rms, np.arange(1, len(rms) + 1) / len(rms), where="post", label=c)
    for x, lab in ((0.01, "1 cm"), (0.05, "5 cm"), (LOST_FINAL_ERROR_M, "1 m")):
        ax.axvline(x, color="grey", lw=0.8, ls=":")
        ax.text(x, 0.02, lab, color="grey", fontsize=8)
    ax.set_xscale("log")
    ax.set_xlabel("RMS position error after settling (m)")
    ax.set_ylabel("share of runs")
    ax.set_title("CDF of the tracking error per controller")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    paths.append(_save(fig, out / "rms_cdf.png"))
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for c in controllers:
        sel = rows["controller"] == c
        ax.scatter(100 * _num(rows["setpoint_share"][sel]), _num(rows["rms_position_error_m"][sel]), s=4,
                   alpha=0.5, label=c)
    ax.set_yscale("log")
    ax.set_xlabel("set-point messages (% of physics steps)")
    ax.set_ylabel("RMS position error (m)")
    ax.set_title("Tracking error against network traffic, one dot per run")
    ax.legend(fontsize=8, markerscale=3)
    ax.grid(alpha=0.3)
    paths.append(_save(fig, out / "rms_vs_setpoint_share.png"))
    paths.append(category_figure(rows, controllers, out / "rms_by_category.png"))
    panels = [[(title, where, name) for name in top_numeric(rows, controllers[0], TOP_NUMERIC + 1, where)]
              for title, where in subsets(rows, controllers[0])]
    if any(panels):
        paths.append(input_figure(rows, controllers, [p for p in panels if p], out / "rms_over_inputs.png"))
    return paths


def _marks(ax) -> None:
    for h, style in ((0.02, "--"), (0.05, ":")):
        ax.axhline(h, color="grey", lw=0.8, ls=style)


def input_figure(rows: dict, controllers, panels, path: Path) -> Path:
    """The RMS over numeric inputs: ``panels`` holds one row of (title, selection, input) per
    subset of the runs; in each panel, per controller, the median RMS of the runs in each
    eighth of the input's draws (the runs as faint dots); 2 cm and 5 cm marked."""
    import matplotlib.pyplot as plt
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    ncol = max(len(r) for r in panels)
    fig, axes = plt.subplots(len(panels), ncol, figsize=(3.4 * ncol, 3.2 * len(panels) + 0.4), sharey=True,
                             squeeze=False)
    for axrow, row in zip(axes, panels):
        for ax in axrow[len(row):]:
            ax.set_visible(False)
        for ax, (title, where, name) in zip(axrow, row):
            for j, c in enumerate(controllers):
                sel = (rows["controller"] == c) & where
                x, y = _num(rows[name][sel]), np.minimum(_rms(rows, sel), SHOWN_MAX_M)
                edges = np.unique(np.quantile(x, np.linspace(0.0, 1.0, 9)))
                bins = np.clip(np.searchsorted(edges, x, side="right") - 1, 0, max(len(edges) - 2, 0))
                filled = [b for b in range(max(len(edges) - 1, 1)) if np.any(bins == b)]
                color = colors[j % len(colors)]
                ax.scatter(x, y, s=2, alpha=0.15, color=color, linewidths=0)
                ax.plot([np.median(x[bins == b]) for b in filled], [np.median(y[bins == b]) for b in filled], "o-",
                        ms=3, lw=1.2, color=color, label=c)
            ax.set_xlabel(name.removeprefix("in.") + title, fontsize=8)
            ax.set_yscale("log")
            _marks(ax)
            ax.grid(alpha=0.3)
        axrow[0].set_ylabel("RMS position error (m)")
    axes[0][0].legend(fontsize=7)
    fig.suptitle(f"Median RMS over the most influential numeric inputs (for {controllers[0]}; "
                 "dots: runs; lines: 2 cm, 5 cm)", fontsize=10)
    return _save(fig, path)


def category_figure(rows: dict, controllers, path: Path) -> Path:
    """The RMS per category: all runs, then one panel per categorical input (coefficient set,
    path, GNSS grade, ...); in each category one box per controller (quartiles, whiskers at
    5 % and 95 %) over its runs drawn as dots; 2 cm and 5 cm marked."""
    import matplotlib.pyplot as plt
    from matplotlib.patches import Patch
    panels = [("all runs", None, ["all"])] + [(name.removeprefix("in."), name, sorted({str(v) for v in rows[name]}))
                                              for name in categorical_inputs(rows)]
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    boxes = sum(len(values) for _, _, values in panels) * len(controllers)
    fig, axes = plt.subplots(1, len(panels), figsize=(max(6.0, 2.0 + 0.3 * boxes), 4.5), sharey=True, squeeze=False,
                             gridspec_kw={"width_ratios": [len(values) for _, _, values in panels]})
    width = 0.8 / len(controllers)
    jitter = np.random.default_rng(0)
    for ax, (title, column, values) in zip(axes[0], panels):
        labels = np.asarray(rows[column]).astype(str) if column is not None else None
        for j, c in enumerate(controllers):
            color = colors[j % len(colors)]
            for i, v in enumerate(values):
                sel = (rows["controller"] == c) & (True if labels is None else labels == v)
                if not np.any(sel):
                    continue
                y = np.minimum(_rms(rows, sel), SHOWN_MAX_M)
                x = i - 0.4 + width * (j + 0.5)
                ax.scatter(x + jitter.uniform(-width / 4, width / 4, len(y)), y, s=4, alpha=0.4, color=color,
                           linewidths=0)
                ax.boxplot([y], positions=[x], widths=0.8 * width, whis=(5, 95), showfliers=False,
                           patch_artist=True, boxprops={"facecolor": color, "alpha": 0.35, "edgecolor": color},
                           medianprops={"color": color}, whiskerprops={"color": color},
                           capprops={"color": color})
        ax.set_xticks(range(len(values)), values, fontsize=8)
        ax.set_xlim(-0.5, len(values) - 0.5)
        ax.set_title(title, fontsize=9)
        ax.set_yscale("log")
        _marks(ax)
        ax.grid(alpha=0.3, axis="y")
    axes[0][0].set_ylabel("RMS position error after settling (m)")
    axes[0][0].text(-0.45, 0.02, "2 cm", color="grey", fontsize=7, va="bottom")
    axes[0][0].text(-0.45, 0.05, "5 cm", color="grey", fontsize=7, va="bottom")
    fig.suptitle("RMS per category and controller (boxes: quartiles, whiskers 5-95 %, dots: runs)", fontsize=10)
    fig.legend(handles=[Patch(color=colors[j % len(colors)], alpha=0.6, label=c) for j, c in enumerate(controllers)],
               loc="upper center", bbox_to_anchor=(0.5, 0.94), fontsize=8, ncol=min(len(controllers), 6),
               frameon=False)
    fig.tight_layout(rect=(0, 0, 1, 0.88))
    return _save(fig, path, tight=False)


def _save(fig, path: Path, tight: bool = True) -> Path:
    import matplotlib.pyplot as plt
    if tight:
        fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def worst(rows: dict, camp: specs.Campaign, out: Path) -> list[str]:
    """The WORST_PER_CONTROLLER runs of largest RMS per controller as scenario files; their commands."""
    out.mkdir(parents=True, exist_ok=True)
    commands = []
    for c in camp.controllers:
        idx = np.flatnonzero(rows["controller"] == c)
        rms = _num(rows["rms_position_error_m"][idx])
        order = idx[np.argsort(-np.where(np.isfinite(rms), rms, np.inf), kind="stable")][:WORST_PER_CONTROLLER]
        for i in order:
            run = int(rows["run"][i])
            path = out / f"{c}-run{run:05d}.toml"
            header = (f"campaign {camp.name}, run {run}, controller {c}: RMS "
                      f"{cell(_num([rows['rms_position_error_m'][i]])[0])} m\n"
                      f"drawn: {json.dumps(camp.draws[run])}")
            path.write_text(dumps(camp.document(run), header))
            commands.append(f"msv-hil run {path} --controller {c} --transport inprocess --compare none "
                            f"--out {out / path.stem}")
    return commands


def write(camp: specs.Campaign, chunk_files, out: Path) -> dict:
    """runs.parquet, summary.md/.csv, figures/ and worst/ from the chunk files."""
    import pyarrow.parquet as pq
    from bridge.campaign.runner import check_rows, read_rows
    table = read_rows(chunk_files).sort_by([("controller", "ascending"), ("run", "ascending")])
    check_rows(table, camp)  # exactly the campaign's runs, each once, or nothing is written
    pq.write_table(table, out / "runs.parquet")
    rows = _table(table)
    model_ratios(rows, camp)
    summ = summary(rows, camp.controllers)
    with (out / "summary.csv").open("w", newline="") as fh:
        w = csv.DictWriter(fh, ["controller", *SUMMARY_KEYS])
        w.writeheader()
        w.writerows(summ)
    md = summary_markdown(summ)
    (out / "summary.md").write_text(md)
    figs = figures(rows, camp.controllers, out / "figures")
    commands = worst(rows, camp, out / "worst")
    (out / "worst" / "commands.txt").write_text("\n".join(commands) + "\n")
    res = {"rows": rows, "summary": summ, "markdown": md, "figures": figs, "commands": commands}
    (out / "campaign.md").write_text(page(camp, res, "figures"))
    return res


def _groups(rows: dict, column: str, bins) -> list[tuple[str, np.ndarray]]:
    col = rows[column]
    if bins is None:
        return [(str(v), col == v) for v in sorted({str(x) for x in col})]
    x = _num(col)
    return [(f"{lo:g}-{hi:g}", (x >= lo) & (x < hi if hi != bins[-1] else x <= hi)) for lo, hi in zip(bins, bins[1:])]


def _cells(rows: dict, controllers, column: str, bins=None, where=True):
    """(group name, controller, rows selected) for each group of ``column`` and controller that
    has rows among those ``where`` selects."""
    for name, sel_g in _groups(rows, column, bins):
        for c in controllers:
            sel = sel_g & (rows["controller"] == c) & where
            if sel.any():
                yield name, c, sel


def breakdown(rows: dict, controllers, column: str, bins=None, label: str | None = None, where=True) -> str:
    """Per group of ``column`` (its values, or ``bins``) and controller, over the rows ``where``
    selects: median and p95 RMS, share holding 1, 2 and 5 cm, share lost, median set-point share."""
    holds = " | ".join(f"holds {100 * h:.0f} cm" for h in HOLDS)
    head = (f"| {label or column} | controller | runs | median RMS (m) | p95 RMS (m) | {holds} | lost | "
            "median set-points |\n|---|---|---|---|---|" + "---|" * len(HOLDS) + "---|---|\n")
    body = []
    for name, c, sel in _cells(rows, controllers, column, bins, where):
        rms = _rms(rows, sel)
        shares = " | ".join(f"{100 * np.mean(rms <= h):.0f} %" for h in HOLDS)
        body.append(f"| {name} | {c} | {int(sel.sum())} | {cell(float(np.median(rms)), 3)} | "
                    f"{cell(float(np.percentile(rms, 95)), 3)} | {shares} | "
                    f"{100 * np.mean(rows['lost_track'][sel].astype(bool)):.0f} % | "
                    f"{100 * np.median(_num(rows['setpoint_share'][sel])):.1f} % |")
    return head + "\n".join(body) + "\n"


def seen_breakdown(rows: dict, controllers, column: str, label: str) -> str:
    """Per group of ``column`` and controller, on the realistic boat: the RMS against the truth
    beside its two parts, the estimate against the reference (what the controller saw and
    steered on, ``SEEN_KEY``) and the estimate against the truth (position, ``rms_est_x_m`` and
    ``rms_est_y_m``): median and p95 of the first two, shares of what was seen within 2 and 5 cm,
    median of the third."""
    head = (f"| {label} | controller | runs | truth: median / p95 RMS (m) | seen: median / p95 RMS (m) | "
            "seen holds 2 cm | seen holds 5 cm | estimate's error: median (m) |\n|---|---|---|---|---|---|---|---|\n")
    body = []
    for name, c, sel in _cells(rows, controllers, column):
        truth, seen = _rms(rows, sel), _num(rows[SEEN_KEY][sel])
        seen = np.where(np.isfinite(seen), seen, np.inf)
        est = np.hypot(_num(rows["rms_est_x_m"][sel]), _num(rows["rms_est_y_m"][sel]))
        body.append(f"| {name} | {c} | {int(sel.sum())} | {cell(float(np.median(truth)), 3)} / "
                    f"{cell(float(np.percentile(truth, 95)), 3)} | {cell(float(np.median(seen)), 3)} / "
                    f"{cell(float(np.percentile(seen, 95)), 3)} | {100 * np.mean(seen <= 0.02):.0f} % | "
                    f"{100 * np.mean(seen <= 0.05):.0f} % | {cell(float(np.nanmedian(est)), 3)} |")
    return head + "\n".join(body) + "\n"


def add_column(rows: dict, name: str, values: np.ndarray) -> None:
    rows[name] = np.asarray(values, dtype=object)


def model_ratios(rows: dict, camp: specs.Campaign) -> None:
    """Columns model.m_u_ratio = m_u / m11 and model.m_r_ratio = m_r / m33: what the controller
    believes over what the boat is (1 = exact model)."""
    cache = {}
    ru, rr = [], []
    for run in rows["run"]:
        run = int(run)
        if run not in cache:
            sc = camp.scenario(run)
            cache[run] = (sc.gains.m_u / sc.coefficients.m11, sc.gains.m_r / sc.coefficients.m33)
        ru.append(cache[run][0])
        rr.append(cache[run][1])
    add_column(rows, "model.m_u_ratio", ru)
    add_column(rows, "model.m_r_ratio", rr)


def page(camp: specs.Campaign, res: dict, figures_rel: str) -> str:
    """The campaign's tables and figures as markdown (docs/robustness.md quotes it)."""
    rows, ctrl = res["rows"], camp.controllers
    lines = [f"Campaign `{camp.name}` (`{camp.file}`): {camp.runs} draws x {len(ctrl)} controllers = "
             f"{camp.runs * len(ctrl)} runs, seed {camp.seed}.", "", "### Summary per controller", "",
             res["markdown"]]
    sets = "in.plant.coefficients" if "in.plant.coefficients" in rows else "coefficients"
    lines += ["### By coefficient set", "", breakdown(rows, ctrl, sets, label="set")]
    split = split_of(rows, ctrl[0])
    if split is not None and split != sets:
        lines += [f"### By {split.removeprefix('in.')}", "", breakdown(rows, ctrl, split,
                                                                      label=split.removeprefix("in."))]
    if SEEN_KEY in rows and np.isfinite(_num(rows[SEEN_KEY])).any():
        by = split if split is not None else sets
        lines += [f"### What the controller saw, by {by.removeprefix('in.')} (its estimate against the reference, "
                  "and the estimate's own error)", "", seen_breakdown(rows, ctrl, by, by.removeprefix("in."))]
    parts = subsets(rows, ctrl[0])  # the tables per category of the input that decides, if one does
    for title, where in parts:
        lines += [f"### By reference{title}", "", breakdown(rows, ctrl, "reference_kind", label="reference",
                                                            where=where)]
        if "in.disturbance.scale" in rows:
            lines += [f"### By sea state{title} (factor on every disturbance amplitude)", "",
                      breakdown(rows, ctrl, "in.disturbance.scale", [0.0, 0.5, 1.0, 1.5, 2.0], "sea factor",
                                where=where)]
        bins = [0.5, 0.8, 0.95, 1.05, 1.2, 2.0]
        lines += [f"### By the controller's surge model{title} (m_u over the boat's m11)", "",
                  breakdown(rows, ctrl, "model.m_u_ratio", bins, "m_u / m11", where=where),
                  f"### By the controller's yaw model{title} (m_r over the boat's m33)", "",
                  breakdown(rows, ctrl, "model.m_r_ratio", bins, "m_r / m33", where=where)]
        for name in categorical_inputs(rows):
            if name not in (sets, split, "in.reference.kind"):
                lines += [f"### By {name.removeprefix('in.')}{title}", "",
                          breakdown(rows, ctrl, name, label=name.removeprefix("in."), where=where)]
        for name in top_numeric(rows, ctrl[0], TOP_NUMERIC, where):
            x = _num(rows[name][(rows["controller"] == ctrl[0]) & where])
            edges = list(np.unique(np.quantile(x, np.linspace(0.0, 1.0, 4))))
            if len(edges) > 2 and name != "in.disturbance.scale":
                lines += [f"### By {name.removeprefix('in.')}{title} (thirds of its runs)", "",
                          breakdown(rows, ctrl, name, edges, name.removeprefix("in."), where=where)]
    for title, where in parts:
        infl = influence(rows, ctrl[0], where)
        lines += [f"### Inputs by influence on the RMS of `{ctrl[0]}`{title} (|Spearman rank correlation|)", "",
                  "| input | rho |", "|---|---|"] + [f"| `{k.removeprefix('in.')}` | {v:.2f} |" for k, v in infl] + [""]
    drawn = {f.name for f in res["figures"]}
    lines += ["### Figures", ""] + [f"![{title}]({figures_rel}/{name})\n" for name, title in FIGURES if name in drawn]
    lines += ["### The worst runs, each re-runnable as a single scenario", "", "```"] + res["commands"] + ["```", ""]
    return "\n".join(lines)
