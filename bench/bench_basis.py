"""Eigen-solve and mu-preview timings (issue: spectral bases).

Prints, for each shape, the wall and CPU time of k=100 Laplace-Beltrami pairs by fmhamil's default route (block
shift-invert Lanczos on the symmetric-reduced problem with a CHOLMOD factor from cholespy), by fmhamil's ARPACK route
(method='arpack', the same factor) and by scipy's default route that pyFM uses (eigsh(W, M=A, sigma=-1e-8) with
SuperLU), interleaved in the same run, with the ratios and the residuals; then the reduced-Hamiltonian preview time
per mu. CPU time is the steadier figure on a shared machine; OMP_NUM_THREADS=1 compares the work done.

    .venv/bin/python bench/bench_basis.py [--shapes wolf0,david0] [--k 100] [--repeat 2]
"""
import argparse
import time
import warnings

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as sla

from fmhamil.basis import ReducedHamiltonian, hamiltonian_basis, lbo_basis, principal_angles
from fmhamil.eigen import _LANCZOS_BLOCK, eigensolve
from fmhamil.mesh import find_data_dir, load_mesh, normalize_unit_area
from fmhamil.operators import mass, stiffness


def residual(W, a, lam, X):
    R = (W @ X - a[:, None] * X * lam) / np.sqrt(a)[:, None]
    return np.linalg.norm(R, axis=0).max() / np.abs(lam).max()


def scipy_route(W, a, k):
    "pyFM's route: eigsh(W, M=A, sigma=-1e-8) in shift-invert mode, scipy factorising W + 1e-8 A with SuperLU."
    v0 = np.random.default_rng(0).standard_normal(W.shape[0])
    return sla.eigsh(W, k=k, M=sp.diags(a), sigma=-1e-8, which="LM", v0=v0)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--shapes", default="wolf0,david0")
    ap.add_argument("--k", type=int, default=100)
    ap.add_argument("--repeat", type=int, default=2)
    args = ap.parse_args()
    data = find_data_dir(required=True)
    warnings.simplefilter("ignore")
    for name in args.shapes.split(","):
        M = load_mesh(data / "tosca" / f"{name}.off")
        unit, _, _ = normalize_unit_area(M)
        W, a = stiffness(unit), mass(unit)
        routes = {"fmhamil block Lanczos": lambda: eigensolve(W, a, args.k),
                  "fmhamil ARPACK+CHOLMOD": lambda: eigensolve(W, a, args.k, method="arpack"),
                  "scipy eigsh+SuperLU": lambda: scipy_route(W, a, args.k)}
        wall = {r: [] for r in routes}; cpu = {r: [] for r in routes}; out = {}
        for _ in range(args.repeat):      # interleaved, so load changes hit all routes alike
            for r, f in routes.items():
                t, c = time.perf_counter(), time.process_time()
                out[r] = f()
                wall[r].append(time.perf_counter() - t); cpu[r].append(time.process_time() - c)
        lam, X, info = out["fmhamil block Lanczos"]
        base = "scipy eigsh+SuperLU"
        print(f"{name} (n={M.n_vertices}, k={args.k}), best of {args.repeat}, wall s / CPU s (ratio to scipy's route):")
        for r in routes:
            w, c = min(wall[r]), min(cpu[r])
            lr, Xr = out[r][:2]
            print(f"  {r:24s} {w:6.2f} / {c:6.2f}  ({w / min(wall[base]):.2f} / {c / min(cpu[base]):.2f})  residual "
                  f"{residual(W, a, lr, Xr):.1e}  max |eigenvalue - ours| {np.abs(np.sort(lr) - lam).max():.1e}")
        print(f"  block Lanczos: {info['steps']} steps of {_LANCZOS_BLOCK} solves, factor {info['factor_time']:.2f} s")
        t = time.perf_counter(); R = ReducedHamiltonian(M, m=300, cache=False); setup = time.perf_counter() - t
        per = []
        for mu in (100.0, 500.0, 1000.0, 5000.0):
            t = time.perf_counter(); Bm = R.basis(mu, args.k); per.append(time.perf_counter() - t)
        ex_t = time.perf_counter(); E = hamiltonian_basis(M, args.k, 1000.0, cache=False); ex_t = time.perf_counter() - ex_t
        A = R.basis(1000.0, args.k)
        rel = np.abs(A.values - E.values) / np.maximum(np.abs(E.values), 1)
        print(f"  mu preview (m=300): set-up {setup:.2f} s (incl. the 300-function LBO basis), per mu "
              f"{np.median(per):.3f} s (max {max(per):.3f}); exact basis at mu=1000 {ex_t:.2f} s; "
              f"preview vs exact at mu=1000: max rel eigenvalue error {rel.max():.1e}, "
              f"largest principal angle first 10 vs 15 {np.degrees(principal_angles(A, E, 10, 15).max()):.2f} deg")


if __name__ == "__main__":
    main()
