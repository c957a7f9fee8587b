"""Tests of fmhamil.evaluation: geodesic distances (against closed forms and the exact reference), many-pair
distances, and the normalised geodesic error protocol (known answers, invariances, bad inputs)."""
import numpy as np
import pytest

from fmhamil.errors import FmhamilError, NonFiniteError, OptionError, ShapeError
from fmhamil.evaluation import (THRESHOLDS, accuracy_curve, as_vertex_indices, geodesic_distances, geodesic_error,
                                pair_geodesics, reference_geodesics, strip_graph, summary)
from fmhamil.mesh import TriMesh, adjacency_matrix, icosphere, load_mesh, total_area


@pytest.fixture(scope="module")
def wolf(data_dir):
    return load_mesh(data_dir / "tosca" / "wolf0.off")


def random_walk(mesh, start, steps, rng):
    "The vertex reached from each of `start` after `steps` random edge steps: a small, realistic map error."
    adj = adjacency_matrix(mesh)
    v = np.array(start)
    for _ in range(steps):
        lo, hi = adj.indptr[v], adj.indptr[v + 1]
        v = adj.indices[lo + (rng.random(v.size) * (hi - lo)).astype(int)]
    return v


@pytest.fixture(scope="module")
def maps(wolf):
    "Identity ground truth and a map mixing small errors (walks) and large ones (10 % random targets)."
    rng = np.random.default_rng(0)
    n = wolf.n_vertices
    gt = np.arange(n)
    p2p = random_walk(wolf, gt, 3, rng)
    k = rng.choice(n, n // 10, replace=False)
    p2p[k] = rng.integers(0, n, k.size)
    return p2p, gt


def flat_grid(k=30, jitter=0.3, seed=0):
    rng = np.random.default_rng(seed)
    u, v = np.meshgrid(np.arange(k), np.arange(k), indexing="ij")
    P = np.stack([u, v, np.zeros_like(u)], -1).reshape(-1, 3).astype(float)
    inner = (u.ravel() % (k - 1) != 0) & (v.ravel() % (k - 1) != 0)
    P[inner, :2] += rng.uniform(-jitter, jitter, (inner.sum(), 2))
    a, b = (u[:-1, :-1] * k + v[:-1, :-1]).ravel(), (u[1:, :-1] * k + v[1:, :-1]).ravel()
    c, d = (u[1:, 1:] * k + v[1:, 1:]).ravel(), (u[:-1, 1:] * k + v[:-1, 1:]).ravel()
    return TriMesh(P, np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)]))


# ---------------------------------------------------------------- geodesic distances

def test_sphere_matches_great_circles():
    for sub in (3, 4):
        S = icosphere(sub, radius=2.0)
        src = np.array([0, 17, 300])
        D = geodesic_distances(S, src)
        great = 2.0 * np.arccos(np.clip(S.vertices[src] @ S.vertices.T / 4.0, -1, 1))
        far = great > 1e-6
        rel = np.abs(D - great)[far] / great[far]
        assert rel.mean() < 0.01, (sub, rel.mean())
        assert np.allclose(D[np.arange(3), src], 0)


def test_plane_distances_are_euclidean_upper_bounds():
    P = flat_grid()
    src = np.array([0, 435, 899])
    eu = np.linalg.norm(P.vertices[src][:, None] - P.vertices[None], axis=2)
    D = geodesic_distances(P, src)
    assert (D >= eu - 1e-9).all()                                 # every arc is a real path on the surface
    m = eu > 0
    assert ((D - eu)[m] / eu[m]).mean() < 0.01
    edge_only = geodesic_distances(P, src, depth=0)               # Dijkstra on edges: the zig-zag bias
    assert ((edge_only - eu)[m] / eu[m]).mean() > 0.03


def test_distances_are_symmetric(wolf):
    rng = np.random.default_rng(1)
    a, b = rng.choice(wolf.n_vertices, 5, replace=False), rng.choice(wolf.n_vertices, 7, replace=False)
    Dab, Dba = geodesic_distances(wolf, a, b), geodesic_distances(wolf, b, a)
    assert np.allclose(Dab, Dba.T, rtol=1e-12, atol=0)
    A, B = np.repeat(a, 7), np.tile(b, 5)
    assert np.allclose(pair_geodesics(wolf, A, B), pair_geodesics(wolf, B, A), rtol=1e-12, atol=0)


def test_strip_graph_accuracy_against_the_exact_reference(wolf):
    rng = np.random.default_rng(2)
    src = rng.choice(wolf.n_vertices, 2, replace=False)
    tgt = rng.choice(wolf.n_vertices, 20, replace=False)
    ref = reference_geodesics(wolf, src, tgt, k=7)
    D = geodesic_distances(wolf, src, tgt)
    rel = (D - ref) / ref
    assert np.abs(rel).mean() < 0.01
    assert rel.min() > -1e-3                                      # both are lengths of real paths; the reference is near-exact
    edge_only = geodesic_distances(wolf, src, tgt, depth=0)
    assert ((edge_only - ref) / ref).mean() > 0.03                # plain Dijkstra is clearly worse: the test can fail


