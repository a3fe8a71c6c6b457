"""Sizing the fixed RK4 step of the plant: the fastest mode, the substep count, its cap.

The simulator integrates the plant over one sample T by ``m`` RK4 steps of size h = T/m with
h·|λ|max <= ``RK4_STEP_FACTOR`` (:mod:`flexarm.sim.loop`), |λ|max the largest eigenvalue magnitude of
the plant linearised at rest (:mod:`flexarm.flexjoint.modes`, the model (2.2.5)-(2.2.6) linearised):

    M_f δq̈ + D_f δq̇ + K_f δq = 0,  M_f = diag(M(q1), Jm),  D_f = diag(D, Dm),
    K_f = [[Ks + ∂G/∂q1, -Ks], [-Ks, Ks]],  A = [[0, I], [-M_f⁻¹ K_f, -M_f⁻¹ D_f]]  (4n × 4n).

Two ways to get |λ|max at one configuration:

* **exact** (n <= ``EXACT_MODES_MAX_JOINTS``): every eigenvalue of A by LAPACK, one stacked call for all
  configurations. O(n³) per point; this is the historical path, kept so that every existing run keeps
  its substep count and ``meta["fastest_mode"]`` bit for bit.
* **largest** (above): the largest-magnitude eigenvalue only, by ARPACK (implicitly restarted
  Arnoldi) on a matrix similar to A: with M_f = L Lᵀ (L = diag(chol M, √Jm)), K̃ = L⁻¹ K_f L⁻ᵀ,
  D̃ = L⁻¹ D_f L⁻ᵀ and a scale s ≈ |λ|max, A ~ [[0, s I], [-K̃/s, -D̃]] (same eigenvalues; nearly normal
  for a lightly damped arm, so ARPACK's residual tolerance gives the eigenvalue to ~1e-14 relative).
  One Cholesky and a few triangular solves of size n per point, then O(n²) per Arnoldi step: a
  200-link chain sizes its step in about a second instead of minutes (tests/test_numerics.py).

For sizing a run's step (``fastest_mode(..., sample_time=T)``, what :class:`ClosedLoop` calls) neither is
needed at every configuration: a rigorous upper bound of |λ|max per point (:func:`magnitude_bounds`: one
Cholesky factor and one symmetric eigenvalue problem of size 2n, below; up to ``BOUND_MAX_JOINTS`` joints)
picks the point to compute (its |λ| by the path above is a
lower bound of the maximum), and only the points whose bound could still raise the substep count are
computed too (:func:`sizing_magnitude`; a batch of plants, :func:`flexarm.sim.simulate_batch`, in stacked
calls for all of them, :func:`sizing_magnitudes`, the link terms once per arm, :func:`linearised_stacks`).
The substep count is therefore the one of the max over all points, always; the reported |λ|max is the max
over the points computed (on every arm measured, the point of the largest bound is the point of the largest
|λ|: the same value bit for bit).

The bound. For an eigenpair (λ, x) of the quadratic problem (λ² M_f + λ D_f + K_f) x = 0 (the eigenvalues
of A) put m = x*M_f x > 0, d = x*D_f x, k = x*K_f x (real: M_f, D_f, K_f symmetric, ∂G/∂q a Hessian), so
m λ² + d λ + k = 0. With L Lᵀ = M_f, K̃ = L⁻¹ K_f L⁻ᵀ, D̃ = L⁻¹ D_f L⁻ᵀ, κ₊ = max(0, λmax(K̃)),
κ₋ = max(0, -λmin(K̃)), δ >= max |λ(D̃)| (the largest absolute row sum of D̃: D̃ is block diagonal, its
rotor block diag(Dm/Jm) exactly, so δ is the overdamped rotor pole's own rate where that one matters):

* λ not real: the roots of a real quadratic are conjugate, |λ|² = k/m <= κ₊;
* λ real: |λ| <= |d|/(2m) + √(d²/(4m²) + max(0, -k/m)) <= δ/2 + √(δ²/4 + κ₋)
  (for k >= 0 both real roots are <= |d|/m <= δ in magnitude),

so |λ|max <= max(√κ₊, δ/2 + √(δ²/4 + κ₋)) (times 1 + ``BOUND_MARGIN`` for the rounding). For a lightly
damped arm this is the undamped fastest frequency, 1e-6 (panda) to 6e-4 (one link) above |λ|max. Set-up
of the step over the 16 points (benchmarks/bench_perf.py, set-up table): panda 4.7 -> 1.6 ms, a 28-link
chain 166 -> 15 ms (one point computed instead of 16).

All of it runs with single-threaded BLAS (threadpoolctl): on a small shared machine a multi-threaded
OpenBLAS stalled a 28-joint set-up for seconds instead of tens of milliseconds (all eigenvalues at 16
points of that chain: 2.2 s with the BLAS's own threads, 0.17 s with one, measured under load).

The substep count is capped (``MAX_SUBSTEPS``, or ``max_substeps=`` of ``simulate``/``ClosedLoop``): a
plant whose fastest mode asks more steps per sample than the cap is a :class:`ConfigError` naming the
joint that carries that mode, and past ``STIFF_SUBSTEPS`` steps per sample a warning says the plant is
stiff for the sample time (a rotor inertia of 1e-9 kg m² on scara2 asks 15.6 million steps per sample).
"""

