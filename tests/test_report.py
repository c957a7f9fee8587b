"""Tests of fmhamil.report: colours from values, the camera, rendering (not blank, painter's order), heat maps
(colours are the colormap of the errors), texture transfer (exact through the ground truth), fmap and accuracy
figures, and the self-contained HTML report; bad inputs raise fmhamil's errors."""
import base64
import re
import time
import warnings

import numpy as np
import pytest
from matplotlib import colormaps
from matplotlib.colors import Normalize

from fmhamil.data import synthetic_pair
from fmhamil.errors import FmhamilError, NonFiniteError, OptionError, ShapeError
from fmhamil.evaluation import accuracy_curve
from fmhamil.mesh import TriMesh, icosphere, load_mesh
from fmhamil.report import (accuracy_figure, auto_view, checkerboard, error_heatmap_figure, errors_on_target,
                            face_colors, figure_png, fmap_figure, html_report, render_mesh, save_figure,
                            target_to_source, texture_colors, texture_figure, texture_transfer, texture_uv,
                            value_colors, view_frame)


@pytest.fixture(scope="module")
def pair():
    return synthetic_pair(n_vertices=1000, seed=0)


@pytest.fixture(scope="module")
def sphere():
    return icosphere(2)


def pixels(fig):
    fig.canvas.draw()
    return np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()


def face_key(F):
    return np.sort(F, 1) @ np.array([1, 1 << 20, 1 << 40])


# colours ---------------------------------------------------------------------------------------------------

def test_value_colors_is_the_colormap_clipped():
    v = np.array([-1.0, 0.0, 0.1, 0.2, 0.25, 7.0, np.inf])
    got = value_colors(v, "viridis", 0.0, 0.25)
    want = colormaps["viridis"](np.clip(np.minimum(v, 1e300) / 0.25, 0, 1))
    assert np.array_equal(got, want)
    assert np.array_equal(got[0], got[1]) and np.array_equal(got[4], got[5]) and np.array_equal(got[5], got[6])
    auto = value_colors([2.0, 4.0, 3.0], "magma")                          # default limits: the data range
    assert np.array_equal(auto, colormaps["magma"](Normalize(2, 4)([2.0, 4.0, 3.0])))
    assert np.array_equal(value_colors([5.0, 5.0]), np.tile(colormaps["viridis"](0.0), (2, 1)))   # constant: one colour


def test_value_colors_bad_input():
    with pytest.raises(NonFiniteError, match="NaN"): value_colors([0.1, np.nan])
    with pytest.raises(OptionError, match="colormap"): value_colors([0.1], "not-a-map")
    with pytest.raises(OptionError, match="smaller"): value_colors([0.1], vmin=0.3, vmax=0.2)
    with pytest.raises(ShapeError): value_colors(["a", "b"])


def test_face_colors(sphere):
    z = sphere.vertices[:, 2]
    fc = face_colors(sphere, z, cmap="YlOrRd", vmin=-1, vmax=1)
    assert fc.shape == (sphere.n_faces, 4)
    assert np.allclose(fc, colormaps["YlOrRd"](Normalize(-1, 1)(z[sphere.faces].mean(1))))
    per_face = np.linspace(0, 1, sphere.n_faces)
    assert np.array_equal(face_colors(sphere, per_face), value_colors(per_face))
    rgb = np.random.default_rng(0).random((sphere.n_vertices, 3))
    assert np.allclose(face_colors(sphere, colors=rgb)[:, :3], rgb[sphere.faces].mean(1))
    assert np.allclose(face_colors(sphere)[:, 3], 1)
    with pytest.raises(ShapeError, match="vertices"): face_colors(sphere, z[:-1])
    with pytest.raises(ShapeError): face_colors(sphere, np.c_[z, z])
    with pytest.raises(OptionError): face_colors(sphere, z, colors=rgb)
    with pytest.raises(OptionError, match="255"): face_colors(sphere, colors=255 * rgb)
    with pytest.raises(NonFiniteError): face_colors(sphere, np.where(z > 0.5, np.nan, z))


