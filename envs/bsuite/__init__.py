"""Gymnax's bsuite tasks."""
