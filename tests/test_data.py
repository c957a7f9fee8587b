"""Tests of fmhamil.data: the synthetic creature and its posed copy, ground truth, the dataset loader."""
import dataclasses

import numpy as np
import pytest
from scipy.spatial import cKDTree

from fmhamil.data import (Creature, ShapePair, articulate, as_p2p, creature, edge_distortion, inverse_permutation,
                          isometric_distortion, list_pairs, load_pair, marching_tetrahedra, permute_faces,
                          permute_vertices, round_cone_sdf, synthetic_pair, synthetic_shape, triangle_quality)
from fmhamil.errors import DataNotFoundError, FmhamilError, OptionError, ShapeError
from fmhamil.mesh import TriMesh, icosphere, mesh_report


# ---------------------------------------------------------------- independent helpers (not from fmhamil)
def _half_edges(F):
    return np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])


def _topology(M):
    "(chi, n_components, every undirected edge in exactly two faces walked in opposite directions, n_degenerate)."
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    H = _half_edges(M.faces)
    und, cnt = np.unique(np.sort(H, 1), axis=0, return_counts=True)
    directed = np.unique(H, axis=0)                       # a repeated directed half-edge = inconsistent orientation
    closed_oriented = bool((cnt == 2).all() and len(directed) == len(H))
    n = M.n_vertices
    k = connected_components(coo_matrix((np.ones(len(und)), (und[:, 0], und[:, 1])), shape=(n, n)), directed=False)[0]
    X = M.vertices[M.faces]
    area = 0.5 * np.linalg.norm(np.cross(X[:, 1] - X[:, 0], X[:, 2] - X[:, 0]), axis=1)
    degenerate = int(((area <= 1e-10 * area.mean()) | (M.faces[:, 0] == M.faces[:, 1]) | (M.faces[:, 1] == M.faces[:, 2])
                      | (M.faces[:, 0] == M.faces[:, 2])).sum())
    return n - len(und) + M.n_faces, k, closed_oriented, degenerate


def _signed_volume(M):
    X = M.vertices[M.faces]
    return np.einsum("ij,ij->i", X[:, 0], np.cross(X[:, 1], X[:, 2])).sum() / 6


def _mean_edge(M):
    E = np.unique(np.sort(_half_edges(M.faces), 1), axis=0)
    return np.linalg.norm(M.vertices[E[:, 0]] - M.vertices[E[:, 1]], axis=1).mean()


def _face_set(F):
    return {tuple(r) for r in np.sort(F, 1).tolist()}


# ---------------------------------------------------------------- the synthetic shape
@pytest.mark.parametrize("n", [2000, 20000])
def test_synthetic_shape_topology_and_count(n):
    M = synthetic_shape(n)
    assert abs(M.n_vertices - n) <= 0.1 * n, (M.n_vertices, n)
    chi, k, closed_oriented, degenerate = _topology(M)
    assert (chi, k, closed_oriented, degenerate) == (2, 1, True, 0)
    assert _signed_volume(M) > 0                          # outward normals
    r = mesh_report(M)                                    # the package's own report agrees
    assert r.is_valid and r.n_boundary_loops == 0 and r.genus == 0
    assert len(np.unique(M.vertices, axis=0)) == M.n_vertices       # no duplicated positions
    assert np.abs(creature(0).sdf(M.vertices)).max() < 1e-6         # on the analytic surface (4 Newton steps: measured <= 4e-8; edges ~1e-2)


def test_synthetic_shape_triangle_quality():
    q = triangle_quality(synthetic_shape(2000))
    assert q.min() > 0.2 and np.percentile(q, 1) > 0.6 and q.mean() > 0.9   # no slivers


def test_synthetic_shape_deterministic_and_seeded():
    a, b = synthetic_shape(2000, seed=0), synthetic_shape(2000, seed=0, cache=False)   # cached vs freshly built
    assert a is not b and np.array_equal(a.vertices, b.vertices) and np.array_equal(a.faces, b.faces)
    c = synthetic_shape(2000, seed=1)
    assert not np.allclose(np.sort(c.vertices[:, 0]), np.sort(a.vertices[:, 0]))   # another creature
    assert synthetic_shape(2000) is synthetic_shape(n_vertices=2000, seed=0)        # cached, whatever the call style