# camera ----------------------------------------------------------------------------------------------------

@pytest.mark.parametrize("up", ["x", "y", "z", "-x", "-y", "-z"])
def test_view_frame_is_a_rotation(up):
    for view in [(0, 0), (15, -60), (90, 33), (-45, 180)]:
        R = view_frame(view, up)
        assert np.allclose(R @ R.T, np.eye(3), atol=1e-12) and np.isclose(np.linalg.det(R), 1)


def test_view_frame_convention_and_auto():
    assert np.allclose(view_frame((0, 0)), [[0, 1, 0], [0, 0, 1], [1, 0, 0]])   # camera on +x, z up
    assert np.allclose(view_frame((90, 0))[2], [0, 0, 1])                        # from above
    rng = np.random.default_rng(0)
    long_thin = TriMesh(rng.standard_normal((200, 3)) * [5, 0.5, 2], [[0, 1, 2]])
    elev, azim = auto_view(long_thin, offset=0)
    assert elev == 15 and abs(abs(azim) - 90) < 3                                # looks along y, the thin axis
    with pytest.raises(OptionError): view_frame("top")
    with pytest.raises(OptionError): view_frame((0, np.nan))
    with pytest.raises(OptionError): view_frame("auto")                          # no mesh to look at
    with pytest.raises(OptionError): view_frame((0, 0), up="up")


# rendering -------------------------------------------------------------------------------------------------

def test_render_not_blank_and_colours_vary(sphere):
    ax = render_mesh(sphere, sphere.vertices[:, 0])
    img = pixels(ax.figure)
    fg = (img != 255).any(-1)
    assert 0.1 < fg.mean() < 0.95
    assert len(np.unique(img[fg], axis=0)) > 50
    assert len(ax.collections) == 1 and len(ax.collections[0].get_paths()) == sphere.n_faces


