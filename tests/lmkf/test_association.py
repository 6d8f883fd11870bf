"""lmkf.association: NIS, Bailey's gated nearest neighbour, known ids."""

from __future__ import annotations

import numpy as np

from lmkf_gym.lmkf.association import DROP, NEW, associate_known, associate_nearest, nis_and_logdet


def test_nis_and_logdet_equal_dense_linear_algebra():
    rng = np.random.default_rng(0)
    A = rng.normal(size=(3, 4, 2, 2))
    S = A @ np.swapaxes(A, -1, -2) + 0.2 * np.eye(2)
    nu = rng.normal(size=(3, 4, 2))
    nis, logdet = nis_and_logdet(nu, S)
    ref = np.einsum("mni,mni->mn", nu, np.linalg.solve(S, nu[..., None])[..., 0])
    np.testing.assert_allclose(nis, ref, rtol=1e-10)
    np.testing.assert_allclose(logdet, np.log(np.linalg.det(S)), rtol=1e-10)


def test_singular_covariance_never_matches():
    nis, logdet = nis_and_logdet(np.ones((1, 1, 2)), np.zeros((1, 1, 2, 2)))
    assert nis[0, 0] == np.inf and logdet[0, 0] == np.inf
    assert associate_nearest(nis, logdet).tolist() == [NEW]


def test_bailey_gates_accept_drop_and_augment():
    nis = np.array([[1.0, 3.0], [10.0, 30.0], [40.0, 26.0], [3.0, 3.5]])
    logdet = np.array([[5.0, 0.0], [0.0, 0.0], [0.0, 0.0], [0.0, 0.0]])
    out = associate_nearest(nis, logdet, gate_reject=4.0, gate_augment=25.0)
    # row 0: both inside the gate; the normalised distance NIS + log det picks landmark 1
    # row 1: nearest 10 is between the gates -> dropped; row 2: all above 25 -> new
    assert out.tolist() == [1, DROP, NEW, 0]


def test_empty_map_makes_every_detection_new():
    assert associate_nearest(np.zeros((3, 0)), np.zeros((3, 0))).tolist() == [NEW] * 3


def test_known_ids_map_to_indices_or_new():
    assert associate_known([4, 7, 9], {4: 0, 9: 2}).tolist() == [0, NEW, 2]


def test_repeated_ids_small_epochs_agree_with_the_numpy_path():
    from lmkf_gym.lmkf import association as A
    rng = np.random.default_rng(0)
    for _ in range(500):
        ids = rng.integers(-1, 8, rng.integers(0, 2 * A._SMALL_EPOCH + 5))
        small = A.repeated_ids(ids)
        first = {}
        expect = np.array([i >= 0 and first.setdefault(i, k) != k for k, i in enumerate(ids.tolist())], dtype=bool)
        assert small.dtype == bool and np.array_equal(small, expect), ids
