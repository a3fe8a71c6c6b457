"""Matplotlib figures of a Result (the thesis-style set: errors, torques, deflections, path)."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg") if matplotlib.get_backend().lower() == "agg" else None
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def result_figure(res):
    """One figure: link error [deg], torque [N m], deflection q1 - q2 [deg], end-point path, and up to
    two logged internals (parameter estimates, Lyapunov function) when present."""
    extra = [k for k in res.internals if res.internals[k].ndim <= 2][:2]
    rows = 2 + (1 if extra else 0)
    fig, axes = plt.subplots(rows, 2, figsize=(11, 3.2 * rows), constrained_layout=True)
    t, names = res.t, res.meta.get("joint_names", [f"j{i + 1}" for i in range(res.n)])
    ax = axes[0, 0]
    ax.plot(t, np.degrees(res.link_error))
    ax.set(title="link tracking error e = q1 - q1d", xlabel="t [s]", ylabel="deg")
    ax.legend(names, fontsize=7)
    ax = axes[0, 1]
    ax.step(t, res.u, where="post")
    ax.set(title="motor torque u (link level)", xlabel="t [s]", ylabel="N m")
    ax = axes[1, 0]
    ax.plot(t, np.degrees(res.q1 - res.q2))
    ax.set(title="joint deflection q1 - q2", xlabel="t [s]", ylabel="deg")
    ax = axes[1, 1]
    if res.ee is not None and res.ee_ref is not None:
        ax.plot(res.ee_ref[:, 0], res.ee_ref[:, 1], "k--", lw=1, label="desired")
        ax.plot(res.ee[:, 0], res.ee[:, 1], lw=1, label="actual")
        ax.set(title="end-point path (x-y)", xlabel="x [m]", ylabel="y [m]")
        ax.axis("equal")
        ax.legend(fontsize=7)
    for i, key in enumerate(extra):
        ax = axes[2, i]
        ax.plot(t, res.internals[key].reshape(len(t), -1))
        ax.set(title=key, xlabel="t [s]")
    if extra and len(extra) == 1:
        axes[2, 1].axis("off")
    fig.suptitle(f"{res.meta.get('controller', '')} on {res.meta.get('plant', '')} "
                 f"(T = {1e3 * res.meta.get('sample_time', 0):.3g} ms, status {res.status})")
    return fig


def sweep_figure(table, metric: str = "max_cartesian_error_m", by: str = "p.law"):
    """Success rate and the distribution of ``metric`` (box plot, log scale) per group of a sweep table."""
    groups = sorted(table[by].unique()) if by in table else [None]
    fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(11, 3.8), constrained_layout=True)
    rates, labels, data = [], [], []
    for g in groups:
        sub = table if g is None else table[table[by] == g]
        ok = sub[sub["status"] == "ok"]
        rates.append(100.0 * len(ok) / max(len(sub), 1))
        labels.append(f"{g}\n(n={len(sub)})")
        data.append(ok[metric].astype(float).to_numpy() if metric in ok else np.zeros(0))
    ax0.bar(labels, rates, color="tab:blue")
    ax0.set(title="success rate (status ok)", ylabel="%", ylim=(0, 105))
    ax1.boxplot([d if d.size else [np.nan] for d in data], tick_labels=labels, whis=(5, 95), showfliers=True)
    ax1.set_yscale("log")
    ax1.set(title="successful runs (whiskers 5-95 %)", ylabel=metric)
    for ax in (ax0, ax1):
        ax.tick_params(axis="x", labelsize=7)
    return fig
