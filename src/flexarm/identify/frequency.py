"""The motor-side-only route: Ks, Jm (and Dm, D, the link inertia seen) per joint from frequency responses.

Without link encoders the link equation (2.2.5) cannot be stacked sample by sample (:func:`flexible_ls`
needs q1); what the motor encoders and the motor torque do carry is the *motor receptance* of the arm at rest,
which the elastic joints shape with an anti-resonance and a resonance per joint. The route:

1. **Experiment** (:func:`run_frequency_experiment`): at each of a few configurations q0 the arm is held by
   PD + gravity on the motors (:class:`flexarm.control.PDGravity`, the law's gravity term pre-winds the
   springs, so the arm stays put) and a small periodic multisine r(t) (:func:`design_multisine`) is *added to
   the motor torques*. The joints are excited at once on interleaved frequency lines (joint j on the lines
   k ≡ j mod n of the period): at each line only one joint's r is non-zero. Logged: the motor encoders q2 and
   the torque u (measured through the currents, with noise); no link signal.
2. **Frequency responses** (:func:`frequency_response`): after the transient periods, the DFT over each
   period at the excited lines, averaged over the periods: Q2(ω_k) (n,) and U(ω_k) (n,) per line. Because r is
   periodic and identical in every period, the period average is the cross-spectrum with r, and
   Q2 = G(ω) U holds for the *plant* G (the indirect / joint input-output method of closed-loop
   identification: the feedback torque is part of the measured U, r is the instrument; the open-loop H1
   estimate S_uq2/S_uu would be biased by the feedback of the noise). The SISO ratio Q2_j/U_j at joint j's
   own lines is :attr:`FrequencyResponse.diagonal` (for plots and the starting values).
3. **Fit** (:func:`frequency_fit`): the linearised model at rest about q0 (the velocity terms of (2.2.5) are
   quadratic and vanish),

       M(q0) q̈1 + D q̇1 + K_g(q0) q1 + Ks (q1 - q2) = 0,          (2.2.5) linearised, K_g = ∂G/∂q(q0)
       Jm q̈2 + Dm q̇2 + Ks (q2 - q1) = u,                       (2.2.6)

   i.e. the motor receptance G(s) = Z(s)⁻¹ with Z(s) = Jm s² + Dm s + Ks - Ks (M s² + D s + K_g + Ks)⁻¹ Ks,
   is discretised exactly for the zero-order-held torque (G_d(z) = C (zI - A_d)⁻¹ B_d, A_d = e^{A T}) and
   fitted to every line of every configuration by weighted nonlinear least squares
   (``scipy.optimize.least_squares``, output error Q2 - G_d U per motor, each weighted by its standard
   deviation sqrt(σ_Q,i² + Σ_m |G_im|² σ_U,m²), the noise levels σ from the spread across the periods, G of
   the current estimate; each Ks first swept over 1/8 .. 8 × its start). Unknowns: Jm, Ks, Dm, D per joint
   (common to all configurations) and, with ``inertia="fit"`` (default), the whole link inertia matrix M(q0)
   of each configuration (started from the prior ``arm``; K_g comes from it).

   For one joint alone (n = 1, link inertia m) the receptance has the anti-resonance ω_a² = (Ks + K_g)/m and
   the resonance ω_r² ≈ Ks (1/m + 1/Jm) (K_g = 0: exactly), its mobility tends to 1/(Jm s) above the resonance,
   hence Jm from the asymptote and Ks = Jm (ω_r² - ω_a²), m = Ks/ω_a² (the starting values of the fit,
   from the diagonal responses); on a coupled arm the peaks of joint j also move with the other joints
   (M_ij ≠ 0, the other drives and their PD), which is why the fit is of the whole matrix model.

What is identifiable from motor data only (q2 and u, the arm at rest):

* **well** (the linearised model is exact for the small excitation; recovered to 1e-6 from the model's own
  responses, to < 1 % from 3 s per pose of realistic data): Jm and Ks per joint, and M(q0) at each
  configuration, the link inertia *seen* by the drives (its diagonal M_jj(q0) is the "link-side inertia seen"
  of each joint; with ``inertia="given"`` M is taken from ``arm`` instead, and an error in it goes into Ks);
* **poorly**: the dampings Dm and D (identifiable in the model, but they only widen lightly damped peaks:
  Dm ω is about 1 % of Jm ω² at the resonances, so the torque noise leaves them 10-50 % uncertain; returned,
  not part of the stated tolerances), and K_g (kept from the prior arm: it shifts the anti-resonances by
  K_g/Ks, below 1 % on the catalog arms);
* **not** from these experiments: the link base parameters π_b beyond M(q0) at the tested poses (no motion,
  so no gravity or Coriolis information), Coulomb friction (a small excitation at rest sticks or
  dithers, it is not linear), and anything about the link *position* (q1 is never measured; the static
  deflection Ks⁻¹G(q1) needs Ks from here and G from the rigid estimate of slow motions).

Combined with the rigid estimate of slow motions (motor data, quasi-static springs: the model (2.2.7) with
M(q) + Jm), the Jm of this route separates the rotor inertia from the link inertia.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.optimize
from threadpoolctl import threadpool_limits

from flexarm.errors import ConfigError
from flexarm.identify.data import IdentificationData
from flexarm.identify.estimators import Estimate
from flexarm.trajectories.base import TrajectoryReference

#: Default period of the multisine [s] (1 Hz resolution over all joints).
PERIOD = 1.0
#: Default number of periods: the first ``TRANSIENT`` are discarded.
PERIODS = 3
TRANSIENT = 1


# ---------------------------------------------------------------------------- excitation
@dataclass(frozen=True, eq=False)
class Multisine:
    """A periodic multisine torque per joint on interleaved DFT lines.

    Attributes
    ----------
    period : float
        [s], a whole number of samples.
    sample_time : float
        [s].
    lines : tuple of (L_j,) int arrays
        Joint j's DFT bins k (frequency k / period [Hz]); disjoint between joints.
    amplitudes : tuple of (L_j,) arrays
        Amplitude [N m] of each line.
    phases : tuple of (L_j,) arrays
        [rad].
    """

    period: float
    sample_time: float
    lines: tuple
    amplitudes: tuple
    phases: tuple

    @property
    def n(self) -> int:
        """Number of joints."""
        return len(self.lines)

    @property
    def samples(self) -> int:
        """Samples per period."""
        return round(self.period / self.sample_time)

    def frequencies(self, j: int) -> np.ndarray:
        """Joint j's excited frequencies [Hz]."""
        return np.asarray(self.lines[j], dtype=float) / self.period

    def signal(self, periods: float) -> np.ndarray:
        """r at t_k = k T for ``periods`` periods (plus the closing sample), shape (N, n) [N m]."""
        N = round(periods * self.samples) + 1
        t = np.arange(N) * self.sample_time
        out = np.zeros((N, self.n))
        for j in range(self.n):
            w = 2 * np.pi * self.frequencies(j)
            out[:, j] = np.cos(np.outer(t, w) + self.phases[j]) @ self.amplitudes[j]
        return out

    def as_dict(self) -> dict:
        """JSON-ready (lists): what :meth:`from_dict` reads back (``meta["frequency"]["multisine"]``)."""
        return {"period": self.period, "sample_time": self.sample_time,
                "lines": [np.asarray(x).tolist() for x in self.lines],
                "amplitudes": [np.asarray(x).tolist() for x in self.amplitudes],
                "phases": [np.asarray(x).tolist() for x in self.phases]}

    @classmethod
    def from_dict(cls, d: dict) -> Multisine:
        """The multisine of :meth:`as_dict`'s dict ``d``."""
        return cls(float(d["period"]), float(d["sample_time"]), tuple(np.asarray(x, int) for x in d["lines"]),
                   tuple(np.asarray(x, float) for x in d["amplitudes"]),
                   tuple(np.asarray(x, float) for x in d["phases"]))


