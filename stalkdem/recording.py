"""Recording a run: the time series the compiled loop writes, and the saved frames.

A :class:`Records` holds preallocated buffers of the time series (time, the contact
table, the accumulators and the tip node), written every ``every`` steps counted in the
state's own step count (``acc[A_STEPS]``), so that a run resumed from a frame records on
the same steps as the uninterrupted run; ``count`` holds the records written, and a full
buffer takes no more. A run with more steps than planned (contact steps) grows its
buffers up to the records' memory bound, then thins them (:meth:`Records.thinned`). :func:`append_record` writes one record, from the kernel's loop
and from Python (a run's first and last record) alike.

Frames (full states, :class:`stalkdem.structs.Frames`) are saved by the run loop between
calls of the kernel, which stops at the first step that reaches each frame time
(:func:`save_frame`).
"""
from typing import NamedTuple

import numpy as np
from numba import njit

from .geometry import element_end
from .layout import A_STEPS, A_TIME, ACC_SIZE, CT_SIZE
from .structs import Frames, State


class Records(NamedTuple):
    every: int            # steps between records (0: none)
    count: np.ndarray     # int64[1]: records written
    time: np.ndarray      # (R,) s
    table: np.ndarray     # (R, blades, layout.CT_SIZE)
    acc: np.ndarray       # (R, layout.ACC_SIZE)
    tip: np.ndarray       # (R, 3) m

    @classmethod
    def allocate(cls, state: State, every: int, records: int) -> "Records":
        nb = state.table.shape[0]
        return cls(int(every), np.zeros(1, dtype=np.int64), np.zeros(records),
                   np.zeros((records, nb, CT_SIZE)), np.zeros((records, ACC_SIZE)),
                   np.zeros((records, 3)))

    @classmethod
    def none(cls, state: State) -> "Records":
        """No recording (the same types, so the same compiled kernel)."""
        return cls.allocate(state, 0, 0)

    def grown(self, cap: int | None = None) -> "Records":
        """The same records in buffers twice as long, or ``cap`` long (when the run
        needs more steps than planned: its contact steps)."""
        def more(a):
            size = 2 * a.shape[0] + 8
            size = size if cap is None else max(a.shape[0] + 1, min(size, cap))
            b = np.zeros((size,) + a.shape[1:], dtype=a.dtype)
            b[:a.shape[0]] = a
            return b
        return Records(self.every, self.count, more(self.time), more(self.table),
                       more(self.acc), more(self.tip))

    def thinned(self) -> "Records":
        """The same buffers holding every second record (the first, then those on
        steps that are multiples of twice the interval), recording at twice the
        interval from now on: a run with more steps than planned stays within its
        records' memory."""
        k = int(self.count[0])
        every = 2 * self.every
        keep = np.flatnonzero(self.acc[:k, A_STEPS].astype(np.int64) % every == 0)
        keep = np.union1d([0], keep)
        for a in (self.time, self.table, self.acc, self.tip):
            a[:keep.size] = a[keep]
        self.count[0] = keep.size
        return self._replace(every=every)

    def record(self, model, state) -> None:
        """Append the state's record (from Python)."""
        append_record(self.time, self.table, self.acc, self.tip, self.count,
                      model.length, state.c, state.t, state.table, state.acc)


@njit(cache=True, error_model="numpy")
def append_record(times, tables, accs, tips, count, length, c, t, table, acc):
    """Append one record (if there is room)."""
    k = count[0]
    if k >= times.shape[0]:
        return
    times[k] = acc[A_TIME]
    for b in range(table.shape[0]):       # (loops: cheaper to compile than slices)
        for j in range(table.shape[1]):
            tables[k, b, j] = table[b, j]
    for j in range(acc.shape[0]):
        accs[k, j] = acc[j]
    tips[k, 0], tips[k, 1], tips[k, 2] = element_end(length, c, t, c.shape[0] - 1, 1.0)
    count[0] = k + 1


def save_frame(frames: Frames, count: list, state: State) -> None:
    """Copy the whole state into frame ``count[0]`` (if there is room)."""
    j = count[0]
    if j >= frames.acc.shape[0]:
        return
    for dst, src in zip(frames, state):
        dst[j] = src
    count[0] = j + 1
