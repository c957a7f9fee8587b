"""Tests of fmhamil.descriptor: heat and wave kernel signatures, landmark kernels, normalisation."""
import numpy as np
import pytest

from fmhamil.basis import Basis, hamiltonian_basis, lbo_basis
from fmhamil.data import load_pair, permute_vertices, synthetic_pair
from fmhamil.descriptor import (descriptor_spectrum, descriptors, hks, hks_landmarks, hks_times, normalize_descriptors,
                                subsample_descriptors, wks, wks_energies, wks_landmarks)
from fmhamil.errors import FmhamilError, NonFiniteError, OptionError, ShapeError
from fmhamil.mesh import icosphere

K = 30


@pytest.fixture(scope="module")
def wolf(data_dir):
    pair = load_pair("wolf", data_dir)
    return pair, lbo_basis(pair.source, K, cache=False)


@pytest.fixture(scope="module")
def synth():
    pair = synthetic_pair(2000, seed=0)
    return pair, lbo_basis(pair.source, K, cache=False), lbo_basis(pair.target, K, cache=False)


def _rel(X, Y):
    return np.linalg.norm(X - Y) / np.linalg.norm(Y)


def _rotation(seed):
    Q, R = np.linalg.qr(np.random.default_rng(seed).standard_normal((3, 3)))
    Q = Q * np.sign(np.diag(R))
    return Q if np.linalg.det(Q) > 0 else -Q


# ---------------------------------------------------------------- known answers
def test_hks_is_constant_on_the_sphere():
    # whole eigenspaces l = 0..4: Σ_m Y_lm² is constant (addition theorem)
    B = lbo_basis(icosphere(3), 25, cache=False)
    H = hks(B, 30)
    assert ((H.max(0) - H.min(0)) / H.mean(0)).max() < 1e-2
    W = wks(B, 40)
    assert ((W.max(0) - W.min(0)) / W.mean(0)).max() < 5e-2


def test_hks_integrates_to_heat_trace_and_decreases(wolf):
    _, B = wolf
    t = hks_times(B, 50)
    H = hks(B, times=t)
    lam = descriptor_spectrum(B)
    # ∫ HKS(x, t) dA = Σ_i exp(-t λ_i) ∫ φ_i² = heat trace (A-orthonormal basis)
    assert np.allclose(B.mass @ H, np.exp(-np.outer(t, lam)).sum(1), rtol=1e-10)
    assert np.all(np.diff(H, axis=1) <= 1e-12 * H[:, :-1])          # decreasing in t at every vertex
    assert np.allclose(hks(B, times=t, scaled=True), H / np.exp(-np.outer(t, lam)).sum(1))


def test_hks_times_follow_sun_et_al(wolf):
    _, B = wolf
    t = hks_times(B, 17)
    lam = B.values
    assert t.shape == (17,) and np.isclose(t[0], 4 * np.log(10) / lam[-1]) and np.isclose(t[-1], 4 * np.log(10) / lam[1])
    assert np.allclose(np.diff(np.log(t)), np.log(t[1] / t[0]))     # log-spaced


def test_wks_follows_pyfm_convention_and_integrates_to_one(wolf):
    _, B = wolf
    e, sigma = wks_energies(B, 100)
    lo, hi = np.log(B.values[1]), np.log(B.values[-1])
    assert np.isclose(sigma, 7 * (hi - lo) / 100)
    assert np.isclose(e[0], lo + 2 * sigma) and np.isclose(e[-1], hi - 2 * sigma) and e.size == 100
    W = wks(B, 100)
    assert (W > 0).all()
    assert np.allclose(B.mass @ W, 1.0)                               # Σ_i w_i(e) ∫φ_i² / C_e = 1
    # an explicit definition, term by term
    lam = B.values[1:]
    w = np.exp(-(e[:, None] - np.log(lam)[None]) ** 2 / (2 * sigma ** 2))
    assert np.allclose(W, (B.vectors[:, 1:] ** 2) @ w.T / w.sum(1))


def test_landmark_kernels(wolf):
    _, B = wolf
    L = np.array([3, 1000, 4000])
    HL = hks_landmarks(B, L, 20).reshape(B.n, 3, 20)
    assert np.allclose(HL[L, np.arange(3)], hks(B, 20)[L])            # k_t(l, l) = HKS(l, t)
    assert np.allclose(HL[L[0], 1], HL[L[1], 0])                      # symmetric
    WL = wks_landmarks(B, L, 40).reshape(B.n, 3, 40)
    assert np.allclose(WL[L, np.arange(3)], wks(B, 40)[L])
    assert np.allclose(WL[L[2], 0], WL[L[0], 2])


