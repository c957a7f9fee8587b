"""fmhamil.mesh: geometry helpers, file I/O, validation and repair (one test per bad input)."""
import struct
import warnings

import numpy as np
import pytest
import scipy.io

from fmhamil.errors import (DegenerateFaceError, DuplicateVertexError, EmptyMeshError, FaceIndexError, FmhamilError,
                            MeshError, MeshFileError, MeshFormatError, NonFiniteError, NonManifoldError, ShapeError,
                            UnreferencedVertexError)
from fmhamil.mesh import (TriMesh, area_centroid, boundary_edges, boundary_loops, check_mesh, clean, connected_components,
                          denormalize, duplicate_vertex_groups, edge_lengths, edges, euler_characteristic, face_areas,
                          face_normals, icosphere, inconsistent_edges, largest_component, load_mesh, mesh_report,
                          nonmanifold_edges, normalize_unit_area, save_mesh, torus, total_area, triangulate,
                          unreferenced_vertices, vertex_normals)

FORMATS = [(".off", True), (".obj", True), (".ply", True), (".ply", False), (".stl", False), (".mat", True)]


def write(path, text):
    path.write_bytes(text.encode() if isinstance(text, str) else text)
    return path


def permuted(mesh, seed=0):
    "The same surface with shuffled vertex numbering: (mesh', perm) with mesh'.vertices = mesh.vertices[perm]."
    perm = np.random.default_rng(seed).permutation(mesh.n_vertices)
    inv = np.argsort(perm)
    return TriMesh(mesh.vertices[perm], inv[mesh.faces]), perm


def random_rigid(seed=0):
    q, r = np.linalg.qr(np.random.default_rng(seed).normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    if np.linalg.det(q) < 0: q[:, 0] *= -1
    return q, np.random.default_rng(seed + 1).normal(size=3) * 10


def cut_sphere(s=icosphere(3), zmax=0.5, zmin=None):
    "Sphere with the faces above zmax (and below zmin) removed, unused vertices dropped in order."
    c = s.vertices[s.faces].mean(1)[:, 2]
    keep = (c < zmax) & ((c > zmin) if zmin is not None else True)
    used = np.unique(s.faces[keep]); remap = np.full(s.n_vertices, -1); remap[used] = np.arange(used.size)
    return TriMesh(s.vertices[used], remap[s.faces[keep]])


def mobius(n=24):
    "A Möbius strip: a closed band of 2n triangles with a half twist."
    t = np.arange(n) * 2 * np.pi / n
    V = np.concatenate([np.stack([(1 + w * np.cos(t / 2)) * np.cos(t), (1 + w * np.cos(t / 2)) * np.sin(t), w * np.sin(t / 2)], 1)
                        for w in (-0.3, 0.3)])
    i = np.arange(n); j = (i + 1) % n
    top_j = np.where(j == 0, 0, n + j); bot_j = np.where(j == 0, n, j)     # the twist swaps the two rims where the band closes
    F = np.concatenate([np.stack([i, bot_j, top_j], 1), np.stack([i, top_j, n + i], 1)])
    return TriMesh(V, F)


# ---------------------------------------------------------------- geometry

def test_face_areas_normals_known_values():
    m = TriMesh([[0, 0, 0], [2, 0, 0], [0, 3, 0], [0, 0, 4]], [[0, 1, 2], [0, 3, 1]])
    assert np.allclose(face_areas(m), [3.0, 4.0])
    assert np.allclose(face_normals(m), [[0, 0, 1], [0, 1, 0]])
    vn = vertex_normals(m)
    assert np.allclose(np.linalg.norm(vn, axis=1), 1)
    assert np.allclose(vn[0], np.array([0, 4, 3]) / 5)               # area-weighted: 3·(0,0,1) + 4·(0,1,0)
    assert np.allclose(vn[2], [0, 0, 1]) and np.allclose(vn[3], [0, 1, 0])
    assert np.array_equal(edges(m), [[0, 1], [0, 2], [0, 3], [1, 2], [1, 3]])
    assert np.allclose(edge_lengths(m), [2, 3, 4, np.sqrt(13), np.sqrt(20)])


def test_sphere_and_torus_topology():
    s = icosphere(3, radius=2.0)
    assert np.isclose(total_area(s), 16 * np.pi, rtol=0.01) and total_area(s) < 16 * np.pi
    assert euler_characteristic(s) == 2 and euler_characteristic(torus()) == 0
    assert (np.einsum("ij,ij->i", face_normals(s), s.vertices[s.faces].mean(1)) > 0).all()   # outward
    assert mesh_report(torus()).genus == 1 and mesh_report(s).genus == 0
    assert boundary_loops(s) == [] and len(boundary_edges(s)) == 0


def test_zero_area_face_has_zero_normal():
    m = TriMesh([[0, 0, 0], [1, 0, 0], [2, 0, 0], [0, 1, 0]], [[0, 1, 2], [0, 1, 3]])
    assert np.array_equal(face_normals(m)[0], [0, 0, 0]) and np.isfinite(vertex_normals(m)).all()


# ---------------------------------------------------------------- normalisation

def test_normalize_unit_area_and_back():
    s = icosphere(3)
    big = s.copy(vertices=5.0 * s.vertices @ random_rigid(3)[0].T + [3.0, -1.0, 2.0])
    unit, c, sc = normalize_unit_area(big)
    assert np.isclose(total_area(unit), 1.0) and np.allclose(area_centroid(unit), 0.0, atol=1e-12)
    assert np.allclose(c, [3, -1, 2], atol=1e-12) and np.isclose(sc, 1 / np.sqrt(total_area(big)))
    assert np.allclose(unit.vertices, (big.vertices - c) * sc)
    assert np.allclose(denormalize(unit, c, sc).vertices, big.vertices)
    assert np.allclose(denormalize(unit.vertices[:5], c, sc), big.vertices[:5])
    assert np.allclose(edge_lengths(unit) / sc, edge_lengths(big))          # lengths divide by scale
    assert np.allclose(face_areas(unit) / sc**2, face_areas(big))           # areas divide by scale²
    # Gaussian curvature (angle defect / (area / 3)) multiplies by scale² to map back
    def K(m):
        X = m.vertices[m.faces]; ang = np.zeros(m.n_vertices)
        for c in range(3):
            u, v = X[:, (c + 1) % 3] - X[:, c], X[:, (c + 2) % 3] - X[:, c]
            np.add.at(ang, m.faces[:, c], np.arccos(np.einsum("ij,ij->i", u, v) / np.linalg.norm(u, axis=1) / np.linalg.norm(v, axis=1)))
        a = np.bincount(m.faces.ravel(), np.repeat(face_areas(m), 3) / 3, m.n_vertices)
        return (2 * np.pi - ang) / a
    assert np.allclose(K(unit) * sc**2, K(big)) and np.isclose(K(big).mean(), 1 / 25, rtol=0.02)


def test_area_centroid_is_area_weighted():
    # a unit square fanned from an off-centre point: the vertex mean is (0.42, 0.42), the area centroid (0.5, 0.5)
    m = TriMesh([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0.1, 0.1, 0]], [[0, 1, 4], [1, 2, 4], [2, 3, 4], [3, 0, 4]])
    assert np.allclose(area_centroid(m), [0.5, 0.5, 0])
    unit, c, sc = normalize_unit_area(m)
    assert np.allclose(c, [0.5, 0.5, 0]) and np.isclose(sc, 1.0) and np.allclose(unit.vertices[0], [-0.5, -0.5, 0])


