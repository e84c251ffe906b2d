"""Design studies: a study file, its cases, their runs as Dask tasks, the table and plots.

A study (TOML) names a base scene, axes (dotted scene keys with lists of values, combined
as a full grid or zipped) and a number of replicates (crop seeds) per case:

    scene = "my.toml"          # relative to the study file; or an inline [scene] table;
                               # omitted: the default scene
    combine = "grid"           # or "zip"
    replicates = 3
    [axes]
    "rotor.rpm" = [2500, 3000, 3800, 4500]
    "rotor.blades" = [2, 3]

This module owns that format and its validation (every axis value is checked with the
scene's own rules before anything runs; a combination the scene's cross-key rules refuse
becomes a failed case), the case list (axis point x replicate, each a validated scene),
the execution (each case one task, in this process or on a ``distributed.Client``), the
store of finished cases (``DIR/cases/<hash of the full scene and the stalkdem
version>.json``, so a rerun computes only what is missing), the results table
(``DIR/results.parquet`` and ``DIR/results.csv``) and one plot per axis. Every file is
written to a temporary name and renamed, so a killed sweep leaves no half-written file.
"""
from __future__ import annotations

import copy
import dataclasses
import hashlib
import itertools
import json
import logging
import math
import os
import re
import time
import tomllib
import warnings
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

from .atomic import replace_file
from .scene import SECTIONS, Scene, SceneError, _check_value, from_dict, load_scene, \
    to_dict

#: the keys a study file may have
STUDY_KEYS = ("scene", "combine", "replicates", "axes")
#: how the axes are combined: every combination, or the i-th values together
COMBINE = ("grid", "zip")
#: most replicates a study may ask for per case (a guard against a typo, not a limit of
#: the method)
MAX_REPLICATES = 10_000
#: Dask retries of a task that failed outside the case's own code (the case's own
#: exceptions are caught on the worker and recorded); a task whose worker is lost is
#: rescheduled by the scheduler up to ``distributed.scheduler.allowed-failures`` times
TASK_RETRIES = 2
#: shortest interval between two rewrites of the results table while cases finish, s
#: (it is always rewritten when the last case is in)
TABLE_REWRITE_INTERVAL = 1.0
#: confidence of the bands over replicates (Student t interval of the mean)
CONFIDENCE = 0.95
#: table columns that are timings, the only ones that differ between two runs of a study
TIMING_COLUMNS = ("wall_time_s", "compile_time_s")
#: the figures plotted against each axis: column, axis label
PLOT_FIGURES = (("mean_power_W", "mean power [W]"),
                ("specific_energy_J_kg", "specific energy [J/kg]"),
                ("chop_length_m.p50", "median chop length [m]"))
#: most lines (combinations of the other axes) drawn in one panel; beyond that the panel
#: shows the mean over all of them
MAX_PLOT_LINES = 8
#: plot size (inches) and resolution
PLOT_SIZE = (6.0, 9.0)
PLOT_DPI = 110
#: summary keys that are not figures of the table
NOT_FIGURES = ("scene", "version", "message")
#: the quantiles of the chop length derived for a single stalk (as in a crop summary)
CHOP_QUANTILES = (("p10", 0.10), ("p50", 0.50), ("p90", 0.90))
#: where a LocalCluster's scheduler serves its HTTP endpoints (dashboard, health): any
#: free port, so that two clusters on one machine never collide (nor warn about it)
DASHBOARD_ADDRESS = ":0"
#: marks a temporary file of this module (its process id follows)
TMP_MARK = ".stalkdem-tmp-"


class StudyError(SceneError):
    """A study key that is unknown, of the wrong type or out of range (the scene's
    error, so the command line answers it the same way: exit status 2)."""

    def __init__(self, key: str, value: Any, allowed: str):
        self.key, self.value, self.allowed = key, value, allowed
        ValueError.__init__(self, f"study key '{key}' = {value!r} is not allowed: "
                                  f"{allowed}")


