"""Tests of fmhamil.viz: colours, colour bar, camera, MeshView buffers (float32, only the colour buffer changes
on recolouring), ViewRow's linked cameras, bad inputs, and the update time on a 52k-vertex mesh."""

import numpy as np
import pytest
from matplotlib import colormaps

from fmhamil.errors import FmhamilError, NonFiniteError, OptionError, ShapeError
from fmhamil.mesh import icosphere, torus, vertex_normals
from fmhamil.viz import (MeshView, ViewRow, camera_for, color_limits, colorbar_html, look_at_quaternion,
                         scalar_colors)


def _rot(q):
    x, y, z, w = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


@pytest.fixture(scope="module")
def sphere():
    return icosphere(3)


def test_scalar_colors_match_matplotlib():
    v = np.linspace(-1, 2, 50)
    c = scalar_colors(v, "YlOrRd", 0, 1)
    ref = colormaps["YlOrRd"](np.clip(v, 0, 1))[:, :3]
    assert c.dtype == np.float32 and np.allclose(c, ref, atol=1e-6)
    assert np.allclose(scalar_colors([np.inf, 0, 1], "viridis")[0], colormaps["viridis"](1.0)[:3])


def test_report_agrees(sphere):
    from fmhamil.report import value_colors
    v = sphere.vertices[:, 0] ** 2
    assert np.allclose(scalar_colors(v, "turbo", 0.1, 0.7), value_colors(v, "turbo", 0.1, 0.7)[:, :3], atol=1e-6)


def test_limits_and_bar():
    assert color_limits([1, 2, np.inf]) == (1.0, 2.0)
    assert color_limits([-1, 3], symmetric=True) == (-3.0, 3.0)
    h = colorbar_html("viridis", 0, 0.25, "err <b>")
    assert "linear-gradient" in h and "&lt;b&gt;" in h and "0.25" in h


@pytest.mark.parametrize("bad", [lambda: scalar_colors([np.nan]), lambda: scalar_colors([1.0], "nope"),
                                 lambda: color_limits([1.0], 2.0, 1.0), lambda: camera_for(icosphere(1), up="w")])
def test_bad_inputs(bad):
    with pytest.raises(FmhamilError):
        bad()


@pytest.mark.parametrize("pos", [(0, -5, 0), (3, 1, 2), (-1, 0.2, -4), (0.1, 0.1, 9)])
def test_look_at(pos):
    R = _rot(look_at_quaternion(pos, (0, 0, 0), (0, 0, 1)))
    assert np.allclose(R @ R.T, np.eye(3), atol=1e-9)
    assert np.allclose(R @ [0, 0, -1], -np.asarray(pos) / np.linalg.norm(pos), atol=1e-9)   # looks at the origin


def test_camera_frames_mesh():
    m = torus()
    cam = camera_for(m)
    d = np.linalg.norm(cam.position)
    r = np.linalg.norm(m.vertices - (m.vertices.min(0) + m.vertices.max(0)) / 2, axis=1).max()
    assert d * np.sin(np.radians(cam.fov) / 2) > r and cam.near < d < cam.far


def test_meshview_buffers(sphere):
    v = MeshView(sphere, sphere.vertices[:, 2], cmap="viridis", label="z")
    attrs = v.geometry.attributes
    assert set(attrs) == {"position", "normal", "color", "index"}
    assert all(attrs[k].array.dtype == np.float32 for k in ("position", "normal", "color"))
    assert np.array_equal(attrs["index"].array, sphere.faces.ravel().astype(np.uint32))
    assert np.allclose(attrs["normal"].array, vertex_normals(sphere), atol=1e-6)
    pos, nrm = attrs["position"].array, attrs["normal"].array
    f = np.cos(3 * sphere.vertices[:, 0])
    v.set_values(f, cmap="RdBu_r", symmetric=True)
    assert attrs["position"].array is pos and attrs["normal"].array is nrm       # only the colour buffer changed
    lo, hi = color_limits(f, symmetric=True)
    assert np.array_equal(v.colors, scalar_colors(f, "RdBu_r", lo, hi)) and (v.vmin, v.vmax) == (lo, hi)
    assert v.timings["total"] > 0
    with pytest.raises(ShapeError):
        v.set_values(np.zeros(5))
    with pytest.raises(ShapeError):
        v.set_colors(np.zeros((sphere.n_vertices, 2)))


def test_set_vertices(sphere):
    v = MeshView(sphere)
    v.set_vertices(sphere.vertices * [1, 1, 3])
    assert np.allclose(v.position.array[:, 2].max(), 3, atol=1e-5)
    assert np.allclose(np.linalg.norm(v.normal.array, axis=1), 1, atol=1e-5)


def test_viewrow_linked_cameras(sphere):
    row = ViewRow([sphere, torus(), icosphere(1)], values=[sphere.vertices[:, 0], None, None], titles=["a", "b", "c"],
                  cmap=["viridis", "magma", "viridis"])
    # one camera per view, each a child of its own view's scene only (a three.js object has one parent: a camera shared by
    # several scenes is not updated when another scene is drawn, and the dragged view stayed stale in the browser)
    assert row.cameras[0] is row.camera and len({id(c) for c in row.cameras}) == 3
    for v, cam in zip(row.views, row.cameras):
        assert v.camera is cam and v.renderer.camera is cam and v.controls.controlling is cam and cam in v.scene.children
        assert all(cam not in w.scene.children for w in row.views if w is not v)
        assert len(cam.children) == 1 and cam.position == row.camera.position and cam.quaternion == row.camera.quaternion
    assert len({id(c.children[0]) for c in row.cameras}) == 3                      # a head light in every scene
    # each canvas has one OrbitControls per camera of the row, its own camera's first; no two renderers share a controls
    for v, cs in zip(row.views, row.controls):
        assert v.renderer.controls == cs and cs[0] is v.controls
        assert sorted(id(c.controlling) for c in cs) == sorted(id(c) for c in row.cameras)
    assert len({id(c) for cs in row.controls for c in cs}) == 9
    # the pivots (targets) are linked to the first view's own controls; the cameras' poses are not linked
    hub = row[0].controls
    assert {id(l.target[0]) for l in row.links} == {id(c) for cs in row.controls for c in cs if c is not hub}
    assert all(l.source == (hub, "target") and l.target[1] == "target" for l in row.links)
    one = ViewRow([sphere])
    assert one.links == [] and one.controls == [[one[0].controls]]
    assert row[0].values is not None and row[1].values is None and row[0].cmap == "viridis"
    assert len(row.widget.children) == 3


def test_update_52k_replaces_only_the_colour_buffer():      # its speed: bench/bench_viz.py
    m = torus(256, 206)
    v = MeshView(m, m.vertices[:, 2])
    pos = v.position.array
    for i in range(3): v.set_values(np.sin(m.vertices[:, 0] + i))
    assert np.allclose(v.colors, scalar_colors(np.sin(m.vertices[:, 0] + 2), v.cmap, v.vmin, v.vmax))
    assert v.position.array is pos
