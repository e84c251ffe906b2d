"""Plots a person would rather look at than read: the contact-force curve."""
from __future__ import annotations

import ctypes
import os
import signal
import sys
import traceback
from pathlib import Path

import numpy as np

from .atomic import replace_file

#: figure layout of the contact-force plot (fractions of the figure) and its resolution
FIGURE_MARGINS = dict(left=0.09, right=0.98, top=0.95, bottom=0.07, hspace=0.32)
FIGURE_DPI = 120


def _first_contact_window(result):
    """Time window (s) around the first contact of any blade."""
    f = result.contact_force
    on = np.flatnonzero(np.any(result.contact_element >= 0, axis=1))
    if on.size == 0:
        return None
    i0 = on[0]
    # end of that contact: first record after i0 with no contact for its blade
    b = int(np.flatnonzero(result.contact_element[i0] >= 0)[0])
    off = np.flatnonzero(result.contact_element[i0:, b] < 0)
    i1 = i0 + (off[0] if off.size else f.shape[0] - i0 - 1)
    t0, t1 = result.time[max(i0 - 2, 0)], result.time[min(i1 + 2, len(result.time) - 1)]
    return t0, t1, b


def contact_force_plot(result, path) -> Path:
    """The analogue of the source's Fig. 6: z contact force over time per blade (top),
    and the first contact enlarged with its spring and damper parts (bottom). Written
    atomically (temporary file, then rename)."""
    from matplotlib.figure import Figure   # no pyplot: no GUI backend, no global state

    from .run import record_every

    path = Path(path)
    t_ms = result.time * 1e3
    fig = Figure(figsize=(8, 7))
    ax1, ax2 = fig.subplots(2, 1)
    fig.subplots_adjust(**FIGURE_MARGINS)
    for b in range(result.model.blades):
        ax1.plot(t_ms, result.contact_force[:, b], lw=0.8, label=f"blade {b}")
    cut = result.cuts
    if len(cut):
        ax1.plot(cut[:, 0] * 1e3, cut[:, 3], "kx", ms=5,
                 label="force at each cut (every step)")
    ax1.axhline(result.scene.cut.force, color="0.5", ls=":", lw=0.8,
                label="cutting force")
    ax1.set_xlabel("time [ms]")
    ax1.set_ylabel("contact force F_z on the stalk [N]")
    every = record_every(result.scene.simulation.record_interval, result.dt)
    ax1.set_title("Contact force, every blade pass (curve: every "
                  + ("step" if every == 1 else f"{every} steps") + "; exact peak "
                  f"{float(np.max(result.peak_force, initial=0.0)):.1f} N)")
    ax1.legend(fontsize=8, ncol=3)
    win = _first_contact_window(result)
    if win is not None:
        t0, t1, b = win
        m = (result.time >= t0) & (result.time <= t1)
        tt = (result.time[m] - t0) * 1e3
        ax2.plot(tt, result.contact_force[m, b], "k-", label="total F_K = F_F + F_D")
        ax2.plot(tt, result.contact_spring_force[m, b], "b--", label="spring part F_F")
        ax2.plot(tt, result.contact_damper_force[m, b], "r-.", label="damper part F_D")
        ax2.axhline(0.0, color="0.6", lw=0.6)
        ax2.set_xlabel(f"time from {t0 * 1e3:.3f} ms [ms]")
        ax2.set_ylabel("force [N]")
        ax2.set_title(f"First contact (blade {b}) enlarged")
        ax2.legend(fontsize=8)
    else:
        ax2.text(0.5, 0.5, "no contact in this run", ha="center", va="center",
                 transform=ax2.transAxes)
    return replace_file(path, lambda tmp: fig.savefig(tmp, dpi=FIGURE_DPI, format="png"))


#: Linux prctl option: the signal a process gets when its parent dies
_PR_SET_PDEATHSIG = 1
#: seconds a cancelled plot process that waits for no job gets to end before it is killed
CANCEL_GRACE = 5.0


