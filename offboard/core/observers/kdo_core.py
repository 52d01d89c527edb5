"""One window of the kernel differentiator for C channels at once (KDO.md section 3, steps 5-7).

``solve_window`` takes the bank's integrals mu = Y^T @ Bt (one row per channel) and returns, per
channel, the surrogate parameters alpha (normalised time, alpha_i = a_i T^(n-i)) and
Y, Y', ..., Y^(n-1) at the evaluation point (normalised; divide by T^k for physical units).

Regression (eq. 5.14-5.15) in normalised variables, solved by the n x n normal equations:
    alpha = argmin |P alpha - q|^2 + sum_i [lam_i + (rho + 1/cond_max) (P^T P)_ii] alpha_i^2
lam_i: absolute ridge from the measurement noise (a prior alpha_i ~ N(0, prior_i^2) gives
lam_i = sigma^2 / prior_i^2); rho: relative (Marquardt) ridge towards alpha = 0, i.e. towards
y^(n) = 0; 1/cond_max: a floor that keeps the Jacobi-scaled normal matrix's condition number
below about n cond_max (a hovering vehicle makes P rank-deficient). A channel whose solution is
not finite, or whose roots exceed ``root_max`` (modes faster than the window resolves), falls
back to alpha = 0: the polynomial (y^(n) = 0) kernel differentiator.
"""

from __future__ import annotations

import math
from functools import lru_cache
from typing import Any

import numpy as np
from numpy.typing import NDArray

from offboard.core.observers.kdo_kernels import KernelBank

FloatArray = NDArray[np.float64]


def _solve_numpy(a: FloatArray, b: FloatArray) -> FloatArray:
    try:
        out: FloatArray = np.asarray(np.linalg.solve(a, b[:, :, None])[:, :, 0], np.float64)
    except np.linalg.LinAlgError:
        out = np.full(b.shape, np.nan)
    return out


try:  # the gufunc behind np.linalg.solve, without its per-call wrapping (about 3 us less)
    from numpy.linalg import _umath_linalg

    _SOLVE1: Any = _umath_linalg.solve1
except (ImportError, AttributeError):  # pragma: no cover - other numpy layouts
    _SOLVE1 = None


def _solve(a: FloatArray, b: FloatArray) -> FloatArray:
    """Batched solve a x = b, (C, n, n) and (C, n); NaN rows where a is singular."""
    if _SOLVE1 is None:  # pragma: no cover
        return _solve_numpy(a, b)
    # no errstate here (it costs as much as the solve): the 1/cond_max floor keeps a regular,
    # and a NaN row (a warning at most) falls back to alpha = 0 in the caller
    out: FloatArray = _SOLVE1(a, b)
    return out


@lru_cache(maxsize=64)
def _reg_tables(
    n: int, rho: float, cond_max: float, root_max: float, lam_bytes: bytes
) -> tuple[FloatArray, FloatArray, list[float], list[float]]:
    """Diagonal factor and offset of the regularised normal matrix, the root-bound limits and
    the absolute ridge weights as floats."""
    lam = np.frombuffer(lam_bytes, dtype=np.float64)
    factor = np.ones((n, n)) + np.eye(n) * (rho + 1.0 / cond_max)
    offset = np.diag(np.broadcast_to(lam, (n,)) + 1e-300)
    limit = [float(root_max) ** (n - i) for i in range(n)]
    return factor, offset, limit, [float(v) for v in np.broadcast_to(lam, (n,))]


