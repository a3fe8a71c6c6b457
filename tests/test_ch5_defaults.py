"""Default constructions of the chapter 5 laws on arms they were never tuned for, and physical parameter boxes.

Each law's ``default(model, sample_time=, reference=)`` on a plant with catalogue drives
(:func:`flexarm.flexjoint.with_drives`; the thesis SCARA with its own), T = 2 ms, a 0.8 s septic rest-to-rest
move: the sampled-data loop is stable at three instants (:func:`flexarm.analysis.pre_run.check_law`, which uses
:func:`flexarm.analysis.sampled_stability`), the run ends ok and its max link error beats ``MotorPD.default``.
:func:`flexarm.flexjoint.uncertainty.physical_box`: every sample is a physical arm (M positive definite), the
bounds are the exact range over the scale box, the truth lies inside, the adaptive estimate stays inside.
"""

from __future__ import annotations

import functools
import warnings

import numpy as np
import pytest

import flexarm as fa
from flexarm import cli
from flexarm.analysis import checked_law, sampled_stability
from flexarm.analysis.pre_run import check_law
from flexarm.control import MotorPD
from flexarm.control.tracking import AdaptiveObserverTracking, FullStateTracking, ObserverTracking
from flexarm.control.tracking_design import loop_radius, tracking_design
from flexarm.errors import ConfigError
from flexarm.flexjoint import thesis
from flexarm.flexjoint.drives import with_drives
from flexarm.flexjoint.uncertainty import physical_box
from flexarm.observers import LinkModel, SlidingObserver, robust_bounds
from flexarm.trajectories import rest_to_rest

T = 0.002
DURATION = 0.8
#: the thesis SCARA (Table 2.2 drives), and with catalogue drives two catalog 6-7 DOF arms and a 5-DOF hobby arm
ARMS = ("scara2", "so101", "ur5", "panda")
LAWS = {"full_state": FullStateTracking, "observer": ObserverTracking, "adaptive": AdaptiveObserverTracking}


@functools.cache
def case(name: str):
    """(plant, reference, MotorPD.default's max link error [deg]) of one arm."""
    if name == "scara2":
        plant = thesis.scara2()
    else:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # with_drives lists the URDF damping it drops
            plant = with_drives(fa.load(name))
    arm = plant.arm
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # panda's neutral pose lies outside a limit: started at mid-range
        q0 = cli.start_pose(arm)
    lo, hi = arm.position_limits
    step = 0.3 * np.where(np.arange(arm.n) % 2 == 0, 1.0, -1.0)
    q1 = np.where((q0 + step <= hi) & (q0 + step >= lo), q0 + step, q0 - step)
    ref = rest_to_rest(q0, q1, DURATION, order=7)
    pd = fa.simulate(plant, MotorPD.default(plant, sample_time=T, reference=ref), ref, sample_time=T)
    return plant, ref, float(np.max(pd.metrics()["max_link_error_deg"]))


@pytest.mark.parametrize("law", list(LAWS))
@pytest.mark.parametrize("name", ARMS)
def test_default_is_sampled_stable_runs_ok_and_beats_pd(name, law):
    plant, ref, pd_err = case(name)
    cls = LAWS[law]
    def make():
        return cls.default(plant, sample_time=T, reference=ref)

    # the adaptive law is checked with its estimate held (its ``frozen()``, the neutral modes left out)
    report = check_law(make, plant, sample_time=T, reference=ref)
    checks, radii = report.checks, [c.radius for c in report.checks]
    assert len(radii) == 3 and max(radii) < 1.0 and report.ok, (name, law, radii, report.margin)
    res = fa.simulate(plant, cls.default(plant, sample_time=T, reference=ref), ref, sample_time=T)
    m = res.metrics()
    err = float(np.max(m["max_link_error_deg"]))
    print(f"{name} {law}: radius {max(radii):.6f} at t = {[round(c.t, 3) for c in checks]}, "
          f"max link error {err:.4g} deg vs MotorPD {pd_err:.4g} deg")
    assert m["status"] == "ok" and np.isfinite(err)
    if law == "adaptive":
        box = physical_box(plant)
        P_hat = res.internals["P_hat"]
        assert all(box.contains(P) for P in P_hat)  # the projection keeps the estimate in the box
        assert not np.allclose(P_hat[-1], P_hat[0])  # and it adapts
    assert err < 0.5 * pd_err, (name, law, err, pd_err)


