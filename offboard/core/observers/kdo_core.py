"""One window of the kernel differentiator for C channels at once (docs/design/kdo.md).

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

import contextlib
import math
from functools import lru_cache

import numpy as np
from numpy.typing import NDArray

from offboard.core.observers.kdo_kernels import KernelBank

FloatArray = NDArray[np.float64]


def _solve(a: FloatArray, b: FloatArray) -> FloatArray:
    """Batched solve a x = b, (C, n, n) and (C, n); NaN rows where a is singular (the caller
    falls back to alpha = 0 there; the 1/cond_max floor keeps a regular in practice)."""
    try:
        out: FloatArray = np.asarray(np.linalg.solve(a, b[:, :, None])[:, :, 0], dtype=np.float64)
    except np.linalg.LinAlgError:
        out = np.full(b.shape, np.nan)
        for ch in range(b.shape[0]):
            with contextlib.suppress(np.linalg.LinAlgError):
                out[ch] = np.linalg.solve(a[ch], b[ch])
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


def fit_kept(
    al: list[float],
    gm: list[float],
    n: int,
    limit: list[float],
    lam: list[float],
    fac: float,
    gain_min: float,
) -> bool:
    """Whether one channel's fit ``al`` is kept (plain floats: 3 x 4 numbers). ``gm``: its
    flat (n+1)^2 Gram matrix before the ridge, row-major; ``fac`` = rho + 1/cond_max.

    The root bound |alpha_i| <= root_max^(n-i) (``limit``; false for NaN too) and the explained
    share of the residual. With M alpha = r, M = A + diag(dg), the fitted residual is
    |q|^2 - alpha.r - sum dg_i alpha_i^2; the fit is kept only if it removes at least
    ``gain_min`` of the alpha = 0 residual |q|^2 (noise alone removes about n / N of it)."""
    w = n + 1
    ar = 0.0
    da = 0.0
    for i in range(n):
        v = al[i]
        if not abs(v) <= limit[i]:
            return False
        ar += v * gm[i * w + n]
        da += (fac * gm[i * w + i] + lam[i]) * v * v
    if gain_min > 0.0:
        q2 = gm[n * w + n]
        return q2 - ar - da <= (1.0 - gain_min) * q2
    return True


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
    fac = rho + 1.0 / cond_max
    for ch, (al, gm) in enumerate(zip(alpha.tolist(), gram.reshape(c, -1).tolist())):
        if not fit_kept(al, gm, n, limit_l, lam_list, fac, gain_min):
            alpha[ch] = 0.0
    return alpha


@lru_cache(maxsize=8)
def _ones(c: int) -> FloatArray:
    return np.ones((c, 1))


def reconstruct(bank: KernelBank, mu: FloatArray, alpha: FloatArray) -> list[list[float]]:
    """Y, Y', ..., Y^(n-1) at the evaluation point for every channel (eq. 5.16-5.17,
    docs/design/kdo.md):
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