def test_normalize_zero_area_refused():
    with pytest.raises(DegenerateFaceError, match="zero total area"):
        normalize_unit_area(TriMesh([[0, 0, 0], [1, 0, 0], [2, 0, 0]], [[0, 1, 2]]))


# ---------------------------------------------------------------- invariances

def test_vertex_permutation_invariance():
    s = icosphere(2)
    two = TriMesh(np.vstack([s.vertices, s.vertices + 3]), np.vstack([s.faces, s.faces + s.n_vertices]))
    m = TriMesh(cut_sphere().vertices, cut_sphere().faces)
    for mesh in (two, m):
        pm, perm = permuted(mesh, seed=1)
        inv = np.argsort(perm)
        assert np.allclose(face_areas(pm), face_areas(mesh))                 # faces keep their order
        assert np.allclose(face_normals(pm), face_normals(mesh))
        assert np.allclose(vertex_normals(pm), vertex_normals(mesh)[perm])
        k, lab = connected_components(mesh); kp, labp = connected_components(pm)
        assert k == kp
        pairs = np.unique(np.c_[lab, labp[inv]], axis=0)                      # labels agree up to renaming: a bijection
        assert len(pairs) == k and len(np.unique(pairs[:, 0])) == k == len(np.unique(pairs[:, 1]))
        E = {tuple(e) for e in np.sort(inv[edges(mesh)], 1)}
        assert E == {tuple(e) for e in edges(pm)}
        loops = sorted(sorted(inv[L].tolist()) for L in boundary_loops(mesh))
        assert loops == sorted(sorted(L.tolist()) for L in boundary_loops(pm))
        r, rp = mesh_report(mesh), mesh_report(pm)
        assert (r.n_components, r.n_boundary_loops, r.euler_characteristic) == (rp.n_components, rp.n_boundary_loops, rp.euler_characteristic)


