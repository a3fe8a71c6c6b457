"""Classical baselines that measure only the motors: the motor-side PD of 5.7 and PD with gravity
compensation (Tomei 1991)."""

from __future__ import annotations

import numpy as np

from flexarm.control._common import Law, dot_rows, gain
from flexarm.errors import ConfigError
from flexarm.protocols import CompiledLaw


class MotorPD(Law):
    """Local motor PD of section 5.7, item 1:  u_i = K_pi (q1d_i G_i - q_mi) + K_vi (q̇1d_i G_i - q̇_mi).

    With q_m = G q2 this is u = G K_p (q1d - q2) + G K_v (q̇1d - q̇2). The thesis leaves the torque's
    side ambiguous; flexarm reads u as the link-level torque of (2.2.6) (the same u every chapter
    uses), so the link-level gains are G·K_p and G·K_v. (The other reading, u as motor-shaft torque,
    multiplies by G once more: G² K_v = 2e4 N m s/rad on joint 1 of the SCARA, which a 2 ms sample
    cannot carry since T·G²K_v/Jm ≈ 22 > 2: see tests/test_analysis.py.)

    Parameters
    ----------
    model : FlexibleJointArm
        Only its gear ratios are used.
    kp, kv : float or (n,)
        Motor-side gains K_p [N m/rad of motor angle], K_v [N m s/rad]; thesis: K_p = 100, K_v = 2.
    """

    measures = frozenset({"q2", "v2"})

    def __init__(self, model, kp=100.0, kv=2.0):
        if model.gear_ratio is None:
            raise ConfigError("MotorPD needs the model's gear_ratio (q_m = G_r q2)")
        self.kp_link = model.gear_ratio * gain(kp, model, "kp")
        self.kv_link = model.gear_ratio * gain(kv, model, "kv", positive=False)

    @classmethod
    def default(cls, model, *, sample_time: float, reference, bandwidth: float | None = None) -> MotorPD:
        """Motor PD designed from the model (:func:`flexarm.control.defaults.joint_design`).

        Link-level gains K_p,i = J_i ω_i², K_v,i = min(2 J_i ω_i, K_v sampled cap) (ζ = 1 where the cap does
        not bind, J_i = max M_ii(q1d) + Jm_i along the reference, ω_i below the sampling limit and 0.3 × the
        joint's locked-rotor frequency, this law ignoring the flexibility, and above the gravity floor:
        :func:`flexarm.control.defaults.joint_design` with ``motor_pd``), passed motor-side (divided by the
        gear ratio G_i).

        Parameters
        ----------
        model : FlexibleJointArm
            Needs ``gear_ratio``.
        sample_time : float
            T [s].
        reference : Reference
            q1d(t) (n joints).
        bandwidth : float, optional
            The fastest joint's bandwidth [rad/s]; None: derived.
        """
        from flexarm.control.defaults import attach, joint_design

        if getattr(model, "gear_ratio", None) is None:
            raise ConfigError("MotorPD.default needs the model's gear_ratio (q_m = G_r q2)")
        d = joint_design(model, sample_time=sample_time, reference=reference, bandwidth=bandwidth,
                         flexible_aware=False, motor_pd=True)
        return attach(cls(model, kp=d.kp / model.gear_ratio, kv=d.kv / model.gear_ratio), d)

    def __call__(self, t, y, ref):
        return self.kp_link * (ref.q - y.q2) + self.kv_link * (ref.dq - y.v2)

    @staticmethod
    def batched(laws, t, y, ref) -> np.ndarray:
        """B motor PD laws at once (:func:`flexarm.sim.simulate_batch`'s lockstep loop): ``y.q2``, ``y.v2``
        (B, n) [rad, rad/s], the gains stacked; row b is ``laws[b](t, y_b, ref)`` bit for bit (elementwise).

        Returns
        -------
        (B, n) ndarray
            Motor torques [N m].
        """
        kp = np.stack([law.kp_link for law in laws])
        kv = np.stack([law.kv_link for law in laws])
        return kp * (ref.q - y.q2) + kv * (ref.dq - y.v2)

    def compiled(self) -> CompiledLaw | None:
        """The simulator's ``motor_pd`` kernel with g1 = G K_p, g2 = G K_v (None for a subclass, which may
        change ``__call__``)."""
        if type(self) is not MotorPD:
            return None
        zero = np.zeros_like(self.kp_link)
        return CompiledLaw("motor_pd", (self.kp_link, self.kv_link, zero, zero))