# ---------------------------------------------------------------------- the study
@dataclasses.dataclass
class Study:
    """A validated study: the base scene, the axes (scene key -> validated values, in
    file order), how they combine and the replicates per case."""
    scene: Scene
    axes: dict
    combine: str = "grid"
    replicates: int = 1


def _flat_axes(table: dict, prefix: str = ""):
    """``[axes]`` as (dotted key, values): ``"rotor.rpm" = [...]`` and ``rotor.rpm =
    [...]`` (a nested table in TOML) mean the same."""
    for k, v in table.items():
        if isinstance(v, dict):
            yield from _flat_axes(v, f"{prefix}{k}.")
        else:
            yield f"{prefix}{k}", v


def _axis_field(key: str, values) -> dataclasses.Field:
    section, _, name = key.partition(".")
    if section not in SECTIONS or not name or "." in name:
        raise StudyError(f"axes.{key}", values, "a scene key 'section.key' with the "
                         "section among " + ", ".join(SECTIONS))
    fields = {f.name: f for f in dataclasses.fields(SECTIONS[section])}
    if name not in fields:
        raise StudyError(f"axes.{key}", values, f"a key of [{section}]: "
                         + ", ".join(sorted(fields)))
    return fields[name]


def study_from_dict(data: dict, root: Path | str = ".") -> Study:
    """Validate a parsed study file; ``root``: the folder a scene path is relative to.
    Raises :class:`StudyError` (or the base scene's :class:`SceneError`)."""
    root = Path(root)
    if not isinstance(data, dict):
        raise StudyError("study", data, "a table of " + ", ".join(STUDY_KEYS))
    for k in data:
        if k not in STUDY_KEYS:
            raise StudyError(k, data[k], "a key among " + ", ".join(STUDY_KEYS))
    scene = data.get("scene")
    if scene is None:
        base = Scene()
    elif isinstance(scene, str):
        try:
            base = load_scene(root / scene)
        except OSError as exc:
            raise StudyError("scene", scene, f"a readable scene file, relative to the "
                             f"study file ({exc.strerror}: {root / scene})") from None
        except SceneError as exc:
            if exc.key != str(root / scene):
                raise          # a bad key inside the scene file: named as it is
            raise StudyError("scene", scene, "a readable scene file, relative to the "
                             f"study file ({exc.allowed})") from None
    elif isinstance(scene, dict):
        base = from_dict(scene)
    else:
        raise StudyError("scene", scene, "a path to a scene file or a [scene] table")
    combine = data.get("combine", "grid")
    if combine not in COMBINE:
        raise StudyError("combine", combine, "one of " + ", ".join(map(repr, COMBINE)))
    replicates = data.get("replicates", 1)
    if isinstance(replicates, bool) or not isinstance(replicates, int) \
            or not 1 <= replicates <= MAX_REPLICATES:
        raise StudyError("replicates", replicates,
                         f"an integer in [1, {MAX_REPLICATES}]")
    table = data.get("axes")
    if not isinstance(table, dict) or not table:
        raise StudyError("axes", table, "an [axes] table with at least one scene key "
                         "and its list of values, e.g. \"rotor.rpm\" = [3000, 3800]")
    axes = {}
    for key, values in _flat_axes(table):
        f = _axis_field(key, values)
        if not isinstance(values, list) or not values:
            raise StudyError(f"axes.{key}", values, "a non-empty list of values")
        checked = []
        for i, v in enumerate(values):
            try:
                v = _check_value(key, f, v)
            except SceneError as exc:
                raise StudyError(f"axes.{key}[{i}]", v, exc.allowed) from None
            if combine == "grid" and v in checked:
                raise StudyError(f"axes.{key}[{i}]", v, "a value not already on the "
                                 "axis (combine = 'grid')")
            checked.append(v)
        axes[key] = checked
    if combine == "zip" and len({len(v) for v in axes.values()}) > 1:
        raise StudyError("axes", {k: len(v) for k, v in axes.items()},
                         "axes of equal length with combine = 'zip'")
    return Study(scene=base, axes=axes, combine=combine, replicates=replicates)