def design_multisine(n: int, *, amplitude, f_min: float, f_max: float, period: float = PERIOD,
                     sample_time: float = 1e-3, seed: int = 0) -> Multisine:
    """Interleaved random-phase multisines: joint j on the bins k ≡ j (mod n) of [f_min, f_max].

    Parameters
    ----------
    n : int
        Joints.
    amplitude : float or (n,)
        RMS torque per joint [N m] (spread evenly over its lines).
    f_min, f_max : float
        Band [Hz], below the Nyquist frequency 1/(2T).
    period : float
        [s], a whole number of samples; the line spacing is n / period per joint.
    sample_time : float
        T [s].
    seed : int
        Phases (uniform random: crest factor about 3-4).
    """
    if not (0 < f_min < f_max < 0.5 / sample_time):
        raise ConfigError(f"the band must satisfy 0 < f_min < f_max < Nyquist {0.5 / sample_time} Hz, got "
                          f"[{f_min}, {f_max}]")
    Np = round(period / sample_time)
    if abs(Np * sample_time - period) > 1e-9 * period:
        raise ConfigError(f"period {period} s is not a whole number of samples of {sample_time} s")
    amp = np.broadcast_to(np.asarray(amplitude, dtype=float), (n,))
    k0, k1 = int(np.ceil(f_min * period)), int(np.floor(f_max * period))
    bins = np.arange(k0, k1 + 1)
    rng = np.random.default_rng(seed)
    lines, amps, phases = [], [], []
    for j in range(n):
        k = bins[(bins - k0) % n == j]
        if k.size == 0:
            raise ConfigError(f"no frequency line for joint {j}: widen the band or lengthen the period")
        lines.append(k)
        amps.append(np.full(k.size, amp[j] * np.sqrt(2.0 / k.size)))
        phases.append(rng.uniform(0, 2 * np.pi, k.size))
    return Multisine(float(period), float(sample_time), tuple(lines), tuple(amps), tuple(phases))


