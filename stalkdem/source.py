"""The numbers of the source document (../shared/seed/000_2786222c9edb1ad4.txt), in SI.

Each constant is converted once, here, from the unit the source states it in.
Numbers that the source does not give live in :mod:`stalkdem.defaults`.
"""
from .units import g_per_cm_to_kg_per_m, per_degree_to_per_radian

#: stalk mass per length, 0.014 g/cm
MASS_PER_LENGTH = g_per_cm_to_kg_per_m(0.014)  # kg/m
#: joint angular spring, 1.57e-3 N·m/° (coefficient of variation 41 %)
JOINT_ANGULAR_SPRING = per_degree_to_per_radian(1.57e-3)  # N·m/rad
JOINT_ANGULAR_SPRING_COV = 0.41
#: joint angular damper, 20.96e-8 N·m/(°/s) (coefficient of variation 21 %)
JOINT_ANGULAR_DAMPER = per_degree_to_per_radian(20.96e-8)  # N·m·s/rad
JOINT_ANGULAR_DAMPER_COV = 0.21
#: material spring of each contact partner (assumed by the source)
MATERIAL_SPRING = 1000.0  # N/m
#: material damper of each contact partner (assumed by the source)
MATERIAL_DAMPER = 1.0  # N·s/m
#: cutting force
CUTTING_FORCE = 10.0  # N
#: intact-joint translational spring, both translational DOF
JOINT_TRANSLATIONAL_SPRING = 1e5  # N/m
#: blade-shaft speed
ROTOR_RPM = 3800.0  # min^-1
#: blades on the shaft, at equal angles
BLADES = 3
#: driving speed of the combine
ADVANCE_SPEED = 2.7  # m/s
#: y-component of the contact force as a fraction of its z-component
Y_FRACTION = 0.1
