"""Gymnax's minatar tasks."""
