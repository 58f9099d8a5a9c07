"""Campaign files: a base scenario, the controllers to compare, and what varies from run to run.

    [campaign]
    name = "robustness"
    scenario = "paper"                  # packaged name, or a path relative to this file
    controllers = ["paper", "los-pid"]  # bridge.campaign.control.BATCH_VARIANTS
    runs = 2000                         # draws; each draw runs under every controller
    seed = 1
    chunk_runs = 200                    # runs per task (optional; default: about 4e6 boat-steps)

    [set]                               # the same value in every run (dotted scenario keys)
    "scenario.duration" = 120.0

    [vary."plant.overrides.m"]          # one table per varied key: exactly one of
    uniform = [0.7, 1.3]                #   uniform = [lo, hi], normal = [mean, std],
    relative = true                     #   integers = [lo, hi] (inclusive), choice = [...],
                                        #   grid = [...]; relative = true multiplies the base value

Keys are a scenario's dotted keys (``plant.initial_state[1]``, ``disturbance.sinusoid[0].amplitude``,
``reference`` for a whole table, ``reference.speed``), plus ``disturbance.scale``, a factor on
every disturbance amplitude. Random keys are drawn independently per run from
``numpy.random.default_rng(seed)`` in sorted key order; grid keys form a Cartesian product
that run i walks as i mod (grid size). Every run's scenario is validated as a scenario file
is: a mistake names the campaign file, the key (and the run) and stops before anything runs.
"""
from __future__ import annotations

import copy
import hashlib
import json
import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from bridge.campaign.control import BATCH_VARIANTS as VARIANTS
from bridge import scenario as scenarios
from bridge.config import ConfigError, Field, load_toml, read_table

DISTRIBUTIONS = ("uniform", "normal", "integers", "choice", "grid")
SCALE_KEY = "disturbance.scale"
# the batch steps one time grid, one model and one guidance form per chunk
FIXED = {"scenario.dt", "scenario.sensor_every", "scenario.duration", "scenario.settle_time", "plant.model",
         "controller.sway_form", "rbf.n_u", "rbf.n_v", "rbf.n_r", "rbf.n_phi"}
_CAMPAIGN = [
    Field("name", str, doc="campaign name"),
    Field("description", str, "", doc="one line"),
    Field("scenario", str, doc="base scenario: packaged name or TOML path (relative to the campaign file)"),
    Field("runs", int, min=1, max=10_000_000, doc="number of draws (each runs under every controller)"),
    Field("seed", int, 0, min=0, max=2**63 - 1, doc="seed of the draws"),
    Field("chunk_runs", int, 0, min=0, max=1_000_000, doc="runs per task; 0 = about 4e6 boat-steps per task"),
]
_STEP = re.compile(r"([A-Za-z_][A-Za-z0-9_]*)(?:\[(\d+)\])?$")
CHUNK_BOAT_STEPS = 4e6  # a few seconds of one worker


@dataclass(frozen=True)
class Campaign:
    name: str
    file: str
    description: str
    base: dict  # the base scenario's TOML document, with [set] applied
    base_file: str
    controllers: tuple[str, ...]
    runs: int
    seed: int
    chunk_runs: int
    vary: dict  # key -> distribution table
    draws: "Draws"  # per run: {key: value}, made on demand

    def document(self, run: int) -> dict:
        """The scenario document of draw ``run``."""
        return apply(self.base, self.draws[run], f"{self.name}-run{run:05d}")

    def scenario(self, run: int):
        return scenarios.from_document(self.document(run), f"{self.file} (run {run})")

    def chunks(self) -> list[tuple[str, str, int, int]]:
        """(chunk id, controller, first run, end run) of every task."""
        return [(f"{c}-{i:07d}", c, i, min(i + self.chunk_runs, self.runs))
                for c in self.controllers for i in range(0, self.runs, self.chunk_runs)]

    def fingerprint(self) -> str:
        blob = json.dumps([self.base, self.controllers, self.runs, self.seed, self.chunk_runs, self.vary],
                          sort_keys=True, default=str)
        return hashlib.sha256(blob.encode()).hexdigest()[:16]