def load_study(path) -> Study:
    """Read and validate a study file (TOML); a scene path in it is relative to it."""
    path = Path(path)
    with open(path, "rb") as fh:
        try:
            data = tomllib.load(fh)
        except tomllib.TOMLDecodeError as exc:
            raise StudyError(str(path), "(file)", f"valid TOML ({exc})") from None
    return study_from_dict(data, root=path.parent)


# ---------------------------------------------------------------------- the cases
def replicate_scene(scene: Scene, k: int) -> Scene:
    """Replicate ``k`` of a case: its crop seed is the scene's seed + k. A single stalk
    (``crop.stalks = 1``) draws nothing, so its replicates are the same scene (they share
    one run and its figures)."""
    crop = getattr(scene, "crop", None)
    if crop is None or k == 0 or crop.stalks <= 1:
        return scene
    scene = copy.deepcopy(scene)
    scene.crop.seed = int(scene.crop.seed) + k
    return scene


def scene_key(scene: Scene) -> str:
    """The store key of a case: a hash of its full scene and the stalkdem version."""
    from . import __version__
    text = json.dumps({"scene": to_dict(scene), "stalkdem": __version__},
                      sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:32]


@dataclasses.dataclass
class Case:
    """One row of the table: axis point ``index`` (its axis values ``values``),
    replicate ``replicate`` (crop seed ``seed``, None without a crop), its validated
    scene and store key, or, for a combination the scene refuses, the error."""
    index: int
    replicate: int
    values: dict
    seed: int | None
    scene: Scene | None
    key: str | None
    error: str = ""


def make_cases(study: Study) -> list[Case]:
    """Every axis point (grid: first axis slowest) times every replicate, in row order."""
    keys = list(study.axes)
    if study.combine == "grid":
        points = itertools.product(*study.axes.values())
    else:
        points = zip(*study.axes.values())
    cases = []
    for index, point in enumerate(points):
        values = dict(zip(keys, point))
        for k in range(study.replicates):
            scene = copy.deepcopy(study.scene)
            for key, v in values.items():
                section, _, name = key.partition(".")
                setattr(getattr(scene, section), name, v)
            scene = replicate_scene(scene, k)
            crop = getattr(scene, "crop", None)
            seed = None if crop is None or crop.stalks <= 1 else int(crop.seed)
            try:
                scene.validated()
            except SceneError as exc:
                cases.append(Case(index, k, values, seed, None, None,
                                  f"SceneError: {exc}"))
                continue
            cases.append(Case(index, k, values, seed, scene, scene_key(scene)))
    return cases


# ---------------------------------------------------------------------- one case
def run_case(scene: Scene) -> dict:
    """Run one case and return its summary: a crop's (``scene.crop.stalks > 1``, its
    stalks in this process: the case is already one of the study's parallel tasks) or a
    single stalk's ``Result.summary()``. The one place that chooses the runner."""
    if scene.crop.stalks > 1:
        from .crop import run_crop
        return run_crop(scene, progress=False, workers=1).summary()
    from .run import simulate
    return simulate(scene, progress=False).summary()


def _plain(v):
    """A JSON-able Python scalar (numpy scalars become Python numbers)."""
    return v.item() if isinstance(v, np.generic) else v


def _weighted_quantile(values, weights, q: float) -> float:
    """Quantile q of values weighted by weights (each value at the middle of its weight
    in the cumulative distribution, linear in between)."""
    order = np.argsort(values, kind="stable")
    v, w = np.asarray(values, float)[order], np.asarray(weights, float)[order]
    cum = (np.cumsum(w) - 0.5 * w) / w.sum()
    return float(np.interp(q, cum, v))


