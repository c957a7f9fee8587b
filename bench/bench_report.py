"""Render times of the report figures (matplotlib, Agg) on the reference meshes.

usage: .venv/bin/python bench/bench_report.py [--shapes wolf0,david0] [--repeat 3]
"""
import argparse, time, warnings
import numpy as np
from fmhamil.mesh import find_data_dir, load_mesh
from fmhamil.report import error_heatmap_figure, figure_png, render_mesh

ap = argparse.ArgumentParser(); ap.add_argument("--shapes", default="wolf0,david0"); ap.add_argument("--repeat", type=int, default=3)
a = ap.parse_args()
data = find_data_dir(required=True)
for name in a.shapes.split(","):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore"); m = load_mesh(data / "tosca" / f"{name}.off")
    r, p, h = [], [], []
    for _ in range(a.repeat):
        t = time.perf_counter(); ax = render_mesh(m, m.vertices[:, 2]); r.append(time.perf_counter() - t)
        t = time.perf_counter(); figure_png(ax.figure, dpi=110); p.append(time.perf_counter() - t)
        t = time.perf_counter(); figure_png(error_heatmap_figure(m, np.linspace(0, 0.3, m.n_vertices))); h.append(time.perf_counter() - t)
    print(f"{name} ({m.n_faces} faces): render {min(r):.2f} s, PNG {min(p):.2f} s, heat-map figure + PNG {min(h):.2f} s (best of {a.repeat})")
