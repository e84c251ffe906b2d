"""Scene presets.

``default()``: the default scene (continuum properties, 15 elements of 2 cm).
``seed()``: the source's per-joint model exactly: elements of the reference length, so
every joint (the clamp included) has the source's angular spring 0.08995 N*m/rad and
damper 1.2009e-5 N*m*s/rad and translational spring 1e5 N/m, and the source's contact
law, Eq. 2 exactly as written (``contact.law = "seed"``).
"""
from .scene import Scene


def default() -> Scene:
    return Scene()


def seed() -> Scene:
    scene = Scene()
    st = scene.stalk
    st.elements = max(1, round(st.length / st.reference_element_length))
    st.base_joint = "per_joint"
    scene.contact.law = "seed"
    return scene


PRESETS = {"default": default, "seed": seed}
