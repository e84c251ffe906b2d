"""The scene: what is simulated, validated, in SI units.

A scene is plain sections (:class:`Stalk`, :class:`Rotor`, :class:`Contact`,
:class:`Cut`, :class:`Simulation`, and :class:`Crop`, whose meaning beyond its keys
lives in :mod:`stalkdem.crop`) plus optional API-only extras (point loads, initial
displacement and velocity fields). It owns the scene file format (TOML): every key, its
unit, its meaning, its allowed range, the commented template printed by ``stalkdem
scene`` and the loader that refuses bad input with :class:`SceneError`.

Degrees appear only in the file (``phase0``); they are converted once by
:func:`stalkdem.units.deg_to_rad` when the model is built.
"""
from __future__ import annotations

import codecs
import dataclasses
import datetime as _dt
import difflib
import json
import math
import numbers
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from . import defaults, source


#: longest value text a message shows (longer ones are cut, their length given)
MAX_SHOWN_CHARS = 60
#: largest scene file read (a scene is a few kB; anything this big is not one)
MAX_SCENE_BYTES = 1 << 20


class SceneError(ValueError):
    """A scene key that is unknown, of the wrong type or out of range, or a scene file
    that cannot be read (not text, not UTF-8, not valid TOML). ``key`` names the key
    (or the file), ``value`` is the value given, ``allowed`` what is allowed."""

    def __init__(self, key: str, value: Any, allowed: str, message: str | None = None):
        self.key, self.value, self.allowed = key, value, allowed
        super().__init__(message or f"scene key '{key}' = {shown(value)} is not allowed: "
                         f"{allowed}")


def _toml_text(v) -> str:
    """A value as it would be written in TOML (true, "text", nan, [1, 2], ...)."""
    if isinstance(v, (bool, np.bool_)):
        return "true" if v else "false"
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)   # a TOML basic string
    if isinstance(v, numbers.Integral):
        return str(int(v))
    if isinstance(v, numbers.Real):
        x = float(v)
        if math.isnan(x):
            return "nan"
        if math.isinf(x):
            return "inf" if x > 0 else "-inf"
        return repr(x)   # the shortest round-trip form, valid TOML
    if isinstance(v, (_dt.datetime, _dt.date, _dt.time)):
        return v.isoformat()
    if isinstance(v, np.ndarray):
        return f"(an array of shape {v.shape})"
    if isinstance(v, (list, tuple)):
        parts, size = [], 0
        for x in v:   # stop early: a huge array is cut anyway
            parts.append(_toml_text(x))
            size += len(parts[-1]) + 2
            if size > MAX_SHOWN_CHARS:
                parts.append("...")
                break
        return "[" + ", ".join(parts) + "]"
    if isinstance(v, dict):
        inner = ", ".join(f"{k} = {_toml_text(x)}" for k, x in list(v.items())[:8])
        return "{ " + inner + (", ..." if len(v) > 8 else "") + " }"
    return repr(v)


def shown(v) -> str:
    """A value for a message: in TOML form, cut to :data:`MAX_SHOWN_CHARS` characters
    (saying how long it was)."""
    text = _toml_text(v)
    if len(text) > MAX_SHOWN_CHARS:
        text = f"{text[:MAX_SHOWN_CHARS - 3]}... ({len(text)} characters)"
    return text


def _key(default, unit: str, doc: str, lo=None, hi=None, lo_open=False, choices=None,
         kind=None, lo_why=""):
    """A scene field with its unit, meaning and allowed range (used by the validator and
    by the template). ``lo_why``: why values below ``lo`` cannot work (said when one is
    refused)."""
    return field(default=default, metadata=dict(unit=unit, doc=doc, lo=lo, hi=hi,
                                                lo_open=lo_open, choices=choices,
                                                kind=kind, lo_why=lo_why))