from __future__ import annotations

import contextlib
import functools
import warnings

import numpy as np
import scipy.linalg
import scipy.sparse.linalg

from flexarm.errors import ConfigError

#: RK4 step is chosen so that h·|λ|max <= RK4_STEP_FACTOR (RK4 is stable up to ~2.8; 0.5 keeps the
#: per-step error of the fastest mode around 1e-4 relative).
RK4_STEP_FACTOR = 0.5

#: up to this many joints the fastest mode is the max |λ| of all eigenvalues (the historical path)
EXACT_MODES_MAX_JOINTS = 32

#: default cap of RK4 substeps per sample (``max_substeps`` of simulate / ClosedLoop)
MAX_SUBSTEPS = 10_000

#: above this many substeps per sample a warning says the plant is stiff for the sample time
STIFF_SUBSTEPS = 100

#: the largest substep count the compiled step accepts (it refuses more, and any count < 1)
SUBSTEPS_CEILING = 2**31 - 1


@functools.cache
def _blas_controller():
    """threadpoolctl's controller of the BLAS libraries loaded now (numpy's and scipy's)."""
    from threadpoolctl import ThreadpoolController  # a dependency (pyproject.toml)

    return ThreadpoolController()


@contextlib.contextmanager
def one_blas_thread():
    """Run the block with single-threaded BLAS/LAPACK."""
    with _blas_controller().limit(limits=1, user_api="blas"):
        yield


def linearised_stack(plant, configurations) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(M_f, D_f, K_f), each (P, 2n, 2n), at rest at the P link configurations (P, n) [rad].

    The same matrices as :func:`flexarm.flexjoint.modes.linearized_matrices`, stacked; ∂G/∂q1 is
    Pinocchio's analytic gravity derivative (:meth:`RigidArm.gravity_derivative`)."""
    return _assemble(plant, *link_terms(plant.link_arm(), configurations))


def linearised_stacks(plants, configurations) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """:func:`linearised_stack` of every plant at the same configurations (P, n) [rad]: the link terms
    (:func:`link_terms`) computed once per link arm (plants made by ``replace`` share it), so the same
    matrices for a batch of plants that differ in their drives."""
    terms = {}  # id(arm) -> (arm, its terms): the arm is kept so that its id stays its own
    stacks = []
    for plant in plants:
        arm = plant.link_arm()
        if id(arm) not in terms:
            terms[id(arm)] = (arm, link_terms(arm, configurations))
        stacks.append(_assemble(plant, *terms[id(arm)][1]))
    return stacks


def link_terms(arm, configurations) -> tuple[np.ndarray, np.ndarray]:
    """(M(q1), ∂G/∂q1) (P, n, n) of the rigid link side at the P configurations (P, n) [rad] (Pinocchio's
    CRBA and analytic gravity derivative, :meth:`RigidArm.M`, :meth:`RigidArm.gravity_derivative`)."""
    n, P = arm.n, len(configurations)
    M, dG = np.empty((P, n, n)), np.empty((P, n, n))
    for i, q in enumerate(configurations):
        q = arm.check(q, "q1")
        M[i] = arm.M(q)
        dG[i] = arm.gravity_derivative(q)
    return M, dG