class Hold(TrajectoryReference):
    """The constant reference q1d(t) = q0 for ``duration`` [s] (all derivatives zero)."""

    def __init__(self, q0, duration: float):
        self.q0 = np.asarray(q0, dtype=float)
        self.n = self.q0.size
        self.duration = float(duration)

    def sample(self, ts):
        ts = np.atleast_1d(np.asarray(ts, dtype=float))
        z = np.zeros((ts.size, self.n))
        return {"q": np.tile(self.q0, (ts.size, 1)), "dq": z, "ddq": z, "d3q": z, "d4q": z}


class _Excited:
    """A law plus the tabulated torque r[k] at t_k = k T (the external excitation of the indirect method)."""

    def __init__(self, law, r: np.ndarray, sample_time: float):
        self.law, self.r, self.T = law, r, sample_time
        self.measures = law.measures
        self.max_sample_time = getattr(law, "max_sample_time", None)

    def reset(self, t0, y, ref):
        self.law.reset(t0, y, ref)

    def __call__(self, t, y, ref):
        k = min(round(t / self.T), len(self.r) - 1)
        return self.law(t, y, ref) + self.r[k]

    def internals(self):
        return {}

    def memory(self):
        return self.law.memory()

    def set_memory(self, z):
        self.law.set_memory(z)


def default_band(plant, configurations, sample_time: float) -> tuple[float, float]:
    """[f_min, f_max] [Hz]: from 0.3 × the lowest anti-resonance sqrt(Ks/M_jj) to 1.5 × the highest
    resonance sqrt(Ks (1/(M⁻¹)_jj⁻¹ + 1/Jm)) over the configurations, within [1 Hz, 0.45/T]."""
    lo, hi = np.inf, 0.0
    Ks, Jm = plant.stiffness, plant.rotor_inertia
    for q0 in configurations:
        M = plant.arm.M(q0)
        lo = min(lo, float(np.min(np.sqrt(Ks / np.diag(M)))))
        hi = max(hi, float(np.max(np.sqrt(Ks * (np.diag(np.linalg.inv(M)) + 1 / Jm)))))
    return max(1.0, 0.3 * lo / (2 * np.pi)), min(0.45 / sample_time, 1.5 * hi / (2 * np.pi))


def run_frequency_experiment(plant, configurations, *, multisine: Multisine | None = None, amplitude=None,
                             periods: int = PERIODS, transient: int = TRANSIENT, sample_time: float = 1e-3,
                             sensors=None, torque_noise=None, seed: int = 0) -> list[IdentificationData]:
    """The motor-side experiments of the frequency route on a simulated plant, one data set per configuration.

    Parameters
    ----------
    plant : FlexibleJointArm
        The truth.
    configurations : (c, n) array_like
        Poses q0 [rad] at which the arm is held.
    multisine : Multisine, optional
        Default :func:`design_multisine` over :func:`default_band` with ``amplitude``.
    amplitude : float or (n,), optional
        RMS excitation torque per joint [N m]; default 2 % of the URDF effort limit (10 × the default
        torque noise :func:`flexarm.identify.experiment.default_torque_noise`).
    periods, transient : int
        Periods simulated and, of them, the first discarded (the closed loop settling into the periodic state).
    sample_time : float
        T [s] of the law and the log.
    sensors : Sensors, optional
        Default :func:`~flexarm.identify.experiment.realistic_sensors` without link encoders.
    torque_noise : float or (n,), optional
        Std [N m] of the measured torque; default 0.2 % of the effort limit (0 with ideal sensors).
    seed : int

    Returns
    -------
    list of IdentificationData
        ``q2``, ``v2``, ``u`` only (no link signal); ``meta["frequency"]`` holds the configuration, the
        multisine (:meth:`Multisine.as_dict`) and the transient periods; ``meta["truth"]`` the plant's
        parameters.
    """
    from flexarm.control import PDGravity
    from flexarm.identify.experiment import default_torque_noise, realistic_sensors, run_experiment

    if plant.__class__.__name__ != "FlexibleJointArm":
        raise ConfigError(f"run_frequency_experiment needs a FlexibleJointArm, got {type(plant).__name__}")
    Q = np.atleast_2d(np.asarray(configurations, dtype=float))
    if Q.shape[1] != plant.n:
        raise ConfigError(f"configurations must have shape (c, {plant.n}), got {Q.shape}")
    if int(periods) != periods or int(transient) != transient or not 0 <= transient < periods:
        raise ConfigError(f"need integers 0 <= transient < periods, got transient={transient}, periods={periods}")
    if multisine is None:
        amp = 10.0 * default_torque_noise(plant) if amplitude is None else amplitude
        f_min, f_max = default_band(plant, Q, sample_time)
        multisine = design_multisine(plant.n, amplitude=amp, f_min=f_min, f_max=f_max, sample_time=sample_time,
                                     seed=seed)
    elif abs(multisine.sample_time - sample_time) > 1e-12:
        raise ConfigError(f"the multisine is sampled at {multisine.sample_time} s, the experiment at {sample_time} s")
    r = multisine.signal(periods)
    duration = periods * multisine.period
    out = []
    for c, q0 in enumerate(Q):
        ref = Hold(q0, duration)
        law = _Excited(PDGravity.default(plant, sample_time=sample_time, reference=ref), r, sample_time)
        sens = realistic_sensors(plant, seed=seed + c, link_encoders=False) if sensors is None else sensors
        d = run_experiment(plant, ref, law=law, sample_time=sample_time, sensors=sens, torque_noise=torque_noise,
                           link_encoders=False, duration=duration, seed=seed + 31 * c)
        d.meta["frequency"] = {"configuration": q0.tolist(), "multisine": multisine.as_dict(),
                               "transient": int(transient)}
        d.meta["source"] = f"simulated frequency experiment: {plant.name} at q0 = {np.round(q0, 4).tolist()}"
        out.append(d)
    return out