class _Section:
    """Base of the scene's sections: slotted, so that a misspelt key
    (``scene.stalk.lenght = 0.5``) is refused instead of silently ignored."""
    __slots__ = ()

    def __setattr__(self, name, value):
        try:
            object.__setattr__(self, name, value)
        except AttributeError:
            names = [f.name for f in dataclasses.fields(self)]
            near = difflib.get_close_matches(name, names, n=1)
            hint = f"; did you mean '{near[0]}'?" if near else ""
            raise AttributeError(f"{type(self).__name__} has no key '{name}' (its keys: "
                                 f"{', '.join(names)}){hint}") from None


@dataclass(slots=True)
class Stalk(_Section):
    length: float = _key(defaults.STALK_LENGTH, "m", "stalk length, base (y = 0) to tip",
                         lo=1e-3, hi=10.0, lo_why="a shorter stalk's elements would need "
                         "steps too short for any run")
    elements: int = _key(defaults.STALK_ELEMENTS, "-", "number of rigid rod elements",
                         lo=1, hi=100000)
    outer_radius: float = _key(defaults.STALK_OUTER_RADIUS, "m",
                               "outer radius of the stalk (sphere/cylinder radius)",
                               lo=1e-4, hi=0.1, lo_why="the hand-off fills every element "
                               "with spheres of this radius; a thinner stalk would need "
                               "more spheres than the flow codes can take")
    mass_per_length: float = _key(source.MASS_PER_LENGTH, "kg/m",
                                  "mass per length (source: 0.014 g/cm)",
                                  lo=1e-6, hi=100.0, lo_why="a lighter stalk's elements "
                                  "would need steps too short for any run")
    bending_stiffness: float = _key(defaults.BENDING_STIFFNESS, "N*m^2",
                                    "bending stiffness EI (source joint spring 1.57e-3 "
                                    "N*m/deg times reference_element_length)",
                                    lo=0.0, lo_open=True, hi=1e6)
    bending_damping: float = _key(defaults.BENDING_DAMPING, "N*m^2*s",
                                  "bending damping per unit curvature rate (source joint "
                                  "damper 20.96e-8 N*m/(deg/s) times "
                                  "reference_element_length)", lo=0.0, hi=1e3)
    stretch_rigidity: float = _key(defaults.STRETCH_RIGIDITY, "N",
                                   "axial rigidity of a joint; its spring is this / "
                                   "element length (source: 1e5 N/m at the reference "
                                   "length)", lo=0.0, lo_open=True, hi=1e12)
    shear_rigidity: float = _key(defaults.SHEAR_RIGIDITY, "N",
                                 "shear rigidity of a joint; its spring is this / element "
                                 "length (source: 1e5 N/m at the reference length)",
                                 lo=0.0, lo_open=True, hi=1e12)
    reference_element_length: float = _key(defaults.REFERENCE_ELEMENT_LENGTH, "m",
                                           "element length at which the continuum "
                                           "properties equal the source's per-joint "
                                           "constants", lo=1e-4, hi=10.0,
                                           lo_why="it divides the clamp's springs with "
                                           "base_joint = 'per_joint'")
    joint_model: str = _key("spring", "-",
                            "'spring': the joints' stretching and shear springs as "
                            "given; 'rigid': the joints as exact constraints (ball "
                            "joints, RATTLE), for stiff stalks without tiny steps",
                            choices=("spring", "rigid"))
    base_joint: str = _key("continuum", "-",
                           "bending spring of the clamp: 'continuum' = EI/(l_0/2) (the "
                           "clamp's half element, converges as 1/N^2), 'per_joint' = "
                           "EI/reference_element_length like every other joint (source)",
                           choices=("continuum", "per_joint"))


