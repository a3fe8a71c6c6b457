"""Parameter sweeps and Monte Carlo studies, local by default, on a Dask cluster when given one.

>>> from flexarm.sweep import sweep, grid, uniform_samples
>>> table = sweep(my_case, uniform_samples(200, {"spread": (0.0, 0.5)}, seed=1))
>>> table = sweep(my_case, samples, client=distributed.Client("tcp://scheduler:8786"))

``case(sample) -> Scenario`` builds the run from one sample (a dict); it must be importable by the
workers (a module-level function: Dask pickles it by reference). Every sample becomes one row of the
returned ``pandas.DataFrame``: the sample's parameters (``p.<name>``), ``status`` ("ok", "diverged",
"error", "crashed", or "cancelled" after Ctrl-C, which keeps every finished row), ``t_fail`` for
diverged runs, ``error`` (the message) and the flattened metrics
(``max_link_error_deg.j1``, ...). Failures never stop the sweep and never drop a row.

Reproducibility: samples are drawn in the caller, before any work is distributed, and each row
depends only on its sample, so the same seed gives the same table on any number of workers.
"""

from __future__ import annotations

import itertools
import os
import tempfile
import traceback
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path

import numpy as np

from flexarm.errors import ConfigError, DivergenceError

IN_PROCESS_MAX = 4  # sweeps this small run in-process by default (no cluster start-up)


def grid(**axes: Iterable) -> list[dict]:
    """Full-factorial samples: ``grid(kv=[1, 2], spread=[0.1, 0.3])`` -> 4 dicts."""
    keys = list(axes)
    return [dict(zip(keys, values, strict=True)) for values in itertools.product(*(list(axes[k]) for k in keys))]


def uniform_samples(count: int, bounds: Mapping[str, tuple[float, float]], seed: int, **fixed) -> list[dict]:
    """``count`` samples, each parameter uniform in its (low, high) bounds, plus a per-sample ``seed``
    (for cases that draw their own mismatched model) and the ``fixed`` entries."""
    if int(count) != count or count < 1:
        raise ConfigError(f"count must be a positive integer, got {count!r}")
    for name, (lo, hi) in bounds.items():
        if not (np.isfinite(lo) and np.isfinite(hi) and lo <= hi):
            raise ConfigError(f"bounds[{name!r}] = ({lo}, {hi}) must be finite with low <= high")
    rng = np.random.default_rng(seed)
    seeds = rng.integers(0, 2**31 - 1, size=count)
    draws = {name: rng.uniform(lo, hi, size=count) for name, (lo, hi) in bounds.items()}
    return [{**fixed, **{k: float(v[i]) for k, v in draws.items()}, "seed": int(seeds[i])} for i in range(count)]


def run_sample(case: Callable, sample: Mapping, index: int, save_dir: str | None = None) -> dict:
    """Run one sample and return its row (never raises for a failing case)."""
    row = {"index": index, **{f"p.{k}": v for k, v in sample.items()}, "status": "ok", "t_fail": np.nan,
           "error": ""}
    try:
        scenario = case(dict(sample))
        try:
            result = scenario.run()
        except DivergenceError as exc:
            result = exc.result
            row.update(status="diverged", t_fail=float(exc.time), error=str(exc))
        row.update(_flatten(result.metrics()))
        row["status"] = row["status"] if row["status"] != "ok" else result.status
        if save_dir is not None:
            result.save(Path(save_dir) / f"sample_{index:05d}.npz")
    except Exception as exc:  # a failing case is a row, not the end of the sweep
        row.update(status="error", error=f"{type(exc).__name__}: {exc}\n{traceback.format_exc(limit=3)}")
    return row


def sweep(case: Callable, samples: Iterable[Mapping], *, client=None, n_workers: int | None = None,
          save_dir: str | os.PathLike | None = None, progress: bool = True, in_process: bool | None = None):
    """Run ``case`` on every sample; returns a DataFrame with one row per sample, in sample order.

    Parameters
    ----------
    case : callable
        ``case(sample: dict) -> Scenario`` (module-level, importable by workers).
    samples : iterable of dict
        From :func:`grid`, :func:`uniform_samples`, or any list of dicts.
    client : dask.distributed.Client or str, optional
        Run on this cluster (a Client, or a scheduler address). Default: a local cluster of
        ``n_workers`` processes (default: the number of cores) started and closed by the call, or
        in-process for sweeps of at most 4 samples.
    save_dir : path, optional
        Save each sample's Result there (``sample_<index>.npz``, written atomically).
    progress : bool
        Show a progress bar.
    in_process : bool, optional
        Force (True) or forbid (False) the in-process serial path.
    """
    import pandas as pd

    samples = [dict(s) for s in samples]
    if not samples:
        raise ConfigError("samples is empty")
    save = None if save_dir is None else str(Path(save_dir))
    if save is not None:
        Path(save).mkdir(parents=True, exist_ok=True)
    serial = in_process if in_process is not None else (client is None and len(samples) <= IN_PROCESS_MAX)
    rows: list[dict] = []
    try:
        if serial:
            for i, s in enumerate(_bar(samples, progress)):
                rows.append(run_sample(case, s, i, save))
        else:
            _distributed(case, samples, client, n_workers, save, progress, rows)
    except KeyboardInterrupt:  # Ctrl-C: keep the finished rows, mark the others
        done = {r["index"] for r in rows}
        rows += [{"index": i, **{f"p.{k}": v for k, v in s.items()}, "status": "cancelled", "t_fail": np.nan,
                  "error": "interrupted (KeyboardInterrupt) before this sample finished"}
                 for i, s in enumerate(samples) if i not in done]
    return pd.DataFrame(rows).sort_values("index").reset_index(drop=True)


def _distributed(case, samples, client, n_workers, save, progress, rows: list[dict]) -> None:
    from dask.distributed import Client, LocalCluster, as_completed

    own = None
    if client is None:
        own = LocalCluster(n_workers=n_workers or os.cpu_count() or 1, threads_per_worker=1, processes=True,
                           dashboard_address=None, silence_logs=40)
        client = Client(own)
    elif isinstance(client, str):
        client = Client(client)
    try:
        futures = [client.submit(run_sample, case, s, i, save, pure=False, key=f"flexarm-sample-{i}-{id(samples)}")
                   for i, s in enumerate(samples)]
        index_of = {f.key: i for i, f in enumerate(futures)}
        for fut in _bar(as_completed(futures), progress, total=len(futures)):
            i = index_of[fut.key]
            try:
                rows.append(fut.result())
            except Exception as exc:  # the worker died (KilledWorker) or the task could not run
                rows.append({"index": i, **{f"p.{k}": v for k, v in samples[i].items()}, "status": "crashed",
                             "t_fail": np.nan, "error": f"{type(exc).__name__}: {exc}"})
    finally:
        if own is not None:
            client.close()
            own.close()


def _flatten(metrics: Mapping) -> dict:
    out = {}
    for key, val in metrics.items():
        if isinstance(val, (list, tuple, np.ndarray)):
            for j, v in enumerate(val, start=1):
                out[f"{key}.j{j}"] = float(v)
        elif key != "status":
            out[key] = val
    return out


def _bar(iterable, progress: bool, total: int | None = None):
    if not progress:
        return iterable
    from tqdm.auto import tqdm

    return tqdm(iterable, total=total, unit="run", desc="sweep", mininterval=0.5)


def save_table(table, path: str | os.PathLike) -> Path:
    """Write a sweep table as CSV atomically (temp file + rename)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name, suffix=".tmp")
    os.close(fd)
    try:
        table.to_csv(tmp, index=False)
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path