def case_figures(summary: dict) -> dict:
    """The figures of a case's summary as flat columns: scalars as they are, a dict of
    scalars as ``name.member`` (``chop_length_m.p50``), lists dropped (a single stalk's
    ``segments`` becomes ``segment_count``). For a single stalk the crop's figures the
    plots need are derived under the crop's names: ``specific_energy_J_kg`` = knife work /
    stalk mass, ``chop_length_m.mean/p10/p50/p90`` from the segments' lengths, weighted
    by their masses as the crop's are."""
    flat: dict = {}

    def put(name, v):
        if isinstance(v, dict):
            for k, x in v.items():
                put(f"{name}.{k}", x)
        elif not isinstance(v, (list, tuple, np.ndarray)):
            flat[name] = _plain(v)

    for k, v in summary.items():
        if k not in NOT_FIGURES:
            put(k, v)
    segs = summary.get("segments")
    if isinstance(segs, list):
        flat["segment_count"] = len(segs)
        if "chop_length_m.p50" not in flat:
            lengths = [s["length_m"] for s in segs]
            masses = [s["mass_kg"] for s in segs]
            if lengths and sum(masses) > 0:
                flat["chop_length_m.mean"] = float(np.average(lengths, weights=masses))
                for name, q in CHOP_QUANTILES:
                    flat[f"chop_length_m.{name}"] = _weighted_quantile(lengths, masses, q)
            else:
                flat["chop_length_m.mean"] = None
                for name, _ in CHOP_QUANTILES:
                    flat[f"chop_length_m.{name}"] = None
    if "specific_energy_J_kg" not in flat and "knife_work_J" in flat:
        mass = flat.get("stalk_mass_kg") or 0.0
        flat["specific_energy_J_kg"] = flat["knife_work_J"] / mass if mass > 0 else None
    return flat


def run_case_task(scene: Scene) -> dict:
    """One case as a task (on a Dask worker or in this process): its figures, or its
    error. The case's own failures are caught and recorded; ``stored`` says whether the
    outcome belongs to the scene (figures, an instability, a scene the run refuses) and
    is kept in the store, or may be chance (any other exception: run again next time)."""
    from . import __version__
    from .run import InstabilityError
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            record = {"figures": case_figures(run_case(scene)), "error": "",
                      "stored": True}
        except (SceneError, InstabilityError) as exc:
            record = {"figures": None, "error": f"{type(exc).__name__}: {exc}",
                      "stored": True}
        except Exception as exc:  # noqa: BLE001  (any failure is the case's row)
            record = {"figures": None, "error": f"{type(exc).__name__}: {exc}",
                      "stored": False}
    record["warnings"] = sorted({str(w.message) for w in caught})
    record["stalkdem"] = __version__
    return record


# ---------------------------------------------------------------------- files
def _tmp_name(path: Path) -> Path:
    return path.with_name(f"{TMP_MARK}{os.getpid()}-{path.name}")


def _atomic(path: Path, write) -> None:
    """``write(tmp)`` to a temporary file beside path (named so that a killed sweep's
    leftovers are found), then rename it onto path."""
    replace_file(path, write, _tmp_name(path))


def _remove_stale_tmp(folder: Path) -> None:
    """Temporary files left by a killed sweep (their process is gone)."""
    for tmp in folder.glob(f"{TMP_MARK}*"):
        m = re.match(re.escape(TMP_MARK) + r"(\d+)-", tmp.name)
        if m:
            try:
                os.kill(int(m.group(1)), 0)
                continue          # its process is alive: not ours to remove
            except ProcessLookupError:
                pass
            except PermissionError:
                continue
        tmp.unlink(missing_ok=True)