@dataclass(slots=True)
class Rotor(_Section):
    enabled: bool = _key(True, "-", "false: a scene with no rotor (bending tests)")
    blades: int = _key(source.BLADES, "-", "blades on the shaft, at equal angles",
                       lo=1, hi=64)
    rpm: float = _key(source.ROTOR_RPM, "1/min", "shaft speed", lo=0.0, hi=1e6)
    advance_speed: float = _key(source.ADVANCE_SPEED, "m/s",
                                "speed of the shaft in +z (driving speed)",
                                lo=-1e3, hi=1e3)
    radius: float = _key(defaults.ROTOR_RADIUS, "m", "radius of the blade tips",
                         lo=0.0, lo_open=True, hi=10.0)
    hub_radius: float = _key(defaults.ROTOR_HUB_RADIUS, "m",
                             "radius where each blade's cutting edge begins (0 <= hub "
                             "<= radius; hub = radius is the source's one knife point)",
                             lo=0.0, hi=10.0)
    shaft_height: float = _key(defaults.ROTOR_SHAFT_HEIGHT, "m", "shaft y", lo=-10.0,
                               hi=10.0)
    shaft_x: float = _key(0.0, "m", "x of the blades' plane (the stalk stands at x = 0)",
                          lo=-10.0, hi=10.0)
    shaft_z0: float = _key(defaults.ROTOR_SHAFT_Z0, "m", "shaft z at t = 0 (the stalk "
                           "stands at z = 0)", lo=-100.0, hi=100.0)
    phase0: float = _key(defaults.ROTOR_PHASE0_DEG, "deg",
                         "angle of blade 0 at t = 0 about +x, from pointing down (-y)",
                         lo=-360.0, hi=360.0)
    rotation: str = _key("bottom_forward", "-",
                         "'bottom_forward': the lowest blade moves in +z (the advance "
                         "direction); 'bottom_backward': the reverse",
                         choices=("bottom_forward", "bottom_backward"))
    material_spring: float = _key(source.MATERIAL_SPRING, "N/m",
                                  "knife material spring (source, assumed)", lo=0.0,
                                  lo_open=True, hi=1e12)
    material_damper: float = _key(source.MATERIAL_DAMPER, "N*s/m",
                                  "knife material damper (source, assumed)", lo=0.0,
                                  hi=1e9)


@dataclass(slots=True)
class Contact(_Section):
    law: str = _key("passive", "-",
                    "'passive': the force is the gradient of the penetration potential "
                    "c f^2/2 of the crossing edge and stalk, from both sides (the "
                    "default); 'seed': the source's Eq. 2 exactly as written "
                    "(F_z = c dz + k dv_z at the deepest edge point, one side)",
                    choices=("passive", "seed"))
    stalk_material_spring: float = _key(source.MATERIAL_SPRING, "N/m",
                                        "stalk material spring (source, assumed)",
                                        lo=0.0, lo_open=True, hi=1e12)
    stalk_material_damper: float = _key(source.MATERIAL_DAMPER, "N*s/m",
                                        "stalk material damper (source, assumed)",
                                        lo=0.0, hi=1e9)
    y_fraction: float = _key(source.Y_FRACTION, "-",
                             "along-axis force as a fraction of the z force", lo=0.0,
                             hi=10.0)
    x_tolerance: float = _key(defaults.CONTACT_X_TOLERANCE, "m",
                              "epsilon of condition 1, |x_M - x_stalk| <= epsilon",
                              lo=0.0, hi=1.0)
    max_penetration: float = _key(defaults.CONTACT_MAX_PENETRATION, "m",
                                  "deepest z penetration still taken as contact (seed "
                                  "law; the passive law keeps a contact at any depth, and "
                                  "starts one no deeper than this)",
                                  lo=0.0, lo_open=True, hi=10.0)
    sliding_velocity_scale: float = _key(defaults.SLIDING_VELOCITY_SCALE, "m/s",
                                         "smoothing of the sliding direction's sign",
                                         lo=0.0, lo_open=True, hi=1e3)


@dataclass(slots=True)
class Cut(_Section):
    enabled: bool = _key(True, "-", "false: contact forces never break a joint")
    force: float = _key(source.CUTTING_FORCE, "N",
                        "contact force above which the joint below the contact breaks",
                        lo=0.0, hi=1e9)
    once_per_pass: bool = _key(True, "-",
                               "true: a blade cuts once per pass (again only half a "
                               "revolution after its cut); false: at every contact above "
                               "the force, also the pieces it has just cut free")


