"""``ebo-bench tabular``: regenerate the paper's tabular EBO figures (1-3) and the appendix
overestimation experiment, as PNG + CSV."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from ebo_bench.tabular.blas import blas_threads
from ebo_bench.tabular.overestimation import OverestimationConfig


def _count(text: str) -> int:
    if not text.strip().isdigit() or int(text) < 1:
        raise argparse.ArgumentTypeError(f"{text!r} is not a positive integer")
    return int(text)


def _seed(text: str) -> int:
    if not text.strip().isdigit():
        raise argparse.ArgumentTypeError(f"{text!r} is not a non-negative integer seed")
    return int(text)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    default = OverestimationConfig()
    parser.add_argument(
        "--out", type=Path, default=Path("results/tabular"), help="output folder (default: %(default)s)"
    )
    parser.add_argument("--seed", type=_seed, default=0, help="seed of every random draw (default: %(default)s)")
    parser.add_argument(
        "--mdps", type=_count, default=default.num_mdps, help="overestimation: random MDPs (default: %(default)s)"
    )
    parser.add_argument(
        "--chains",
        type=_count,
        default=default.chains,
        help="overestimation: chains per MDP and noise level (default: %(default)s)",
    )
    parser.add_argument(
        "--iterations",
        type=_count,
        default=default.iterations,
        help="overestimation: EBO iterations per chain (default: %(default)s)",
    )
    parser.add_argument(
        "--blas-threads", type=_count, default=1,
        help="BLAS threads: the products are small, and on a busy 2-core machine 2 threads ran 5x slower than 1 "
        "(default: %(default)s)",
    )  # fmt: skip


def run(args: argparse.Namespace) -> int:
    import sys

    if args.out.exists() and not args.out.is_dir():
        print(f"ebo-bench tabular: --out {args.out} is a file; give a folder (it is created if missing)",
              file=sys.stderr)
        return 2
    with blas_threads(args.blas_threads):
        return regenerate(args)


def regenerate(args: argparse.Namespace) -> int:
    # Imported here: matplotlib/seaborn take seconds, and every subcommand module is imported
    # whenever the CLI parser is built.
    from ebo_bench.tabular.figures import write_figure1, write_figure2, write_figure3, write_overestimation

    start = time.perf_counter()
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    # One independent stream per experiment, so that changing one leaves the others' draws alone.
    figure1_rng, figure2_rng, overestimation_rng = map(
        np.random.default_rng, np.random.SeedSequence(args.seed).spawn(3)
    )

    def done(step: str, paths: list[Path]) -> None:
        print(f"[{time.perf_counter() - start:5.1f}s] {step}: {', '.join(str(p) for p in paths)}", flush=True)

    done("Figure 1 (idealised, ensemble and Laplace marginals)", write_figure1(out, figure1_rng))
    done("Figure 2 (EBO iterates on the appendix B.1 MDP)", write_figure2(out, figure2_rng))
    paths, curve = write_figure3(out)
    ratios = curve["w2_to_fixed_point"][1:] / curve["w2_to_fixed_point"][:-1]
    done(f"Figure 3 (W2 to the fixed point; last ratio {ratios[-1]:.4f}, gamma {curve['gamma_pow'][1]:.4f})", paths)

    config = OverestimationConfig(num_mdps=args.mdps, chains=args.chains, iterations=args.iterations)
    print(
        f"overestimation: {config.num_mdps} MDPs x {len(config.noise_levels)} noise levels x {config.chains} chains"
        f" x {config.iterations} iterations; |S| = {config.num_states}, |A| = {config.num_actions},"
        f" gamma = {config.gamma}, T ~ Dirichlet({config.concentration}), R ~ N(0, {config.reward_std}^2)",
        flush=True,
    )
    paths, summary = write_overestimation(out, config, overestimation_rng)
    table = summary.pivot(index="sigma_eps", columns="sampler", values="mean")
    for sigma, row in table.iterrows():
        ebo, double = row["ebo"], row["double_sample_ebo"]
        print(f"  sigma_eps {sigma:4.2f}: value gap EBO {ebo:+8.3f}   double-sample EBO {double:+8.3f}")
    done("overestimation", paths)
    return 0