def test_adaptive_frozen_holds_the_estimate_and_passes_the_check_before_the_run():
    """``frozen()``: a copy with Γ = 0 and the same memory layout, owning its observer and link models; the run
    keeps P̂ = P̂(0), the one-period map has r + n neutral eigenvalues at exactly 1 (left out by the check), and
    checked_law accepts the default on the SO-101 without retuning."""
    plant, ref, _ = case("so101")
    law = AdaptiveObserverTracking.default(plant, sample_time=T, reference=ref)
    held = law.frozen()
    assert np.all(held.gamma == 0.0) and np.all(law.gamma > 0.0)
    assert held.observer is not law.observer and held.links is not law.links and held._probe is not law._probe
    assert held.memory().size == law.memory().size
    res = fa.simulate(plant, held, ref, sample_time=T)
    assert res.status == "ok" and np.all(np.asarray(res.internals["P_hat"]) == law.P0)
    assert not law.observer._init  # the original is untouched by the copy's run
    report = checked_law("tracking_adaptive", plant, sample_time=T, reference=ref)[1]
    assert report.ok and not report.retuned, report
    assert all(c.estimate_modes > 0 and c.full_radius >= 1.0 - 1e-7 for c in report.checks), report.checks


def test_linearised_design_loop_is_the_laws_linearisation():
    """The loop :func:`tracking_design` checks is the full-state law's exact linearisation at rest (the SCARA
    has no gravity): its radius equals sampled_stability's of the real law on the real plant."""
    plant = thesis.scara2()
    q0 = np.array([0.3, 1.2])
    ref = rest_to_rest(q0, q0, 1.0, order=7)  # at rest
    law = FullStateTracking.default(plant, sample_time=T, reference=ref)
    lin, _ = loop_radius("full_state", plant, plant.arm.M(q0), law.default_design.gains, T)
    st = sampled_stability(plant, law, ref, sample_time=T, t=0.1)
    assert abs(lin - st.spectral_radius) < 1e-4, (lin, st.spectral_radius)


def test_design_reads_the_model_and_the_knob():
    plant, ref, _ = case("ur5")
    d = tracking_design(plant, sample_time=T, reference=ref)
    assert d.bandwidth == d.derived == pytest.approx(0.5 / T)
    Jm, Ks, Dm = plant.rotor_inertia, plant.stiffness, plant.motor_damping
    assert np.all(T * (Dm + d.gains["K4"]) / Jm <= 0.25 + 1e-12)  # the motor velocity budget
    assert np.all(d.gains["K4"] < 0.05 * Ks)  # K4 a small fraction of Ks (5.7 working: 0.01 Ks)
    slow = tracking_design(plant, sample_time=T, reference=ref, bandwidth=0.2 * d.bandwidth)
    for k in ("K1", "K3", "K4"):  # the rates fall with the knob (K2 takes up the velocity budget K1 leaves)
        assert np.all(slow.gains[k] <= d.gains[k] + 1e-12), k
    assert np.all(slow.observer["Q"] <= d.observer["Q"])
    law = ObserverTracking.default(plant, sample_time=T, reference=ref)
    assert law.kappa == 0.0  # the measured acceleration is not cancelled
    for bad in (0.0, -1.0, float("nan")):
        with pytest.raises(ConfigError, match="bandwidth"):
            ObserverTracking.default(plant, sample_time=T, reference=ref, bandwidth=bad)
    with pytest.raises(ConfigError, match="sample_time"):
        FullStateTracking.default(plant, sample_time=0.0, reference=ref)


