"""The compiled plant step (flexarm.sim._native) against the Python reference path.

The Python path (``plant.vector_field`` + ``loop.rk4``) is the reference; the compiled step must give
the same states (bitwise in practice; asserted to 1e-12), the same closed-loop runs and the same
divergence reports, and flexarm must fall back to the Python path (one warning) when it cannot build.
No timings are asserted here (see benchmarks/bench_perf.py).
"""

from __future__ import annotations

import fcntl
import subprocess
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from _cases import BlowsAt
from flexarm import native
from flexarm.control import PDGravity
from flexarm.errors import ConfigError, DivergenceError
from flexarm.flexjoint import thesis
from flexarm.scenarios.baselines import flexible_panda
from flexarm.sim import ClosedLoop, Sensors, TorqueDisturbance, _native, simulate
from flexarm.sim.loop import rk4
from flexarm.trajectories import cartesian_square, rest_to_rest


@pytest.fixture(scope="module")
def plants():
    scara = thesis.scara2()
    panda, q0 = flexible_panda()
    return {"scara2": (scara, scara.arm.neutral() + np.array([0.3, -0.8])), "panda": (panda, q0)}


def _random_state(plant, q0, rng):
    n = plant.n
    q1 = q0 + 0.2 * rng.standard_normal(n)
    q2 = q1 + 1e-3 * rng.standard_normal(n)
    return np.concatenate([q1, rng.standard_normal(n), q2, rng.standard_normal(n)])


@pytest.mark.parametrize("name", ["scara2", "panda"])
def test_field_and_rk4_match_the_python_path(lib, plants, name):
    plant, q0 = plants[name]
    nat = _native.NativePlant(plant, lib)
    f = plant.vector_field()
    rng = np.random.default_rng(1)
    for _ in range(5):
        x, u = _random_state(plant, q0, rng), 10.0 * rng.standard_normal(plant.n)
        np.testing.assert_allclose(nat.field(x, u), f(0.0, x, u), rtol=0, atol=1e-12)
        np.testing.assert_allclose(nat.field(x, u), plant.dynamics(x, u), rtol=0, atol=1e-12)
        for h, m in ((1e-3, 1), (2.5e-4, 4), (1e-4, 37)):
            x_c, bad = nat.rk4(x, u, h, m, bound=1e6)
            assert bad == -1
            np.testing.assert_allclose(x_c, rk4(f, 0.0, x, u, h, m), rtol=0, atol=1e-12)


@pytest.mark.parametrize("name", ["scara2", "panda"])
def test_bound_run_steps_like_the_python_path(lib, plants, name):
    plant, q0 = plants[name]
    nat, f = _native.NativePlant(plant, lib), plant.vector_field()
    rng = np.random.default_rng(2)
    N, n = 30, plant.n
    X, U = np.empty((N, 4 * n)), 5.0 * rng.standard_normal((N, n))
    X[0] = _random_state(plant, q0, rng)
    advance = nat.bind(X, U, 5e-4, 2, 1e6)
    x = X[0].copy()
    for k in range(N):
        assert advance(k) == -1
        if k < N - 1:
            x = rk4(f, 0.0, x, U[k], 5e-4, 2)
            np.testing.assert_allclose(X[k + 1], x, rtol=0, atol=1e-12)
    U[3, 1] = np.nan
    assert advance(3) == 4 * n + 1  # a bad torque is reported, nothing stepped
    X[5, 0] = 1e7
    assert advance(5) >= 0  # the runaway bound is applied to the new state


@pytest.mark.parametrize("name", ["scara2", "panda"])
def test_frame_positions_match_pinocchio(lib, plants, name):
    plant, q0 = plants[name]
    nat = _native.NativePlant(plant, lib)
    Q = q0 + 0.3 * np.random.default_rng(3).standard_normal((6, plant.n))
    want = np.array([plant.arm.frame_position(q) for q in Q])
    np.testing.assert_allclose(nat.frame_positions(Q, plant.arm._ee), want, rtol=0, atol=1e-12)


