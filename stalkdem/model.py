"""The model (parameters and topology as plain arrays, built once) and the state.

Two structs, as MuJoCo's static mjModel beside its dynamic mjData: a :class:`Model` is
built once from a scene and never written (its arrays are read-only: the compiled kernel
cannot write into them); a :class:`State` holds everything a step reads that changes.
Both are NamedTuples of arrays, which the numba kernel takes as they are
(``stalkdem.step(model, state, dt)``); a field is added in one place, here.

Discretisation: the stalk of length L is ``elements`` rigid rod elements (cylinders) end
to end, with ``elements + 1`` nodes (spheres) at their ends: node 0 is the clamp in the
soil at the origin, node j (1 <= j < N) the joint between elements j-1 and j, node N the
free tip. Joint j (below element j) carries the bond (see :mod:`stalkdem.bonds`).

Lumping: each element carries its own mass mu*l_e at its centre and the rotational
inertia of a thin uniform rod about its centre, mu*l_e^3/12, about both axes
perpendicular to it (none about its own axis). These are the exact rigid-body
properties of the element, so the chain's mass, centre of mass and inertia are exact at
any resolution; the nodes carry no mass of their own.

Continuum properties -> per-joint constants, so that results converge as ``elements``
grows (l_e element length, l_j = (l_{j-1} + l_j)/2 the joint's share of the stalk):
  bending spring  k_b = EI / l_j, bending damper c_b = C / l_j (C per unit curvature rate);
  the clamp (joint 0): l_0 = l_e/2 ('continuum', error 1/(2 N^2) in the tip deflection)
  or l_0 = reference_element_length ('per_joint', the source's joint constant);
  stretching and shear springs k_n = EA / l_j, k_s = GA / l_j (none with
  joint_model = 'rigid': the joints are then exact constraints).
At l_e = reference_element_length an interior joint has exactly the source's constants.
"""
from __future__ import annotations

import math
import numpy as np

from . import defaults
from . import layout as L
from .geometry import element_ends as _element_ends, node_positions as _node_positions
from .integrator import N_CLASSES, compute_forces, kinetic_energy, start_constraints
from .scene import Scene
from .structs import Model, State
from .units import deg_to_rad, rpm_to_rad_per_s


def series(a: float, b: float) -> float:
    """Two springs (or dampers) in series: 1/(1/a + 1/b); 0 if either is 0."""
    return 0.0 if a == 0.0 or b == 0.0 else a * b / (a + b)


def empty_state(model: Model) -> State:
    """A state of the model's shape, all zeros (every joint intact): the one place a
    state is allocated."""
    n, nb = model.elements, model.blades
    nj = n if model.rigid_joints else 0
    return State(c=np.zeros((n, 3)), t=np.zeros((n, 3)), v=np.zeros((n, 3)),
                 w=np.zeros((n, 3)), intact=np.ones(n, dtype=np.bool_),
                 G=np.zeros((N_CLASSES, n, 6)), U_joint=np.zeros(n),
                 table=np.zeros((nb, L.CT_SIZE)), acc=np.zeros(L.ACC_SIZE),
                 cuts=np.zeros((n, L.CUT_SIZE)), peak=np.zeros(nb),
                 lam=np.zeros((nj, 3)), Dinv=np.zeros((nj, 3, 3)),
                 Lm=np.zeros((nj, 3, 3)), Off=np.zeros((nj, 3, 3)))


def element_lengths(scene: Scene) -> np.ndarray:
    """Uniform elements over the stalk length."""
    n = scene.stalk.elements
    return np.full(n, scene.stalk.length / n)


def _per_joint(name: str, value, n: int) -> np.ndarray:
    a = np.ones(n) if value is None else np.asarray(value, dtype=float)
    if a.shape != (n,) or not np.all(np.isfinite(a)) or np.any(a <= 0.0):
        raise ValueError(f"{name} must be {n} finite positive factors (one per joint), "
                         f"not an array of shape {a.shape}")
    return a