def test_reference_on_the_sphere_is_the_inscribed_polyhedron():
    S = icosphere(3)
    src, tgt = np.array([0, 100]), np.arange(0, S.n_vertices, 9)
    R = reference_geodesics(S, src, tgt, k=7)
    great = np.arccos(np.clip(S.vertices[src] @ S.vertices[tgt].T, -1, 1))
    m = great > 1e-6
    rel = (R - great)[m] / great[m]
    assert rel.max() < 1e-9 and rel.mean() > -0.005               # shorter than great circles, but barely


def test_disconnected_components_are_infinitely_far():
    S = icosphere(2)
    two = TriMesh(np.vstack([S.vertices, S.vertices + [5, 0, 0]]), np.vstack([S.faces, S.faces + S.n_vertices]))
    n = S.n_vertices
    D = geodesic_distances(two, [0])
    assert np.isfinite(D[0, :n]).all() and np.isinf(D[0, n:]).all()
    e = geodesic_error(two, np.r_[np.arange(n) + n, np.arange(n)], np.arange(2 * n))   # every vertex sent to the other sphere
    assert np.isinf(e).all()
    assert accuracy_curve(e)[1].max() == 0 and summary(e)["mean"] == np.inf


# ---------------------------------------------------------------- many pairs

def test_pair_distances_agree_with_full_fields(wolf):
    rng = np.random.default_rng(3)
    a = rng.integers(0, wolf.n_vertices, 200)
    D = geodesic_distances(wolf, a)
    near = random_walk(wolf, a, 4, rng)
    got = pair_geodesics(wolf, a, near)
    assert np.allclose(got, D[np.arange(200), near], rtol=1e-12, atol=0)   # short pairs: exact graph distances
    far = rng.integers(0, wolf.n_vertices, 200)
    got, want = pair_geodesics(wolf, a, far), D[np.arange(200), far]
    dev = np.divide(got - want, want, out=np.zeros(200), where=want > 0)
    assert dev.min() > -1e-12                                     # landmark bounds never undercut the graph
    assert dev.mean() < 0.005 and dev.max() < 0.05


def test_constant_map_errors_are_the_distances_from_that_vertex(wolf):
    n, v = wolf.n_vertices, 321
    gt = np.random.default_rng(4).permutation(n)
    e = geodesic_error(wolf, np.full(n, v), gt)
    assert np.array_equal(e, geodesic_distances(wolf, [v])[0][gt] / np.sqrt(total_area(wolf)))


# ---------------------------------------------------------------- the protocol

def test_ground_truth_has_zero_error(wolf, maps):
    p2p, gt = maps
    assert (geodesic_error(wolf, gt, gt) == 0).all()
    perm = np.random.default_rng(5).permutation(gt.size)
    assert (geodesic_error(wolf, gt[perm], gt[perm]) == 0).all()
    e = geodesic_error(wolf, p2p, gt)
    assert ((e == 0) == (p2p == gt)).all() and (e[p2p != gt] > 0).all()


def test_accuracy_curve_known_values():
    e = np.array([0.0, 0.05, 0.1, 0.2, 1.0])
    t, f = accuracy_curve(e, [0, 0.05, 0.1, 0.15, 0.25, 2])
    assert np.allclose(f, [0.2, 0.4, 0.6, 0.6, 0.8, 1.0])
    s = summary(e)
    assert s == pytest.approx({"mean": 0.27, "median": 0.1, "at_0.05": 0.4, "at_0.1": 0.6, "at_0.25": 0.8})
    t, f = accuracy_curve(e)
    assert np.array_equal(t, THRESHOLDS) and t.size == 101 and t[0] == 0 and t[-1] == 0.25


def test_accuracy_curves_of_real_maps(wolf, maps):
    p2p, gt = maps
    e = geodesic_error(wolf, p2p, gt)
    t, f = accuracy_curve(e)
    assert (np.diff(f) >= 0).all()
    assert f[0] == pytest.approx(np.mean(p2p == gt))             # threshold 0: the exact hits
    assert accuracy_curve(e, [e.max()])[1][0] == 1.0 and accuracy_curve(e, [0.999 * e.max()])[1][0] < 1.0
    s = summary(e)
    assert 0 <= s["at_0.05"] <= s["at_0.1"] <= s["at_0.25"] <= 1
    assert s["at_0.1"] == pytest.approx(np.mean(e <= 0.1))