def _assemble(plant, M: np.ndarray, dG: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(M_f, D_f, K_f) (P, 2n, 2n) of ``plant`` from its link terms (P, n, n) (module docstring)."""
    n, P = plant.n, len(M)
    Mf, Df, Kf = np.zeros((P, 2 * n, 2 * n)), np.zeros((P, 2 * n, 2 * n)), np.zeros((P, 2 * n, 2 * n))
    Ks = np.diag(plant.stiffness)
    Df[:] = np.diag(np.concatenate([plant.link_damping, plant.motor_damping]))
    Mf[:, n:, n:] = np.diag(plant.rotor_inertia)
    Kf[:, :n, n:] = -Ks
    Kf[:, n:, :n] = -Ks
    Kf[:, n:, n:] = Ks
    Mf[:, :n, :n] = M
    Kf[:, :n, :n] = Ks + dG
    return Mf, Df, Kf


def exact_magnitudes(Mf: np.ndarray, Df: np.ndarray, Kf: np.ndarray) -> np.ndarray:
    """max |λ| [1/s] per point (P,) from all eigenvalues of the stacked state matrices A (P, 4n, 4n)."""
    P, m2 = Mf.shape[0], Mf.shape[1]
    A = np.zeros((P, 2 * m2, 2 * m2))
    A[:, :m2, m2:] = np.eye(m2)
    A[:, m2:, :m2] = -np.linalg.solve(Mf, Kf)
    A[:, m2:, m2:] = -np.linalg.solve(Mf, Df)
    return np.abs(np.linalg.eigvals(A)).max(axis=-1)


class _Scaled:
    """The state matrix of one point in the scaled coordinates of the module docstring, as an operator."""

    def __init__(self, Mf: np.ndarray, Df: np.ndarray, Kf: np.ndarray):
        m2 = Mf.shape[0]
        n = m2 // 2
        solve = scipy.linalg.solve_triangular
        L1 = np.linalg.cholesky(Mf[:n, :n])  # LinAlgError if M(q) is not positive definite
        r = 1.0 / np.sqrt(np.diag(Mf[n:, n:]))  # 1/√Jm
        self.L1, self.r, self.n, self.m2 = L1, r, n, m2
        # K̃ = L⁻¹ K_f L⁻ᵀ with L = diag(L1, √Jm) and K_f = [[K11, -Ks], [-Ks, Ks]] (Ks diagonal):
        # K̃ = [[L1⁻¹ K11 L1⁻ᵀ, L1⁻¹ (-Ks) diag(r)], [its transpose, diag(Ks r²)]]; D̃ = diag(L1⁻¹ D L1⁻ᵀ, Dm r²)
        # ((L1⁻¹ X) L1⁻ᵀ = (L1⁻¹ (L1⁻¹ X)ᵀ)ᵀ)
        self.K11 = solve(L1, solve(L1, Kf[:n, :n], lower=True).T, lower=True).T
        self.K12 = solve(L1, np.diag(Kf[:n, n:]) * r * np.eye(n), lower=True)
        self.k22 = np.diag(Kf[n:, n:]) * r * r
        D = np.diag(Df[:n, :n])
        self.D11 = solve(L1, solve(L1, np.diag(D), lower=True).T, lower=True).T if np.any(D) else None
        self.d22 = np.diag(Df[n:, n:]) * r * r
        self.s = float(np.sqrt(max(np.abs(np.diag(self.K11)).max(), self.k22.max(), 1e-300)))
        self._K12T = self.K12.T

    @property
    def K(self) -> np.ndarray:
        return np.block([[self.K11, self.K12], [self._K12T, np.diag(self.k22)]])

    @property
    def D(self) -> np.ndarray:
        n = self.n
        D11 = np.zeros((n, n)) if self.D11 is None else self.D11
        return np.block([[D11, np.zeros((n, n))], [np.zeros((n, n)), np.diag(self.d22)]])

    def matvec(self, z: np.ndarray) -> np.ndarray:
        z = np.asarray(z).ravel()
        n, m2, s = self.n, self.m2, self.s
        a1, a2, b1, b2 = z[:n], z[n:m2], z[m2:m2 + n], z[m2 + n:]
        out = np.empty(2 * m2, dtype=np.result_type(z, float))
        out[:m2] = s * z[m2:]
        link = self.K11 @ a1 + self.K12 @ a2
        out[m2:m2 + n] = -link / s if self.D11 is None else -link / s - self.D11 @ b1
        out[m2 + n:] = -(self._K12T @ a1 + self.k22 * a2) / s - self.d22 * b2
        return out

    def dense(self) -> np.ndarray:
        m2, s = self.m2, self.s
        A = np.zeros((2 * m2, 2 * m2))
        A[:m2, m2:] = s * np.eye(m2)
        A[m2:, :m2] = -self.K / s
        A[m2:, m2:] = -self.D
        return A

    def operator(self) -> scipy.sparse.linalg.LinearOperator:
        N = 2 * self.m2
        return scipy.sparse.linalg.LinearOperator((N, N), matvec=self.matvec, dtype=float)

    def motor_and_spring(self, phi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(q1, q2) (n,) complex of an eigenvector ``phi`` (4n,) given in the scaled coordinates."""
        n = self.n
        a = phi[:2 * n]
        q1 = scipy.linalg.solve_triangular(self.L1.T, a[:n], lower=False)  # a1 = L1ᵀ q1
        q2 = a[n:] * self.r  # a2 = √Jm q2
        return q1, q2


def _start_vector(N: int) -> np.ndarray:
    """A fixed, generic ARPACK start vector (reproducible runs; no symmetry of the arm can hide a mode)."""
    return np.random.default_rng(20240).standard_normal(N)


def largest_magnitude(Mf: np.ndarray, Df: np.ndarray, Kf: np.ndarray, *, vector: bool = False):
    """max |λ| [1/s] of one point's state matrix (Mf, Df, Kf each (2n, 2n)) from its largest-magnitude
    eigenvalue only (ARPACK on the scaled similar matrix, see the module docstring).

    With ``vector=True`` returns (|λ|, the eigenvector in the scaled coordinates (4n,), the operator).
    A point where ARPACK does not converge (or M is not positive definite) falls back to all eigenvalues
    of that point, with a warning."""
    try:
        op = _Scaled(Mf, Df, Kf)
        N = 2 * op.m2
        if N <= 16:  # ARPACK needs k + 1 < ncv <= N; this small, all eigenvalues cost nothing
            lam, vecs = np.linalg.eig(op.dense())
        else:
            lam, vecs = scipy.sparse.linalg.eigs(op.operator(), k=1, which="LM", v0=_start_vector(N), tol=0.0,
                                                 ncv=min(N, 24), maxiter=50 * N)
    except (np.linalg.LinAlgError, scipy.sparse.linalg.ArpackError) as exc:
        warnings.warn(f"flexarm: the largest-eigenvalue sizing of the RK4 step failed at one configuration "
                      f"({type(exc).__name__}: {exc}); using all eigenvalues there (slower)", RuntimeWarning,
                      stacklevel=3)
        mag = float(exact_magnitudes(Mf[None], Df[None], Kf[None])[0])
        return (mag, None, None) if vector else mag
    i = int(np.argmax(np.abs(lam)))
    mag = float(np.abs(lam[i]))
    return (mag, vecs[:, i], op) if vector else mag


def magnitudes(Mf: np.ndarray, Df: np.ndarray, Kf: np.ndarray, method: str = "auto") -> np.ndarray:
    """max |λ| [1/s] per point (P,) of the stacked (Mf, Df, Kf) (P, 2n, 2n); ``method`` "exact",
    "largest" or "auto" (exact up to ``EXACT_MODES_MAX_JOINTS`` joints), with single-threaded BLAS."""
    if method not in ("auto", "exact", "largest"):
        raise ConfigError(f"method must be 'auto', 'exact' or 'largest', got {method!r}")
    with one_blas_thread():
        return _magnitudes(Mf, Df, Kf, method)


def _magnitudes(Mf: np.ndarray, Df: np.ndarray, Kf: np.ndarray, method: str) -> np.ndarray:
    """:func:`magnitudes` without the thread limit (the caller holds it)."""
    if method == "exact" or (method == "auto" and Mf.shape[1] // 2 <= EXACT_MODES_MAX_JOINTS):
        return exact_magnitudes(Mf, Df, Kf)
    return np.array([largest_magnitude(Mf[i], Df[i], Kf[i]) for i in range(len(Mf))])


#: relative margin on :func:`magnitude_bounds` for the rounding of the Cholesky factor, the congruence and
#: the symmetric eigenvalues (each ~1e-15 relative; the bound only decides which points are computed)
BOUND_MARGIN = 1e-8

#: up to this many joints :func:`sizing_magnitude` uses the bound; above, its dense O(n³) eigenvalues cost
#: more than ARPACK at every point (measured on the chain of tests/test_numerics.py, 16 points: 40 links
#: 0.07 s against 0.32 s, 100 links 0.30 s against 0.51 s, 140 links 0.77 s against 0.73 s)
BOUND_MAX_JOINTS = 120

#: above this relative antisymmetric part of K̃ (∂G/∂q is a Hessian: measured ~1e-16) the bound is not
#: used and every point is computed
SYMMETRY_TOLERANCE = 1e-10


def magnitude_bounds(Mf: np.ndarray, Df: np.ndarray, Kf: np.ndarray) -> np.ndarray | None:
    """Upper bounds [1/s] of max |λ| per point (P,) of the stacked (Mf, Df, Kf) (P, 2n, 2n).

    max(√κ₊, δ/2 + √(δ²/4 + κ₋)) · (1 + ``BOUND_MARGIN``) from the extreme symmetric eigenvalues of
    K̃ = L⁻¹ K_f L⁻ᵀ and the largest absolute row sum δ of D̃ = L⁻¹ D_f L⁻ᵀ, L Lᵀ = M_f (the module
    docstring proves the bound).

    Returns
    -------
    ndarray or None
        The bounds; None when they cannot be trusted (M_f not positive definite, a non-finite entry, or
        K̃ not symmetric to ``SYMMETRY_TOLERANCE``): the caller computes every point then.
    """
    try:
        Linv = np.linalg.inv(np.linalg.cholesky(Mf))
    except np.linalg.LinAlgError:
        return None
    LinvT = np.swapaxes(Linv, -1, -2)
    K = Linv @ Kf @ LinvT
    D = Linv @ Df @ LinvT
    if not (np.all(np.isfinite(K)) and np.all(np.isfinite(D))):
        return None
    KT = np.swapaxes(K, -1, -2)
    scale = np.abs(K).max(axis=(-2, -1))
    if np.any(np.abs(K - KT).max(axis=(-2, -1)) > SYMMETRY_TOLERANCE * scale):
        return None
    k = np.linalg.eigvalsh(0.5 * (K + KT))
    d = np.abs(D).sum(axis=-1).max(axis=-1)  # >= max |λ(D̃)| (any induced norm bounds the spectral radius)
    kp, km = np.maximum(k[:, -1], 0.0), np.maximum(-k[:, 0], 0.0)
    return np.maximum(np.sqrt(kp), 0.5 * d + np.sqrt(0.25 * d * d + km)) * (1.0 + BOUND_MARGIN)


def substeps_for(sample_time: float, magnitude) -> np.ndarray:
    """ceil(T·|λ| / RK4_STEP_FACTOR), at least 1: the substep count :func:`substep_count` derives (elementwise)."""
    return np.maximum(1, np.ceil(sample_time * np.asarray(magnitude, float) / RK4_STEP_FACTOR))


def sizing_magnitude(Mf: np.ndarray, Df: np.ndarray, Kf: np.ndarray, sample_time: float,
                     method: str = "auto") -> tuple[float, int]:
    """The |λ| [1/s] that sizes the RK4 step over the stacked points (P, 2n, 2n), and how many points were
    computed (the rest are settled by :func:`magnitude_bounds`).

    The point of the largest bound is computed by ``method`` (:func:`magnitudes`), then every point whose
    bound asks more substeps than that value (:func:`substeps_for`). The result is the max over the points
    computed: <= the max over all points, with the same substep count (a point not computed has
    |λ| <= its bound, which asks no more substeps), and the max itself whenever the point of the largest
    bound is the point of the largest |λ|. Single-threaded BLAS; without usable bounds (or above
    ``BOUND_MAX_JOINTS`` joints) every point is computed."""
    if method not in ("auto", "exact", "largest"):
        raise ConfigError(f"method must be 'auto', 'exact' or 'largest', got {method!r}")
    with one_blas_thread():
        usable = len(Mf) > 1 and Mf.shape[1] // 2 <= BOUND_MAX_JOINTS
        bounds = magnitude_bounds(Mf, Df, Kf) if usable else None
        if bounds is None:
            return float(_magnitudes(Mf, Df, Kf, method).max()), len(Mf)
        top = int(np.argmax(bounds))
        lam = float(_magnitudes(Mf[top:top + 1], Df[top:top + 1], Kf[top:top + 1], method)[0])
        rest = np.flatnonzero(substeps_for(sample_time, bounds) > substeps_for(sample_time, lam))
        rest = rest[rest != top]
        if len(rest):
            lam = max(lam, float(_magnitudes(Mf[rest], Df[rest], Kf[rest], method).max()))
        return lam, 1 + len(rest)


def sizing_magnitudes(stacks, sample_time: float, method: str = "auto") -> list[tuple[float, int]]:
    """:func:`sizing_magnitude` of every stack (M_f, D_f, K_f) (P, 2n, 2n) in ``stacks``, with the bounds of
    all their points in one stacked call, the points of the largest bounds in one, and the other points that
    must be computed in one: the same per-matrix LAPACK calls (numpy's stacked linear algebra loops over the
    matrices), so the same values and counts bit for bit (tests/test_sizing.py). Stacks of different shapes,
    or bounds that cannot be trusted at some point, are sized one by one."""
    if method not in ("auto", "exact", "largest"):
        raise ConfigError(f"method must be 'auto', 'exact' or 'largest', got {method!r}")
    stacks = list(stacks)
    shapes = {stack[0].shape for stack in stacks}
    if len(stacks) < 2 or len(shapes) != 1:
        return [sizing_magnitude(*stack, sample_time, method=method) for stack in stacks]
    (P, m2, _), B = shapes.pop(), len(stacks)
    with one_blas_thread():
        big = [np.concatenate([stack[i] for stack in stacks]) for i in range(3)]
        bounds = magnitude_bounds(*big) if P > 1 and m2 // 2 <= BOUND_MAX_JOINTS else None
        if bounds is not None:
            bounds = bounds.reshape(B, P)
            tops = np.argmax(bounds, axis=1) + P * np.arange(B)
            lams = _magnitudes(big[0][tops], big[1][tops], big[2][tops], method)
            rests = []
            for b in range(B):
                rest = np.flatnonzero(substeps_for(sample_time, bounds[b]) > substeps_for(sample_time, lams[b]))
                rests.append(rest[rest != tops[b] - P * b] + P * b)
            every = np.concatenate(rests)
            more = _magnitudes(big[0][every], big[1][every], big[2][every], method) if len(every) else every
            out, i = [], 0
            for b, rest in enumerate(rests):
                lam = float(lams[b])
                if len(rest):
                    lam = max(lam, float(more[i:i + len(rest)].max()))
                    i += len(rest)
                out.append((lam, 1 + len(rest)))
            return out
    return [sizing_magnitude(*stack, sample_time, method=method) for stack in stacks]


def fastest_joint(plant, configuration) -> tuple[int, float]:
    """(index of the joint that carries the fastest mode at ``configuration`` (n,) [rad], its |λ| [1/s]).

    The joint whose spring and rotor hold the largest share of the mode's energy,
    ½ Ks_i |q2_i - q1_i|² + ½ Jm_i |λ q2_i|², in the mode's eigenvector. For a rigid plant (no springs):
    the joint with the largest local rate (D_i + Dm_i)/(M_ii + Jm_i)."""
    if getattr(plant, "rigid", False):
        arm = plant.link_arm()
        rate = (plant.link_damping + plant.motor_damping) / (np.diag(arm.M(configuration)) + plant.rotor_inertia)
        return int(np.argmax(rate)), float(plant.fastest_mode([configuration]))
    Mf, Df, Kf = linearised_stack(plant, [configuration])
    with one_blas_thread():
        mag, phi, op = largest_magnitude(Mf[0], Df[0], Kf[0], vector=True)
    if phi is None:  # the fallback path (rare): the joint with the largest local two-mass rate
        rate = plant.stiffness * (1.0 / np.diag(Mf[0])[:plant.n] + 1.0 / plant.rotor_inertia)
        return int(np.argmax(rate)), mag
    q1, q2 = op.motor_and_spring(phi)
    share = plant.stiffness * np.abs(q2 - q1) ** 2 + plant.rotor_inertia * (mag * np.abs(q2)) ** 2
    return int(np.argmax(share)), mag


def check_max_substeps(max_substeps) -> int:
    """``max_substeps`` as an int in [1, SUBSTEPS_CEILING]; ConfigError otherwise (booleans refused)."""
    ok = isinstance(max_substeps, (int, np.integer)) and not isinstance(max_substeps, (bool, np.bool_))
    if not ok or not 1 <= max_substeps <= SUBSTEPS_CEILING:
        raise ConfigError(f"max_substeps must be an integer in [1, {SUBSTEPS_CEILING}], got {max_substeps!r}")
    return int(max_substeps)


def substep_count(plant, sample_time: float, fastest: float, configurations, *, substeps=None,
                  max_substeps=MAX_SUBSTEPS, fastest_at=None, checked: bool = True) -> int:
    """RK4 substeps per sample: ``substeps`` if given, else ceil(T·|λ|max / RK4_STEP_FACTOR), capped.

    Parameters
    ----------
    plant : FlexibleJointArm or RigidPlant
        The plant (joint names and the joint that carries the fastest mode, for the messages).
    sample_time : float
        T [s].
    fastest : float
        |λ|max [1/s] over ``configurations`` (P, n) [rad].
    substeps : int, optional
        An explicit count (checked against the cap too).
    max_substeps : int
        The cap, default :data:`MAX_SUBSTEPS`; at most :data:`SUBSTEPS_CEILING`.
    fastest_at : callable, optional
        ``fastest_at(q) -> |λ|`` at one configuration, to find where the maximum is (error path only).
    checked : bool
        False for the adaptive reference integrator (the count is informative only: no cap, no warning).

    Raises ConfigError beyond the cap, naming the joint that carries the fastest mode, the rate
    T·|λ|max/RK4_STEP_FACTOR and what to change; warns (RuntimeWarning) above :data:`STIFF_SUBSTEPS`.
    """
    if not checked:
        return int(substeps) if substeps else max(1, int(np.ceil(sample_time * fastest / RK4_STEP_FACTOR)))
    cap = check_max_substeps(max_substeps)
    T = float(sample_time)
    if substeps:
        if substeps > cap:
            raise ConfigError(f"substeps = {substeps} exceeds max_substeps = {cap}: pass max_substeps={substeps} "
                              "to allow it")
        return int(substeps)
    if not np.isfinite(fastest):
        raise ConfigError(f"the linearised plant has a non-finite eigenvalue (|λ|max = {fastest}): check the "
                          "stiffness, rotor inertia and damping values")
    need = T * fastest / RK4_STEP_FACTOR  # a float: no integer can overflow here
    m = max(1, int(np.ceil(need))) if need <= cap else None
    if m is not None and m <= STIFF_SUBSTEPS:
        return m
    at = [fastest_at(q) for q in configurations] if fastest_at is not None and len(configurations) > 1 else [0]
    j, _ = fastest_joint(plant, configurations[int(np.argmax(at))])
    name = plant.arm.joint_names[j]
    spring = "" if getattr(plant, "rigid", False) else f"Ks = {plant.stiffness[j]:.4g} N m/rad, "
    carrier = (f"its fastest mode |λ|max = {fastest:.4g} 1/s (carried by joint {name!r}: {spring}"
               f"Jm = {plant.rotor_inertia[j]:.4g} kg m², Dm = {plant.motor_damping[j]:.4g} N m s/rad)")
    if m is None:
        raise ConfigError(
            f"the plant is too stiff for sample_time = {T:g} s: {carrier} asks T·|λ|max/{RK4_STEP_FACTOR} = "
            f"{need:.4g} RK4 substeps per sample, above max_substeps = {cap}: raise the rotor inertia or lower "
            f"the stiffness of {name!r}, shorten the sample time, or pass max_substeps= (each sample would "
            f"cost {need:.3g} plant steps)")
    warnings.warn(f"flexarm: the plant is stiff for sample_time = {T:g} s: {carrier} asks {m} RK4 substeps per "
                  f"sample (more than {STIFF_SUBSTEPS}): the run costs {m} plant steps per sample", RuntimeWarning,
                  stacklevel=4)
    return m
