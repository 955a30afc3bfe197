"""The paper's tabular experiments: Figure 1's marginals, Figure 3's rate, the overestimation
experiment, and ``ebo-bench tabular`` end to end."""

from __future__ import annotations

import argparse

import numpy as np
import pandas as pd
import pytest

from ebo_bench.cli import COMMANDS
from ebo_bench.tabular import command
from ebo_bench.tabular.experiments import Figure1Setting, appendix_b1_setting, contraction_curve, figure1_data
from ebo_bench.tabular.mdp import APPENDIX_B1_GAMMA, TabularMDP
from ebo_bench.tabular.overestimation import OverestimationConfig, run_chains, run_overestimation, value_gap


def test_figure3_successive_w2_ratios_converge_to_gamma():
    B, P, noise_cov = appendix_b1_setting()
    curve = contraction_curve(B, P, noise_cov, APPENDIX_B1_GAMMA, iterations=60)
    w2 = curve["w2_to_fixed_point"]
    ratios = w2[1:] / w2[:-1]
    np.testing.assert_allclose(ratios[10:], APPENDIX_B1_GAMMA, rtol=0.01)
    np.testing.assert_allclose(curve["gamma_pow"], 0.9 ** np.arange(61), rtol=1e-12)
    assert np.all(np.diff(w2) < 0)


def moments(q: np.ndarray, density: np.ndarray) -> tuple[float, float, float]:
    mass = np.trapezoid(density, q)
    mean = np.trapezoid(q * density, q) / mass
    return mass, mean, np.trapezoid((q - mean) ** 2 * density, q) / mass


def test_figure1_marginal_is_the_pushforward_plus_noise():
    # p_main = Law(r + gamma Q' + eps): mean r + gamma E Q', variance gamma^2 Var Q' + sigma^2.
    s = Figure1Setting()
    q = np.linspace(-15, 25, 8001)
    data = figure1_data(s, q, np.random.default_rng(0))
    _, target_mean, target_var = moments(q, data["idealised"]["target"])
    mass, main_mean, main_var = moments(q, data["idealised"]["main"])
    assert mass == pytest.approx(1.0, abs=1e-6)
    assert main_mean == pytest.approx(s.r + s.gamma * target_mean, rel=1e-6)
    assert main_var == pytest.approx(s.gamma**2 * target_var + s.sigma**2, rel=1e-6)

    ensemble = data["ensemble"]
    mass, mean, var = moments(q, ensemble["main_mixture"])
    atoms = ensemble["target_atoms"]
    assert mean == pytest.approx(s.r + s.gamma * atoms.mean(), rel=1e-6)
    assert var == pytest.approx(s.gamma**2 * atoms.var() + s.sigma**2, rel=1e-6)

    laplace = data["laplace"]
    _, exact_mean, exact_var = moments(q, laplace["main_exact"])
    assert exact_mean == pytest.approx(s.r + s.gamma * target_mean, rel=1e-6)  # moment-matched target
    assert exact_var == pytest.approx(s.gamma**2 * target_var + s.sigma**2, rel=1e-6)
    _, approx_mean, approx_var = moments(q, laplace["main_laplace"])
    assert approx_mean == pytest.approx(s.r + s.gamma * laplace["one_sample"][0], rel=1e-6)
    assert approx_var == pytest.approx(s.sigma**2, rel=1e-6)  # one sample: the target's width is lost


SMALL = OverestimationConfig(noise_levels=(0.0, 0.5, 1.0), num_mdps=2, chains=100, iterations=80)


def test_overestimation_ebo_overestimates_linearly_and_double_sample_does_not():
    result = run_overestimation(SMALL, seed=0)
    ebo, double = result["ebo"].mean(axis=1), result["double_sample_ebo"].mean(axis=1)
    # No noise: every chain is at Q*, the policy is greedy, the imagined value is V*: no gap.
    assert abs(ebo[0]) < 1e-3 and abs(double[0]) < 1e-3
    # Jensen (E max >= max E), growing with sigma_eps, roughly linearly.
    assert ebo[1] > 0.5 and ebo[2] / ebo[1] == pytest.approx(2.0, rel=0.15)
    # The double-sample EBO evaluates with an independent selection: a far smaller gap.
    assert np.all(np.abs(double[1:]) < 0.05 * ebo[1:])


def test_overestimation_gap_is_exactly_linear_without_rewards():
    # With R = 0, B* is positively homogeneous, so with shared draws Q_sigma = sigma Q_1 pathwise
    # and the true value of any policy is 0: the gap is exactly proportional to sigma_eps.
    rng = np.random.default_rng(1)
    mdp = TabularMDP(R=np.zeros((6, 3)), T=rng.dirichlet(np.ones(6), size=(6, 3)), gamma=0.9)
    Q = run_chains(mdp, np.array([0.5, 1.0, 2.0]), chains=50, iterations=40, rng=rng, sampler="ebo")
    gaps = np.array([value_gap(mdp, Q[i]) for i in range(3)])
    assert gaps[0] > 0
    np.testing.assert_allclose(gaps, gaps[0] * np.array([1.0, 2.0, 4.0]), rtol=1e-9)


def test_bad_overestimation_settings_are_rejected():
    with pytest.raises(ValueError, match="chains must be >= 1"):
        OverestimationConfig(chains=0)
    with pytest.raises(ValueError, match="sigma_eps"):
        OverestimationConfig(noise_levels=(-1.0, 1.0))


def test_unknown_sampler_is_rejected():
    mdp = TabularMDP(R=np.zeros((1, 1)), T=np.ones((1, 1, 1)), gamma=0.5)
    with pytest.raises(ValueError, match="sampler must be one of"):
        run_chains(mdp, np.array([1.0]), 2, 2, np.random.default_rng(0), "triple")


def test_command_writes_every_figure_and_csv(tmp_path, capsys):
    assert COMMANDS["tabular"][0] == "ebo_bench.tabular.command"
    # The subcommand's own parser: building the full CLI would import every other subcommand.
    parser = argparse.ArgumentParser()
    command.add_arguments(parser)
    args = parser.parse_args(["--out", str(tmp_path), "--mdps", "1", "--chains", "20", "--iterations", "30"])
    assert command.run(args) == 0
    for name in ("figure1", "figure2", "contraction", "overestimation"):
        assert (tmp_path / f"{name}.png").stat().st_size > 10_000
        assert (tmp_path / f"{name}.csv").stat().st_size > 0
    contraction = pd.read_csv(tmp_path / "contraction.csv")
    assert list(contraction.columns) == ["iteration", "w2_to_fixed_point", "gamma_pow"]
    ratios = contraction["w2_to_fixed_point"].to_numpy()[1:] / contraction["w2_to_fixed_point"].to_numpy()[:-1]
    assert ratios[-1] == pytest.approx(0.9, rel=0.01)
    figure2 = pd.read_csv(tmp_path / "figure2.csv")
    # Q^pi of appendix B.1 by hand: V^pi = pi . R / (1 - gamma), Q^pi = R + gamma V^pi.
    V = (0.4352794 * 0.05192758 - 0.5647206 * 0.7084503) / 0.1
    assert figure2["q_pi_a0"].iloc[0] == pytest.approx(0.05192758 + 0.9 * V)
    assert figure2["mean_a0"].iloc[-1] == pytest.approx(0.05192758 + 0.9 * V, abs=0.05)
    assert "value gap EBO" in capsys.readouterr().out
