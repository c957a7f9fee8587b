"""The paper's Fig. 1, measured: reconstruct the coordinates from k LBO vs k Hamiltonian functions.

Prints the mean reconstruction error (units of sqrt(area)) over all vertices, at the sharp features
(the top 5% of heat-smoothed |K|: finger, paw, ear and tail tips) and elsewhere.

    .venv/bin/python bench/bench_fig1.py [--shapes wolf0,david0] [-k 150] [--mu 5000]
"""
import argparse
import time
import warnings

import numpy as np

from fmhamil.basis import hamiltonian_basis, lbo_basis
from fmhamil.curvature import gaussian_curvature, heat_smooth
from fmhamil.mesh import find_data_dir, load_mesh, normalize_unit_area


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--shapes", default="wolf0,david0")
    ap.add_argument("-k", type=int, default=150)
    ap.add_argument("--mu", type=float, default=5000.0)
    args = ap.parse_args()
    warnings.simplefilter("ignore")
    data = find_data_dir(required=True)
    for name in args.shapes.split(","):
        M = load_mesh(data / "tosca" / f"{name}.off")
        unit, _, _ = normalize_unit_area(M)
        Ks = np.abs(heat_smooth(unit, gaussian_curvature(unit), 1e-4))
        feat = Ks >= np.percentile(Ks, 95)
        for label, make in [("LBO", lambda: lbo_basis(M, args.k)),
                            (f"Hamiltonian mu={args.mu:g} minmax", lambda: hamiltonian_basis(M, args.k, args.mu)),
                            ("Hamiltonian mu=1 raw K", lambda: hamiltonian_basis(M, args.k, 1.0, normalize="none"))]:
            t = time.perf_counter(); B = make(); el = time.perf_counter() - t
            e = np.linalg.norm(B.reconstruct(B.project(unit.vertices)) - unit.vertices, axis=1)
            print(f"{name} k={args.k} {label:>28}: mean {e.mean():.2e}, features {e[feat].mean():.2e}, "
                  f"elsewhere {e[~feat].mean():.2e}  ({el:.1f} s)")


if __name__ == "__main__":
    main()
