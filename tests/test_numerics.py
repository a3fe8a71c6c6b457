"""Simulator numerics (issue #17 items 5, 6, 14; #18 goal 4): the step sizing grows gently with the number
of links, the RK4 substep count is capped with a clear error (never a silent wrap), and the public numeric
entry points refuse NaN/inf, complex torques, booleans as times and inconsistent run lengths; a law that
raises leaves its partial Result in the exception."""

from __future__ import annotations

import time
import warnings

import numpy as np
import pytest

from _cases import BlowsAt, ZeroTorque
from flexarm.control import Law, PDGravity
from flexarm.errors import ConfigError, DivergenceError, NonFiniteError
from flexarm.flexjoint import thesis
from flexarm.scenarios.baselines import flexible_panda, serial_chain
from flexarm.sim import ClosedLoop, Sensors, TorqueDisturbance, simulate, sizing
from flexarm.sim.loop import fastest_mode, mode_points
from flexarm.trajectories import rest_to_rest


@pytest.fixture(scope="module")
def panda():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the URDF-damping notice
        return flexible_panda()


# ============================================================================ fastest-mode sizing (#17.5, #18.4)
def test_largest_eigenvalue_sizing_equals_the_exact_eigenvalues(panda):
    """The largest-|λ| path (ARPACK on the scaled similar matrix) equals max |λ| of all eigenvalues to 1e-9
    (measured: ~5e-15) on panda, scara2 and a 40-link chain at every sizing point; below the size
    threshold "auto" is the exact path bit for bit (every existing substep count is unchanged)."""
    plant, q0 = panda
    scara = thesis.scara2()
    cases = [(plant, rest_to_rest(q0, q0 + 0.3, 1.0)),
             (scara, rest_to_rest(scara.arm.neutral(), scara.arm.neutral() + np.array([0.3, -0.8]), 1.0))]
    chain = serial_chain(40)
    cases.append((chain, rest_to_rest(chain.arm.neutral(), chain.arm.neutral() + 0.3, 1.0)))
    for p, ref in cases:
        stack = sizing.linearised_stack(p, mode_points(ref))
        exact = sizing.magnitudes(*stack, method="exact")
        largest = sizing.magnitudes(*stack, method="largest")
        print(f"{p.name}: max rel. difference {np.abs(largest / exact - 1).max():.1e}")
        np.testing.assert_allclose(largest, exact, rtol=1e-9, atol=0)
        # each point's exact value is the full-eigenvalue max of the modes module's matrices
        assert exact[3] == pytest.approx(p.modes(mode_points(ref)[3]).fastest, rel=1e-12)
        if p.n <= sizing.EXACT_MODES_MAX_JOINTS:
            assert fastest_mode(p, ref) == float(exact.max())
        else:
            assert fastest_mode(p, ref) == float(largest.max())


def test_a_200_link_chain_sets_up_in_seconds():
    """A 200-link chain (800 states): ClosedLoop's set-up (fastest mode over 16 points + substeps) took 279 s
    and 3 GB with all eigenvalues; the largest-only sizing takes seconds. The sized step obeys h·|λ| <= 0.5
    with the fewest substeps, and a 10 ms run is finite."""
    plant = serial_chain(200)
    ref = rest_to_rest(plant.arm.neutral(), plant.arm.neutral() + 0.1, 1.0)
    T = 0.002
    start = time.perf_counter()
    loop = ClosedLoop(plant, ZeroTorque(plant.n), ref, sample_time=T, sensors=Sensors())
    setup = time.perf_counter() - start
    print(f"200-link chain: ClosedLoop set-up {setup:.2f} s, |λ|max = {loop.fastest:.6g} 1/s, "
          f"{loop.substeps} substeps")
    assert setup < 20.0
    m = loop.substeps
    assert (T / m) * loop.fastest <= sizing.RK4_STEP_FACTOR < (T / (m - 1)) * loop.fastest
    # the fastest mode is a distal joint's locked-link mode: above the rotor's own √(Ks/Jm) = 1000 rad/s
    assert 1000.0 < loop.fastest < 2000.0
    res = simulate(plant, ZeroTorque(plant.n), ref, duration=0.01, sample_time=T)
    assert res.status == "ok" and np.all(np.isfinite(res.x)) and res.meta["substeps"] == m


