"""LIGGGHTS 3.8 input: the chopped segments as rigid bodies of Hertz spheres.

``write(result, outdir)`` makes ``outdir/liggghts/`` with

  in.stalkdem      the input script; run it from that folder with
                   ``liggghts -in in.stalkdem -log none``
  data.stalkdem    the spheres (atom_style hybrid granular molecular: one molecule per
                   segment) with their velocities and spins
  bodies.json      what was written, per body and in total (for checks and scripts)

Every segment is one rigid body (``fix rigid molecule``, intra-body pairs excluded);
each sphere starts with v = v_cm + w x (x - x_cm) and omega = w, from which the fix
derives the body's motion; spheres interact by granular Hertz contact with tangential
history; gravity acts as in the stalkdem scene; six granular walls box the region of
the segments (the floor is the soil plane y = 0 unless a segment lies below it). Every
material number is a named ``variable`` at the top of ``in.stalkdem``, of ``index``
style so that ``-var NAME VALUE`` overrides it.

Stream mode (``mode="stream", plane_z=...``): LIGGGHTS' step 0 is the first crossing;
each segment enters at the step nearest its crossing time (its state carried to that
step's time in free flight). All spheres are read at the start; a segment that has not
entered yet is atom type 2: excluded from every pair interaction, from gravity, the
walls, the integrator and the dump, it sits still at its entry position. The script
runs in pieces and at each entry step turns the segment's spheres to type 1, adds them
to the ``active`` group and re-creates the rigid fix (which re-derives every body's
motion from its spheres, so the bodies already moving carry on unchanged).

Limits of LIGGGHTS 3.8 (see HANDOFF.md): no bonded-particle model with bending, so
segments are handed on rigid; pair forces use each sphere's own mass as the effective
mass of a contact (fix rigid does not pass the body mass), so the restitution
coefficient acts per sphere, not per body.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from ._common import ExportError, atomic_dir, prepare_outdir, wrap_os_errors
from .handoff import Handoff, at_end, handoff, propagate

FOLDER = "liggghts"
SCRIPT = "in.stalkdem"
DATA = "data.stalkdem"
DUMP = "dump.stalkdem"
MANIFEST = "bodies.json"

#: assumed contact numbers (stalkdem has no stalk-stalk contact model)
POISSON = 0.3
RESTITUTION = 0.5
FRICTION = 0.5
#: fraction of the Rayleigh time used as the step
RAYLEIGH_SAFETY = 0.2
#: steps run after the last segment has entered
DEFAULT_STEPS = 20000
DUMP_EVERY = 1000
#: wall margin around the segments: max(MARGIN_MIN, MARGIN_FRACTION * largest extent)
MARGIN_MIN = 0.05
MARGIN_FRACTION = 0.1


def _g(x: float) -> str:
    """A float at full precision (round-trips)."""
    return repr(float(x))


def youngs_modulus(result) -> float:
    """E of a solid circular section with the stalk's bending stiffness, Pa."""
    st = result.scene.stalk
    return st.bending_stiffness / (math.pi * st.outer_radius ** 4 / 4.0)


def rayleigh_time(radius: float, density: float, E: float, nu: float) -> float:
    G = E / (2.0 * (1.0 + nu))
    return math.pi * radius * math.sqrt(density / G) / (0.1631 * nu + 0.8766)


def _round_down(x: float) -> float:
    """x rounded down to one significant digit (a readable step)."""
    e = math.floor(math.log10(x))
    return math.floor(x / 10 ** e) * 10 ** e


def sphere_density(body) -> np.ndarray:
    """Density of each sphere that gives it its hand-off mass, kg/m^3."""
    return body.masses / (4.0 / 3.0 * math.pi * body.radii ** 3)