def build_model(scene: Scene, lengths: np.ndarray | None = None,
                bending_scale: np.ndarray | None = None,
                damping_scale: np.ndarray | None = None) -> Model:
    """Turn a validated scene into the model's arrays: optionally with given element
    lengths (which must add up to the stalk length) and per-joint factors on the
    bending springs (``bending_scale``) and bending dampers (``damping_scale``), one per
    joint (the property scatter of a crop)."""
    st, ro, co, cu, sim = (scene.stalk, scene.rotor, scene.contact, scene.cut,
                           scene.simulation)
    length = element_lengths(scene) if lengths is None else np.asarray(lengths, float)
    n = length.shape[0]
    mass = st.mass_per_length * length
    inertia = mass * length ** 2 / 12.0
    share = np.empty(n)
    share[1:] = 0.5 * (length[:-1] + length[1:])
    share[0] = 0.5 * length[0] if st.base_joint == "continuum" \
        else st.reference_element_length
    k_b = st.bending_stiffness / share * _per_joint("bending_scale", bending_scale, n)
    c_b = st.bending_damping / share * _per_joint("damping_scale", damping_scale, n)
    k_n = st.stretch_rigidity / share
    k_s = st.shear_rigidity / share
    if st.base_joint == "per_joint":
        # the source's clamp joint: the same translational spring as any joint
        k_n[0] = st.stretch_rigidity / st.reference_element_length
        k_s[0] = st.shear_rigidity / st.reference_element_length
    rigid = st.joint_model == "rigid"
    if rigid:  # the constraint replaces the stretching and shear springs
        k_n, k_s = np.zeros(n), np.zeros(n)
    rotor = np.zeros(L.ROTOR_SIZE)
    if ro.enabled:
        sign = -1.0 if ro.rotation == "bottom_forward" else 1.0
        rotor[L.R_BLADES] = ro.blades
        rotor[L.R_OMEGA] = sign * rpm_to_rad_per_s(ro.rpm)
        rotor[L.R_PHASE0] = deg_to_rad(ro.phase0)
        rotor[L.R_HUB] = ro.hub_radius
        rotor[L.R_RADIUS] = ro.radius
        rotor[L.R_SHAFT_X] = ro.shaft_x
        rotor[L.R_SHAFT_Y] = ro.shaft_height
        rotor[L.R_SHAFT_Z] = ro.shaft_z0
        rotor[L.R_ADVANCE] = ro.advance_speed
    contact = np.zeros(L.CONTACT_SIZE)
    contact[L.C_SPRING] = series(ro.material_spring, co.stalk_material_spring)
    contact[L.C_DAMPER] = series(ro.material_damper, co.stalk_material_damper)
    contact[L.C_YFRAC] = co.y_fraction
    contact[L.C_XTOL] = co.x_tolerance
    contact[L.C_MAXPEN] = co.max_penetration
    contact[L.C_VSLIDE] = co.sliding_velocity_scale
    contact[L.C_CUT_FORCE] = cu.force
    contact[L.C_CUT_ON] = 1.0 if cu.enabled else 0.0
    contact[L.C_REARM] = cut_rearm_time(rotor[L.R_OMEGA]) if cu.once_per_pass else 0.0
    contact[L.C_LAW] = 1.0 if co.law == "passive" else 0.0
    res = sim.contact_resolution
    contact[L.C_RESOLVE] = (defaults.CONTACT_RESOLUTION if co.law == "passive" else 0.0) \
        if res == "auto" else res
    loads = scene.point_loads
    return Model.make(length=length, mass=mass, inertia=inertia,
                      radius=np.full(n, st.outer_radius), k_n=k_n, k_s=k_s, k_b=k_b,
                      c_b=c_b, base_point=np.zeros(3),
                      base_tangent=np.array([0.0, 1.0, 0.0]),
                      gravity=np.array([0.0, -sim.gravity, 0.0]),
                      global_damping=sim.global_damping,
                      load_elem=[p.node - 1 for p in loads],
                      load_force=[p.force for p in loads], rotor=rotor,
                      contact=contact, rigid_joints=rigid)


def initial_state(scene: Scene, model: Model, time: float = 0.0) -> State:
    """The stalk standing on its clamp, straight up (+y), or as displaced by the scene's
    initial node displacement: each element then points from its displaced lower node to
    its displaced upper node and is laid end to end from the clamp (elements are rigid,
    so joints start closed). Initial node velocities give each element the mean velocity
    of its two nodes and the angular velocity t x (v_{j+1} - v_j) / l_e. The state's
    clock starts at ``time`` (s). Forces and energies are evaluated; with rigid joints
    the velocities are projected onto the constraints once, here."""
    n = model.elements
    nodes = np.zeros((n + 1, 3))
    nodes[1:, 1] = np.cumsum(model.length)
    if scene.initial_displacement is not None:
        nodes = nodes + np.asarray(scene.initial_displacement, float)
    d = np.diff(nodes, axis=0)
    dn = np.linalg.norm(d, axis=1)
    if np.any(dn == 0.0):
        raise ValueError("initial_displacement makes an element of zero length")
    state = empty_state(model)
    state.t[:] = d / dn[:, None]
    ends = np.zeros((n + 1, 3))
    ends[1:] = np.cumsum(state.t * model.length[:, None], axis=0)
    state.c[:] = model.base_point + 0.5 * (ends[:-1] + ends[1:])
    if scene.initial_velocity is not None:
        nv = np.asarray(scene.initial_velocity, float)
        state.v[:] = 0.5 * (nv[:-1] + nv[1:])
        state.w[:] = np.cross(state.t, np.diff(nv, axis=0)) / model.length[:, None]
    state.intact[list(scene.broken_joints)] = False
    state.acc[L.A_TIME] = time
    if model.rigid_joints:   # factor K at the axes; velocities onto the constraints
        start_constraints(model, state)
    refresh_forces(model, state)
    return state


def cut_rearm_time(omega: float) -> float:
    """How long a blade waits after its cut before it may cut again when it cuts once
    per pass: half a revolution, pi/|omega| (s); a blade that does not turn passes once
    (infinite)."""
    omega = abs(float(omega))
    return math.pi / omega if omega != 0.0 else math.inf   # (inf on overflow too)


def refresh_forces(model: Model, state: State) -> None:
    """Evaluate forces and energies of the state as it is (at the start of a run): any
    blade penetration up to the model's max_penetration counts as a contact (there is
    no step yet to derive an onset depth from)."""
    compute_forces(model, state, model.contact[L.C_MAXPEN])
    state.acc[L.A_KINETIC] = kinetic_energy(model.mass, model.inertia, state.v, state.w)


def node_positions(model: Model, state: State) -> np.ndarray:
    """Node positions (E+1, 3): the clamp, each joint (mid-gap of its two element
    ends), and the tip (:func:`stalkdem.geometry.node_positions`)."""
    return _node_positions(model.length, state.c, state.t)


def element_ends(model: Model, state: State):
    """Lower (P1) and upper (P2) end of every element, (E, 3) each."""
    return _element_ends(model.length, state.c, state.t)