def fit_alpha(
    bank: KernelBank,
    mu: FloatArray,
    lam_abs: FloatArray,
    rho: float,
    cond_max: float,
    root_max: float = math.inf,
    gain_min: float = 0.0,
) -> FloatArray:
    """Regularised least squares (5.14) for every channel: alpha (C, n)."""
    n, nk = bank.n, bank.n_knots
    c = mu.shape[0]
    x = mu[:, : (n + 1) * nk].reshape(c, n + 1, nk)  # rows g_0..g_{n-1}, q
    gram = x @ x.transpose(0, 2, 1)  # (C, n+1, n+1): [P^T P, P^T q; ., q^T q]
    factor, offset, limit_l, lam_list = _reg_tables(n, rho, cond_max, root_max, lam_abs.tobytes())
    a = gram[:, :n, :n] * factor + offset  # (1 + rho + 1/cond_max) A_ii + lam_i on the diagonal
    alpha = _solve(a, gram[:, :n, n])
    # Per channel (plain floats: 3 x 4 numbers): the root bound |alpha_i| <= root_max^(n-i)
    # (false for NaN too) and the explained share of the residual. With M alpha = r,
    # M = A + diag(dg), the fitted residual is |q|^2 - alpha.r - sum dg_i alpha_i^2; the fit is
    # kept only if it removes at least gain_min of the alpha = 0 residual |q|^2 (noise alone
    # removes about n / N of it).
    fac = rho + 1.0 / cond_max
    lam = lam_list
    for ch, (al, gm) in enumerate(zip(alpha.tolist(), gram.tolist())):
        ok = True
        ar = 0.0
        da = 0.0
        for i in range(n):
            v = al[i]
            if not abs(v) <= limit_l[i]:
                ok = False
                break
            ar += v * gm[i][n]
            da += (fac * gm[i][i] + lam[i]) * v * v
        if ok and gain_min > 0.0:
            q2 = gm[n][n]
            ok = q2 - ar - da <= (1.0 - gain_min) * q2
        if not ok:
            alpha[ch] = 0.0
    return alpha


@lru_cache(maxsize=8)
def _ones(c: int) -> FloatArray:
    return np.ones((c, 1))


def reconstruct(bank: KernelBank, mu: FloatArray, alpha: FloatArray) -> list[list[float]]:
    """Y, Y', ..., Y^(n-1) at the evaluation point for every channel (eq. 5.16-5.17, KDO.md 2.3):
    D Y^(k) = -sum_{l<k} beta_kl(alpha) Y^(l) - sum_i alpha_i V[k, i] Y."""
    n = bank.n
    c = mu.shape[0]
    af = np.concatenate((alpha, _ones(c)), axis=1)  # alpha_n = 1
    v = mu[:, (n + 1) * bank.n_knots :].reshape(c, n, n + 1)
    s_all = (v @ af[:, :, None])[:, :, 0].tolist()  # (C, n)
    b_all = (af @ bank.beta_flat).tolist()  # (C, n*n)
    inv_d = 1.0 / bank.d_eval
    out: list[list[float]] = []
    for ch in range(c):
        s_k, b = s_all[ch], b_all[ch]
        y: list[float] = []
        for k in range(n):
            acc = -s_k[k]
            for l in range(k):
                acc -= b[k * n + l] * y[l]
            y.append(acc * inv_d)
        out.append(y)
    return out


def solve_window(
    bank: KernelBank,
    mu: FloatArray,
    lam_abs: FloatArray,
    rho: float,
    cond_max: float,
    fit: bool = True,
    root_max: float = math.inf,
    gain_min: float = 0.0,
) -> tuple[FloatArray, list[list[float]]]:
    """alpha (C, n) and Y^(0..n-1)(s*) per channel (C lists of n) from mu = Y^T @ Bt (C, rows).

    ``fit=False`` fixes alpha = 0 (the polynomial differentiator)."""
    if fit:
        alpha = fit_alpha(bank, mu, lam_abs, rho, cond_max, root_max, gain_min)
    else:
        alpha = np.zeros((mu.shape[0], bank.n))
    y = reconstruct(bank, mu, alpha)
    if math.isfinite(sum(sum(row) for row in y)):
        return alpha, y
    bad = [ch for ch, row in enumerate(y) if not math.isfinite(math.fsum(row))]
    if bad:  # last guard: never hand out NaN (alpha = 0 is a fixed linear filter)
        alpha[bad] = 0.0
        y0 = reconstruct(bank, mu, alpha)
        for ch in bad:
            y[ch] = y0[ch]
    return alpha, y


def naive_window(
    n: int,
    n_knots: int,
    eval_point: float,
    y_window: FloatArray,
    lam_abs: FloatArray,
    rho: float,
    cond_max: float,
    root_max: float = math.inf,
    gain_min: float = 0.0,
) -> tuple[FloatArray, list[list[float]]]:
    """The thesis' way: rebuild every kernel and quadrature weight for this window, then solve.
    Same result as the precomputed path; used by the tests and the benchmark."""
    from offboard.core.observers.kdo_kernels import build_bank

    bank = build_bank(n, y_window.shape[0], n_knots, eval_point)
    return solve_window(
        bank, y_window.T @ bank.Bt, lam_abs, rho, cond_max, root_max=root_max, gain_min=gain_min
    )