def test_frame_positions_read_state_rows_in_place_and_in_batches(lib, plants):
    natives, buffers, want = [], [], []
    rng = np.random.default_rng(8)
    for name, rows in (("scara2", 7), ("panda", 5), ("panda", 0), ("panda", 1)):
        plant, q0 = plants[name]
        n = plant.n
        X = rng.standard_normal((rows, 4 * n)) * 0.3
        X[:, :n] += q0
        natives.append(_native.NativePlant(plant, lib))
        buffers.append(X[:, :n])  # a column slice: rows 4n doubles apart, read in place
        want.append(np.array([plant.arm.frame_position(q) for q in X[:, :n]]).reshape(rows, 3))
        np.testing.assert_array_equal(natives[-1].frame_positions(X[:, :n], plant.arm.ee_frame_id), want[-1])
        np.testing.assert_array_equal(natives[-1].frame_positions(X[::-1, :n], plant.arm.ee_frame_id),
                                      want[-1][::-1])  # not row-contiguous: copied
    fids = [plants[name][0].arm.ee_frame_id for name in ("scara2", "panda", "panda", "panda")]
    for threads in (1, 2):
        got = _native.frame_positions_batch(lib, natives, buffers, fids, threads)
        for g, w in zip(got, want, strict=True):
            np.testing.assert_array_equal(g, w)
    with pytest.raises(ConfigError, match=r"configurations must be \(rows, 2\), got shape \(3, 7\)"):
        natives[0].frame_positions(np.zeros((3, 7)), fids[0])


def _cases(plants):
    scara, _ = plants["scara2"]
    G = scara.gear_ratio
    yield scara, PDGravity(scara, kp=100.0 * G, kv=2.0 * G), cartesian_square(profile="literal"), 0.3
    panda, q0 = plants["panda"]
    yield panda, PDGravity(panda, kp=400.0, kv=60.0), rest_to_rest(q0, q0 + 0.3, 1.0, order=7), 0.2


def test_simulate_is_the_same_on_both_paths(lib, plants, monkeypatch):
    for plant, law, ref, duration in _cases(plants):
        for sensors in (None, Sensors(noise={"q2": 1e-4}, delay=1, seed=3)):
            runs = {}
            for flag in ("0", "1"):
                monkeypatch.setenv("FLEXARM_NATIVE", flag)
                runs[flag] = simulate(plant, law, ref, duration=duration, sample_time=1e-3, sensors=sensors)
            a, b = runs["0"], runs["1"]
            assert a.meta["substeps"] == b.meta["substeps"] and a.status == b.status == "ok"
            for got, want in ((b.x, a.x), (b.u, a.u), (b.ee, a.ee), (b.ee_ref, a.ee_ref)):
                np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)
            for s in a.y:
                np.testing.assert_allclose(b.y[s], a.y[s], rtol=0, atol=1e-12)


def test_loop_uses_the_native_step_only_in_the_plain_case(lib, plants, monkeypatch):
    plant, law, ref, _ = next(_cases(plants))
    monkeypatch.setenv("FLEXARM_NATIVE", "1")
    assert ClosedLoop(plant, law, ref, sample_time=1e-3, sensors=Sensors()).native is not None
    dist = TorqueDisturbance(0.0)
    assert ClosedLoop(plant, law, ref, sample_time=1e-3, sensors=Sensors(), disturbances=[dist]).native is None
    assert ClosedLoop(plant, law, ref, sample_time=1e-3, sensors=Sensors(), method="reference").native is None
    monkeypatch.setenv("FLEXARM_NATIVE", "0")
    assert ClosedLoop(plant, law, ref, sample_time=1e-3, sensors=Sensors()).native is None


class _Blows(BlowsAt):
    """BlowsAt with (empty) internals, asked for every sample."""

    def internals(self):
        return {}


def test_divergence_is_reported_the_same_on_both_paths(lib, plants, monkeypatch):
    plant, _, ref, _ = next(_cases(plants))
    for kwargs in ({"runaway": 1e-3}, {}):
        out = {}
        for flag in ("0", "1"):
            monkeypatch.setenv("FLEXARM_NATIVE", flag)
            with pytest.raises(DivergenceError) as err:
                simulate(plant, _Blows(plant, 20), ref, duration=0.1, sample_time=1e-3, **kwargs)
            out[flag] = err.value.result
        a, b = out["0"], out["1"]
        assert a.meta["divergence"] == b.meta["divergence"]
        np.testing.assert_array_equal(a.x, b.x)
        np.testing.assert_array_equal(a.u, b.u)