@dataclass(slots=True)
class Simulation(_Section):
    duration: float = _key(defaults.DURATION, "s", "simulated time", lo=0.0,
                           lo_open=True, hi=1e4)
    dt: Any = _key("auto", "s", "time step; 'auto' = the stability bound times "
                   "step_safety", lo=1e-15, hi=1.0, kind="auto_or_float",
                   lo_why="a shorter step cannot finish a run")
    allow_unstable: bool = _key(False, "-", "true: accept a dt above the stability bound "
                                "(with a warning) instead of refusing it")
    energy_tolerance: float = _key(defaults.ENERGY_RISE_TOLERANCE, "-",
                                   "stop the run when the energy exceeds the work put in "
                                   "by more than this fraction of the energy scale",
                                   lo=0.0, lo_open=True, hi=1e6)
    contact_resolution: Any = _key("auto", "-",
                                   "while a blade is near the stalk the run steps so that "
                                   "the blade moves at most this fraction of the stalk's "
                                   "radius per step (0: no contact step); 'auto' = "
                                   f"{defaults.CONTACT_RESOLUTION} with the passive "
                                   "contact law, 0 with the seed law (the source's run)",
                                   lo=0.0, hi=10.0, kind="auto_or_float")
    step_safety: float = _key(defaults.STEP_SAFETY, "-",
                              "fraction of the stability bound used by dt = 'auto'",
                              lo=1e-3, hi=1.0, lo_why="a smaller fraction makes steps too "
                              "short to finish a run; give a short simulation.dt instead")
    record_interval: float = _key(defaults.RECORD_INTERVAL, "s",
                                  "interval of the recorded time series (at least one "
                                  "step)", lo=0.0, lo_open=True, hi=1e4)
    frame_interval: float = _key(defaults.FRAME_INTERVAL, "s",
                                 "interval of the saved full states", lo=0.0,
                                 lo_open=True, hi=1e4)
    gravity: float = _key(defaults.GRAVITY, "m/s^2", "gravity in -y (0 = off)",
                          lo=0.0, hi=1e3)
    global_damping: float = _key(defaults.GLOBAL_DAMPING, "1/s",
                                 "mass-proportional damping rate (dynamic relaxation)",
                                 lo=0.0, hi=1e9)


