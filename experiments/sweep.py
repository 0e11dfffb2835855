"""Experiment sweeps: a grid of runs over disturbance, terrain, trigger and seed, in parallel.

A sweep file (TOML) describes one or more *studies*. A study is one plant and one scenario,
a grid of parameters and a list of trigger mechanisms; every combination is one run, and
every run is one row of ``DIR/results.csv``.

Sweep file
----------
One study at top level::

    name = "mine"                  # optional, default: the file name
    description = "..."            # optional
    plant = "linear"               # "linear" (the paper plant) | "robots" (MuJoCo transport)
    scenario = "paper"             # a built-in scenario name or a TOML path (relative to
                                   # this file); default "paper" / "transport" by plant
    seconds = 1.0                  # simulated horizon [s]; default: the scenario's
    dt_out = 0.001                 # linear only: output step [s]; default: the scenario's
    reference = true               # linear only: also run continuous communication from the
                                   # same initial state and report the deviation from it
    robots = 4                     # robots only: team size; default: the scenario's
    keep_outputs = false           # robots only: keep each run's summary/log/figures in
                                   # DIR/runs/RUN_ID (default: a temporary folder, no figures)

    [grid]                         # every list expands; a missing key = the scenario's value
    amplitude = [0.5, 1.0, 2.0]    # linear: scale of d_i(0); robots: push amplitude [N]
    frequency = [1.5]              # robots only: push frequency [rad/s]
    friction = [0.08, 0.3]         # robots only: sliding friction of every terrain patch
    seeds = [1, 2, 3]              # linear: x_i(0), d_i(0); robots: terrain bumps (and noise)

    [[mechanisms]]                 # at least one; each parameter may be a number or a list
    name = "dynamic"               # dynamic | static | relative | periodic | continuous
    [[mechanisms]]
    name = "static"
    threshold = [1e-4, 1e-2]       # |eps|^2 >= threshold
    [[mechanisms]]
    name = "periodic"
    period = [0.05, 0.2]           # [s]

Several studies in one file: put each under ``[[study]]`` (its grid in ``[study.grid]``, its
mechanisms in ``[[study.mechanisms]]``); ``name`` and ``description`` stay at top level.
Trigger parameters not given keep the scenario's values (``[trigger.NAME]``).

What the parameters mean. Paper plant: the disturbance is the exosystem ``d_i' = D_i d_i``
with ``D_i`` scalar, so it has no frequency to sweep; *amplitude* multiplies the seeded initial
disturbance ``d_i(0)`` (so every ``d_i(t)``). Robots: *amplitude* and *frequency* are those of
the sinusoidal side pushes of every robot, *friction* replaces the friction of every patch of
the scenario (mud, ice), and the *seed* draws the terrain's bumps.

Results
-------
``DIR/results.csv`` holds one row per run, :data:`COLUMNS` in order: the parameters (the
``run_id`` is a hash of all of them, the scenario's content included, so a run is recognised
again whatever the order of the grid), then the metrics (:data:`METRIC_COLUMNS`). A row is
appended and flushed as soon as its run finishes; a second call with the same ``DIR`` skips the
runs already there with status ``ok`` or ``stopped`` (``failed`` ones are tried again, and the
newest row of a run id wins, see :func:`read_results`). ``status`` is ``ok``; ``stopped`` when
the run ended early for a physical reason (a robot run's :class:`robots.run.RunStopped`, a
diverged integration), with the metrics so far; ``failed`` when it raised, with the error in
``message``. Empty cells are values that do not apply (e.g. payload columns of the paper plant,
transmissions under continuous communication), or, for a parameter, the scenario's own value
(``friction`` when the patches keep their kinds' frictions, a trigger parameter not swept; the
values used are in ``trigger_parameters``). ``wall_time_s`` is the whole run (with the paper
plant's reference run, when it is not cached); ``worker`` is ``HOST:PID``.

Execution
---------
:func:`run_sweep` runs locally on a :class:`~concurrent.futures.ProcessPoolExecutor` (all cores
by default), or, given ``scheduler="tcp://HOST:PORT"``, submits the same tasks to a Dask
distributed cluster through :class:`dask.distributed.Client` (its workers need this package
installed; a task carries its scenario's content, so workers need no files; start them with
``dask worker ADDRESS --nthreads 1 --nworkers N``, since the paper plant's integrator is
Python-bound and shares the GIL between threads). Either way a tqdm bar shows the progress and
the ETA, and rows are written by this process only. ``--workers 0`` runs inline (debugging).
"""

from __future__ import annotations

import copy
import csv
import hashlib
import itertools
import json
import math
import os
import socket
import tempfile
import time
import tomllib
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

from controllers.errors import ConfigError, SimulationDiverged
from controllers.triggers import TRIGGER_NAMES, trigger_params

SWEEPS_DIR = Path(__file__).resolve().parent / "sweeps"
PLANTS = ("linear", "robots")
DEFAULT_SCENARIO = {"linear": "paper", "robots": "transport"}
GRID_KEYS = {"linear": ("amplitude", "seeds"),
             "robots": ("amplitude", "frequency", "friction", "seeds")}