class Store:
    """Finished cases in ``folder`` (``<key>.json``: the scene, the stalkdem version,
    the figures or the error), each written atomically."""

    def __init__(self, folder: Path):
        self.folder = Path(folder)

    def get(self, key: str) -> dict | None:
        from . import __version__
        try:
            record = json.loads((self.folder / f"{key}.json").read_text())
        except (OSError, ValueError):
            return None
        if record.get("key") != key or record.get("stalkdem") != __version__:
            return None
        return record

    def put(self, key: str, scene: Scene, record: dict) -> None:
        data = dict(record, key=key, scene=to_dict(scene))
        text = json.dumps(data, indent=1, allow_nan=False)
        _atomic(self.folder / f"{key}.json", lambda p: p.write_text(text))


# ---------------------------------------------------------------------- the table
def _column_values(values: list):
    """An axis column: as it is when its values are of one type, else as text."""
    kinds = {type(v) for v in values}
    return values if len(kinds) <= 1 else [str(v) for v in values]


def results_table(study: Study, cases: list[Case], records: dict):
    """The table of the finished cases, one row per case and replicate in row order:
    ``case``, ``replicate``, the axis values (columns named by their keys), ``seed`` (the
    crop seed; empty without a crop: the replicates are then one run), ``error`` (empty
    for a case that ran), ``warnings``, then the figures."""
    import pandas as pd
    rows, figure_names = [], {}
    for c in cases:
        record = {"figures": None, "error": c.error, "warnings": []} if c.key is None \
            else records.get(c.key)
        if record is None:
            continue                        # not finished yet
        figures = record["figures"] or {"complete": False}
        for k in figures:
            figure_names.setdefault(k, None)
        rows.append((c, record, figures))
    fixed = ["case", "replicate", *study.axes, "seed", "error", "warnings"]
    columns = {name: [] for name in fixed + [f for f in figure_names if f not in fixed]}
    for c, record, figures in rows:
        columns["case"].append(c.index)
        columns["replicate"].append(c.replicate)
        for key in study.axes:
            columns[key].append(c.values[key])
        columns["seed"].append(c.seed)
        columns["error"].append(record["error"])
        columns["warnings"].append("; ".join(record.get("warnings", [])))
        for name in figure_names:
            if name not in fixed:
                columns[name].append(figures.get(name))
    for key in study.axes:
        columns[key] = _column_values(columns[key])
    table = pd.DataFrame(columns)
    table["seed"] = table["seed"].astype("Int64")
    if "complete" in table:
        table["complete"] = table["complete"].fillna(False).astype(bool)
    for name in figure_names:
        if name in fixed or name == "complete":
            continue
        kinds = {type(v) for v in columns[name] if v is not None}
        if kinds == {int}:
            table[name] = pd.array(columns[name], dtype="Int64")   # missing: <NA>
        elif kinds <= {int, float}:
            table[name] = pd.array(columns[name], dtype="float64")  # missing: NaN
    return table


def write_table(table, folder: Path) -> None:
    """results.parquet and results.csv in folder, each atomically."""
    _atomic(folder / "results.parquet", lambda p: table.to_parquet(p, index=False))
    _atomic(folder / "results.csv", lambda p: table.to_csv(p, index=False))


# ---------------------------------------------------------------------- the plots
def _band(values: np.ndarray) -> tuple[float, float]:
    """Mean and half-width of its CONFIDENCE interval (Student t) over replicates."""
    from scipy import stats
    n = len(values)
    mean = float(np.mean(values))
    if n < 2:
        return mean, 0.0
    half = stats.t.ppf(0.5 + CONFIDENCE / 2, n - 1) * np.std(values, ddof=1) / math.sqrt(n)
    return mean, float(half)


