"""The source's single cut, through the Python API.

The source's per-joint model (the `seed` preset: 15 rigid elements of 2 cm, the measured
joint spring and damper at every joint) struck once by the first blade of the
three-blade rotor. Prints the numbers of the cut and saves the contact-force curve
(the analogue of the source's Fig. 6) as single_cut_force.png.

    python examples/single_cut.py [OUTPUT.png]
"""
import sys

import stalkdem
from stalkdem.plotting import contact_force_plot

scene = stalkdem.presets.seed()
scene.simulation.duration = 3e-3          # the first blade pass only (5.26 ms between passes)
scene.simulation.record_interval = 1e-6   # resolve the contact in time
result = stalkdem.simulate(scene)
s = result.summary()

print(result)
print(f"cut at t = {s['cut_times_s'][0] * 1e3:.3f} ms, joint {s['cut_joints'][0]}, "
      f"height {s['cut_heights_m'][0] * 100:.1f} cm")
print(f"peak contact force {s['peak_contact_force_N']:.2f} N "
      f"(cutting force {scene.cut.force:g} N)")
print(f"energy of the cut (drive share) {s['energy_per_cut_J'] * 1e3:.2f} mJ")
for seg in s["segments"]:
    print(f"segment: {seg['elements']} elements, {seg['length_m'] * 100:.1f} cm, "
          f"{seg['mass_kg'] * 1e3:.3f} g, v_com = "
          + ", ".join(f"{x:.2f}" for x in seg["com_velocity_m_s"]) + " m/s")
out = sys.argv[1] if len(sys.argv) > 1 else "single_cut_force.png"
contact_force_plot(result, out)
print(f"force curve saved to {out}")