def test_rigid_motion_invariance():
    m = cut_sphere()
    R, t = random_rigid(5)
    mm = m.copy(vertices=m.vertices @ R.T + t)
    assert np.allclose(face_areas(mm), face_areas(m), atol=1e-14)
    assert np.allclose(edge_lengths(mm), edge_lengths(m))
    assert np.allclose(face_normals(mm), face_normals(m) @ R.T)
    assert np.allclose(vertex_normals(mm), vertex_normals(m) @ R.T)
    k, lab = connected_components(m); km, labm = connected_components(mm)
    assert k == km and np.array_equal(lab, labm)
    assert [L.tolist() for L in boundary_loops(m)] == [L.tolist() for L in boundary_loops(mm)]
    u, c, sc = normalize_unit_area(m); um, cm, scm = normalize_unit_area(mm)
    assert np.isclose(sc, scm) and np.allclose(cm, c @ R.T + t) and np.allclose(um.vertices, u.vertices @ R.T)


# ---------------------------------------------------------------- components and boundaries (allowed)

def test_several_components_allowed_and_counted():
    s = icosphere(1)
    parts = [s.vertices, s.vertices + [3, 0, 0], torus(12, 6).vertices + [0, 5, 0]]
    V = np.vstack(parts)
    F = np.vstack([s.faces, s.faces + s.n_vertices, torus(12, 6).faces + 2 * s.n_vertices])
    m = TriMesh(V, F)
    r = check_mesh(m)
    k, lab = connected_components(m)
    assert k == r.n_components == 3 and r.euler_characteristic == 2 + 2 + 0
    assert np.array_equal(np.bincount(lab), [s.n_vertices, s.n_vertices, 72])
    assert (lab[:s.n_vertices] == 0).all() and (lab[-72:] == 2).all()        # labels numbered by lowest vertex
    with pytest.raises(MeshError, match="3 connected components"): check_mesh(m, allow_components=False)
    big, o2n = largest_component(m)
    assert big.n_vertices == 72 and np.array_equal(big.vertices, V[-72:]) and (o2n[:-72] == -1).all()


def test_boundary_allowed_and_loops_found_on_cut_sphere():
    m = cut_sphere(zmax=0.5, zmin=-0.6)                                     # a band: two boundary loops
    r = check_mesh(m)
    loops = boundary_loops(m)
    assert r.n_boundary_loops == len(loops) == 2 and r.euler_characteristic == 0 and r.genus == 0
    B = {tuple(e) for e in boundary_edges(m)}
    walked = set()
    for L in loops:
        assert L[0] == L.min() and len(np.unique(L)) == len(L)
        walked |= {(a, b) for a, b in zip(L, np.roll(L, -1))}               # consecutive vertices: a boundary half-edge
    assert walked == B                                                      # every boundary edge, once, in face direction
    zs = [m.vertices[L, 2].mean() for L in loops]
    assert sorted(np.sign(zs)) == [-1, 1]
    with pytest.raises(MeshError, match="2 boundary loop"): check_mesh(m, allow_boundary=False)


# ---------------------------------------------------------------- bad arrays

def test_nan_coordinates():
    with pytest.raises(NonFiniteError, match="NaN"): TriMesh([[0, 0, 0], [np.nan, 0, 0], [0, 1, 0]], [[0, 1, 2]])


def test_out_of_range_indices():
    V = [[0, 0, 0], [1, 0, 0], [0, 1, 0]]
    with pytest.raises(FaceIndexError, match="valid: 0..2"): TriMesh(V, [[0, 1, 3]])
    with pytest.raises(FaceIndexError): TriMesh(V, [[0, -1, 2]])
    with pytest.raises(FaceIndexError, match="integers"): TriMesh(V, [[0, 1, 1.5]])


def test_degenerate_face():
    s = icosphere(1)
    V = np.vstack([s.vertices, 0.5 * (s.vertices[s.faces[0, 0]] + s.vertices[s.faces[0, 1]])])
    for F, bad in [(np.vstack([s.faces, [[0, 0, 1]]]), s.n_faces),                               # repeated vertex
                   (np.vstack([s.faces, [[s.faces[0, 0], s.n_vertices, s.faces[0, 1]]]]), s.n_faces)]:   # collinear: zero area
        m = TriMesh(V if F.max() == s.n_vertices else s.vertices, F)
        assert mesh_report(m).degenerate_faces.tolist() == [bad]
        with pytest.raises(DegenerateFaceError, match=r"1 faces are degenerate.*first: \[%d\].*clean\(mesh\) to repair" % bad):
            check_mesh(m)
        new, o2n, rep = clean(m)
        assert rep.removed_degenerate_faces.tolist() == [bad] and new.n_faces == s.n_faces and mesh_report(new).is_valid