@dataclass(slots=True)
class Crop(_Section):
    """A strip of crop: ``stalks`` independent stalks (stalks do not touch each other)
    with scattered properties, struck by a rotor of ``knife_rows`` knife rows along the
    shaft, each row the [rotor] section's knife row. With ``stalks = 1`` the scene is the
    single stalk of the other sections and every other key here is unused. Per-stalk
    properties scatter about the [stalk] section's values (their means) and per-joint
    bending stiffness and damping about the model's joint constants, each lognormal with
    the given mean and coefficient of variation (see :mod:`stalkdem.crop`). A crop runs
    with :func:`stalkdem.crop.run_crop` (and ``stalkdem run``); :func:`stalkdem.simulate`
    always runs the single stalk of the other sections."""
    stalks: int = _key(1, "-", "number of stalks; 1 = the single stalk of the other "
                       "sections (every other [crop] key unused), more = a crop",
                       lo=1, hi=10_000_000)
    layout: str = _key(defaults.CROP_LAYOUT, "-",
                       "'regular': drill rows along z across the width, evenly spaced; "
                       "'random': uniform positions over the strip (seeded)",
                       choices=("regular", "random"))
    width: float = _key(defaults.CROP_WIDTH, "m", "width of the strip along the shaft "
                        "(x), centred on x = 0", lo=0.0, lo_open=True, hi=1e3)
    length: Any = _key("auto", "m", "length of the strip along the travel (z, from z = "
                       "0); 'auto' = stalks / (density * width)", lo=0.0, lo_open=True,
                       hi=1e5, kind="auto_or_float")
    density: Any = _key(defaults.CROP_DENSITY, "1/m^2",
                        "stalks per square metre (wheat: 400-600); 'auto' = stalks / "
                        "(width * length); set one of length and density to 'auto'",
                        lo=0.0, lo_open=True, hi=1e7, kind="auto_or_float")
    length_cov: float = _key(0.0, "-", "coefficient of variation of the stalk length "
                             "about stalk.length (lognormal; the source gives none)",
                             lo=0.0, hi=10.0)
    outer_radius_cov: float = _key(0.0, "-", "coefficient of variation of the outer "
                                   "radius about stalk.outer_radius (lognormal; the "
                                   "source gives none)", lo=0.0, hi=10.0)
    mass_per_length_cov: float = _key(0.0, "-", "coefficient of variation of the mass "
                                      "per length about stalk.mass_per_length "
                                      "(lognormal; the source gives none)", lo=0.0,
                                      hi=10.0)
    bending_stiffness_cov: float = _key(source.JOINT_ANGULAR_SPRING_COV, "-",
                                        "coefficient of variation of each joint's "
                                        "bending spring (lognormal; source: 41 %)",
                                        lo=0.0, hi=10.0)
    bending_damping_cov: float = _key(source.JOINT_ANGULAR_DAMPER_COV, "-",
                                      "coefficient of variation of each joint's bending "
                                      "damper (lognormal; source: 21 %)", lo=0.0,
                                      hi=10.0)
    joint_correlation: float = _key(0.0, "-", "correlation of the log of a joint "
                                    "property between the joints of one stalk (0 = "
                                    "independent joints, 1 = one factor per stalk); "
                                    "stalks are always independent", lo=0.0, hi=1.0)
    seed: int = _key(0, "-", "seed of every random draw (positions, properties)",
                     lo=0, hi=2 ** 63 - 1)
    knife_rows: int = _key(1, "-", "knife rows along the shaft, each the [rotor] "
                           "section's row of `blades` knives; the row whose band holds "
                           "a stalk's x strikes it", lo=1, hi=10000)
    knife_row_spacing: Any = _key("auto", "m", "distance between neighbouring knife "
                                  "rows (each row strikes a band this wide, the rows "
                                  "centred on rotor.shaft_x); 'auto' = width / "
                                  "knife_rows", lo=0.0, lo_open=True, hi=1e3,
                                  kind="auto_or_float")
    knife_row_phase: Any = _key("auto", "deg", "angle by which each knife row is turned "
                                "from its neighbour (a helical rotor); 'auto' = 360 / "
                                "(blades * knife_rows), the passes evenly spread",
                                lo=-360.0, hi=360.0, kind="auto_or_float")
    power_interval: float = _key(defaults.CROP_POWER_INTERVAL, "s",
                                 "the rotor power is averaged over this interval (and "
                                 "each stalk recorded at it)", lo=0.0, lo_open=True,
                                 hi=1.0)


@dataclass(slots=True)
class PointLoad(_Section):
    """A constant force (N, 3-vector) on stalk node ``node`` (1..elements; node 0 is the
    clamped base). Node j is the top end of element j-1."""
    node: int
    force: tuple


@dataclass(slots=True)
class Scene(_Section):
    stalk: Stalk = field(default_factory=Stalk)
    rotor: Rotor = field(default_factory=Rotor)
    contact: Contact = field(default_factory=Contact)
    cut: Cut = field(default_factory=Cut)
    simulation: Simulation = field(default_factory=Simulation)
    crop: Crop = field(default_factory=Crop)
    #: API only: constant point loads on nodes.
    point_loads: list = field(default_factory=list)
    #: API only: initial node displacements, shape (elements + 1, 3), m; row 0 must be 0.
    initial_displacement: Any = None
    #: API only: initial node velocities, shape (elements + 1, 3), m/s; row 0 must be 0.
    initial_velocity: Any = None
    #: API only: joints broken from the start (joint j is below element j; 0 = clamp).
    broken_joints: list = field(default_factory=list)

    def validated(self) -> "Scene":
        """Check every key; raise :class:`SceneError` naming the first bad one."""
        validate(self)
        return self


SECTIONS = {"stalk": Stalk, "rotor": Rotor, "contact": Contact, "cut": Cut,
            "simulation": Simulation, "crop": Crop}


def _num(x) -> str:
    """A range limit, short (0, 10, 1e-15, 1e+12)."""
    return str(x) if isinstance(x, int) else f"{x:g}"


