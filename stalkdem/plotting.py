"""Plots a person would rather look at than read: the contact-force curve."""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np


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
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path = Path(path)
    t_ms = result.time * 1e3
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(8, 7), constrained_layout=True)
    for b in range(result.model.blades):
        ax1.plot(t_ms, result.contact_force[:, b], lw=0.8, label=f"blade {b}")
    cut = result.cuts
    if len(cut):
        ax1.plot(cut[:, 0] * 1e3, cut[:, 3], "kx", ms=5, label="cuts")
    ax1.axhline(result.scene.cut.force, color="0.5", ls=":", lw=0.8,
                label="cutting force")
    ax1.set_xlabel("time [ms]")
    ax1.set_ylabel("contact force F_z on the stalk [N]")
    ax1.set_title("Contact force, every blade pass")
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
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp.png")
    fig.savefig(tmp, dpi=120)
    plt.close(fig)
    os.replace(tmp, path)
    return path