def write(result, outdir, mode: str = "at_end", plane_z: float | None = None,
          dt: float | None = None, nsteps: int = DEFAULT_STEPS) -> Path:
    """Write ``outdir/liggghts/`` (see the module doc); returns that folder."""
    h = handoff(result, mode, plane_z)
    out = prepare_outdir(outdir)
    target = out / FOLDER
    E = youngs_modulus(result)
    dens_min = min(float(sphere_density(b).min()) for b in h.bodies)
    r_min = min(float(b.radii.min()) for b in h.bodies)
    t_r = rayleigh_time(r_min, dens_min, E, POISSON)
    if dt is None:
        dt = _round_down(RAYLEIGH_SAFETY * t_r)
    dt = float(dt)
    if not (dt > 0 and math.isfinite(dt)):
        raise ExportError(f"time step {dt!r} is not a positive number")
    # entry steps; carry each body to its entry step's time
    t0 = h.time
    bodies = []
    for b in h.bodies:
        n = int(round((b.time - t0) / dt))
        tau = t0 + n * dt - b.time
        bodies.append((n, propagate(b, tau, h.gravity) if tau != 0.0 else b))
    bodies.sort(key=lambda nb: (nb[0], nb[1].index))
    # the region the walls box: the segments where they enter and, in stream mode, also
    # where they are at the end of the stalkdem run (where they fly to)
    boxes = [b for _, b in bodies] + (at_end(result).bodies if h.mode == "stream" else [])
    with atomic_dir(target) as tmp, wrap_os_errors(target):
        info = _write_data(tmp / DATA, h, bodies, boxes)
        _write_script(tmp / SCRIPT, result, h, bodies, info, E, dt, t_r, nsteps)
        _write_manifest(tmp / MANIFEST, result, h, bodies, info, E, dt, t_r, nsteps)
    return target


def _walls(boxes):
    lo = np.min([(b.centres - b.radii[:, None]).min(0) for b in boxes], 0)
    hi = np.max([(b.centres + b.radii[:, None]).max(0) for b in boxes], 0)
    margin = max(MARGIN_MIN, MARGIN_FRACTION * float((hi - lo).max()))
    wlo, whi = lo - margin, hi + margin
    if lo[1] >= 0.0:
        wlo[1] = 0.0   # the soil is the floor
    return wlo, whi, margin


def _write_data(path: Path, h: Handoff, bodies, boxes) -> dict:
    wlo, whi, margin = _walls(boxes)
    rmax = max(float(b.radii.max()) for _, b in bodies)
    blo, bhi = wlo - 3 * rmax, whi + 3 * rmax
    natoms = sum(b.spheres for _, b in bodies)
    atoms, vels, ranges = [], [], []
    aid = 1
    for mol, (n, b) in enumerate(bodies, start=1):
        typ = 1 if n == 0 else 2
        v = b.sphere_velocities
        first = aid
        for x, r, m, vi in zip(b.centres, b.radii, b.masses, v):
            rho = m / (4.0 / 3.0 * math.pi * r ** 3)
            atoms.append(f"{aid} {typ} {_g(x[0])} {_g(x[1])} {_g(x[2])} {_g(2 * r)} "
                         f"{_g(rho)} {mol}")
            w = b.angular_velocity
            vels.append(f"{aid} {_g(vi[0])} {_g(vi[1])} {_g(vi[2])} {_g(w[0])} "
                        f"{_g(w[1])} {_g(w[2])}")
            aid += 1
        ranges.append((first, aid - 1))
    # (LIGGGHTS 3.8 takes no comments on section lines; columns: Atoms = id type x y z
    # diameter density mol, Velocities = id vx vy vz omegax omegay omegaz)
    text = [f"stalkdem hand-off: {len(bodies)} segments, {natoms} spheres "
            f"(mode {h.mode}, stalkdem t = {h.time!r} s)", "",
            f"{natoms} atoms", "2 atom types",
            f"{_g(blo[0])} {_g(bhi[0])} xlo xhi", f"{_g(blo[1])} {_g(bhi[1])} ylo yhi",
            f"{_g(blo[2])} {_g(bhi[2])} zlo zhi", "",
            "Atoms", "", *atoms, "", "Velocities", "", *vels, ""]
    path.write_text("\n".join(text))
    return dict(walls_lo=wlo, walls_hi=whi, box_lo=blo, box_hi=bhi, margin=margin,
                ranges=ranges, natoms=natoms, rmax=rmax)