def test_falls_back_to_python_with_one_warning(plants, monkeypatch, tmp_path):
    plant, law, ref, _ = next(_cases(plants))
    monkeypatch.setenv("FLEXARM_NATIVE", "1")
    monkeypatch.setenv("FLEXARM_CACHE", str(tmp_path))
    monkeypatch.setenv("CXX", str(tmp_path / "no-such-compiler"))
    for name, fresh in (("_loaded", {}), ("_why", {}), ("_warned", set())):  # restored after the test
        monkeypatch.setattr(native, name, fresh)
    with pytest.warns(RuntimeWarning, match="native plant step unavailable"):
        loop = ClosedLoop(plant, law, ref, sample_time=1e-3, sensors=Sensors())
    assert loop.native is None
    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # warned once only
        res = simulate(plant, law, ref, duration=0.05, sample_time=1e-3)
    assert res.status == "ok"
    assert not list(tmp_path.rglob("*.so"))  # nothing half-built left behind


def test_direct_loop_equals_the_general_loop(lib, plants, monkeypatch):
    """The kernel's direct path (ideal sensors, no observer, no saturation: the law on the state row) and
    its general path (sensor chain, ClosedLoop.decide) produce the same runs bit for bit, and the same
    divergence report."""
    import flexarm.sim.kernel as kernel

    direct, taken = kernel.fast_path, []

    def spy(loop):
        taken.append(direct(loop))
        return taken[-1]

    def general_only(loop):  # what the kernel would do without its direct path
        return False

    monkeypatch.setenv("FLEXARM_NATIVE", "1")
    for plant, law, ref, duration in _cases(plants):
        runs = []
        for fn in (spy, general_only):
            monkeypatch.setattr(kernel, "fast_path", fn)
            runs.append(simulate(plant, law, ref, duration=duration, sample_time=1e-3))
        assert any(taken), "the PD + gravity run did not take the direct path"
        a, b = runs
        for key in ("x", "u", "ee"):
            np.testing.assert_array_equal(getattr(a, key), getattr(b, key))
        for s in a.y:
            np.testing.assert_array_equal(a.y[s], b.y[s])
    plant, _, ref, _ = next(_cases(plants))
    out = []
    for fn in (direct, general_only):
        monkeypatch.setattr(kernel, "fast_path", fn)
        with pytest.raises(DivergenceError) as err:
            simulate(plant, BlowsAt(plant, 20), ref, duration=0.1, sample_time=1e-3)
        out.append(err.value.result)
    assert out[0].meta["divergence"] == out[1].meta["divergence"]
    assert out[0].meta["divergence"]["signal"] == "u" and len(out[0].t) == 21
    np.testing.assert_array_equal(out[0].x, out[1].x)


def test_compiled_twins_are_reused_only_for_an_unchanged_plant(lib, plants, monkeypatch):
    """A run hands its compiled twin back; the next run on the same plant reuses it (same result), and a
    plant whose (writable) parameter arrays were edited in place gets a fresh twin, never a stale one."""
    monkeypatch.setenv("FLEXARM_NATIVE", "1")
    scara = thesis.scara2()  # a private plant: its stiffness is edited below
    _, law, ref, _ = next(_cases(plants))
    first = simulate(scara, law, ref, duration=0.1, sample_time=1e-3)
    idle = _native._idle[scara][1]
    assert len(idle) == 1
    twin = idle[0]
    again = simulate(scara, law, ref, duration=0.1, sample_time=1e-3)
    assert _native._idle[scara][1] == [twin]  # taken and handed back
    np.testing.assert_array_equal(first.x, again.x)
    scara.stiffness[:] *= 0.5
    softer = simulate(scara, law, ref, duration=0.1, sample_time=1e-3)
    monkeypatch.setenv("FLEXARM_NATIVE", "0")
    python = simulate(scara, law, ref, duration=0.1, sample_time=1e-3)
    np.testing.assert_array_equal(softer.x, python.x)
    assert np.abs(softer.x - first.x).max() > 1e-6


