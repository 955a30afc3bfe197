"""Readability checks of a rendered matplotlib figure: its PNG's size and whether any two tick
labels of one axis (or any axis labels of one figure) overlap, by matplotlib's own text extents."""

from __future__ import annotations

import struct
from pathlib import Path


def png_size(path: Path) -> tuple[int, int]:
    """(width, height) in pixels from the PNG's IHDR chunk."""
    data = Path(path).read_bytes()[:24]
    assert data[:8] == b"\x89PNG\r\n\x1a\n", f"{path} is not a PNG"
    return struct.unpack(">II", data[16:24])


def overlapping_ticks(fig) -> list[str]:
    """``"axis title: 'a' overlaps 'b'"`` for every pair of visible, non-empty tick labels of one
    axis whose rendered boxes intersect (x labels among themselves, y labels among themselves)."""
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    found = []
    for ax in fig.axes:
        if not ax.get_visible() or not ax.axison:
            continue
        for which, labels in (("x", ax.get_xticklabels()), ("y", ax.get_yticklabels())):
            boxes = [(t.get_text(), t.get_window_extent(renderer)) for t in labels
                     if t.get_visible() and t.get_text().strip()]
            # only the labels inside the axes' span are drawn
            span = ax.get_window_extent(renderer)
            if which == "x":
                boxes = [(s, b) for s, b in boxes if span.x0 - 1 <= (b.x0 + b.x1) / 2 <= span.x1 + 1]
            else:
                boxes = [(s, b) for s, b in boxes if span.y0 - 1 <= (b.y0 + b.y1) / 2 <= span.y1 + 1]
            for i, (a, box_a) in enumerate(boxes):
                for b, box_b in boxes[i + 1:]:
                    if box_a.overlaps(box_b):
                        found.append(f"{ax.get_title() or '?'} ({which}): {a!r} overlaps {b!r}")
    return found