class WindowSolver:
    """:func:`solve_window` for one bank and C channels with every buffer preallocated: the
    observer's hot path (docs/design/kdo.md, steps 6-7).

    The caller writes the window's integrals into ``mu`` (C, bank rows + ``extra`` columns:
    one product ``np.matmul(Y^T, Bt_e, out=solver.mu)``), then calls :meth:`solve`. The
    arithmetic is the one of :func:`fit_alpha` and :func:`reconstruct`, operation for operation
    (the same products on the same shapes, the same ridge, the same checks in the same order),
    so the result is bit-identical to ``solve_window(bank, mu[:, :rows], ...)``; only the
    temporaries, the wrapping, the per-call table look-ups and (for n = 4) the Python loops are
    gone."""

    def __init__(
        self,
        bank: KernelBank,
        channels: int,
        lam_abs: FloatArray,
        rho: float,
        cond_max: float,
        root_max: float = math.inf,
        gain_min: float = 0.0,
        extra: int = 0,
    ) -> None:
        n, nk, c = bank.n, bank.n_knots, channels
        self.bank = bank
        self.n = n
        self.channels = c
        self.gain_min = float(gain_min)
        nr = (n + 1) * nk
        ne = n * (n + 1)
        self.n_regression = nr
        self.extra = extra
        # One store per channel: [regression rows | extra | evaluation rows V[k, i] | beta^T].
        # ``mu`` (the first three parts) is written by the caller's product; the constant
        # beta^T part sits right after V, so one product gives S_k = V[k] . af and the boundary
        # coefficients b[k n + l] = beta[:, k n + l] . af that the recursion uses (l < k, in
        # the order (1, 0), (2, 0), (2, 1), (3, 0), ...: reconstruct, eq. 5.17).
        self._pairs = [k * n + l for k in range(n) for l in range(k)]
        nb = len(self._pairs)
        self._big = np.zeros((c, nr + extra + ne + nb * (n + 1)))
        # (+ 0.0: no negative zeros, so adding zeros to this part leaves it bit-identical)
        self._big[:, nr + extra + ne :] = bank.beta_flat.T[self._pairs].ravel() + 0.0
        self.mu: FloatArray = self._big[:, : nr + extra + ne]
        # the whole contiguous store: a caller's update of mu may run over it, adding exact
        # zeros to the beta^T part (a contiguous add is cheaper than one on the mu view)
        self.store: FloatArray = self._big
        # views into the buffers, made once (they stay valid: the buffers are never replaced)
        self._x = self._big[:, :nr].reshape(c, n + 1, nk)  # rows g_0..g_{n-1}, q
        self._xt = self._x.transpose(0, 2, 1)
        self._v = self.mu[:, nr + extra :].reshape(c, n, n + 1)
        self._u = self._big[:, nr + extra :].reshape(c, n + nb, n + 1)
        if not all(np.shares_memory(a, self._big) for a in (self._x, self._v, self._u)):
            raise AssertionError("kdo: window solver views must alias mu")  # pragma: no cover
        self._gram = np.zeros((c, n + 1, n + 1))
        self._gram_flat = self._gram.reshape(c, (n + 1) * (n + 1))
        self._gdiag = self._gram_flat[:, :: n + 2]  # A_00 .. A_(n-1)(n-1), q^T q
        self._gcol = self._gram_flat[:, n : n * (n + 1) : n + 1]  # (P^T q)_0 .. (P^T q)_(n-1)
        # the diagonal of the n x n block: flat positions i (n + 2), i < n
        self._diag = self._gram_flat[:, 0 : n * (n + 2) : n + 2]
        self._a = self._gram[:, :n, :n]
        self._r = self._gram[:, :n, n]
        self._af = np.ones((c, n + 1))  # alpha with alpha_n = 1
        self._alpha = self._af[:, :n]
        self._afc = self._af[:, :, None]
        # reconstruct's product: per channel S_k (k < n), then the boundary coefficients
        self._sb = np.zeros((c, n + nb, 1))
        self._sb_flat = self._sb.reshape(c, n + nb)
        self._beta = bank.beta_flat
        self._inv_d = 1.0 / bank.d_eval
        # the ridge of fit_alpha/_reg_tables: diagonal factor 1 + (rho + 1/cond_max) (the
        # off-diagonal factor 1 and offset 0 leave those entries unchanged), offset lam + 1e-300
        fac = rho + 1.0 / cond_max
        factor, offset, limit, lam_list = _reg_tables(n, rho, cond_max, root_max, lam_abs.tobytes())
        self._fdiag = np.ascontiguousarray(np.diagonal(factor))
        self._ffull = np.ones((c, (n + 1) * (n + 1)))
        self._ffull.reshape(c, n + 1, n + 1)[:, :n, :n] = factor
        self._odiag = np.ascontiguousarray(np.diagonal(offset))
        # With lam = 0 the offset is 1e-300, which leaves any (1 + fac) A_ii >= 1e-280 unchanged
        # (it is below half an ulp): the add is then skipped, with the same result.
        self._offset_tiny = bool(np.all(self._odiag == 1e-300))
        self._diag_pos = [i * (n + 2) for i in range(n)]
        self._fac = fac
        self._limit = limit
        self._lam = lam_list
        self.alpha: list[list[float]] = [[0.0] * n for _ in range(c)]

    def columns(self, bt: FloatArray, extra_cols: FloatArray | None = None) -> FloatArray:
        """``bt`` (N_s, bank rows, the bank's Bt order) with the ``extra`` columns inserted
        where ``mu`` holds them (after the regression rows): the right-hand matrix of the
        caller's product ``Y^T @ columns(...)``."""
        nr = self.n_regression
        ext = np.zeros((bt.shape[0], self.extra)) if extra_cols is None else extra_cols
        out: FloatArray = np.ascontiguousarray(np.hstack([bt[:, :nr], ext, bt[:, nr:]]))
        return out

    def solve(self) -> tuple[list[list[float]], bool]:
        """Y^(0..n-1)(s*) per channel (C lists of n, normalised) from ``mu``, and whether any
        channel kept a fitted (non-zero) alpha; ``self.alpha`` holds alpha (C lists of n)."""
        if self.n == 4:
            return self._solve4()
        n = self.n
        np.matmul(self._x, self._xt, out=self._gram)  # [P^T P, P^T q; ., q^T q]
        gl = self._gram_flat.tolist()
        diag = self._diag
        np.multiply(diag, self._fdiag, out=diag)  # (1 + rho + 1/cond_max) A_ii + lam_i
        if not self._offset_tiny or self._has_tiny_diag(gl):
            np.add(diag, self._odiag, out=diag)
        self._solve_alpha()
        alpha = self._alpha.tolist()
        keep = self._checks(alpha, gl)
        if False in keep:
            for ch, k in enumerate(keep):
                if not k:
                    alpha[ch] = [0.0] * n
            self._alpha[...] = alpha
        y, total = self._reconstruct()
        return self._finish(alpha, keep, y, total)

    def _solve_alpha(self) -> None:
        self._alpha[...] = _solve(self._a, self._r)

    def _finish(
        self, alpha: list[list[float]], keep: list[bool], y: list[list[float]], total: float
    ) -> tuple[list[list[float]], bool]:
        """solve_window's last guard (never hand out NaN: alpha = 0 is a fixed linear filter),
        and whether a fitted alpha is left."""
        if not math.isfinite(total):
            bad = [ch for ch, row in enumerate(y) if not math.isfinite(math.fsum(row))]
            if bad:
                for ch in bad:
                    alpha[ch] = [0.0] * self.n
                    keep[ch] = False
                self._alpha[...] = alpha
                y0, _ = self._reconstruct()
                for ch in bad:
                    y[ch] = y0[ch]
        self.alpha = alpha
        for al, k in zip(alpha, keep):
            if k and any(al):
                return y, True
        return y, False

    def _solve4(self) -> tuple[list[list[float]], bool]:
        """:meth:`solve` for n = 4 with :meth:`_has_tiny_diag`, :meth:`_checks` and
        :meth:`_reconstruct` written out (the same operations in the same order)."""
        np.matmul(self._x, self._xt, out=self._gram)  # [P^T P, P^T q; ., q^T q]
        # only what the checks read: A_ii and q^T q (the diagonal), P^T q (the last column)
        dl = self._gdiag.tolist()
        rl = self._gcol.tolist()
        diag = self._diag
        # (1 + rho + 1/cond_max) A_ii, over the whole contiguous Gram store (factor 1 elsewhere:
        # exact) rather than on the strided diagonal view
        np.multiply(self._gram_flat, self._ffull, out=self._gram_flat)
        tiny = not self._offset_tiny
        if not tiny:
            for g0, g1, g2, g3, _ in dl:
                if g0 < 1e-280 or g1 < 1e-280 or g2 < 1e-280 or g3 < 1e-280:
                    tiny = True
        if tiny:
            np.add(diag, self._odiag, out=diag)
        self._solve_alpha()
        alpha = self._alpha.tolist()
        # fit_kept unrolled: the root bound (false for NaN), the explained residual share
        l0, l1, l2, l3 = self._limit
        m0, m1, m2, m3 = self._lam
        fac, gain_min = self._fac, self.gain_min
        share = 1.0 - gain_min
        keep: list[bool] = []
        zeroed = False
        for (a0, a1, a2, a3), (g0, g1, g2, g3, q2), (r0, r1, r2, r3) in zip(alpha, dl, rl):
            if not (abs(a0) <= l0 and abs(a1) <= l1 and abs(a2) <= l2 and abs(a3) <= l3):
                ok = False
            elif gain_min > 0.0:
                ar = 0.0 + a0 * r0 + a1 * r1 + a2 * r2 + a3 * r3
                da = (
                    0.0
                    + (fac * g0 + m0) * a0 * a0
                    + (fac * g1 + m1) * a1 * a1
                    + (fac * g2 + m2) * a2 * a2
                    + (fac * g3 + m3) * a3 * a3
                )
                ok = q2 - ar - da <= share * q2
            else:
                ok = True
            keep.append(ok)
            zeroed = zeroed or not ok
        if zeroed:
            for ch, k in enumerate(keep):
                if not k:
                    alpha[ch] = [0.0, 0.0, 0.0, 0.0]
            self._alpha[...] = alpha
        # reconstruct: D Y^(k) = -S_k - sum_{l<k} b[k n + l] Y^(l)
        np.matmul(self._u, self._afc, out=self._sb)
        inv_d = self._inv_d
        y: list[list[float]] = []
        total: float = 0  # an int start, as sum() (the same float sum)
        for s0, s1, s2, s3, b4, b8, b9, b12, b13, b14 in self._sb_flat.tolist():
            y0 = -s0 * inv_d
            y1 = (-s1 - b4 * y0) * inv_d
            y2 = (-s2 - b8 * y0 - b9 * y1) * inv_d
            y3 = (-s3 - b12 * y0 - b13 * y1 - b14 * y2) * inv_d
            y.append([y0, y1, y2, y3])
            total += 0 + y0 + y1 + y2 + y3
        if zeroed or not math.isfinite(total):
            return self._finish(alpha, keep, y, total)
        self.alpha = alpha
        for a0, a1, a2, a3 in alpha:
            if a0 or a1 or a2 or a3:
                return y, True
        return y, False

    def _has_tiny_diag(self, gl: list[list[float]]) -> bool:
        """Some A_ii < 1e-280 (an all-but-zero window; NaN is not tiny: NaN + 1e-300 = NaN)."""
        if self.n == 4:
            for gm in gl:
                if gm[0] < 1e-280 or gm[6] < 1e-280 or gm[12] < 1e-280 or gm[18] < 1e-280:
                    return True
            return False
        return any(gm[i] < 1e-280 for gm in gl for i in self._diag_pos)

    def _checks(self, alpha: list[list[float]], gl: list[list[float]]) -> list[bool]:
        """:func:`fit_kept` per channel; ``gl``: the flat (n+1)^2 Gram matrix of each channel,
        before the ridge."""
        n, limit, lam, fac, gain_min = self.n, self._limit, self._lam, self._fac, self.gain_min
        return [fit_kept(al, gm, n, limit, lam, fac, gain_min) for al, gm in zip(alpha, gl)]

    def _reconstruct(self) -> tuple[list[list[float]], float]:
        """:func:`reconstruct` on the buffers, and the sum of every value (a finiteness probe:
        the same sum as solve_window's)."""
        n = self.n
        np.matmul(self._u, self._afc, out=self._sb)
        sb_all = self._sb_flat.tolist()
        inv_d = self._inv_d
        out: list[list[float]] = []
        total: float = 0  # an int start, as sum() (the same float sum)
        if n == 4:  # b[k n + l] in the order of self._pairs
            for s0, s1, s2, s3, b4, b8, b9, b12, b13, b14 in sb_all:
                y0 = -s0 * inv_d
                y1 = (-s1 - b4 * y0) * inv_d
                y2 = (-s2 - b8 * y0 - b9 * y1) * inv_d
                y3 = (-s3 - b12 * y0 - b13 * y1 - b14 * y2) * inv_d
                out.append([y0, y1, y2, y3])
                total += 0 + y0 + y1 + y2 + y3
            return out, total
        for sb in sb_all:
            y: list[float] = []
            for k in range(n):
                acc = -sb[k]
                for l in range(k):
                    acc -= sb[n + k * (k - 1) // 2 + l] * y[l]
                y.append(acc * inv_d)
            out.append(y)
            total += sum(y)
        return out, total