def axis_plot(table, study: Study, key: str, path: Path) -> Path:
    """Mean power, specific energy and median chop length against the values of axis
    ``key``, the mean over replicates with its 95 % band; one line per combination of
    the other axes (grid), written atomically."""
    from matplotlib.figure import Figure   # no pyplot: no GUI backend, no global state
    values = study.axes[key]
    numeric = all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values)
    xs = {str(v): (v if numeric else i) for i, v in enumerate(values)}
    others = [k for k in study.axes if k != key] if study.combine == "grid" else []
    ok = table[table["error"] == ""]
    groups = list(ok.groupby(others, sort=False)) if others else [((), ok)]
    if len(groups) > MAX_PLOT_LINES:
        groups, note = [(("all",), ok)], f" (mean over the other axes' {len(groups)} " \
                                          "combinations)"
    else:
        note = ""
    fig = Figure(figsize=PLOT_SIZE)
    axs = fig.subplots(len(PLOT_FIGURES), 1, sharex=True)
    identical = table["seed"].isna().all() and study.replicates > 1   # single stalks
    for ax, (column, label) in zip(axs, PLOT_FIGURES):
        drawn = False
        for name, group in groups:
            if column not in group:
                continue
            pts = []
            for v in values:
                y = group.loc[group[key].astype(str) == str(v), column].dropna()
                y = y.to_numpy(dtype=float)
                if len(y):
                    pts.append((xs[str(v)], *_band(y)))
            if not pts:
                continue
            x, m, h = (np.array(a, dtype=float) for a in zip(*pts))
            name = name if isinstance(name, tuple) else (name,)
            lab = ", ".join(f"{k} = {n}" for k, n in zip(others, name)) if others \
                and not note else None
            line, = ax.plot(x, m, "o-", label=lab)
            ax.fill_between(x, m - h, m + h, color=line.get_color(), alpha=0.2, lw=0)
            drawn = True
        if not drawn:
            ax.text(0.5, 0.5, "no case gave this figure", ha="center", va="center",
                    transform=ax.transAxes)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
        if drawn and others and not note:
            ax.legend(fontsize=7)
    if not numeric:
        axs[-1].set_xticks(range(len(values)), [str(v) for v in values])
    axs[-1].set_xlabel(key)
    band = ("replicates identical (a single stalk draws no crop)" if identical else
            f"band: {CONFIDENCE:.0%} interval of the mean over {study.replicates} "
            "replicates")
    axs[0].set_title(f"against {key}{note}\n{band}", fontsize=9)
    fig.tight_layout()
    _atomic(path, lambda p: fig.savefig(p, dpi=PLOT_DPI, format="png"))
    return path


# ---------------------------------------------------------------------- execution
@contextmanager
def dask_client(workers: int | None = None, scheduler: str | None = None):
    """A ``distributed.Client``: on the cluster whose scheduler is at ``scheduler``
    (``tcp://host:8786``), else on a new LocalCluster of ``workers`` single-threaded
    worker processes (default: the core count), closed on exit. Logs below errors are
    silenced (workers and scheduler)."""
    from distributed import Client, LocalCluster
    import multiprocessing
    if getattr(multiprocessing.current_process(), "_inheriting", False):
        raise RuntimeError("dask_client() was called while a new worker process imported "
                           "the main script: start the cluster under `if __name__ == "
                           "'__main__':` in that script")
    if scheduler:
        with Client(scheduler, timeout="30s") as client:
            yield client
        return
    with LocalCluster(n_workers=workers or os.cpu_count() or 1, threads_per_worker=1,
                      processes=True, dashboard_address=DASHBOARD_ADDRESS,
                      silence_logs=logging.ERROR) as cluster, Client(cluster) as client:
        yield client


def by_cost(pending):
    """The pending (key, scene) cases, cheapest first by their estimated element-steps
    (:func:`stalkdem.limits.scene_cost`; a case it cannot estimate counts as costliest:
    it fails fast or is rare); ties keep the cases' order. A case's rank in this list is
    its Dask priority."""
    from .limits import scene_cost

    def cost(item):
        try:
            return scene_cost(item[1])
        except Exception:  # noqa: BLE001  (run_case_task reports the case's own error)
            return math.inf
    costs = [cost(item) for item in pending]
    order = sorted(range(len(pending)), key=lambda i: (costs[i], -i))
    return [pending[i] for i in order]