def die_with_parent(parent_pid: int) -> None:
    """In a forked child: have Linux kill this process (SIGKILL) when its parent dies,
    even by SIGKILL (prctl PR_SET_PDEATHSIG), and end now if the parent is gone
    already. Elsewhere only the latter (the child then ends on its pipe's EOF)."""
    if sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0)
        except (OSError, AttributeError):
            pass
    if os.getppid() != parent_pid:
        os._exit(0)


class BackgroundPlot:
    """The contact-force plot in a forked process started early (say, before the run),
    so that importing matplotlib overlaps the run and drawing overlaps the writers:
    ``plot = BackgroundPlot()``, later ``plot.draw(result, path)`` and ``plot.wait()``
    (raises if the plot failed, with the child's traceback), or ``plot.cancel()``.
    Where processes cannot be forked it draws in this process, in ``draw``.

    The child never outlives this process: it dies with it (:func:`die_with_parent`)
    and ends when its pipe closes; it ignores Ctrl-C (the parent handles it and cancels
    the plot) and holds no copy of stdout or stderr, so that a reader of this process's
    output sees its end when this process ends, however it ends."""

    def __init__(self):
        import multiprocessing

        self._proc = self._conn = None
        self._sent = False
        self._path = ""
        if "fork" in multiprocessing.get_all_start_methods():
            ctx = multiprocessing.get_context("fork")
            self._conn, child = ctx.Pipe()
            self._proc = ctx.Process(target=self._serve,
                                     args=(child, self._conn, os.getpid()),
                                     name="contact-force plot", daemon=True)
            self._proc.start()
            child.close()

    @staticmethod
    def _serve(conn, parent_end, parent_pid):
        parent_end.close()          # so that the parent's death closes the pipe
        die_with_parent(parent_pid)
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        for name in ("SIGTERM", "SIGHUP"):
            if hasattr(signal, name):
                signal.signal(getattr(signal, name), signal.SIG_DFL)
        null = os.open(os.devnull, os.O_WRONLY)
        os.dup2(null, 1)
        os.dup2(null, 2)
        os.close(null)
        failure = None
        try:
            import matplotlib.figure  # noqa: F401  (the slow import, while the run goes)
        except BaseException:
            failure = traceback.format_exc()
        try:
            job = conn.recv()
        except (EOFError, OSError):
            return                  # the parent has gone
        if job is None:
            return
        if failure is None:
            try:
                contact_force_plot(*job)
            except BaseException:
                failure = traceback.format_exc()
        conn.send(failure)          # None: drawn
        if failure is not None:
            raise SystemExit(1)

    def draw(self, result, path):
        self._path = path
        if self._proc is None:
            contact_force_plot(result, path)
        else:
            self._conn.send((result, path))
            self._sent = True

    def cancel(self):
        """Stop the plot (a drawing in progress is killed; its temporary file lies in
        the folder it was drawing into)."""
        if self._proc is None:
            return
        if self._proc.is_alive():
            if self._sent:
                self._proc.kill()
            else:
                try:
                    self._conn.send(None)
                except OSError:
                    pass
                self._proc.join(CANCEL_GRACE)
                if self._proc.is_alive():
                    self._proc.kill()
        self._join()

    def wait(self):
        """Wait for the plot; RuntimeError if it failed."""
        if self._proc is None:
            return
        if not self._sent:
            self.cancel()
            return
        try:
            report = self._conn.recv()
        except (EOFError, OSError):
            report = "the plot process ended before it had drawn"
        code = self._join()
        if report is not None or code not in (None, 0):
            last = (report or "").strip().splitlines()[-1:] or [f"exit code {code}"]
            raise RuntimeError(f"the contact-force plot {self._path} failed: {last[0]}"
                               + (f"\n{report}" if report else ""))

    def _join(self):
        if self._proc is None:
            return None
        self._proc.join()
        self._conn.close()
        code, self._proc = self._proc.exitcode, None
        return code
