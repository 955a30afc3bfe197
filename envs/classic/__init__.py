"""Gymnax's classic tasks."""
