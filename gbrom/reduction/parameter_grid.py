"""Generic utilities on a tensor grid of parameter points: interpolation weights and normalised distances.

A parameter grid is a sequence of axes, each a strictly increasing 1-D array of node coordinates (e.g. the training
rotor speeds and compressibility numbers). Distances are measured in coordinates scaled axis by axis
(:func:`axis_scales`) so that parameters of different units and magnitudes compare:

* an axis with two or more nodes is scaled by its span ``axis[-1] - axis[0]``: a distance of 1 is one box width;
* a single-node axis has no span: it is scaled by the magnitude ``|axis[0]|`` of its node, so a distance along it is
  the relative deviation from the one trained value (independent of the axis's unit, as a span is); a single node
  at 0 is scaled by 1.

Nothing here knows what the parameters are.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Literal

import numpy as np

__all__ = ["axis_scales", "normalized_distance", "normalized_distance_outside", "tensor_grid_weights"]


def _check_axes(axes: Sequence[np.ndarray]) -> list[np.ndarray]:
    if isinstance(axes, np.ndarray) and axes.ndim == 1:
        raise ValueError("axes must be a sequence of 1-D arrays (one per parameter), got a single 1-D array")
    ax = []
    for d, a in enumerate(axes):
        arr = np.asarray(a, dtype=float)
        if arr.ndim != 1 or arr.size < 1:
            raise ValueError(f"axes[{d}] must be a non-empty 1-D array, got shape {arr.shape}")
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"axes[{d}] must contain only finite values")
        if arr.size > 1 and not np.all(np.diff(arr) > 0.0):
            raise ValueError(f"axes[{d}] must be strictly increasing")
        ax.append(arr)
    if not ax:
        raise ValueError("axes must contain at least one axis, got none")
    return ax


def _check_axes_point(axes: Sequence[np.ndarray], point: Sequence[float] | np.ndarray) -> tuple[list, np.ndarray]:
    ax = _check_axes(axes)
    x = np.atleast_1d(np.asarray(point, dtype=float))
    if x.shape != (len(ax),):
        raise ValueError(f"point must have {len(ax)} coordinates (one per axis), got shape {x.shape}")
    if not np.all(np.isfinite(x)):
        raise ValueError(f"point must be finite, got {x}")
    return ax, x


def _weights_1d(a: np.ndarray, x: float, kind: str) -> tuple[np.ndarray, np.ndarray]:
    if a.size == 1:
        return np.array([0]), np.array([1.0])
    if kind == "nearest":
        return np.array([int(np.argmin(np.abs(a - x)))]), np.array([1.0])
    if kind == "linear":
        i = int(np.clip(np.searchsorted(a, x, side="right") - 1, 0, a.size - 2))
        t = (x - a[i]) / (a[i + 1] - a[i])
        return np.array([i, i + 1]), np.array([1.0 - t, t])
    # Lagrange, barycentric formula of the second kind (Berrut & Trefethen, SIAM Rev. 46(3), 2004) on the
    # nodes mapped affinely to [-1, 1] (the weights are invariant under this map, which avoids overflow).
    z = 2.0 * (a - a[0]) / (a[-1] - a[0]) - 1.0
    zx = 2.0 * (x - a[0]) / (a[-1] - a[0]) - 1.0
    hit = np.flatnonzero((a == x) | (z == zx))
    if hit.size:
        w = np.zeros(a.size)
        w[hit[0]] = 1.0
        return np.arange(a.size), w
    diff = z[:, None] - z[None, :]
    np.fill_diagonal(diff, 1.0)
    bary = 1.0 / np.prod(diff, axis=1)
    terms = bary / (zx - z)
    return np.arange(a.size), terms / np.sum(terms)


def tensor_grid_weights(
    axes: Sequence[np.ndarray],
    point: Sequence[float] | np.ndarray,
    kind: Literal["linear", "lagrange", "nearest"] = "linear",
) -> tuple[np.ndarray, np.ndarray]:
    """Interpolation weights of the nodes of a tensor grid for a point.

    An interpolant ``f(point) ~ sum_j weights[j] * f(grid[indices[j]])`` with the tensor-product
    weights of one-dimensional rules:

    * ``"linear"``: multilinear (bilinear in 2-D) on the cell containing the point; outside the box the
      nearest boundary cell is extrapolated linearly.
    * ``"lagrange"``: tensor-product Lagrange polynomials through all nodes of every axis (degree
      ``len(axis) - 1``), barycentric formula; outside the box the polynomial is extrapolated.
    * ``"nearest"``: weight 1 on the nearest node (per axis, ties to the lower index).

    An axis with a single node contributes the constant weight 1.  Nodes whose weight is exactly zero
    are omitted (e.g. a point on a grid line), so only the needed nodes are returned.  The weights sum to
    1 up to round-off.  Use :func:`normalized_distance_outside` to decide whether extrapolation is
    acceptable.

    Parameters
    ----------
    axes : sequence of ndarray, each shape (n_d,)
        Strictly increasing node coordinates of every parameter axis.
    point : sequence of float, shape (d,)
        Query point, one coordinate per axis.
    kind : {"linear", "lagrange", "nearest"}, default "linear"

    Returns
    -------
    indices : ndarray of int, shape (q, d)
        Multi-indices of the grid nodes used; ``np.ravel_multi_index(indices.T, shape)`` gives flat
        indices into a C-ordered array of shape ``shape = tuple(len(a) for a in axes)``.
    weights : ndarray, shape (q,)
    """
    if kind not in ("linear", "lagrange", "nearest"):
        raise ValueError(f"kind must be one of 'linear', 'lagrange', 'nearest', got {kind!r}")
    ax, x = _check_axes_point(axes, point)
    per_axis = [_weights_1d(a, float(xi), kind) for a, xi in zip(ax, x, strict=True)]
    grids = np.meshgrid(*[p[0] for p in per_axis], indexing="ij")
    wgrids = np.meshgrid(*[p[1] for p in per_axis], indexing="ij")
    indices = np.stack([g.ravel() for g in grids], axis=1).astype(np.intp)
    weights = np.prod(np.stack([g.ravel() for g in wgrids], axis=1), axis=1)
    keep = weights != 0.0
    if not np.any(keep):  # cannot happen for sum-to-one weights; kept for safety
        keep[:] = True
    return indices[keep], weights[keep]


def axis_scales(axes: Sequence[np.ndarray]) -> np.ndarray:
    """Length that normalises each axis: its span, or ``|node|`` for a single-node axis (1 if that node is 0).

    Parameters
    ----------
    axes : sequence of ndarray, each shape (n_d,)
        Strictly increasing node coordinates.

    Returns
    -------
    ndarray, shape (d,)
        Positive scales, in the units of each axis.
    """
    ax = _check_axes(axes)
    span = np.array([a[-1] - a[0] for a in ax])
    single = np.array([abs(a[0]) if abs(a[0]) > 0.0 else 1.0 for a in ax])
    return np.where(span > 0.0, span, single)


def _scaled_norm(v: np.ndarray) -> float:
    """Euclidean norm of ``v`` without overflow in the squares (points far outside a box of huge coordinates)."""
    big = float(np.max(np.abs(v))) if v.size else 0.0
    if big == 0.0 or not np.isfinite(big):
        return big
    return big * float(np.linalg.norm(v / big))


def normalized_distance(
    axes: Sequence[np.ndarray], a: Sequence[float] | np.ndarray, b: Sequence[float] | np.ndarray
) -> float:
    """Euclidean distance between two points in axis-scaled coordinates (:func:`axis_scales`).

    Parameters
    ----------
    axes : sequence of ndarray, each shape (n_d,)
    a, b : sequence of float, shape (d,)

    Returns
    -------
    float
        ``>= 0``.
    """
    ax, xa = _check_axes_point(axes, a)
    _, xb = _check_axes_point(ax, b)
    return _scaled_norm((xa - xb) / axis_scales(ax))


def normalized_distance_outside(axes: Sequence[np.ndarray], point: Sequence[float] | np.ndarray) -> float:
    """Euclidean distance from ``point`` to the box spanned by ``axes``, in axis-scaled coordinates.

    The box is ``[axis[0], axis[-1]]`` on every axis (a single node on a single-node axis); coordinates are divided
    by :func:`axis_scales`. Returns 0 for points inside the box (boundary included).

    Parameters
    ----------
    axes : sequence of ndarray, each shape (n_d,)
        Strictly increasing node coordinates.
    point : sequence of float, shape (d,)

    Returns
    -------
    float
        ``>= 0``.
    """
    ax, x = _check_axes_point(axes, point)
    lo = np.array([a[0] for a in ax])
    hi = np.array([a[-1] for a in ax])
    excess = np.maximum(np.maximum(lo - x, x - hi), 0.0) / axis_scales(ax)
    return _scaled_norm(excess)
