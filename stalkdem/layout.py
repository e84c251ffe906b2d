"""Layouts of the plain arrays the time-step kernel works on.

The kernel takes no Python objects: parameters are packed in float arrays and these
named indices say what each slot holds. One place, so that the model builder, the
kernel and the result reader agree.
"""

# --- rotor parameters (model.rotor, float64[ROTOR_SIZE]) ---------------------------
R_BLADES = 0        # number of blades (0 = no rotor)
R_OMEGA = 1         # signed angular rate about +x, rad/s
R_PHASE0 = 2        # angle of blade 0 at t = 0 about +x from -y, rad
R_HUB = 3           # inner radius of the cutting edge, m
R_RADIUS = 4        # tip radius, m
R_SHAFT_X = 5       # shaft position at t = 0, m (x, y, z)
R_SHAFT_Y = 6
R_SHAFT_Z = 7
R_ADVANCE = 8       # shaft speed in +z, m/s
ROTOR_SIZE = 9

# --- contact and cut parameters (model.contact, float64[CONTACT_SIZE]) --------------
C_SPRING = 0        # series spring of knife and stalk, N/m   (the source's c)
C_DAMPER = 1        # series damper of knife and stalk, N*s/m (the source's k)
C_YFRAC = 2         # along-axis force / z force
C_XTOL = 3          # epsilon of condition 1, m
C_MAXPEN = 4        # deepest penetration still in contact, m
C_VSLIDE = 5        # sliding-sign smoothing speed, m/s
C_CUT_FORCE = 6     # cutting force, N
C_CUT_ON = 7        # 1.0 = cutting enabled
C_REARM = 8         # time after its cut before a blade may cut again, s (0 = at once)
C_LAW = 9           # contact law: 0 the source's Eq. 2 ('seed'), 1 passive (the default)
C_RESOLVE = 10      # near the stalk a blade moves at most this fraction of the stalk's
                    # radius per step (0: no contact step)
CONTACT_SIZE = 11

# --- per-blade contact table (state.table, float64[blades, CT_SIZE]) -------------
CT_ELEMENT = 0      # element in contact, -1 = none
CT_S = 1            # position of the contact along the element, 0 at P1, 1 at P2
CT_DEPTH = 2        # penetration in z, m
CT_FZ = 3           # z force on the stalk, N (spring + damper)
CT_FSPRING = 4      # spring part c*dz, N
CT_FDAMPER = 5      # damper part k*dvz, N
CT_FT = 6           # along-axis force on the stalk, N
CT_TORQUE = 7       # torque the drive supplies for this blade, N*m
CT_MX = 8           # knife contact point M, m (x, y, z)
CT_MY = 9
CT_MZ = 10
CT_PKNIFE = 11      # power of the knife on the stalk, F . v_knife(M), W
CT_PDRIVE = 12      # the drive's share, torque * |omega|, W
CT_PSTALK = 13      # power received by the stalk, F . v_stalk(M), W
CT_PDAMP = 14       # power dissipated by the contact damper, k*dvz^2, W
CT_PSLIDE = 15      # power dissipated by the along-axis (sliding) force, W
CT_SIDE = 16        # passive law: the side of the stalk's line the edge came from
                    # (+1: pushing along the element's normal, +z upright), 0 = none
CT_SIDE_EDGE = 17   # passive law: the side of the edge's line the stalk came from
CT_KIND = 18        # passive law: which overlap the depth is: 0 the edge's end past the
                    # stalk's line, 1 a stalk node across the edge's line, 2 a one-point
                    # knife's distance to a free end
CT_LEVER = 19       # passive law: the contact's inverse effective mass over an element
                    # end's (4/m): above 1, the step is shortened by it (lever_step)
CT_SIZE = 20

# --- accumulators (state.acc, float64[ACC_SIZE]) ------------------------------------
A_TIME = 0          # simulated time, s
A_W_KNIFE = 1       # work of the knives on the stalk (drive + advance), J
A_W_DRIVE = 2       # the drive's share, integral of torque*omega, J
A_W_STALK = 3       # work received by the stalk from the contacts, J
A_W_LOADS = 4       # work of point loads, J
A_D_DAMPERS = 5     # energy dissipated by bond dampers and global damping, J
A_E_RELEASED = 6    # elastic energy of joints at the moment they broke, J
A_D_CDAMP = 7       # energy dissipated by the contact dampers, J
A_D_CSLIDE = 8      # energy dissipated by the along-axis contact force, J
A_U_BONDS = 9       # elastic energy in intact joints now, J
A_U_CONTACT = 10    # elastic energy in contact springs now, J
A_U_GRAVITY = 11    # gravitational potential energy now (0 at y = 0), J
A_KINETIC = 12      # kinetic energy now, J
A_STEPS = 13        # steps taken
A_NCUTS = 14        # cuts so far
A_W_PENDING = 15    # work of the contact and load forces in the step's second half-kick
                    # beyond what the trapezoid books at its half-step velocities, J
                    # (h/2 F_n+1 . (v_n+1 - v_n+1/2); the next step's first half-kick
                    # books it): added to the works, the balance holds at every step
ACC_SIZE = 16

# --- cut log (state.cuts, float64[elements, CUT_SIZE]) ------------------------------
CUT_TIME = 0        # s
CUT_JOINT = 1       # joint that broke (joint j is below element j; 0 = the clamp)
CUT_BLADE = 2       # blade whose contact broke it
CUT_FORCE = 3       # contact z force at the cut, N
CUT_Y = 4           # height of the contact point, m
CUT_DAMPER = 5      # the damper's part of that force, N
CUT_SIZE = 6
