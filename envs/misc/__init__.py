"""Gymnax's misc tasks."""
