"""Left-to-right sums: the products of the Python reference paths that a compiled kernel reproduces bit for bit.

A BLAS product (``@``) sums in an order of its own (blocked, with FMA) that C++ cannot reproduce; these
helpers sum each row or column strictly left to right (``np.add.accumulate``, cumsum's ufunc: sequential
running sums), the order the compiled kernels' loops use (compiled with ``-ffp-contract=off``, no FMA).

Neutral layer (numpy only, docs/architecture.md), so that every layer with a compiled twin can use them:
the laws (``flexarm.control._common`` re-exports them) and the observers' link model
(:meth:`flexarm.observers.LinkModel.set`, whose realisation of π the compiled adaptive step repeats).
"""

from __future__ import annotations

import math

import numpy as np

_accumulate = np.add.accumulate  # cumsum's ufunc: left-to-right running sums


def dot_rows(A: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``A @ x`` (A (m, k), x (k,) -> (m,)) with each row summed left to right (a cumulative sum), the order
    the compiled kernels use, so that both round alike (BLAS's order is its own). ``np.add.accumulate``
    along the first axis of the transposed products: the same sequential sums as ``cumsum`` along the rows,
    with less dispatch."""
    return _accumulate((A * x).T, axis=0)[-1]


def dot_cols(A: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``A.T @ x`` (A (m, k), x (m,) -> (k,)) with each column summed top to bottom (a cumulative sum), the
    order the compiled kernels use."""
    return _accumulate(A * x[:, None], axis=0)[-1]


def vdot(a: np.ndarray, b: np.ndarray) -> float:
    """``a @ b`` (both (k,)) summed left to right (a cumulative sum), the order the compiled kernels use."""
    return float(_accumulate(a * b)[-1])


def finite_sum(x: np.ndarray) -> bool:
    """True when the sum of ``x`` is finite (every entry finite, unless the sum overflows): the compiled steps'
    torque test. A compiled step does not check its inputs; on a non-finite torque the law redoes the sample on
    its Python path, which reports a non-finite input (NonFiniteError naming it) as before."""
    return math.isfinite(sum(x.tolist()))
