"""The MuJoCo anchors of the performance benchmarks: flexarm's plant as an MJCF model (each link's
inertia, the joints' springs between link and rotor, the rotor inertias as armature), MuJoCo stepped from
Python with flexarm's law (:class:`MujocoTwin`) and native MuJoCo with the PD in its actuators, a whole
batch in one ``mujoco.rollout`` call (:class:`NativeAnchor`); shared by ``bench_perf.py`` and
``bench_batch.py`` (``pip install -e ".[bench]"`` for MuJoCo).
"""

from __future__ import annotations

import itertools
import time

import numpy as np
import pinocchio as pin

from flexarm.signals import ReferenceSample
from flexarm.sim.loop import measurement
from flexarm.sim.result import REF_KEYS

#: added to a link's rotational inertia about its centre of mass when that is singular (scara2's point
#: masses): MuJoCo requires a positive definite inertia; the effect on the response is ~1e-10 relative.
INERTIA_EPS = 1e-10


def mujoco_xml(plant, timestep: float, pd=None) -> str:
    """MJCF of the flexible-joint plant: per joint a rotor hinge (armature Jm, damping Dm, motor) and a
    coincident deflection hinge (stiffness Ks) in the link body; link damping D by a fixed tendon.

    With ``pd = (kp, kv)`` (n,) each the actuators are the motor-side PD: ``general`` actuators on the
    rotor hinges with force = ctrl - kp q2 - kv q̇2 (gain 1, affine bias 0, -kp, -kv), evaluated by
    MuJoCo at every RK4 stage; ctrl carries the feed-forward."""
    model = plant.arm.model
    axes = {"JointModelRX": (1, 0, 0), "JointModelRY": (0, 1, 0), "JointModelRZ": (0, 0, 1)}
    children: dict[int, list[int]] = {}
    for j in range(1, model.njoints):
        children.setdefault(model.parents[j], []).append(j)

    def f(a) -> str:
        return " ".join(repr(float(x)) for x in np.ravel(a))

    def body(j: int, indent: str) -> str:
        joint, M, inertia = model.joints[j], model.jointPlacements[j], model.inertias[j]
        short = joint.shortname()
        axis = axes.get(short) or tuple(joint.extract().axis)
        i = joint.idx_v
        quat = pin.Quaternion(M.rotation).coeffs()  # x y z w
        I = np.array(inertia.inertia)
        if np.linalg.eigvalsh(I).min() < INERTIA_EPS:  # point masses (scara2): MuJoCo needs I > 0
            I = I + INERTIA_EPS * np.eye(3)
        out = [f'{indent}<body name="link{i}" pos="{f(M.translation)}" quat="{f([quat[3], *quat[:3]])}">',
               f'{indent}  <inertial pos="{f(inertia.lever)}" mass="{float(inertia.mass)!r}" '
               f'fullinertia="{f([I[0, 0], I[1, 1], I[2, 2], I[0, 1], I[0, 2], I[1, 2]])}"/>',
               f'{indent}  <joint name="rotor{i}" type="hinge" axis="{f(axis)}" armature="{float(plant.Jm[i])!r}" '
               f'damping="{float(plant.Dm[i])!r}"/>',
               f'{indent}  <joint name="defl{i}" type="hinge" axis="{f(axis)}" stiffness="{float(plant.Ks[i])!r}"/>']
        out += [body(c, indent + "  ") for c in children.get(j, [])]
        out.append(f"{indent}</body>")
        return "\n".join(out)

    n = plant.n
    tendons = "\n".join(f'    <fixed name="d{i}" damping="{float(plant.D[i])!r}"><joint joint="rotor{i}" coef="1"/>'
                        f'<joint joint="defl{i}" coef="1"/></fixed>' for i in range(n))
    if pd is None:
        motors = "\n".join(f'    <motor joint="rotor{i}" gear="1"/>' for i in range(n))
    else:
        kp, kv = (np.broadcast_to(np.asarray(g, float), (n,)) for g in pd)
        motors = "\n".join(f'    <general joint="rotor{i}" gear="1" gainprm="1" biastype="affine" '
                            f'biasprm="0 {-float(kp[i])!r} {-float(kv[i])!r}"/>' for i in range(n))
    return f"""<mujoco model="flexarm twin">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{timestep!r}" integrator="RK4" gravity="{f(model.gravity.linear)}">
    <flag contact="disable" constraint="disable"/>
  </option>
  <worldbody>
{chr(10).join(body(c, "    ") for c in children.get(0, []))}
  </worldbody>
  <tendon>
{tendons}
  </tendon>
  <actuator>
{motors}
  </actuator>
</mujoco>"""