STUDY_KEYS = {
    "common": ("name", "plant", "scenario", "seconds", "grid", "mechanisms"),
    "linear": ("dt_out", "reference"),
    "robots": ("robots", "keep_outputs"),
}
TOP_KEYS = ("name", "description", "study")

#: every trigger parameter, one column each (empty: the scenario's value)
TRIGGER_PARAM_COLUMNS = tuple(dict.fromkeys(p for m in TRIGGER_NAMES for p in trigger_params(m)))
PARAM_COLUMNS = ("run_id", "study", "plant", "scenario", "scenario_digest", "seconds",
                 "dt_out", "robots", "amplitude", "frequency", "friction", "seed",
                 "mechanism", "variant", *TRIGGER_PARAM_COLUMNS)
METRIC_COLUMNS = (
    "status", "message",
    "transmissions_total",                  # broadcasts after t = 0, all agents
    "transmissions_per_agent_per_second",   # robots: team transmissions_per_robot_per_second
    "rms_consensus_error",                  # RMS over agents and time of |x_i - x0|
    "final_consensus_error",
    "rms_disturbance_estimation_error",     # RMS over agents and time of |d_i - dhat_i|
    "deviation_from_continuous",            # linear: RMS |x_i - x_i(continuous run)|
    "min_inter_event_time",                 # shortest gap over agents [s]
    "payload_delivered", "payload_max_tilt_deg", "payload_distance_to_goal_m",
    "seconds_simulated", "wall_time_s", "trigger_parameters", "worker", "finished_at",
)
COLUMNS = PARAM_COLUMNS + METRIC_COLUMNS
#: the parameters a run id is the hash of (``study`` and ``variant`` are labels only)
ID_KEYS = tuple(c for c in PARAM_COLUMNS if c not in ("run_id", "study", "variant"))
STATUSES = ("ok", "stopped", "failed")
DONE = ("ok", "stopped")


# --------------------------------------------------------------------------- sweep files


@dataclass(frozen=True)
class Study:
    """One plant and scenario, its grid and its mechanism variants, validated."""

    name: str
    plant: str
    scenario: str
    scenario_data: dict
    seconds: float
    grid: dict                      # key -> list of values (GRID_KEYS[plant])
    variants: tuple                 # ((mechanism, {param: value}), ...)
    options: dict = field(default_factory=dict)

    @property
    def n_runs(self) -> int:
        return math.prod(len(v) for v in self.grid.values()) * len(self.variants)


@dataclass(frozen=True)
class Sweep:
    """A validated sweep file: its studies; :meth:`tasks` lists every run."""

    name: str
    description: str
    source: str
    studies: tuple

    @property
    def n_runs(self) -> int:
        return sum(s.n_runs for s in self.studies)

    def tasks(self, out: Path | str | None = None) -> list[dict]:
        """One picklable task per run (see :func:`run_one`), longest runs first."""
        out = None if out is None else Path(out).resolve()
        tasks = []
        for st in self.studies:
            tasks.extend(_study_tasks(st, out))
        # longest first keeps the workers busy to the end; the paper plant's runs of one
        # (amplitude, seed) stay together, so its continuous reference is computed once
        tasks.sort(key=lambda t: (-_cost(t), t["params"]["amplitude"] or 0.0,
                                  t["params"]["seed"]))
        return tasks


def builtin_sweeps() -> list[str]:
    """Names of the sweep files shipped in ``experiments/sweeps``."""
    return sorted(p.stem for p in SWEEPS_DIR.glob("*.toml"))


def _where(study: str, key: str) -> str:
    return f"study {study!r}: {key}"


def _number(value, where: str, *, positive=False, nonneg=False, integer=False):
    if isinstance(value, bool) or not isinstance(value, int | float):
        kind = "a whole number" if integer else "a number"
        raise ConfigError(f"{where} must be {kind}, got {value!r} ({type(value).__name__})")
    if not math.isfinite(value):
        raise ConfigError(f"{where} must be finite, got {value!r}")
    if integer and int(value) != value:
        raise ConfigError(f"{where} must be a whole number, got {value!r}")
    if positive and not value > 0:
        raise ConfigError(f"{where} must be > 0, got {value!r}")
    if nonneg and value < 0:
        raise ConfigError(f"{where} must be >= 0, got {value!r}")
    return int(value) if integer else float(value)


def _values(value, where: str, **checks) -> list:
    """A number or a non-empty list of numbers, as a list; errors name ``where``."""
    items = value if isinstance(value, list) else [value]
    if not items:
        raise ConfigError(f"{where} is empty; give at least one value")
    out = [_number(v, f"{where}[{k}]" if isinstance(value, list) else where, **checks)
           for k, v in enumerate(items)]
    if len(set(out)) != len(out):
        raise ConfigError(f"{where} repeats a value: {value!r}")
    return out


def _check_keys(table, allowed, where: str) -> None:
    if not isinstance(table, dict):
        raise ConfigError(f"{where} must be a table, got {type(table).__name__}")
    for key in table:
        if key not in allowed:
            raise ConfigError(f"unknown parameter {key!r} in {where}; valid: "
                              + ", ".join(sorted(allowed)))