class PDGravity(Law):
    """PD on the motor with gravity compensation at the desired link position (Tomei 1991):

        q2d = q1d + Ks⁻¹ G(q1d),  q̇2d = q̇1d + Ks⁻¹ ∂G/∂q(q1d) q̇1d,
        u   = K_p (q2d - q2) + K_v (q̇2d - q̇2) + G(q1d).

    At rest on q1d the motor holds the link exactly against gravity (the spring is pre-wound by
    Ks⁻¹G). Gains are link level [N m/rad, N m s/rad]. Only motor signals are measured.
    """

    measures = frozenset({"q2", "v2"})

    def __init__(self, model, kp, kv):
        self.model = model
        self.kp = gain(kp, model, "kp")
        self.kv = gain(kv, model, "kv", positive=False)
        # expanded once: u = Kp(q1d - q2) + Kv(q̇1d - q̇2) + (1 + Kp/Ks) G + (Kv/Ks) ∂G/∂q q̇1d; the mat-vec is
        # summed column by column from the left (a cumulative sum), the order the compiled kernel uses too
        self._c_g = 1.0 + self.kp / model.stiffness
        self._c_dg = self.kv / model.stiffness
        arm = model.arm
        self._gravity = arm.gravity_kernel()  # unchecked (G, ∂G/∂q) from one Pinocchio pass
        self._config = None if arm.model.nq == model.n else arm.config  # continuous joints: cos/sin form

    @classmethod
    def default(cls, model, *, sample_time: float, reference, bandwidth: float | None = None) -> PDGravity:
        """PD + gravity designed from the model: link-level K_p,i = J_i ω_i², K_v,i = min(2 J_i ω_i, K_v
        sampled cap) with J_i = max M_ii(q1d) + Jm_i along the reference and ω_i below the sampling limit
        and 0.3 × the locked-rotor frequency, above the gravity floor
        (:func:`flexarm.control.defaults.joint_design` with ``motor_pd``; this law ignores the flexibility
        in its gains, its gravity term pre-winds the spring).

        Parameters
        ----------
        model : FlexibleJointArm
        sample_time : float
            T [s].
        reference : Reference
        bandwidth : float, optional
            The fastest joint's bandwidth [rad/s]; None: derived.
        """
        from flexarm.control.defaults import attach, joint_design

        d = joint_design(model, sample_time=sample_time, reference=reference, bandwidth=bandwidth,
                         flexible_aware=False, motor_pd=True)
        return attach(cls(model, kp=d.kp, kv=d.kv), d)

    def __call__(self, t, y, ref):
        q1d, dq1d = ref.q, ref.dq
        # one Pinocchio pass: the gravity derivatives ∂G/∂q and G itself
        g, dG = self._gravity(q1d if self._config is None else self._config(q1d))
        dg = dot_rows(dG, dq1d)  # ∂G/∂q q̇1d, summed left to right (the compiled kernel's order)
        return ((self.kp * (q1d - y.q2) + self.kv * (dq1d - y.v2)) + self._c_g * g) + self._c_dg * dg

    def compiled(self) -> CompiledLaw | None:
        """The simulator's ``pd_gravity`` kernel: g1 = K_p, g2 = K_v, g3 = 1 + K_p/K_s, g4 = K_v/K_s, G of this
        law's model (None for a subclass, which may change ``__call__``)."""
        if type(self) is not PDGravity:
            return None
        return CompiledLaw("pd_gravity", (self.kp, self.kv, self._c_g, self._c_dg), model=self.model)


class RigidComputedTorque(Law):
    """Computed torque for a *rigid* arm, ignoring joint flexibility (a common mistake to compare with):

        u = (M(q) + Jm)(q̈1d - K_v (q̇ - q̇1d) - K_p (q - q1d)) + C(q, q̇) q̇ + G(q) + (D + Dm) q̇,

    the model (2.2.7) of the rigid limit. ``feedback="motor"`` uses q = q2 (encoders on the motors,
    the industrial case), ``"link"`` uses q = q1.
    """

    #: What the default (``feedback="motor"``) construction measures; an instance sets its own.
    measures = frozenset({"q2", "v2"})

    def __init__(self, model, kp, kv, feedback: str = "motor"):
        if feedback not in ("motor", "link"):
            raise ConfigError(f"feedback must be 'motor' or 'link', got {feedback!r}")
        self.model, self.feedback = model, feedback
        self.kp = gain(kp, model, "kp")
        self.kv = gain(kv, model, "kv", positive=False)
        self.measures = frozenset({"q2", "v2"} if feedback == "motor" else {"q1", "v1"})
        self._Jm = np.array(model.rotor_inertia, dtype=float)
        self._Dsum = model.link_damping + model.motor_damping
        arm = model.arm
        self._rnea = arm.rnea_kernel()  # unchecked M a + C v + G in one Pinocchio pass
        self._config = None if arm.model.nq == model.n else arm.config  # continuous joints: cos/sin form

    @classmethod
    def default(cls, model, *, sample_time: float, reference,
                bandwidth: float | None = None) -> RigidComputedTorque:
        """Computed torque on the motor encoders designed from the model: the error dynamics
        ë + K_v ė + K_p e = 0 with K_p,i = ω_i², K_v,i = 2 ω_i [1/s², 1/s] (ζ = 1), ω_i from
        :func:`flexarm.control.defaults.joint_design` (sampling limit with J_i = max M_ii + Jm_i, since the
        law multiplies by M + Jm, and 0.3 × the locked-rotor frequency: the law ignores the flexibility).

        Parameters
        ----------
        model : FlexibleJointArm
            The rigid limit M + Jm, D + Dm of it is used.
        sample_time : float
            T [s].
        reference : Reference
        bandwidth : float, optional
            The fastest joint's bandwidth [rad/s]; None: derived.
        """
        from flexarm.control.defaults import ZETA, attach, joint_design

        d = joint_design(model, sample_time=sample_time, reference=reference, bandwidth=bandwidth,
                         flexible_aware=False)
        return attach(cls(model, kp=d.omega**2, kv=2 * ZETA * d.omega, feedback="motor"), d)

    def __call__(self, t, y, ref):
        q, v = (y.q2, y.v2) if self.feedback == "motor" else (y.q1, y.v1)
        a = ref.ddq - self.kv * (v - ref.dq) - self.kp * (q - ref.q)
        # (M + Jm) a + C v + G = RNEA(q, v, a) + Jm a: one pass, no mass matrix
        return (self._rnea(q if self._config is None else self._config(q), v, a) + self._Jm * a) + self._Dsum * v

    def compiled(self) -> CompiledLaw | None:
        """The simulator's ``computed_torque`` kernel: g1 = K_p, g2 = K_v, g3 = Jm, g4 = D + Dm, RNEA of this
        law's model (None for a subclass, which may change ``__call__``)."""
        if type(self) is not RigidComputedTorque:
            return None
        return CompiledLaw("computed_torque", (self.kp, self.kv, self._Jm, self._Dsum), feedback=self.feedback,
                           model=self.model)