# ---------------------------------------------------------------------------- frequency responses
@dataclass(frozen=True, eq=False)
class FrequencyResponse:
    """The period-averaged spectra of one experiment at its excited lines.

    Attributes
    ----------
    configuration : (n,)
        q0 [rad].
    frequency : (L,)
        Every excited line [Hz], sorted.
    joint : (L,) int
        The joint excited at each line.
    U, Q2 : (L, n) complex
        Period-averaged DFT of the motor torques [N m] and motor positions [rad] at the lines.
    U_std, Q2_std : (L, n)
        Standard deviations of those averages (from the spread across the periods, / sqrt(P)).
    periods : int
        Periods averaged.
    sample_time : float
    """

    configuration: np.ndarray
    frequency: np.ndarray
    joint: np.ndarray
    U: np.ndarray
    Q2: np.ndarray
    U_std: np.ndarray
    Q2_std: np.ndarray
    periods: int
    sample_time: float

    def diagonal(self, j: int) -> tuple[np.ndarray, np.ndarray]:
        """(f [Hz], Q2_j / U_j) at joint j's own lines: the SISO motor receptance of joint j with the other
        joints under their PD [rad/(N m)]."""
        m = self.joint == j
        return self.frequency[m], self.Q2[m, j] / self.U[m, j]


def frequency_response(data: IdentificationData, multisine: Multisine | None = None,
                       transient: int | None = None) -> FrequencyResponse:
    """Period-averaged spectra of a frequency experiment (module docstring, step 2).

    Parameters
    ----------
    data : IdentificationData
        Needs ``q2``, ``u`` sampled at the multisine's rate, starting at the excitation's t = 0.
    multisine, transient : optional
        Default from ``data.meta["frequency"]`` (:func:`run_frequency_experiment`'s).
    """
    meta = data.meta.get("frequency", {})
    if multisine is None:
        if "multisine" not in meta:
            raise ConfigError("frequency_response needs the multisine (meta['frequency'] of "
                              "run_frequency_experiment, or pass multisine=)")
        multisine = Multisine.from_dict(meta["multisine"])
    transient = int(meta.get("transient", TRANSIENT) if transient is None else transient)
    if abs(data.sample_time - multisine.sample_time) > 1e-9 * multisine.sample_time:
        raise ConfigError(f"data sampled at {data.sample_time} s, multisine at {multisine.sample_time} s")
    Np = multisine.samples
    P = data.N // Np - transient
    if P < 1:
        raise ConfigError(f"the data ({data.N} samples) hold fewer than {transient + 1} periods of {Np} samples")
    sl = slice(transient * Np, (transient + P) * Np)

    def spectra(x):
        X = np.fft.rfft(x[sl].reshape(P, Np, -1), axis=1) * (2.0 / Np)  # (P, bins, n): amplitude spectra
        return X

    Uf, Qf = spectra(data.u), spectra(data.q2)
    bins = np.concatenate(multisine.lines)
    joint = np.concatenate([np.full(len(k), j) for j, k in enumerate(multisine.lines)])
    order = np.argsort(bins)
    bins, joint = bins[order], joint[order]
    U, Q2 = Uf[:, bins].mean(axis=0), Qf[:, bins].mean(axis=0)
    sd = (lambda X: np.std(X[:, bins], axis=0, ddof=1) / np.sqrt(P)) if P > 1 else (lambda X: np.zeros(X.shape[1:]))
    q0 = np.asarray(meta.get("configuration", np.full(data.n, np.nan)), dtype=float)
    return FrequencyResponse(q0, bins / multisine.period, joint, U, Q2, sd(Uf), sd(Qf), P, data.sample_time)


