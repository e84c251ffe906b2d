"""The command line: ``stalkdem scene``, ``stalkdem run``, ``stalkdem export``,
``stalkdem sweep``.

Writers (HDF5, LIGGGHTS, YADE, VTK, ...) are the ``stalkdem.writers`` entry points, the
one registry, so that stalkdem itself never imports the exporters package; ``stalkdem
run`` runs every registered writer, in the order of :func:`writers`: ``hdf5`` first (the
whole result), then the others by name (``liggghts``, ``vtk``, ``yade``).

``stalkdem run`` checks its output folder OUT before it runs, builds the whole run in a
staging folder beside OUT and swaps it in when complete (:mod:`stalkdem.atomic`): OUT is
always wholly the old or wholly the new run, whatever stops the run (a bad scene, an
error, Ctrl-C, SIGTERM, SIGKILL); what a killed run left beside OUT is removed by the
next run. It replaces only a folder that holds nothing or a stalkdem run's files.

Exit status (:data:`EXIT_CODES`): 0 done; 2 bad input (scene, arguments, output path,
a result file that cannot be read); 3 the run went unstable (what was recorded is
written); 130 interrupted (Ctrl-C), 143 terminated (SIGTERM), 129 hung up (SIGHUP), OUT
then as it was; 1 a writer or the plot failed (the message says which), or a bug (a
traceback).
"""
from __future__ import annotations

import argparse
import contextlib
import json
import os
import shutil
import signal
import sys
import tempfile
import textwrap
import threading
import warnings
from importlib.metadata import entry_points
from pathlib import Path

from . import __version__, atomic, presets
from .result import load
from .scene import SceneError, load_scene, to_toml

#: exit status for bad input (scene, arguments, output path, unreadable result)
EXIT_BAD_INPUT = 2
#: exit status for a run that went unstable (what was recorded is still written)
EXIT_UNSTABLE = 3
#: exit status for a writer or the plot that failed (the message says which)
EXIT_FAILED = 1
#: exit status for a run stopped by signal N: 128 + N (130 Ctrl-C, 143 SIGTERM)
EXIT_SIGNAL_BASE = 128
EXIT_CODES = """exit status:
  0    done
  2    bad input: scene, arguments, output path (nothing is run or written)
  3    the run went unstable (what was recorded is written)
  130  interrupted (Ctrl-C), 143 terminated (SIGTERM): the output folder as it was
  1    a writer or the plot failed (the message says which), or a bug (a traceback)"""
#: what a stalkdem run writes into OUT besides the writers' outputs, and what the
#: standard writers write (for folders of runs that did not list their files)
RUN_FILES = ("summary.json", "contact_force.png")
#: what a stalkdem run may also write (``--verify``; a crop's own files)
OPTIONAL_RUN_FILES = ("verification.json", "segments.csv", "power.png", "chop_length.png")
STANDARD_OUTPUTS = ("result.h5", "lammps", "liggghts", "yade", "vtk")
#: the writer that runs first, and the only one for an unstable run (the raw result)
FIRST_WRITER = "hdf5"
#: summary.json key with why a run hands nothing on to the flow codes
HANDOFF_NOTE = "handoff_note"


class OutputError(ValueError):
    """An output folder that cannot be written or must not be replaced."""


class WriteError(RuntimeError):
    """A writer (or the plot) that failed on a run with something to write."""


class Stopped(BaseException):
    """SIGTERM or SIGHUP, raised like KeyboardInterrupt so that the run unwinds."""

    def __init__(self, signum: int):
        super().__init__(signum)
        self.signum = signum


def _raise_stopped(signum, frame):
    raise Stopped(signum)


@contextlib.contextmanager
def _signals_unwind():
    """While the block runs, SIGTERM and SIGHUP raise :class:`Stopped` (SIGINT raises
    KeyboardInterrupt as always), so that cleanup runs; the old handlers come back."""
    old = {}
    if threading.current_thread() is threading.main_thread():
        for name in ("SIGTERM", "SIGHUP"):
            sig = getattr(signal, name, None)
            if sig is not None:
                old[sig] = signal.signal(sig, _raise_stopped)
    try:
        yield
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)


def _signal_of(exc: BaseException) -> int:
    return exc.signum if isinstance(exc, Stopped) else signal.SIGINT


def _error(msg) -> None:
    print(f"stalkdem: error: {msg}", file=sys.stderr)