def test_duplicate_vertex():
    s = icosphere(1)
    V = np.vstack([s.vertices, s.vertices[5]])                               # vertex 42 duplicates vertex 5 ...
    F = s.faces.copy(); two = np.flatnonzero((F == 5).any(1))[:2]
    F[two] = np.where(F[two] == 5, 42, F[two])
    m = TriMesh(V, F)                                                        # ... and two faces use the copy: a cut
    r = mesh_report(m)
    assert [g.tolist() for g in r.duplicate_vertex_groups] == [[5, 42]] and r.n_duplicate_vertices == 1
    with pytest.raises(DuplicateVertexError, match=r"1 vertices repeat.*\[\[5, 42\]\].*clean"): check_mesh(m)
    new, o2n, rep = clean(m)
    assert o2n[42] == 5 and np.array_equal(o2n[:42], np.arange(42)) and rep.merged_vertices.tolist() == [42]
    assert np.array_equal(new.vertices, s.vertices) and np.array_equal(new.faces, s.faces)
    # within a tolerance only
    near = m.copy(vertices=np.vstack([s.vertices, s.vertices[5] + 1e-9]))
    assert duplicate_vertex_groups(near) == [] and [g.tolist() for g in duplicate_vertex_groups(near, tol=1e-6)] == [[5, 42]]
    assert clean(near, merge_tol=1e-6)[0].n_vertices == 42


def test_unreferenced_vertex():
    s = icosphere(1)
    V = np.insert(s.vertices, 10, [7.0, 7.0, 7.0], axis=0)                  # a stray vertex in the middle of the list
    F = s.faces + (s.faces >= 10)
    m = TriMesh(V, F)
    assert unreferenced_vertices(m).tolist() == [10]
    with pytest.raises(UnreferencedVertexError, match=r"1 vertices belong to no face \(first: \[10\]\).*clean"): check_mesh(m)
    new, o2n, rep = clean(m)
    assert o2n[10] == -1 and rep.removed_unreferenced_vertices.tolist() == [10]
    assert np.array_equal(new.vertices, s.vertices) and np.array_equal(new.faces, s.faces)


def test_nonmanifold_edge():
    # three triangles on the edge (0, 1): a "book" with three pages
    m = TriMesh([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1]], [[0, 1, 2], [1, 0, 3], [0, 1, 4]])
    assert nonmanifold_edges(m).tolist() == [[0, 1]]
    with pytest.raises(NonManifoldError, match=r"1 edges are shared by more than two faces.*MeshLab"): check_mesh(m)
    with pytest.raises(NonManifoldError, match="cannot repair"): clean(m)


def test_duplicate_face():
    s = icosphere(1)
    m = TriMesh(s.vertices, np.vstack([s.faces, s.faces[4, [1, 0, 2]]]))     # face 4 again, reversed
    assert mesh_report(m).duplicate_faces.tolist() == [s.n_faces]
    with pytest.raises(NonManifoldError, match="repeat an earlier face.*clean"): check_mesh(m)
    new, o2n, rep = clean(m)
    assert rep.removed_duplicate_faces.tolist() == [s.n_faces] and np.array_equal(new.faces, s.faces)


def test_inconsistent_orientation():
    s = icosphere(2)
    F = s.faces.copy(); F[[3, 50]] = F[[3, 50]][:, ::-1]
    m = TriMesh(s.vertices, F)
    assert len(inconsistent_edges(m)) == 6
    with pytest.warns(UserWarning, match="6 edges are walked in the same direction"): check_mesh(m)
    with pytest.raises(NonManifoldError, match="not consistently oriented"): check_mesh(m, allow_misoriented=False)
    new, o2n, rep = clean(m)
    assert rep.flipped_faces.tolist() == [3, 50] and np.array_equal(o2n, np.arange(s.n_vertices))
    assert len(inconsistent_edges(new)) == 0 and np.allclose(face_normals(new), face_normals(s))
    # an inside-out component is left alone (orientation is coherent); a majority decides per component
    inside_out = TriMesh(s.vertices, s.faces[:, ::-1])
    assert clean(inside_out)[2].flipped_faces.size == 0
    with pytest.raises(NonManifoldError, match="non-orientable"): clean(mobius())
    assert len(clean(mobius(), reorient=False)[0].faces) == 48


