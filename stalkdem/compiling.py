"""Compiling the kernels: once per machine (numba caches them on disk), and on a fresh
cache on both cores.

numba compiles a function, and the functions it calls, the first time it is called with
given argument types, and each function's compiled code is cached on its own. The step
kernel (:func:`stalkdem.integrator._advance`) calls everything a step does; the
contact law's force function is about a third of its compile time. On a fresh cache a
second process (a fork of this one) compiles the contact law's function while this one
compiles the step kernel: by the time the step kernel's compile reaches the contact law,
the fork has cached it and it is loaded, not compiled a second time. The fork goes on
to compile the force kernel (:func:`stalkdem.integrator.compute_forces`), which this
process loads once its step kernel is done. Nothing here changes a result: the fork
only fills the cache, and the functions are called with the types the kernels call them
with (a test checks that each function has the one compiled specialisation the run
uses).

The fork is made on Linux, from a process's main thread (not inside a Dask worker's
task), once per process for each joint model and contact law; otherwise the kernels
compile one after the other. The fork runs only numba's compiler: should it ever hang
(another thread held numba's compiler lock when it was made) it is stopped once this
process has compiled everything itself.
"""
from __future__ import annotations

import os
import sys
import threading

import numpy as np

from . import layout as L
from .contact import contact_forces
from .integrator import advance, compute_forces, markers
from .model import Model, empty_state
from .passive_contact import passive_contact_forces
from .recording import Records

#: the (joint model, contact law) pairs whose kernels this process has compiled or
#: loaded
_ready: set = set()


def _scratch_state(model: Model):
    """A state of the model's types for compiling: the stalk straight up, no rotor
    blade able to reach it (the compile calls run on it, their results unused)."""
    s = empty_state(model)
    s.t[:, 1] = 1.0
    s.c[:, 1] = np.cumsum(model.length) - 0.5 * model.length
    return s


def _rotor_without_blades(model: Model) -> np.ndarray:
    """The model's rotor array (same type, read-only) with no blades: the contact law's
    function then returns at once, so a compile call computes nothing."""
    r = model.rotor.copy()
    r[L.R_BLADES] = 0.0
    r.setflags(write=False)
    return r


def _compile_contact_law(model: Model, s) -> None:
    """Call the model's contact law's force function with the argument types the step
    kernel calls it with (integrator._advance)."""
    rotor, time, onset = _rotor_without_blades(model), float(s.acc[L.A_TIME]), 0.0
    if markers(model)[1].ndim == 2:
        passive_contact_forces(rotor, model.contact, time, s.c, s.t, s.v, s.w,
                               model.length, s.intact, s.G, s.table, onset, 0.0, 0.0)
    else:
        contact_forces(rotor, model.contact, time, s.c, s.t, s.v, s.w, model.length,
                       s.intact, s.G, s.table, onset)


def _can_fork() -> bool:
    return (sys.platform.startswith("linux") and hasattr(os, "fork")
            and threading.current_thread() is threading.main_thread())


def _contact_law_cached(model: Model) -> bool:
    """Whether numba's cache holds an entry for the model's contact law's function
    (then there is nothing for a fork to do). Reads numba's cache locator, not a public
    interface: when it cannot tell, False (a fork that only loads costs a few tenths of
    a second)."""
    f = passive_contact_forces if markers(model)[1].ndim == 2 else contact_forces
    try:
        return os.path.exists(f._cache._cache_file._index_path)
    except AttributeError:
        return False


def _fork_contact_law(model: Model, s) -> int:
    """Start a fork that compiles the contact law's function and the force kernel into
    the cache and exits;
    its pid, or 0 when no fork was made (the function is cached already, or forking is
    not safe here)."""
    if not _can_fork() or _contact_law_cached(model):
        return 0
    try:
        pid = os.fork()
    except OSError:
        return 0
    if pid == 0:                      # the fork: compile, cache, leave at once
        code = 0
        try:
            _compile_contact_law(model, s)
            # then the force kernel (the joint springs it calls are in the cache by
            # now, from this process's parent): the parent will load it
            compute_forces(model, s, model.contact[L.C_MAXPEN])
        except BaseException:         # the parent compiles it itself then
            code = 1
        finally:
            os._exit(code)
    return pid


def _reap(pid: int) -> None:
    """Wait for the fork if it has finished; stop it if it has not (its work is done
    in this process by now, a partly written cache entry is never read: numba writes
    a temporary file and renames it)."""
    if pid <= 0:
        return
    try:
        done, _ = os.waitpid(pid, os.WNOHANG)
        if done == 0:
            os.kill(pid, 15)
            os.waitpid(pid, 0)
    except (ChildProcessError, ProcessLookupError, OSError):
        pass


def compile_kernels(model: Model) -> None:
    """Compile, or load from numba's cache, the step and force kernels for the model's
    joint model and contact law (module doc). Cheap once done in this process."""
    key = tuple(a.ndim for a in markers(model))
    if key in _ready:
        return
    s = _scratch_state(model)
    pid = _fork_contact_law(model, s.copy())
    try:
        advance(model, s, 1.0, 0, Records.none(s))    # the step kernel (no step taken)
        compute_forces(model, s.copy(), model.contact[L.C_MAXPEN])   # the force kernel
    finally:
        _reap(pid)
    _ready.add(key)
