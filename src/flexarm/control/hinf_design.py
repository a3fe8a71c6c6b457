"""The design step of chapter 6: from (γ, R, Q) to R1, T0 = [[I, 0], [T21, T22]] and S.

Error state (position first, as T0, A_k, (6.2.12) and Q = diag(β1 I, β2 I) need it; (6.2.10) prints the
opposite order): e_l = (e_l1, e_l2) = (q1 - q1d, q̇1 - q̇1d).

With the storage function V = ½ e_lᵀ P e_l, P = T0ᵀ diag(S, M0(q1d)) T0, the Riccati equation (6.3.17)
reduces (by Ṁ0 - 2C0 skew) to the algebraic equation (6.3.18)

    [[0, S], [S, 0]] + T0ᵀ B (γ⁻² I - R⁻¹) Bᵀ T0 + Q = 0,        B = [0; I],

i.e. with N = R⁻¹ - γ⁻² I (must be > 0) and Q = [[Q1ᵀQ1, Q12], [Q12ᵀ, Q2ᵀQ2]]:

    (6.3.20)  T21ᵀ N T21 = Q1ᵀQ1,   (6.3.23)  T22ᵀ N T22 = Q2ᵀQ2,
    (6.3.21/22)  S = T21ᵀ N T22 - Q12 = (T22ᵀ N T21 - Q12ᵀ)ᵀ.

Solution: T21 = N^(-1/2)-factor · Q1, T22 = same · Q2, S = ½[(Q1ᵀQ2 + Q2ᵀQ1) - (Q12 + Q12ᵀ)] (exact
when Q1ᵀQ2 - Q12 is symmetric, as for every block-diagonal Q with commuting blocks; otherwise the
symmetric part, and :meth:`HinfDesign.residual` says how far off it is). R1 comes in two conventions:

``"thesis"`` (default; the one the printed R1 values of 6.5 follow)
    R1ᵀR1 = (R⁻¹ - γ⁻²I)⁻¹ and T21 = R1ᵀ Q1, T22 = R1ᵀ Q2 as printed. For (6.3.20) this needs
    R1 N R1ᵀ = I, which flexarm's choice R1 = L⁻¹ (N = L Lᵀ, Cholesky) satisfies (scalar case R1 = 1/√N).
``"literal"`` (the letter of 6.3.3)
    R1ᵀR1 = R⁻¹ - γ⁻²I (R1 = Lᵀ); then (6.3.20) needs T21 = R1⁻¹ Q1, not the printed R1ᵀ Q1
    (scalar case: r1⁴ q1² ≠ q1²).

Both conventions give the same T21 = L⁻ᵀ Q1, T22 = L⁻ᵀ Q2, S; only the reported R1 differs. The H2 design
of 6.2.3 is the limit γ → ∞ (N = R⁻¹); pass ``gamma=math.inf``.

The storage-function certificate (and hence the L2-gain bound) is exact when T22 commutes with M0 and
C0, i.e. T22 = t22·I (R and Q2 scalar multiples of I, always so in the thesis); for other choices the laws
use the s-form K = T22⁻¹T21 (see :mod:`flexarm.control.hinf`) and the certificate is only approximate.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from flexarm.errors import ConfigError

CONVENTIONS = ("thesis", "literal")


def _matrix(value, n: int | None, name: str) -> np.ndarray:
    """Scalar, (n,) or (n, n) -> symmetric positive definite (n, n), or ConfigError naming ``name``."""
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        if n is None:
            raise ConfigError(f"{name} is a scalar: give n (number of joints) or a matrix")
        arr = np.eye(n) * float(arr)
    elif arr.ndim == 1:
        arr = np.diag(arr)
    if arr.ndim != 2 or arr.shape[0] != arr.shape[1] or (n is not None and arr.shape[0] != n):
        raise ConfigError(f"{name} has shape {np.shape(value)}, expected a scalar, ({n},) or ({n}, {n})")
    if not np.all(np.isfinite(arr)):
        raise ConfigError(f"{name} must be finite, got {value!r}")
    if not np.allclose(arr, arr.T, rtol=1e-12, atol=1e-12 * max(1.0, np.abs(arr).max())):
        raise ConfigError(f"{name} must be symmetric")
    lam = np.linalg.eigvalsh(arr)
    if lam.min() <= 0:
        raise ConfigError(f"{name} must be positive definite; its smallest eigenvalue is {lam.min():.6g}")
    return 0.5 * (arr + arr.T)


@dataclass(frozen=True)
class HinfDesign:
    """Result of :func:`hinf_design` (or of :meth:`from_matrices` for given, e.g. printed, T21/T22/S).

    Attributes: ``gamma`` (math.inf for H2), ``R``, ``Q`` (2n, 2n), ``N = R⁻¹ - γ⁻²I``, ``R1`` (in
    ``convention``), ``T21``, ``T22``, ``S``, ``Q1``, ``Q2``, ``Q12``; derived ``K = T22⁻¹T21`` (the
    sliding-surface slope: s = ė + K e), ``Rinv``, ``T0``, ``T2``.
    """

    gamma: float
    R: np.ndarray
    Q: np.ndarray
    N: np.ndarray
    R1: np.ndarray | None
    T21: np.ndarray
    T22: np.ndarray
    S: np.ndarray
    convention: str = "thesis"
    source: str = "formula"

    @property
    def n(self) -> int:
        return self.R.shape[0]

    @property
    def Rinv(self) -> np.ndarray:
        return np.linalg.inv(self.R)

    @property
    def K(self) -> np.ndarray:
        """T22⁻¹ T21: the slope of the sliding variable s = ė + K e (= Q2⁻¹Q1 in the scalar case)."""
        return np.linalg.solve(self.T22, self.T21)

    @property
    def T2(self) -> np.ndarray:
        return np.hstack([self.T21, self.T22])

    @property
    def T0(self) -> np.ndarray:
        n = self.n
        return np.block([[np.eye(n), np.zeros((n, n))], [self.T21, self.T22]])

    @property
    def is_h2(self) -> bool:
        return math.isinf(self.gamma)

    @property
    def scalar_T22(self) -> bool:
        """T22 = t22·I: the storage-function certificate is exact (see module docstring)."""
        t = self.T22
        return bool(np.allclose(t, t[0, 0] * np.eye(self.n), rtol=1e-10, atol=0.0))

    def riccati_lhs(self) -> np.ndarray:
        """Left-hand side of (6.3.18) (of (6.2.18) for H2), shape (2n, 2n): zero for an exact design."""
        n = self.n
        Z = np.zeros((n, n))
        X = -self.N  # γ⁻²I - R⁻¹
        TB = np.vstack([self.T21.T, self.T22.T])  # T0ᵀ B
        return np.block([[Z, self.S], [self.S, Z]]) + TB @ X @ TB.T + self.Q

    def residual(self) -> float:
        """‖LHS of (6.3.18)‖_F / ‖Q‖_F: the acceptance measure of a design."""
        return float(np.linalg.norm(self.riccati_lhs()) / np.linalg.norm(self.Q))

    def storage(self, M0: np.ndarray, e: np.ndarray, de: np.ndarray) -> float:
        """V = ½ e_lᵀ T0ᵀ diag(S, M0) T0 e_l (6.3.15) for e_l = (e, ė)."""
        r = self.T21 @ e + self.T22 @ de
        return 0.5 * float(e @ self.S @ e + r @ M0 @ r)

    @classmethod
    def from_matrices(cls, gamma, R, Q, T21, T22, S=None, *, n: int | None = None,
                      source: str = "given") -> HinfDesign:
        """A design from given T21, T22 (and S; default: the least-squares S of (6.3.21)-(6.3.22)),
        e.g. the printed T0 of 6.5, to evaluate its residual or simulate with it."""
        gamma = _gamma(gamma)
        R = _matrix(R, n, "R")
        n = R.shape[0]
        Q = _matrix(Q, 2 * n, "Q")
        N = np.linalg.inv(R) - (0.0 if math.isinf(gamma) else gamma**-2) * np.eye(n)
        T21 = _square(T21, n, "T21")
        T22 = _square(T22, n, "T22")
        if S is None:
            Q12 = Q[:n, n:]
            A = T21.T @ N @ T22 - Q12
            S = 0.5 * (A + A.T)
        S = _square(S, n, "S")
        return cls(gamma, R, Q, N, None, T21, T22, S, convention="-", source=source)


def _gamma(gamma) -> float:
    try:
        g = float(gamma)
    except (TypeError, ValueError):
        raise ConfigError(f"gamma must be a number > 0 (math.inf for H2), got {gamma!r}") from None
    if math.isnan(g) or g <= 0:
        raise ConfigError(f"gamma must be > 0 (math.inf for the H2 design), got {gamma!r}")
    return g


def _square(value, n: int, name: str) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        arr = float(arr) * np.eye(n)
    elif arr.ndim == 1:
        arr = np.diag(arr)
    if arr.shape != (n, n) or not np.all(np.isfinite(arr)):
        raise ConfigError(f"{name} must be a finite scalar, ({n},) or ({n}, {n}), got {value!r}")
    return arr


def beta_weight(beta1, beta2, n: int) -> np.ndarray:
    """Q = diag(β1 I, β2 I) of section 6.5 (position weight β1, velocity weight β2), (2n, 2n)."""
    for name, b in (("beta1", beta1), ("beta2", beta2)):
        if not (np.isfinite(b) and b > 0):
            raise ConfigError(f"{name} must be finite and > 0, got {b!r}")
    return np.diag(np.r_[np.full(n, float(beta1)), np.full(n, float(beta2))])


def hinf_design(gamma, R, Q=None, *, beta=None, n: int | None = None, convention: str = "thesis") -> HinfDesign:
    """Solve (6.3.18) for T0 and S (section 6.3.3); ``gamma=math.inf`` gives the H2 design of 6.2.3.

    Parameters
    ----------
    gamma : float
        Attenuation level γ > 0; needs R⁻¹ - γ⁻²I > 0, i.e. γ > √λmax(R).
    R : scalar, (n,) or (n, n)
        Control weight, symmetric positive definite.
    Q : (2n, 2n), optional
        State weight on e_l = (e, ė), symmetric positive definite. Or give ``beta=(β1, β2)``.
    beta : (β1, β2), optional
        Q = diag(β1 I, β2 I) (section 6.5).
    n : int, optional
        Number of joints when neither R nor Q fixes it.
    convention : "thesis" or "literal"
        How R1 is reported (see module docstring); T21, T22 and S do not depend on it.

    Raises
    ------
    ConfigError
        Naming the argument: ``gamma`` (not > 0, or R⁻¹ - γ⁻²I not positive definite), ``R`` or ``Q``
        (not symmetric positive definite, wrong shape), ``beta``, ``convention``, or ``Q`` again when
        S = ½[(Q1ᵀQ2 + Q2ᵀQ1) - (Q12 + Q12ᵀ)] is not positive definite.
    """
    if convention not in CONVENTIONS:
        raise ConfigError(f"convention must be one of {CONVENTIONS}, got {convention!r}")
    gamma = _gamma(gamma)
    if Q is not None and beta is not None:
        raise ConfigError("give either Q or beta, not both")
    if n is None and np.ndim(R) == 0 and Q is not None and np.ndim(Q) == 2:
        n = np.shape(Q)[0] // 2
    R = _matrix(R, n, "R")
    n = R.shape[0]
    if Q is None:
        if beta is None:
            raise ConfigError("give the state weight: Q (2n, 2n) or beta=(beta1, beta2)")
        try:
            b1, b2 = beta
        except (TypeError, ValueError):
            raise ConfigError(f"beta must be a pair (beta1, beta2), got {beta!r}") from None
        Q = beta_weight(b1, b2, n)
    Q = _matrix(Q, 2 * n, "Q")
    Rinv = np.linalg.inv(R)
    N = Rinv - (0.0 if math.isinf(gamma) else gamma**-2) * np.eye(n)
    lam = np.linalg.eigvalsh(N)
    if lam.min() <= 0:
        raise ConfigError(
            f"gamma = {gamma:g} is too small for R: R⁻¹ - γ⁻²I must be positive definite (its smallest "
            f"eigenvalue is {lam.min():.6g}); the attainable level for this R is γ > √λmax(R) = "
            f"{math.sqrt(np.linalg.eigvalsh(R).max()):.6g}"
        )
    Q1 = np.linalg.cholesky(Q[:n, :n]).T  # Q11 = Q1ᵀ Q1, Q1 upper triangular
    Q2 = np.linalg.cholesky(Q[n:, n:]).T
    Q12 = Q[:n, n:]
    S = 0.5 * ((Q1.T @ Q2 + Q2.T @ Q1) - (Q12 + Q12.T))
    ls = np.linalg.eigvalsh(S)
    if ls.min() <= 0:
        raise ConfigError(
            f"Q gives S = ½[(Q1ᵀQ2 + Q2ᵀQ1) - (Q12 + Q12ᵀ)] with smallest eigenvalue {ls.min():.6g}; the "
            "stable optimal control needs S positive definite (reduce the off-diagonal block Q12)"
        )
    L = np.linalg.cholesky(N)  # N = L Lᵀ
    Linv = np.linalg.inv(L)
    T21 = Linv.T @ Q1  # T21ᵀ N T21 = Q1ᵀ L⁻¹ L Lᵀ L⁻ᵀ Q1 = Q1ᵀ Q1
    T22 = Linv.T @ Q2
    R1 = Linv if convention == "thesis" else L.T  # thesis: R1ᵀR1 = N⁻¹; literal: R1ᵀR1 = N
    return HinfDesign(gamma, R, Q, N, R1, T21, T22, S, convention=convention, source="formula")


def h2_design(R, Q=None, *, beta=None, n: int | None = None) -> HinfDesign:
    """The H2 design of 6.2.3: (6.2.18) is (6.3.18) with γ → ∞."""
    return hinf_design(math.inf, R, Q, beta=beta, n=n)


# ----------------------------------------------------------------------------- the three cases of 6.5
#: Section 6.5: (γ, R) per case; β1 = 500, β2 = 10 throughout.
THESIS_CASES = {1: (0.2, 0.01), 2: (0.05, 0.001), 3: (0.02, 0.0002)}
THESIS_BETA = (500.0, 10.0)
#: What section 6.5 prints: R1 and T0's lower blocks (all multiples of I_2).
PRINTED = {1: {"R1": 0.1155, "T21": 57.8, "T22": 1.155},
           2: {"R1": 0.041, "T21": 25.5, "T22": 0.41},
           3: {"R1": 0.01, "T21": 10.0, "T22": 0.2}}

_WHY = {
    (1, "R1"): "agrees: the printed R1 follows the 'thesis' convention R1ᵀR1 = (R⁻¹-γ⁻²I)⁻¹",
    (2, "R1"): "agrees (rounded): 'thesis' convention",
    (3, "R1"): "slip: 1/√(R⁻¹-γ⁻²) = 1/√2500 = 0.02, which the printed T0 of the same case uses "
               "(T21 = 0.02·500 = 10.0, T22 = 0.02·10 = 0.2)",
    (1, "T21"): "β1 used where √β1 = Q1 belongs: 0.1155·500 = 57.8",
    (1, "T22"): "β2 used where √β2 = Q2 belongs: 0.1155·10 = 1.155",
    (2, "T21"): "β1 for √β1, and a digit slip: 0.041·500 = 20.4 (25.5 = 0.051·500)",
    (2, "T22"): "β2 used where √β2 belongs: 0.041·10 = 0.41",
    (3, "T21"): "β1 used where √β1 belongs: 0.02·500 = 10.0",
    (3, "T22"): "β2 used where √β2 belongs: 0.02·10 = 0.2",
}


def thesis_design(case: int, **kw) -> HinfDesign:
    """The design of 6.5's case 1, 2 or 3 from the formula (β1 = 500, β2 = 10, n = 2)."""
    if case not in THESIS_CASES:
        raise ConfigError(f"case must be 1, 2 or 3, got {case!r}")
    gamma, r = THESIS_CASES[case]
    return hinf_design(gamma, r, beta=THESIS_BETA, n=2, **kw)