def test_clean_maps_indices():
    rng = np.random.default_rng(7)
    s, _ = permuted(icosphere(2), seed=3)
    n = s.n_vertices
    # inject: 5 duplicate vertices used by some faces, 4 stray vertices, 3 duplicate faces, 2 degenerate faces
    dup_of = rng.choice(n, 5, replace=False)
    V = np.vstack([s.vertices, s.vertices[dup_of], rng.normal(size=(4, 3)) + 5])
    F = s.faces.copy()
    for k, v in enumerate(dup_of):                                          # the first face around v uses the copy
        f = np.flatnonzero((F == v).any(1))[0]; F[f][F[f] == v] = n + k
    F = np.vstack([F, F[rng.choice(len(F), 3, replace=False)], [[0, 0, 1], [2, 3, 3]]])
    perm = rng.permutation(len(V)); inv = np.argsort(perm)                   # scatter the extra vertices around
    old = TriMesh(V[perm], inv[F])
    new, o2n, rep = clean(old)
    assert mesh_report(new).is_valid and new.n_vertices == n and new.n_faces == s.n_faces
    kept = rep.kept_faces
    mapped = o2n[old.faces[kept]]
    fl = rep.flipped_faces
    mapped[fl] = mapped[fl][:, [0, 2, 1]]
    assert np.array_equal(mapped, new.faces)                                 # old_to_new applied to old faces = new faces
    ok = o2n >= 0
    assert np.array_equal(new.vertices[o2n[ok]], old.vertices[ok])          # positions follow their vertex
    assert (o2n == -1).sum() == 4 and len(rep.merged_vertices) == 5
    survivors = np.flatnonzero(ok)[~np.isin(np.flatnonzero(ok), rep.merged_vertices)]
    assert np.array_equal(o2n[survivors], np.arange(n))                     # kept vertices keep their relative order
    assert len(rep.removed_duplicate_faces) == 3 and len(rep.removed_degenerate_faces) == 2 and rep.changed
    assert "duplicate vertices merged" in str(rep)


def test_clean_of_clean_mesh_is_identity():
    s = icosphere(2)
    new, o2n, rep = clean(s)
    assert not rep.changed and np.array_equal(o2n, np.arange(s.n_vertices))
    assert np.array_equal(new.vertices, s.vertices) and np.array_equal(new.faces, s.faces) and str(rep) == "clean: nothing to repair"


def test_triangulate():
    assert triangulate([[0, 1, 2, 3, 4], [5, 6, 7]]).tolist() == [[0, 1, 2], [0, 2, 3], [0, 3, 4], [5, 6, 7]]
    assert triangulate(np.array([[0, 1, 2, 3]])).tolist() == [[0, 1, 2], [0, 2, 3]]
    with pytest.raises(FaceIndexError, match="at least 3"): triangulate([[0, 1]])


# ---------------------------------------------------------------- files: bad input

def test_missing_file(tmp_path):
    p = tmp_path / "nope" / "wolf.off"
    with pytest.raises(MeshFileError, match="not found.*nope.*check the path") as e: load_mesh(p)
    assert not isinstance(e.value, MeshFormatError)
    (tmp_path / "dir.off").mkdir()
    with pytest.raises(MeshFileError, match="is a folder"): load_mesh(tmp_path / "dir.off")


def test_unknown_extension(tmp_path):
    with pytest.raises(MeshFormatError, match=r"unknown mesh file extension '\.vtk'.*\.off, \.obj, \.ply, \.stl, \.mat"):
        load_mesh(write(tmp_path / "m.vtk", "whatever"))
    with pytest.raises(MeshFormatError, match="supported"): save_mesh(icosphere(0), tmp_path / "m.xyz")
    with pytest.raises(MeshFormatError): load_mesh(tmp_path / "noextension")


CORRUPT = {
    "bad_number.off": "OFF\n3 1 0\n0 0 0\n1 zz 0\n0 1 0\n3 0 1 2\n",
    "truncated.off": "OFF\n4 2 0\n0 0 0\n1 0 0\n0 1 0\n",
    "no_header.off": "garbage garbage\n",
    "fractional_index.off": "OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 1.5\n",
    "short_face.off": "OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1\n",
    "binary.off": "OFF BINARY\n",
    "bad.obj": "v 0 0 0\nv 1 0 zz\nv 0 1 0\nf 1 2 3\n",
    "zero_index.obj": "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 0 1 2\n",
    "two_corners.obj": "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2\n",
    "no_end_header.ply": "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\n",
    "no_faces.ply": "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nproperty float z\nend_header\n0 0 0\n",
    "bad_type.ply": "ply\nformat ascii 1.0\nelement vertex 3\nproperty quaternion x\nend_header\n",
    "garbage.stl": b"\x00\x01" * 40,
    "garbage.mat": b"MATLAB garbage " * 20,
}


