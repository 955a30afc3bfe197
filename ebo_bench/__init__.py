"""ebo-bench: a benchmark suite for uncertainty-aware RL built on Epistemic Bellman Operators.

Importing ``ebo_bench`` registers the ``ebo_bench/<GymnaxId>`` Gymnasium ids (the task
modules themselves load only when an env is made).
"""

# First: the reproducible mode's settings act only if torch and numpy load after them.
from ebo_bench import numerics as _numerics

_numerics.apply_environment()

from envs.registry import register_all as _register_all  # noqa: E402

__version__ = "0.1.0"

_register_all()