def writers() -> dict:
    """The registered writers (entry points of ``stalkdem.writers``) by name, in the
    order ``stalkdem run`` runs them: :data:`FIRST_WRITER`, then the others by name."""
    eps = {ep.name: ep for ep in entry_points(group="stalkdem.writers")}
    order = sorted(eps, key=lambda name: (name != FIRST_WRITER, name))
    return {name: eps[name] for name in order}


# ---------------------------------------------------------------- the output folder
def _run_outputs(folder: Path) -> set:
    """Names a stalkdem run writes into its folder: the run's own files, the standard
    writers' outputs and whatever the folder's summary.json lists."""
    names = set(RUN_FILES) | set(OPTIONAL_RUN_FILES) | set(STANDARD_OUTPUTS)
    try:
        listed = json.loads((folder / "summary.json").read_text()).get("outputs", [])
        names |= {str(n) for n in listed}
    except (OSError, ValueError, AttributeError, TypeError):
        pass
    return names


def _foreign_entries(folder: Path) -> list[str]:
    """Entries of ``folder`` that no stalkdem run wrote (temporaries of its files, such
    as ``.result.h5.partial-*``, count as its own)."""
    known = _run_outputs(folder)
    foreign = []
    for name in sorted(os.listdir(folder)):
        if name in known or any(name.startswith(f".{k}.") for k in known):
            continue
        foreign.append(name)
    return foreign


def check_output(path) -> Path:
    """The output folder ``path`` as an absolute path, checked before anything runs:
    OutputError if it is a file, lies under one, is (or holds) the current folder or a
    mount point, or holds files that are not a stalkdem run's (the whole folder is
    replaced). Whether its parent can be written is found out by making the staging
    folder there (:func:`stalkdem.atomic.make_staging`)."""
    out = Path(os.path.abspath(Path(path).expanduser()))
    if out.is_symlink() and out.is_dir():
        out = out.resolve()
    if os.path.lexists(out) and not out.is_dir():
        raise OutputError(f"output path {out} exists and is not a folder")
    if out.parent == out or os.path.ismount(out):
        raise OutputError(f"output folder {out} is a mount point: stalkdem replaces its "
                          "output folder as a whole; give a folder inside it")
    here = Path.cwd().resolve()
    if here == out.resolve() or out.resolve() in here.parents:
        raise OutputError(f"output folder {out} is the current folder or holds it: "
                          "stalkdem replaces its output folder as a whole; give a new "
                          "folder, e.g. -o stalkdem-out")
    if out.is_dir():
        foreign = _foreign_entries(out)
        if foreign:
            raise OutputError(
                f"output folder {out} holds files that are not a stalkdem run's ("
                + ", ".join(foreign[:3]) + (", ..." if len(foreign) > 3 else "")
                + "): stalkdem replaces its output folder as a whole; give another "
                "folder or move them")
    above = out.parent
    while not os.path.lexists(above):
        above = above.parent
    if not above.is_dir():
        raise OutputError(f"cannot make output folder {out}: {above} is not a folder")
    return out


def _staging_for(out: Path) -> Path:
    """Make OUT's parents and the staging folder beside OUT (OutputError if not)."""
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"cannot make output folder {out}: {exc.strerror or exc}") \
            from None
    try:
        atomic.clean_leftovers(out)
        return atomic.make_staging(out)
    except OSError as exc:
        raise OutputError(f"cannot write output folder {out}: cannot make a folder in "
                          f"{out.parent} ({exc.strerror or exc})") from None


def _publish(tmp: Path, outdir: Path) -> None:
    """Move every entry of the finished temporary folder into outdir, each folder
    swapped in as a whole (:func:`stalkdem.atomic.swap_in`)."""
    outdir.mkdir(parents=True, exist_ok=True)
    for entry in tmp.iterdir():
        target = outdir / entry.name
        if entry.is_dir() and not entry.is_symlink():
            atomic.clean_leftovers(target)
            atomic.swap_in(entry, target)
        else:
            os.replace(entry, target)


# ---------------------------------------------------------------- running
def _write_outputs(result, staging: Path, names, plot) -> str:
    """Write the contact-force plot, the writers' outputs and summary.json into the
    staging folder; returns the hand-off note ('' when segments were handed on)."""
    plot.draw(result, staging / "contact_force.png")
    available = writers()
    summary = result.summary()
    skipped = {}
    for name in names:
        try:
            available[name].load()(result, staging)
        except ValueError as exc:   # exporters' ExportError: nothing to hand on, ...
            if summary["segments"]:
                raise WriteError(f"the {name} writer failed: {exc}") from exc
            skipped[name] = str(exc)
    note = ""
    if not summary["segments"]:
        note = ("no chopped segment: no piece of the stalk was cut free of the clamp, "
                "so there is nothing to hand on to the flow codes")
        if skipped:
            note += f" (not written: {', '.join(skipped)}: {next(iter(skipped.values()))})"
        summary[HANDOFF_NOTE] = note
    summary["outputs"] = sorted({n for n in os.listdir(staging) if not n.startswith(".")}
                                | set(RUN_FILES))
    (staging / "summary.json").write_text(json.dumps(summary, indent=2))
    try:
        plot.wait()
    except RuntimeError as exc:
        raise WriteError(str(exc)) from exc
    return note


