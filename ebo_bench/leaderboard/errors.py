"""The leaderboard's one error type."""

from __future__ import annotations


class LeaderboardError(Exception):
    """No data to build a leaderboard from, or data that cannot be read; the message says why."""