def _digest(data) -> str:
    text = json.dumps(data, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:12]


def _scenario_data(spec: str, base: Path | None, plant: str, where: str) -> tuple[str, dict]:
    import scenarios

    path = Path(spec)
    if base is not None and path.suffix and not path.is_absolute() and (base / path).exists():
        path = base / path
    data = scenarios.load(path if path.suffix else spec)
    got = data.get("plant", "linear")
    if got != plant:
        raise ConfigError(f"{where}: scenario {spec!r} is a {got!r} scenario, not {plant!r}")
    return spec, data


def _scalar_of(table: dict, key: str):
    v = table.get(key)
    return float(v) if isinstance(v, int | float) and not isinstance(v, bool) else None


def _parse_study(raw: dict, base: Path | None, index: int) -> Study:
    plant = raw.get("plant")
    label = raw.get("name", plant if isinstance(plant, str) else f"#{index + 1}")
    if plant not in PLANTS:
        raise ConfigError(f"study {label!r}: plant must be one of {', '.join(PLANTS)}, "
                          f"got {plant!r}")
    name = raw.get("name", plant)
    if not isinstance(name, str):
        raise ConfigError(f"study name must be a string, got {name!r}")
    _check_keys(raw, STUDY_KEYS["common"] + STUDY_KEYS[plant], f"study {name!r} ({plant})")
    scen = raw.get("scenario", DEFAULT_SCENARIO[plant])
    if not isinstance(scen, str):
        raise ConfigError(f"{_where(name, 'scenario')} must be a name or a path, got {scen!r}")
    scen, data = _scenario_data(scen, base, plant, f"study {name!r}")
    options: dict = {}
    if plant == "linear":
        from scenarios.linear import parse as parse_linear

        sc = parse_linear(data)
        seconds = _number(raw.get("seconds", sc.run.t_end), _where(name, "seconds"),
                          positive=True)
        options["dt_out"] = _number(raw.get("dt_out", sc.run.dt_out), _where(name, "dt_out"),
                                    positive=True)
        steps = seconds / options["dt_out"]
        if abs(steps - round(steps)) > 1e-6:
            raise ConfigError(f"{_where(name, 'seconds')} = {seconds} is not a multiple of "
                              f"dt_out = {options['dt_out']}")
        ref = raw.get("reference", True)
        if not isinstance(ref, bool):
            raise ConfigError(f"{_where(name, 'reference')} must be true or false, got {ref!r}")
        options["reference"] = ref
        defaults = {"amplitude": 1.0, "seeds": sc.run.seed}
    else:
        from robots.scenario import parse as parse_robots

        if "robots" in raw:
            options["robots"] = _number(raw["robots"], _where(name, "robots"), positive=True,
                                        integer=True)
        keep = raw.get("keep_outputs", False)
        if not isinstance(keep, bool):
            raise ConfigError(f"{_where(name, 'keep_outputs')} must be true or false, "
                              f"got {keep!r}")
        options["keep_outputs"] = keep
        sc = parse_robots(data, robots=options.get("robots"))
        seconds = _number(raw.get("seconds", sc.seconds), _where(name, "seconds"),
                          positive=True)
        push = data.get("push", {})
        patches = data.get("patches", [])
        frictions = {_scalar_of(p, "friction") for p in patches}
        scene_seed = data.get("scene", {}).get("seed", sc.seed)
        defaults = {"amplitude": _scalar_of(push, "amplitude"),
                    "frequency": _scalar_of(push, "frequency"),
                    "friction": frictions.pop() if len(frictions) == 1 else None,
                    "seeds": scene_seed}
    grid_raw = raw.get("grid", {})
    _check_keys(grid_raw, GRID_KEYS[plant], f"study {name!r} [grid] ({plant} plant)")
    checks = {"amplitude": {"nonneg": True}, "frequency": {"nonneg": True},
              "friction": {"positive": True}, "seeds": {"integer": True, "nonneg": True}}
    grid = {}
    for key in GRID_KEYS[plant]:
        if key in grid_raw:
            grid[key] = _values(grid_raw[key], f"study {name!r} grid.{key}", **checks[key])
        else:
            grid[key] = [defaults[key]]
    if plant == "robots" and "friction" in grid_raw and not data.get("patches"):
        raise ConfigError(f"study {name!r} grid.friction: scenario {scen!r} has no patches")
    variants = _parse_mechanisms(raw.get("mechanisms"), name)
    study = Study(name=name, plant=plant, scenario=scen, scenario_data=data, seconds=seconds,
                  grid=grid, variants=variants, options=options)
    _validate_variants(study)
    return study


