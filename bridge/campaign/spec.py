"""Campaign files: a base scenario, the controllers to compare, and what varies from run to run.

    [campaign]
    name = "robustness"
    scenario = "paper"                  # packaged name, or a path relative to this file
    controllers = ["paper", "los-pid"]  # any of autopilot.variants.VARIANTS
    runs = 2000                         # draws; each draw runs under every controller
    seed = 1
    chunk_runs = 200                    # runs per task (optional; default: about 4e6 boat-steps on
                                        #   the batch engine, 5e4 on the single-run core)

    [set]                               # the same value in every run (dotted scenario keys)
    "scenario.duration" = 120.0

    [vary."plant.overrides.m"]          # one table per varied key: exactly one of
    uniform = [0.7, 1.3]                #   uniform = [lo, hi], log_uniform = [lo, hi] (0 < lo:
                                        #   uniform in log, e.g. x0.5 to x2), normal = [mean, std],
    relative = true                     #   integers = [lo, hi] (inclusive), choice = [...],
                                        #   grid = [...]; relative = true multiplies the base value
    also = ["plant.overrides.I_z"]      # optional: keys that take the same draw (relative: the
                                        #   same factor, each on its own base value)

    [vary."sensors.gnss.grade"]
    choice = ["rtk", "standard"]
    with = {"estimator.sd_pos" = [0.0085, 1.3]}  # optional, for choice and grid: keys that take
                                        #   the value at the drawn one's place in their own list

Keys are a scenario's dotted keys (``plant.initial_state[1]``, ``disturbance.sinusoid[0].amplitude``,
``reference`` for a whole table, ``reference.speed``), plus ``disturbance.scale``, a factor on
every disturbance amplitude. A relative key the base file does not set is taken from the
parsed scenario (e.g. ``thrusters.yaw.time_constant_reverse``, which defaults to the ahead
value) or the schema's default. Random keys are drawn independently per run from
``numpy.random.default_rng(seed)`` in sorted key order; grid keys form a Cartesian product
that run i walks as i mod (grid size). Every run's scenario is validated as a scenario file
is: a mistake names the campaign file, the key (and the run) and stops before anything runs.

Each controller's runs take one of two paths (`paths`): the batch engine
(bridge.campaign.engine, many boats at once, on ground truth or on the boat's sensors and
estimator: every controller variant has its batch form) when it can fly every run
(`engine.refusal`: the runs' sensors share their schedule); otherwise the single-run core
(bridge.campaign.single: the nodes of `msv-hil run --transport inprocess`, one run after another).
"""
from __future__ import annotations

import copy
import dataclasses
import hashlib
import json
import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from autopilot import variants
from bridge import scenario as scenarios
from bridge.config import ConfigError, Field, load_toml, read_table