#: a run whose energy balance (stalk side or knife side) misses by more than this
#: fraction says so: the power figures rest on it
BALANCE_WARNING = 0.01


def _warn_balances(result) -> None:
    """Warn (stderr) when either energy balance of a run misses by more than
    BALANCE_WARNING."""
    stalk = result.energy_balance()[1]
    knife = result.knife_side_balance()[1]
    for name, value in (("stalk side", stalk), ("knife side", knife)):
        if abs(value) > BALANCE_WARNING:
            print(f"stalkdem: warning: the energy balance on the {name} misses by "
                  f"{abs(value):.2%} (more than {BALANCE_WARNING:.0%}): the power figures "
                  "are that uncertain; a smaller simulation.dt or contact_resolution "
                  "(or `stalkdem run --verify`) tells how much they move",
                  file=sys.stderr)


def _cmd_scene(args) -> int:
    sys.stdout.write(to_toml(presets.PRESETS[args.preset]()))
    return 0


def _cmd_run(args) -> int:
    if args.scene and args.preset is not None:
        _error(f"give a scene file or --preset, not both (--preset {args.preset} picks "
               "a built-in scene to run when no file is given)")
        return EXIT_BAD_INPUT
    try:
        scene = load_scene(args.scene) if args.scene else \
            presets.PRESETS[args.preset or "default"]()
        out = check_output(args.output)
        staging = _staging_for(out)
    except (SceneError, OutputError) as exc:
        _error(exc)
        return EXIT_BAD_INPUT
    from .plotting import BackgroundPlot
    from .run import InstabilityError, simulate
    plot, published = None, False
    try:
        if scene.crop.stalks > 1:      # a crop: its stalks, its files (stalkdem.crop)
            from .crop import run_crop, write_crop
            try:
                result = run_crop(scene, progress=not args.quiet and None)
            except SceneError as exc:     # a crop too big, a step above the bound
                _error(exc)
                return EXIT_BAD_INPUT
            write_crop(result, staging)
            with atomic.signals_held():
                atomic.swap_in(staging, out)
                published = True
            if not args.quiet:
                print(result)
                print(f"  written to {out}")
            failed = [o for o in result.outcomes if not o.complete]
            if failed:
                _error(f"{len(failed)} of {len(result.outcomes)} stalks went unstable "
                       f"(what was recorded is written to {out}; summary.json says which)")
                return EXIT_UNSTABLE
            return 0
        plot = BackgroundPlot()   # imports matplotlib while the run goes on
        status = 0
        try:
            result = simulate(scene, progress=not args.quiet and None)
        except InstabilityError as exc:
            _error(exc)
            result, status = exc.result, EXIT_UNSTABLE
        except SceneError as exc:     # a step above the bound, a run too big
            _error(exc)
            return EXIT_BAD_INPUT
        names = list(writers()) if not args.no_export else []
        if status == EXIT_UNSTABLE:
            names = [n for n in names if n == FIRST_WRITER]
        try:
            note = _write_outputs(result, staging, names, plot)
        except WriteError as exc:
            _error(f"{exc} ({out} is as it was)")
            return EXIT_FAILED
        _warn_balances(result)
        if args.verify and status == 0:
            from .verify import verify
            (staging / "verification.json").write_text(json.dumps(
                verify(scene, result, progress=False if args.quiet else None), indent=2))
        try:
            with atomic.signals_held():     # a signal now lands once this is known
                atomic.swap_in(staging, out)
                published = True
        except OSError as exc:
            _error(f"cannot put the run in place of {out}: {exc.strerror or exc} (it is "
                   "as it was)")
            return EXIT_BAD_INPUT
        if not args.quiet:
            print(result)
            print(f"  written to {out}" + (f"\n  {note}" if note else ""))
        return status
    except (KeyboardInterrupt, Stopped) as exc:
        sig = _signal_of(exc)
        what = "interrupted" if sig == signal.SIGINT else \
            f"stopped by {signal.Signals(sig).name}"
        print(f"stalkdem: {what}; " + (f"{out} holds the new run" if published else
                                       f"{out} is as it was"), file=sys.stderr)
        args.stop_reported = True    # a second signal during the cleanup: no 2nd line
        return EXIT_SIGNAL_BASE + sig
    finally:
        with atomic.signals_held():
            if plot is not None:
                plot.cancel()
            if os.path.lexists(staging):
                atomic.discard(staging)