def test_features_have_large_gaussian_curvature():
    curv = pytest.importorskip("fmhamil.curvature")
    M, cr = synthetic_shape(5000), creature(0)
    K = curv.gaussian_curvature(M)
    tips = np.array([cr.b[cr.names.index(p)] for p in ("shin_fl", "shin_fr", "shin_bl", "shin_br", "tail2", "ear_l", "ear_r")])
    near = cKDTree(M.vertices).query(tips)[1]
    assert (K[near] > 20 * np.median(np.abs(K))).all(), K[near]


def _mirror_mismatch(M):
    "(fraction of mirrored vertices (y -> -y) farther than 2 mean edges from every vertex, largest such distance in edges)."
    ell = _mean_edge(M)
    nn = cKDTree(M.vertices).query(M.vertices * [1, -1, 1])[0]
    return (nn > 2 * ell).mean(), nn.max() / ell


def test_shape_is_not_mirror_symmetric():
    frac, worst = _mirror_mismatch(synthetic_shape(5000))
    assert frac > 0.01 and worst > 4, (frac, worst)
    # control: the creature made symmetric (right limbs = mirrored left ones, tail in the plane y = 0),
    # polygonised on a grid that is not symmetric about y = 0, passes the same measure as symmetric
    cr = creature(0); N = cr.names
    a, b, ra, rb = cr.a.copy(), cr.b.copy(), cr.ra.copy(), cr.rb.copy()
    for left, right in [("ear_l", "ear_r"), ("thigh_fl", "thigh_fr"), ("shin_fl", "shin_fr"), ("thigh_bl", "thigh_br"), ("shin_bl", "shin_br")]:
        i, j = N.index(left), N.index(right)
        a[j], b[j], ra[j], rb[j] = a[i] * [1, -1, 1], b[i] * [1, -1, 1], ra[i], rb[i]
    for t in ("tail1", "tail2"):
        a[N.index(t), 1] = b[N.index(t), 1] = 0.0
    sym = dataclasses.replace(cr, a=a, b=b, ra=ra, rb=rb)
    lo, hi = sym.bounds()
    frac_s, worst_s = _mirror_mismatch(TriMesh(*marching_tetrahedra(sym.sdf, lo - 0.013, hi, 0.03)))
    assert frac_s == 0 and worst_s < 2, (frac_s, worst_s)


def test_too_few_vertices_is_refused():
    with pytest.raises(OptionError, match="too small"):
        synthetic_shape(50)


# ---------------------------------------------------------------- building blocks
def test_round_cone_sdf_capsule_known_values():
    X = np.array([[0.5, 0, 0], [0.5, 2, 0], [-3, 0, 0], [4, 0, 0]], float)
    assert np.allclose(round_cone_sdf(X, [0, 0, 0], [1, 0, 0], 0.5, 0.5), [-0.5, 1.5, 2.5, 2.5])


def test_marching_tetrahedra_sphere():
    V, F = marching_tetrahedra(lambda X: np.linalg.norm(X - 0.1, axis=1) - 1.0, [-1.2] * 3, [1.4] * 3, 0.08)
    M = TriMesh(V, F)
    assert _topology(M)[:3] == (2, 1, True) and _signed_volume(M) > 0
    assert abs(_signed_volume(M) / (4 / 3 * np.pi) - 1) < 0.02


# ---------------------------------------------------------------- the pair and its ground truth
def test_ground_truth_is_exact():
    P = synthetic_pair(3000, seed=3)
    assert P.gt.dtype == np.int64 and P.gt.shape == (P.source.n_vertices,)
    assert not np.array_equal(P.gt, np.arange(P.source.n_vertices))             # shuffled: not the identity
    posed = articulate(P.source, seed=3)
    assert np.array_equal(P.target.vertices[P.gt], posed.vertices)            # vertex i lands on gt[i]
    assert _face_set(P.gt[P.source.faces]) == _face_set(P.target.faces)       # the same triangles, renumbered
    chi, k, closed_oriented, degenerate = _topology(P.target)
    assert (chi, k, closed_oriented, degenerate) == (2, 1, True, 0) and _signed_volume(P.target) > 0
    assert np.array_equal(P.reversed().gt[P.gt], np.arange(P.source.n_vertices))


