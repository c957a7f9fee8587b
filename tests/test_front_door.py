"""The package's front door and seams: `import fmhamil` gives functions (not shadowing modules), every public function or
class that takes a mesh also takes (V, F) arrays, one options object drives match / the CLI / sweeps, the basis registry
is the one list of bases, no module imports another's private names, and no tuning constant is exported."""
import ast
import importlib
import inspect
import pkgutil
from dataclasses import fields
from pathlib import Path

import numpy as np
import pytest

import fmhamil
from fmhamil.mesh import MESH_PARAMETERS, TriMesh, icosphere

PKG = Path(fmhamil.__file__).parent
MODULES = sorted(m.name for m in pkgutil.iter_modules(fmhamil.__path__) if not m.name.startswith("_"))
SELF_CONVERTING = {"fmhamil.mesh.as_mesh", "fmhamil.mesh.validate_mesh", "fmhamil.mesh.prepare_mesh", "fmhamil.data.ShapePair"}
NOT_MESHES = {"fmhamil.validate.as_p2p",            # source / target: labels of the sides in its messages
              "fmhamil.datasets.PairSpec",          # source / target: file paths
              "fmhamil.mesh.PreparedMesh",          # a record of prepare_mesh, built by it
              "fmhamil.pipeline.Correspondence",    # source / target: the PreparedMesh records of a result
              "fmhamil.viz.look_at_quaternion",     # target: the 3-D point a camera looks at
              "fmhamil.docs.directives"}            # source: the text of a notebook cell


def public_callables():
    "(qualified name, callable) of every function and class in the modules' __all__ (classes through __init__)."
    for name in MODULES:
        mod = importlib.import_module(f"fmhamil.{name}")
        for a in getattr(mod, "__all__", []):
            obj = getattr(mod, a)
            if getattr(obj, "__module__", None) != mod.__name__: continue          # re-exported from elsewhere
            if inspect.isclass(obj): yield f"{mod.__name__}.{a}", obj.__init__
            elif callable(obj): yield f"{mod.__name__}.{a}", obj


def test_front_door_gives_functions_not_modules():
    assert callable(fmhamil.match) and inspect.isfunction(fmhamil.match)
    from fmhamil import match, table1                                              # table1 is loaded lazily
    assert inspect.isfunction(match) and inspect.isfunction(table1)
    assert not any(isinstance(getattr(fmhamil, n), type(fmhamil)) for n in fmhamil.__all__)
    assert {"match", "load_mesh", "TriMesh", "lbo_basis", "hamiltonian_basis", "cmm_basis", "geodesic_error", "fmap_to_p2p",
            "p2p_to_fmap", "zoomout", "Correspondence", "MatchOptions", "prepare_mesh"} <= set(fmhamil.__all__)
    with pytest.raises(AttributeError): fmhamil.no_such_name


def test_no_tuning_constant_is_exported():
    "Module __all__ lists hold the API: choice lists and presets, not the pipeline's internal tuning constants."
    for name in MODULES:
        exported = set(getattr(importlib.import_module(f"fmhamil.{name}"), "__all__", []))
        for c in ("SELECT_GAP", "SELECT_FACES", "LANCZOS_BLOCK", "GUARD_TOL", "SEED_TARGETS", "FINAL_STEPS", "TREE_MAX_DIM"):
            assert c not in exported, (name, c)


def test_every_mesh_parameter_accepts_arrays():
    "Each public function or class whose signature has a parameter named mesh/source/target/source_mesh/target_mesh converts it."
    missing = []
    for qual, f in public_callables():
        params = set(inspect.signature(f).parameters)
        if not params & set(MESH_PARAMETERS) or qual in SELF_CONVERTING: continue
        if qual in NOT_MESHES: continue
        if not getattr(f, "__takes_mesh__", None): missing.append(qual)
    assert not missing, f"take a mesh but not (V, F): {missing}"