def test_sizing_runs_with_one_blas_thread():
    """Inside the sizing the BLAS runs single-threaded (a multi-threaded OpenBLAS on a shared 2-core machine
    stalled a 28-joint set-up for seconds); outside, its own setting is restored."""
    threadpoolctl = pytest.importorskip("threadpoolctl")
    before = [lib["num_threads"] for lib in threadpoolctl.threadpool_info() if lib["user_api"] == "blas"]
    with sizing.one_blas_thread():
        inside = [lib["num_threads"] for lib in threadpoolctl.threadpool_info() if lib["user_api"] == "blas"]
    after = [lib["num_threads"] for lib in threadpoolctl.threadpool_info() if lib["user_api"] == "blas"]
    assert inside and set(inside) == {1}
    assert after == before


# ============================================================================ substep cap (#17.6)
def _scara_with(Jm):
    return thesis.scara2().replace(rotor_inertia=Jm)


@pytest.mark.parametrize("Jm, need", [(1e-9, 1.564e7), (1e-12, 1.564e10)])
def test_a_tiny_rotor_inertia_is_a_clear_error_not_a_silent_run(Jm, need):
    """Jm = 1e-9 on scara2 asked 15.6 million substeps per sample (160 s per 10 ms simulated); 1e-12 asked
    15.6 billion, which wrapped the compiled step's 32-bit count and the run reported ok with the state
    frozen. Both are now a ConfigError naming the joint whose rotor carries the fastest mode (the
    overdamped rotor pole Dm/Jm: joint1's Dm = 3.91 is the larger) and the offending count."""
    plant = _scara_with(Jm)
    ref = rest_to_rest(plant.arm.neutral(), plant.arm.neutral() + 0.3, 1.0)
    law = PDGravity(plant, kp=100.0, kv=2.0)
    with pytest.raises(ConfigError, match=r"carried by joint 'joint1'.*max_substeps = 10000") as err:
        simulate(plant, law, ref, duration=0.01, sample_time=0.002)
    count = float(str(err.value).split("T·|λ|max/0.5 = ")[1].split(" ")[0])
    assert count == pytest.approx(need, rel=1e-3)
    assert count == pytest.approx(0.002 * plant.motor_damping[0] / Jm / 0.5, rel=1e-3)  # T (Dm/Jm) / 0.5


def test_the_error_names_the_joint_that_carries_the_fastest_mode():
    """Only joint2's rotor tiny: the error names joint2, not joint1."""
    plant = _scara_with([1.8, 1e-9])
    ref = rest_to_rest(plant.arm.neutral(), plant.arm.neutral() + 0.3, 1.0)
    with pytest.raises(ConfigError, match=r"carried by joint 'joint2': Ks = 1.73e\+04 N m/rad, Jm = 1e-09"):
        ClosedLoop(plant, ZeroTorque(2), ref, sample_time=0.002, sensors=Sensors())


def test_a_stiff_plant_warns_and_max_substeps_moves_the_cap():
    """Jm2 = 2e-5: ~190 substeps per sample, above the 100 of STIFF_SUBSTEPS: a RuntimeWarning says so; with
    max_substeps=100 it is a ConfigError, and the run with the warning is finite and integrated with that
    count. An explicit substeps above the cap is refused too; max_substeps must be a positive integer."""
    plant = _scara_with([1.8, 2e-5])
    ref = rest_to_rest(plant.arm.neutral(), plant.arm.neutral() + 0.3, 1.0)
    lam = fastest_mode(plant, ref)
    m = int(np.ceil(0.002 * lam / 0.5))
    assert sizing.STIFF_SUBSTEPS < m < 1000
    law = PDGravity(plant, kp=100.0, kv=2.0)
    with pytest.warns(RuntimeWarning, match=rf"stiff for sample_time = 0.002 s.*joint 'joint2'.*asks {m} RK4"):
        res = simulate(plant, law, ref, duration=0.01, sample_time=0.002)
    assert res.status == "ok" and res.meta["substeps"] == m and np.all(np.isfinite(res.x))
    with pytest.raises(ConfigError, match=r"joint 'joint2'.*above max_substeps = 100"):
        simulate(plant, law, ref, duration=0.01, sample_time=0.002, max_substeps=100)
    with pytest.raises(ConfigError, match=r"substeps = 50 exceeds max_substeps = 20"):
        simulate(thesis.scara2(), law, ref, duration=0.01, sample_time=0.002, substeps=50, max_substeps=20)
    for bad in (0, -5, True, 2.5, 2**40):
        with pytest.raises(ConfigError, match="max_substeps must be an integer"):
            simulate(thesis.scara2(), law, ref, duration=0.01, sample_time=0.002, max_substeps=bad)