def _write_script(path: Path, result, h: Handoff, bodies, info, E, dt, t_r, nsteps):
    g = np.asarray(h.gravity, float)
    gmag = float(np.linalg.norm(g))
    gdir = g / gmag if gmag > 0 else np.array([0.0, -1.0, 0.0])
    wlo, whi = info["walls_lo"], info["walls_hi"]
    skin = info["rmax"]
    cut = 2 * info["rmax"] + skin
    extent = info["box_hi"] - info["box_lo"]
    # bins: a few per sphere over the box (a box much larger than the spheres, as the
    # segments' flight makes it, would otherwise hold millions of empty bins)
    nbins = max(1000, 8 * info["natoms"])
    binsize = max(cut, float(np.prod(extent) / nbins) ** (1.0 / 3.0))
    fmt = "%d %d %d " + " ".join(["%.17g"] * 11)
    dump_cols = "id type mol mass radius x y z vx vy vz omegax omegay omegaz"
    L = [
        f"# stalkdem hand-off to LIGGGHTS 3.8: {len(bodies)} chopped segments as rigid",
        f"# bodies of {info['natoms']} spheres, mode '{h.mode}'"
        + (f", plane z = {h.plane_z!r} m" if h.plane_z is not None else "") + ".",
        f"# LIGGGHTS step 0 is stalkdem time {h.time!r} s. Written by stalkdem "
        f"{result.version or '?'}.",
        "# Run from this folder:  liggghts -in in.stalkdem -log none",
        "# Every number below is an index variable: override with -var NAME VALUE.",
        "",
        "# ---- contact material of the stalk (and of the walls), SI units",
        f"variable youngsModulus index {_g(E)}   # Pa: EI / (pi r^4 / 4), a solid "
        "section with the stalk's bending stiffness",
        f"variable poissonsRatio index {_g(POISSON)}   # - (assumed)",
        f"variable restitution   index {_g(RESTITUTION)}   # - (assumed; acts per "
        "sphere, see the exporter's notes)",
        f"variable friction      index {_g(FRICTION)}   # - sliding friction "
        "(assumed)",
        "# sphere densities are per sphere in data.stalkdem: chosen so that each body's",
        "# spheres add up to the segment's exact mass (overlaps counted, as fix rigid "
        "does)",
        "",
        "# ---- gravity (stalkdem: -y)",
        f"variable gravity index {_g(gmag)}   # m/s^2",
        f"variable gx index {_g(gdir[0])}",
        f"variable gy index {_g(gdir[1])}",
        f"variable gz index {_g(gdir[2])}",
        "",
        "# ---- walls boxing the segments' region, m (must stay inside the data file's "
        "box:",
        f"#      x {_g(info['box_lo'][0])}..{_g(info['box_hi'][0])}, "
        f"y {_g(info['box_lo'][1])}..{_g(info['box_hi'][1])}, "
        f"z {_g(info['box_lo'][2])}..{_g(info['box_hi'][2])})",
        f"variable xlo index {_g(wlo[0])}",
        f"variable xhi index {_g(whi[0])}",
        f"variable ylo index {_g(wlo[1])}",
        f"variable yhi index {_g(whi[1])}",
        f"variable zlo index {_g(wlo[2])}",
        f"variable zhi index {_g(whi[2])}",
        "",
        "# ---- run",
        f"variable dt index {_g(dt)}   # s: {RAYLEIGH_SAFETY} x Rayleigh time "
        f"{t_r:.3g} s of the lightest sphere, rounded down"
        + (" (the entry steps below were computed for this step)"
           if h.mode == "stream" else ""),
        f"variable nsteps index {int(nsteps)}   # steps after the last segment has "
        "entered",
        f"variable dumpEvery index {DUMP_EVERY}",
        f"variable thermoEvery index {DUMP_EVERY}",
        "",
        "atom_style hybrid granular molecular",
        "atom_modify map array",
        "boundary f f f",
        "newton off",
        "communicate single vel yes",
        "units si",
        "processors 1 1 1",
        f"read_data {DATA}",
        "",
        f"neighbor {_g(skin)} bin",
        f"neigh_modify delay 0 binsize {_g(binsize)} exclude molecule all "
        "exclude type 1 2 exclude type 2 2",
        "",
        "fix m1 all property/global youngsModulus peratomtype ${youngsModulus} "
        "${youngsModulus}",
        "fix m2 all property/global poissonsRatio peratomtype ${poissonsRatio} "
        "${poissonsRatio}",
        "fix m3 all property/global coefficientRestitution peratomtypepair 2 "
        "${restitution} ${restitution} ${restitution} ${restitution}",
        "fix m4 all property/global coefficientFriction peratomtypepair 2 "
        "${friction} ${friction} ${friction} ${friction}",
        "pair_style gran model hertz tangential history",
        "pair_coeff * *",
        "timestep ${dt}",
        "",
        "# type 1: segments in the scene; type 2: segments still to enter (stream)",
        "group active type 1",
        "fix grav active gravity ${gravity} vector ${gx} ${gy} ${gz}",
    ]
    for name, plane, var in (("wxlo", "xplane", "xlo"), ("wxhi", "xplane", "xhi"),
                             ("wylo", "yplane", "ylo"), ("wyhi", "yplane", "yhi"),
                             ("wzlo", "zplane", "zlo"), ("wzhi", "zplane", "zhi")):
        L.append(f"fix {name} active wall/gran model hertz tangential history "
                 f"primitive type 1 {plane} ${{{var}}}")
    L += [
        "fix rig active rigid molecule",
        "",
        "thermo_style custom step atoms ke cpu",
        "thermo ${thermoEvery}",
        "thermo_modify lost error",
        f"dump dmp active custom ${{dumpEvery}} {DUMP} {dump_cols}",
        f'dump_modify dmp format "{fmt}"',
        "",
    ]
    done = 0
    for mol, ((n, b), (a, z)) in enumerate(zip(bodies, info["ranges"]), start=1):
        if n == 0:
            continue
        if n > done:
            L.append(f"run {n - done}")
            done = n
        L += [f"# segment {b.segment} (elements {b.first}..{b.last}) enters at step {n}"
              f" (stalkdem t = {h.time + n * dt!r} s)",
              f"set atom {a}*{z} type 1",
              f"group active id {a}:{z}",
              "unfix rig",
              "fix rig active rigid molecule"]
    L += ["run ${nsteps}", ""]
    path.write_text("\n".join(L))


