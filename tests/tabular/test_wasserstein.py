"""Wasserstein distances against closed forms that do not go through the code under test."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg
import scipy.stats

from ebo_bench.tabular.distributions import GaussianQ, ParticleQ
from ebo_bench.tabular.wasserstein import w2_gaussian, wasserstein_particles
from tests.tabular.helpers import random_covariance


@pytest.mark.parametrize("p", [1.0, 2.0, 3.0])
@pytest.mark.parametrize("norm", ["euclidean", "sup"])
def test_one_dimensional_particles_match_sorted_coupling(p, norm):
    # On the line the monotone (sorted) coupling is optimal, for either ground norm.
    rng = np.random.default_rng(0)
    x, y = rng.standard_normal((40, 1)), 2 + 3 * rng.standard_normal((40, 1))
    expected = np.mean(np.abs(np.sort(x[:, 0]) - np.sort(y[:, 0])) ** p) ** (1 / p)
    assert wasserstein_particles(x, y, p=p, norm=norm) == pytest.approx(expected, rel=1e-12)


def test_w1_matches_scipy_on_the_line():
    rng = np.random.default_rng(1)
    x, y = rng.exponential(size=(30, 1)), rng.standard_normal((30, 1))
    assert wasserstein_particles(x, y, p=1) == pytest.approx(scipy.stats.wasserstein_distance(x[:, 0], y[:, 0]))


@pytest.mark.parametrize("norm, expected", [("euclidean", 5.0), ("sup", 4.0)])
def test_translation_moves_every_particle_by_the_shift(norm, expected):
    x = np.random.default_rng(2).standard_normal((25, 3))
    shift = np.array([0.0, 3.0, -4.0])
    assert wasserstein_particles(x, x + shift, p=2, norm=norm) == pytest.approx(expected, rel=1e-12)
    # A permutation of the same particles is the same distribution.
    assert wasserstein_particles(x, x[::-1], norm=norm) == pytest.approx(0.0, abs=1e-12)


def test_w2_gaussian_one_dimensional_closed_form():
    P, Q = GaussianQ(np.array([1.0]), np.array([[4.0]])), GaussianQ(np.array([-2.0]), np.array([[0.25]]))
    assert w2_gaussian(P, Q) == pytest.approx(np.sqrt(3.0**2 + (2.0 - 0.5) ** 2))


def test_w2_gaussian_matches_sqrtm_formula_and_is_symmetric():
    rng = np.random.default_rng(3)
    for _ in range(5):
        S1, S2 = random_covariance(rng, 4), random_covariance(rng, 4)
        m1, m2 = rng.standard_normal(4), rng.standard_normal(4)
        root = scipy.linalg.sqrtm(S2)
        bures = np.trace(S1 + S2 - 2 * scipy.linalg.sqrtm(root @ S1 @ root)).real
        expected = np.sqrt(np.sum((m1 - m2) ** 2) + bures)
        P, Q = GaussianQ(m1, S1), GaussianQ(m2, S2)
        assert w2_gaussian(P, Q) == pytest.approx(expected, rel=1e-8)
        assert w2_gaussian(Q, P) == pytest.approx(expected, rel=1e-8)
        assert w2_gaussian(P, P) == pytest.approx(0.0, abs=1e-6)


def test_particle_w2_approaches_gaussian_w2():
    # Independent check of both: the empirical W2 between large samples tends to the closed form.
    rng = np.random.default_rng(4)
    P = GaussianQ(np.zeros(2), np.array([[1.0, 0.3], [0.3, 0.5]]))
    Q = GaussianQ(np.array([2.0, -1.0]), np.array([[0.4, 0.0], [0.0, 2.0]]))
    empirical = wasserstein_particles(P.sample(rng, 300), Q.sample(rng, 300))
    assert empirical == pytest.approx(w2_gaussian(P, Q), rel=0.08)  # spread over seeds: ~4%


def test_bad_particle_sets_are_rejected():
    x = np.zeros((4, 2))
    with pytest.raises(ValueError, match="same shape"):
        wasserstein_particles(x, np.zeros((5, 2)))
    with pytest.raises(ValueError, match="unequal weights"):
        wasserstein_particles(ParticleQ(x, np.array([0.1, 0.2, 0.3, 0.4])), x)
    with pytest.raises(ValueError, match="norm must be"):
        wasserstein_particles(x, x, norm="l1")
    with pytest.raises(ValueError, match="p must be >= 1"):
        wasserstein_particles(x, x, p=0.5)
    with pytest.raises(ValueError, match="different spaces"):
        w2_gaussian(GaussianQ(np.zeros(1), np.eye(1)), GaussianQ(np.zeros(2), np.eye(2)))