def _parse_mechanisms(raw, study: str) -> tuple:
    where = f"study {study!r} mechanisms"
    if raw is None:
        raise ConfigError(f"{where}: none given; add [[mechanisms]] tables with a name, one of "
                          + ", ".join(TRIGGER_NAMES))
    if not isinstance(raw, list) or not raw:
        raise ConfigError(f"{where} must be a non-empty array of tables ([[mechanisms]]), "
                          f"got {raw!r}")
    variants = []
    for k, m in enumerate(raw):
        w = f"{where}[{k}]"
        if not isinstance(m, dict):
            raise ConfigError(f"{w} must be a table, got {m!r}")
        mech = m.get("name")
        if mech not in TRIGGER_NAMES:
            raise ConfigError(f"{w}: unknown mechanism {mech!r}; valid: "
                              + ", ".join(TRIGGER_NAMES))
        _check_keys(m, ("name", *trigger_params(mech)), f"{w} ({mech})")
        keys = [p for p in trigger_params(mech) if p in m]
        lists = [_values(m[p], f"{w}.{p}") for p in keys]
        for combo in itertools.product(*lists):
            params = dict(zip(keys, combo, strict=True))
            if (mech, params) in variants:
                raise ConfigError(f"{w}: mechanism {mech} {params} is listed twice")
            variants.append((mech, params))
    return tuple(variants)


def _validate_variants(st: Study) -> None:
    """Build every trigger variant with the scenario's defaults, and for the robots parse the
    scenario with each grid value and each variant once: errors come before any run."""
    if st.plant == "linear":
        from scenarios.linear import parse as parse_linear

        sc = parse_linear(st.scenario_data)
        for mech, params in st.variants:
            try:
                sc.trigger(mech, **params)
            except ConfigError as exc:
                raise ConfigError(f"study {st.name!r}, {variant_label(mech, params)}: "
                                  f"{exc}") from None
        return
    from robots.scenario import parse as parse_robots

    first = {k: v[0] for k, v in st.grid.items()}
    probes = [(st.variants[0], dict(first, **{k: v})) for k, vs in st.grid.items()
              for v in vs[1:]]
    probes += [(variant, first) for variant in st.variants]
    for (mech, params), values in probes:
        p = {"amplitude": values["amplitude"], "frequency": values["frequency"],
             "friction": values["friction"], "seed": values["seeds"], "mechanism": mech,
             **params}
        try:
            parse_robots(robot_scenario_data(st.scenario_data, p),
                         robots=st.options.get("robots"), seed=p["seed"], seconds=st.seconds,
                         mechanism=mech)
        except ConfigError as exc:
            raise ConfigError(f"study {st.name!r}, {variant_label(mech, params)}, grid "
                              f"{values}: {exc}") from None


def load_sweep(name_or_path: str | Path) -> Sweep:
    """Read and validate a sweep file: a built-in name (``quick``, ``full``) or a TOML path.

    Raises :class:`ConfigError` naming the bad key or value before anything runs.
    """
    text = str(name_or_path)
    path = Path(text)
    if not path.suffix and (SWEEPS_DIR / f"{text}.toml").exists():
        path = SWEEPS_DIR / f"{text}.toml"
    if not path.is_file():
        raise ConfigError(f"no sweep {text!r}: not a file, and the built-in sweeps are "
                          + ", ".join(builtin_sweeps()))
    try:
        with open(path, "rb") as fh:
            raw = tomllib.load(fh)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML: {exc}") from None
    return parse_sweep(raw, source=str(path), name=path.stem)


def parse_sweep(raw: dict, source: str = "<table>", name: str = "sweep") -> Sweep:
    """Validate a sweep table (see the module docstring); relative scenario paths are taken
    from the folder of ``source``."""
    base = Path(source).resolve().parent if source != "<table>" else None
    name = raw.get("name", name)
    desc = raw.get("description", "")
    if not isinstance(name, str) or not isinstance(desc, str):
        raise ConfigError("sweep name and description must be strings")
    if "study" in raw:
        _check_keys(raw, TOP_KEYS, "the sweep file (with [[study]] tables)")
        studies_raw = raw["study"]
        if not isinstance(studies_raw, list) or not studies_raw:
            raise ConfigError("[[study]] must be a non-empty array of tables")
    else:
        allowed = set(STUDY_KEYS["common"]) | set(STUDY_KEYS["linear"]) | set(
            STUDY_KEYS["robots"]) | {"description"}
        _check_keys(raw, allowed, "the sweep file")
        studies_raw = [{k: v for k, v in raw.items() if k not in ("description",)}]
        if "plant" not in raw:
            raise ConfigError("the sweep file needs plant = \"linear\" or \"robots\" "
                              "(or [[study]] tables)")
        if "name" in raw:
            studies_raw[0]["name"] = raw["plant"]
    studies = [_parse_study(s, base, k) if isinstance(s, dict) else _bad_study(s, k)
               for k, s in enumerate(studies_raw)]
    names = [s.name for s in studies]
    dup = {n for n in names if names.count(n) > 1}
    if dup:
        raise ConfigError(f"study names must differ; {sorted(dup)[0]!r} is used twice")
    return Sweep(name=name, description=desc, source=source, studies=tuple(studies))


def _bad_study(s, k):
    raise ConfigError(f"[[study]] entry {k} must be a table, got {s!r}")


# --------------------------------------------------------------------------- runs


def variant_label(mechanism: str, params: dict) -> str:
    """``static(threshold=0.001)``: a mechanism and the parameters the sweep set."""
    if not params:
        return mechanism
    return mechanism + "(" + ", ".join(f"{k}={v:g}" for k, v in params.items()) + ")"