# ============================================================================ numeric entry points (#17.14)
@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_rigid_arm_refuses_non_finite_joint_vectors(panda, bad):
    arm = panda[0].arm
    q, v = arm.neutral(), np.zeros(arm.n)
    qb = q.copy()
    qb[3] = bad
    calls = {"M": lambda: arm.M(qb), "G": lambda: arm.G(qb), "C q": lambda: arm.C(qb, v),
             "nle": lambda: arm.nle(qb, v), "inverse_dynamics": lambda: arm.inverse_dynamics(qb, v, v),
             "forward_dynamics": lambda: arm.forward_dynamics(qb, v, v), "dG": lambda: arm.gravity_derivative(qb),
             "frame_position": lambda: arm.frame_position(qb), "from a list": lambda: arm.M(list(qb))}
    for what, call in calls.items():
        with pytest.raises(NonFiniteError, match=r"q must be finite: joint 'panda_joint4' is"):
            call()
            pytest.fail(f"{what} took a non-finite q")
    vb = v.copy()
    vb[0] = bad
    with pytest.raises(NonFiniteError, match=r"v must be finite: joint 'panda_joint1'"):
        arm.C(q, vb)
    with pytest.raises(NonFiniteError, match=r"tau must be finite"):
        arm.forward_dynamics(q, v, vb)
    # finite values pass unchanged, including squares that overflow a dot product
    huge = np.full(arm.n, 1e200)
    assert arm.check(huge) is huge


def test_complex_boolean_and_text_joint_vectors_are_refused(panda):
    arm = panda[0].arm
    q = arm.neutral()
    with pytest.raises(ConfigError, match="q must be real numbers, got complex values"):
        arm.M(q + 1e-3j)
    with pytest.raises(ConfigError, match="got boolean values"):
        arm.G(np.ones(arm.n, dtype=bool))
    with pytest.raises(ConfigError, match="got text values"):
        arm.G(["0.1"] * arm.n)
    np.testing.assert_array_equal(arm.M(list(q)), arm.M(q))  # plain lists of numbers still work


def test_plant_dynamics_refuses_non_finite_and_complex_input():
    plant = thesis.scara2()
    x, u = plant.state(plant.arm.neutral()), np.ones(2)
    f = plant.dynamics(x, u)
    assert np.all(np.isfinite(f))
    xb = x.copy()
    xb[7] = np.nan
    with pytest.raises(NonFiniteError, match=r"state x must be finite: joint 'v2\[joint2\]' is nan"):
        plant.dynamics(xb, u)
    with pytest.raises(NonFiniteError, match=r"motor torque u must be finite: joint 'joint1' is inf"):
        plant.dynamics(x, np.array([np.inf, 0.0]))
    with pytest.raises(ConfigError, match=r"motor torque u must be real numbers, got complex values"):
        plant.dynamics(x, u + 1j)
    with pytest.raises(ConfigError, match=r"state x must be real numbers, got complex"):
        plant.dynamics(x + 0j, u)
    with pytest.raises(NonFiniteError):
        plant.energy(xb)


class ComplexLaw(Law):
    measures = frozenset({"q2"})

    def __call__(self, t, y, ref):
        return np.zeros(2) + 1j


def test_a_law_returning_complex_torques_is_refused():
    """np.asarray(u, dtype=float) would drop the imaginary part with only a ComplexWarning."""
    plant = thesis.scara2()
    ref = rest_to_rest(plant.arm.neutral(), plant.arm.neutral() + 0.3, 1.0)
    with pytest.raises(ConfigError, match=r"ComplexLaw returned complex torques") as err:
        simulate(plant, ComplexLaw(), ref, duration=0.01, sample_time=0.002)
    assert len(err.value.result.t) == 0


def test_times_must_be_real_positive_numbers_and_fit_the_run():
    plant = thesis.scara2()
    ref = rest_to_rest(plant.arm.neutral(), plant.arm.neutral() + 0.3, 1.0)
    law = ZeroTorque(2)
    for kwargs, msg in (({"sample_time": True}, "sample_time must be a finite number > 0"),
                        ({"duration": True}, "duration must be a finite number > 0"),
                        ({"sample_time": np.bool_(True)}, "sample_time must be a finite number > 0"),
                        ({"sample_time": 0.002 + 0j}, "sample_time must be a finite number > 0"),
                        ({"duration": 0.001, "sample_time": 0.002}, r"sample_time 0.002 s exceeds the duration"),
                        ({"duration": 0.1, "sensors": Sensors(delay=50)}, r"sensor delay of 50 samples \(0.1 s\)"),
                        ({"duration": 0.1, "sensors": Sensors(delay=80)}, r"not shorter than the run")):
        with pytest.raises(ConfigError, match=msg):
            simulate(plant, law, ref, **{"sample_time": 0.002, **kwargs})
    res = simulate(plant, law, ref, duration=0.1, sample_time=0.002, sensors=Sensors(delay=49))
    assert res.status == "ok" and len(res.t) == 51
    # numpy numbers are times too
    assert len(simulate(plant, law, ref, duration=np.float64(0.01), sample_time=np.float64(0.002)).t) == 6
    # not a whole number of periods: the run stops at the last sample before, and says so
    with pytest.warns(UserWarning, match=r"duration 0.011 s is not a whole number of sample periods.*t = 0.01 s"):
        res = simulate(plant, law, ref, duration=0.011, sample_time=0.002)
    assert len(res.t) == 6 and res.t[-1] == pytest.approx(0.010)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a whole number of periods (up to round-off) is silent
        assert len(simulate(plant, law, ref, duration=0.3, sample_time=0.001).t) == 301