class MujocoTwin:
    def __init__(self, plant, T: float, substeps: int):
        import mujoco
        self.mj, self.n, self.substeps, self.T = mujoco, plant.n, substeps, T
        self.model = mujoco.MjModel.from_xml_string(mujoco_xml(plant, T / substeps))
        self.data = mujoco.MjData(self.model)
        assert self.model.nq == 2 * plant.n and self.model.nu == plant.n

    def set_state(self, x) -> None:
        n, d = self.n, self.data
        q1, v1, q2, v2 = x[:n], x[n:2 * n], x[2 * n:3 * n], x[3 * n:]
        self.mj.mj_resetData(self.model, d)
        d.qpos[0::2], d.qpos[1::2] = q2, q1 - q2
        d.qvel[0::2], d.qvel[1::2] = v2, v1 - v2

    def state(self) -> np.ndarray:
        d = self.data
        q2, v2 = d.qpos[0::2], d.qvel[0::2]
        return np.concatenate([q2 + d.qpos[1::2], v2 + d.qvel[1::2], q2, v2])

    def open_loop(self, x0, U) -> np.ndarray:
        self.set_state(x0)
        X = [self.state()]
        for u in U[:-1]:
            self.data.ctrl[:] = u
            for _ in range(self.substeps):
                self.mj.mj_step(self.model, self.data)
            X.append(self.state())
        return np.array(X)

    def closed_loop(self, law, ref, x0, N: int) -> tuple[float, np.ndarray]:
        """Wall time of N samples with ``law`` in the loop (ideal sensors, a2 by (5.7)); the states."""
        mj, model, d, n, m, T = self.mj, self.model, self.data, self.n, self.substeps, self.T
        start = time.perf_counter()  # the reference is tabulated inside the timing, as simulate does
        t = np.arange(N) * T
        R = ref.sample(t)
        ee = R.get("x")
        rows = zip(t.tolist(), *(R[key] for key in REF_KEYS), itertools.repeat(None) if ee is None else ee,
                   strict=False)
        keys = tuple(sorted(law.measures))
        name = type(law).__name__
        self.set_state(x0)
        Q, V = np.empty((N, 2 * n)), np.empty((N, 2 * n))
        qpos, qvel, ctrl = d.qpos, d.qvel, d.ctrl
        step, new_sample = mj.mj_step, tuple.__new__
        for k, row in enumerate(rows):
            Q[k], V[k] = qpos, qvel
            q2, v2 = Q[k, 0::2], V[k, 0::2]
            y = {"q2": q2, "v2": v2}
            if "q1" in keys:
                y["q1"] = q2 + Q[k, 1::2]
            if "v1" in keys:
                y["v1"] = v2 + V[k, 1::2]
            if "a2" in keys:
                y["a2"] = np.zeros(n) if k == 0 else (v2 - V[k - 1, 0::2]) / T
            tk = k * T
            meas = measurement(tk, {s: y[s] for s in keys}, name)  # what simulate hands the law
            r = new_sample(ReferenceSample, row)  # built as simulate builds it
            if k == 0:
                law.reset(tk, meas, r)
            ctrl[:] = law(tk, meas, r)
            if k < N - 1:
                for _ in range(m):
                    step(model, d)
        wall = time.perf_counter() - start
        X = np.hstack([Q[:, 0::2] + Q[:, 1::2], V[:, 0::2] + V[:, 1::2], Q[:, 0::2], V[:, 0::2]])
        return wall, X


# ----------------------------------------------------------------------------- native MuJoCo anchor
#: largest link-angle deviation [rad] allowed between the native MuJoCo anchor and flexarm over a PD +
#: gravity run at T = 1 ms: MuJoCo's actuator PD acts continuously (every RK4 stage), flexarm's law is
#: sampled and held, so the responses differ by the sampling (measured 1.7e-3 rad on scara2's square,
#: 4.4e-4 on the panda move), proportional to T (halved at T/2: the ``dev T/(T/2)`` column, ~2)
ANCHOR_TOLERANCE = 2.5e-3


def feedforward(law, ref, N: int, T: float) -> np.ndarray:
    """(N, n) feed-forward of a PDGravity law per sample: the law itself evaluated with q2 = q̇2 = 0, i.e.
    K_p q2d + K_v q̇2d + G(q1d) (the law is linear in (q2, q̇2): u = ff - K_p q2 - K_v q̇2)."""
    t = np.arange(N) * T
    R = ref.sample(t)
    ee = R.get("x")
    zero = np.zeros(law.kp.shape)
    out = np.empty((N, len(zero)))
    for k in range(N):
        meas = measurement(t[k], {"q2": zero, "v2": zero}, "feedforward")
        r = ReferenceSample(t[k], *(R[key][k] for key in REF_KEYS), None if ee is None else ee[k])
        if k == 0:
            law.reset(t[k], meas, r)
        out[k] = law(t[k], meas, r)
    return out


