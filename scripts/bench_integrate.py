"""Benchmark :class:`gbrom.numerics.integrate.StiffIntegrator` against ``scipy.integrate.solve_ivp(method="BDF")``.

Prints, side by side, wall time, accepted steps, f/J evaluations, LU factorisations, the error
against a tight Radau reference, and the integrator overhead per step (wall time minus the time
spent inside ``fun`` and ``jac``) for

(a) Van der Pol, mu = 1000, dense Jacobian;
(b) 2000-unknown sparse advection-diffusion-reaction problem (Fisher-KPP with advection);
(c) per-step overhead with trivially cheap right-hand sides: a 50-unknown dense stiff linear
    system (the size of the reduced model) and a 2000-unknown sparse one.

The figures are informative ratios, not pass/fail criteria.  Usage::

    python scripts/bench_integrate.py [--repeat N]
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.integrate import solve_ivp

from gbrom.numerics.integrate import StiffIntegrator


class Timed:
    """Wrap a callable and accumulate the time spent inside it."""

    def __init__(self, fn: Callable) -> None:
        self.fn = fn
        self.time = 0.0
        self.calls = 0

    def __call__(self, *args):
        t0 = time.perf_counter()
        out = self.fn(*args)
        self.time += time.perf_counter() - t0
        self.calls += 1
        return out


@dataclass
class Result:
    name: str
    wall: float
    steps: int
    fev: int
    jev: int
    nlu: int
    t_user: float
    err: float

    @property
    def overhead_us(self) -> float:
        return 1e6 * (self.wall - self.t_user) / max(self.steps, 1)

    @property
    def per_step_us(self) -> float:
        return 1e6 * self.wall / max(self.steps, 1)


def run_ours(fun, jac, t_span, y0, rtol, atol, ref, repeat: int, name: str = "gbrom NDF", **kw) -> Result:
    best = None
    for _ in range(repeat):
        f, j = Timed(fun), Timed(jac)
        t0 = time.perf_counter()
        integ = StiffIntegrator(f, j, t_span[0], y0, rtol=rtol, atol=atol, **kw)
        y = integ.advance(t_span[1])
        wall = time.perf_counter() - t0
        s = integ.stats
        err = float(np.max(np.abs(y - ref) / (atol + rtol * np.abs(ref)))) if ref is not None else np.nan
        r = Result(name, wall, s.n_steps, s.n_fev, s.n_jev, s.n_lu, f.time + j.time, err)
        if best is None or r.wall < best.wall:
            best = r
    assert best is not None
    return best


def run_scipy(fun, jac, t_span, y0, rtol, atol, ref, repeat: int) -> Result:
    best = None
    for _ in range(repeat):
        f, j = Timed(fun), Timed(jac)
        t0 = time.perf_counter()
        sol = solve_ivp(f, t_span, y0, method="BDF", jac=j, rtol=rtol, atol=atol)
        wall = time.perf_counter() - t0
        y = sol.y[:, -1]
        err = float(np.max(np.abs(y - ref) / (atol + rtol * np.abs(ref)))) if ref is not None else np.nan
        r = Result("scipy BDF", wall, sol.t.size - 1, sol.nfev, sol.njev, sol.nlu, f.time + j.time, err)
        if best is None or r.wall < best.wall:
            best = r
    assert best is not None
    return best


def report(title: str, ours: Result, ref: Result, extra: Result | None = None) -> None:
    print(f"\n== {title}")
    hdr = (
        f"{'':15s} {'wall[s]':>9s} {'steps':>7s} {'fev':>7s} {'jev':>5s} {'LU':>6s} "
        f"{'err/tol':>8s} {'us/step':>9s} {'ovh us/step':>12s}"
    )
    print(hdr)
    for r in (ours, ref) if extra is None else (ours, extra, ref):
        print(
            f"{r.name:15s} {r.wall:9.4f} {r.steps:7d} {r.fev:7d} {r.jev:5d} {r.nlu:6d} "
            f"{r.err:8.2f} {r.per_step_us:9.1f} {r.overhead_us:12.1f}"
        )
    for r in (ours,) if extra is None else (ours, extra):
        print(
            f"ratio {r.name}/scipy: wall {r.wall / ref.wall:.2f}, fev {r.fev / ref.fev:.2f}, "
            f"LU {r.nlu / max(ref.nlu, 1):.2f}, overhead/step {r.overhead_us / ref.overhead_us:.2f}"
        )


# ---------------------------------------------------------------------------- problems
def vdp(mu: float):
    def f(t, y):
        return np.array([y[1], mu * (1.0 - y[0] ** 2) * y[1] - y[0]])

    def jac(t, y):
        return np.array([[0.0, 1.0], [-2.0 * mu * y[0] * y[1] - 1.0, mu * (1.0 - y[0] ** 2)]])

    return f, jac


def adr(n: int, nu: float = 1e-3, a: float = 0.5, r: float = 5.0):
    """u_t = nu u_xx - a u_x + r u (1 - u) on (0, 1), u(0) = 1, u(1) = 0 (upwind advection)."""
    dx = 1.0 / (n + 1)
    main = np.full(n, -2.0 * nu / dx**2 - a / dx)
    lower = np.full(n - 1, nu / dx**2 + a / dx)
    upper = np.full(n - 1, nu / dx**2)
    L = sp.diags([lower, main, upper], [-1, 0, 1], format="csr")
    bc = np.zeros(n)
    bc[0] = nu / dx**2 + a / dx  # u(0) = 1

    def f(t, u):
        return L @ u + bc + r * u * (1.0 - u)

    Lc = L.tocsc()

    def jac(t, u):
        return Lc + sp.diags(r * (1.0 - 2.0 * u), format="csc")

    x = np.linspace(dx, 1 - dx, n)
    u0 = np.exp(-x / 0.02)
    return f, jac, u0


def linear_dense(n: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    lam = -np.logspace(0, 4, n)
    Q, _ = np.linalg.qr(rng.standard_normal((n, n)))
    A = (Q * lam) @ Q.T
    b = rng.standard_normal(n)

    def f(t, y):
        return A @ y + b * np.sin(20.0 * t)

    def jac(t, y):
        return A

    return f, jac, np.zeros(n)


def linear_sparse(n: int):
    dx = 1.0 / (n + 1)
    L = sp.diags([np.ones(n - 1), -2 * np.ones(n), np.ones(n - 1)], [-1, 0, 1], format="csc") / dx**2 * 1e-3
    Lr = L.tocsr()
    b = np.sin(np.linspace(0, np.pi, n))

    def f(t, y):
        return Lr @ y + b * np.sin(20.0 * t)

    def jac(t, y):
        return L

    return f, jac, np.zeros(n)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeat", type=int, default=3, help="repetitions (best wall time is reported)")
    args = ap.parse_args()
    rep = args.repeat

    # (a) Van der Pol
    f, jac = vdp(1000.0)
    y0 = np.array([2.0, 0.0])
    ts = (0.0, 3000.0)
    ref = solve_ivp(f, ts, y0, method="Radau", jac=jac, rtol=1e-12, atol=1e-12).y[:, -1]
    for rtol in (1e-4, 1e-6, 1e-8):
        atol = rtol * 1e-3
        report(
            f"(a) Van der Pol mu=1000, t in [0, 3000], rtol={rtol:g}, atol={atol:g}, dense Jacobian",
            run_ours(f, jac, ts, y0, rtol, atol, ref, rep),
            run_scipy(f, jac, ts, y0, rtol, atol, ref, rep),
        )

    # (b) sparse advection-diffusion-reaction
    n = 2000
    f, jac, u0 = adr(n)
    ts = (0.0, 2.0)
    ref = solve_ivp(f, ts, u0, method="BDF", jac=jac, rtol=1e-10, atol=1e-12).y[:, -1]
    for rtol in (1e-4, 1e-6):
        atol = 1e-8
        report(
            f"(b) advection-diffusion-reaction, n={n}, t in [0, 2], rtol={rtol:g}, sparse Jacobian",
            run_ours(f, jac, ts, u0, rtol, atol, ref, rep),
            run_scipy(f, jac, ts, u0, rtol, atol, ref, rep),
            run_ours(f, jac, ts, u0, rtol, atol, ref, rep, name="gbrom reuse0.3", lu_reuse_tol=0.3),
        )

    # (c) per-step overhead with cheap right-hand sides
    f, jac, y0 = linear_dense(50)
    ts = (0.0, 20.0)
    report(
        "(c1) overhead: 50-unknown dense stiff linear system, cheap RHS, rtol=1e-6",
        run_ours(f, jac, ts, y0, 1e-6, 1e-9, None, rep),
        run_scipy(f, jac, ts, y0, 1e-6, 1e-9, None, rep),
    )
    f, jac, y0 = linear_sparse(2000)
    report(
        "(c2) overhead: 2000-unknown sparse stiff linear system, cheap RHS, rtol=1e-6",
        run_ours(f, jac, ts, y0, 1e-6, 1e-9, None, rep),
        run_scipy(f, jac, ts, y0, 1e-6, 1e-9, None, rep),
        run_ours(f, jac, ts, y0, 1e-6, 1e-9, None, rep, name="gbrom reuse0.3", lu_reuse_tol=0.3),
    )
    print(
        "\n'ovh us/step' = (wall time - time inside fun and jac) / accepted steps; it includes the"
        " Newton linear solves and LU factorisations.  'gbrom reuse0.3' = lu_reuse_tol=0.3."
    )


if __name__ == "__main__":
    main()
