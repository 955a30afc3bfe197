"""The README's speed tables and the cost-curve figure, from a pytest-benchmark JSON file.

    python -m pytest tests/benchmarks --benchmark-only --benchmark-json=results/benchmarks.json
    python tools/benchmark_tables.py results/benchmarks.json                   # print the tables
    python tools/benchmark_tables.py results/benchmarks.json --readme README.md \
        --figure docs/figures/cost_curves.png                                  # write them

With ``--readme``, each table replaces the text between ``<!-- benchmark-table: NAME -->`` and
``<!-- /benchmark-table -->`` (NAME: ``env-speed``, ``env-cost``, ``training-throughput``,
``training-runs``); a table whose benchmarks are not in the file leaves its block as it is.

Rates: a benchmark's ``extra_info["env_steps_per_call"]`` (env steps of one timed call, over all
envs or seeds) over its median call time; a full training run reports its own rate, which times
only its updates.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from collections.abc import Callable
from pathlib import Path

ENV_BATCHES = (1, 64, 1024)
MARKER = re.compile(r"(<!-- benchmark-table: (?P<name>[\w-]+) -->\n)(?P<body>.*?)(<!-- /benchmark-table -->)", re.S)


def load(path: Path) -> dict:
    data = json.loads(Path(path).read_text())
    if "benchmarks" not in data:
        raise ValueError(f"{path}: not a pytest-benchmark JSON file (no 'benchmarks' key)")
    return data


def rate(benchmark: dict) -> float:
    """Env-steps/s of one benchmark."""
    info = benchmark["extra_info"]
    if info.get("kind") == "training_run":
        return float(info["env_steps_per_s"])
    if "env_steps_per_call" not in info:
        raise ValueError(f"{benchmark['fullname']}: no extra_info['env_steps_per_call'] to make a rate of")
    return info["env_steps_per_call"] / benchmark["stats"]["median"]


def of_kind(data: dict, kind: str) -> list[dict]:
    return [b for b in data["benchmarks"] if b["extra_info"].get("kind") == kind]


def millions(value: float) -> str:
    return f"{value / 1e6:.3f}" if value < 1e6 else f"{value / 1e6:.2f}"


def thousands(value: float) -> str:
    return f"{value / 1e3:.1f}k"


def provenance(data: dict) -> str:
    machine = data.get("machine_info", {})
    cpu = machine.get("cpu", {})
    where = f"{cpu.get('brand_raw', machine.get('processor') or 'unknown CPU')}, {cpu.get('count', '?')} cores"
    commit = data.get("commit_info", {})
    revision = (commit.get("id") or "?")[:10] + (" (dirty)" if commit.get("dirty") else "")
    load_average = data.get("ebo_bench", {}).get("load_average_at_end")
    load = f", load average {load_average[0]:.1f} at the end" if load_average else ""
    return f"pytest-benchmark, {data.get('datetime', '?')[:16]} UTC, {where}{load}, revision {revision}"


# --------------------------------------------------------------------------------------
# Tables (Markdown).


def env_speed_table(data: dict) -> str | None:
    """Every port at batch 1, 64, 1024 (M env-steps/s), Gymnax at 1024 and the ratio."""
    rows: dict[str, dict[int, dict]] = {}
    for b in of_kind(data, "env_step"):
        info = b["extra_info"]
        if info["num_envs"] in ENV_BATCHES:
            rows.setdefault(info["task"], {})[info["num_envs"]] = b
    if not rows:
        return None
    lines = ["| task | port @1 | port @64 | port @1024 | Gymnax @1024 | port / Gymnax @1024 |",
             "| --- | ---: | ---: | ---: | ---: | ---: |"]
    for task, by_batch in rows.items():
        cells = [millions(rate(by_batch[n])) if n in by_batch else "" for n in ENV_BATCHES]
        reference = by_batch.get(1024, {}).get("extra_info", {}).get("gymnax_env_steps_per_s")
        if reference:
            cells += [millions(reference), f"{rate(by_batch[1024]) / reference:.1f}x"]
        else:
            cells += ["n/a", "n/a"]
        lines.append(f"| {task} | " + " | ".join(cells) + " |")
    text = "Millions of env-steps/s, same-step autoreset, uniform random actions.\n\n" + "\n".join(lines)
    gymnasium = of_kind(data, "gymnasium_cartpole")
    port64 = rows.get("CartPole-v1", {}).get(64)
    if gymnasium and port64:
        ours, theirs = rate(port64), rate(gymnasium[0])
        text += (f"\n\nAt batch 64, CartPole-v1 runs {millions(ours)}M env-steps/s against Gymnasium's own "
                 f"`CartPoleVectorEnv` at {millions(theirs)}M ({ours / theirs:.2f}x).")
    return text + f"\n\n({provenance(data)})\n"


def env_cost_table(data: dict) -> str | None:
    """The cost-curve ports: microseconds per step call and M env-steps/s against batch size."""
    curves: dict[str, dict[int, dict]] = {}
    for b in of_kind(data, "env_step"):
        if b["extra_info"].get("curve"):
            curves.setdefault(b["extra_info"]["task"], {})[b["extra_info"]["num_envs"]] = b
    if not curves:
        return None
    batches = sorted({n for by_batch in curves.values() for n in by_batch})
    lines = ["| task | " + " | ".join(f"batch {n}" for n in batches) + " |",
             "| --- | " + " | ".join("---:" for _ in batches) + " |"]
    for task, by_batch in curves.items():
        cells = [f"{by_batch[n]['stats']['median'] * 1e6:,.0f} us, {millions(rate(by_batch[n]))}M"
                 if n in by_batch else "" for n in batches]
        lines.append(f"| {task} | " + " | ".join(cells) + " |")
    return ("Median time of one `step` of the whole batch, and millions of env-steps/s.\n\n" + "\n".join(lines)
            + f"\n\n({provenance(data)})\n")


def training_throughput_table(data: dict) -> str | None:
    """Env-steps/s over all seeds against the number of seeds, per agent (CartPole-v1)."""
    cells: dict[str, dict[int, float]] = {}
    for b in of_kind(data, "training"):
        info = b["extra_info"]
        cells.setdefault(f"{info['algo'].upper()} {info['env']}", {})[info["seeds"]] = rate(b)
    if not cells:
        return None
    seeds = sorted({s for row in cells.values() for s in row})
    lines = ["| agent | " + " | ".join(f"{s} seed{'s' if s > 1 else ''}" for s in seeds) + " |",
             "| --- | " + " | ".join("---:" for _ in seeds) + " |"]
    for name, row in cells.items():
        lines.append(f"| {name} | " + " | ".join(thousands(row[s]) if s in row else "" for s in seeds) + " |")
    return ("Env-steps/s over all seeds, one update (collect + learn) timed after an untimed one, the "
            "median over the timed ones; one torch thread.\n\n" + "\n".join(lines) + f"\n\n({provenance(data)})\n")


def training_runs_table(data: dict) -> str | None:
    """The full runs: env-steps/s and the paper metric, as the README's training table."""
    runs = of_kind(data, "training_run")
    if not runs:
        return None
    lines = ["| agent | task | seeds | updates | env-steps/s, all seeds | paper metric, final (mean over training) "
             "| update GFLOP/s, share of torch.bmm at its shapes |",
             "| --- | --- | ---: | ---: | ---: | --- | ---: |"]
    for b in runs:
        r = b["extra_info"]
        lines.append(f"| {r['algo'].upper()} | {r['env']} | {r['seeds']} | {r['updates']} | "
                     f"{thousands(rate(b))} | {r['final_metric']:.1f} ({r['mean_metric']:.1f}); worst seed "
                     f"{r['final_metric_min']:.1f} | "
                     f"{r['update_gflops_achieved']:.1f}, {r['fraction_of_bmm']:.0%} |")
    return "\n".join(lines) + f"\n\n({provenance(data)})\n"