def _cost(task: dict) -> float:
    p = task["params"]
    per_second = 1.0 if p["plant"] == "robots" else 0.3
    return per_second * p["seconds"]


def _study_tasks(st: Study, out: Path | None) -> list[dict]:
    digest = _digest({k: v for k, v in st.scenario_data.items() if k != "_source"})
    keys = list(st.grid)
    tasks = []
    for values in itertools.product(*(st.grid[k] for k in keys)):
        g = dict(zip(keys, values, strict=True))
        for mech, params in st.variants:
            p = {c: None for c in PARAM_COLUMNS}
            p.update(study=st.name, plant=st.plant, scenario=st.scenario,
                     scenario_digest=digest, seconds=st.seconds,
                     dt_out=st.options.get("dt_out"), robots=st.options.get("robots"),
                     amplitude=g["amplitude"], frequency=g.get("frequency"),
                     friction=g.get("friction"), seed=g["seeds"], mechanism=mech,
                     variant=variant_label(mech, params), **params)
            p["run_id"] = run_id(p)
            task = {"params": p, "scenario_data": st.scenario_data, "options": st.options,
                    "cache_dir": None if out is None else str(out / "cache"),
                    "out_dir": None}
            if st.options.get("keep_outputs") and out is not None:
                task["out_dir"] = str(out / "runs" / p["run_id"])
            tasks.append(task)
    return tasks


def run_id(params: dict) -> str:
    """A stable 12-hex-digit id: the hash of the parameters in :data:`ID_KEYS`."""
    return _digest({k: params.get(k) for k in ID_KEYS})


def _empty_metrics() -> dict:
    return {c: None for c in METRIC_COLUMNS}


def run_one(task: dict) -> dict:
    """Run one task and return its row (a dict over :data:`COLUMNS`); never raises on a
    failed run: the error goes into ``status = "failed"`` and ``message``."""
    params = task["params"]
    row = dict(params)
    row.update(_empty_metrics())
    wall0 = time.perf_counter()
    try:
        runner = _run_linear if params["plant"] == "linear" else _run_robots
        row.update(runner(task))
    except SimulationDiverged as exc:
        row.update(status="stopped", message=f"diverged: {exc}")
    except Exception as exc:  # noqa: BLE001 - the row records any failure and the sweep goes on
        row.update(status="failed", message=f"{type(exc).__name__}: {exc}")
    row["wall_time_s"] = time.perf_counter() - wall0  # the whole run: build, simulate, score
    row["worker"] = f"{socket.gethostname()}:{os.getpid()}"
    row["finished_at"] = time.strftime("%Y-%m-%dT%H:%M:%S")
    return row


def _trigger_overrides(p: dict) -> dict:
    return {k: p[k] for k in trigger_params(p["mechanism"]) if p.get(k) is not None}


_REFERENCES: dict = {}


def _reference_x(task: dict, sc, loop):
    """Trajectory ``x`` of the continuous-communication run from the same initial state,
    cached per process and in ``cache_dir`` (shared by the local workers)."""
    import numpy as np

    from controllers.events import simulate

    p = task["params"]
    key = _digest({k: p[k] for k in ("scenario_digest", "seconds", "dt_out", "amplitude",
                                     "seed")})
    if key in _REFERENCES:
        return _REFERENCES[key]
    path = None
    if task.get("cache_dir"):
        path = Path(task["cache_dir"]) / f"reference-{key}.npy"
        try:
            x = np.load(path)
            _REFERENCES[key] = x
            return x
        except (OSError, ValueError):
            pass
    r = sc.run
    x = simulate(loop, sc.trigger("continuous"), p["seconds"], dt_out=p["dt_out"],
                 method=r.method, rtol=r.rtol, atol=r.atol).x
    _REFERENCES[key] = x
    if path is not None:
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            tmp = path.with_suffix(f".{os.getpid()}.tmp.npy")
            np.save(tmp, x)
            os.replace(tmp, path)
        except OSError:
            pass
    return x


def _run_linear(task: dict) -> dict:
    from dataclasses import replace

    import numpy as np

    from controllers.events import simulate
    from scenarios.linear import parse

    from .metrics import rms, summarize

    p = task["params"]
    sc = parse(task["scenario_data"])
    loop = sc.closed_loop(p["seed"])
    loop = replace(loop, d_init=loop.d_init * p["amplitude"])
    trig = sc.trigger(p["mechanism"], **_trigger_overrides(p))
    r = sc.run
    traj = simulate(loop, trig, p["seconds"], dt_out=p["dt_out"], method=r.method,
                    rtol=r.rtol, atol=r.atol)
    s = summarize(traj)
    mins = [a["min_inter_event_time"] for a in s["per_agent"]
            if a["min_inter_event_time"] is not None]
    out = {
        "status": "ok", "message": "",
        "transmissions_total": s["total_transmissions"],
        "transmissions_per_agent_per_second": s["transmissions_per_agent_per_second"],
        "rms_consensus_error": s["rms_consensus_error"],
        "final_consensus_error": s["final_consensus_error"],
        "rms_disturbance_estimation_error":
            float(rms(np.linalg.norm(traj.disturbance_error, axis=-1))),
        "min_inter_event_time": min(mins) if mins else None,
        "seconds_simulated": float(traj.t[-1]),
        "trigger_parameters": json.dumps(_trigger_params_of(trig, sc.triggers, p)),
    }
    if task["options"].get("reference", True):
        x_ref = _reference_x(task, sc, loop)
        out["deviation_from_continuous"] = float(rms(np.linalg.norm(traj.x - x_ref, axis=-1)))
    return out


