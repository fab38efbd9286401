"""Symbolic and numeric helpers of the IMM filter: packed lower triangles, Cholesky, and the
truncated Gaussian (its moments on an interval, Simon and Simon 2010)."""

from __future__ import annotations

import math

import casadi as ca
import numpy as np

LOG_2PI = math.log(2 * math.pi)


def tri_size(n: int) -> int:
    return n * (n + 1) // 2


def tri_to_sym(v, n: int):
    """Symmetric n x n matrix from its lower triangle stored column by column."""
    M = ca.SX.zeros(n, n) if isinstance(v, ca.SX) else np.zeros((n, n))
    k = 0
    for j in range(n):
        for i in range(j, n):
            M[i, j] = v[k]
            M[j, i] = v[k]
            k += 1
    return M


def sym_to_tri(M, n: int):
    out = [M[i, j] for j in range(n) for i in range(j, n)]
    return ca.vertcat(*out) if isinstance(M, ca.SX) else np.array(out)


def tri_to_np(v: np.ndarray, n: int) -> np.ndarray:
    """numpy: (..., tri) -> (..., n, n)."""
    v = np.asarray(v)
    out = np.zeros((*v.shape[:-1], n, n))
    il = np.array([(i, j) for j in range(n) for i in range(j, n)])
    out[..., il[:, 0], il[:, 1]] = v
    out[..., il[:, 1], il[:, 0]] = v
    return out


def np_to_tri(M: np.ndarray) -> np.ndarray:
    n = M.shape[-1]
    il = np.array([(i, j) for j in range(n) for i in range(j, n)])
    return M[..., il[:, 0], il[:, 1]]


def cholesky(S):
    n = S.size1()
    L = ca.SX.zeros(n, n)
    for j in range(n):
        s = S[j, j]
        for k in range(j):
            s = s - L[j, k] ** 2
        L[j, j] = ca.sqrt(s)
        inv = 1 / L[j, j]
        for i in range(j + 1, n):
            v = S[i, j]
            for k in range(j):
                v = v - L[i, k] * L[j, k]
            L[i, j] = v * inv
    return L


def forward_solve(L, B):
    """L^-1 B for lower-triangular L (forward substitution)."""
    n = L.size1()
    rows = []
    for i in range(n):
        r = B[i, :]
        for k in range(i):
            r = r - L[i, k] * rows[k]
        rows.append(r / L[i, i])
    return ca.vertcat(*rows)


def inverse(M):
    """Inverse of a small SX matrix by Gauss-Jordan elimination without pivoting (for
    I - dt A: close to I, or dominated by its diagonal where A is stiff)."""
    n = M.size1()
    A = ca.horzcat(M, ca.SX.eye(n))
    for i in range(n):
        A[i, :] = A[i, :] / A[i, i]
        for r in range(n):
            if r != i:
                A[r, :] = A[r, :] - A[r, i] * A[i, :]
    return A[:, n:]


_ERFC = (-1.26551223, 1.00002368, 0.37409196, 0.09678418, -0.18628806, 0.27886807, -1.13520398, 1.48851587,
         -0.82215223, 0.17087277)


def _erfc_poly(t):
    v = _ERFC[-1]
    for c in reversed(_ERFC[:-1]):
        v = c + t * v
    return v


def log_phi(x):
    return -0.5 * x * x - 0.5 * LOG_2PI


def mills_pos(a):
    """phi(a) / Q(a) for a >= 0, Q = 1 - Phi, to 1.2e-7 relative: erfc(x) = t exp(-x^2 + poly(t)),
    t = 1 / (1 + x / 2) (Numerical Recipes' erfcc), x = a / sqrt 2; the exp(-a^2/2) cancels."""
    t = 1 / (1 + 0.5 * a / math.sqrt(2))
    return ca.exp(-0.5 * LOG_2PI - ca.log(0.5 * t) - _erfc_poly(t))


def _mills(alpha):
    """The inverse Mills ratio phi(a) / (1 - Phi(a)) for any a."""
    neg = mills_pos(ca.fabs(alpha))
    dens = ca.exp(log_phi(alpha))
    return ca.if_else(alpha >= 0, neg, dens / ca.fmax(1 - dens / neg, 1e-30))


