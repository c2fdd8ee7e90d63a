"""Compiled rigid-FK kernel (numba). Imported lazily by :mod:`interprior.body_models.kinematics`.

One pass per frame over the joints in index order (parents precede children), axis-angle -> quaternion inline,
no temporaries. libm sin/cos took ~75% of the FK time, so the quaternion of angles up to 2 pi comes from short
Taylor series (quarter angle + double-angle formulas; accurate to float64 rounding, branch-free, no division). Arrays: ``a`` (T, J, 3) local axis-angle [rad]; ``off`` (J, 3) parent-relative rest offsets [m]
(row 0 absolute); ``parents`` (J,) int64; ``trans`` (T, 3) [m]; outputs ``P`` (T, J, 3) [m] and ``Q`` (T, J, 4)
wxyz global rotations.
"""

from __future__ import annotations

import math

import numba
import numpy as np

_TWO_PI = 2.0 * math.pi
# Taylor coefficients: sinc(u) = sum (-1)^n u^2n / (2n+1)!, cos(u) = sum (-1)^n u^2n / (2n)!
_S1, _S2, _S3, _S4, _S5, _S6, _S7, _S8, _S9 = ((-1) ** n / math.factorial(2 * n + 1) for n in range(1, 10))
_C1, _C2, _C3, _C4, _C5, _C6, _C7, _C8, _C9, _C10 = ((-1) ** n / math.factorial(2 * n) for n in range(1, 11))


@numba.njit(cache=True, fastmath=True, nogil=True)
def fk_kernel(a, off, parents, trans, P, Q):  # pragma: no cover - compiled
    n = a.shape[0]
    J = a.shape[1]
    for t in range(n):
        for j in range(J):
            x = a[t, j, 0]
            y = a[t, j, 1]
            z = a[t, j, 2]
            ang = np.sqrt(x * x + y * y + z * z)
            if ang <= _TWO_PI:
                # quarter angle u = ang/4 in [0, pi/2]: Taylor series of sinc(u) and cos(u) (error < 1e-15),
                # then double-angle: sin(ang/2) = 2 sin u cos u, cos(ang/2) = 1 - 2 sin^2 u; k = sin(ang/2) / ang
                u = 0.25 * ang
                u2 = u * u
                sc = 1.0 + u2 * (_S1 + u2 * (_S2 + u2 * (_S3 + u2 * (_S4 + u2 * (_S5 + u2 * (_S6 + u2 * (
                    _S7 + u2 * (_S8 + u2 * _S9))))))))
                cu = 1.0 + u2 * (_C1 + u2 * (_C2 + u2 * (_C3 + u2 * (_C4 + u2 * (_C5 + u2 * (_C6 + u2 * (
                    _C7 + u2 * (_C8 + u2 * (_C9 + u2 * _C10)))))))))
                su = u * sc
                k = 0.5 * sc * cu
                bw = 1.0 - 2.0 * su * su
            else:  # rare: angles beyond 2 pi
                h = 0.5 * ang
                k = np.sin(h) / ang
                bw = np.cos(h)
            bx = x * k
            by = y * k
            bz = z * k
            p = parents[j]
            if p < 0:
                Q[t, j, 0] = bw
                Q[t, j, 1] = bx
                Q[t, j, 2] = by
                Q[t, j, 3] = bz
                P[t, j, 0] = off[j, 0] + trans[t, 0]
                P[t, j, 1] = off[j, 1] + trans[t, 1]
                P[t, j, 2] = off[j, 2] + trans[t, 2]
            else:
                aw = Q[t, p, 0]
                ax = Q[t, p, 1]
                ay = Q[t, p, 2]
                az = Q[t, p, 3]
                Q[t, j, 0] = aw * bw - ax * bx - ay * by - az * bz
                Q[t, j, 1] = aw * bx + ax * bw + ay * bz - az * by
                Q[t, j, 2] = aw * by - ax * bz + ay * bw + az * bx
                Q[t, j, 3] = aw * bz + ax * by - ay * bx + az * bw
                vx = off[j, 0]
                vy = off[j, 1]
                vz = off[j, 2]
                tx = 2.0 * (ay * vz - az * vy)
                ty = 2.0 * (az * vx - ax * vz)
                tz = 2.0 * (ax * vy - ay * vx)
                P[t, j, 0] = P[t, p, 0] + vx + aw * tx + (ay * tz - az * ty)
                P[t, j, 1] = P[t, p, 1] + vy + aw * ty + (az * tx - ax * tz)
                P[t, j, 2] = P[t, p, 2] + vz + aw * tz + (ax * ty - ay * tx)


@numba.njit(cache=True, fastmath=True, nogil=True)
def skin_kernel(A, vp, indptr, indices, data, trans, out):  # pragma: no cover - compiled
    """Sparse LBS: out[t, v] = sum_k w_vk (R_k vp[t, v] + t_k) + trans[t].

    ``A`` (n, J, 12) float32 rows of the (3, 4) rest->posed transforms; ``vp`` (n, V, 3) posed-rest vertices (may be
    a stride-0 broadcast); CSR weights ``indptr`` (V+1,), ``indices``, ``data``; ``trans`` (n, 3); ``out`` (n, V, 3).
    """
    n = A.shape[0]
    V = vp.shape[1]
    for t in range(n):
        for v in range(V):
            m0 = m1 = m2 = m3 = m4 = m5 = m6 = m7 = m8 = m9 = m10 = m11 = 0.0
            for q in range(indptr[v], indptr[v + 1]):
                j = indices[q]
                w = data[q]
                m0 += w * A[t, j, 0]
                m1 += w * A[t, j, 1]
                m2 += w * A[t, j, 2]
                m3 += w * A[t, j, 3]
                m4 += w * A[t, j, 4]
                m5 += w * A[t, j, 5]
                m6 += w * A[t, j, 6]
                m7 += w * A[t, j, 7]
                m8 += w * A[t, j, 8]
                m9 += w * A[t, j, 9]
                m10 += w * A[t, j, 10]
                m11 += w * A[t, j, 11]
            x = vp[t, v, 0]
            y = vp[t, v, 1]
            z = vp[t, v, 2]
            out[t, v, 0] = m0 * x + m1 * y + m2 * z + m3 + trans[t, 0]
            out[t, v, 1] = m4 * x + m5 * y + m6 * z + m7 + trans[t, 1]
            out[t, v, 2] = m8 * x + m9 * y + m10 * z + m11 + trans[t, 2]