#: ``stalkdem export`` options -> the writer keyword each passes (when given)
EXPORT_OPTIONS = {"mode": "--mode", "plane_z": "--plane-z", "flexible": "--flexible",
                  "housing": "--housing"}


def _export_kwargs(args, writer, name):
    """The keywords the given export options pass to ``writer``; a ValueError naming
    the option and the writer for one it does not take (read from its signature)."""
    import inspect
    given = {"mode": None if args.mode is None else args.mode.replace("-", "_"),
             "plane_z": args.plane_z, "flexible": True if args.flexible else None,
             "housing": args.housing}
    try:
        params = inspect.signature(writer).parameters
    except (TypeError, ValueError):
        params = {}
    takes_any = any(p.kind is p.VAR_KEYWORD for p in params.values())
    kwargs = {}
    for key, value in given.items():
        if value is None:
            continue
        if key not in params and not takes_any:
            raise ValueError(f"{EXPORT_OPTIONS[key]}: the {name} writer does not take "
                             f"it (its options: "
                             + (", ".join(EXPORT_OPTIONS[k] for k in EXPORT_OPTIONS
                                          if k in params) or "none") + ")")
        kwargs[key] = value
    return kwargs


def _cmd_export(args) -> int:
    available = writers()
    if args.to not in available:
        _error(f"--to {args.to!r}: allowed: {', '.join(sorted(available))}")
        return EXIT_BAD_INPUT
    writer = available[args.to].load()
    try:
        kwargs = _export_kwargs(args, writer, args.to)
    except ValueError as exc:
        _error(exc)
        return EXIT_BAD_INPUT
    if args.housing is not None and not Path(args.housing).is_file():
        _error(f"--housing {args.housing!r}: no such file")
        return EXIT_BAD_INPUT
    try:
        result = load(args.result)
    except (OSError, KeyError, ValueError) as exc:
        _error(exc)   # names the file
        return EXIT_BAD_INPUT
    outdir = Path(args.output).resolve()
    outdir.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{outdir.name}.partial-", dir=outdir.parent))
    try:
        try:
            writer(result, tmp, **kwargs)
        except ValueError as exc:      # exporters.ExportError: what cannot be exported
            _error(f"{args.to} export: {exc}")
            return EXIT_BAD_INPUT
        _publish(tmp, outdir)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    print(f"written {args.to} export of {args.result} to {outdir}")
    return 0