@pytest.mark.parametrize("name", sorted(CORRUPT))
def test_corrupt_file(tmp_path, name):
    with pytest.raises(MeshFormatError, match="(?i)re-(export|save)") as e: load_mesh(write(tmp_path / name, CORRUPT[name]))
    assert str(tmp_path / name) in str(e.value)


def test_truncated_binary_files(tmp_path):
    s = icosphere(1)
    for ext in (".ply", ".stl"):
        data = save_mesh(s, tmp_path / f"s{ext}").read_bytes()
        with pytest.raises(MeshFormatError): load_mesh(write(tmp_path / f"cut{ext}", data[:-7]))


@pytest.mark.parametrize("ext", [".off", ".obj", ".ply", ".stl", ".mat"])
def test_empty_file(tmp_path, ext):
    with pytest.raises(EmptyMeshError, match="empty"): load_mesh(write(tmp_path / f"e{ext}", b""))


def test_empty_mesh(tmp_path):
    with pytest.raises(EmptyMeshError): load_mesh(write(tmp_path / "zero.off", "OFF\n0 0 0\n"))
    with pytest.raises(EmptyMeshError, match="point cloud"): load_mesh(write(tmp_path / "pts.off", "OFF\n3 0 0\n0 0 0\n1 0 0\n0 1 0\n"))
    with pytest.raises(EmptyMeshError): load_mesh(write(tmp_path / "pts.obj", "v 0 0 0\nv 1 0 0\n"))
    with pytest.raises(EmptyMeshError): TriMesh(np.zeros((0, 3)), np.zeros((0, 3), int))


def test_nan_coordinates_in_file(tmp_path):
    p = write(tmp_path / "nan.off", "OFF\n3 1 0\nnan 0 0\n1 0 0\n0 1 0\n3 0 1 2\n")
    with pytest.raises(NonFiniteError, match="nan.off.*first: \\[0\\]"): load_mesh(p)


def test_out_of_range_index_in_file(tmp_path):
    # this OFF file makes pymeshlab 2025.7 corrupt its heap and abort the interpreter
    with pytest.raises(FaceIndexError, match="r.off.*valid: 0..2"): load_mesh(write(tmp_path / "r.off", "OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 7\n"))
    with pytest.raises(FaceIndexError): load_mesh(write(tmp_path / "r.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9\n"))
    with pytest.raises(FaceIndexError): load_mesh(write(tmp_path / "neg.off", "OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 -1 2\n"))


def test_file_defects_load_as_written_and_raise_when_strict(tmp_path):
    p = write(tmp_path / "stray.off", "OFF\n4 1 0\n0 0 0\n1 0 0\n0 1 0\n5 5 5\n3 0 1 2\n")
    with pytest.raises(UnreferencedVertexError, match="stray.off.*without strict=True"): load_mesh(p, strict=True)
    m = load_mesh(p)
    assert m.n_vertices == 4 and unreferenced_vertices(m).tolist() == [3]


# ---------------------------------------------------------------- files: polygons

POLY = {  # a quad, a triangle, a convex pentagon: 2 + 1 + 3 = 6 triangles
    ".off": "OFF\n# comment\n8 3 0\n0 0 0\n1 0 0\n1 1 0\n0 1 0\n2 0 0\n3 0 0\n3.5 1 0\n2.5 2 0\n4 0 1 2 3\n3 1 4 2\n5 4 5 6 7 2\n",
    ".obj": "# comment\nv 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nv 2 0 0\nv 3 0 0\nv 3.5 1 0\nv 2.5 2 0\nvt 0 0\nvn 0 0 1\n"
            "f 1/1/1 2/1/1 3/1/1 4/1/1\nf -7 -4 -6\nf 5//1 6//1 7//1 8//1 3//1\n",
    ".ply": "ply\nformat ascii 1.0\nelement vertex 8\nproperty float x\nproperty float y\nproperty float z\n"
            "element face 3\nproperty list uchar int vertex_indices\nend_header\n"
            "0 0 0\n1 0 0\n1 1 0\n0 1 0\n2 0 0\n3 0 0\n3.5 1 0\n2.5 2 0\n4 0 1 2 3\n3 1 4 2\n5 4 5 6 7 2\n",
}
POLY_V = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [2, 0, 0], [3, 0, 0], [3.5, 1, 0], [2.5, 2, 0]])
POLY_TRIS = [[0, 1, 2], [0, 2, 3], [1, 4, 2], [4, 5, 6], [4, 6, 7], [4, 7, 2]]


