"""Sweeps: serial and on a real LocalCluster give the same table; failures are rows, not crashes."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from flexarm.errors import ConfigError
from flexarm.scenarios.studies import square_mismatch
from flexarm.sweep import grid, run_sample, save_table, sweep, uniform_samples


def crashing_case(sample):
    """Kills its worker process for the sample marked 'crash' (a segfault stand-in)."""
    if sample.get("crash"):
        import os

        os._exit(13)
    return square_mismatch(sample)


def test_grid_and_uniform_samples_are_reproducible():
    g = grid(law=["pd", "computed_torque"], spread=[0.1, 0.2, 0.3])
    assert len(g) == 6 and g[0] == {"law": "pd", "spread": 0.1} and g[-1] == {"law": "computed_torque", "spread": 0.3}
    a = uniform_samples(50, {"spread": (0.0, 0.5)}, seed=7, law="pd")
    b = uniform_samples(50, {"spread": (0.0, 0.5)}, seed=7, law="pd")
    assert a == b
    spreads = np.array([s["spread"] for s in a])
    assert spreads.min() >= 0.0 and spreads.max() <= 0.5 and spreads.std() > 0.1
    assert len({s["seed"] for s in a}) == 50
    with pytest.raises(ConfigError, match="bounds"):
        uniform_samples(3, {"spread": (1.0, 0.0)}, seed=0)
    with pytest.raises(ConfigError, match="count"):
        uniform_samples(0, {}, seed=0)


def test_failures_become_rows():
    rows = sweep(square_mismatch, [{"law": "pd", "gain_scale": 100.0, "duration": 0.4},  # G² K_v reading: unstable
                                   {"law": "bogus"},
                                   {"law": "pd", "duration": 0.2}], progress=False)
    assert list(rows["status"]) == ["diverged", "error", "ok"]
    assert 0 < rows.loc[0, "t_fail"] < 0.4 and "diverged at t" in rows.loc[0, "error"]
    assert np.isfinite(rows.loc[0, "max_link_error_deg.j1"])  # metrics of the partial result are kept
    assert "law must be one of" in rows.loc[1, "error"]
    assert rows.loc[2, "max_link_error_deg.j1"] > 0


def test_local_cluster_matches_serial_to_the_last_bit(tmp_path):
    samples = uniform_samples(6, {"spread": (0.0, 0.5)}, seed=3, law="computed_torque", duration=0.3)
    serial = sweep(square_mismatch, samples, in_process=True, progress=False)
    from dask.distributed import Client, LocalCluster

    with LocalCluster(n_workers=2, processes=True, threads_per_worker=1, dashboard_address=None) as cluster, \
            Client(cluster) as client:
        parallel = sweep(square_mismatch, samples, client=client, progress=False, save_dir=tmp_path / "results")
        # a worker killed mid-run: that sample is marked, the others are intact
        import dask

        with dask.config.set({"distributed.scheduler.allowed-failures": 0}):
            crashed = sweep(crashing_case, [samples[0], {**samples[1], "crash": True}, samples[2]], client=client,
                            progress=False)
    pd.testing.assert_frame_equal(serial, parallel, check_exact=True)
    assert (serial["status"] == "ok").all()
    assert len(list((tmp_path / "results").glob("sample_*.npz"))) == 6
    assert list(crashed["status"]) == ["ok", "crashed", "ok"]
    assert "KilledWorker" in crashed.loc[1, "error"]
    assert crashed.loc[0, "max_link_error_deg.j1"] == serial.loc[0, "max_link_error_deg.j1"]
    out = save_table(parallel, tmp_path / "table.csv")
    back = pd.read_csv(out)
    assert np.allclose(back["max_link_error_deg.j1"], parallel["max_link_error_deg.j1"], rtol=1e-12)


def test_run_sample_row_layout():
    row = run_sample(square_mismatch, {"law": "pd", "duration": 0.1}, index=4)
    assert row["index"] == 4 and row["p.law"] == "pd" and row["status"] == "ok"
    assert {"max_link_error_deg.j1", "max_link_error_deg.j2", "max_cartesian_error_m", "rms_du.j2"} <= set(row)


def interrupting_case(sample):
    if sample.get("stop"):
        raise KeyboardInterrupt
    return square_mismatch(sample)


def test_ctrl_c_keeps_the_finished_rows():
    samples = [{"law": "pd", "duration": 0.1}, {"law": "pd", "duration": 0.1, "stop": True},
               {"law": "pd", "duration": 0.1}]
    rows = sweep(interrupting_case, samples, in_process=True, progress=False)
    assert list(rows["status"]) == ["ok", "cancelled", "cancelled"]
    assert rows.loc[0, "max_link_error_deg.j1"] > 0 and "interrupted" in rows.loc[1, "error"]


def test_models_drawn_inside_table_6_1():
    from flexarm.flexjoint import thesis

    sc = square_mismatch({"law": "computed_torque", "box": "table_6_1", "seed": 5, "duration": 0.1})
    inside = thesis.scara2_bounds().contains(sc.controller.model)
    assert all(v.all() for v in inside.values())
    assert not np.allclose(sc.controller.model.stiffness, thesis.scara2().stiffness)
    with pytest.raises(ConfigError, match="box must be"):
        square_mismatch({"law": "pd", "box": "nope"})
