"""Colour-update time of a 3D mesh view (pythreejs buffers; Python side: colour map, assignment, serialisation).

usage: .venv/bin/python bench/bench_viz.py [--repeat 10]
"""
import argparse, time, warnings
import numpy as np
from fmhamil.mesh import find_data_dir, load_mesh, torus
from fmhamil.viz import MeshView

ap = argparse.ArgumentParser(); ap.add_argument("--repeat", type=int, default=10); a = ap.parse_args()
d = find_data_dir()
with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    m = load_mesh(d / "tosca" / "david0.off") if d is not None else torus(256, 206)
v = MeshView(m, m.vertices[:, 2])
ts = []
for i in range(a.repeat):
    t = time.perf_counter(); v.set_values(np.sin(m.vertices[:, 2] / 10 + i)); ts.append(time.perf_counter() - t)
print(f"{m.name} ({m.n_vertices} vertices): colour update median {1e3 * np.median(ts):.1f} ms, max {1e3 * max(ts):.1f} ms "
      f"over {a.repeat}; last update: " + ", ".join(f"{k} {1e3 * x:.2f} ms" for k, x in v.timings.items()))