def _cmd_sweep(args) -> int:
    """A design study (stalkdem.sweep): validated before anything is written; the cases
    on a LocalCluster of --workers processes or on the cluster at --scheduler."""
    from .sweep import dask_client, load_study, make_cases, sweep
    try:
        study = load_study(args.study)
        cases = make_cases(study)
    except (SceneError, OSError) as exc:
        _error(exc)
        return EXIT_BAD_INPUT
    if args.workers is not None and (args.scheduler or args.workers < 1):
        print("stalkdem: error: --workers takes a number >= 1 and not with --scheduler",
              file=sys.stderr)
        return EXIT_BAD_INPUT
    out = Path(args.output)
    with contextlib.ExitStack() as stack:
        try:
            client = stack.enter_context(dask_client(workers=args.workers,
                                                     scheduler=args.scheduler))
        except (OSError, TimeoutError) as exc:
            print(f"stalkdem: error: --scheduler {args.scheduler}: cannot connect "
                  f"({exc})", file=sys.stderr)
            return EXIT_BAD_INPUT
        try:
            table = sweep(study, client=client, out=out,
                          progress=False if args.quiet else None)
        except KeyboardInterrupt:
            print(f"stalkdem: interrupted; the finished cases are kept in "
                  f"{out.resolve() / 'cases'}: run the same command again to compute "
                  "the rest", file=sys.stderr)
            return EXIT_SIGNAL_BASE + signal.SIGINT
    if not args.quiet:
        a = table.attrs
        print(f"stalkdem sweep: {len({c.index for c in cases})} cases x "
              f"{study.replicates} replicates = {len(table)} rows; "
              f"{a['computed']} runs computed, {a['reused']} reused from "
              f"{out.resolve() / 'cases'}, {a['failed']} rows failed (see the error "
              f"column)\n  written to {out.resolve()}: results.parquet, results.csv, "
              + ", ".join(f"{k}.png" for k in study.axes))
    return 0


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="stalkdem", description="Simulate a straw "
                                "chopper cutting a crop stalk (bonded-rod DEM).")
    p.add_argument("--version", action="version", version=f"stalkdem {__version__}")
    sub = p.add_subparsers(dest="command", required=True)
    ps = sub.add_parser("scene", help="print a full scene file, every key commented")
    ps.add_argument("--preset", choices=sorted(presets.PRESETS), default="default",
                    help="which built-in scene to print: 'default' (continuum "
                    "properties, converge with elements) or 'seed' (the source's "
                    "per-joint model); default: %(default)s")
    ps.set_defaults(func=_cmd_scene)
    pr = sub.add_parser(
        "run", help="run a scene (the default scene if none is given)",
        description=textwrap.fill(
            "Run a scene and write summary.json, contact_force.png and every registered "
            "writer's output (result.h5, liggghts/, vtk/, yade/) into the output folder, "
            "which is replaced as a whole when the run is complete.", 79),
        epilog=EXIT_CODES, formatter_class=argparse.RawDescriptionHelpFormatter)
    pr.add_argument("scene", nargs="?", help="TOML scene file (`stalkdem scene` prints "
                    "one); without it the --preset scene runs")
    pr.add_argument("-o", "--output", default="stalkdem-out",
                    help="output folder (default: %(default)s)")
    pr.add_argument("--preset", choices=sorted(presets.PRESETS), default=None,
                    help="built-in scene to run when no file is given (default: "
                    "default); refused together with a scene file")
    pr.add_argument("--no-export", action="store_true",
                    help="write only summary.json and contact_force.png")
    pr.add_argument("--verify", action="store_true",
                    help="also run the scene at half the step and write "
                    "verification.json: each headline figure at dt and dt/2 and its "
                    "relative change (the discretisation error of the figures)")
    pr.add_argument("-q", "--quiet", action="store_true",
                    help="print nothing but errors (no summary, no progress bar)")
    pr.set_defaults(func=_cmd_run)
    pe = sub.add_parser("export", help="export a saved run without running again")
    pe.add_argument("result", help="result.h5 of a run")
    pe.add_argument("--to", required=True, help="liggghts, yade, lammps, vtk or hdf5")
    pe.add_argument("--mode", choices=("at-end", "stream", "inflow"),
                    help="hand-off mode (liggghts, yade): every segment at the end of "
                    "the run, each as it crosses --plane-z, or a statistical inflow")
    pe.add_argument("--plane-z", type=float, metavar="Z",
                    help="z of the hand-off plane, m (stream and inflow modes)")
    pe.add_argument("--flexible", action="store_true",
                    help="segments as bending chains (yade, lammps), not rigid bodies")
    pe.add_argument("--housing", metavar="FILE.stl",
                    help="a housing mesh passed through as walls (liggghts, yade)")
    pe.add_argument("-o", "--output", required=True, help="output folder")
    pe.set_defaults(func=_cmd_export)
    pw = sub.add_parser("sweep", help="run a design study (axes of scene keys, "
                        "replicates) on Dask workers into a table and plots")
    pw.add_argument("study", help="TOML study file")
    pw.add_argument("-o", "--output", required=True,
                    help="output folder (results.parquet, results.csv, one plot per "
                    "axis, cases/: the finished cases, reused by a rerun)")
    pw.add_argument("--workers", type=int, default=None,
                    help="single-threaded worker processes of a local cluster "
                    "(default: the core count)")
    pw.add_argument("--scheduler", default=None, metavar="ADDRESS",
                    help="run on an existing Dask cluster instead (tcp://host:8786)")
    pw.add_argument("-q", "--quiet", action="store_true")
    pw.set_defaults(func=_cmd_sweep)
    return p


def _one_line_warning(message, category, filename, lineno, file=None, line=None):
    print(f"stalkdem: warning: {message}", file=sys.stderr)


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    args.stop_reported = False
    with _signals_unwind(), warnings.catch_warnings():
        warnings.showwarning = _one_line_warning
        try:
            return args.func(args)
        except (KeyboardInterrupt, Stopped) as exc:
            sig = _signal_of(exc)
            if not args.stop_reported:
                print("stalkdem: interrupted" if sig == signal.SIGINT else
                      f"stalkdem: stopped by {signal.Signals(sig).name}", file=sys.stderr)
            return EXIT_SIGNAL_BASE + sig


if __name__ == "__main__":
    sys.exit(main())
