"""Stage 1 of the 3D rod: the chain's frames and points (docs/model.md §10.1).

Link k (k = 1..n, rows 0..n-1) has orientation R_k = R(q_k) and the material frame
(d1, d2, d3) = R_k (e_y, e_z, e_x): d3 is the link's axis, so the straight chain along +x
has q_k = (1, 0, 0, 0), and in the x-y plane d1 is the planar model's normal u'(phi).
The base frame R_0 = Rot(e_x, psi_b) sits at b = (x_b, 0, 0); p_0 = b and
p_k = p_{k-1} + l d3_k, m.
"""
import math

from .jit import jit


@jit
def axis(q, out):
    """out = d3 = R(q) e_x."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    out[0] = 1.0 - 2.0 * (y * y + z * z)
    out[1] = 2.0 * (x * y + w * z)
    out[2] = 2.0 * (x * z - w * y)


@jit
def normal(q, out):
    """out = d1 = R(q) e_y."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    out[0] = 2.0 * (x * y - w * z)
    out[1] = 1.0 - 2.0 * (x * x + z * z)
    out[2] = 2.0 * (y * z + w * x)


@jit
def base_quat(psi_b, out):
    """out = the base frame's quaternion, Rot(e_x, psi_b)."""
    out[0] = math.cos(0.5 * psi_b)
    out[1] = math.sin(0.5 * psi_b)
    out[2] = 0.0
    out[3] = 0.0


@jit
def axes(q, d3):
    """d3 (n, 3): every link's axis."""
    for k in range(q.shape[0]):
        axis(q[k], d3[k])


@jit
def points(x_b, q, l, p):
    """p (n+1, 3): p_0 = (x_b, 0, 0), p_k = p_{k-1} + l d3_k (m)."""
    p[0, 0] = x_b
    p[0, 1] = 0.0
    p[0, 2] = 0.0
    for k in range(q.shape[0]):
        axis(q[k], p[k + 1])
        for a in range(3):
            p[k + 1, a] = p[k, a] + l * p[k + 1, a]
