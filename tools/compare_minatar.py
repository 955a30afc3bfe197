"""Random-policy episode returns of the MinAtar ports against the original ``minatar`` package.

Gymnax's MinAtar games are transcriptions of MinAtar's per-frame rules, so where the rules agree
a uniform-random policy over the minimal action set must give the same distribution of episode
returns and lengths in both (the random streams differ, so only distributions can match). Known
departures, by design (``../shared/specs/gymnax_envs.md`` section 2.2): Gymnax has no sticky
actions (MinAtar is run here with ``sticky_action_prob=0``), truncates Asterix, Breakout and
SpaceInvaders at 1000 steps (lifted here: ``max_steps_in_episode`` is raised so that episodes
end by the game's rules alone), ends Freeway by truncation at 2500 steps where MinAtar flags a
terminal after frame 2500, and has Asterix's spawn-slot quirk (a spawn can overwrite a live
entity when rows are nearly full, late in long episodes).

Each of ``--episodes`` envs plays exactly its first episode (stopping at a fixed count of
finished episodes would favour short ones). Two-sample Kolmogorov-Smirnov and Welch t tests
compare the distributions.

Needs the optional ``minatar`` package (``pip install minatar``)::

    python tools/compare_minatar.py --episodes 2000 --out docs/minatar_comparison.md
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
from scipy import stats

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from envs.core import TaskVectorEnv  # noqa: E402
from envs.registry import task_path  # noqa: E402

GAMES = {  # port id -> minatar module name
    "Asterix-MinAtar": "asterix",
    "Breakout-MinAtar": "breakout",
    "Freeway-MinAtar": "freeway",
    "SpaceInvaders-MinAtar": "space_invaders",
}
NO_LIMIT = 10**9


def port_episodes(game: str, episodes: int, seed: int, gymnax_compat: str) -> tuple[np.ndarray, np.ndarray]:
    """Return and length of the first episode of each of ``episodes`` envs of the port."""
    limit = 2500 if game == "Freeway-MinAtar" else NO_LIMIT  # Freeway's only end is its time limit
    env = TaskVectorEnv(task_path(game), num_envs=episodes, gymnax_compat=gymnax_compat,
                        max_steps_in_episode=limit)
    rng = np.random.default_rng(seed)
    env.reset(seed=seed)
    returns, lengths = np.zeros(episodes), np.zeros(episodes, np.int64)
    running = np.ones(episodes, bool)
    while running.any():
        _, reward, terminated, truncated, _ = env.step(rng.integers(env.single_action_space.n, size=episodes))
        returns += np.where(running, reward, 0.0)
        lengths += running
        running &= ~(terminated | truncated)
    return returns, lengths


def minatar_episodes(module: str, episodes: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    from minatar import Environment

    env = Environment(module, sticky_action_prob=0.0, difficulty_ramping=True)
    env.seed(seed)
    actions = np.asarray(env.minimal_action_set())
    rng = np.random.default_rng(seed)
    returns, lengths = np.zeros(episodes), np.zeros(episodes, np.int64)
    for e in range(episodes):
        env.reset()
        terminal = False
        while not terminal:
            reward, terminal = env.act(int(rng.choice(actions)))
            returns[e] += reward
            lengths[e] += 1
    return returns, lengths


def compare(a: np.ndarray, b: np.ndarray) -> dict:
    return {
        "port_mean": a.mean(), "port_sem": a.std(ddof=1) / np.sqrt(len(a)),
        "minatar_mean": b.mean(), "minatar_sem": b.std(ddof=1) / np.sqrt(len(b)),
        "ks_p": stats.ks_2samp(a, b).pvalue, "welch_p": stats.ttest_ind(a, b, equal_var=False).pvalue,
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=2000, help="episodes per game and side (default 2000)")
    parser.add_argument("--freeway-episodes", type=int, default=300,
                        help="Freeway episodes per side (2500 steps each; default 300)")
    parser.add_argument("--games", default=",".join(GAMES), help="comma-separated port ids")
    parser.add_argument("--gymnax-compat", choices=("1.0.1", "0.0.x"), default="1.0.1")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, help="also write the table as markdown here")
    args = parser.parse_args()
    games = [g.strip() for g in args.games.split(",") if g.strip()]
    unknown = sorted(set(games) - set(GAMES))
    if unknown:
        parser.error(f"unknown games {unknown}; valid games are {sorted(GAMES)}")
    if args.episodes < 2 or args.freeway_episodes < 2:
        parser.error("--episodes and --freeway-episodes must be at least 2")
    try:
        import minatar  # noqa: F401
    except ImportError:
        parser.error("needs the minatar package: pip install minatar")

    lines = [
        f"Random policy (uniform over the minimal action set), first episode of each env; port with "
        f"gymnax_compat={args.gymnax_compat!r} and no step limit (Freeway: 2500), MinAtar 1.0.15 with "
        f"sticky_action_prob=0 and ramping. Mean +- standard error; p-values of two-sample KS and Welch t tests.",
        "",
        "| game | quantity | episodes | port | minatar | KS p | Welch p |",
        "|---|---|---:|---:|---:|---:|---:|",
    ]
    for game in games:
        n = args.freeway_episodes if game == "Freeway-MinAtar" else args.episodes
        start = time.perf_counter()
        ours = port_episodes(game, n, args.seed, args.gymnax_compat)
        theirs = minatar_episodes(GAMES[game], n, args.seed)
        for name, a, b in (("return", ours[0], theirs[0]), ("length", ours[1], theirs[1])):
            r = compare(a, b)
            lines.append(f"| {game} | {name} | {n} | {r['port_mean']:.3f} +- {r['port_sem']:.3f} | "
                         f"{r['minatar_mean']:.3f} +- {r['minatar_sem']:.3f} | {r['ks_p']:.3g} | {r['welch_p']:.3g} |")
        print(f"{game}: {time.perf_counter() - start:.0f} s", file=sys.stderr)
    table = "\n".join(lines) + "\n"
    print(table)
    if args.out:
        args.out.write_text(table)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
