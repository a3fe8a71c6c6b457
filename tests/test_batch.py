"""simulate_batch: B rollouts in lockstep give exactly the B runs of ``simulate``.

Bit-for-bit equality with the sequential runs (different plants, a law that logs internals, a law that
reads the computed motor acceleration), a diverging rollout that stops alone with the report simulate
would give, threads = 2 equal to threads = 1, the fallback without the compiled step, bad inputs; laws
with the ``batched`` hook called once per sample for all rollouts (same bits), and where the hook is not used.
No timings here (benchmarks/bench_perf.py --batch measures 64 rollouts against 64 sequential runs).
"""

from __future__ import annotations

import numpy as np
import pytest

from _cases import BlowsAt
from flexarm.control import MotorPD, PDGravity
from flexarm.errors import ConfigError
from flexarm.flexjoint import thesis
from flexarm.protocols import Law
from flexarm.scenarios.baselines import flexible_panda
from flexarm.sim import simulate, simulate_batch
from flexarm.trajectories import cartesian_square, rest_to_rest


class Logged(PDGravity):
    """PD + gravity that logs its torque and reads q̈2c (so the batch has to form a2 like simulate)."""

    measures = frozenset({"q2", "v2", "a2"})

    def __call__(self, t, y, ref):
        self.last = super().__call__(t, y, ref) + 1e-3 * y.a2
        return self.last

    def internals(self):
        return {"u_law": self.last}


def _scara_rollouts():
    scara = thesis.scara2()
    G = scara.gear_ratio
    plants = [scara.replace(stiffness=scara.stiffness * f, rotor_inertia=scara.rotor_inertia * g)
              for f, g in ((1.0, 1.0), (0.6, 1.2), (1.5, 0.8), (0.9, 1.0), (1.2, 1.1))]
    makers = [lambda p: PDGravity(p, kp=100.0 * G, kv=2.0 * G)] * 3 + [lambda p: Logged(p, kp=80.0 * G, kv=2.0 * G),
                                                                       lambda p: BlowsAt(p, 150, kp=2000.0, kv=50.0)]
    return plants, makers, cartesian_square(profile="literal")


def _same(a, b):
    assert a.status == b.status and a.meta["substeps"] == b.meta["substeps"]
    assert a.meta["fastest_mode"] == b.meta["fastest_mode"]  # the batch sizes all plants at once: same bits
    assert a.meta.get("divergence") == b.meta.get("divergence")
    for key in ("t", "x", "u", "ee", "ee_ref"):
        np.testing.assert_array_equal(getattr(a, key), getattr(b, key))
    for group in ("y", "internals", "ref"):
        ga, gb = getattr(a, group), getattr(b, group)
        assert sorted(ga) == sorted(gb)
        for name in ga:
            np.testing.assert_array_equal(ga[name], gb[name])


@pytest.mark.parametrize("threads", [1, 2])
def test_batch_equals_the_sequential_runs(lib, threads):
    plants, makers, ref = _scara_rollouts()
    laws = [mk(p) for p, mk in zip(plants, makers, strict=True)]
    batch = simulate_batch(plants, laws, ref, duration=0.5, sample_time=1e-3, threads=threads, group=3)  # 3 + 2
    for p, mk, got in zip(plants, makers, batch, strict=True):
        _same(got, simulate(p, mk(p), ref, duration=0.5, sample_time=1e-3, on_divergence="return"))
    assert [r.status for r in batch] == ["ok"] * 4 + ["diverged"]
    # samples 0..150 kept, the NaN torque of sample 150 with them
    assert batch[-1].meta["divergence"]["signal"] == "u" and len(batch[-1].t) == 151
    assert batch[3].internals["u_law"].shape == (len(batch[3].t), 2)
    for r in batch:  # the Results own writable copies of the shared, read-only reference table
        assert r.ref["q"].flags.writeable
    # Python laws: lockstep; each Result says how its group's samples were stepped (every sample once)
    for group in (batch[:3], batch[3:]):
        split = group[0].meta["lockstep_threads"]
        assert all(r.meta["lockstep_threads"] == split for r in group)
        assert set(split) == {1, threads} and sum(split.values()) == max(len(r.t) for r in group)


