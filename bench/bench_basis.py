"""Eigen-solve and mu-preview timings (issue: spectral bases).

Prints, for each shape, the time of k=100 Laplace-Beltrami pairs by fmhamil's route (shift-invert
Lanczos on the symmetric-reduced problem with a CHOLMOD factor from cholespy, SuperLU without it)
and by scipy's default route that pyFM uses (eigsh(W, M=A, sigma=-1e-8) with SuperLU), measured in
the same run, with the ratio and the residuals; then the reduced-Hamiltonian preview time per mu.

    .venv/bin/python bench/bench_basis.py [--shapes wolf0,david0] [--k 100] [--repeat 2]
"""
import argparse
import time
import warnings

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as sla

from fmhamil.basis import ReducedHamiltonian, eigensolve, hamiltonian_basis, lbo_basis, principal_angles
from fmhamil.mesh import find_data_dir, load_mesh, normalize_unit_area
from fmhamil.operators import mass, stiffness


def residual(W, a, lam, X):
    R = (W @ X - a[:, None] * X * lam) / np.sqrt(a)[:, None]
    return np.linalg.norm(R, axis=0).max() / np.abs(lam).max()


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
        ours, base = [], []
        for _ in range(args.repeat):      # interleaved, so load changes hit both routes alike
            t = time.perf_counter(); lam, X, info = eigensolve(W, a, args.k); ours.append(time.perf_counter() - t)
            v0 = np.random.default_rng(0).standard_normal(M.n_vertices)
            t = time.perf_counter()
            lam0, X0 = sla.eigsh(W, k=args.k, M=sp.diags(a), sigma=-1e-8, which="LM", v0=v0)
            base.append(time.perf_counter() - t)
        o, b = min(ours), min(base)
        print(f"{name} (n={M.n_vertices}, k={args.k}): fmhamil {o:.2f} s [{info['backend']}], "
              f"scipy eigsh+SuperLU {b:.2f} s, ratio {o / b:.2f}; residual ours {residual(W, a, lam, X):.1e} "
              f"scipy {residual(W, a, lam0, X0):.1e}; max eigenvalue difference {np.abs(np.sort(lam0) - lam).max():.1e}")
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
