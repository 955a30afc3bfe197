"""Figures 1-3 and the overestimation experiment, each written as PNG + CSV.

Figures are drawn on ``matplotlib.figure.Figure`` objects (Agg canvas, no pyplot state), styled
by seaborn.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import seaborn as sns
from matplotlib.figure import Figure
from scipy.stats import multivariate_normal

from ebo_bench.tabular.experiments import (
    Figure1Setting,
    appendix_b1_setting,
    contraction_curve,
    figure1_data,
    iterate_gaussian_ebo,
    particle_path,
)
from ebo_bench.tabular.mdp import APPENDIX_B1_GAMMA
from ebo_bench.tabular.overestimation import SAMPLERS, OverestimationConfig, run_overestimation

TARGET_COLOUR, MAIN_COLOUR = "tab:red", "tab:blue"
FIGURE2_ITERATIONS = (0, 1, 2, 3, 5, 10, 20, 50)
FIGURE3_ITERATIONS = 60
DPI = 150


def new_figure(width: float, height: float) -> Figure:
    sns.set_theme(style="whitegrid", context="paper")
    return Figure(figsize=(width, height), layout="constrained")


def draw_atoms(ax, atoms: np.ndarray, weights: np.ndarray, colour: str, label: str) -> None:
    ax.vlines(atoms, 0, weights, color=colour, linewidth=2, label=label)
    ax.plot(atoms, weights, "o", color=colour, markersize=4)


def write_figure1(out: Path, rng: np.random.Generator) -> list[Path]:
    """Figure 1: idealised marginal p_main, its ensemble (BootDQN) and Laplace (EVE) approximations."""
    setting = Figure1Setting()
    q = np.linspace(-3.0, 7.0, 501)
    data = figure1_data(setting, q, rng)
    ideal, ensemble, laplace = data["idealised"], data["ensemble"], data["laplace"]

    fig = new_figure(11, 7.5)
    axes = fig.subplots(3, 3, sharex=True)
    # Column 1: p_target; column 2: p_main = int p(q | D, q') dp_target(q'); column 3: the new
    # distribution in the model class (blue) against the target it was computed from (red).
    axes[0, 0].plot(q, ideal["target"], color=TARGET_COLOUR)
    axes[0, 1].plot(q, ideal["main"], color=MAIN_COLOUR)
    axes[0, 2].plot(q, ideal["target"], color=TARGET_COLOUR, label="p_target")
    axes[0, 2].plot(q, ideal["main"], color=MAIN_COLOUR, label="p_main")

    draw_atoms(axes[1, 0], ensemble["target_atoms"], ensemble["atom_weights"], TARGET_COLOUR, "target members")
    axes[1, 1].plot(q, ensemble["main_mixture"], color=MAIN_COLOUR, label="mixture")
    modes_ax = axes[1, 1].twinx()  # the mixture components' modes, on their own 0..1 scale
    modes_ax.grid(False)
    modes_ax.set_yticks([])
    modes_ax.vlines(ensemble["main_atoms"], 0, 1, color="0.5", linewidth=0.8, linestyles=":")
    draw_atoms(axes[1, 2], ensemble["target_atoms"], ensemble["atom_weights"], TARGET_COLOUR, "p_target")
    draw_atoms(axes[1, 2], ensemble["main_atoms"], ensemble["atom_weights"], MAIN_COLOUR, "p_main (modes)")

    axes[2, 0].plot(q, laplace["target"], color=TARGET_COLOUR)
    axes[2, 0].axvline(laplace["one_sample"][0], color="0.3", linestyle=":", label="one sample q'")
    axes[2, 1].plot(q, laplace["main_exact"], color=MAIN_COLOUR, linestyle="--", label="exact marginal")
    axes[2, 1].plot(q, laplace["main_laplace"], color=MAIN_COLOUR, label="one-sample Laplace")
    axes[2, 2].plot(q, laplace["target"], color=TARGET_COLOUR, label="p_target")
    axes[2, 2].plot(q, laplace["main_laplace"], color=MAIN_COLOUR, label="p_main")

    for row, name in enumerate(("idealised model class", "ensemble (BootDQN)", "Laplace (EVE)")):
        axes[row, 0].set_ylabel(name)
    for col, title in enumerate(("p_target(q')", "p_main(q | D) = ∫ p(q | D, q') dp_target(q')", "target vs new")):
        axes[0, col].set_title(title)
    for ax in (axes[0, 2], axes[1, 1], axes[1, 2], axes[2, 0], axes[2, 1], axes[2, 2]):
        ax.legend(fontsize=7, loc="upper left")
    for ax in axes[2]:
        ax.set_xlabel("Q(s, a)")
    fig.suptitle(f"Figure 1: one state-action, B q' = {setting.r} + {setting.gamma} q', sigma = {setting.sigma}")

    png, csv = out / "figure1.png", out / "figure1.csv"
    fig.savefig(png, dpi=DPI)
    curves = [
        ("idealised", "target", "density", q, ideal["target"]),
        ("idealised", "main", "density", q, ideal["main"]),
        ("ensemble", "target", "atom", ensemble["target_atoms"], ensemble["atom_weights"]),
        ("ensemble", "main_mixture", "density", q, ensemble["main_mixture"]),
        ("ensemble", "main", "atom", ensemble["main_atoms"], ensemble["atom_weights"]),
        ("laplace", "target", "density", q, laplace["target"]),
        ("laplace", "one_sample", "atom", laplace["one_sample"], np.ones(1)),
        ("laplace", "main_exact", "density", q, laplace["main_exact"]),
        ("laplace", "main", "density", q, laplace["main_laplace"]),
    ]
    # Long format: one row per grid point (value = density) or per atom (value = its weight).
    records = [(*key, x, y) for *key, xs, ys in curves for x, y in zip(xs, ys, strict=True)]
    pd.DataFrame(records, columns=["model", "distribution", "kind", "q", "value"]).to_csv(csv, index=False)
    return [png, csv]


def write_figure2(out: Path, rng: np.random.Generator, particles: int = 1000) -> list[Path]:
    """Figure 2: the EBO iterated from N(0, diag(2, 2)) on the appendix B.1 MDP, Q^pi in red."""
    B, P, noise_cov = appendix_b1_setting()
    last = max(FIGURE2_ITERATIONS)
    path = iterate_gaussian_ebo(P, B, noise_cov, last)
    samples = particle_path(B, P, noise_cov, last, particles, rng)
    q_pi = B.fixed_point()

    grid = np.linspace(-7.5, 4.5, 120)
    X, Y = np.meshgrid(grid, grid)
    points = np.stack([X, Y], axis=-1)
    fig = new_figure(12, 6)
    axes = fig.subplots(2, 4, sharex=True, sharey=True)
    for ax, n in zip(axes.ravel(), FIGURE2_ITERATIONS, strict=True):
        density = multivariate_normal(path[n].mean, path[n].cov).pdf(points)
        ax.contourf(X, Y, density, levels=12, cmap="Blues")
        ax.scatter(*samples[n].values[:200].T, s=2, color="0.2", alpha=0.4)
        ax.plot(*q_pi, "o", color=TARGET_COLOUR, markersize=5)
        ax.set_title(f"iteration {n}")
        ax.set_aspect("equal")
    for ax in axes[1]:
        ax.set_xlabel("Q(s, a_0)")
    for ax in axes[:, 0]:
        ax.set_ylabel("Q(s, a_1)")
    fig.suptitle("Figure 2: EBO iterates (exact Gaussian, contours; particle EBO, dots); Q^pi in red")

    png, csv = out / "figure2.png", out / "figure2.csv"
    fig.savefig(png, dpi=DPI)
    rows = []
    for n, (G, S) in enumerate(zip(path, samples, strict=True)):
        m, c = S.mean(), S.cov()
        rows.append(
            {"iteration": n, "mean_a0": G.mean[0], "mean_a1": G.mean[1],
             "cov_a0a0": G.cov[0, 0], "cov_a0a1": G.cov[0, 1], "cov_a1a1": G.cov[1, 1],
             "particle_mean_a0": m[0], "particle_mean_a1": m[1],
             "particle_cov_a0a0": c[0, 0], "particle_cov_a0a1": c[0, 1], "particle_cov_a1a1": c[1, 1],
             "q_pi_a0": q_pi[0], "q_pi_a1": q_pi[1]}
        )  # fmt: skip
    pd.DataFrame(rows).to_csv(csv, index=False)
    return [png, csv]


def write_figure3(out: Path, iterations: int = FIGURE3_ITERATIONS) -> tuple[list[Path], dict[str, np.ndarray]]:
    """Figure 3: W2 to the fixed point per iteration against gamma^n (``contraction.csv``)."""
    B, P, noise_cov = appendix_b1_setting()
    curve = contraction_curve(B, P, noise_cov, APPENDIX_B1_GAMMA, iterations)
    fig = new_figure(5, 3.2)
    ax = fig.subplots()
    ax.semilogy(curve["iteration"], curve["w2_to_fixed_point"], color=MAIN_COLOUR, label="W2(B^n P_0, P_B)")
    ax.semilogy(
        curve["iteration"],
        curve["w2_to_fixed_point"][0] * curve["gamma_pow"],
        "k--",
        label=f"W2(P_0, P_B) γ^n, γ = {APPENDIX_B1_GAMMA}",
    )
    ax.set_xlabel("iteration n")
    ax.set_ylabel("Wasserstein-2 distance")
    ax.set_title("Figure 3: the EBO contracts at rate γ")
    ax.legend()
    png, csv = out / "contraction.png", out / "contraction.csv"
    fig.savefig(png, dpi=DPI)
    pd.DataFrame(curve).to_csv(csv, index=False)
    return [png, csv], curve


def write_overestimation(
    out: Path, config: OverestimationConfig, seed: int | np.random.Generator
) -> tuple[list[Path], pd.DataFrame]:
    """The appendix experiment: value gap of Thompson sampling vs sigma_eps, EBO and double-sample EBO."""
    result = run_overestimation(config, seed)
    levels = result["noise_levels"]
    long = pd.DataFrame(
        [
            {"sampler": name, "sigma_eps": levels[i], "mdp": m, "value_gap": result[name][i, m]}
            for name in SAMPLERS
            for i in range(len(levels))
            for m in range(config.num_mdps)
        ]
    )
    summary = (
        long.groupby(["sampler", "sigma_eps"])["value_gap"]
        .agg(mean="mean", sem=lambda x: x.std(ddof=1) / np.sqrt(len(x)) if len(x) > 1 else np.nan)
        .reset_index()
    )
    fig = new_figure(5, 3.2)
    ax = fig.subplots()
    labels = {"ebo": "EBO (max)", "double_sample_ebo": "double-sample EBO"}
    for name, marker in zip(SAMPLERS, ("x", "o"), strict=True):
        rows = summary[summary["sampler"] == name]
        ax.errorbar(rows["sigma_eps"], rows["mean"], yerr=rows["sem"], marker=marker, label=labels[name], capsize=2)
    ax.axhline(0.0, color="0.5", linewidth=0.8)
    ax.set_xlabel("σ_ε")
    ax.set_ylabel("value gap  V_ts (imagined) − V_true")
    ax.set_title(
        f"{config.num_states} states, {config.num_actions} actions, γ = {config.gamma}, R ~ N(0, {config.reward_std}²)",
        fontsize=8,
    )
    ax.legend()
    png, csv, summary_csv = out / "overestimation.png", out / "overestimation.csv", out / "overestimation_summary.csv"
    fig.savefig(png, dpi=DPI)
    long.to_csv(csv, index=False)
    summary.to_csv(summary_csv, index=False)
    return [png, csv, summary_csv], summary
