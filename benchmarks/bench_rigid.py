"""Overhead of ``flexarm.RigidArm`` over the raw Pinocchio calls it wraps.

Run: ``python benchmarks/bench_rigid.py [robot] [--rounds R]`` (default robot: panda).

For each quantity the wrapper's call is timed against the raw Pinocchio call(s) it needs on the same
Pinocchio configuration (``pin.crba``, ``pin.computeCoriolisMatrix``, ``pin.computeGeneralizedGravity``,
``pin.computeJointTorqueRegressor`` (three calls for the Slotine-Li form), ``pin.aba``). Each time is the
best of R rounds of ~10 ms ``timeit`` loops, wrapper and raw alternating, i.e. the cost without scheduler
noise (the minimum is robust on a loaded machine; a mean is not).
The wrapper adds: shape checks of its arguments, the cos/sin configuration for continuous joints, a copy of
every result (so a caller's array is never overwritten by a later call) and, for forward dynamics, the
damping term D v.
"""

from __future__ import annotations

import argparse
import timeit

import numpy as np
import pinocchio as pin

import flexarm as fa


def best_us(wrapped, raw, rounds: int) -> tuple[float, float]:
    """Best-of-``rounds`` µs per call of two callables, timed in alternation (~10 ms loops) so that a
    load spike on a shared machine hits both alike; the minimum is the cost without preemption."""
    timers = [timeit.Timer(wrapped), timeit.Timer(raw)]
    numbers = []
    for t in timers:
        n, elapsed = t.autorange()  # >= 0.2 s
        numbers.append(max(1, int(n * 0.01 / elapsed)))
    best = [np.inf, np.inf]
    for _ in range(rounds):
        for i, (t, n) in enumerate(zip(timers, numbers, strict=True)):
            best[i] = min(best[i], t.timeit(n) / n * 1e6)
    return best[0], best[1]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("robot", nargs="?", default="panda")
    parser.add_argument("--rounds", type=int, default=40, help="timing rounds per quantity (best is kept)")
    args = parser.parse_args()

    arm = fa.load(args.robot)
    model, data = arm.model, arm.model.createData()  # raw calls use their own pin.Data
    rng = np.random.default_rng(0)
    q = arm.random_configuration(rng)
    v, a, v_r = rng.standard_normal(arm.n), rng.standard_normal(arm.n), rng.standard_normal(arm.n)
    tau = arm.inverse_dynamics(q, v, a)
    qp = arm.config(q)
    zero = np.zeros(arm.n)
    damping = arm.damping
    reg = pin.computeJointTorqueRegressor

    def slotine_li_raw():
        reg(model, data, qp, zero, a)
        reg(model, data, qp, v + v_r, zero)
        reg(model, data, qp, v - v_r, zero)

    cases = [  # (quantity, raw call(s), wrapper, raw)
        ("M", "crba", lambda: arm.M(q), lambda: pin.crba(model, data, qp)),
        ("C", "computeCoriolisMatrix", lambda: arm.C(q, v), lambda: pin.computeCoriolisMatrix(model, data, qp, v)),
        ("G", "computeGeneralizedGravity", lambda: arm.G(q), lambda: pin.computeGeneralizedGravity(model, data, qp)),
        ("Y", "computeJointTorqueRegressor", lambda: arm.regressor(q, v, a), lambda: reg(model, data, qp, v, a)),
        ("Y Slotine-Li", "3x computeJointTorqueRegressor", lambda: arm.regressor(q, v, a, v_ref=v_r), slotine_li_raw),
        ("FD", "aba", lambda: arm.forward_dynamics(q, v, tau), lambda: pin.aba(model, data, qp, v, tau)),
        ("FD", "aba(tau - D v)", lambda: arm.forward_dynamics(q, v, tau),
         lambda: pin.aba(model, data, qp, v, tau - damping * v)),
        ("ID (extra)", "rnea", lambda: arm.inverse_dynamics(q, v, a), lambda: pin.rnea(model, data, qp, v, a)),
        ("ID (extra)", "rnea + D v", lambda: arm.inverse_dynamics(q, v, a),
         lambda: pin.rnea(model, data, qp, v, a) + damping * v),
    ]
    Y = arm.regressor(q, v, a)
    M = arm.M(q)

    def slotine_li_arithmetic():
        _ = v + v_r, v - v_r, np.zeros(arm.n)
        Y0, Yp = Y.copy(), Y.copy()
        Y0 += 0.25 * (Yp - Y)

    pieces = [  # what the wrapper adds, one piece at a time
        ("arm.check(v)  (shape/dtype test)", lambda: arm.check(v)),
        ("arm.config(q) (cos/sin if continuous)", lambda: arm.config(q)),
        (f"copy of a ({arm.n},) result", v.copy),
        (f"copy of M ({arm.n}, {arm.n})", M.copy),
        (f"copy of Y {Y.shape}", Y.copy),
        ("damping * v", lambda: damping * v),
        ("tau - (damping * v)", lambda: tau - damping * v),
        ("Slotine-Li arithmetic (v ± v_r, zeros, 2 copies, Y += ¼(Yp - Ym))", slotine_li_arithmetic),
    ]
    print(f"{arm!r}  (nq = {model.nq}, nv = {model.nv}; pinocchio {pin.__version__}, numpy {np.__version__})")
    print(f"best of {args.rounds} alternating timeit rounds, µs per call\n")
    print(f"{'quantity   raw call(s)':<46} {'wrapper':>9} {'raw':>9} {'ratio':>7}")
    print("-" * 74)
    worst = 0.0
    for quantity, calls, wrapped, raw in cases:
        label = f"{quantity:<13}{calls}"
        tw, tr = best_us(wrapped, raw, args.rounds)
        worst = max(worst, tw / tr)
        flag = "  > 1.5x" if tw / tr > 1.5 else ""
        print(f"{label:<46} {tw:9.2f} {tr:9.2f} {tw / tr:6.2f}x{flag}")
    print("-" * 74)
    print(f"worst ratio {worst:.2f}x (target <= ~1.5x)\n")
    print(f"{'overhead pieces':<66} {'µs':>7}")
    print("-" * 74)
    for label, fn in pieces:
        print(f"{label:<66} {best_us(fn, fn, max(args.rounds // 4, 5))[0]:7.2f}")


if __name__ == "__main__":
    main()