def test_batch_on_the_panda_with_initial_states(lib):
    panda, q0 = flexible_panda()
    ref = rest_to_rest(q0, q0 + 0.3, 1.0, order=7)
    rng = np.random.default_rng(2)
    x0 = np.array([panda.state(q0 + 0.01 * rng.normal(size=7), np.zeros(7), None, np.zeros(7)) for _ in range(3)])
    batch = simulate_batch(panda, [PDGravity(panda, kp=400.0, kv=60.0) for _ in range(3)], ref, duration=0.3,
                           sample_time=1e-3, x0=x0, threads=2)
    for x, got in zip(x0, batch, strict=True):
        _same(got, simulate(panda, PDGravity(panda, kp=400.0, kv=60.0), ref, duration=0.3, sample_time=1e-3, x0=x))
    assert np.abs(batch[0].x - batch[1].x).max() > 1e-4  # different initial states, different runs


def test_batch_without_the_compiled_step_runs_them_in_turn(monkeypatch):
    plants, makers, ref = _scara_rollouts()
    monkeypatch.setenv("FLEXARM_NATIVE", "0")
    batch = simulate_batch(plants[:2], [mk(p) for p, mk in zip(plants, makers, strict=True)][:2], ref, duration=0.2,
                           sample_time=1e-3)
    for p, mk, got in zip(plants, makers, batch, strict=False):
        _same(got, simulate(p, mk(p), ref, duration=0.2, sample_time=1e-3))


def test_batch_reference_is_read_only_for_the_laws(lib):
    scara = thesis.scara2()

    class Vandal(PDGravity):
        def __call__(self, t, y, ref):
            ref.q[:] = 0.0  # would corrupt every other rollout's reference
            return super().__call__(t, y, ref)

    with pytest.raises(ValueError, match="read-only"):
        simulate_batch(scara, [Vandal(scara, kp=100.0, kv=2.0), PDGravity(scara, kp=100.0, kv=2.0)],
                       cartesian_square(), duration=0.05, sample_time=1e-3)


def test_batch_bad_input():
    scara = thesis.scara2()
    law = PDGravity(scara, kp=100.0, kv=2.0)
    ref = cartesian_square()
    with pytest.raises(ConfigError, match="controllers is empty"):
        simulate_batch(scara, [], ref)
    with pytest.raises(ConfigError, match="distinct"):
        simulate_batch(scara, [law, law], ref)
    with pytest.raises(ConfigError, match="3 plants for 2 controllers"):
        simulate_batch([scara] * 3, [law, PDGravity(scara, kp=100.0, kv=2.0)], ref)
    with pytest.raises(ConfigError, match="threads"):
        simulate_batch(scara, [law], ref, threads=0)
    with pytest.raises(ConfigError, match="group"):
        simulate_batch(scara, [law], ref, group=0)
    with pytest.raises(ConfigError, match="x0 has 2 rows for 1 rollouts"):
        simulate_batch(scara, [law], ref, x0=np.zeros((2, 8)))
    with pytest.raises(ConfigError, match="x0 must be a finite state"):
        simulate_batch(scara, [law], ref, x0=np.full((1, 8), np.nan))


class PI(Law):
    """A stateful user law with its own ``batched``: motor PI + D (an integral state) that reads q̈2c."""

    measures = frozenset({"q2", "v2", "a2"})
    batched_calls = 0

    def __init__(self, kp, ki, kv):  # (per joint of a 2-joint arm)
        self.kp, self.ki, self.kv = (np.broadcast_to(np.asarray(g, dtype=float), (2,)).copy() for g in (kp, ki, kv))

    def reset(self, t0, y, ref):
        self.z = np.zeros(self.kp.shape)

    def __call__(self, t, y, ref):
        e = ref.q - y.q2
        self.z = self.z + 1e-3 * e
        return ((self.kp * e + self.ki * self.z) + self.kv * (ref.dq - y.v2)) - 1e-4 * y.a2

    def memory(self):
        return self.z.copy()

    def set_memory(self, z):
        self.z = np.array(z, dtype=float)

    @staticmethod
    def batched(laws, t, y, ref):
        PI.batched_calls += 1
        e = ref.q - y.q2
        z = np.stack([law.z for law in laws]) + 1e-3 * e
        for law, row in zip(laws, z, strict=True):
            law.z = row.copy()
        kp, ki, kv = (np.stack([getattr(law, g) for law in laws]) for g in ("kp", "ki", "kv"))
        return ((kp * e + ki * z) + kv * (ref.dq - y.v2)) - 1e-4 * y.a2