def test_arrays_give_the_same_results_as_a_trimesh():
    m = icosphere(2)
    VF = (m.vertices.tolist(), m.faces.tolist())                                    # even plain lists
    assert np.array_equal(fmhamil.mesh.face_areas(VF), fmhamil.mesh.face_areas(m))
    assert np.array_equal(fmhamil.gaussian_curvature(VF), fmhamil.gaussian_curvature(m))
    assert np.array_equal(fmhamil.lbo_basis(VF, 6, cache=False).values, fmhamil.lbo_basis(m, 6, cache=False).values)
    assert np.array_equal(fmhamil.stiffness(mesh=VF).toarray(), fmhamil.stiffness(m).toarray())   # by keyword too
    gt = np.arange(m.n_vertices)
    assert np.array_equal(fmhamil.geodesic_error(VF, gt[::-1].copy(), gt), fmhamil.geodesic_error(m, gt[::-1].copy(), gt))
    with pytest.raises(fmhamil.ShapeError, match="mesh must be a fmhamil TriMesh"): fmhamil.mesh.face_areas(3.0)


def test_one_options_object():
    "MatchOptions is the one list of options: the CLI's match flags are its fields, presets are instances, unknown names are refused."
    from fmhamil.cli import build_parser
    names = {f.name for f in fields(fmhamil.MatchOptions)}
    sub = next(a for a in build_parser()._actions if hasattr(a, "choices") and isinstance(a.choices, dict)).choices
    for cmd, fixed in (("match", set()), ("sweep", {"basis", "mu", "potential"}), ("benchmark", {"basis", "mu", "potential"})):
        dests = {a.dest for a in sub[cmd]._actions}
        assert names - fixed <= dests, (cmd, names - fixed - dests)
    assert all(isinstance(p, fmhamil.MatchOptions) for p in fmhamil.PRESETS.values())
    with pytest.raises(fmhamil.OptionError, match="did you mean 'k_final'"): fmhamil.PRESETS["default"].replace(k_finl=10)
    with pytest.raises(fmhamil.OptionError, match="k_final = 20 is smaller than k = 50"): fmhamil.MatchOptions(k_final=20)
    o = fmhamil.PRESETS["paper"].replace(k=80, k_final=80)
    assert (o.k, o.solver, o.refine) == (80, "gd", "icp") and fmhamil.PRESETS["paper"].k == 100   # frozen: the preset is unchanged


def test_the_registry_is_the_one_list_of_bases(tmp_path):
    "A basis registered once is usable by match, the CLI's choices and the sweep grid."
    from fmhamil.batch import settings_grid
    from fmhamil.cli import build_parser
    kind = fmhamil.BasisKind("scaled_lbo", "Scaled LBO",
                             lambda mesh, k, cache=None, **_: fmhamil.lbo_basis(mesh, k, cache=cache), style=dict(color="k"))
    fmhamil.register_basis(kind)
    try:
        assert [s.key for s in settings_grid(["scaled_lbo"], [1.0, 2.0], ["gaussian"])] == ["scaled_lbo"]   # reads no parameter
        sub = next(a for a in build_parser()._actions if hasattr(a, "choices") and isinstance(a.choices, dict)).choices
        assert "scaled_lbo" in next(a for a in sub["match"]._actions if a.dest == "basis").choices
        pair = fmhamil.synthetic_pair(n_vertices=800)
        c = fmhamil.match(pair.source, pair.target, basis="scaled_lbo", k=20, k_final=30, cache=False)
        ref = fmhamil.match(pair.source, pair.target, basis="lbo", k=20, k_final=30, cache=False)
        assert np.array_equal(c.p2p, ref.p2p)
    finally:
        fmhamil.BASES.pop("scaled_lbo")


def test_no_private_name_is_imported_across_modules():
    bad = []
    for p in PKG.glob("*.py"):
        if p.name == "_modidx.py": continue
        for node in ast.walk(ast.parse(p.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module and (node.level or node.module.startswith("fmhamil")):
                bad += [f"{p.name}: from {'.' * node.level}{node.module} import {a.name}" for a in node.names
                        if a.name.startswith("_") and a.name != "__future__" and node.module != "__future__"]
    assert not bad, bad