class RaisesAt(BlowsAt):
    """PD + gravity that raises RuntimeError at sample ``at``."""

    def __call__(self, t, y, r):
        if self.k == self.at:
            raise RuntimeError("boom")
        return super().__call__(t, y, r)


class LoggingRaisesAt(RaisesAt):
    def internals(self):
        return {"k": float(self.k)}


class NonFiniteInside(BlowsAt):
    """PD + gravity whose model call at sample ``at`` gets a NaN configuration (a diverged internal state)."""

    def __init__(self, plant, at):
        super().__init__(plant, at)
        self.arm = plant.arm

    def __call__(self, t, y, r):
        if self.k == self.at:
            self.arm.G(np.full(self.arm.n, np.nan))
        return super().__call__(t, y, r)


@pytest.mark.parametrize("law_class", [RaisesAt, LoggingRaisesAt])
def test_a_law_that_raises_leaves_the_partial_result_in_the_exception(law_class):
    """Direct loop (a silent law) and general loop (a logging one): the exception propagates with
    ``.result``, the first 7 samples bit for bit those of the same law that does not raise."""
    plant = thesis.scara2()
    ref = rest_to_rest(plant.arm.neutral(), plant.arm.neutral() + 0.3, 1.0)
    good = simulate(plant, law_class(plant, 10**9), ref, duration=0.05, sample_time=0.002)
    with pytest.raises(RuntimeError, match="boom") as err:
        simulate(plant, law_class(plant, 7), ref, duration=0.05, sample_time=0.002)
    part = err.value.result
    assert part.status == "error" and len(part.t) == 7
    assert part.meta["error"] == {"time": pytest.approx(0.014), "type": "RuntimeError", "message": "boom"}
    np.testing.assert_array_equal(part.x, good.x[:7])
    np.testing.assert_array_equal(part.u, good.u[:7])
    assert any("partial Result" in note for note in getattr(err.value, "__notes__", ["partial Result"]))


def test_a_law_computing_on_nan_has_diverged():
    """A NonFiniteError inside the law (its model call got NaN) is a divergence at that sample, reported
    like a non-finite torque (status diverged, signal u, the partial Result in DivergenceError.result)."""
    plant = thesis.scara2()
    ref = rest_to_rest(plant.arm.neutral(), plant.arm.neutral() + 0.3, 1.0)
    with pytest.raises(DivergenceError, match=r"could not compute a finite torque") as err:
        simulate(plant, NonFiniteInside(plant, 5), ref, duration=0.05, sample_time=0.002)
    part = err.value.result
    assert part.meta["divergence"]["signal"] == "u" and part.meta["divergence"]["time"] == pytest.approx(0.010)
    assert len(part.t) == 6  # as for a law returning NaN at sample 5 (BlowsAt): the bad sample is included
    res = simulate(plant, NonFiniteInside(plant, 5), ref, duration=0.05, sample_time=0.002, on_divergence="return")
    assert res.status == "diverged"


def test_the_checked_python_path_still_reports_divergence():
    """With a disturbance the plant runs through the checked ``dynamics`` (Python path): an RK4 stage that
    leaves the finite numbers inside a step (here from a 1e300 rad spring deflection, no runaway bound) is
    a divergence (DivergenceError at the end of that sample), not a ConfigError from the model call."""
    with pytest.raises(NonFiniteError):  # what the model call inside the step raises
        thesis.one_link().dynamics(np.array([0.0, np.inf, 0.0, 0.0]), np.zeros(1))
    p = thesis.one_link()
    ref = rest_to_rest(0.0, 0.0, 1.0)
    x0 = p.state(np.zeros(1), None, np.array([1e300]))
    with pytest.raises(DivergenceError, match=r"the plant state became non-finite") as err:
        simulate(p, ZeroTorque(1), ref, sample_time=0.02, substeps=1, x0=x0, disturbances=[TorqueDisturbance(0.0)],
                 runaway=np.inf)
    assert 1 <= len(err.value.result.t) < 50 and np.all(np.isfinite(err.value.result.x))