class OffsetPD(MotorPD):
    """A subclass that changes ``__call__`` and inherits MotorPD.batched: it must run one call per rollout."""

    def __call__(self, t, y, ref):
        return super().__call__(t, y, ref) + 0.01


@pytest.mark.parametrize("threads", [1, 2])
def test_a_law_with_batched_runs_once_per_sample_for_all_and_equals_the_sequential_runs(lib, threads):
    """The lockstep loop calls the laws' ``batched`` hook once per sample from the second sample on (stacked
    read-only measurements, a2 included; the laws' memories moved by it), bit for bit the sequential runs,
    with one rollout diverging (it leaves the stack, the others go on)."""
    plants, _, ref = _scara_rollouts()
    G = plants[0].gear_ratio
    gains = [(60.0 * G, 5.0 * G, 1.5 * G), (80.0 * G, 2.0 * G, 2.0 * G), (50.0 * G, 0.0, 1.0 * G),
             (70.0 * G, 8.0 * G, 1.8 * G), (-4000.0 * G, 0.0, 0.0)]  # the last one pushes the arm away
    PI.batched_calls = 0
    batch = simulate_batch(plants, [PI(*g) for g in gains], ref, duration=0.3, sample_time=1e-3, threads=threads)
    N = len(batch[0].t)
    assert PI.batched_calls == N - 1
    for p, g, got in zip(plants, gains, batch, strict=True):
        _same(got, simulate(p, PI(*g), ref, duration=0.3, sample_time=1e-3, on_divergence="return"))
    assert [r.status for r in batch] == ["ok"] * 4 + ["diverged"]
    assert len(batch[-1].t) < N


def test_batched_is_used_only_where_it_matches_the_call(lib):
    """MotorPD.batched runs MotorPD laws (a subclass that keeps ``__call__`` included); a subclass that changes
    ``__call__`` runs one call per rollout (its own torques, not the inherited batched's); a law that logs,
    mixed classes or different ``measures`` get no batched call."""
    from flexarm.protocols import batched_law

    scara = thesis.scara2()

    class Same(MotorPD):
        pass

    assert batched_law([MotorPD(scara, 100.0, 2.0), MotorPD(scara, 50.0, 1.0)]) is MotorPD.batched
    assert batched_law([Same(scara, 100.0, 2.0)]) is MotorPD.batched
    assert batched_law([OffsetPD(scara, 100.0, 2.0)]) is None
    assert batched_law([MotorPD(scara, 100.0, 2.0), Same(scara, 100.0, 2.0)]) is None
    logged = PI(1.0, 0.0, 0.0)
    logged.internals = lambda: {"z": logged.z}  # (an instance override does not count: the class decides)
    assert batched_law([logged]) is PI.batched

    class LoggedPI(PI):
        def internals(self):
            return {"z": self.z}

        __call__ = PI.__call__
        batched = PI.batched

    assert batched_law([LoggedPI(1.0, 0.0, 0.0)]) is None
    ref = cartesian_square()
    batch = simulate_batch(scara, [OffsetPD(scara, 100.0, 2.0), OffsetPD(scara, 80.0, 2.0)], ref, duration=0.1,
                           sample_time=1e-3)
    for got, kp in zip(batch, (100.0, 80.0), strict=True):
        _same(got, simulate(scara, OffsetPD(scara, kp, 2.0), ref, duration=0.1, sample_time=1e-3))