def _trigger_params_of(trig, scenario_triggers: dict, p: dict) -> dict:
    params = dict(scenario_triggers.get(p["mechanism"], {}))
    params.update(_trigger_overrides(p))
    return params


def robot_scenario_data(data: dict, p: dict) -> dict:
    """A copy of a robot scenario table with a run's amplitude, frequency, friction, seed and
    trigger parameters written in."""
    data = copy.deepcopy(data)
    push = data.setdefault("push", {})
    if p.get("amplitude") is not None:
        push["amplitude"] = p["amplitude"]
    if p.get("frequency") is not None:
        push["frequency"] = p["frequency"]
    if p.get("friction") is not None:
        for patch in data.get("patches", []):
            patch["friction"] = p["friction"]
    if p.get("seed") is not None:
        data.setdefault("scene", {})["seed"] = int(p["seed"])
    trig = data.setdefault("trigger", {})
    trig[p["mechanism"]] = {**trig.get(p["mechanism"], {}), **_trigger_overrides(p)}
    trig["mechanism"] = p["mechanism"]
    return data


def _run_robots(task: dict) -> dict:
    from robots.run import RunStopped, run_transport
    from robots.scenario import parse

    p = task["params"]
    data = robot_scenario_data(task["scenario_data"], p)
    sc = parse(data, robots=task["options"].get("robots"), seed=p["seed"],
               seconds=p["seconds"], mechanism=p["mechanism"])
    keep = task.get("out_dir")
    with tempfile.TemporaryDirectory(prefix="detc-sweep-") as tmp:
        out = Path(keep) if keep else Path(tmp)
        try:
            s = run_transport(sc, out, video=False, progress=False, figures=bool(keep),
                              log=lambda *a, **k: None)
            status, message = "ok", ""
        except RunStopped as exc:
            s, status, message = exc.summary, "stopped", str(exc)
    team, pay = s.get("team", {}), s.get("payload", {})
    mins = [r["min_inter_event_time"] for r in s.get("robots", [])
            if r.get("min_inter_event_time") is not None]
    finals = [r["final_consensus_error"] for r in s.get("robots", [])
              if r.get("final_consensus_error") is not None]
    return {
        "status": status, "message": message,
        "transmissions_total": team.get("transmissions_total"),
        "transmissions_per_agent_per_second": team.get("transmissions_per_robot_per_second"),
        "rms_consensus_error": team.get("rms_consensus_error"),
        "final_consensus_error": max(finals) if finals else None,
        "rms_disturbance_estimation_error": team.get("rms_disturbance_estimation_error"),
        "min_inter_event_time": min(mins) if mins else None,
        "payload_delivered": pay.get("delivered"),
        "payload_max_tilt_deg": pay.get("max_tilt_deg"),
        "payload_distance_to_goal_m": pay.get("final_distance_to_goal_m"),
        "seconds_simulated": s.get("seconds_simulated"),
        "trigger_parameters": json.dumps(s.get("trigger_parameters", {})),
    }


# --------------------------------------------------------------------------- results file


def _cell(v) -> str:
    if v is None:
        return ""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return "nan" if math.isnan(v) else repr(v)
    return str(v)


STRING_COLUMNS = ("run_id", "study", "plant", "scenario", "scenario_digest", "mechanism",
                  "variant", "status", "message", "trigger_parameters", "worker", "finished_at")


def _value(text: str, column: str = ""):
    if column in STRING_COLUMNS:
        return text
    if text == "":
        return None
    if text in ("true", "false"):
        return text == "true"
    try:
        f = float(text)
    except ValueError:
        return text
    return int(f) if f.is_integer() and "." not in text and "e" not in text.lower() else f


def read_results(out: Path | str, latest: bool = True) -> list[dict]:
    """Rows of ``DIR/results.csv`` with numbers parsed; with ``latest`` the newest row of each
    run id only. Rows cut short by an interruption are skipped."""
    path = Path(out) / "results.csv"
    if not path.exists():
        return []
    rows = []
    with open(path, newline="") as fh:
        reader = csv.reader(fh)
        header = next(reader, None)
        if header is None:
            return []
        for cells in reader:
            if len(cells) != len(header) or not cells or len(cells[0]) != 12:
                continue
            row = {k: _value(v, k) for k, v in zip(header, cells, strict=True)}
            if row.get("status") not in STATUSES:
                continue
            rows.append(row)
    if latest:
        by_id = {}
        for r in rows:
            by_id[r["run_id"]] = r
        rows = list(by_id.values())
    return rows