def _tail_moments(a, b):
    """For 0 <= a < b: (g1, g2, log Z) of the standard normal on [a, b]:
    g1 = (phi(a) - phi(b)) / Z, g2 = (a phi(a) - b phi(b)) / Z, Z = Phi(b) - Phi(a),
    through the Mills ratios (no cancellation in the tail)."""
    la, lb = mills_pos(a), mills_pos(b)
    log_qa = log_phi(a) - ca.log(la)
    d = (log_phi(b) - ca.log(lb)) - log_qa  # log(Q(b) / Q(a)) <= 0
    one_r = ca.if_else(d > -1e-3, -d * (1 + d / 2 + d * d / 6), 1 - ca.exp(d))
    one_r = ca.fmax(one_r, 1e-30)
    r = ca.exp(d)
    g1 = (la - lb * r) / one_r
    g2 = (a * la - b * lb * r) / one_r
    return g1, g2, log_qa + ca.log(one_r)


def std_interval(a, b):
    """Mean, variance and log-mass of the standard normal restricted to [a, b] (b >= a):
    in a tail through the Mills ratios, across the mean directly, and on a very narrow
    interval with the linearised density."""
    width = b - a
    xc = 0.5 * (a + b)
    w = ca.fmax(width, 1e-12)
    # narrow interval: log-density linearised at its centre, density ~ exp(-xc u), |u| <= w / 2
    bw = xc * w
    h = 0.5 * ca.fabs(bw)
    e2 = ca.exp(-2 * ca.fmin(h, 300.0))
    coth = (1 + e2) / ca.fmax(1 - e2, 1e-30)
    sinh2 = ((1 - e2) / (2 * ca.exp(-ca.fmin(h, 300.0)))) ** 2
    small = ca.fabs(bw) < 1e-2
    safe = ca.if_else(small, 1.0, xc)
    off = ca.if_else(small, -xc * w * w / 12, 1 / safe - ca.sign(xc) * (w / 2) * coth)
    n_var = ca.if_else(small, w * w / 12 - xc * xc * w ** 4 / 720,
                       1 / (safe * safe) - (w / 2) ** 2 / ca.fmax(sinh2, 1e-30))
    n_mean = xc + off
    n_logz = ca.log(w) + log_phi(xc)
    g1u, g2u, lzu = _tail_moments(ca.fmax(a, 0.0), ca.fmax(b, ca.fmax(a, 0.0) + 1e-12))
    g1l, g2l, lzl = _tail_moments(ca.fmax(-b, 0.0), ca.fmax(-a, ca.fmax(-b, 0.0) + 1e-12))
    qa = ca.exp(log_phi(a) - ca.log(mills_pos(ca.fabs(a))))  # Q(|a|) = Phi(a) for a < 0
    qb = ca.exp(log_phi(b) - ca.log(mills_pos(ca.fabs(b))))  # Q(b)
    z_mid = ca.fmax(1 - qa - qb, 1e-30)
    pa, pb = ca.exp(log_phi(a)), ca.exp(log_phi(b))
    g1m, g2m = (pa - pb) / z_mid, (a * pa - b * pb) / z_mid
    upper, lower = a >= 0, b <= 0
    g1 = ca.if_else(upper, g1u, ca.if_else(lower, -g1l, g1m))
    g2 = ca.if_else(upper, g2u, ca.if_else(lower, g2l, g2m))
    logz = ca.if_else(upper, lzu, ca.if_else(lower, lzl, ca.log(z_mid)))
    mean, var = g1, 1 + g2 - g1 * g1
    narrow = width < 0.05
    return (ca.if_else(narrow, n_mean, mean), ca.if_else(narrow, n_var, var),
            ca.if_else(narrow, n_logz, logz))


def truncate(z, P, k: int, lo, hi):
    """Condition N(z, P) on lo <= z[k] <= hi: moment matching of the truncated Gaussian,
    the correction spread to the correlated entries through P (Simon and Simon 2010).
    An empty interval (hi < lo) is taken as the point lo, with a tiny mass.
    Returns (z, P, log P(lo <= z[k] <= hi))."""
    s2 = P[k, k] + 1e-30
    s = ca.sqrt(s2)
    hi = ca.fmax(hi, lo)
    a = ca.fmin(ca.fmax((lo - z[k]) / s, -30.0), 30.0)
    b = ca.fmin(ca.fmax((hi - z[k]) / s, a), 30.0)
    m, v, logz = std_interval(a, b)
    new = ca.fmin(ca.fmax(z[k] + s * m, lo), hi)
    ratio = ca.fmin(ca.fmax(v, 1e-8), 1.0)
    pk = P[:, k]
    z = z + pk * ((new - z[k]) / s2)
    P = P - (pk @ pk.T) * ((1 - ratio) / s2)
    return z, P, logz