def test_batched_sees_read_only_signals_and_a_wrong_shape_is_an_error(lib):
    scara = thesis.scara2()
    ref = cartesian_square()

    class Vandal(PI):
        @staticmethod
        def batched(laws, t, y, ref):
            y.q2[:] = 0.0
            return np.zeros((len(laws), 2))

        __call__ = PI.__call__

    class Short(PI):
        @staticmethod
        def batched(laws, t, y, ref):
            return np.zeros(2)

        __call__ = PI.__call__

    with pytest.raises(ValueError, match="read-only"):
        simulate_batch(scara, [Vandal(1.0, 0.0, 0.1) for _ in range(2)], ref, duration=0.05, sample_time=1e-3)
    with pytest.raises(ConfigError, match=r"Short.*batched returned u of shape \(2,\), expected \(2, 2\)"):
        simulate_batch(scara, [Short(1.0, 0.0, 0.1) for _ in range(2)], ref, duration=0.05, sample_time=1e-3)


def _choices(monkeypatch, threads, blocks, cost):
    """The counts ThreadChoice(threads) picks for the samples of ``blocks`` blocks on a fake clock where a
    sample of block j on count c takes cost(j, c) s; per block, as (count, samples) runs."""
    from flexarm.sim import batch

    now = [0.0]
    monkeypatch.setattr(batch.time, "perf_counter", lambda: now[0])
    choice, B = batch.ThreadChoice(threads), batch.ThreadChoice.BLOCK
    runs = []
    for j in range(blocks):
        block = []
        for k in range(j * B, (j + 1) * B):
            c = choice.at(k)
            if block and block[-1][0] == c:
                block[-1][1] += 1
            else:
                block.append([c, 1])
            now[0] += cost(j, c)
        runs.append([tuple(r) for r in block])
    return runs, choice


@pytest.mark.parametrize("fast", [1, 2])
def test_the_lockstep_loop_keeps_the_thread_count_its_blocks_measure_faster(monkeypatch, fast):
    """ThreadChoice on a clock where a sample costs 1 s on the ``fast`` count and 3 s on the other: blocks 0
    and 1 on one thread, block 2 measures 2 threads, then the faster count, the other measured 16, then 32,
    then 64 blocks later (it keeps losing); a measurement of the slower count stops after 4 samples."""
    from flexarm.sim import batch

    B, slow = batch.ThreadChoice.BLOCK, 3 - fast
    runs, choice = _choices(monkeypatch, 2, 150, lambda j, c: 1.0 if c == fast else 3.0)
    full, cut = [(fast, B)], [(slow, 4), (fast, B - 4)]
    if fast == 1:  # block 2 loses after 4 samples; then blocks 34 (wait 32) and 98 (64) measure 2 threads again
        want = [[(1, B)]] * 2 + [cut] + [cut if j in (34, 98) else full for j in range(3, 150)]
    else:  # blocks 0-1 slow, block 2 wins; one thread measured at 18 (wait 16), 50 (32), 114 (64)
        want = [[(1, B)]] * 2 + [full] + [cut if j in (18, 50, 114) else full for j in range(3, 150)]
    assert runs == want
    assert choice.pace == {fast: 1.0, slow: 3.0}
    assert choice.samples == {c: sum(n for block in runs for cc, n in block if cc == c) for c in (1, 2)}
    assert sum(choice.samples.values()) == 150 * B


def test_the_thread_choice_follows_a_change_of_load(monkeypatch):
    """2 threads cheaper until block 30, one thread after: the count in use keeps its place while its pace
    ties the other's last one, the measurement of block 50 switches (a whole block: it wins), and the wait is
    16 blocks again (block 66 measures 2 threads, cut after 4 samples); one thread asked: always one."""
    from flexarm.sim import batch

    B = batch.ThreadChoice.BLOCK
    runs, _ = _choices(monkeypatch, 2, 80, lambda j, c: 1.0 if (c == 2) == (j < 30) else 3.0)
    assert [r[0][0] for r in runs[3:50]] == [2] * 15 + [1] + [2] * 31  # block 18: one thread measured, cut
    assert runs[50] == [(1, B)] and all(r == [(1, B)] for r in runs[51:66]) and runs[66] == [(2, 4), (1, B - 4)]
    runs, _ = _choices(monkeypatch, 1, 10, lambda j, c: 1.0)
    assert all(r == [(1, B)] for r in runs)