def printed_design(case: int) -> HinfDesign:
    """The design with the T0 printed in 6.5 (S from least squares), to measure its residual."""
    gamma, r = THESIS_CASES[case]
    p = PRINTED[case]
    return HinfDesign.from_matrices(gamma, r, beta_weight(*THESIS_BETA, 2), p["T21"], p["T22"], n=2, source="printed")


def formula_vs_print() -> list[dict]:
    """The formula-vs-print table of section 6.5: one row per case and quantity.

    Keys: ``case``, ``quantity`` (R1, T21, T22, S, K = T22⁻¹T21, residual), ``printed``, ``formula``
    (the 'thesis' convention for R1), ``literal`` (R1 in the literal convention; T21 = R1ᵀQ1 taken
    literally with it, which does not solve (6.3.20)), ``explanation``.
    """
    rows = []
    for case in THESIS_CASES:
        d = thesis_design(case)
        lit = thesis_design(case, convention="literal")
        pr = printed_design(case)
        Q1 = math.sqrt(THESIS_BETA[0])
        p = PRINTED[case]
        literal_T21 = float(lit.R1[0, 0] * Q1)  # R1ᵀ Q1 with R1ᵀR1 = R⁻¹ - γ⁻²I
        literal = HinfDesign.from_matrices(d.gamma, d.R, d.Q, literal_T21, lit.R1[0, 0] * math.sqrt(THESIS_BETA[1]),
                                           n=2, source="literal")
        rows += [
            {"case": case, "quantity": "R1", "printed": p["R1"], "formula": float(d.R1[0, 0]),
             "literal": float(lit.R1[0, 0]), "explanation": _WHY[(case, "R1")]},
            {"case": case, "quantity": "T21", "printed": p["T21"], "formula": float(d.T21[0, 0]),
             "literal": literal_T21, "explanation": _WHY[(case, "T21")]},
            {"case": case, "quantity": "T22", "printed": p["T22"], "formula": float(d.T22[0, 0]),
             "literal": float(literal.T22[0, 0]), "explanation": _WHY[(case, "T22")]},
            {"case": case, "quantity": "S", "printed": None, "formula": float(d.S[0, 0]), "literal": None,
             "explanation": "not printed; S = √(β1β2) = 70.71 for every case"},
            {"case": case, "quantity": "K", "printed": p["T21"] / p["T22"], "formula": float(d.K[0, 0]),
             "literal": float(literal.K[0, 0]),
             "explanation": "sliding slope T22⁻¹T21: formula √(β1/β2) = 7.07 1/s; the printed T0 gives β1/β2 = 50"
                            + (" (62.2 with the 25.5 slip)" if case == 2 else "")},
            {"case": case, "quantity": "residual", "printed": pr.residual(), "formula": d.residual(),
             "literal": literal.residual(),
             "explanation": "‖LHS of (6.3.18)‖_F/‖Q‖_F (S by least squares for printed/literal)"},
        ]
    return rows


def format_table(rows: list[dict]) -> str:
    """The rows of :func:`formula_vs_print` as a fixed-width text table."""
    def f(v):
        return "-" if v is None else f"{v:.4g}"

    lines = [f"{'case':>4} {'qty':>8} {'printed':>10} {'formula':>10} {'literal':>10}  explanation"]
    for r in rows:
        lines.append(f"{r['case']:>4} {r['quantity']:>8} {f(r['printed']):>10} {f(r['formula']):>10} "
                     f"{f(r['literal']):>10}  {r['explanation']}")
    return "\n".join(lines)