@pytest.mark.parametrize("ext", sorted(POLY))
def test_polygon_faces_warn_and_triangulate(tmp_path, ext):
    with pytest.warns(UserWarning, match=r"2 of 3 faces are polygons \(up to 5 corners\).*into 5 triangles, giving 6"):
        m = load_mesh(write(tmp_path / f"poly{ext}", POLY[ext]))
    assert m.faces.tolist() == POLY_TRIS and np.array_equal(m.vertices, POLY_V)
    assert np.isclose(total_area(m), 1 + 0.5 + 3.0)                         # the fan covers each convex polygon exactly


def test_triangles_do_not_warn(tmp_path):
    p = save_mesh(icosphere(1), tmp_path / "s.off")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        load_mesh(p)


def _binary_ply(V, polys, endian="<", extra=True):
    "A binary PLY with colours on vertices, a scalar before and after the face list, and an unrelated element."
    e = endian
    head = (f"ply\nformat {'binary_little_endian' if e == '<' else 'binary_big_endian'} 1.0\ncomment test\n"
            f"element vertex {len(V)}\nproperty uchar red\nproperty float x\nproperty float y\nproperty float z\nproperty uchar green\n"
            f"element face {len(polys)}\nproperty short flag\nproperty list uchar uint vertex_indices\nproperty float quality\n"
            "element edge 2\nproperty int vertex1\nproperty int vertex2\nend_header\n").encode()
    body = b"".join(struct.pack(f"{e}Bfff B", 7, *v, 9) for v in V)
    body += b"".join(struct.pack(f"{e}hB{len(p)}If", -1, len(p), *p, 0.5) for p in polys)
    body += struct.pack(f"{e}iiii", 0, 1, 1, 2)
    return head + body


@pytest.mark.parametrize("endian", ["<", ">"])
def test_binary_ply_mixed_polygons_and_extra_properties(tmp_path, endian):
    V = POLY_V.astype(np.float32)
    polys = [[0, 1, 2, 3], [1, 4, 2], [4, 5, 6, 7, 2]]
    with pytest.warns(UserWarning, match="2 of 3 faces are polygons"):
        m = load_mesh(write(tmp_path / "mixed.ply", _binary_ply(V, polys, endian)))
    assert np.array_equal(m.vertices, V) and m.faces.tolist() == POLY_TRIS
    # all triangles: the fixed-size fast path
    m = load_mesh(write(tmp_path / "tris.ply", _binary_ply(V, [[0, 1, 2], [1, 4, 2], [4, 5, 6]], endian)))
    assert m.faces.tolist() == [[0, 1, 2], [1, 4, 2], [4, 5, 6]]


def test_off_variants(tmp_path):
    # counts on the header line, colours after vertices and faces, CRLF line ends, comments
    txt = "COFF 4 2 0\r\n# a comment\r\n0 0 0 255 0 0 255\r\n1 0 0 255 0 0 255\r\n0 1 0 1 1 1 1\r\n0 0 1 0 0 0 0\r\n3 0 2 1 0.5 0.5 0.5\r\n3 0 1 3\r\n"
    m = load_mesh(write(tmp_path / "c.off", txt))
    assert m.vertices.tolist() == [[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]] and m.faces.tolist() == [[0, 2, 1], [0, 1, 3]]


# ---------------------------------------------------------------- files: round trips

def _test_mesh():
    "A sphere with shuffled numbering and full-precision coordinates (not float32-representable)."
    m, _ = permuted(icosphere(2), seed=11)
    return m.copy(vertices=m.vertices * np.pi + 1e-3 * np.random.default_rng(0).normal(size=m.vertices.shape))


@pytest.mark.parametrize("ext,binary", FORMATS)
def test_round_trip_exact(tmp_path, ext, binary):
    m = _test_mesh()
    back = load_mesh(save_mesh(m, tmp_path / f"m{ext}", binary=binary))
    assert back.name == "m"
    if ext == ".stl":                                      # a triangle soup: vertices come back in first-appearance order
        assert np.array_equal(back.vertices[back.faces], m.vertices[m.faces]) and back.n_vertices == m.n_vertices
        first = np.unique(m.faces.ravel(), return_index=True)[1]
        order = m.faces.ravel()[np.sort(first)]
        assert np.array_equal(back.vertices, m.vertices[order])
        again = load_mesh(save_mesh(back, tmp_path / f"again{ext}", binary=binary))
        assert np.array_equal(again.vertices, back.vertices) and np.array_equal(again.faces, back.faces)
    else:
        assert np.array_equal(back.vertices, m.vertices) and np.array_equal(back.faces, m.faces)


def test_round_trip_binary_stl_is_float32(tmp_path):
    m = _test_mesh()
    back = load_mesh(save_mesh(m, tmp_path / "m.stl"))
    assert np.array_equal(back.vertices[back.faces], m.vertices[m.faces].astype(np.float32).astype(np.float64))