TABLES: dict[str, Callable[[dict], str | None]] = {
    "env-speed": env_speed_table,
    "env-cost": env_cost_table,
    "training-throughput": training_throughput_table,
    "training-runs": training_runs_table,
}


def tables(data: dict) -> dict[str, str]:
    """Each table the file has benchmarks for, by name."""
    return {name: text for name, make in TABLES.items() if (text := make(data)) is not None}


def replace_blocks(readme: str, made: dict[str, str]) -> tuple[str, list[str]]:
    """``readme`` with each marked block whose table was made replaced; and the names replaced."""
    names = [m.group("name") for m in MARKER.finditer(readme)]
    unknown = sorted(set(names) - set(TABLES))
    if unknown:
        raise ValueError(f"README blocks {unknown} name no table; valid names are {sorted(TABLES)}")
    replaced = []

    def substitute(match: re.Match) -> str:
        name = match.group("name")
        if name not in made:
            return match.group(0)
        replaced.append(name)
        return match.group(1) + made[name] + match.group(4)

    return MARKER.sub(substitute, readme), replaced


# --------------------------------------------------------------------------------------
# The figure.


def cost_curves(data: dict) -> tuple[dict[str, list[tuple[int, float]]], dict[str, list[tuple[int, float]]]]:
    """(median seconds per step call against batch size, per curve port; median seconds per
    update against seeds, per agent), each sorted by the work."""
    env: dict[str, list[tuple[int, float]]] = {}
    for b in of_kind(data, "env_step"):
        if b["extra_info"].get("curve"):
            env.setdefault(b["extra_info"]["task"], []).append((b["extra_info"]["num_envs"], b["stats"]["median"]))
    training: dict[str, list[tuple[int, float]]] = {}
    for b in of_kind(data, "training"):
        info = b["extra_info"]
        training.setdefault(info["algo"].upper(), []).append((info["seeds"], b["stats"]["median"]))
    return ({k: sorted(v) for k, v in env.items()}, {k: sorted(v) for k, v in training.items()})