def test_pair_seeds():
    a, b, c = synthetic_pair(2000, seed=0), synthetic_pair(2000, seed=0), synthetic_pair(2000, seed=1)
    assert np.array_equal(a.gt, b.gt) and np.array_equal(a.target.vertices, b.target.vertices)
    assert np.array_equal(a.target.faces, b.target.faces)
    assert not np.array_equal(a.gt[:100], c.gt[:100])                          # another shuffle
    u = synthetic_pair(2000, seed=0, shuffle=False)
    assert np.array_equal(u.gt, np.arange(2000)) and np.array_equal(u.target.faces, u.source.faces)
    assert np.array_equal(u.target.vertices[u.gt], a.target.vertices[a.gt])    # shuffling only renumbers


def test_distortion_bound():
    # bound stated in the notebook: mean relative edge-length change below 5 % (TOSCA wolf0->wolf2: 1.5 %)
    for seed in (0, 1, 2):
        d = synthetic_pair(2000, seed=seed).distortion()
        assert d["mean"] < 0.05 and d["median"] < 0.015 and d["p95"] < 0.2, (seed, d)
        assert d["mean"] > 0.002                                               # it does deform
    P = synthetic_pair(2000, seed=0)
    assert np.isclose(isometric_distortion(P.source, articulate(P.source, seed=0))["mean"], P.distortion()["mean"])
    assert synthetic_pair(2000, strength=0.0).distortion()["max"] < 1e-12       # strength 0: rest pose, isometric


def test_articulation_is_rigid_away_from_joints():
    M = synthetic_shape(2000)
    r = edge_distortion(M, articulate(M, seed=0))
    assert (r < 0.01).mean() > 0.5


def test_articulate_refuses_other_meshes():
    with pytest.raises(ShapeError, match="surface of the creature"):
        articulate(icosphere(3))
    with pytest.raises(OptionError):
        articulate(synthetic_shape(2000), strength=-1)


def test_permute_vertices_convention():
    M = synthetic_shape(2000)
    perm = np.random.default_rng(5).permutation(M.n_vertices)
    P = permute_vertices(M, perm)
    assert np.array_equal(P.vertices, M.vertices[perm])                       # new j = old perm[j]
    assert np.array_equal(perm[P.faces], M.faces)                             # same triangles, same corner order
    inv = inverse_permutation(perm)
    assert np.array_equal(inv[perm], np.arange(M.n_vertices))
    fp = np.random.default_rng(6).permutation(M.n_faces)
    assert np.array_equal(permute_faces(M, fp).faces, M.faces[fp])
    with pytest.raises(ShapeError):
        permute_vertices(M, perm[:-1])
    with pytest.raises(ShapeError):
        permute_vertices(M, np.r_[perm[:-1], perm[0]])


# ---------------------------------------------------------------- ground-truth validation
def test_bad_ground_truth_raises_shape_error():
    P = synthetic_pair(2000)
    with pytest.raises(ShapeError, match="2000"):
        ShapePair("x", P.source, P.target, P.gt[:-3])                          # wrong length
    with pytest.raises(ShapeError, match=r"\[1, 2000\].*1-based"):
        ShapePair("x", P.source, P.target, P.gt + 1)                           # out of range, 1-based hint
    with pytest.raises(ShapeError, match="non-integer"):
        ShapePair("x", P.source, P.target, P.gt + 0.5)
    with pytest.raises(ShapeError):
        as_p2p(np.ones(2000, bool), 2000, 2000)
    assert as_p2p(P.gt.astype(float)[:, None], 2000, 2000).dtype == np.int64  # a column of whole numbers is fine
    assert isinstance(ShapeError("x"), FmhamilError)


