"""The cut rule: which joint breaks, and when.

When the z contact force |F_z| of a blade on element e exceeds the cutting force, joint e
(the joint below the contact point: it joins element e to element e-1, or to the clamp
for e = 0) breaks at once and for good; its springs and damper are gone from the next
force evaluation on. Its elastic energy at that moment is booked as released. Each blade
pass that pushes hard enough cuts again.
"""
from numba import njit

from .layout import (A_E_RELEASED, A_NCUTS, A_TIME, A_U_BONDS, C_CUT_FORCE, C_CUT_ON,
                     CT_ELEMENT, CT_FZ, CT_MY, CUT_BLADE, CUT_FORCE, CUT_JOINT, CUT_TIME,
                     CUT_Y)


@njit(cache=True, error_model="numpy")
def apply_cuts(contact, table, intact, U_joint, acc, cuts):
    """Break the joint below every contact whose force exceeds the cutting force; log
    each cut in ``cuts``. Returns the number of joints broken now."""
    if contact[C_CUT_ON] == 0.0:
        return 0
    broken = 0
    for b in range(table.shape[0]):
        e = int(table[b, CT_ELEMENT])
        if e < 0 or not intact[e]:
            continue
        if abs(table[b, CT_FZ]) > contact[C_CUT_FORCE]:
            intact[e] = False
            acc[A_E_RELEASED] += U_joint[e]
            acc[A_U_BONDS] -= U_joint[e]
            n = int(acc[A_NCUTS])
            cuts[n, CUT_TIME] = acc[A_TIME]
            cuts[n, CUT_JOINT] = e
            cuts[n, CUT_BLADE] = b
            cuts[n, CUT_FORCE] = table[b, CT_FZ]
            cuts[n, CUT_Y] = table[b, CT_MY]
            acc[A_NCUTS] = n + 1
            broken += 1
    return broken
