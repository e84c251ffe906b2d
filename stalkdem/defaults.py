"""Named defaults for every number the source does not give.

Each is a plain constant with its unit and the reason for its value. Scenes take these
as their defaults; change them in a scene file or in code, never here at run time.
"""
from . import source

#: Element length of the source's discretisation. The source gives a per-joint angular
#: spring and damper but not the element length; 2 cm turns them into continuum
#: properties (EI = k_theta * L_ref) and makes the default 0.3 m stalk 15 elements long,
#: which is the source's per-joint model exactly at interior joints.
REFERENCE_ELEMENT_LENGTH = 0.02  # m

#: Stalk length: wheat straw is about 0.3-1.0 m long; the short end keeps runs cheap.
STALK_LENGTH = 0.3  # m
#: Number of rigid elements of the default stalk (STALK_LENGTH / REFERENCE_ELEMENT_LENGTH).
STALK_ELEMENTS = 15
#: Outer radius of the stalk tube (wheat: 3-5 mm outer diameter).
STALK_OUTER_RADIUS = 0.002  # m

#: Bending stiffness EI from the source's joint spring and the reference element length.
BENDING_STIFFNESS = source.JOINT_ANGULAR_SPRING * REFERENCE_ELEMENT_LENGTH  # N·m^2
#: Bending damping per unit curvature rate from the source's joint damper.
BENDING_DAMPING = source.JOINT_ANGULAR_DAMPER * REFERENCE_ELEMENT_LENGTH  # N·m^2·s
#: Stretching and shear rigidity of a joint per unit length: the source's 1e5 N/m
#: intact-joint spring at the reference element length (k = rigidity / element length).
STRETCH_RIGIDITY = source.JOINT_TRANSLATIONAL_SPRING * REFERENCE_ELEMENT_LENGTH  # N
SHEAR_RIGIDITY = source.JOINT_TRANSLATIONAL_SPRING * REFERENCE_ELEMENT_LENGTH  # N

#: Knife radius: a chopper rotor of about 0.4 m diameter (tip speed about 80 m/s).
ROTOR_RADIUS = 0.2  # m
#: Inner end of each blade's cutting edge (the edge runs radially from here to the tip).
ROTOR_HUB_RADIUS = 0.1  # m
#: Shaft height: the blade circle's lowest point is 5 cm above the soil (stubble height).
ROTOR_SHAFT_HEIGHT = 0.25  # m
#: Shaft z at t = 0: the blade circle already overlaps the stalk line by 5 mm, so the
#: first blade meets the stalk within the first millisecond.
ROTOR_SHAFT_Z0 = -0.195  # m
#: Angle of blade 0 at t = 0, measured about +x from "pointing down" (-y); with the default
#: rotation blade 0 reaches the stalk about 0.25 ms after the start.
ROTOR_PHASE0_DEG = -72.0  # degrees (converted to rad at the edge)

#: Contact tolerance epsilon of condition 1 (|x_M - x_stalk| <= epsilon): the stalk radius.
CONTACT_X_TOLERANCE = STALK_OUTER_RADIUS  # m
#: Deepest penetration (in z) still treated as contact; a blade point further past an
#: element's line is on its far side (the source's single knife point could not get there).
CONTACT_MAX_PENETRATION = 0.02  # m
#: A new contact may start only within this many steps' travel of the fastest blade
#: point past an element's line (the onset depth, set for each run from its step).
CONTACT_ONSET_STEPS = 2.0
#: A run's contact step: while a blade is near the stalk, its fastest point moves at
#: most this fraction of the stalk's radius per step (the passive law's default; the
#: seed law keeps the source's one step). Chosen so that the drive work, the energy per
#: cut and the cut heights at dt = 'auto' are within 1 % of their values at a quarter
#: of the step (tests/test_contact_law.py).
CONTACT_RESOLUTION = 0.02
#: The passive law: an edge end beside the extension of a piece's end element holds
#: its contact only this many element lengths beyond the element's end; farther out
#: the edge no longer touches the piece (the contact ends, its spring's energy counted
#: by the knife-side balance). Bounds the contact's lever, and so its step, at 7 times
#: an element end's.
CONTACT_END_REACH = 1.0
#: A blade counts as near the stalk within this many of the run's steps of travel of
#: its fastest point (so that it never reaches the stalk within one long step).
CONTACT_NEAR_STEPS = 3.0
#: Relative sliding speed below which the sign of the along-axis force is smoothed
#: (F_t = f * |F_z| * v / sqrt(v^2 + v_s^2)), so that it is continuous at zero sliding.
SLIDING_VELOCITY_SCALE = 1e-3  # m/s

#: Safety factor on the automatic time step (fraction of the stability bound).
STEP_SAFETY = 0.7
#: Simulated time of the default scene: about 11 blade passes of 5.26 ms.
DURATION = 0.06  # s
#: Interval of the recorded time series: short enough that the default scene (dt about
#: 5.5e-6 s) records every step, so that the contact-force curve shows every pass's peak
#: (a blade's contact lasts a few steps); about 0.1 MB per ms of the default scene.
RECORD_INTERVAL = 5e-6  # s
#: Interval of the saved full states (for VTK frames and resuming).
FRAME_INTERVAL = 1e-3  # s
#: Standard gravity, acting in -y.
GRAVITY = 9.81  # m/s^2
#: Mass-proportional damping rate (dynamic relaxation for statics); 0 = none.
GLOBAL_DAMPING = 0.0  # 1/s
#: A run stops as unstable when its energy exceeds the work put in by more than this
#: fraction of its energy scale (the default scene closes to about 1e-3).
ENERGY_RISE_TOLERANCE = 0.05
#: Most records of the time series a run keeps (about 0.5 kB each with three blades):
#: a longer run records at a wider interval, and says so in its notes.
MAX_RECORDS = 500_000
#: Most memory the saved full states of a run take: a longer run saves them at a wider
#: interval, and says so in its notes.
MAX_FRAME_BYTES = 256 * 2**20  # bytes

#: A crop's strip (used when crop.stalks > 1): one knife row's band of a straw chopper,
#: about 10 cm wide (not from the source; the rotor of the source is one knife row).
CROP_WIDTH = 0.1  # m
#: Stalks per square metre: wheat stands at about 400-600 (the middle of that range).
CROP_DENSITY = 500.0  # 1/m^2
#: Stalks in drill rows, evenly spaced (deterministic positions; 'random' is the other).
CROP_LAYOUT = "regular"
#: The rotor power of a crop is averaged over this interval: 26 samples per blade pass
#: of the source's rotor (5.26 ms), far finer than a drive responds to, and coarse
#: enough that 1000 stalks' records fit in memory (about 0.2 MB per stalk).
CROP_POWER_INTERVAL = 2e-4  # s