def test_sliding_observer_default_scales_with_each_joint():
    plant, ref, _ = case("panda")
    obs = SlidingObserver.default(plant, sample_time=T, reference=ref)
    assert obs.G1 == pytest.approx(np.full(plant.n, 200.0)) and obs.G2 == pytest.approx(np.full(plant.n, 100.0))
    qs = ref.sample(np.linspace(0.0, ref.duration, 16))
    Mii = np.max([np.diag(plant.arm.M(q)) for q in qs["q"]], axis=0)
    rate = obs.Q / Mii
    assert np.all(rate <= 0.25 / T + 1e-9)  # ω_o = bandwidth / 2 = 0.25 / T where the M⁻¹ cap does not bind
    assert np.isclose(rate, 0.25 / T).sum() >= 2
    assert obs.L1 == pytest.approx(np.maximum(0.1 * np.abs(qs["dq"]).max(axis=0), 0.01))


@pytest.mark.parametrize("name", ["scara2", "ur5", "panda", "kinova", "so101"])
@pytest.mark.parametrize("split", [False, True])
def test_physical_box_is_physical_exact_and_contains_the_truth(name, split):
    if name == "scara2":
        plant = thesis.scara2()
    else:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            plant = with_drives(fa.load(name))
    box = physical_box(plant, 0.3, split_inertia=split)
    links = LinkModel(plant)
    assert np.allclose(box.nominal, links.nominal(), rtol=1e-12, atol=1e-12)  # scales 1 = the model
    assert box.contains(box.nominal) and box.contains(box.P0) and not np.allclose(box.P0, box.nominal)
    rng = np.random.default_rng(1)
    qs = [plant.arm.random_configuration(rng) for _ in range(8)]
    lam0 = links.check_positive(qs)
    for P in (box.P0, *box.sample(rng, 12)):
        assert box.contains(P)
        links.set(P)
        assert links.check_positive(qs) >= (1 - 0.3) * lam0 * (1 - 1e-9)  # every sample a physical arm
    # the bounds are attained: component k's lower bound is the vertex scales (lo where the atom is > 0)
    for k in range(box.atoms.shape[0]):
        s = np.where(box.atoms[k] > 0, 0.7, 1.3)
        assert box.parameters(s)[k] == pytest.approx(box.lower[k], rel=1e-12, abs=1e-15)
        assert box.parameters(2.0 - s)[k] == pytest.approx(box.upper[k], rel=1e-12, abs=1e-15)


def test_physical_truths_are_never_rejected_by_the_robust_bounds():
    plant, ref, _ = case("panda")
    box = physical_box(plant, 0.3)
    qs = ref.sample(np.linspace(0.0, ref.duration, 4))["q"]
    physical = robust_bounds(plant, box.lower, box.upper, configurations=qs, samples=16,
                             truths=box.sample(np.random.default_rng(0), 16))
    assert physical.rejected == 0 and physical.samples == 16 * len(qs)
    assert all(np.isfinite(physical.as_tuple()))


@pytest.mark.parametrize("kwargs, field", [({"spread": 0.0}, "spread"), ({"spread": 1.0}, "spread"),
                                           ({"spread": float("nan")}, "spread"),
                                           ({"damping_spread": -0.1}, "damping_spread"),
                                           ({"offset": 2.0}, "offset")])
def test_physical_box_refuses_bad_input(kwargs, field):
    plant = thesis.scara2()
    with pytest.raises(ConfigError, match=field):
        physical_box(plant, **kwargs)
    box = physical_box(plant)
    with pytest.raises(ConfigError, match="scales"):
        box.parameters(np.zeros(box.atoms.shape[1]))