def _write_manifest(path: Path, result, h: Handoff, bodies, info, E, dt, t_r, nsteps):
    rows = []
    for mol, ((n, b), (a, z)) in enumerate(zip(bodies, info["ranges"]), start=1):
        rows.append({
            "mol": mol, "atoms": [a, z], "spheres": b.spheres, "entry_step": n,
            "segment": b.segment, "first_element": b.first, "last_element": b.last,
            "crossed": b.crossed, "time_s": b.time, "mass_kg": b.mass,
            "length_m": b.length, "com_m": b.com.tolist(),
            "velocity_m_s": b.velocity.tolist(),
            "angular_velocity_rad_s": b.angular_velocity.tolist(),
            "inertia_kg_m2": b.inertia.tolist(),
            "sphere_inertia_kg_m2": b.sphere_inertia.tolist(),
            "quaternion_wxyz": b.quaternion.tolist()})
    M = sum(b.mass for _, b in bodies)
    P = np.sum([b.mass * b.velocity for _, b in bodies], 0)
    doc = {"format": "stalkdem-liggghts-handoff", "mode": h.mode, "plane_z_m": h.plane_z,
           "stalkdem_time_of_step0_s": h.time, "dt_s": dt, "rayleigh_time_s": t_r,
           "nsteps_after_last_entry": int(nsteps), "gravity_m_s2": h.gravity.tolist(),
           "youngs_modulus_Pa": E, "walls_lo_m": info["walls_lo"].tolist(),
           "walls_hi_m": info["walls_hi"].tolist(), "box_lo_m": info["box_lo"].tolist(),
           "box_hi_m": info["box_hi"].tolist(), "spheres": info["natoms"],
           "bodies": rows, "total_mass_kg": M, "total_momentum_kg_m_s": P.tolist(),
           "segments_of_run": h.segments, "missing_segments": h.missing,
           "dump": DUMP, "dump_columns": "id type mol mass radius x y z vx vy vz "
           "omegax omegay omegaz"}
    path.write_text(json.dumps(doc, indent=1))


# ------------------------------------------------------------------ reading back
def read_dump(path) -> dict:
    """{step: {column name: array}} of a LIGGGHTS custom dump, atoms sorted by id."""
    frames = {}
    with open(path) as fh:
        lines = fh.read().split("\n")
    i = 0
    while i < len(lines):
        if lines[i].startswith("ITEM: TIMESTEP"):
            step = int(lines[i + 1])
            n = int(lines[i + 3])
            cols = lines[i + 8].split()[2:]
            rows = np.array([list(map(float, ln.split())) for ln in lines[i + 9:i + 9 + n]]
                            ).reshape(n, len(cols))
            if "id" in cols:
                rows = rows[np.argsort(rows[:, cols.index("id")], kind="stable")]
            frames[step] = {c: rows[:, k] for k, c in enumerate(cols)}
            i += 9 + n
        else:
            i += 1
    return frames