def _run_serial(pending, done):
    for key, scene in pending:
        done(key, run_case_task(scene))


def _run_dask(client, pending, done):
    import uuid

    from distributed import as_completed
    token = uuid.uuid4().hex[:8]
    # the costliest cases first (Dask runs higher priorities first): the workers then
    # finish together, not one of them on a long last case while the others wait
    futures = {client.submit(run_case_task, scene, key=f"stalkdem-case-{key}-{token}",
                             retries=TASK_RETRIES, pure=False, priority=rank): key
               for rank, (key, scene) in enumerate(by_cost(pending))}
    try:
        for fut in as_completed(futures):
            key = futures[fut]
            try:
                record = fut.result()
            except Exception as exc:  # noqa: BLE001  (a lost worker, a transfer error)
                record = {"figures": None, "error": f"{type(exc).__name__}: {exc}",
                          "stored": False, "warnings": []}
            fut.release()
            done(key, record)
    finally:
        client.cancel(list(futures))


def sweep(study, client=None, out=None, progress: bool | None = None):
    """Run a design study and return its table (a pandas DataFrame, see
    :func:`results_table`).

    ``study``: a study file's path, its parsed dict or a :class:`Study`. ``client``: a
    ``distributed.Client`` to run the cases on (see :func:`dask_client`); None runs them
    one after another in this process. ``out``: the folder for results.parquet,
    results.csv, the plots and the store of finished cases (cases/); a case already in
    the store is not run again. None: nothing is written or reused. ``progress``: None or
    True shows a bar over the cases, False none. The table's ``attrs`` say how many cases
    were ``computed``, ``reused`` from the store and ``failed``.
    """
    from tqdm import tqdm
    from . import __version__
    if isinstance(study, (str, os.PathLike)):
        study = load_study(study)
    elif isinstance(study, dict):
        study = study_from_dict(study)
    cases = make_cases(study)
    folder = Path(out) if out is not None else None
    store = None
    if folder is not None:
        (folder / "cases").mkdir(parents=True, exist_ok=True)
        _remove_stale_tmp(folder)
        _remove_stale_tmp(folder / "cases")
        store = Store(folder / "cases")
    scenes = {}
    for c in cases:
        if c.key is not None:
            scenes.setdefault(c.key, c.scene)
    records = {}
    if store is not None:
        for key in scenes:
            record = store.get(key)
            if record is not None:
                records[key] = record
    pending = [(k, s) for k, s in scenes.items() if k not in records]
    reused = len(records)
    bar = tqdm(total=len(scenes), initial=reused, unit="case", desc="stalkdem sweep",
               disable=progress is False)
    last_write = [time.monotonic()]

    def done(key, record):
        if record.get("stalkdem") not in (None, __version__):
            record = {"figures": None, "warnings": [], "stored": False,
                      "error": f"the worker runs stalkdem {record['stalkdem']}, this "
                               f"client {__version__}"}
        # as read back from the store, so that a fresh and a resumed table are the same
        record = json.loads(json.dumps(record, allow_nan=False))
        if store is not None and record.pop("stored", False):
            store.put(key, scenes[key], record)
        record.pop("stored", None)
        records[key] = record
        bar.update(1)
        if folder is not None and time.monotonic() - last_write[0] > \
                TABLE_REWRITE_INTERVAL:
            write_table(results_table(study, cases, records), folder)
            last_write[0] = time.monotonic()

    try:
        if client is None:
            _run_serial(pending, done)
        else:
            _run_dask(client, pending, done)
    finally:
        bar.close()
    table = results_table(study, cases, records)
    if folder is not None:
        write_table(table, folder)
        for key in study.axes:
            axis_plot(table, study, key, folder / f"{key}.png")
    table.attrs.update(computed=len(pending), reused=reused,
                       failed=int((table["error"] != "").sum()))
    return table
