"""The cut rule: which joint breaks, and when.

When the z contact force |F_z| of a blade on element e exceeds the cutting force, joint e
(the joint below the contact point: it joins element e to element e-1, or to the clamp
for e = 0) breaks at once and for good; its springs and damper are gone from the next
force evaluation on. Its elastic energy at that moment is booked as released.

Each blade pass cuts once (the source's one cut, repeated by every pass): after its cut
a blade may cut again only ``contact[C_REARM]`` later (half a revolution, by default), so
that the blade, which goes on pushing the piece it has cut free, does not cut that piece
again at every element its contact crosses (which would make the cuts depend on the
element length). With ``cut.once_per_pass = false`` (C_REARM = 0) every contact above
the force cuts.
"""
import math

from numba import njit

from .layout import (A_E_RELEASED, A_NCUTS, A_TIME, A_U_BONDS, C_CUT_FORCE, C_CUT_ON,
                     C_REARM, CT_ELEMENT, CT_FDAMPER, CT_FZ, CT_MY, CUT_BLADE, CUT_DAMPER,
                     CUT_FORCE, CUT_JOINT, CUT_TIME, CUT_Y)


@njit(cache=True, error_model="numpy")
def last_cut_time(cuts, ncuts, blade):
    """Time of the latest cut by ``blade`` in the cut log (-inf if none)."""
    last = -math.inf
    for i in range(ncuts):
        if int(cuts[i, CUT_BLADE]) == blade and cuts[i, CUT_TIME] > last:
            last = cuts[i, CUT_TIME]
    return last


@njit(cache=True, error_model="numpy")
def apply_cuts(contact, table, intact, U_joint, acc, cuts):
    """Break the joint below every contact whose force exceeds the cutting force (of a
    blade that may cut now); log each cut in ``cuts``. Returns the number of joints
    broken now."""
    if contact[C_CUT_ON] == 0.0:
        return 0
    broken = 0
    for b in range(table.shape[0]):
        e = int(table[b, CT_ELEMENT])
        if e < 0 or not intact[e]:
            continue
        if abs(table[b, CT_FZ]) > contact[C_CUT_FORCE]:
            n = int(acc[A_NCUTS])
            if contact[C_REARM] > 0.0 and \
                    acc[A_TIME] - last_cut_time(cuts, n, b) < contact[C_REARM]:
                continue   # this blade has cut in this pass
            intact[e] = False
            acc[A_E_RELEASED] += U_joint[e]
            acc[A_U_BONDS] -= U_joint[e]
            cuts[n, CUT_TIME] = acc[A_TIME]
            cuts[n, CUT_JOINT] = e
            cuts[n, CUT_BLADE] = b
            cuts[n, CUT_FORCE] = table[b, CT_FZ]
            cuts[n, CUT_Y] = table[b, CT_MY]
            cuts[n, CUT_DAMPER] = table[b, CT_FDAMPER]
            acc[A_NCUTS] = n + 1
            broken += 1
    return broken
