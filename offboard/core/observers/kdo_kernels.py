"""Kernels and quadrature weights of the kernel observer (docs/design/kdo.md; thesis eq. 5.10-5.17).

Everything here runs offline: for a fixed model order n, window grid (N_s uniform samples on the
normalised window s in [0, 1]), knot set and evaluation point, :func:`build_bank` returns one
matrix ``B`` such that ``B @ Y`` (Y: N_s x C samples of C channels) gives every integral the
estimator needs, plus the constant boundary table of the derivative recursion.

Notation (docs/design/kdo.md): forward and backward weights of order m at the point s,
    h^F_m(s, sig) = (s - sig)^(m-1)/(m-1)! sig^n        on [0, s]
    h^B_m(s, sig) = (sig - s)^(m-1)/(m-1)! (1 - sig)^n  on [s, 1],
and the double-sided identity E^DS_m = E^F_m + (-1)^m E^B_m, whose highest-derivative
coefficient is D(s) = s^n + (1 - s)^n. For each m, i (the ODE term alpha_i Y^(i)) and l (the
boundary derivative Y^(l)(s)):
    sum_i alpha_i [ sum_l b[m, i, l](s) Y^(l)(s) + int_0^1 W[m, i](s, sig) Y(sig) dsig ] = 0.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.polynomial import polynomial as npoly
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


# --- quadrature ----------------------------------------------------------------------------------


def _block_weights(p: int, lo: float, hi: float) -> FloatArray:
    """Weights on the nodes 0..p (unit spacing) that integrate the degree-p interpolant over
    [lo, hi] (in node units)."""
    nodes = np.arange(p + 1, dtype=np.float64)
    # moments of the monomials over [lo, hi], then solve the Vandermonde system V^T w = moments
    k = np.arange(p + 1, dtype=np.float64)
    moments = (hi ** (k + 1) - lo ** (k + 1)) / (k + 1)
    vander = np.vander(nodes, p + 1, increasing=True)  # vander[j, k] = node_j^k
    w: FloatArray = np.asarray(np.linalg.solve(vander.T, moments), dtype=np.float64)
    return w


def quadrature_weights(n_intervals: int, h: float, order: int = 4) -> FloatArray:
    """Composite Newton-Cotes weights on n_intervals + 1 equally spaced nodes (spacing h).

    Blocks of ``order`` intervals use the closed degree-``order`` rule (order 4: Boole, error
    O(h^6)); a remainder of r < order intervals at the end integrates the interpolant through
    the last order + 1 nodes over those r intervals only. Fewer intervals than ``order`` use
    the rule of that degree (1 interval: trapezoid)."""
    w = np.zeros(n_intervals + 1)
    if n_intervals <= 0:
        return w
    p = min(order, n_intervals)
    full = n_intervals // p
    block = _block_weights(p, 0.0, float(p))
    for b in range(full):
        w[b * p : b * p + p + 1] += block
    rem = n_intervals - full * p
    if rem:
        start = n_intervals - p
        w[start:] += _block_weights(p, float(p - rem), float(p))
    return w * h


# --- kernels -------------------------------------------------------------------------------------


def _poly_forward(n: int, m: int, s: float) -> FloatArray:
    """Coefficients (in sig, increasing) of h^F_m(s, sig) = (s - sig)^(m-1)/(m-1)! sig^n."""
    base = npoly.polypow(np.array([s, -1.0]), m - 1) / math.factorial(m - 1)
    out: FloatArray = np.asarray(npoly.polymul(base, np.r_[np.zeros(n), 1.0]), dtype=np.float64)
    return out


def _poly_backward(n: int, m: int, s: float) -> FloatArray:
    """Coefficients of h^B_m(s, sig) = (sig - s)^(m-1)/(m-1)! (1 - sig)^n."""
    base = npoly.polypow(np.array([-s, 1.0]), m - 1) / math.factorial(m - 1)
    out: FloatArray = np.asarray(
        npoly.polymul(base, npoly.polypow(np.array([1.0, -1.0]), n)), dtype=np.float64
    )
    return out


def _deriv(c: FloatArray, j: int) -> FloatArray:
    if j == 0:
        return c
    out: FloatArray = (
        np.asarray(npoly.polyder(c, j), dtype=np.float64) if len(c) > j else np.zeros(1)
    )
    return out


def point_kernels(
    n: int, m: int, k_split: int, grid: FloatArray, weights: tuple[FloatArray, FloatArray]
) -> tuple[FloatArray, FloatArray]:
    """For the grid point s = grid[k_split] and order m: the quadrature rows of
    int_0^1 W[m, i](s, .) Y for i = 0..n (shape (n+1, N_s)) and the boundary table b[i, l]
    (shape (n+1, n)) of E^DS_m (docs/design/kdo.md).

    ``weights`` are the quadrature weights of [0, s] (k_split + 1 nodes) and [s, 1]."""
    s = float(grid[k_split])
    w_f, w_b = weights
    hf = _poly_forward(n, m, s)
    hb = _poly_backward(n, m, s)
    sign_b = (-1.0) ** m
    rows = np.zeros((n + 1, grid.size))
    bnd = np.zeros((n + 1, n))
    left, right = grid[: k_split + 1], grid[k_split:]
    for i in range(n + 1):
        sgn_i = (-1.0) ** i
        dfi, dbi = _deriv(hf, i), _deriv(hb, i)
        # W = (-1)^i d^i h^F on [0, s]; (-1)^m (-1)^i d^i h^B on [s, 1]
        rows[i, : k_split + 1] += sgn_i * npoly.polyval(left, dfi) * w_f
        rows[i, k_split:] += sign_b * sgn_i * npoly.polyval(right, dbi) * w_b
        # boundary terms at sig = s: j = i-1-l, j >= m-1 (lower j vanish at sig = s)
        for j in range(m - 1, i):
            l = i - 1 - j
            cf = float(npoly.polyval(s, _deriv(hf, j)))
            cb = float(npoly.polyval(s, _deriv(hb, j)))
            bnd[i, l] += (-1.0) ** j * cf - sign_b * (-1.0) ** j * cb
    return rows, bnd


@dataclass(frozen=True)
class KernelBank:
    """Precomputed matrices for one (n, N_s, knots, evaluation point).

    ``B`` rows (each a quadrature row over the N_s samples): for i = 0..n-1 the N rows of
    g_i(s_j) (eq. 5.13, the columns of P in 5.15), then the N rows of q(s_j) = Y(s_j) - g_n(s_j)
    (eq. 5.15); then for k = 0..n-1 and i = 0..n the evaluation rows V[k, i] of
    int W[n-k, i](s*, .) Y. ``Bt`` is B transposed (contiguous), so Y^T @ Bt is one product.
    ``beta[k, i, l]``: boundary coefficient of Y^(l)(s*) (l < k) in the identity used for
    Y^(k); ``d_eval`` = D(s*).
    """

    n: int
    n_samples: int
    knots: tuple[int, ...]
    eval_index: int
    B: FloatArray
    Bt: FloatArray
    beta: FloatArray  # (n, n+1, n)
    beta_flat: FloatArray  # (n+1, n*n): beta[k, i, l] at [i, k*n + l]
    d_eval: float

    @property
    def n_knots(self) -> int:
        return len(self.knots)

    @property
    def n_regression_rows(self) -> int:
        return (self.n + 1) * len(self.knots)

    @property
    def eval_point(self) -> float:
        return self.eval_index / (self.n_samples - 1)


def knot_indices(n_samples: int, n_knots: int) -> tuple[int, ...]:
    """N distinct grid indices spread evenly over (0, 1] (the newest sample is the last)."""
    if n_samples < 2:
        raise ValueError(f"kdo: window needs at least 2 samples, got {n_samples}")
    n_k = min(n_knots, n_samples - 1)
    idx = np.unique(np.round(np.linspace(0.0, n_samples - 1, n_k + 1)[1:]).astype(int))
    return tuple(int(i) for i in idx)


def build_bank(
    n: int, n_samples: int, n_knots: int, eval_point: float = 1.0, quad_order: int = 6
) -> KernelBank:
    """Build the kernel bank (docs/design/kdo.md) on the normalised window."""
    if n < 1:
        raise ValueError(f"kdo: model order must be >= 1, got {n}")
    if not 0.0 <= eval_point <= 1.0:
        raise ValueError(f"kdo: eval_point must lie in [0, 1], got {eval_point}")
    grid = np.linspace(0.0, 1.0, n_samples)
    h = 1.0 / (n_samples - 1)
    knots = knot_indices(n_samples, n_knots)
    k_eval = int(round(eval_point * (n_samples - 1)))

    def split_weights(k: int) -> tuple[FloatArray, FloatArray]:
        wf = quadrature_weights(k, h, quad_order)
        wb = quadrature_weights(n_samples - 1 - k, h, quad_order)
        return wf, wb

    nk = len(knots)
    rows = np.zeros(((n + 1) * nk + n * (n + 1), n_samples))
    for j, kj in enumerate(knots):
        s = grid[kj]
        d = s**n + (1.0 - s) ** n
        w_rows, _ = point_kernels(n, n, kj, grid, split_weights(kj))
        g = -w_rows / d  # g_i(s_j) = -int W[n, i](s_j, .) Y / D(s_j)  (docs/design/kdo.md)
        for i in range(n):
            rows[i * nk + j] = g[i]
        rows[n * nk + j] = -g[n]
        rows[n * nk + j, kj] += 1.0  # q_j = Y(s_j) - g_n(s_j)  (eq. 5.15)
    beta = np.zeros((n, n + 1, n))
    base = (n + 1) * nk
    wts = split_weights(k_eval)
    for k in range(n):
        v_rows, bnd = point_kernels(n, n - k, k_eval, grid, wts)
        rows[base + k * (n + 1) : base + (k + 1) * (n + 1)] = v_rows
        beta[k] = bnd
    s_e = grid[k_eval]
    return KernelBank(
        n=n,
        n_samples=n_samples,
        knots=knots,
        eval_index=k_eval,
        B=np.ascontiguousarray(rows),
        Bt=np.ascontiguousarray(rows.T),
        beta=beta,
        beta_flat=np.ascontiguousarray(beta.transpose(1, 0, 2).reshape(n + 1, n * n)),
        d_eval=float(s_e**n + (1.0 - s_e) ** n),
    )
