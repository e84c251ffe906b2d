"""Atomic folders: a published folder is always wholly its old or wholly its new content.

The one way the project replaces a folder (``stalkdem run``'s output folder, each
writer's ``liggghts/``, ``yade/``, ``vtk/``): the new content is built in a staging
folder beside the target (same parent, so on the same filesystem), named
``.NAME.partial-PID-XXXXXXXX``, and swapped in only when complete:

* on Linux with ``renameat2(RENAME_EXCHANGE)`` (ext4, tmpfs, btrfs, xfs, overlayfs) the
  two folders trade places in one system call, so at every instant ``NAME`` is the old
  or the new folder, even under SIGKILL; the old content (now in the staging name) is
  then removed;
* elsewhere ``NAME`` is renamed to ``.NAME.old-PID-XXXXXXXX`` and the staging folder to
  ``NAME``: a process killed between the two renames leaves no ``NAME`` for an instant,
  and the next :func:`clean_leftovers` puts the old folder back.

SIGINT, SIGTERM and SIGHUP are held while the swap runs (:func:`signals_held`), so that
Ctrl-C or a polite kill lands before or after it. Whatever a killed process left beside ``NAME`` (staging
folders, old copies of processes no longer running) is removed by the next
:func:`clean_leftovers` of the same target, which :func:`atomic_dir` and ``stalkdem
run`` call first.
"""
from __future__ import annotations

import contextlib
import ctypes
import errno
import os
import re
import secrets
import shutil
import signal
import sys
import threading
from pathlib import Path

#: the signals held while a swap runs (delivered right after it)
HELD_SIGNALS = tuple(s for s in (getattr(signal, n, None) for n in
                                 ("SIGINT", "SIGTERM", "SIGHUP")) if s is not None)
_AT_FDCWD = -100
_RENAME_EXCHANGE = 2
#: staging folders made by this process that are still in use (not leftovers)
_IN_USE: set[str] = set()
_libc_renameat2 = []


def replace_file(path, write, tmp=None) -> Path:
    """The one way the project replaces a file: ``write(tmp)`` to a temporary file
    beside ``path`` (default ``.NAME.PID.tmpSUFFIX``, which a stalkdem run's folder
    counts as its own), then one rename onto ``path``; the temporary file is removed
    if anything fails, and ``path`` is then as it was."""
    path = Path(path)
    tmp = Path(tmp) if tmp is not None else \
        path.with_name(f".{path.name}.{os.getpid()}.tmp{path.suffix}")
    try:
        write(tmp)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
    return path


