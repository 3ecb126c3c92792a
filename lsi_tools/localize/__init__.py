"""Localisation baselines that need no learning: ``structure.structure_baseline`` (SIFT, a model triangulated
from the training poses, absolute pose per test image; the ``[colmap]`` extra)."""
