"""The result of a run: recorded time series, cuts, saved states and the segments.

Everything is a NumPy array; :meth:`Result.summary` condenses it into the numbers a user
asks for (energy per cut, power, segments) and :meth:`Result.energy_balance` checks
  W_stalk + W_loads = dKE + dU_joints + dU_gravity + D_dampers + E_released
at every recorded instant (W_stalk: work the blade contacts did on the stalk; with
layout.A_W_PENDING, the work of the step's last half-kick that the trapezoid books only
in the next step, so that the balance holds at every step). The knife
work W_knife = W_stalk + the energy the contacts absorbed (their spring, damper and
sliding force, and the work of the source's Eq. 1-3 geometry), so the balance from the
knife's side, W_knife = kinetic + elastic + dissipated + released, holds with the same
error.
"""
from __future__ import annotations

import dataclasses
import functools
from importlib.metadata import entry_points
from typing import Any

import numpy as np

from . import layout as L
from .model import Model, State, node_positions
from .scene import Scene, to_dict
from .segments import Piece, find_pieces
from .structs import Frames


@dataclasses.dataclass
class Result:
    scene: Scene
    model: Model
    dt: float
    time: np.ndarray          # (n,) record times, s
    contact: np.ndarray       # (n, blades, layout.CT_SIZE) contact table per blade
    acc: np.ndarray           # (n, layout.ACC_SIZE) accumulators (works, energies)
    tip: np.ndarray           # (n, 3) tip node position, m
    cuts: np.ndarray          # (k, layout.CUT_SIZE) cut log
    peak_force: np.ndarray    # (blades,) peak |F_z| over every step, N
    frames: Frames            # full states saved during the run; the last is the end
    wall_time: float          # s, stepping only
    compile_time: float       # s, compiling the kernels or loading them from cache
    complete: bool = True
    message: str = ""
    version: str = ""
    #: world position of this result's frame origin (the clamp), m: a crop's stalk is
    #: simulated in its own frame (see stalkdem.crop); world = local + origin
    origin: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(3))
    #: crop time of this result's t = 0, s: crop time = local time + time_origin
    time_origin: float = 0.0
    notes: list = dataclasses.field(default_factory=list)  # what the run changed, why

    # ------------------------------------------------------------------ states
    @functools.cached_property
    def final(self) -> State:
        """The state at the end of the run (the last frame)."""
        return self.frames.state(self.frames.count - 1)

    def state_at(self, i: int) -> State:
        """The full state saved at frame i (a copy): resume the run from it with
        ``stalkdem.simulate(result.scene, state=result.state_at(i), model=result.model)``,
        which retraces the uninterrupted run bit for bit."""
        n = self.frames.count
        k = i + n if i < 0 else i
        if not 0 <= k < n:
            raise IndexError(f"frame {i} is out of range: the run saved {n} frames")
        return self.frames.state(k)

    # ------------------------------------------------------------------ series
    @property
    def steps(self) -> int:
        return int(self.final.acc[L.A_STEPS])

    def _ct(self, col):
        return self.contact[:, :, col]

    @property
    def contact_force(self) -> np.ndarray:
        """(n, blades) z contact force on the stalk, N (spring + damper)."""
        return self._ct(L.CT_FZ)

    @property
    def contact_spring_force(self) -> np.ndarray:
        return self._ct(L.CT_FSPRING)

    @property
    def contact_damper_force(self) -> np.ndarray:
        return self._ct(L.CT_FDAMPER)

    @property
    def contact_axial_force(self) -> np.ndarray:
        """(n, blades) along-axis contact force, N."""
        return self._ct(L.CT_FT)

    @property
    def contact_element(self) -> np.ndarray:
        """(n, blades) element in contact, -1 for none."""
        return self._ct(L.CT_ELEMENT).astype(int)

    @property
    def shaft_torque(self) -> np.ndarray:
        """(n,) torque the drive supplies, summed over blades, N*m."""
        return self._ct(L.CT_TORQUE).sum(axis=1)

    def energy(self, name: str) -> np.ndarray:
        """A recorded energy or work series by name (see :data:`ENERGIES`)."""
        return self.acc[:, ENERGIES[name]]

    @property
    def knife_work(self) -> float:
        """The drive's share of the knife work, integral of torque * omega, J."""
        return float(self.final.acc[L.A_W_DRIVE])

    def energy_balance(self) -> tuple[np.ndarray, float]:
        """(error series in J, max |error| / energy scale) of the stalk's balance."""
        err, scale = balance_terms(self.acc[0], self.acc)
        top = float(np.max(scale))
        return err, float(np.max(np.abs(err)) / top) if top > 0 else 0.0

    def knife_side_balance(self) -> tuple[float, float]:
        """(leftover J, leftover / knife work) of the knife's side of the balance
        (REFERENCE.md case 5): the knives' work minus what the contacts demonstrably did
        with it, the work on the stalk, the contact springs' energy and the contact
        dampers' and sliding force's dissipation; zero for a passive contact law, to the
        integrator's order (negative: the contact law made energy)."""
        a = self.final.acc
        left = float(a[L.A_W_KNIFE] - a[L.A_W_STALK] - a[L.A_W_PENDING]
                     - a[L.A_U_CONTACT] - a[L.A_D_CDAMP] - a[L.A_D_CSLIDE])
        w = float(a[L.A_W_KNIFE])
        return left, left / w if w != 0.0 else 0.0

    # ------------------------------------------------------------------ pieces
    def pieces(self) -> list[Piece]:
        return find_pieces(self.model, self.final)

    @property
    def segments(self) -> list[Piece]:
        """The chopped segments at the end of the run."""
        return [p for p in self.pieces() if not p.attached]

    def nodes(self) -> np.ndarray:
        """Final node positions (E+1, 3)."""
        return node_positions(self.model, self.final)

    # ------------------------------------------------------------------ summary
    def summary(self) -> dict[str, Any]:
        pieces = self.pieces()
        segs = [p for p in pieces if not p.attached]
        stub = [p for p in pieces if p.attached]
        ncut = int(self.final.acc[L.A_NCUTS])
        work = self.knife_work
        duration = float(self.final.acc[L.A_TIME])
        return {
            "complete": self.complete,
            "message": self.message,
            "cuts": ncut,
            "cut_times_s": self.cuts[:, L.CUT_TIME].tolist(),
            "cut_joints": self.cuts[:, L.CUT_JOINT].astype(int).tolist(),
            "cut_heights_m": self.cuts[:, L.CUT_Y].tolist(),
            # the z contact force at each cut and its damper part: with the source's
            # constants the damper alone, 0.5 N*s/m x the relative speed, passes the 10 N
            # cutting force at first contact above 20 m/s (README: the cut-force cliff)
            "cut_forces_N": self.cuts[:, L.CUT_FORCE].tolist(),
            "cut_damper_forces_N": self.cuts[:, L.CUT_DAMPER].tolist(),
            "segments": [p.as_dict() for p in segs],
            "stub_length_m": stub[0].length if stub else 0.0,
            "stalk_length_m": float(self.model.length.sum()),
            "stalk_mass_kg": float(self.model.mass.sum()),
            "peak_contact_force_N": float(self.peak_force.max())
            if self.peak_force.size else 0.0,
            "knife_work_J": work,
            "knife_work_total_J": float(self.final.acc[L.A_W_KNIFE]),
            "stalk_contact_work_J": float(self.final.acc[L.A_W_STALK]),
            # the work the knives did beyond what the contacts stored and dissipated
            # (negative: the stalk got more than the knives supplied): with the seed
            # law, the work of the source's Eq. 1-3 geometry, whose spring is not derived
            # from an energy; with the passive law the integrator's error
            "contact_geometry_work_J": self.knife_side_balance()[0],
            "energy_per_cut_J": work / ncut if ncut else None,
            "mean_power_W": work / duration if duration > 0 else 0.0,
            "energy_balance_rel_error": self.energy_balance()[1],
            "knife_side_balance_rel_error": self.knife_side_balance()[1],
            "steps": self.steps,
            "dt_s": self.dt,
            "simulated_time_s": duration,
            "wall_time_s": self.wall_time,
            "compile_time_s": self.compile_time,
            "elements": self.model.elements,
            "version": self.version,
            "notes": list(self.notes),
            "scene": to_dict(self.scene),
        }

    def __str__(self) -> str:
        s = self.summary()
        lines = [f"stalkdem run: {s['simulated_time_s'] * 1e3:.2f} ms simulated in "
                 f"{s['steps']} steps of {s['dt_s']:.3g} s, {s['wall_time_s']:.2f} s wall"
                 + ("" if s["complete"] else f"  INCOMPLETE: {s['message']}"),
                 f"  cuts {s['cuts']}, segments {len(s['segments'])}, stub "
                 f"{s['stub_length_m'] * 1e3:.1f} mm, peak contact force "
                 f"{s['peak_contact_force_N']:.2f} N",
                 f"  knife work (drive) {s['knife_work_J'] * 1e3:.3f} mJ"
                 + (f", {s['energy_per_cut_J'] * 1e3:.3f} mJ per cut"
                    if s["energy_per_cut_J"] else "")
                 + f", mean power {s['mean_power_W']:.3f} W",
                 f"  energy balance error {s['energy_balance_rel_error']:.2e} (relative)"]
        return "\n".join(lines)

    def handoff_note(self) -> str | None:
        """None when the run has chopped segments to hand on; else one sentence saying
        why it has none (a run with no segment is a valid run)."""
        if self.segments:
            return None
        sc = self.scene
        t = float(self.final.time)
        peak = float(self.peak_force.max()) if self.peak_force.size else 0.0
        ncuts = int(len(self.cuts))
        tail = "" if self.complete else f" (the run stopped early: {self.message})"
        if not sc.rotor.enabled:
            why = "the scene has no rotor (rotor.enabled = false), so nothing cut the stalk"
        elif not sc.cut.enabled:
            why = ("cutting is disabled (cut.enabled = false): the contact forces never "
                   f"break a joint (peak contact force {peak:.4g} N)")
        elif ncuts == 0 and peak == 0.0:
            why = f"no blade touched the stalk in the {t:.6g} s simulated"
        elif ncuts == 0 and peak <= sc.cut.force:
            why = (f"no cut happened: the peak contact force {peak:.4g} N stayed below "
                   f"the cutting force {sc.cut.force:.4g} N")
        elif ncuts == 0:
            why = (f"no cut happened in the {t:.6g} s simulated (peak contact force "
                   f"{peak:.4g} N, cutting force {sc.cut.force:.4g} N)")
        else:
            why = (f"{ncuts} cut(s) happened but every piece is still held by the clamp "
                   f"at t = {t:.6g} s")
        return why + tail


