"""One colour scheme for every figure and page: one hue per agent family (the registered algo),
a shade and a line style per setting within it (``ppo-c0.1``, ``ppo-c0.2``, ``ppo-c0.4``), so a
family reads as one colour and its settings as its variants, the same in every figure."""

from __future__ import annotations

import colorsys
import re
from collections.abc import Sequence

# Fixed per family (Okabe-Ito / seaborn colorblind hues), so a family keeps its colour whichever
# other agents a figure holds. A new family without an entry gets one from SPARE by its name.
FAMILY_HUES: dict[str, str] = {
    "ppo": "#0173b2", "ecppo": "#de8f05", "laplace-ecppo": "#029e73", "dqn": "#7f7f7f", "double-dqn": "#8c564b",
    "bootdqn": "#8e44ad", "langevin-dqn": "#cc78bc", "lmcdqn": "#56b4e9", "eve": "#ece133", "bdqn": "#d55e00",
    "smc-dqn": "#000000",
}
SPARE = ("#1b9e77", "#e7298a", "#66a61e", "#a6761d", "#e6ab02", "#7570b3")
LINE_STYLES = ("-", "--", ":", "-.")
MARKERS = ("o", "s", "^", "D")


def family(agent: str) -> str:
    """The family of a leaderboard name: ``ppo-c0.2`` -> ``ppo``, ``bootdqn+gamma=0.9`` -> ``bootdqn``."""
    return re.sub(r"-c[0-9.e+-]+$", "", agent.split("+", 1)[0])


def _hue(name: str) -> str:
    return FAMILY_HUES.get(name) or SPARE[sum(map(ord, name)) % len(SPARE)]


def _shade(hex_colour: str, lightness_shift: float) -> tuple[float, float, float]:
    r, g, b = (int(hex_colour[i:i + 2], 16) / 255 for i in (1, 3, 5))
    h, lightness, s = colorsys.rgb_to_hls(r, g, b)
    return colorsys.hls_to_rgb(h, min(max(lightness + lightness_shift, 0.12), 0.85), s)


def agent_styles(agents: Sequence[str], families: dict[str, str] | None = None) -> dict[str, dict]:
    """Per agent ``{"color", "linestyle", "marker"}``: its family's hue, shaded from dark to light
    over the family's settings in the order given (a family of one keeps the plain hue), and a
    line style and marker per setting. ``families`` maps agent -> family (default: ``family``)."""
    families = families or {}
    members: dict[str, list[str]] = {}
    for agent in agents:
        members.setdefault(families.get(agent) or family(agent), []).append(agent)
    out = {}
    for name, group in members.items():
        n = len(group)
        for i, agent in enumerate(group):
            shift = 0.0 if n == 1 else -0.18 + 0.36 * i / (n - 1)  # dark -> light across the settings
            out[agent] = {"color": _shade(_hue(name), shift), "linestyle": LINE_STYLES[i % len(LINE_STYLES)],
                          "marker": MARKERS[i % len(MARKERS)]}
    return out


def css_colour(rgb: Sequence[float]) -> str:
    """``#rrggbb`` of an RGB triple in [0, 1] (for the web page)."""
    return "#" + "".join(f"{round(255 * c):02x}" for c in rgb)