def test_render_painters_order():
    sq = lambda x, dy: np.array([[x, -1, -1], [x, 1, -1], [x, 1, 1], [x, -1, 1]], float) + [0, dy, 0]
    V = np.vstack([sq(1.0, 0.5), sq(0.0, -0.5)])                                 # the red square is nearer a camera on +x
    cols = np.array([[1, 0, 0]] * 4 + [[0, 0, 1]] * 4, float)
    for F in ([[0, 1, 2], [0, 2, 3], [4, 5, 6], [4, 6, 7]], [[4, 5, 6], [4, 6, 7], [0, 1, 2], [0, 2, 3]]):
        img = pixels(render_mesh(TriMesh(V, F), colors=cols, view=(0, 0), shading=0).figure)
        h, w = img.shape[:2]
        assert tuple(img[h // 2, w // 2]) == (255, 0, 0)                         # overlap: the near square wins
        assert ((img == [0, 0, 255]).all(-1)).any()                              # the far one shows beside it
    img = pixels(render_mesh(TriMesh(V, F), colors=cols, view=(0, 180), shading=0).figure)   # from the other side
    assert tuple(img[img.shape[0] // 2, img.shape[1] // 2]) == (0, 0, 255)


def test_render_shading_is_lambert(sphere):
    ax = render_mesh(sphere, view=(0, 0), shading=1.0, color="white")
    c = ax.collections[0].get_facecolor()
    assert c[:, :3].max() > 0.95 and c[:, :3].min() < 0.3                          # lit and unlit sides
    flat = render_mesh(sphere, view=(0, 0), shading=0.0, color="white").collections[0].get_facecolor()
    assert np.allclose(flat, 1)


def test_render_bad_input(sphere):
    with pytest.raises(OptionError): render_mesh(sphere, shading=-0.1)
    with pytest.raises(ShapeError, match="TriMesh"): render_mesh(sphere.vertices)      # neither a mesh nor (V, F)
    with pytest.raises(ShapeError): render_mesh(sphere, np.zeros(3))
    with pytest.raises(FmhamilError): render_mesh(sphere, view="side")


# heat maps -------------------------------------------------------------------------------------------------

def test_heatmap_colours_are_the_colormap_of_the_errors(pair, tmp_path):
    src = pair.source
    err = 0.2 * np.random.default_rng(1).random(src.n_vertices)
    fig = error_heatmap_figure(src, {"A": err, "B": 0.5 * err}, vmax=0.1, cmap="viridis", shading=0.0,
                               path=tmp_path / "heat.png")
    assert (tmp_path / "heat.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    for ax, e in zip(fig.axes[:2], (err, 0.5 * err)):                             # one shared scale [0, 0.1]
        drawn = ax.collections[0].get_facecolor()
        want = value_colors(e[src.faces].mean(1), "viridis", 0, 0.1)
        assert np.array_equal(np.unique(drawn, axis=0), np.unique(want, axis=0))
    cbar = fig.axes[2]
    assert np.allclose(cbar.get_ylim(), (0, 0.1))
    shaded = error_heatmap_figure(src, err, vmax=0.1, cmap="viridis", colorbar=False)
    assert len(shaded.axes) == 1
    img = pixels(shaded)
    assert len(np.unique(img.reshape(-1, 3), axis=0)) > 100


def test_heatmap_bad_input(pair):
    src, n = pair.source, pair.source.n_vertices
    with pytest.raises(ShapeError, match="per source vertex"): error_heatmap_figure(src, np.zeros(n + 1))
    with pytest.raises(NonFiniteError): error_heatmap_figure(src, np.r_[np.zeros(n - 1), np.nan])
    with pytest.raises(OptionError): error_heatmap_figure(src, -np.ones(n))
    with pytest.raises(OptionError): error_heatmap_figure(src, {})
    with pytest.raises(OptionError): error_heatmap_figure(src, np.zeros(n), vmax=-1)


def test_heatmap_inf_errors_get_the_top_colour(pair):
    src = pair.source
    err = np.zeros(src.n_vertices); err[src.faces[0]] = np.inf
    fig = error_heatmap_figure(src, err, vmax=0.25, shading=0.0, cmap="viridis")
    drawn = fig.axes[0].collections[0].get_facecolor()
    assert (np.all(drawn == colormaps["viridis"](1.0), axis=1)).sum() >= 1


def test_errors_on_target(pair):
    src, tgt, gt = pair.source, pair.target, pair.gt
    err = np.random.default_rng(2).random(src.n_vertices)
    on_t = errors_on_target(tgt, err, gt)
    assert np.array_equal(on_t[gt], err)
    g = gt.copy(); g[1] = g[0]                                                    # two sources share a true image
    on_t = errors_on_target(tgt, err, g)
    assert on_t[gt[0]] == max(err[0], err[1])
    lost = gt[1]                                                                  # nobody's image: its nearest reached vertex's value
    d = np.linalg.norm(tgt.vertices - tgt.vertices[lost], axis=1); d[lost] = np.inf
    assert on_t[lost] == on_t[np.argmin(d)]
    with pytest.raises(ShapeError): errors_on_target(tgt, err, gt[:-1])
    with pytest.raises(ShapeError): errors_on_target(tgt, err, np.r_[gt[:-1], tgt.n_vertices])
    with pytest.raises(NonFiniteError): errors_on_target(tgt, np.r_[err[:-1], np.nan], gt)


# texture ---------------------------------------------------------------------------------------------------

def test_texture_uv_and_checkerboard(pair, sphere):
    uv = texture_uv(pair.source)
    assert uv.shape == (pair.source.n_vertices, 2) and np.isclose(uv[:, 0].min(), 0) and np.isclose(uv[:, 0].max(), 1)
    assert np.ptp(uv[:, 1]) <= 1 + 1e-12
    lbo = texture_uv(sphere, "lbo")
    assert lbo.shape == (sphere.n_vertices, 2) and np.isfinite(lbo).all()
    c = checkerboard(np.array([[0.05, 0.05], [0.15, 0.05], [0.15, 0.15]]), n_checks=10, colors=["white", "black"])
    assert np.array_equal(c, [[1, 1, 1], [0, 0, 0], [1, 1, 1]])
    tinted = checkerboard(np.random.default_rng(0).random((500, 2)))
    assert tinted.min() >= 0 and tinted.max() <= 1 and len(np.unique(tinted, axis=0)) > 100
    with pytest.raises(OptionError): texture_uv(sphere, "spherical")
    with pytest.raises(OptionError): checkerboard(uv, n_checks=0)
    with pytest.raises(OptionError): checkerboard(uv, colors=["red"])
    with pytest.raises(ShapeError): checkerboard(uv[:, :1])
    with pytest.raises(NonFiniteError): checkerboard(np.array([[np.nan, 0.0]]))


def test_target_to_source_inverts_a_bijection(pair):
    inv = target_to_source(pair.target, pair.gt)
    assert np.array_equal(inv[pair.gt], np.arange(pair.source.n_vertices))


def test_target_to_source_non_bijective(pair):
    tgt, gt, n = pair.target, pair.gt, pair.source.n_vertices
    p = gt.copy(); p[5] = gt[3]; p[9] = gt[3]                                    # 3, 5, 9 all land on gt[3]
    inv = target_to_source(tgt, p)
    assert inv[gt[3]] == 3                                                        # the lowest source index
    for lost in (gt[5], gt[9]):                                                   # not hit: the nearest hit vertex's source
        hit = np.unique(p)
        near = hit[np.argmin(np.linalg.norm(tgt.vertices[hit] - tgt.vertices[lost], axis=1))]
        assert inv[lost] == inv[near]
    assert (inv >= 0).all() and (inv < n).all()


def test_texture_transfer_exact_through_ground_truth(pair):
    src, tgt, gt = pair.source, pair.target, pair.gt
    uv = texture_uv(src)
    v_src = texture_colors(src, uv, faces=False)
    assert np.array_equal(texture_transfer(src, tgt, gt, uv, faces=False)[gt], v_src)
    f_src, f_tgt = texture_colors(src, uv), texture_transfer(src, tgt, gt)       # default uv: the same texture_uv(src)
    inv = target_to_source(tgt, gt)
    ks, kt = face_key(src.faces), face_key(inv[tgt.faces])                        # target faces in source numbering
    os_, ot = np.argsort(ks), np.argsort(kt)
    assert np.array_equal(ks[os_], kt[ot])
    assert np.allclose(f_tgt[ot], f_src[os_], atol=1e-12)
    assert len(np.unique(f_src, axis=0)) > 20


def test_texture_transfer_shuffle_invariant():
    a, b = synthetic_pair(n_vertices=1000, seed=0, shuffle=False), synthetic_pair(n_vertices=1000, seed=0)
    same = texture_transfer(a.source, a.target, a.gt, faces=False)
    shuf = texture_transfer(b.source, b.target, b.gt, faces=False)
    assert np.array_equal(shuf[b.gt], same[a.gt])


def test_texture_transfer_collapse_gives_one_colour(pair):
    src, tgt = pair.source, pair.target
    for faces in (True, False):
        c = texture_transfer(src, tgt, np.full(src.n_vertices, 42), faces=faces)
        assert len(np.unique(c, axis=0)) == 1
        assert c.shape == ((tgt.n_faces if faces else tgt.n_vertices), 3)


def test_texture_transfer_bad_input(pair):
    src, tgt, gt = pair.source, pair.target, pair.gt
    with pytest.raises(ShapeError, match="entries"): texture_transfer(src, tgt, gt[:-1])
    with pytest.raises(ShapeError, match="indices in"): texture_transfer(src, tgt, np.r_[gt[:-1], tgt.n_vertices])
    with pytest.raises(ShapeError): texture_transfer(src, tgt, np.r_[gt[:-1], -1])
    with pytest.raises(NonFiniteError): texture_transfer(src, tgt, np.r_[gt[:-1], np.nan].astype(float))
    with pytest.raises(ShapeError): texture_transfer(src, tgt, gt, uv=np.zeros((src.n_vertices, 3)))
    with pytest.raises(ShapeError): texture_transfer(src, tgt, gt, uv=np.zeros((3, 2)))
    with pytest.raises(NonFiniteError): texture_transfer(src, tgt, gt, uv=np.full((src.n_vertices, 2), np.nan))
    with pytest.raises(OptionError): texture_figure(src, tgt, {})


def test_texture_figure(pair, tmp_path):
    fig = texture_figure(pair.source, pair.target, {"ground truth": pair.gt, "collapsed": np.zeros(pair.source.n_vertices, int)},
                         path=tmp_path / "tex.png", title="texture")
    assert len(fig.axes) == 3 and (tmp_path / "tex.png").stat().st_size > 5000
    collapsed = fig.axes[2].collections[0].get_facecolor()
    assert collapsed.shape[0] == pair.target.n_faces
    img = pixels(fig)
    assert len(np.unique(img.reshape(-1, 3), axis=0)) > 100


# functional maps, curves -----------------------------------------------------------------------------------

def test_fmap_figure(tmp_path):
    rng = np.random.default_rng(0)
    A, B = rng.standard_normal((20, 20)), np.eye(40)
    fig = fmap_figure([A, B], titles=["init", "refined"], path=tmp_path / "C.png")
    ims = [ax.images[0] for ax in fig.axes[:2]]
    assert np.array_equal(ims[0].get_array(), np.abs(A)) and np.array_equal(ims[1].get_array(), B)
    assert ims[0].get_clim() == ims[1].get_clim() == (0, np.abs(A).max())        # one scale
    assert fig.axes[0].get_title() == "init" and (tmp_path / "C.png").is_file()
    assert len(fmap_figure({"a": A, "b": B, "c": A}, ncols=2).axes) == 5          # 2 x 2 grid (one empty) + colour bar
    with pytest.raises(ShapeError): fmap_figure([A, B], titles=["one"])
    with pytest.raises(ShapeError): fmap_figure([np.zeros(4)])
    with pytest.raises(NonFiniteError): fmap_figure(np.full((2, 2), np.inf))
    with pytest.raises(OptionError): fmap_figure([])


def test_accuracy_figure(tmp_path):
    rng = np.random.default_rng(0)
    e = {"lbo": 0.3 * rng.random(400), "hamiltonian": 0.1 * rng.random(400), "CMM": 0.5 * rng.random(400)}
    fig = accuracy_figure({"lbo": accuracy_curve(e["lbo"]), "hamiltonian": e["hamiltonian"], "CMM": accuracy_curve(e["CMM"])},
                          path=tmp_path / "acc.png", title="t")
    lines = fig.axes[0].lines
    assert [l.get_label() for l in lines] == ["lbo", "hamiltonian", "CMM"]
    for l, k in zip(lines, e):
        th, fr = accuracy_curve(e[k])
        assert np.allclose(l.get_xdata(), th) and np.allclose(l.get_ydata(), 100 * fr)
    assert [l.get_marker() for l in lines] == ["D", "o", "s"]                    # the paper's Fig. 5 styles
    assert (tmp_path / "acc.png").is_file()
    with pytest.raises(OptionError): accuracy_figure({})
    with pytest.raises(OptionError): accuracy_figure({"x": ([0, 1], [50, 100])})  # percentages, not fractions
    with pytest.raises(ShapeError): accuracy_figure({"x": ([0, 1], [0.5])})
    with pytest.raises(NonFiniteError): accuracy_figure({"x": np.array([0.1, np.nan])})


def test_save_figure(tmp_path):
    fig = accuracy_figure({"a": np.zeros(3)})
    p = save_figure(fig, tmp_path / "sub" / "fig")
    assert p.suffix == ".png" and p.read_bytes()[:4] == b"\x89PNG"
    assert b"matplotlib.org" not in figure_png(fig)
    with pytest.raises(OptionError): save_figure(fig, tmp_path / "fig.pdf")
    with pytest.raises(OptionError): figure_png("not a figure")


# HTML --------------------------------------------------------------------------------------------------------

def test_html_report_self_contained(pair, tmp_path):
    src = pair.source
    heat = error_heatmap_figure(src, np.zeros(src.n_vertices))
    png = save_figure(accuracy_figure({"lbo": np.zeros(4)}), tmp_path / "acc.png")
    out = html_report(tmp_path / "r" / "report.html", "Report <&>", [
        ("Figures", [heat, png, png.read_bytes(), "A <b>bold</b> claim."]),
        ("Table", [dict(basis="lbo", mean=0.123456), dict(basis="ham", mean=0.1, extra=3)]),
        ("Info", dict(pair="synthetic", n=1000)),
    ])
    assert out == tmp_path / "r" / "report.html"
    doc = out.read_text(encoding="utf-8")
    imgs = re.findall(r'src="data:image/png;base64,([A-Za-z0-9+/=]+)"', doc)
    assert len(imgs) == 3 and all(base64.b64decode(s)[:8] == b"\x89PNG\r\n\x1a\n" for s in imgs)
    assert base64.b64decode(imgs[1]) == png.read_bytes()
    rest = re.sub(r"data:image/png;base64,[A-Za-z0-9+/=]+", "", doc)
    assert "http" not in rest.lower() and "http:" not in doc and "https:" not in doc and "<script" not in doc.lower()
    assert "Report &lt;&amp;&gt;" in doc and "&lt;b&gt;bold&lt;/b&gt;" in doc
    assert "<th>extra</th>" in doc and "0.1235" in doc and doc.count("<table>") == 2
    assert all(b"matplotlib.org" not in base64.b64decode(s) for s in imgs)
    assert html_report(tmp_path / "d.html", "d", {"only": "text"}).read_text().count("<p>") == 1


def test_html_report_bad_input(tmp_path):
    with pytest.raises(OptionError): html_report(tmp_path / "x.html", "x", [("a", [object()])])
    with pytest.raises(OptionError): html_report(tmp_path / "x.html", "x", ["no heading"])
    with pytest.raises(OptionError): html_report(tmp_path / "x.html", "x", [("a", [tmp_path / "missing.png"])])
    with pytest.raises(OptionError): html_report(tmp_path / "x.html", "x", [("a", [b"GIF89a"])])


# reference meshes --------------------------------------------------------------------------------------------

def test_wolf_texture_and_heatmap(data_dir, tmp_path):
    s, t = load_mesh(data_dir / "tosca" / "wolf0.off"), load_mesh(data_dir / "tosca" / "wolf2.off")
    gt = np.arange(s.n_vertices)                                                  # the dataset's identity ground truth
    perm = np.random.default_rng(0).permutation(t.n_vertices)                     # renumber the target: gt follows
    t2 = t.copy(vertices=t.vertices[perm], faces=np.argsort(perm)[t.faces]); gt2 = np.argsort(perm)
    assert np.array_equal(texture_transfer(s, t2, gt2, faces=False)[gt2], texture_colors(s, texture_uv(s), faces=False))
    fig = error_heatmap_figure(s, np.linspace(0, 0.3, s.n_vertices), path=tmp_path / "wolf.png")
    img = pixels(fig)
    assert len(np.unique(img.reshape(-1, 3), axis=0)) > 100


def test_david_renders(data_dir):      # the render time is a benchmark (bench/bench_report.py), not a test
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        m = load_mesh(data_dir / "tosca" / "david0.off")
    ax = render_mesh(m, m.vertices[:, 2])
    figure_png(ax.figure, dpi=100)
    img = pixels(ax.figure)
    assert ((img != 255).any(-1)).mean() > 0.05
