"""Parameter sweeps and Monte Carlo studies, local by default, on a Dask cluster when given one.

>>> from flexarm.sweep import sweep, grid, uniform_samples
>>> table = sweep(my_case, uniform_samples(200, {"spread": (0.0, 0.5)}, seed=1))  # doctest: +SKIP
>>> table = sweep(my_case, samples, client=distributed.Client("tcp://scheduler:8786"))  # doctest: +SKIP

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
          save_dir: str | os.PathLike | None = None, progress: bool = True, in_process: bool | None = None,
          journal: str | os.PathLike | None = None):
    """Run ``case`` on every sample; returns a DataFrame with one row per sample, in sample order.

    Parameters
    ----------
    case : callable
        ``case(sample: dict) -> Scenario`` (module-level, importable by workers).
    samples : iterable of dict
        From :func:`grid`, :func:`uniform_samples`, or any list of dicts.
    client : dask.distributed.Client or str, optional
        Run on this cluster (a Client, or a scheduler address). Default: a local cluster of
        ``n_workers`` processes started and closed by the call, or in-process for sweeps of at most 4
        samples.
    n_workers : int, optional
        The number of worker processes of that local cluster (default: the number of cores); unused
        with ``client``.
    save_dir : path, optional
        Save each sample's Result there (``sample_<index>.npz``, written atomically).
    progress : bool
        Show a progress bar.
    in_process : bool, optional
        Force (True) or forbid (False) the in-process serial path.
    journal : path, optional
        A JSON-lines file to which every row is appended (and fsynced) as soon as it finishes, so a
        killed sweep loses no finished row. When the file exists, the rows of samples that already
        finished (status ok, diverged or error, same index and parameters) are taken from it and not
        run again; cancelled and crashed samples are run again (resumable sweeps).

    Notes
    -----
    A cluster that fails as a whole (e.g. a nanny that cannot restart a killed worker) ends the sweep
    with the rows it has; the others are marked ``crashed`` with the cluster's error, and a warning says
    so.
    """
    import pandas as pd

    samples = [dict(s) for s in samples]
    if not samples:
        raise ConfigError("samples is empty")
    save = None if save_dir is None else str(Path(save_dir))
    if save is not None:
        Path(save).mkdir(parents=True, exist_ok=True)
    rows: list[dict] = []
    todo = list(range(len(samples)))
    writer = None
    if journal is not None:
        done = _resume(Path(journal), samples)
        rows += done.values()
        todo = [i for i in todo if i not in done]
        writer = _Journal(Path(journal), list(done.values()))
    serial = in_process if in_process is not None else (client is None and len(todo) <= IN_PROCESS_MAX)
    sink = rows if writer is None else writer.bind(rows)
    try:
        if not todo:
            pass
        elif serial:
            for i in _bar(todo, progress):
                sink.append(run_sample(case, samples[i], i, save))
        else:
            _distributed(case, samples, todo, client, n_workers, save, progress, sink)
    except KeyboardInterrupt:  # Ctrl-C: keep the finished rows, mark the others
        rows += _unfinished(samples, rows, "cancelled", "interrupted (KeyboardInterrupt) before this sample finished")
    except Exception as exc:  # the cluster itself failed: end with what finished, saying so
        import warnings

        lost = _unfinished(samples, rows, "crashed", f"the cluster failed before this sample finished "
                                                     f"({type(exc).__name__}: {exc})")
        warnings.warn(f"sweep: the cluster failed ({type(exc).__name__}: {exc}); {len(rows)} rows finished and are "
                      f"kept, {len(lost)} marked crashed", RuntimeWarning, stacklevel=2)
        rows += lost
    finally:
        if writer is not None:
            writer.close()
    return pd.DataFrame(rows).sort_values("index").reset_index(drop=True)


#: Statuses of finished rows that a resumed sweep keeps (deterministic outcomes); the others are rerun.
FINISHED = ("ok", "diverged", "error")


def _unfinished(samples, rows, status: str, message: str) -> list[dict]:
    done = {r["index"] for r in rows}
    return [{"index": i, **{f"p.{k}": v for k, v in s.items()}, "status": status, "t_fail": np.nan,
             "error": message} for i, s in enumerate(samples) if i not in done]


def _resume(path: Path, samples: list[dict]) -> dict[int, dict]:
    """Rows of ``path`` (JSON lines) whose index and parameters match a sample and that finished."""
    import json
    import warnings

    if not path.exists():
        return {}
    done, lines = {}, path.read_text(encoding="utf-8").splitlines()
    for k, line in enumerate(lines):
        try:
            row = json.loads(line)
        except ValueError:
            if k != len(lines) - 1:  # only the last line can be torn (a kill while appending)
                warnings.warn(f"sweep journal {path}: line {k + 1} is not JSON; ignored", stacklevel=3)
            continue
        i = row.get("index") if isinstance(row, dict) else None
        if not isinstance(i, int) or not 0 <= i < len(samples) or row.get("status") not in FINISHED:
            continue
        params = {key[2:]: v for key, v in row.items() if key.startswith("p.")}
        if params == samples[i]:
            done[i] = row
    return done


class _Journal:
    """Appends rows to a JSON-lines file, one fsynced line per finished row."""

    def __init__(self, path: Path, keep: list[dict]):
        import json

        from flexarm._io import atomic_write

        self._json = json
        atomic_write(path, "".join(json.dumps(r, default=_plain) + "\n" for r in keep))  # drop stale rows
        self._fh = open(path, "a", encoding="utf-8")  # closed in close()
        self._rows: list[dict] | None = None

    def bind(self, rows: list[dict]) -> _Journal:
        self._rows = rows
        return self

    def append(self, row: dict) -> None:
        self._rows.append(row)
        self._fh.write(self._json.dumps(row, default=_plain) + "\n")
        self._fh.flush()
        os.fsync(self._fh.fileno())

    def close(self) -> None:
        self._fh.close()


def _plain(value):
    return value.item() if isinstance(value, np.generic) else str(value)


def _distributed(case, samples, todo, client, n_workers, save, progress, rows) -> None:
    from dask.distributed import Client, LocalCluster, as_completed

    own = None
    if client is None:
        own = LocalCluster(n_workers=n_workers or os.cpu_count() or 1, threads_per_worker=1, processes=True,
                           dashboard_address=None, silence_logs=40)
        client = Client(own)
    elif isinstance(client, str):
        client = Client(client)
    try:
        futures = [client.submit(run_sample, case, samples[i], i, save, pure=False,
                                 key=f"flexarm-sample-{i}-{id(samples)}") for i in todo]
        index_of = {f.key: i for i, f in zip(todo, futures, strict=True)}
        for fut in _bar(as_completed(futures), progress, total=len(futures)):
            i = index_of[fut.key]
            try:
                row = fut.result()
            except Exception as exc:  # the worker died (KilledWorker) or the task could not run
                row = {"index": i, **{f"p.{k}": v for k, v in samples[i].items()}, "status": "crashed",
                       "t_fail": np.nan, "error": f"{type(exc).__name__}: {exc}"}
            rows.append(row)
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
    """Write a sweep table as CSV atomically (temp file, fsync, rename: ``flexarm._io.atomic_write``)."""
    from flexarm._io import atomic_write

    return atomic_write(path, table.to_csv(index=False))
