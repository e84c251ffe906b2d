"""The bond law: the joints that hold the stalk's rigid elements together.

Joint j sits below element j: it joins the bottom end of element j to the top end of
element j-1 (joint 0 joins element 0 to the clamp in the soil, a fixed point with a fixed
vertical direction). While intact a joint carries
  * a translational spring on the gap g between the two ends, split along the joints'
    mean axis m into stretching (k_n) and shear (k_s): F = -(k_n g_par + k_s g_perp);
    with k_n = k_s (the source's joint, the default) this is the exact gradient of
    U = k|g|^2 / 2;
  * a bending spring on the angle theta between the two elements' axes, U = k_b theta^2/2,
    torque -k_b theta e (e the unit axis of the bend);
  * a bending damper on the relative angular velocity, -c_b (w_j - w_{j-1}); it is
    applied implicitly, in its own sub-step (:mod:`stalkdem.damping`).
A broken joint carries nothing, for good. Twist is not modelled (a thin axisymmetric rod).
"""
import math

from numba import njit

from .vec import cross, dot, norm


@njit(cache=True)
def _joint(j, c, t, length, k_n, k_s, k_b, base_point, base_tangent, G):
    """Energy of joint j; adds its spring forces and torques to G[0]
    (G[k, e] = force(3), torque(3) of class k on element e)."""
    e = j
    lb = 0.5 * length[e]
    # bottom end B of element j
    tb0, tb1, tb2 = t[e, 0], t[e, 1], t[e, 2]
    b0, b1, b2 = c[e, 0] - lb * tb0, c[e, 1] - lb * tb1, c[e, 2] - lb * tb2
    if j == 0:
        a0, a1, a2 = base_point[0], base_point[1], base_point[2]
        ta0, ta1, ta2 = base_tangent[0], base_tangent[1], base_tangent[2]
    else:
        la = 0.5 * length[e - 1]
        ta0, ta1, ta2 = t[e - 1, 0], t[e - 1, 1], t[e - 1, 2]
        a0, a1, a2 = c[e - 1, 0] + la * ta0, c[e - 1, 1] + la * ta1, c[e - 1, 2] + la * ta2
    g0, g1, g2 = b0 - a0, b1 - a1, b2 - a2
    m0, m1, m2 = ta0 + tb0, ta1 + tb1, ta2 + tb2
    mn = norm(m0, m1, m2)
    if mn > 1e-12:
        m0, m1, m2 = m0 / mn, m1 / mn, m2 / mn
    else:
        m0, m1, m2 = tb0, tb1, tb2
    gpar = dot(g0, g1, g2, m0, m1, m2)
    p0, p1, p2 = g0 - gpar * m0, g1 - gpar * m1, g2 - gpar * m2
    kn, ks = k_n[j], k_s[j]
    energy = 0.5 * kn * gpar * gpar + 0.5 * ks * dot(p0, p1, p2, p0, p1, p2)
    # bending angle between the axes
    x0, x1, x2 = cross(ta0, ta1, ta2, tb0, tb1, tb2)
    sn = norm(x0, x1, x2)
    cs = dot(ta0, ta1, ta2, tb0, tb1, tb2)
    theta = math.atan2(sn, cs)
    energy += 0.5 * k_b[j] * theta * theta
    # force on B (element j); its reaction on A (element j-1)
    f0 = -(kn * gpar * m0 + ks * p0)
    f1 = -(kn * gpar * m1 + ks * p1)
    f2 = -(kn * gpar * m2 + ks * p2)
    # bending torque on element j, reaction on element j-1
    tq0 = tq1 = tq2 = 0.0
    if sn > 1e-300:
        s = -k_b[j] * theta / sn
        tq0, tq1, tq2 = s * x0, s * x1, s * x2
    # element j: force f at its bottom end (arm -lb t_b)
    r0, r1, r2 = cross(-lb * tb0, -lb * tb1, -lb * tb2, f0, f1, f2)
    G[0, e, 0] += f0
    G[0, e, 1] += f1
    G[0, e, 2] += f2
    G[0, e, 3] += r0 + tq0
    G[0, e, 4] += r1 + tq1
    G[0, e, 5] += r2 + tq2
    if j > 0:
        la = 0.5 * length[e - 1]
        r0, r1, r2 = cross(la * ta0, la * ta1, la * ta2, -f0, -f1, -f2)
        G[0, e - 1, 0] -= f0
        G[0, e - 1, 1] -= f1
        G[0, e - 1, 2] -= f2
        G[0, e - 1, 3] += r0 - tq0
        G[0, e - 1, 4] += r1 - tq1
        G[0, e - 1, 5] += r2 - tq2
    return energy


@njit(cache=True)
def joint_forces(c, t, length, intact, k_n, k_s, k_b, base_point, base_tangent, G,
                 U_joint):
    """Add the spring forces and torques of every intact joint to G[0]; store each
    joint's elastic energy in U_joint. Returns the total elastic energy of the joints
    (J)."""
    total = 0.0
    for j in range(c.shape[0]):
        if intact[j]:
            u = _joint(j, c, t, length, k_n, k_s, k_b, base_point, base_tangent, G)
        else:
            u = 0.0
        U_joint[j] = u
        total += u
    return total
