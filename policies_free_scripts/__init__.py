"""Scripted experts of the five tasks: no learning, no torch."""

import dataset_builder  # noqa: F401  (sets the offscreen GL backend before MuJoCo is imported)