# ---------------------------------------------------------------- invariances
def test_invariant_under_permutation_rigid_motion_and_scale(synth):
    pair, B, _ = synth
    F = descriptors(B, n=60, n_keep=30)
    perm = np.random.default_rng(0).permutation(pair.source.n_vertices)
    Fp = descriptors(lbo_basis(permute_vertices(pair.source, perm), K, cache=False), n=60, n_keep=30)
    assert _rel(Fp, F[perm]) < 1e-6
    moved = pair.source.copy(vertices=2.5 * pair.source.vertices @ _rotation(1).T + [3.0, -1.0, 0.5])
    Fm = descriptors(lbo_basis(moved, K, cache=False), n=60, n_keep=30)
    assert _rel(Fm, F) < 1e-6


def test_articulated_copy_has_matching_descriptors(synth):
    pair, Bs, Bt = synth
    Fs, Ft = descriptors(Bs, n=100, n_keep=40), descriptors(Bt, n=100, n_keep=40)
    err_gt = _rel(Ft[pair.gt], Fs)
    err_shuffled = _rel(Ft[np.random.default_rng(2).permutation(Ft.shape[0])], Fs)
    assert err_gt < 0.05 and err_gt < 0.1 * err_shuffled


# ---------------------------------------------------------------- Hamiltonian spectra
def test_hamiltonian_negative_spectrum_is_shifted(synth):
    pair = synth[0]
    H = hamiltonian_basis(pair.source, 20, mu=0.2, potential="gaussian", normalize="none", cache=False)
    assert H.values[0] < 0
    lam = descriptor_spectrum(H)
    assert lam[0] == 0 and np.allclose(lam, H.values - H.values[0])
    with pytest.raises(OptionError, match="shift='auto'"): wks(H, 40, shift="none")
    with pytest.raises(OptionError): hks(H, 40, shift="none")
    assert (wks(H, 40) > 0).all()
    # for the HKS a shift multiplies each column by a constant, which normalisation removes
    t = hks_times(H, 10)
    a = normalize_descriptors(hks(H, times=t), H.mass)
    b = normalize_descriptors(hks(H, times=t, shift=H.values[0] - 5.0), H.mass)
    assert _rel(a, b) < 1e-10


def test_lbo_spectrum_is_not_shifted(wolf):
    _, B = wolf
    lam = descriptor_spectrum(B)
    assert lam[0] == 0 and np.array_equal(lam[1:], B.values[1:])


# ---------------------------------------------------------------- normalising, subsampling, stacking
def test_normalize_and_subsample(wolf):
    _, B = wolf
    F = np.hstack([hks(B, 10), np.zeros((B.n, 1))])
    Fn = normalize_descriptors(F, B.mass)
    assert np.allclose(B.mass @ Fn[:, :10] ** 2, 1.0) and not Fn[:, 10].any()
    X = np.tile(np.arange(100.0), (2, 1))
    assert np.array_equal(subsample_descriptors(X, 5)[0], [0, 25, 50, 74, 99])
    assert np.array_equal(subsample_descriptors(X, 100), X)


def test_descriptors_stack(wolf):
    _, B = wolf
    assert descriptors(B, "hks", n=30).shape == (B.n, 30)
    F = descriptors(B, n=30, landmarks=[0, 5])
    assert F.shape == (B.n, 30 + 30 + 2 * 30 + 2 * 30)
    assert np.allclose(B.mass @ F ** 2, 1.0)
    raw = descriptors(B, n=30, normalize=False)
    assert np.allclose(raw[:, :30], hks(B, 30)) and np.allclose(raw[:, 30:], wks(B, 30))
    assert descriptors(B, n=30, n_keep=7).shape == (B.n, 7)


# ---------------------------------------------------------------- bad inputs
def test_bad_inputs_raise_fmhamil_errors(wolf):
    _, B = wolf
    bad = Basis(np.where(np.arange(B.k) == 3, np.nan, B.vectors), B.values, B.mass)
    cases = [
        (ShapeError, lambda: hks(np.ones((10, 3)))),
        (NonFiniteError, lambda: wks(bad)),
        (NonFiniteError, lambda: hks(B, times=[1e-3, np.nan])),
        (OptionError, lambda: hks(B, times=[-1.0])),
        (OptionError, lambda: hks(B, n_times=0)),
        (OptionError, lambda: wks(B, 10)),                              # bands do not fit: needs >= 29 energies
        (OptionError, lambda: wks(B, 50, sigma=-1)),
        (OptionError, lambda: hks(B, shift="up")),
        (ShapeError, lambda: hks_landmarks(B, [B.n])),
        (ShapeError, lambda: wks_landmarks(B, [[1, 2]], 40)),
        (ShapeError, lambda: normalize_descriptors(np.ones((5, 2)), B.mass)),
        (NonFiniteError, lambda: normalize_descriptors(np.full((B.n, 2), np.inf), B.mass)),
        (ShapeError, lambda: subsample_descriptors(np.ones((4, 3)), 4)),
        (OptionError, lambda: descriptors(B, "sift")),
        (OptionError, lambda: hks(Basis(B.vectors[:, :1], B.values[:1], B.mass))),   # no positive eigenvalue
    ]
    for err, call in cases:
        with pytest.raises(err) as info: call()
        assert isinstance(info.value, FmhamilError)