def write_figure(data: dict, path: Path) -> None:
    """Cost against work, log-log, each curve beside the dotted line of cost proportional to work
    from its smallest point: a curve below its line is amortising a fixed per-call cost."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    env, training = cost_curves(data)
    if not env or not training:
        raise ValueError("the figure needs both curves: env-step benchmarks with curve=True and training "
                         f"throughput benchmarks (found {len(env)} env curves, {len(training)} agents)")
    fig, (left, right) = plt.subplots(1, 2, figsize=(10, 4))
    panels = ((left, env, 1e3, "ms per step of the batch", "batch size (envs)", "env step: cost against batch size"),
              (right, training, 1.0, "s per update (collect + learn)", "seeds trained at once",
               "training: cost against seeds (CartPole-v1)"))
    for axes, curves, scale, ylabel, xlabel, title in panels:
        for name, points in curves.items():
            work, seconds = zip(*points, strict=True)
            line, = axes.plot(work, [t * scale for t in seconds], marker="o", label=name)
            axes.plot(work, [seconds[0] * scale * w / work[0] for w in work], ls=":", color=line.get_color())
        axes.set(xscale="log", yscale="log", xlabel=xlabel, ylabel=ylabel, title=title)
        axes.grid(True, which="both", alpha=0.3)
        axes.legend(title="dotted: proportional to work", fontsize=8, title_fontsize=8)
    fig.text(0.5, 0.01, provenance(data), ha="center", fontsize=7)
    fig.tight_layout(rect=(0, 0.04, 1, 1))
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("json", type=Path, help="pytest-benchmark JSON (--benchmark-json)")
    parser.add_argument("--readme", type=Path, default=None, help="replace the marked table blocks of this file")
    parser.add_argument("--figure", type=Path, default=None, help="write the cost-curve figure here (PNG)")
    args = parser.parse_args(argv)
    data = load(args.json)
    made = tables(data)
    if not made:
        print(f"{args.json}: no ebo-bench benchmarks found", file=sys.stderr)
        return 1
    if args.readme is None:
        for name, text in made.items():
            print(f"<!-- benchmark-table: {name} -->\n{text}<!-- /benchmark-table -->\n")
    else:
        text, replaced = replace_blocks(args.readme.read_text(), made)
        args.readme.write_text(text)
        missing = sorted(set(made) - set(replaced))
        print(f"{args.readme}: replaced {replaced or 'nothing'}"
              + (f"; no block for {missing}" if missing else ""))
    if args.figure is not None:
        write_figure(data, args.figure)
        print(f"wrote {args.figure}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