# ---------------------------------------------------------------------------- the model
def _phi(lam: np.ndarray, T: float) -> np.ndarray:
    """(e^{λT} - 1)/λ, = T at λ = 0 (the zero-order-hold input integral of one mode)."""
    x = lam * T
    small = np.abs(x) < 1e-8
    return np.where(small, T * (1 + x / 2), np.expm1(np.where(small, 1.0, x)) / np.where(small, 1.0, lam))


def receptance(M, Kg, Ks, Jm, Dm, D, frequency, sample_time: float | None) -> np.ndarray:
    """The motor receptance q2/u of the linearised model (module docstring, step 3), (L, n, n) [rad/(N m)].

    Modal form: A = V Λ V⁻¹ of the continuous state matrix (x = (q1, q̇1, q2, q̇2)); continuous
    G(jω) = C V (jω - Λ)⁻¹ V⁻¹ B, zero-order-hold G_d(e^{jωT}) = C V diag(φ_m / (e^{jωT} - e^{λ_m T})) V⁻¹ B with
    φ_m = (e^{λ_m T} - 1)/λ_m (exact for a torque held over each sample, diagonalisable A).

    Parameters
    ----------
    M, Kg : (n, n)
        Link inertia [kg m²] and gravity stiffness ∂G/∂q [N m/rad] at the pose.
    Ks, Jm, Dm, D : (n,)
        [N m/rad], [kg m²], [N m s/rad], [N m s/rad].
    frequency : (L,)
        [Hz].
    sample_time : float or None
        The zero-order-hold discretisation for T [s]; None: the continuous G(jω).
    """
    Ks, Jm, Dm, D = (np.asarray(x, dtype=float) for x in (Ks, Jm, Dm, D))
    n = len(Ks)
    Mi = np.linalg.inv(M)
    Kd = np.diag(Ks)
    A = np.zeros((4 * n, 4 * n))  # x = (q1, q̇1, q2, q̇2)
    i0, i1, i2, i3 = (slice(k * n, (k + 1) * n) for k in range(4))
    A[i0, i1] = A[i2, i3] = np.eye(n)
    A[i1, i0] = -Mi @ (Kg + Kd)
    A[i1, i1] = -Mi * D[None, :]
    A[i1, i2] = Mi * Ks[None, :]
    A[i3, i0] = Kd / Jm[:, None]
    A[i3, i2] = -Kd / Jm[:, None]
    A[i3, i3] = -np.diag(Dm / Jm)
    B = np.zeros((4 * n, n))
    B[i3] = np.diag(1.0 / Jm)
    w = 2 * np.pi * np.asarray(frequency, dtype=float)
    lam, V = np.linalg.eig(A)
    CV = V[i2]  # (n, 4n): the q2 rows
    WB = np.linalg.solve(V, B)  # (4n, n)
    if sample_time is None:
        d = 1.0 / (1j * w[:, None] - lam[None, :])
    else:
        T = float(sample_time)
        d = _phi(lam, T)[None, :] / (np.exp(1j * w * T)[:, None] - np.exp(lam * T)[None, :])
    residues = (CV[:, None, :] * WB.T[None, :, :]).reshape(n * n, 4 * n)  # R_ij,m = (CV)_im (V⁻¹B)_mj
    return (d @ residues.T).reshape(len(w), n, n)


@dataclass(frozen=True)
class _Layout:
    n: int
    configs: int
    fit_inertia: bool

    @property
    def tri(self):
        return np.triu_indices(self.n)

    def size(self):
        return 4 * self.n + (self.configs * len(self.tri[0]) if self.fit_inertia else 0)

    def unpack(self, x, scale, M_prior):
        n = self.n
        Jm = np.exp(x[:n]) * scale["Jm"]
        Ks = np.exp(x[n:2 * n]) * scale["Ks"]
        Dm = x[2 * n:3 * n] * scale["Dm"]
        D = x[3 * n:4 * n] * scale["D"]
        Ms = []
        off = 4 * n
        iu = self.tri
        for c in range(self.configs):
            if self.fit_inertia:
                k = len(iu[0])
                S = np.zeros((n, n))
                S[iu] = x[off:off + k]
                S = S + np.triu(S, 1).T
                Ms.append(M_prior[c] + S * scale["M"][c])
                off += k
            else:
                Ms.append(M_prior[c])
        return Jm, Ks, Dm, D, Ms