@contextlib.contextmanager
def signals_held():
    """Hold SIGINT, SIGTERM and SIGHUP while the block runs: one that arrives is kept
    and raised again once the block ends (with the handlers of before). Python runs
    signal handlers in the main thread, whatever thread the signal hit, so the holding
    is done there, by handlers; elsewhere the block runs unheld."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    pending = []
    old = {}
    for sig in HELD_SIGNALS:
        old[sig] = signal.signal(sig, lambda signum, frame: pending.append(signum))
    try:
        yield
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler if handler is not None else signal.SIG_DFL)
        for sig in pending:
            signal.raise_signal(sig)


def _leftover_pattern(name: str) -> re.Pattern:
    # .NAME.partial-PID-XXXXXXXX and .NAME.old-PID-XXXXXXXX; also the older
    # .NAME.partial-XXXXXXXX (tempfile's 8 characters, no process id)
    return re.compile(rf"^\.{re.escape(name)}\.(partial|old)-(?:(\d+)-)?[a-z0-9_]{{8}}$")


def _alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True    # someone else's process
    return True


def leftovers(target) -> list[tuple[Path, str]]:
    """(path, 'partial' or 'old') of what processes no longer running left beside
    ``target`` (and staging folders of this process no longer in use)."""
    target = Path(target)
    pattern = _leftover_pattern(target.name)
    found = []
    try:
        entries = list(os.scandir(target.parent))
    except OSError:
        return []
    for entry in entries:
        m = pattern.match(entry.name)
        if not m:
            continue
        pid = int(m.group(2)) if m.group(2) else None
        if pid is not None and _alive(pid) and (pid != os.getpid()
                                                or entry.path in _IN_USE):
            continue
        found.append((Path(entry.path), m.group(1)))
    return found


def _remove(path: Path) -> None:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path, ignore_errors=True)
    else:
        with contextlib.suppress(OSError):
            path.unlink()


def clean_leftovers(target) -> None:
    """Remove what killed runs left beside ``target``; if ``target`` is missing and an
    old copy is there (a run killed between the two renames of a swap without
    RENAME_EXCHANGE), put the newest old copy back first."""
    target = Path(target)
    found = leftovers(target)
    if not found:
        return
    with signals_held():
        if not os.path.lexists(target):
            olds = sorted((p for p, kind in found if kind == "old" and p.is_dir()),
                          key=lambda p: p.stat().st_mtime)
            if olds:
                with contextlib.suppress(OSError):
                    os.rename(olds[-1], target)
        for path, _ in found:
            if path != target and os.path.lexists(path):
                _remove(path)


def make_staging(target) -> Path:
    """A new empty staging folder beside ``target`` (its parent must exist), with the
    permissions of a folder made by ``mkdir`` (not tempfile's private 0700); OSError if
    it cannot be made."""
    target = Path(target)
    for _ in range(100):
        path = target.parent / f".{target.name}.partial-{os.getpid()}-" \
            f"{secrets.token_hex(4)}"
        try:
            os.mkdir(path, 0o777)
        except FileExistsError:
            continue
        _IN_USE.add(str(path))
        return path
    raise FileExistsError(errno.EEXIST, "no free staging name", str(target))


def _exchange(a: Path, b: Path) -> bool:
    """Swap ``a`` and ``b`` atomically (renameat2 RENAME_EXCHANGE); False where the
    system or filesystem cannot."""
    if not sys.platform.startswith("linux"):
        return False
    if not _libc_renameat2:
        fn = None
        with contextlib.suppress(OSError, AttributeError):
            fn = ctypes.CDLL(None, use_errno=True).renameat2
            fn.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p,
                           ctypes.c_uint]
            fn.restype = ctypes.c_int
        _libc_renameat2.append(fn)
    fn = _libc_renameat2[0]
    if fn is None:
        return False
    if fn(_AT_FDCWD, os.fsencode(a), _AT_FDCWD, os.fsencode(b), _RENAME_EXCHANGE) == 0:
        return True
    err = ctypes.get_errno()
    if err in (errno.EINVAL, errno.ENOSYS, errno.ENOTSUP, errno.EOPNOTSUPP):
        return False
    raise OSError(err, os.strerror(err), str(b))


def swap_in(staging, target) -> None:
    """Put the complete folder ``staging`` in place of ``target`` (a folder, a file, a
    symbolic link or nothing), atomically where ``target`` is a folder (see the module
    doc); the old content is removed. OSError if it cannot be done (``target`` is then
    as it was)."""
    staging, target = Path(staging), Path(target)
    old = None
    with signals_held():
        if target.is_dir() and not target.is_symlink():
            if _exchange(staging, target):
                old = staging
            else:
                old = target.parent / f".{target.name}.old-{os.getpid()}-" \
                    f"{secrets.token_hex(4)}"
                os.rename(target, old)
                try:
                    os.rename(staging, target)
                except OSError:
                    os.rename(old, target)
                    raise
        else:
            if os.path.lexists(target):
                os.unlink(target)
            os.rename(staging, target)
        _IN_USE.discard(str(staging))
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


def discard(staging) -> None:
    """Remove a staging folder that will not be published."""
    staging = Path(staging)
    with signals_held():
        shutil.rmtree(staging, ignore_errors=True)
        _IN_USE.discard(str(staging))


@contextlib.contextmanager
def atomic_dir(target, on_error=None):
    """Yield a staging folder beside ``target``; when the block ends without an error it
    takes ``target``'s place as a whole (:func:`swap_in`), otherwise it is removed and
    ``target`` is left as it was. Leftovers of killed processes are cleaned first.
    ``on_error(exc)``: the exception to raise instead of an OSError of making or
    swapping in the staging folder (errors inside the block pass unchanged)."""
    target = Path(target)

    def fail(exc):
        if on_error is None:
            raise exc
        raise on_error(exc) from exc

    try:
        clean_leftovers(target)
        staging = make_staging(target)
    except OSError as exc:
        fail(exc)
    try:
        yield staging
        try:
            swap_in(staging, target)
        except OSError as exc:
            fail(exc)
    finally:
        if os.path.lexists(staging):
            discard(staging)
        _IN_USE.discard(str(staging))