class NativeAnchor:
    """PD + gravity (``PDGravity``) expressed inside MuJoCo and stepped by ``mujoco.rollout``, no Python in the
    loop: the motor-side PD in ``general`` actuators (:func:`mujoco_xml` with ``pd``), the law's reference
    part K_p q2d + K_v q̇2d + G(q1d) (a function of time only: PDGravity compensates gravity at the desired
    link angle) as the control sequence, tabulated per sample (:func:`feedforward`, outside the timing,
    like the model compile) and held over the sample's ``substeps`` RK4 steps of T/substeps.

    How it differs from flexarm's law: flexarm samples u at t_k and holds it over the sample; here the PD
    part follows the state within the sample (continuous-time PD), so the responses agree to the sampling
    effect (:data:`ANCHOR_TOLERANCE`), not to rounding.

    Parameters
    ----------
    plants : sequence of FlexibleJointArm
        One per rollout (one MjModel each, same size signature).
    laws : sequence of PDGravity
        Their laws (gains and feed-forward).
    ref : Reference
    T : float
        Control period [s].
    substeps : int
        RK4 steps per sample (flexarm's).
    nthread : int
        Threads of ``mujoco.rollout`` (0: the calling thread; k > 0: a pool of k, one MjData each).
    x0 : (B, 4n) or (4n,)
        Initial states (flexarm's state layout).
    """

    def __init__(self, plants, laws, ref, T: float, substeps: int, nthread: int, x0):
        import mujoco
        import mujoco.rollout

        self.mj, self.n, self.m, self.T = mujoco, plants[0].n, substeps, T
        self.models = [mujoco.MjModel.from_xml_string(mujoco_xml(p, T / substeps, pd=(law.kp, law.kv)))
                       for p, law in zip(plants, laws, strict=True)]
        self.datas = [mujoco.MjData(self.models[0]) for _ in range(max(1, nthread))]
        self.N = round(ref.duration / T) + 1
        start = time.perf_counter()
        ff = np.array([feedforward(law, ref, self.N, T) for law in laws])  # (B, N, n)
        #: wall time [s] of tabulating the feed-forward (outside the timed rollout; reported beside it)
        self.ff_wall = time.perf_counter() - start
        self.control = np.repeat(ff[:, :-1], substeps, axis=1)  # (B, (N-1) m, n): held over each sample
        x0 = np.atleast_2d(x0)
        spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
        self.initial = []
        for b, model in enumerate(self.models):
            d, x = self.datas[0], x0[b if len(x0) > 1 else 0]
            mujoco.mj_resetData(model, d)
            q1, v1, q2, v2 = np.split(x, 4)
            d.qpos[0::2], d.qpos[1::2] = q2, q1 - q2
            d.qvel[0::2], d.qvel[1::2] = v2, v1 - v2
            state = np.empty(mujoco.mj_stateSize(model, spec))
            mujoco.mj_getState(model, d, state, spec)
            self.initial.append(state)
        self.initial = np.array(self.initial)
        self.nq = self.models[0].nq
        self.state = np.empty((len(self.models), self.control.shape[1], len(self.initial[0])))
        self.sensordata = np.empty((len(self.models), self.control.shape[1], 0))
        self.pool = mujoco.rollout.Rollout(nthread=nthread)  # started outside the timing

    def run(self) -> float:
        """Wall time [s] of one ``rollout`` call over all rollouts."""
        start = time.perf_counter()
        self.pool.rollout(self.models, self.datas, self.initial, self.control, state=self.state,
                          sensordata=self.sensordata)
        return time.perf_counter() - start

    def states(self) -> np.ndarray:
        """(B, N, 4n) at the sample instants in flexarm's layout (q1, v1, q2, v2), from the last run."""
        nq, m = self.nq, self.m
        S = np.concatenate([self.initial[:, None], self.state[:, m - 1::m]], axis=1)
        qpos, qvel = S[..., 1:1 + nq], S[..., 1 + nq:1 + 2 * nq]
        return np.concatenate([qpos[..., 0::2] + qpos[..., 1::2], qvel[..., 0::2] + qvel[..., 1::2],
                               qpos[..., 0::2], qvel[..., 0::2]], axis=-1)

    def close(self) -> None:
        self.pool.close()


def link_deviation(X: np.ndarray, res) -> float:
    """max |q1 - q1 flexarm| [rad] over the run and the joints."""
    n = res.x.shape[1] // 4
    return float(np.abs(X[:, :n] - res.x[:, :n]).max())


# ----------------------------------------------------------------------------- one case
