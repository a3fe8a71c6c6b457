"""Acceptance of issue #16: any URDF arm, every registered law, out of the box.

Over the catalog's arms and the public arms vendored under tests/robots/ (none skipped), each with
catalogue-sized drives (:func:`flexarm.flexjoint.with_drives`, URDF damping dropped with its notice), a
default rest-to-rest reference (nonic, 1 s, ±0.3 rad per joint inside the limits) and T = 2 ms: every
registered law that has a default construction goes through :func:`flexarm.analysis.checked_law` (the
sampled-data check, retuned when needed), runs to the end with status ``ok`` and finite metrics, and
every law that models the flexibility (chapters 3-6) beats motor PD's max link error on every arm.

Print the figures with ``pytest -s tests/test_any_urdf.py``: per arm and law, the max link error [deg],
the worst spectral radius of the check and the bandwidth used.
"""

import math
import pathlib
import warnings

import numpy as np
import pytest

import flexarm as fa
from flexarm.analysis import checked_law
from flexarm.control import registry
from flexarm.flexjoint import with_drives
from flexarm.trajectories import rest_to_rest

T = 0.002
DURATION = 1.0
STEP = 0.3
ROBOTS = pathlib.Path(__file__).parent / "robots"
CATALOG_ARMS = ("panda", "ur5", "ur10", "z1", "xarm7", "so101", "kinova")
VENDORED = tuple(sorted(str(p.relative_to(ROBOTS.parent.parent)) for p in ROBOTS.glob("*/*.urdf")))
ARMS = CATALOG_ARMS + VENDORED
#: The arm of the default run: each arm takes 40-120 s of CPU (the laws, their checks and retunes, the
#: runs); the other arms are marked ``slow`` (about 15 min in all, ``pytest -m slow tests/test_any_urdf.py``).
QUICK = ("so101",)
def _param(arm):
    return pytest.param(arm, marks=[] if arm in QUICK else [pytest.mark.slow])


def load_arm(source: str):
    if source in CATALOG_ARMS:
        return fa.load(source)
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*mesh", category=UserWarning)  # meshes are not vendored
        warnings.filterwarnings("ignore", message=".*mimic", category=UserWarning)  # the gripper is locked
        return fa.load(str(ROBOTS.parent.parent / source), check_meshes=False)


def default_reference(arm) -> fa.trajectories.JointMove:
    """Nonic rest-to-rest move from the neutral pose (pulled 0.35 rad inside the limits) by ±0.3 rad,
    alternating in sign joint by joint, kept inside the limits."""
    lo, hi = arm.position_limits
    lo = np.where(np.isfinite(lo), lo, -math.pi)
    hi = np.where(np.isfinite(hi), hi, math.pi)
    q0 = np.where(hi - lo > 0.7, np.clip(arm.neutral(), lo + 0.35, hi - 0.35), 0.5 * (lo + hi))
    q1 = np.clip(q0 + STEP * np.where(np.arange(arm.n) % 2 == 0, 1.0, -1.0), lo + 0.05, hi - 0.05)
    return rest_to_rest(q0, q1, DURATION, order=9)


def laws() -> tuple[str, ...]:
    """Every registered built-in law (each has a default construction; the adaptive ones also ``frozen()``,
    the estimate held, which the check before the run linearises: :mod:`flexarm.analysis.pre_run`)."""
    return tuple(s.name for s in registry.specs() if s.builtin)


def test_every_builtin_law_has_a_default_and_the_adaptive_ones_can_hold_their_estimate():
    specs = [s for s in registry.specs() if s.builtin]
    assert len(specs) == 11 and all(s.has_default for s in specs)
    for name in ("adaptive", "tracking_adaptive"):
        assert callable(getattr(registry.get(name).cls, "frozen", None)), name


def run_arm(source: str) -> dict:
    arm = load_arm(source)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        plant = with_drives(arm)
    dropped = [str(w.message) for w in caught]
    if np.any(arm.damping > 0):  # the URDF's damping is never taken silently: one notice says it was dropped
        assert any("damping" in m for m in dropped), dropped
    assert np.all(plant.link_damping == 0.0)
    ref = default_reference(arm)
    rows = {}
    for name in laws():
        law, report = checked_law(name, plant, sample_time=T, reference=ref)
        res = fa.simulate(plant, law, ref, sample_time=T, on_divergence="return")
        m = res.metrics()
        err = float(max(m["max_link_error_deg"]))
        rows[name] = {"status": res.status, "error_deg": err, "radius": report.radius, "bandwidth": report.bandwidth,
                      "retuned": report.retuned, "finite": all(np.all(np.isfinite(v)) for v in m.values()
                                                               if isinstance(v, (float, list, np.ndarray)))}
    print(f"\n{source} (n = {arm.n}):")
    for name, r in rows.items():
        print(f"  {name:16s} max link error {r['error_deg']:9.4f} deg  radius {r['radius']:.6f}  bandwidth "
              f"{r['bandwidth']:8.3f} rad/s{'  (retuned)' if r['retuned'] else ''}")
    return rows


@pytest.mark.parametrize("source", [_param(a) for a in ARMS])
def test_every_law_runs_ok_and_the_flexible_laws_beat_motor_pd(source):
    rows = run_arm(source)
    bad = {k: r["status"] for k, r in rows.items() if r["status"] != "ok" or not r["finite"]}
    assert not bad, bad
    pd = rows["pd"]["error_deg"]
    flexible = [k for k in rows if registry.get(k).flexible_aware]
    assert {"adaptive", "robust", "hinf_flexible"} <= set(flexible)
    losers = {k: rows[k]["error_deg"] for k in flexible if not rows[k]["error_deg"] < pd}
    assert not losers, f"motor PD {pd:.4f} deg beats {losers}"


def test_the_catalog_covers_two_public_arms_outside_it():
    assert len(VENDORED) >= 2 and not set(VENDORED) & set(CATALOG_ARMS) and set(QUICK) <= set(ARMS)