@pytest.mark.parametrize("ext,binary", [f for f in FORMATS if f[0] != ".stl"])
def test_round_trip_keeps_defects(tmp_path, ext, binary):
    "Nothing is dropped or merged on load: unreferenced, duplicate vertices and degenerate faces survive."
    V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [5, 5, 5], [1, 0, 0], [0.1234567890123456, 0.2, 0.3]])
    F = np.array([[0, 1, 2], [4, 2, 5], [0, 0, 1], [0, 1, 2]])
    m = TriMesh(V, F)
    back = load_mesh(save_mesh(m, tmp_path / f"d{ext}", binary=binary))
    assert np.array_equal(back.vertices, V) and np.array_equal(back.faces, F)


def test_wolf_equals_direct_parse(data_dir):
    import pymeshlab
    p = data_dir / "tosca" / "wolf0.off"
    m = load_mesh(p)
    t = p.read_text().split()
    assert t[0] == "OFF"
    n, f = int(t[1]), int(t[2])
    V = np.array(t[4:4 + 3 * n], dtype=float).reshape(n, 3)
    F = np.array(t[4 + 3 * n:], dtype=int).reshape(f, 4)
    assert (F[:, 0] == 3).all() and m.n_vertices == 4344
    assert np.array_equal(m.vertices, V) and np.array_equal(m.faces, F[:, 1:])
    ms = pymeshlab.MeshSet(); ms.load_new_mesh(str(p))                      # pymeshlab agrees on this clean file
    assert np.array_equal(ms.current_mesh().vertex_matrix(), m.vertices) and np.array_equal(ms.current_mesh().face_matrix(), m.faces)
    r = check_mesh(m)
    assert r.is_valid and r.genus == 0 and r.n_components == 1 and r.n_boundary_loops == 0


# ---------------------------------------------------------------- TOSCA .mat

def test_mat_one_based_faces(tmp_path):
    s = icosphere(1)
    p = tmp_path / "cat0.mat"
    V = s.vertices
    scipy.io.savemat(p, {"surface": {"X": V[:, :1], "Y": V[:, 1:2], "Z": V[:, 2:], "TRIV": (s.faces + 1).astype(float)}})
    m = load_mesh(p)
    assert np.array_equal(m.vertices, V) and np.array_equal(m.faces, s.faces)
    save_mesh(m, tmp_path / "out.mat")
    raw = scipy.io.loadmat(tmp_path / "out.mat", simplify_cells=True)["surface"]
    assert raw["TRIV"].min() == 1 and np.array_equal(raw["TRIV"], s.faces + 1) and np.array_equal(raw["X"], V[:, 0])
    # another struct name is fine when it is the only struct
    scipy.io.savemat(tmp_path / "other.mat", {"shape": {"X": V[:, 0], "Y": V[:, 1], "Z": V[:, 2], "TRIV": s.faces + 1}})
    assert np.array_equal(load_mesh(tmp_path / "other.mat").faces, s.faces)


def test_mat_bad_content(tmp_path):
    s = icosphere(0); V = s.vertices
    scipy.io.savemat(tmp_path / "zero.mat", {"surface": {"X": V[:, 0], "Y": V[:, 1], "Z": V[:, 2], "TRIV": s.faces}})
    with pytest.raises(FaceIndexError, match="1-based"): load_mesh(tmp_path / "zero.mat")
    scipy.io.savemat(tmp_path / "two.mat", {"a": {"X": 1}, "b": {"X": 2}})
    with pytest.raises(MeshFormatError, match="no struct named 'surface'"): load_mesh(tmp_path / "two.mat")
    scipy.io.savemat(tmp_path / "nofaces.mat", {"surface": {"X": V[:, 0], "Y": V[:, 1], "Z": V[:, 2]}})
    with pytest.raises(MeshFormatError, match="TRIV"): load_mesh(tmp_path / "nofaces.mat")


def test_save_errors(tmp_path):
    with pytest.raises(MeshFileError, match="does not exist"): save_mesh(icosphere(0), tmp_path / "missing" / "m.off")
    with pytest.raises(ShapeError, match="TriMesh"): save_mesh(np.zeros((3, 3)), tmp_path / "m.off")


def test_every_load_error_is_an_fmhamil_error(tmp_path):
    "No raw pymeshlab/numpy/scipy exception for any of the bad files above."
    for name, content in {**CORRUPT, "e.off": b"", "p.off": "OFF\n3 0 0\n0 0 0\n1 0 0\n0 1 0\n"}.items():
        with pytest.raises(FmhamilError): load_mesh(write(tmp_path / name, content))