def _allowed(md, what: str) -> str:
    """'a number in (0, 10] m', 'a dimensionless number in [0, 1]', 'an integer in
    [1, 100000]'; ``what``: 'number', 'finite number' or 'integer'."""
    unit = md["unit"]
    article = "an" if what[0] in "aeiou" else "a"
    text = f"{article} {what}" if unit != "-" or what == "integer" else \
        f"a {what.replace('number', 'dimensionless number')}"
    lo, hi = md["lo"], md["hi"]
    if lo is not None or hi is not None:
        left = "(" if md["lo_open"] else "["
        lo_text = _num(lo) if lo is not None else "-inf"
        hi_text = _num(hi) if hi is not None else "inf"
        text += f" in {left}{lo_text}, {hi_text}]"
    if unit != "-":
        text += f" {unit}"
    return text


def _is_number(value) -> bool:
    """A real number (Python or NumPy), not a bool."""
    return isinstance(value, numbers.Real) and not isinstance(value, (bool, np.bool_))


def _check_value(name: str, f: dataclasses.Field, value):
    md = f.metadata
    what = "number"
    if md["kind"] == "auto_or_float":
        if isinstance(value, str) and value == "auto":
            return value
        if not _is_number(value):
            raise SceneError(name, value, "'auto' or " + _allowed(md, "number"))
        value = float(value)
        if not math.isfinite(value):
            raise SceneError(name, value, "'auto' or " + _allowed(md, "finite number"))
    elif f.type in ("bool", bool):
        if not isinstance(value, (bool, np.bool_)):
            raise SceneError(name, value, "true or false")
        return bool(value)
    elif f.type in ("int", int):
        what = "integer"
        if not isinstance(value, numbers.Integral) or isinstance(value, (bool, np.bool_)):
            raise SceneError(name, value, _allowed(md, what))
        value = int(value)
    elif f.type in ("float", float):
        if not _is_number(value):
            raise SceneError(name, value, _allowed(md, what))
        value = float(value)
        if not math.isfinite(value):
            raise SceneError(name, value, _allowed(md, "finite number"))
    elif f.type in ("str", str):
        if not isinstance(value, str) or value not in md["choices"]:
            raise SceneError(name, value, "one of " + ", ".join(
                _toml_text(c) for c in md["choices"]))
        return value
    lo, hi = md["lo"], md["hi"]
    below = lo is not None and (value < lo or (md["lo_open"] and value == lo))
    if below or hi is not None and value > hi:
        allowed = _allowed(md, what)
        if md["kind"] == "auto_or_float":
            allowed = "'auto' or " + allowed
        if below and md["lo_why"] and value > 0:
            allowed += f" ({md['lo_why']})"
        raise SceneError(name, value, allowed)
    return value