def test_the_compiled_step_refuses_substep_counts_it_cannot_run(lib, plants):
    """The substep count crosses the ABI as int64 and the step refuses (REFUSED, output untouched) a count
    < 1 or > 2^31 - 1 and a non-finite or non-positive step. Through the old 32-bit count, 2^32 + 1 wrapped
    to 1 (one silent step) and 15.6e9 to a negative count (no step at all, reported ok)."""
    plant, q0 = plants["scara2"]
    nat = _native.NativePlant(plant, lib)
    x, u = plant.state(q0), np.zeros(2)
    assert lib.fj_max_substeps() == _native.MAX_SUBSTEPS_PER_CALL == 2**31 - 1

    def raw(h, m):
        out = np.full(8, 7.0)
        return lib.fj_rk4(nat.handle, x.ctypes.data, u.ctypes.data, h, m, 1e6, out.ctypes.data), out

    for m in (2**32 + 1, 15_640_000_000, 2**31, 0, -1, -(2**40)):
        code, out = raw(1e-4, m)
        assert code == _native.REFUSED and np.all(out == 7.0)
    for h in (0.0, -1e-4, np.nan, np.inf):
        assert raw(h, 1)[0] == _native.REFUSED
    code, out = raw(1e-4, 1)
    assert code == -1 and not np.all(out == 7.0)
    with pytest.raises(ConfigError, match=r"RK4 substeps must be an integer in \[1, 2147483647\], got 4294967297"):
        nat.rk4(x, u, 1e-4, 2**32 + 1)
    with pytest.raises(ConfigError, match="RK4 substeps must be an integer"):
        nat.rk4(x, u, 1e-4, True)
    X, U = np.zeros((3, 8)), np.zeros((3, 2))
    X[0] = x
    with pytest.raises(ConfigError, match="RK4 substeps must be an integer"):
        nat.bind(X, U, 1e-4, 0, 1e6)
    with pytest.raises(ConfigError, match="RK4 step must be finite and > 0"):
        nat.bind(X, U, np.nan, 2, 1e6)
    assert lib.fj_bind(nat.handle, X.ctypes.data, U.ctypes.data, 3, 1e-4, 2**33, 1e6) == _native.REFUSED
    assert lib.fj_advance(nat.handle, 0) == _native.REFUSED  # a refused bind binds nothing: no step
    assert np.all(X[1:] == 0.0)
    advance = nat.bind(X, U, 1e-4, 2, 1e6)
    assert advance(0) == -1 and lib.fj_advance(nat.handle, 3) == _native.REFUSED  # outside the run


def _fake_compiler(monkeypatch, tmp_path, returncode=0):
    """FLEXARM_CACHE in tmp_path and subprocess.run replaced by a 'compiler' that writes the library file."""
    monkeypatch.setenv("FLEXARM_CACHE", str(tmp_path))
    monkeypatch.setenv("CXX", "/opt/fake/bin/g++")
    calls = []

    def run(cmd, **kwargs):
        calls.append(cmd)
        if returncode == 0:
            Path(cmd[cmd.index("-o") + 1]).write_bytes(b"not really a library")
        return subprocess.CompletedProcess(cmd, returncode, "", "error: fake")

    monkeypatch.setattr(native.subprocess, "run", run)
    return calls


def test_the_compile_says_what_it_builds_and_where_it_caches(monkeypatch, tmp_path, capsys):
    """One line on stderr when the compile starts (terminal or not: pytest's capture is no terminal), one when
    it is done; nothing when the library is cached; a failure says so before the error."""
    calls = _fake_compiler(monkeypatch, tmp_path)
    path = _native.build()
    lines = capsys.readouterr().err.splitlines()
    assert len(calls) == 1 and path.parent.parent == tmp_path / "native"
    assert len(lines) == 2
    assert lines[0].startswith("flexarm: compiling the plant step (once, up to ~2 min: _plant.cpp")
    assert lines[0].endswith(str(path))
    assert "_plant.cpp with g++" in lines[0]
    assert lines[1].startswith("flexarm: plant step compiled in ") and lines[1].endswith(f"cached in {path.parent}")
    assert _native.build() == path and capsys.readouterr().err == "" and len(calls) == 1


