"""Scripted experts of the five tasks: no learning, no torch."""