DISTRIBUTIONS = ("uniform", "log_uniform", "normal", "integers", "choice", "grid")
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
    Field("chunk_runs", int, 0, min=0, max=1_000_000, doc="runs per task; 0 = about 4e6 boat-steps per batch task, "
          "5e4 per single-run task"),
]
_STEP = re.compile(r"([A-Za-z_][A-Za-z0-9_]*)(?:\[(\d+)\])?$")
CHUNK_BOAT_STEPS = {"batch": 4e6, "single": 5e4}  # a few seconds of one worker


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
    paths: dict  # controller -> "batch" or "single" (see the module's docstring)
    chunk_sizes: dict  # controller -> runs per task

    def document(self, run: int) -> dict:
        """The scenario document of draw ``run``."""
        return apply(self.base, self.draws[run], f"{self.name}-run{run:05d}")

    def scenario(self, run: int):
        return scenarios.from_document(self.document(run), f"{self.file} (run {run})")

    def chunks(self) -> list[tuple[str, str, int, int]]:
        """(chunk id, controller, first run, end run) of every task."""
        return [(f"{c}-{i:07d}", c, i, min(i + self.chunk_sizes[c], self.runs))
                for c in self.controllers for i in range(0, self.runs, self.chunk_sizes[c])]

    def fingerprint(self) -> str:
        blob = json.dumps([self.base, self.controllers, self.runs, self.seed, self.chunk_sizes, self.vary],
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


def _parsed_value(base_sc, key: str):
    """``key``'s value in the parsed scenario (defaults filled in), or None."""
    section, _, name = key.partition(".")
    holder = {"controller": base_sc.gains, "trigger": base_sc.trigger, "rbf": base_sc.rbf,
              "los_pid": base_sc.los_pid, "estimator": base_sc.estimator}.get(section)
    if section == "plant" and name.startswith("overrides."):
        holder, name = base_sc.coefficients, name.removeprefix("overrides.")
    if section == "thrusters" and base_sc.thrusters is not None:
        channel, _, name = name.partition(".")
        holder = dict(zip(("surge", "yaw"), base_sc.thrusters)).get(channel)
    if section == "sensors":
        table, _, sub = name.partition(".")
        values = base_sc.sensors.get(table) if sub else base_sc.sensors
        return values.get(sub or name) if isinstance(values, dict) else None
    return getattr(holder, name, None) if holder is not None else None


def _schema_default(key: str):
    section, _, name = key.rpartition(".")
    for table, fields in scenarios.schema():
        if table == section:
            return next((f.default for f in fields if f.name == name), None)
    return None


def _base_value(base_sc, base_doc: dict, key: str, file, where: str) -> float:
    """The base scenario's value of ``key`` (its default when the file does not set it)."""
    if key == SCALE_KEY:
        return 1.0
    value = _get(base_doc, key)
    if value is None:
        value = _parsed_value(base_sc, key)
    if value is None:
        value = _schema_default(key)
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(file, where, f"relative = true needs a numeric base value of {key}, got {value!r}")
    return float(value)


def _distribution(key: str, table: Any, file) -> tuple[str, Any, bool, list[str]]:
    where = f"vary.{key}"
    if not isinstance(table, dict):
        raise ConfigError(file, where, "expected a table with one of " + ", ".join(DISTRIBUTIONS))
    unknown = set(table) - set(DISTRIBUTIONS) - {"relative", "also", "with"}
    if unknown:
        raise ConfigError(file, f"{where}.{sorted(unknown)[0]}",
                          f"unknown key; allowed: {', '.join(DISTRIBUTIONS)}, relative, also, with")
    also = table.get("also", [])
    if not isinstance(also, list) or not all(isinstance(k, str) for k in also):
        raise ConfigError(file, f"{where}.also", f"expected a list of dotted scenario keys, got {also!r}")
    for other in also:
        _path(other, file, f"{where}.also")
        if other in FIXED or other == SCALE_KEY or other == key:
            raise ConfigError(file, f"{where}.also", f"{other!r} cannot take {key}'s draw")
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
    if kind in ("uniform", "log_uniform", "normal", "integers"):
        ok = len(arg) == 2 and all(isinstance(a, (int, float)) and not isinstance(a, bool) and math.isfinite(a)
                                   for a in arg)
        if not ok or (kind == "integers" and not all(isinstance(a, int) for a in arg)):
            raise ConfigError(file, f"{where}.{kind}", f"expected two {'integers' if kind == 'integers' else 'numbers'}"
                              f", got {arg!r}")
        if (kind == "normal" and arg[1] < 0) or (kind != "normal" and arg[1] < arg[0]):
            raise ConfigError(file, f"{where}.{kind}", "expected [lo, hi] with lo <= hi" if kind != "normal"
                              else "expected [mean, std] with std >= 0")
        if kind == "log_uniform" and not arg[0] > 0:
            raise ConfigError(file, f"{where}.{kind}", f"expected 0 < lo <= hi, got {arg!r}")
    if relative and (kind in ("integers",) or not all(isinstance(a, (int, float)) and not isinstance(a, bool)
                                                      for a in arg)):
        raise ConfigError(file, f"{where}.relative",
                          f"needs numbers (uniform, log_uniform, normal, choice, grid), not {kind}")
    return kind, arg, relative, also, _paired(key, table.get("with", {}), kind, arg, file)


def _paired(key: str, table: Any, kind: str, arg: list, file) -> dict:
    """``with``: other keys, each with a list of as many values as ``arg``, taking the value at
    the place of the one drawn (a choice's or a grid's)."""
    where = f"vary.{key}.with"
    if not isinstance(table, dict):
        raise ConfigError(file, where, f"expected a table of \"dotted.key\" = [values], got {table!r}")
    if table and kind not in ("choice", "grid"):
        raise ConfigError(file, where, f"needs a choice or a grid, not {kind}")
    for other, values in table.items():
        _path(other, file, f"{where}.{other}")
        if other in FIXED or other == SCALE_KEY or other == key:
            raise ConfigError(file, f"{where}.{other}", f"{other!r} cannot follow {key}")
        if not isinstance(values, list) or len(values) != len(arg):
            raise ConfigError(file, f"{where}.{other}", f"expected a list of {len(arg)} values, one for each of "
                              f"{key}'s, got {values!r}")
    return dict(table)


class Draws(Sequence):
    """Every run's drawn values, made on demand (a run's ``{key: value}`` by index or slice):
    random keys as columns of the draws (8 bytes a run; a choice as indices into its list), grid
    keys from the run's index in mixed radix (the last grid key varies fastest, as
    ``itertools.product`` orders them), so a grid of any size costs its value lists only. A key
    named in another's ``also`` takes that key's draw, one in its ``with`` the value at the drawn
    one's place; ``factors`` multiply relative keys (not a ``with`` key's values)."""

    def __init__(self, vary: dict, runs: int, seed: int, factors: dict | None = None):
        rng = np.random.default_rng(seed)
        self.runs = runs
        self.factors = dict(factors or {})  # key -> the base value a relative key multiplies
        self.columns: dict[str, tuple[str, np.ndarray, list]] = {}
        for key in sorted(vary):  # the draws in sorted key order, one column per key
            kind, arg = vary[key][:2]
            if kind == "uniform":
                self.columns[key] = (kind, rng.uniform(arg[0], arg[1], runs), arg)
            elif kind == "log_uniform":
                self.columns[key] = (kind, np.exp(rng.uniform(math.log(arg[0]), math.log(arg[1]), runs)), arg)
            elif kind == "normal":
                self.columns[key] = (kind, rng.normal(arg[0], arg[1], runs), arg)
            elif kind == "integers":
                self.columns[key] = (kind, rng.integers(arg[0], arg[1], runs, endpoint=True), arg)
            elif kind == "choice":
                self.columns[key] = (kind, rng.integers(0, len(arg), runs), arg)
        self.grid = [(k, vary[k][1]) for k in sorted(k for k, table in vary.items() if table[0] == "grid")]
        self.grid_size = math.prod(len(values) for _, values in self.grid)
        self.also = {other: key for key, table in vary.items() for other in table[3]}  # other -> the key it follows
        self.paired = {other: (key, values) for key, table in vary.items() for other, values in table[4].items()}
        self.keys = sorted(list(self.columns) + [k for k, _ in self.grid] + list(self.also) + list(self.paired))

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
        place = {}  # a choice's or a grid key's drawn place in its list
        for key, (kind, col, arg) in self.columns.items():
            x = col[i]
            if kind == "choice":
                place[key] = int(x)
            out[key] = arg[int(x)] if kind == "choice" else (int(x) if kind == "integers" else float(x))
        index = i % self.grid_size if self.grid else 0
        for key, values in reversed(self.grid):
            index, digit = divmod(index, len(values))
            place[key] = digit
            out[key] = values[digit]
        for other, (key, values) in self.paired.items():
            out[other] = copy.deepcopy(values[place[key]])
        for other, key in self.also.items():
            out[other] = copy.deepcopy(out[key])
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
        raise ConfigError(file, "campaign.controllers",
                          f"missing value: expected a list of {', '.join(variants.VARIANTS)}")
    controllers = table["controllers"]
    head = read_table({k: v for k, v in table.items() if k != "controllers"}, _CAMPAIGN, file, "campaign")
    if (not isinstance(controllers, list) or not controllers
            or any(c not in variants.VARIANTS for c in controllers) or len(set(controllers)) != len(controllers)):
        raise ConfigError(file, "campaign.controllers", f"expected distinct names from "
                          f"{', '.join(variants.VARIANTS)}, got {controllers!r}")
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
    linked = [(key, other, "also") for key, table in vary.items() for other in table[3]] + \
        [(key, other, "with") for key, table in vary.items() for other in table[4]]
    for key, other, how in linked:
        if other in vary or sum(o == other for _, o, _ in linked) > 1:
            raise ConfigError(file, f"vary.{key}.{how}", f"{other!r} is drawn by another [vary] table")
    factors = {}
    for key, (_, _, relative, also, _) in vary.items():
        if relative:
            for other in also:
                factors[other] = _base_value(base_sc, base, other, file, f"vary.{key}.also")
            factors[key] = _base_value(base_sc, base, key, file, f"vary.{key}")
    draws = Draws(vary, head["runs"], head["seed"], factors)
    camp = Campaign(name=head["name"], file=file, description=head["description"], base=base,
                    base_file=str(base_path), controllers=tuple(controllers), runs=head["runs"], seed=head["seed"],
                    chunk_runs=head["chunk_runs"], vary={k: list(v) for k, v in vary.items()},
                    draws=draws, paths={}, chunk_sizes={})
    paths = validate_runs(camp)
    steps = max(1, base_sc.samples * base_sc.sensor_every)
    sizes = {c: min(head["chunk_runs"] or max(1, int(CHUNK_BOAT_STEPS[paths[c]] // steps)), head["runs"])
             for c in controllers}
    return dataclasses.replace(camp, paths=paths, chunk_sizes=sizes)


def validate_runs(camp: Campaign) -> dict:
    """Build every run's scenario (as a scenario file is checked) before anything runs; each
    is checked against the first and dropped (memory stays that of one). Returns each
    controller's path: "batch" when the batch engine can fly every run under it, else "single"."""
    from bridge.campaign.engine import check_uniform, refusal
    first = None
    batchable = True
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
        if batchable and refusal([first, sc]) is not None:
            batchable = False
    return {c: "batch" if batchable else "single" for c in camp.controllers}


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
