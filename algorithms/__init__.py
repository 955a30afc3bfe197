"""Agents, one module per family; ``ebo_bench.agents`` names them for the runner."""