def _path(key: str, file, where: str) -> list[tuple[str, int | None]]:
    steps = []
    for part in key.split("."):
        m = _STEP.match(part)
        if not m:
            raise ConfigError(file, where, f"{key!r} is not a dotted scenario key (e.g. plant.overrides.m)")
        steps.append((m.group(1), None if m.group(2) is None else int(m.group(2))))
    return steps


def _get(doc: dict, key: str):
    node: Any = doc
    for name, index in _path(key, "", key):
        if not isinstance(node, dict) or name not in node:
            return None
        node = node[name]
        if index is not None:
            if not isinstance(node, list) or index >= len(node):
                return None
            node = node[index]
    return node


def _set(doc: dict, key: str, value) -> None:
    steps = _path(key, "", key)
    node: Any = doc
    for i, (name, index) in enumerate(steps):
        last = i == len(steps) - 1
        if index is None:
            if last:
                node[name] = value
            else:
                node = node.setdefault(name, {})
                if not isinstance(node, dict):
                    raise ValueError(f"{key}: {name} is not a table")
        else:
            seq = node.get(name)
            if not isinstance(seq, list) or index >= len(seq):
                raise ValueError(f"{key}: the base scenario has no {name}[{index}]")
            if last:
                seq[index] = value
            else:
                node = seq[index]


def apply(base: dict, values: dict, name: str | None = None) -> dict:
    """The base document with ``values`` set (``disturbance.scale`` last, on every amplitude)."""
    doc = copy.deepcopy(base)
    for key, value in values.items():
        if key != SCALE_KEY:
            _set(doc, key, copy.deepcopy(value))
    scale = values.get(SCALE_KEY)
    if scale is not None:
        dist = doc.get("disturbance", {})
        for s in dist.get("sinusoid", []):
            if "amplitude" in s:
                s["amplitude"] = s["amplitude"] * scale
        rnd = dist.get("random")
        if isinstance(rnd, dict) and "amplitude" in rnd:
            rnd["amplitude"] = [a * scale for a in rnd["amplitude"]]
    if name is not None:
        doc.setdefault("scenario", {})["name"] = name
    return doc


def _base_value(base_sc, base_doc: dict, key: str, file, where: str) -> float:
    """The base scenario's value of ``key`` (its default when the file does not set it)."""
    if key == SCALE_KEY:
        return 1.0
    value = _get(base_doc, key)
    if value is None:
        section, _, name = key.partition(".")
        holder = {"controller": base_sc.gains, "trigger": base_sc.trigger, "rbf": base_sc.rbf,
                  "los_pid": base_sc.los_pid}.get(section)
        if section == "plant" and name.startswith("overrides."):
            holder, name = base_sc.coefficients, name.removeprefix("overrides.")
        value = getattr(holder, name, None) if holder is not None else None
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(file, where, f"relative = true needs a numeric base value of {key}, got {value!r}")
    return float(value)


def _distribution(key: str, table: Any, file) -> tuple[str, Any, bool]:
    where = f"vary.{key}"
    if not isinstance(table, dict):
        raise ConfigError(file, where, "expected a table with one of " + ", ".join(DISTRIBUTIONS))
    unknown = set(table) - set(DISTRIBUTIONS) - {"relative"}
    if unknown:
        raise ConfigError(file, f"{where}.{sorted(unknown)[0]}",
                          f"unknown key; allowed: {', '.join(DISTRIBUTIONS)}, relative")
    kinds = [k for k in DISTRIBUTIONS if k in table]
    if len(kinds) != 1:
        raise ConfigError(file, where, f"expected exactly one of {', '.join(DISTRIBUTIONS)}, got {kinds or 'none'}")
    kind = kinds[0]
    arg = table[kind]
    relative = table.get("relative", False)
    if not isinstance(relative, bool):
        raise ConfigError(file, f"{where}.relative", f"expected true or false, got {relative!r}")
    if not isinstance(arg, list) or not arg:
        raise ConfigError(file, f"{where}.{kind}", f"expected a non-empty list, got {arg!r}")
    if kind in ("uniform", "normal", "integers"):
        ok = len(arg) == 2 and all(isinstance(a, (int, float)) and not isinstance(a, bool) and math.isfinite(a)
                                   for a in arg)
        if not ok or (kind == "integers" and not all(isinstance(a, int) for a in arg)):
            raise ConfigError(file, f"{where}.{kind}", f"expected two {'integers' if kind == 'integers' else 'numbers'}"
                              f", got {arg!r}")
        if (kind == "normal" and arg[1] < 0) or (kind != "normal" and arg[1] < arg[0]):
            raise ConfigError(file, f"{where}.{kind}", "expected [lo, hi] with lo <= hi" if kind != "normal"
                              else "expected [mean, std] with std >= 0")
    if relative and (kind in ("integers",) or not all(isinstance(a, (int, float)) and not isinstance(a, bool)
                                                      for a in arg)):
        raise ConfigError(file, f"{where}.relative", f"needs numbers (uniform, normal, choice or grid), not {kind}")
    return kind, arg, relative