def test_adaptive_default_observer_stays_on_its_sliding_surface_over_the_box():
    """The cause of the SO-101's 4.7 deg: the observer keeps P̂(0) (15 % off), and a Λ1 below the velocity error
    Q⁻¹ Y_d (P̂(0) - P) that this mismatch forces on the sliding surface (Remark 5.4.1) saturates the injection,
    so x̂1 settles off q1c by (Δβ - ω_o Λ1)/Γ2 and the law tracks with that bias. The default's Λ1 covers
    the box (LAMBDA1_MARGIN × mismatch_velocity): with the estimate held at P̂(0) the observer stays inside its
    boundary layer |q1c - x̂1| < φ after the first samples, and the held loop's link error is several times
    smaller than with the speed-based Λ1 of ObserverTracking.default's observer (same gains, same P̂(0))."""
    from flexarm.control.tracking import LAMBDA1_MARGIN, mismatch_velocity
    from flexarm.observers import RobustSlidingObserver

    plant, ref, pd_err = case("so101")
    law = AdaptiveObserverTracking.default(plant, sample_time=T, reference=ref)
    box, d, obs = law.default_box, law.default_design, law.observer
    need = mismatch_velocity(plant, ref, box, obs.Q)
    assert np.all(obs.L1 >= LAMBDA1_MARGIN * need * (1 - 1e-12)) and np.any(obs.L1 > d.observer["lambda1"])
    assert np.allclose(obs.phi / obs.L1, obs.layer_time)  # the layer's slope 1/τ_b: linearisation unchanged

    def held(observer):
        law.observer = observer
        res = fa.simulate(plant, law.frozen(), ref, sample_time=T)
        k = res.t > 0.05
        off = np.abs(np.asarray(res.internals["q1c"]) - np.asarray(res.internals["q1_hat"]))[k] / observer.phi
        return float(off.max()), float(np.max(res.metrics()["max_link_error_deg"]))

    on, err = held(obs)
    speed = RobustSlidingObserver(plant, sample_time=T, P=box.P0, rho=(0.0, 0.0, 0.0, 0.0), **d.observer)
    off, err_speed = held(speed)
    assert on < 1.0 < off, (on, off)
    assert err < 0.25 * err_speed and err < 0.5 * pd_err, (err, err_speed, pd_err)


def test_adaptive_default_estimate_stays_physical_and_approaches_the_truth():
    """(5.5.10) in the physical box's scale coordinates σ (P̂ = B σ̂): the plant is the model (σ = 1), P̂(0) has the
    scales 1 ± spread/2. Along the run every P̂ equals B σ̂ with σ̂ in the scale box, M̂(q) ⪰ (1 - spread) M(q)
    at the reference's configurations (positive definite: a physical arm), the estimate's Lyapunov term
    ½ σ̃ᵀ Γ_σ⁻¹ σ̃ ends below its start (never above it but for round-off-sized steps in the first samples), and
    the link error stays below half motor PD's."""
    from flexarm.control.tracking import scale_coordinates

    plant, ref, pd_err = case("so101")
    law = AdaptiveObserverTracking.default(plant, sample_time=T, reference=ref)
    box = law.default_box
    B, s0, lo, hi = scale_coordinates(box)
    assert law.scales is box and np.allclose(law.P0, B @ s0) and law.gamma.shape == s0.shape
    # the fastest estimate direction along the reference converges at 1/t_f, none faster
    rate = float(np.linalg.eigvals(np.diag(law.gamma) @ law.excitation).real.max())
    assert rate == pytest.approx(1.0 / ref.duration, rel=1e-9)
    res = fa.simulate(plant, law, ref, sample_time=T)
    assert res.status == "ok"
    S, P = np.asarray(res.internals["scales"]), np.asarray(res.internals["P_hat"])
    assert np.allclose(P, S @ B.T, rtol=1e-12, atol=1e-12)
    assert np.all(S >= lo - 1e-12) and np.all(S <= hi + 1e-12)
    links, model = LinkModel(plant), LinkModel(plant)
    qs = ref.sample(np.linspace(0.0, ref.duration, 5))["q"]
    for Pk in P[:: max(1, len(P) // 8)]:
        links.set(Pk)
        for q in qs:
            assert np.linalg.eigvalsh(links.mass(q) - (1 - box.spread) * model.mass(q)).min() > -1e-12
    assert not np.allclose(S[-1], S[0])  # it adapts
    V = 0.5 * np.sum((S - 1.0) ** 2 / law.gamma, axis=1)
    assert V[-1] < V[0] and V.max() <= V[0] * (1 + 1e-5), (V[0], V.max(), V[-1])  # (the first samples: 2e-7)
    assert float(np.max(res.metrics()["max_link_error_deg"])) < 0.5 * pd_err