def test_reversed_needs_a_bijection():
    P = synthetic_pair(2000)
    with pytest.raises(ShapeError, match="bijection"):
        ShapePair("x", P.source, P.target, np.zeros(2000, int)).reversed()


# ---------------------------------------------------------------- the dataset loader
def test_load_wolf_and_faust(data_dir):
    for name, n in (("wolf", 4344), ("faust", 6890)):
        P = load_pair(name, data_dir)
        assert P.source.n_vertices == n and P.target.n_vertices == n
        assert P.gt.dtype == np.int64 and P.gt.shape == (n,)
        assert np.array_equal(P.gt, np.arange(n))                              # the datasets' shared triangulation
        assert not np.allclose(P.source.vertices, P.target.vertices)           # two poses
    assert {"synthetic", "wolf", "faust"} <= set(list_pairs(data_dir))


@pytest.mark.slow
def test_load_david_as_written_and_prepare_repairs_orientation(data_dir):
    "load_pair returns the files as written; prepare_mesh (what match calls) reorients david's reversed patch, numbering kept."
    from fmhamil.mesh import prepare_mesh
    P = load_pair("human", data_dir)
    assert P.source.n_vertices == 52565 and P.gt.shape == (52565,) and P.ground_truth.is_map
    assert len(mesh_report(P.source).inconsistent_edges) == 170                    # as in the file
    for m in (P.source, P.target):
        prep = prepare_mesh(m)
        assert mesh_report(prep.mesh).is_valid and prep.same_numbering and prep.changes["flipped_faces"] == 1612
        assert np.array_equal(prep.mesh.vertices, m.vertices)


def test_load_arbitrary_pair_with_gt_files(data_dir, tmp_path):
    s, t = data_dir / "tosca" / "wolf0.off", data_dir / "tosca" / "wolf2.off"
    perm = np.random.default_rng(0).permutation(4344)
    np.savetxt(tmp_path / "gt.txt", perm, fmt="%d")
    np.save(tmp_path / "gt.npy", perm)
    np.savez(tmp_path / "gt.npz", p2p=perm)
    np.savez(tmp_path / "bad.npz", other=perm)
    for f in ("gt.txt", "gt.npy", "gt.npz"):
        assert np.array_equal(load_pair((s, t), gt=tmp_path / f).gt, perm)
    assert np.array_equal(load_pair((s, t), gt=perm).gt, perm)
    assert load_pair((s, t), gt=None).gt is None
    assert np.array_equal(load_pair((s, t)).gt, np.arange(4344))                    # 'auto': one triangulation
    assert load_pair((s, data_dir / "faust" / "tr_reg_000.off")).ground_truth is None   # 'auto': two triangulations, none
    assert np.array_equal(load_pair((s, t), gt="identity").gt, np.arange(4344))
    with pytest.raises(ShapeError, match="p2p"):
        load_pair((s, t), gt=tmp_path / "bad.npz")
    with pytest.raises(ShapeError, match="equal vertex counts"):
        load_pair((s, data_dir / "faust" / "tr_reg_000.off"), gt="identity")
    with pytest.raises(ShapeError, match="4344"):
        load_pair((s, t), gt=perm[:100])
    with pytest.raises(DataNotFoundError):
        load_pair((s, t), gt=tmp_path / "missing.npy")


def test_missing_data_and_unknown_names(tmp_path):
    with pytest.raises(DataNotFoundError):
        load_pair("wolf", tmp_path / "nowhere")
    (tmp_path / "tosca").mkdir()
    with pytest.raises(DataNotFoundError, match="wolf0.off"):
        load_pair("wolf", tmp_path)                                            # the folder exists, the files do not
    assert list_pairs(tmp_path) == ["synthetic"]
    with pytest.raises(OptionError, match="unknown pair"):
        load_pair("wolff")
    with pytest.raises(OptionError):
        load_pair(42)


def test_creature_is_a_tree():
    cr = creature(0)
    assert isinstance(cr, Creature) and cr.parent[0] == -1
    assert (cr.parent[1:] < np.arange(1, len(cr.names))).all()
    assert np.allclose(creature(0).a, cr.a) and not np.allclose(creature(7).a, cr.a)