class ResultsWriter:
    """Appends rows to ``DIR/results.csv`` and flushes each one."""

    def __init__(self, out: Path):
        self.path = Path(out) / "results.csv"
        new = not self.path.exists() or self.path.stat().st_size == 0
        if not new:
            with open(self.path, newline="") as fh:
                header = next(csv.reader(fh), [])
            if tuple(header) != COLUMNS:
                raise ConfigError(
                    f"{self.path} has other columns than this version writes (missing "
                    f"{sorted(set(COLUMNS) - set(header))[:3]}); use another --out folder")
            with open(self.path, "rb") as fh:
                fh.seek(-1, os.SEEK_END)
                cut = fh.read(1) != b"\n"
        self.fh = open(self.path, "a", newline="")  # noqa: SIM115 - closed in close()
        self.writer = csv.writer(self.fh)
        if new:
            self.writer.writerow(COLUMNS)
        elif cut:  # a row cut by a kill: end it, the reader drops it
            self.fh.write("\n")
        self.fh.flush()

    def append(self, row: dict) -> None:
        self.writer.writerow([_cell(row.get(c)) for c in COLUMNS])
        self.fh.flush()

    def close(self) -> None:
        self.fh.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False


# --------------------------------------------------------------------------- execution


def _failed_row(task: dict, message: str) -> dict:
    row = dict(task["params"])
    row.update(_empty_metrics())
    row.update(status="failed", message=message, finished_at=time.strftime("%Y-%m-%dT%H:%M:%S"))
    return row


