"""Fixture recipes for the classic-control tasks (float32 physics: compared to 1e-5)."""

from tools.gymnax_recipes import Recipe

RECIPES = [
    Recipe("CartPole-v1", "CartPole-v1", num_envs=64, num_steps=150, atol=1e-5),
]