def validate(scene: Scene) -> None:
    """Check types and ranges of every section key and the cross-key rules."""
    for sec_name, cls in SECTIONS.items():
        sec = getattr(scene, sec_name)
        if not isinstance(sec, cls):
            raise SceneError(sec_name, sec, f"a {cls.__name__} section")
        for f in dataclasses.fields(cls):
            setattr(sec, f.name, _check_value(f"{sec_name}.{f.name}", f,
                                              getattr(sec, f.name)))
    r = scene.rotor
    if r.hub_radius > r.radius:
        raise SceneError("rotor.hub_radius", r.hub_radius,
                         f"a value in [0, rotor.radius = {r.radius}] m")
    if scene.crop.stalks > 1:
        from .crop import validate_crop   # the crop's cross-key rules live with it
        validate_crop(scene)
    n = scene.stalk.elements
    for name in ("point_loads", "broken_joints"):
        if not isinstance(getattr(scene, name), (list, tuple)):
            raise SceneError(name, getattr(scene, name), "a list")
    for i, load in enumerate(scene.point_loads):
        if not isinstance(load, PointLoad):
            raise SceneError(f"point_loads[{i}]", load, "a PointLoad")
        if not isinstance(load.node, numbers.Integral) or \
                isinstance(load.node, (bool, np.bool_)) or not 1 <= load.node <= n:
            raise SceneError(f"point_loads[{i}].node", load.node,
                             f"an integer in [1, {n}] (node 0 is the clamped base)")
        try:
            f = np.asarray(load.force, dtype=float)
        except (TypeError, ValueError):
            f = np.full(1, np.nan)
        if f.shape != (3,) or not np.all(np.isfinite(f)):
            raise SceneError(f"point_loads[{i}].force", load.force,
                             "three finite numbers in N")
    for i, j in enumerate(scene.broken_joints):
        if not isinstance(j, numbers.Integral) or isinstance(j, (bool, np.bool_)) or \
                not 0 <= j < n:
            raise SceneError(f"broken_joints[{i}]", j, f"an integer in [0, {n - 1}]")
    for name in ("initial_displacement", "initial_velocity"):
        a = getattr(scene, name)
        if a is None:
            continue
        try:
            a = np.asarray(a, dtype=float)
        except (TypeError, ValueError):
            raise SceneError(name, a, f"a finite array of shape ({n + 1}, 3)") from None
        if a.shape != (n + 1, 3) or not np.all(np.isfinite(a)):
            raise SceneError(name, f"array of shape {a.shape}",
                             f"a finite array of shape ({n + 1}, 3)")
        if np.any(a[0] != 0.0):
            raise SceneError(f"{name}[0]", a[0].tolist(),
                             "zero (node 0 is clamped to the soil)")


def from_dict(data: dict) -> Scene:
    """Build and validate a scene from a parsed TOML document."""
    kwargs = {}
    for sec_name, value in data.items():
        if sec_name not in SECTIONS:
            raise SceneError(sec_name, value, "a section among " + ", ".join(
                f"[{s}]" for s in SECTIONS))
        if isinstance(value, list):
            raise SceneError(sec_name, value, f"one [{sec_name}] table, not an array of "
                             f"tables [[{sec_name}]]")
        if not isinstance(value, dict):
            raise SceneError(sec_name, value, f"a [{sec_name}] table")
        cls = SECTIONS[sec_name]
        names = {f.name for f in dataclasses.fields(cls)}
        for k in value:
            if k not in names:
                near = difflib.get_close_matches(k, sorted(names), n=1)
                raise SceneError(f"{sec_name}.{k}", value[k],
                                 f"a key of [{sec_name}]: " + ", ".join(sorted(names))
                                 + (f" (did you mean '{near[0]}'?)" if near else ""))
        kwargs[sec_name] = cls(**value)
    return Scene(**kwargs).validated()


def _line_col(text: str, index: int) -> tuple[int, int]:
    """1-based line and column of character (or byte) ``index`` of ``text``."""
    nl = b"\n" if isinstance(text, bytes) else "\n"
    line = text.count(nl, 0, index) + 1
    return line, index - (text.rfind(nl, 0, index) + 1) + 1


def _decode(path: Path, data: bytes) -> str:
    """The file's text; SceneError for a binary file or one that is not UTF-8."""
    if data.startswith(codecs.BOM_UTF8):    # as some editors save UTF-8
        data = data[len(codecs.BOM_UTF8):]
    nul = data.find(b"\0")
    if nul >= 0:
        line, col = _line_col(data, nul)
        raise SceneError(str(path), "(file)", "a UTF-8 TOML text file", message=(
            f"{path} is not a text file (a NUL byte at line {line}, column {col}): a "
            "scene is a UTF-8 TOML text file"))
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line, col = _line_col(data, exc.start)
        raise SceneError(str(path), "(file)", "a UTF-8 TOML text file", message=(
            f"{path} is not UTF-8 text: byte 0x{data[exc.start]:02x} at line {line}, "
            f"column {col} cannot be decoded (save the file as UTF-8)")) from None


_TOML_WHERE = re.compile(r"^(?P<reason>.*?) \((?:at line (?P<line>\d+), column "
                         r"(?P<col>\d+)|at end of document)\)$", re.S)