def _starting_values(responses, M_prior, Kg) -> dict:
    """Per joint Jm, Ks from the diagonal responses (two-mass relations of the module docstring), median over
    the configurations."""
    n = responses[0].U.shape[1]
    Jm, Ks = np.zeros((len(responses), n)), np.zeros((len(responses), n))
    for c, fr in enumerate(responses):
        for j in range(n):
            f, g = fr.diagonal(j)
            w = 2 * np.pi * f
            mob = np.abs(g) * w ** 2  # |G| ω²: 1/(Jm + m) low, a dip at ω_a, a peak at ω_r, -> 1/Jm high
            top = max(3, len(f) // 10)
            Jm[c, j] = 1.0 / np.median(mob[-top:])
            ia = int(np.argmin(mob))
            ir = ia + int(np.argmax(mob[ia:]))
            wa, wr = w[ia], w[ir]
            ks = Jm[c, j] * (wr ** 2 - wa ** 2)
            if not np.isfinite(ks) or ks <= 0:
                ks = (M_prior[c][j, j]) * wa ** 2 - Kg[c][j, j]
            Ks[c, j] = max(ks, 1e-6)
    return {"Jm": np.median(Jm, axis=0), "Ks": np.median(Ks, axis=0)}


def frequency_fit(data, arm, *, inertia: str = "fit", responses=None, start: dict | None = None,
                  max_nfev: int = 200) -> Estimate:
    """Ks, Jm, Dm (and D, M(q0)) per joint from motor-side frequency experiments (module docstring).

    Parameters
    ----------
    data : IdentificationData or sequence of them
        The experiments of :func:`run_frequency_experiment` (or a real arm's with ``meta["frequency"]``:
        ``configuration`` q0 (n,) [rad], ``multisine`` (:meth:`Multisine.as_dict`), ``transient``), one per
        configuration; only ``q2`` and ``u`` are used.
    arm : RigidArm
        The prior link model (e.g. the rigid estimate of slow motions, or the URDF): M(q0) as the starting
        value (``inertia="fit"``) or as known (``"given"``), and K_g(q0) = ∂G/∂q(q0).
    inertia : "fit" or "given"
        Fit the link inertia matrix of every configuration, or take the arm's.
    responses : sequence of FrequencyResponse, optional
        Precomputed :func:`frequency_response` of ``data``.
    start : dict, optional
        Starting ``Jm``, ``Ks`` (n,); default from the diagonal responses (anti-resonance, resonance and
        high-frequency asymptote of each joint).
    max_nfev : int
        Function evaluations of each least-squares stage.

    Returns
    -------
    Estimate
        Groups ``stiffness`` Ks [N m/rad], ``rotor_inertia`` Jm [kg m²], ``motor_damping`` Dm and
        ``link_damping`` D [N m s/rad] (D poorly determined: see the module docstring), with standard
        deviations from the Jacobian at the optimum (σ̂² (JᵀJ)⁻¹); method ``"frequency"``; ``settings``:
        ``link_inertia`` (per configuration the fitted M(q0) (n, n)), ``link_inertia_seen`` (its diagonal),
        ``configurations``, ``residual_rms`` (weighted, ≈ 1 when the fit is at the noise level), ``status``.
    """
    data = [data] if isinstance(data, IdentificationData) else list(data)
    if not data:
        raise ConfigError("frequency_fit needs at least one frequency experiment")
    if inertia not in ("fit", "given"):
        raise ConfigError(f"inertia must be 'fit' or 'given', got {inertia!r}")
    for d in data:
        d.check_joints(arm.joint_names)
    responses = [frequency_response(d) for d in data] if responses is None else list(responses)
    n, T = arm.n, responses[0].sample_time
    M_prior, Kg = [], []
    for fr in responses:
        if not np.all(np.isfinite(fr.configuration)):
            raise ConfigError("frequency_fit needs the configuration q0 of every experiment (meta['frequency'])")
        M_prior.append(arm.M(fr.configuration))
        Kg.append(arm.gravity_derivative(fr.configuration))
    st = _starting_values(responses, M_prior, Kg) if start is None else \
        {k: np.broadcast_to(np.asarray(start[k], float), (n,)).copy() for k in ("Jm", "Ks")}
    zeta = 0.02
    scale = {"Jm": st["Jm"], "Ks": st["Ks"], "Dm": 2 * zeta * np.sqrt(st["Ks"] * st["Jm"]),
             "D": 2 * zeta * np.sqrt(st["Ks"] * np.array([np.mean([M[j, j] for M in M_prior]) for j in range(n)])),
             "M": [np.sqrt(np.outer(np.diag(M), np.diag(M))) * 0.1 for M in M_prior]}

    # the noise per channel: white, so one level per motor and experiment (the median over the lines of the
    # spread across the periods); the standard deviation of Q2 - G U at a line is then
    # sqrt(σ_Q,i² + Σ_m |G_im|² σ_U,m²), with G of the current estimate (re-weighted after each solve)
    noise = [(np.median(fr.U_std, axis=0), np.median(fr.Q2_std, axis=0)) for fr in responses]

    def make_weights(x, layout):
        Jm, Ks, Dm, D, Ms = layout.unpack(x, scale, M_prior)
        out = []
        for c, fr in enumerate(responses):
            G = receptance(Ms[c], Kg[c], Ks, Jm, Dm, D, fr.frequency, T)
            su, sq = noise[c]
            var = sq[None, :] ** 2 + (np.abs(G) ** 2) @ (su ** 2)
            # floors: noiseless data (1e-4 of the largest |Q2| of the line: a relative floor per motor would
            # weigh a coupling response that crosses zero without bound) and 1e-9 of the experiment's largest
            sig = np.maximum(np.sqrt(var), 1e-4 * np.abs(fr.Q2).max(axis=1, keepdims=True))
            out.append(1.0 / np.maximum(sig, 1e-9 * np.abs(fr.Q2).max()))
        return out

    def residual_of(x, layout, weights, c):
        Jm, Ks, Dm, D, Ms = layout.unpack(x, scale, M_prior)
        fr = responses[c]
        G = receptance(Ms[c], Kg[c], Ks, Jm, Dm, D, fr.frequency, T)
        e = (fr.Q2 - np.einsum("lij,lj->li", G, fr.U)) * weights[c]
        return np.concatenate([e.real.ravel(), e.imag.ravel()])

    def residual(x, layout, weights):
        return np.concatenate([residual_of(x, layout, weights, c) for c in range(len(responses))])

    def jacobian(x, layout, weights):
        # forward differences (the step of scipy's "2-point"); the inertia of pose c moves only pose c's rows
        base = [residual_of(x, layout, weights, c) for c in range(len(responses))]
        edges = np.cumsum([0] + [len(b) for b in base])
        J = np.zeros((edges[-1], x.size))
        per = len(layout.tri[0])
        for k in range(x.size):
            h = np.sqrt(np.finfo(float).eps) * max(1.0, abs(x[k]))
            xk = x.copy()
            xk[k] += h
            poses = range(len(responses)) if k < 4 * n else [(k - 4 * n) // per]
            for c in poses:
                J[edges[c]:edges[c + 1], k] = (residual_of(xk, layout, weights, c) - base[c]) / h
        return J

    # stage 1: the drives with the prior inertia; stage 2 (inertia="fit"): everything
    lay1 = _Layout(n, len(responses), False)
    x = np.concatenate([np.zeros(2 * n), np.ones(2 * n)])
    lb = np.concatenate([np.full(2 * n, -np.inf), np.zeros(2 * n)])
    nfev = 0
    # the drives with the prior inertia, re-weighted once with that estimate's G: twice the drives
    # (``inertia="given"``) or the drives then everything (``"fit"``)
    stages = [lay1, _Layout(n, len(responses), inertia == "fit")]
    # the peak picks of the starting values can be far off on a coupled arm (a joint's first dip may be another
    # joint's mode): per joint, the stiffness is first swept over a factor 1/8 .. 8 of its start, keeping the
    # value of least cost (two sweeps over the joints), before the local solves
    weights = make_weights(x, lay1)
    grid = np.log(2.0) * np.arange(-6, 7) / 2.0
    with threadpool_limits(1):
        for _ in range(2):
            for j in range(n):
                costs = []
                for g in grid:
                    xt = x.copy()
                    xt[n + j] += g
                    costs.append(float(np.sum(residual(xt, lay1, weights) ** 2)))
                x[n + j] += grid[int(np.argmin(costs))]
            weights = make_weights(x, lay1)
    for layout in stages:
        if layout.size() > x.size:
            x = np.concatenate([x, np.zeros(layout.size() - x.size)])
            lb = np.concatenate([lb, np.full(layout.size() - lb.size, -np.inf)])
        weights = make_weights(x, layout)
        with threadpool_limits(1):  # small dense products: BLAS threads only contend
            sol = scipy.optimize.least_squares(residual, x, jac=jacobian, args=(layout, weights),
                                               bounds=(lb, np.inf), max_nfev=max_nfev, method="trf")
        x, nfev = sol.x, nfev + sol.nfev
    Jm, Ks, Dm, D, Ms = layout.unpack(sol.x, scale, M_prior)
    # standard deviations from the Jacobian (in the fitted variables, then to the physical ones)
    J = np.asarray(sol.jac)
    dof = max(len(sol.fun) - J.shape[1], 1)
    s2 = float(sol.fun @ sol.fun) / dof
    with threadpool_limits(1):
        _, sv, Vt = np.linalg.svd(J, full_matrices=False)
    keep = sv > sv[0] * 1e-12
    sd = np.sqrt(s2 * np.sum((Vt[keep] / sv[keep, None]) ** 2, axis=0))  # sqrt diag of σ̂² (JᵀJ)⁺
    std = np.concatenate([Jm * sd[:n], Ks * sd[n:2 * n], scale["Dm"] * sd[2 * n:3 * n], scale["D"] * sd[3 * n:4 * n]])
    values = np.concatenate([Ks, Jm, Dm, D])
    std = np.concatenate([std[n:2 * n], std[:n], std[2 * n:3 * n], std[3 * n:4 * n]])
    groups = ("stiffness", "rotor_inertia", "motor_damping", "link_damping")
    prefix = {"stiffness": "Ks", "rotor_inertia": "Jm", "motor_damping": "Dm", "link_damping": "D"}
    names = tuple(f"{prefix[g]}{j + 1}" for g in groups for j in range(n))
    glist = tuple(g for g in groups for _ in range(n))
    cond = float(sv[0] / sv[-1]) if sv[-1] > 0 else float("inf")
    settings = {"configurations": [fr.configuration.tolist() for fr in responses], "inertia": inertia,
                "link_inertia": [M.tolist() for M in Ms], "link_inertia_seen": [np.diag(M).tolist() for M in Ms],
                "residual_rms": float(np.sqrt(np.mean(sol.fun ** 2))), "status": "ok" if sol.success else sol.message,
                "lines": int(sum(len(fr.frequency) for fr in responses)), "periods": responses[0].periods,
                "start": {k: v.tolist() for k, v in st.items()}, "evaluations": int(nfev)}
    return Estimate(names, glist, values, std, "frequency", {}, cond,
                    int(sum(d.N for d in data)), settings=settings)


def default_configurations(arm, count: int = 2, *, seed: int = 0) -> np.ndarray:
    """``count`` poses for the frequency experiments, (count, n) [rad]: uniform in the middle half of each joint's
    position range (at most ±1.5 rad about its centre), seeded; the joints then couple differently at each."""
    lo, hi = (np.asarray(x, dtype=float) for x in arm.position_limits)
    lo = np.where(np.isfinite(lo), lo, -np.pi)
    hi = np.where(np.isfinite(hi), hi, np.pi)
    mid, half = 0.5 * (lo + hi), np.minimum(0.25 * (hi - lo), 1.5)
    rng = np.random.default_rng(seed)
    return mid + half * rng.uniform(-1.0, 1.0, (int(count), arm.n))


def save_experiment(data: IdentificationData, path) -> list:
    """Write one frequency experiment: the signals as :meth:`IdentificationData.save` (``path``, ``.csv`` or
    ``.parquet``) and ``meta["frequency"]`` (pose q0, multisine, transient periods) as the JSON sidecar
    ``<stem>.frequency.json`` beside it, which :func:`load_experiment` reads back.

    Parameters
    ----------
    data : IdentificationData
        With ``meta["frequency"]`` (:func:`run_frequency_experiment`'s, or filled in for a real log).
    path : str or path-like
        The data file.

    Returns
    -------
    list of pathlib.Path
        The data file and the sidecar.
    """
    import json
    from pathlib import Path

    from flexarm._io import atomic_write

    if "frequency" not in data.meta:
        raise ConfigError("save_experiment needs meta['frequency'] (configuration, multisine, transient)")
    path = Path(path)
    written = data.save(path)
    side = path.with_name(path.stem + ".frequency.json")
    return [written, atomic_write(side, json.dumps(data.meta["frequency"], indent=1) + "\n")]


def load_experiment(path, joint_names) -> IdentificationData:
    """Read a frequency experiment written by :func:`save_experiment` (or by hand: a data file with the columns
    of :mod:`flexarm.identify.data`, ``q2_<joint>`` and ``u_<joint>`` at least, and its sidecar
    ``<stem>.frequency.json`` = {"configuration": q0 (n,) [rad], "multisine": :meth:`Multisine.as_dict`,
    "transient": periods to discard}; the first sample is the multisine's t = 0).

    Parameters
    ----------
    path : str or path-like
        The data file.
    joint_names : sequence of str
        The arm's joints.

    Returns
    -------
    IdentificationData
        With ``meta["frequency"]`` from the sidecar.
    """
    import json
    from pathlib import Path

    from flexarm.identify.data import load

    path = Path(path)
    side = path.with_name(path.stem + ".frequency.json")
    if not side.is_file():
        raise ConfigError(f"{path.name}: a frequency experiment needs its sidecar {side.name} (pose, multisine, "
                          "transient periods; flexarm.identify.frequency.save_experiment writes both)")
    try:
        spec = json.loads(side.read_text())
        Multisine.from_dict(spec["multisine"])
        q0 = np.asarray(spec["configuration"], dtype=float)
    except (ValueError, KeyError, TypeError) as exc:
        raise ConfigError(f"{side.name}: not a frequency-experiment description "
                          f"({type(exc).__name__}: {exc})") from None
    if q0.shape != (len(joint_names),):
        raise ConfigError(f"{side.name}: configuration has {q0.size} values for {len(joint_names)} joints")
    data = load(path, joint_names=joint_names)
    data.meta["frequency"] = spec
    return data