def balance_terms(acc0: np.ndarray, acc: np.ndarray):
    """Energy-balance error (work in minus energy present, J; negative when energy is
    created) and the energy scale it is measured against, for accumulator rows acc
    (one row or many) against the starting row acc0."""
    d = lambda k: acc[..., k] - acc0[k]  # noqa: E731
    # the works at the step's end: the trapezoid's plus what its last half-kick did
    # beyond it (layout.A_W_PENDING; booked by the next step)
    lhs = d(L.A_W_STALK) + d(L.A_W_LOADS) + d(L.A_W_PENDING)
    rhs = d(L.A_KINETIC) + d(L.A_U_BONDS) + d(L.A_U_GRAVITY) + d(L.A_D_DAMPERS) \
        + d(L.A_E_RELEASED)
    scale = np.abs(d(L.A_W_STALK)) + np.abs(d(L.A_W_LOADS)) + acc[..., L.A_KINETIC] \
        + acc[..., L.A_U_BONDS] + np.abs(d(L.A_U_GRAVITY)) + d(L.A_D_DAMPERS) \
        + d(L.A_E_RELEASED) + acc0[L.A_KINETIC] + acc0[L.A_U_BONDS] \
        + np.abs(acc[..., L.A_W_PENDING]) + abs(acc0[L.A_W_PENDING])
    return lhs - rhs, scale


#: recorded energy/work series by name -> accumulator slot
ENERGIES = {"time": L.A_TIME, "knife_work_total": L.A_W_KNIFE,
            "knife_work": L.A_W_DRIVE, "stalk_contact_work": L.A_W_STALK,
            "load_work": L.A_W_LOADS, "damper_dissipation": L.A_D_DAMPERS,
            "released": L.A_E_RELEASED, "contact_damper_dissipation": L.A_D_CDAMP,
            "contact_sliding_dissipation": L.A_D_CSLIDE, "joint_elastic": L.A_U_BONDS,
            "contact_elastic": L.A_U_CONTACT, "gravity_potential": L.A_U_GRAVITY,
            "kinetic": L.A_KINETIC}


def load(path) -> Result:
    """Read a saved result (``result.h5``, or a folder holding it) back into a
    :class:`Result`, through the ``stalkdem.readers`` entry point (the HDF5 reader of
    the exporters package)."""
    eps = {ep.name: ep for ep in entry_points(group="stalkdem.readers")}
    if "hdf5" not in eps:
        raise RuntimeError("no HDF5 reader installed (pip install -e . registers it)")
    return eps["hdf5"].load()(path)