_TOML_HEADER = re.compile(r"^\s*(\[\[?)\s*([^\]]+?)\s*\]\]?\s*(#.*)?$")
_TOML_KEY = re.compile(r"^\s*([^=#\[\s][^=#]*?)\s*=")


def _toml_name(raw: str) -> str:
    """A (dotted, maybe quoted) TOML key as the dotted name a scene key is."""
    return ".".join(part.strip().strip("\"'") for part in raw.split("."))


def _toml_context(text: str, line: int):
    """(full key, header kind) at 1-based ``line``: the key (with its table) or the
    table a header there declares ('[' or '[['), as far as a line tells."""
    lines = text.splitlines()
    if not 1 <= line <= len(lines):
        return None, None
    here = lines[line - 1]
    m = _TOML_HEADER.match(here)
    if m:
        return _toml_name(m.group(2)), m.group(1)
    m = _TOML_KEY.match(here)
    if not m:
        return None, None
    table = ""
    for prev in reversed(lines[:line - 1]):
        h = _TOML_HEADER.match(prev)
        if h:
            table = _toml_name(h.group(2))
            break
    key = _toml_name(m.group(1))
    return (f"{table}.{key}" if table else key), None


def _parse(path: Path, text: str) -> dict:
    """The TOML document; SceneError 'not valid TOML: line L, column C: ...' naming the
    key where a line tells it (a key given twice, a table declared twice)."""
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        m = _TOML_WHERE.match(str(exc))
        reason = m.group("reason") if m else str(exc)
        line = int(m.group("line")) if m and m.group("line") else None
        where = f"line {line}, column {m.group('col')}" if line else \
            "at the end of the file"
        key, header = _toml_context(text, line) if line else (None, None)
        detail = reason[:1].lower() + reason[1:]
        if reason.startswith("Cannot overwrite a value") and header == "[[":
            detail = (f"[[{key}]] makes an array of tables; [{key}] is one table "
                      "(declared once)")
        elif reason.startswith("Cannot overwrite a value") and key:
            detail = f"key '{key}' is given twice (or clashes with an earlier key)"
        elif reason.startswith("Cannot declare") and key:
            detail = f"table [{key}] is declared twice"
        elif key:
            detail += f" (key '{key}')" if header is None else f" (table [{key}])"
        raise SceneError(key or str(path), "(file)", "valid TOML", message=(
            f"{path} is not valid TOML: {where}: {detail}")) from None


def load_scene(path) -> Scene:
    """Read a TOML scene file. A file that cannot be read, is not UTF-8 text or not
    valid TOML is a :class:`SceneError` too."""
    path = Path(path)
    try:
        with open(path, "rb") as fh:
            data = fh.read(MAX_SCENE_BYTES + 1)
    except OSError as exc:
        raise SceneError(str(path), "(file)", "a readable file", message=(
            f"cannot read scene file {path}: {exc.strerror or exc}")) from None
    if len(data) > MAX_SCENE_BYTES:
        raise SceneError(str(path), "(file)", "a scene file", message=(
            f"{path} is larger than {MAX_SCENE_BYTES} bytes: not a scene file"))
    return from_dict(_parse(path, _decode(path, data)))


def to_toml(scene: Scene | None = None) -> str:
    """The scene as a TOML file with every key commented (unit and meaning)."""
    scene = scene or Scene()
    lines = ["# stalkdem scene. Units are SI unless a comment says otherwise.",
             "# `stalkdem run THIS_FILE -o OUTDIR` runs it.", ""]
    for sec_name, cls in SECTIONS.items():
        lines.append(f"[{sec_name}]")
        sec = getattr(scene, sec_name)
        for f in dataclasses.fields(cls):
            md = f.metadata
            lines.append(f"# {md['doc']} [{md['unit']}]")
            lines.append(f"{f.name} = {_toml_text(getattr(sec, f.name))}")
        lines.append("")
    return "\n".join(lines)


def to_dict(scene: Scene) -> dict:
    """The file sections of a scene as a plain dict (for storing beside results)."""
    return {s: dataclasses.asdict(getattr(scene, s)) for s in SECTIONS}