def test_invariant_to_renumbering_the_target(wolf, maps):
    p2p, gt = maps
    perm = np.random.default_rng(6).permutation(wolf.n_vertices)  # new vertex j is old vertex perm[j]
    inv = np.empty_like(perm); inv[perm] = np.arange(perm.size)
    renumbered = TriMesh(wolf.vertices[perm], inv[wolf.faces])
    assert np.allclose(geodesic_error(renumbered, inv[p2p], inv[gt]), geodesic_error(wolf, p2p, gt), rtol=1e-9, atol=1e-12)


def test_invariant_to_rigid_motions(wolf, maps):
    p2p, gt = maps
    q, _ = np.linalg.qr(np.random.default_rng(7).normal(size=(3, 3)))
    moved = wolf.copy(vertices=wolf.vertices @ q.T + [10.0, -3.0, 2.5])
    e0, e1 = geodesic_error(wolf, p2p, gt), geodesic_error(moved, p2p, gt)
    short = e0 < 0.05                                             # exact graph distances: the same up to round-off
    assert np.allclose(e1[short], e0[short], rtol=1e-9, atol=1e-12)
    rel = np.abs(e1 - e0)[e0 > 0] / e0[e0 > 0]                    # long pairs: landmarks move with the grid
    assert rel.mean() < 1e-3 and rel.max() < 0.05


def test_scale_covariance(wolf, maps):
    p2p, gt = maps
    big = wolf.copy(vertices=wolf.vertices * 3.7)
    e0, e1 = geodesic_error(wolf, p2p, gt), geodesic_error(big, p2p, gt)
    assert np.allclose(e1, e0, rtol=1e-6, atol=1e-12)
    d0, d1 = (geodesic_error(m, p2p, gt, normalize="diameter") for m in (wolf, big))
    assert np.allclose(d1, d0, rtol=1e-6, atol=1e-12)


def test_diameter_normalisation():
    S = icosphere(4, radius=3.0)
    n = S.n_vertices
    antipode = np.argmin(S.vertices @ S.vertices.T, axis=1)
    gt = np.arange(n)
    ea, ed = geodesic_error(S, antipode, gt), geodesic_error(S, antipode, gt, normalize="diameter")
    diameter = np.sqrt(total_area(S)) * ea / ed
    assert np.allclose(diameter, diameter[0]) and diameter[0] == pytest.approx(3.0 * np.pi, rel=0.015)
    assert 0.97 < ed.mean() and ed.max() < 1.01                   # antipodes are about one (estimated) diameter apart


# ---------------------------------------------------------------- bad inputs

def test_bad_maps_raise_clear_errors(wolf, maps):
    p2p, gt = maps
    n = wolf.n_vertices
    with pytest.raises(ShapeError, match=f"{n} entries but {n - 1} are needed"): geodesic_error(wolf, p2p[:-1], gt)
    with pytest.raises(ShapeError, match="1-based"): geodesic_error(wolf, p2p + 1, gt + 1)
    with pytest.raises(ShapeError, match=r"\[-1,"): geodesic_error(wolf, np.where(gt == 3, -1, p2p), gt)
    with pytest.raises(ShapeError, match="non-integer"): geodesic_error(wolf, p2p + 0.5, gt)
    with pytest.raises(ShapeError, match="dtype"): geodesic_error(wolf, p2p.astype(str), gt)
    with pytest.raises(ShapeError, match="dtype"): geodesic_error(wolf, p2p > 5, gt)
    with pytest.raises(ShapeError, match="1-dimensional"): geodesic_error(wolf, np.stack([p2p, p2p]), gt)
    with pytest.raises(NonFiniteError, match="NaN"): geodesic_error(wolf, np.where(gt == 7, np.nan, p2p), gt)
    with pytest.raises(OptionError, match="normalize"): geodesic_error(wolf, p2p, gt, normalize="max")
    assert np.array_equal(geodesic_error(wolf, p2p.astype(float), gt), geodesic_error(wolf, p2p, gt))   # integral floats are fine
    assert np.array_equal(geodesic_error(wolf, p2p[:, None], gt), geodesic_error(wolf, p2p, gt))        # a column vector too


def test_bad_arguments_elsewhere(wolf):
    with pytest.raises(ShapeError): geodesic_distances(wolf, [wolf.n_vertices])
    with pytest.raises(ShapeError): pair_geodesics(wolf, [0, 1], [2])
    with pytest.raises(OptionError): strip_graph(wolf, depth=-1)
    with pytest.raises(OptionError): reference_geodesics(wolf, [0], [1], k=0)
    with pytest.raises(NonFiniteError): accuracy_curve([0.1, np.nan])
    with pytest.raises(OptionError): summary([0.1, -0.2])
    with pytest.raises(ShapeError): summary([])
    with pytest.raises(ShapeError): accuracy_curve([0.1], thresholds=[np.inf])
    for exc in (ShapeError, NonFiniteError, OptionError):
        assert issubclass(exc, FmhamilError)
    assert as_vertex_indices(np.int32(3), 5).tolist() == [3]