class Draws(Sequence):
    """Every run's drawn values, made on demand (a run's ``{key: value}`` by index or slice):
    random keys as columns of the draws (8 bytes a run; a choice as indices into its list), grid
    keys from the run's index in mixed radix (the last grid key varies fastest, as
    ``itertools.product`` orders them), so a grid of any size costs its value lists only."""

    def __init__(self, vary: dict, runs: int, seed: int, factors: dict | None = None):
        rng = np.random.default_rng(seed)
        self.runs = runs
        self.factors = dict(factors or {})  # key -> the base value a relative key multiplies
        self.columns: dict[str, tuple[str, np.ndarray, list]] = {}
        for key in sorted(vary):  # the draws in sorted key order, one column per key
            kind, arg, _ = vary[key]
            if kind == "uniform":
                self.columns[key] = (kind, rng.uniform(arg[0], arg[1], runs), arg)
            elif kind == "normal":
                self.columns[key] = (kind, rng.normal(arg[0], arg[1], runs), arg)
            elif kind == "integers":
                self.columns[key] = (kind, rng.integers(arg[0], arg[1], runs, endpoint=True), arg)
            elif kind == "choice":
                self.columns[key] = (kind, rng.integers(0, len(arg), runs), arg)
        self.grid = [(k, vary[k][1]) for k in sorted(k for k, (kind, _, _) in vary.items() if kind == "grid")]
        self.grid_size = math.prod(len(values) for _, values in self.grid)
        self.keys = sorted(list(self.columns) + [k for k, _ in self.grid])

    def with_factors(self, factors: dict) -> "Draws":
        new = copy.copy(self)
        new.factors = dict(factors)
        return new

    def __len__(self) -> int:
        return self.runs

    def __getitem__(self, i):
        if isinstance(i, slice):
            return [self[j] for j in range(*i.indices(self.runs))]
        if i < 0:
            i += self.runs
        if not 0 <= i < self.runs:
            raise IndexError(f"run {i} of {self.runs}")
        out = {}
        for key, (kind, col, arg) in self.columns.items():
            x = col[i]
            out[key] = arg[int(x)] if kind == "choice" else (int(x) if kind == "integers" else float(x))
        index = i % self.grid_size if self.grid else 0
        for key, values in reversed(self.grid):
            index, digit = divmod(index, len(values))
            out[key] = values[digit]
        for key, factor in self.factors.items():
            out[key] = out[key] * factor
        return {k: out[k] for k in self.keys}


