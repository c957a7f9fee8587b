"""Benchmark of the foundation: load david0 (52565 vertices), build W and A, compute K and H.

usage: .venv/bin/python bench/bench_foundation.py [--repeat 3] [--mesh tosca/david0.off]
Prints the best-of-`repeat` wall time of each stage and their total (target: < 2 s).
"""
import argparse
import sys
import time

import numpy as np

import fmhamil.mesh as fm
from fmhamil.curvature import gaussian_curvature, mean_curvature
from fmhamil.operators import mass, stiffness


def load(path):
    "fmhamil.mesh.load_mesh with its validation (check=True), as a user calls it."
    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")          # david's orientation warning
        return fm.load_mesh(path)


def best_of(fn, repeat):
    times, out = [], None
    for _ in range(repeat):
        t = time.perf_counter(); out = fn(); times.append(time.perf_counter() - t)
    return min(times), out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--mesh", default="tosca/david0.off", help="path relative to the data folder")
    args = ap.parse_args(argv)
    d = fm.find_data_dir()
    if d is None:
        sys.exit("reference meshes not found (../shared/data); set FMHAMIL_DATA")
    path = d / args.mesh
    t_load, M = best_of(lambda: load(path), args.repeat)
    stages = [("load", t_load),
              ("stiffness W", best_of(lambda: stiffness(M), args.repeat)[0]),
              ("mass (barycentric)", best_of(lambda: mass(M, "barycentric"), args.repeat)[0]),
              ("mass (mixed)", best_of(lambda: mass(M, "mixed"), args.repeat)[0]),
              ("gaussian_curvature K", best_of(lambda: gaussian_curvature(M), args.repeat)[0]),
              ("mean_curvature H", best_of(lambda: mean_curvature(M), args.repeat)[0])]
    loader = "fmhamil.mesh.load_mesh"
    print(f"{path.name}: {M.n_vertices} vertices, {M.n_faces} faces (loader: {loader}; best of {args.repeat}; numpy {np.__version__})")
    for name, t in stages:
        print(f"  {name:22s} {t * 1e3:8.1f} ms")
    total = sum(t for _, t in stages)
    print(f"  {'total':22s} {total * 1e3:8.1f} ms   (target < 2000 ms: {'ok' if total < 2 else 'OVER'})")


if __name__ == "__main__":
    main()
