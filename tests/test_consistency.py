"""The evaluation consistency check's two chi-square tests on drawn offsets: at most 0.1 % false
alarms when the covariance is honest, and the test along the calibration's directions finds an
error of the calibration that the test of all offsets misses (the shots' own errors spread over
all their dof). Seeded; the rendered cells are in test_honest_sigma_rendered.py."""
from __future__ import annotations

import numpy as np

from chaincal.consistency import QUANTILE, chi2_tests


def _cell(rng, shots=10):
    """A (3M, 6) offsets per calibration error, P (3M, 3M): calibration covariance C plus each
    shot's own errors, 5 times larger (the shots' floor tilt at 2-4 m); rank 2 per shot."""
    A, blocks = [], []
    for _ in range(shots):
        u = rng.normal(size=3)
        Pi = np.eye(3) - np.outer(u, u) / (u @ u)  # offsets perpendicular to the line of sight
        J = np.hstack([rng.normal(0, 40.0, (3, 3)), np.eye(3)])  # mm/deg (2-4 m lever), mm/mm
        A.append(Pi @ J)
        blocks.append(Pi @ np.diag(rng.uniform(4, 9, 3)) @ Pi)
    A = np.vstack(A)
    W = np.zeros((3 * shots, 3 * shots))
    for k, b in enumerate(blocks):
        W[3 * k:3 * k + 3, 3 * k:3 * k + 3] = b
    L = rng.normal(size=(6, 6)) * np.r_[0.02, 0.02, 0.02, 1.0, 1.0, 1.0][:, None]
    C = L @ L.T + np.diag([1e-4] * 3 + [0.1] * 3)  # deg^2, mm^2
    return A, C, W


def _draw(rng, P, n):
    w, V = np.linalg.eigh(P)
    return (V * np.sqrt(np.maximum(w, 0))) @ rng.normal(size=(len(w), n))


def test_honest_covariance_rarely_fires():
    rng = np.random.default_rng(11)
    fired, n = 0, 0
    for _ in range(10):
        A, C, W = _cell(rng)
        P = A @ C @ A.T + W
        D = _draw(rng, P, 400)
        for d in D.T:
            (c, dof, lim), (cc, dofc, limc) = chi2_tests(d, P, A)
            assert dof == 20 and dofc == 6
            fired += c > lim or cc > limc
            n += 1
    print(f"\nfalse alarms {fired} of {n}")
    assert fired / n <= 3 * (1 - QUANTILE)  # 0.1 % expected; 0.3 % allowed for 4000 draws


def test_calibration_error_is_found_along_its_directions():
    rng = np.random.default_rng(12)
    found_all = found_cal = 0
    runs = 200
    for _ in range(runs):
        A, C, W = _cell(rng)
        C_claimed = C / 25  # the bundle claims 5 times less than it has (plates "measured exactly")
        P = A @ C_claimed @ A.T + W
        delta = np.linalg.cholesky(C) @ rng.normal(size=6)  # the true calibration error
        d = A @ delta + _draw(rng, W, 1)[:, 0]
        (c, _, lim), (cc, _, limc) = chi2_tests(d, P, A)
        found_all += c > lim
        found_cal += cc > limc
    print(f"\nfound by all offsets {found_all}, along the calibration's directions {found_cal} of {runs}")
    assert found_cal >= found_all + runs // 10