def test_the_compile_says_when_it_fails_and_when_it_waits(monkeypatch, tmp_path, capsys):
    calls = _fake_compiler(monkeypatch, tmp_path / "a", returncode=1)
    with pytest.raises(RuntimeError, match=r"compiling _plant\.cpp failed"):
        _native.build()
    lines = capsys.readouterr().err.splitlines()
    assert len(calls) == 2 and len(lines) == 2  # with OpenMP, then without
    assert lines[1].startswith("flexarm: compiling the plant step failed after ")
    # another process holds the build lock: one line says so, then the build goes on when it is released
    _fake_compiler(monkeypatch, tmp_path / "b")
    target_dir = native.cache_dir() / native.key(_native.SOURCE, _native.ABI_VERSION)
    target_dir.mkdir(parents=True)
    done = []
    with open(target_dir / ".lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        worker = threading.Thread(target=lambda: done.append(_native.build()))
        worker.start()
        said = ""
        for _ in range(100):
            said += capsys.readouterr().err
            if said:
                break
            time.sleep(0.05)
        assert said.startswith(f"flexarm: another process is compiling the plant step into {target_dir}; waiting")
        assert not done
    worker.join(10)
    assert done == [target_dir / "_plant.so"]
    assert "flexarm: plant step compiled in" in capsys.readouterr().err


def test_build_all_builds_every_registered_kernel_and_reports_a_failure(monkeypatch, tmp_path, capsys):
    """`flexarm compile` (make test runs it first): every registered kernel is built, two compilers at a time;
    one that fails is a line on stderr and exit status 1, the others are still built."""
    import importlib

    from flexarm.cli import main

    for module in ("flexarm.sim._native", "flexarm.observers._native", "flexarm.control._native_laws"):
        importlib.import_module(module)  # registered before KERNELS is swapped: nothing real is built here
    good, bad = tmp_path / "good.cpp", tmp_path / "bad.cpp"
    good.write_text("// fake kernel")
    bad.write_text("// fake kernel that fails")
    monkeypatch.setattr(native, "KERNELS", {})
    monkeypatch.setitem(native.KERNELS, good, (1, "good kernel"))
    monkeypatch.setitem(native.KERNELS, bad, (1, "bad kernel"))
    monkeypatch.setenv("FLEXARM_CACHE", str(tmp_path / "cache"))
    monkeypatch.setenv("CXX", "/opt/fake/bin/g++")

    def run(cmd, **kwargs):
        if "bad.cpp" in " ".join(cmd):
            return subprocess.CompletedProcess(cmd, 1, "", "error: fake")
        Path(cmd[cmd.index("-o") + 1]).write_bytes(b"not really a library")
        return subprocess.CompletedProcess(cmd, 0, "", "")

    monkeypatch.setattr(native.subprocess, "run", run)
    monkeypatch.setattr(native, "command", lambda source, out, openmp=True, where=None:
                        ["/opt/fake/bin/g++", str(source), "-o", str(out)])
    monkeypatch.setattr(native, "prefix", lambda: tmp_path)
    assert main(["compile", "--jobs", "2"]) == 1
    out, err = capsys.readouterr()
    assert f"flexarm: good kernel: {native.cache_dir()}" in out and out.rstrip().endswith("good.so")
    assert "flexarm: bad kernel: not built (RuntimeError: compiling bad.cpp failed: error: fake)" in err
    assert "compiling the good kernel (once" in err and "compiling the bad kernel failed after" in err


# --------------------------------------------------------------------------- the model as arrays
def _every_joint_type_arm():
    """A RigidArm whose chain has each 1-DOF joint type the kernels rebuild (RX, RY, RZ, PX, PY, PZ, an
    unaligned revolute and an unaligned prismatic), random placements, inertias and armature."""
    import pinocchio as pin

    from flexarm.dynamics import RigidArm

    rng = np.random.default_rng(11)
    joints = [pin.JointModelRX(), pin.JointModelRY(), pin.JointModelRZ(), pin.JointModelPX(), pin.JointModelPY(),
              pin.JointModelPZ(), pin.JointModelRevoluteUnaligned(0.48, -0.6, 0.64),
              pin.JointModelPrismaticUnaligned(0.0, 0.6, 0.8)]
    model, parent = pin.Model(), 0
    for k, joint in enumerate(joints):
        placement = pin.SE3(pin.rpy.rpyToMatrix(*rng.uniform(-1.0, 1.0, 3)), rng.uniform(-0.2, 0.2, 3))
        parent = model.addJoint(parent, joint, placement, f"j{k}")
        model.addJointFrame(parent, -1)
        root = rng.standard_normal((3, 3))
        inertia = pin.Inertia(rng.uniform(0.5, 2.0), rng.uniform(-0.1, 0.1, 3), root @ root.T + 0.1 * np.eye(3))
        model.appendBodyToJoint(parent, inertia, pin.SE3.Identity())
        model.addBodyFrame(f"l{k}", parent, pin.SE3(np.eye(3), rng.uniform(-0.1, 0.1, 3)), -1)
    model.armature = rng.uniform(0.0, 0.01, model.nv)
    model.lowerPositionLimit[:], model.upperPositionLimit[:] = -3.0, 3.0
    return RigidArm(model, name="every joint type")


def test_the_rebuilt_model_is_the_python_model_bit_for_bit_for_every_joint_type(lib):
    """The kernels rebuild the Pinocchio model from native.model_arrays: for each joint type (the same class
    as in the Python model: RZ and RevoluteUnaligned(0, 0, 1) round differently), the unaligned axes, the
    armature and the frames, ABA, RK4, the frame positions and the law kernels' regressor and jet are
    bitwise the Python path's."""
    from flexarm.control import _native_laws
    from flexarm.control._common import link_jet, link_regressor
    from flexarm.flexjoint import FlexibleJointArm

    arm = _every_joint_type_arm()
    plant = FlexibleJointArm(arm, stiffness=800.0, rotor_inertia=2e-3, link_damping=0.02, motor_damping=0.1)
    assert _native.supports(plant)
    nat, f = _native.NativePlant(plant, lib), plant.vector_field()
    rng = np.random.default_rng(12)
    n = plant.n
    for _ in range(4):
        x, u = _random_state(plant, np.zeros(n), rng), rng.standard_normal(n)
        np.testing.assert_array_equal(nat.field(x, u), f(0.0, x, u))
        x_c, bad = nat.rk4(x, u, 2.5e-4, 4, bound=1e6)
        assert bad == -1
        np.testing.assert_array_equal(x_c, rk4(f, 0.0, x, u, 2.5e-4, 4))
    Q = 0.4 * rng.standard_normal((5, n))
    for fid in (arm._ee, arm.model.getFrameId("l3"), arm.model.nframes - 1):
        want = np.array([_frame_position(arm, q, fid) for q in Q])
        np.testing.assert_array_equal(nat.frame_positions(Q, fid), want)
    laws = _native_laws.library()
    if laws is None:
        pytest.skip("native law kernels unavailable")
    k = _native_laws.kernel(plant, plant)
    for _ in range(4):
        q, v, a, vr, q2, v2 = (rng.standard_normal(n) for _ in range(6))
        np.testing.assert_array_equal(k.link_regressor(q, v, a, vr), link_regressor(plant, q, v, a, vr))
        a1, j1 = link_jet(plant, q, v, q2, v2)
        ka1, kj1 = k.link_jet(q, v, q2, v2, plant.stiffness, plant.link_damping)
        np.testing.assert_array_equal(ka1, a1)
        np.testing.assert_array_equal(kj1, j1)


def _frame_position(arm, q, fid):
    import pinocchio as pin

    data = arm.model.createData()
    pin.forwardKinematics(arm.model, data, q)
    return pin.updateFramePlacement(arm.model, data, fid).translation.copy()


def test_model_arrays_refuse_a_joint_type_they_do_not_carry():
    """A joint the kernels cannot rebuild is refused by name and type (the callers then warn and keep the
    Python path), never rebuilt as something else."""
    import pinocchio as pin

    for joint, short in ((pin.JointModelRUBZ(), "JointModelRUBZ"), (pin.JointModelSpherical(), "JointModelSpherical"),
                         (pin.JointModelHZ(0.1), "JointModelHZ")):
        model = pin.Model()
        model.addJoint(model.addJoint(0, pin.JointModelRZ(), pin.SE3.Identity(), "shoulder"), joint,
                       pin.SE3.Identity(), "wrist")
        with pytest.raises(ConfigError, match=rf"joint 'wrist' \(index 2\) is a {short}: the compiled kernels"):
            native.model_arrays(model)


def test_the_cache_key_covers_the_headers_a_kernel_includes(tmp_path):
    """Editing a shared header (#include "../_pinocchio_model.hpp") rebuilds the kernels that include it; a
    quoted include that is missing is an error naming it."""
    (tmp_path / "sub").mkdir()
    source, header = tmp_path / "sub" / "k.cpp", tmp_path / "shared.hpp"
    source.write_text('#include <vector>\n#include "../shared.hpp"\nint f() { return g(); }\n')
    header.write_text('#include "inner.hpp"\ninline int g() { return h(); }\n')
    (tmp_path / "inner.hpp").write_text("inline int h() { return 1; }\n")
    assert native.local_includes(source) == [header.resolve(), (tmp_path / "inner.hpp").resolve()]
    before = native.key(source, 1, tmp_path)
    (tmp_path / "inner.hpp").write_text("inline int h() { return 2; }\n")
    assert native.key(source, 1, tmp_path) != before
    assert native.key(source, 1, tmp_path) == native.key(source, 1, tmp_path)
    header.unlink()
    with pytest.raises(RuntimeError, match=r'k.cpp includes "../shared.hpp", which is not at'):
        native.key(source, 1, tmp_path)


def test_every_kernel_source_finds_its_shared_header():
    """The package's kernels find the shared headers they include (the model builder; the split Pinocchio passes
    of the law and observer kernels) where the compiler will, and the headers ship as package data."""
    import re
    from pathlib import Path

    from flexarm.control import _native_laws
    from flexarm.observers import _native as _native_observers

    both = ["_pinocchio_model.hpp", "_pinocchio_split.hpp"]
    rigid = "_hinf_steps.hpp"  # the chapter-6 steps of the per-sample law kernel and of the loop
    for source, headers in ((_native.SOURCE, ["_pinocchio_model.hpp", rigid]), (_native_laws.SOURCE, [*both, rigid]),
                            (_native_observers.SOURCE, both)):
        assert [h.name for h in native.local_includes(source)] == headers
    data = re.search(r'^"flexarm" = \[(.*?)\]', (Path(__file__).parents[1] / "pyproject.toml").read_text(), re.M)
    assert data is not None and {*both, rigid} <= set(re.findall(r'"([^"]+)"', data.group(1)))


def test_build_all_starts_the_largest_source_first_and_reports_in_registration_order(monkeypatch, tmp_path):
    """Longest build first (the source's size standing for it), so that it does not run alone at the end;
    the report keeps the registration order."""
    sources = {name: tmp_path / f"{name}.cpp" for name in ("small", "large", "medium")}
    for name, size in (("small", 10), ("large", 1000), ("medium", 100)):
        sources[name].write_text("/" * size)
    monkeypatch.setattr(native, "KERNELS", {})
    for name, source in sources.items():
        native.register(source, abi=1, what=name)
    started = []
    monkeypatch.setattr(native, "build", lambda source, *, abi, what, verbose: started.append(what) or source)
    report = native.build_all(jobs=1, verbose=False)
    assert started == ["large", "medium", "small"]
    assert [what for what, _, _ in report] == ["small", "large", "medium"]
    assert [path for _, path, _ in report] == list(sources.values())
