"""Gymnasium ports of the Gymnax discrete tasks; importing this package registers them."""

from envs.registry import TASKS, make_task, register_all

register_all()

__all__ = ["TASKS", "make_task", "register_all"]