def _worker_init() -> None:
    """In a pool worker: ignore Ctrl-C (the parent stops the pool) and, on Linux, die with
    the parent, so that a killed sweep leaves no orphan processes."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)  # not the parent's handler (fork)
    if os.uname().sysname == "Linux":
        try:
            import ctypes

            ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
        except (OSError, AttributeError):
            pass


class InlineExecutor:
    """Runs tasks one after the other in this process (``--workers 0``: for debugging)."""

    description = "this process (inline)"

    def run(self, tasks: list[dict]) -> Iterator[dict]:
        for t in tasks:
            yield run_one(t)

    def cancel(self) -> None:
        pass

    def close(self) -> None:
        pass


class LocalExecutor:
    """Runs tasks on a process pool of ``workers`` processes (default: all cores)."""

    def __init__(self, workers: int | None = None):
        import multiprocessing

        self.workers = workers or os.cpu_count() or 1
        if self.workers < 1:
            raise ConfigError(f"--workers must be >= 1, got {workers}")
        # spawn: a fresh interpreter per worker, safe with MuJoCo and BLAS threads; workers
        # ignore Ctrl-C, the parent stops them (see cancel)
        from concurrent.futures import ProcessPoolExecutor

        self.pool = ProcessPoolExecutor(self.workers,
                                        mp_context=multiprocessing.get_context("spawn"),
                                        initializer=_worker_init)
        self.description = f"{self.workers} local process{'es' if self.workers > 1 else ''}"

    def run(self, tasks: list[dict]) -> Iterator[dict]:
        from concurrent.futures import as_completed

        futures = {self.pool.submit(run_one, t): t for t in tasks}
        self._futures = futures
        for f in as_completed(futures):
            try:
                yield f.result()
            except Exception as exc:  # noqa: BLE001 - a dead worker: record it, go on
                yield _failed_row(futures[f], f"worker error: {type(exc).__name__}: {exc}")

    def cancel(self) -> None:
        """Stop now: drop the queued tasks and end the worker processes this pool started."""
        procs = list(getattr(self.pool, "_processes", {}).values())
        self.pool.shutdown(wait=False, cancel_futures=True)
        for p in procs:
            if p.is_alive():
                p.terminate()
        for p in procs:
            p.join(timeout=5)

    def close(self) -> None:
        self.pool.shutdown(wait=True)


class DaskExecutor:
    """Runs tasks on a Dask distributed cluster through ``dask.distributed.Client(address)``."""

    def __init__(self, address: str, timeout: float = 30.0):
        from dask.distributed import Client

        try:
            self.client = Client(address, timeout=timeout)
        except (OSError, TimeoutError) as exc:
            raise ConfigError(f"cannot reach the Dask scheduler at {address!r}: {exc}") from None
        n = len(self.client.scheduler_info(n_workers=-1).get("workers", {}))
        self.description = f"Dask scheduler {address} ({n} worker{'s' if n != 1 else ''})"
        self.futures = []

    def run(self, tasks: list[dict]) -> Iterator[dict]:
        import uuid

        from dask.distributed import as_completed

        tag = uuid.uuid4().hex[:8]
        by_key = {}
        for t in tasks:
            f = self.client.submit(run_one, t, key=f"detc-sweep-{t['params']['run_id']}-{tag}",
                                   pure=False)
            by_key[f.key] = t
            self.futures.append(f)
        for f in as_completed(self.futures):
            try:
                yield f.result()
            except Exception as exc:  # noqa: BLE001 - a lost worker: record it, go on
                yield _failed_row(by_key[f.key], f"worker error: {type(exc).__name__}: {exc}")
            finally:
                f.release()

    def cancel(self) -> None:
        if self.futures:
            self.client.cancel(self.futures)

    def close(self) -> None:
        self.client.close()


def make_executor(workers: int | None, scheduler: str | None, n_tasks: int):
    """Dask when ``scheduler`` is given, inline for ``workers == 0``, else a process pool of
    ``workers`` (default: all cores, at most one per task)."""
    if scheduler:
        if workers is not None:
            raise ConfigError("--workers applies to local runs; with --scheduler the cluster's "
                              "workers run the sweep")
        return DaskExecutor(scheduler)
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int)
                                or workers < 0):
        raise ConfigError(f"workers must be a whole number >= 0, got {workers!r}")
    if workers == 0:
        return InlineExecutor()
    return LocalExecutor(max(1, min(workers or os.cpu_count() or 1, n_tasks)))


def _pre_import(sweep: Sweep) -> None:
    """Import what the runs need before the pool forks, so each worker starts warm."""
    import controllers.events  # noqa: F401
    import experiments.metrics  # noqa: F401

    if any(s.plant == "robots" for s in sweep.studies):
        import robots.run  # noqa: F401


class _TermAsInterrupt:
    """Within the block, SIGTERM raises KeyboardInterrupt (so ``kill PID`` stops the sweep as
    Ctrl-C does: workers ended, rows kept); a no-op outside the main thread."""

    def __enter__(self):
        import signal
        import threading

        self.old = None
        if threading.current_thread() is threading.main_thread():
            def _raise(signum, frame):
                raise KeyboardInterrupt

            self.old = signal.signal(signal.SIGTERM, _raise)
        return self

    def __exit__(self, *exc):
        import signal

        if self.old is not None:
            signal.signal(signal.SIGTERM, self.old)
        return False


@dataclass
class SweepResult:
    """What :func:`run_sweep` did: runs planned, skipped (done before), run now by status."""

    total: int
    skipped: int
    ran: dict
    wall_s: float
    out: Path

    def line(self) -> str:
        ran = ", ".join(f"{v} {k}" for k, v in self.ran.items() if v) or "none"
        return (f"{self.total} runs: {self.skipped} already done, ran {sum(self.ran.values())}"
                f" ({ran}) in {self.wall_s:.1f} s")


def run_sweep(sweep: Sweep | str | Path, out: Path | str, workers: int | None = None,
              scheduler: str | None = None, progress: bool = True,
              log: Callable[[str], None] = print, executor=None) -> SweepResult:
    """Run every task of ``sweep`` not already in ``DIR/results.csv``; append rows as they
    finish. ``scheduler`` (``tcp://HOST:PORT``) sends them to a Dask cluster instead of local
    processes. Ctrl-C stops the workers; the rows written so far stay."""
    if not isinstance(sweep, Sweep):
        sweep = load_sweep(sweep)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    tasks = sweep.tasks(out)
    done = {r["run_id"] for r in read_results(out) if r["status"] in DONE}
    pending = [t for t in tasks if t["params"]["run_id"] not in done]
    if scheduler:  # the workers may not share this file system: cache in their memory only
        for t in pending:
            t["cache_dir"] = None
    _write_manifest(sweep, out)
    wall0 = time.perf_counter()
    ran = dict.fromkeys(STATUSES, 0)
    if pending and executor is None and not scheduler:
        _pre_import(sweep)
    with ResultsWriter(out) as writer, _TermAsInterrupt():
        if not pending:
            log(f"{sweep.name}: all {len(tasks)} runs already in {out / 'results.csv'}")
            return SweepResult(len(tasks), len(tasks), ran, 0.0, out)
        if executor is None:
            executor = make_executor(workers, scheduler, len(pending))
        log(f"{sweep.name}: {len(pending)} of {len(tasks)} runs to do "
            f"({len(tasks) - len(pending)} done before) on {executor.description}")
        bar = None
        if progress:
            from tqdm import tqdm

            bar = tqdm(total=len(pending), unit="run", desc=sweep.name, dynamic_ncols=True)
        try:
            for row in executor.run(pending):
                writer.append(row)
                ran[row["status"]] += 1
                if bar is not None:
                    bar.set_postfix_str(f"failed {ran['failed']}, stopped {ran['stopped']}",
                                        refresh=False)
                    bar.update(1)
        except BaseException:
            executor.cancel()
            raise
        finally:
            if bar is not None:
                bar.close()
            executor.close()
    return SweepResult(len(tasks), len(tasks) - len(pending), ran,
                       time.perf_counter() - wall0, out)


def _write_manifest(sweep: Sweep, out: Path) -> None:
    """``DIR/sweep.json``: the sweep's name, source and studies, for the report."""
    info = {"name": sweep.name, "description": sweep.description, "source": sweep.source,
            "studies": [{"name": s.name, "plant": s.plant, "scenario": s.scenario,
                         "seconds": s.seconds, "grid": s.grid, "options": s.options,
                         "variants": [variant_label(m, p) for m, p in s.variants],
                         "runs": s.n_runs} for s in sweep.studies]}
    (out / "sweep.json").write_text(json.dumps(info, indent=2) + "\n")


def iter_rows(rows: Iterable[dict], **match) -> Iterator[dict]:
    """The rows whose columns equal ``match`` (a small helper for the report and tests)."""
    for r in rows:
        if all(r.get(k) == v for k, v in match.items()):
            yield r