def load(path: str | Path) -> Campaign:
    path = Path(path)
    doc = load_toml(path)
    file = str(path)
    for section in doc:
        if section not in ("campaign", "set", "vary"):
            raise ConfigError(file, section, "unknown section; allowed: campaign, set, vary")
    table = doc.get("campaign", {})
    if not isinstance(table, dict) or "controllers" not in table:
        raise ConfigError(file, "campaign.controllers", f"missing value: expected a list of {', '.join(VARIANTS)}")
    controllers = table["controllers"]
    head = read_table({k: v for k, v in table.items() if k != "controllers"}, _CAMPAIGN, file, "campaign")
    if (not isinstance(controllers, list) or not controllers or any(c not in VARIANTS for c in controllers)
            or len(set(controllers)) != len(controllers)):
        raise ConfigError(file, "campaign.controllers", f"expected distinct names from {', '.join(VARIANTS)}, "
                          f"got {controllers!r}")
    ref = head["scenario"]
    base_path = path.parent / ref if (ref.endswith(".toml") and not Path(ref).is_absolute()) else ref
    try:
        base_path = scenarios.resolve(base_path)
        base_doc = load_toml(base_path)
        base_sc = scenarios.from_document(base_doc, str(base_path))
    except ConfigError as exc:
        raise ConfigError(file, "campaign.scenario", str(exc)) from None
    fixed = doc.get("set", {})
    if not isinstance(fixed, dict):
        raise ConfigError(file, "set", "expected a table of \"dotted.key\" = value")
    base = copy.deepcopy(base_doc)
    for key, value in fixed.items():
        _path(key, file, f"set.{key}")
        try:
            base = apply(base, {key: value})
        except ValueError as exc:
            raise ConfigError(file, f"set.{key}", str(exc)) from None
    try:
        base_sc = scenarios.from_document(base, file)
    except ConfigError as exc:
        raise ConfigError(file, f"set.{exc.key}", str(exc).split(": ", 2)[-1]) from None
    vary_doc = doc.get("vary", {})
    if not isinstance(vary_doc, dict):
        raise ConfigError(file, "vary", "expected tables [vary.\"dotted.key\"]")
    vary = {}
    for key, table in vary_doc.items():
        _path(key, file, f"vary.{key}")
        if key in FIXED:
            raise ConfigError(file, f"vary.{key}", "cannot vary within a campaign (one time grid, model and "
                              "network per batch); set it in [set] or the base scenario")
        vary[key] = _distribution(key, table, file)
    draws = Draws(vary, head["runs"], head["seed"])
    draws = draws.with_factors({key: _base_value(base_sc, base, key, file, f"vary.{key}")
                                for key, (_, _, relative) in vary.items() if relative})
    chunk = head["chunk_runs"] or max(1, int(CHUNK_BOAT_STEPS // max(1, base_sc.samples * base_sc.sensor_every)))
    camp = Campaign(name=head["name"], file=file, description=head["description"], base=base,
                    base_file=str(base_path), controllers=tuple(controllers), runs=head["runs"], seed=head["seed"],
                    chunk_runs=min(chunk, head["runs"]), vary={k: list(v) for k, v in vary.items()},
                    draws=draws)
    validate_runs(camp)
    return camp


def validate_runs(camp: Campaign) -> None:
    """Build every run's scenario (as a scenario file is checked) before anything runs; each
    is checked against the first and dropped (memory stays that of one)."""
    from bridge.campaign.engine import check_uniform
    first = None
    for i in range(camp.runs):
        try:
            sc = camp.scenario(i)
        except ValueError as exc:  # ConfigError, or a key the base scenario lacks
            key = exc.key if isinstance(exc, ConfigError) else "value"
            msg = str(exc).split(": ", 2)[-1] if isinstance(exc, ConfigError) else str(exc)
            raise ConfigError(camp.file, f"run {i}: {key}", f"{msg} (drawn: {_drawn_text(camp.draws[i])})") from None
        first = sc if first is None else first
        try:
            check_uniform([first, sc])
        except ValueError as exc:
            raise ConfigError(camp.file, "vary", str(exc)) from None


def _drawn_text(values: dict) -> str:
    return ", ".join(f"{k} = {v!r}" for k, v in values.items())


def flatten(draw: dict) -> dict[str, Any]:
    """The drawn inputs of a run as result columns (a whole table, e.g. ``reference``, flattened)."""
    out = {}
    for key, value in draw.items():
        if isinstance(value, dict):
            for k, v in value.items():
                out[f"{key}.{k}"] = v if not isinstance(v, list) else json.dumps(v)
        else:
            out[key] = value
    return out
