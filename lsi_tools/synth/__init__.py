"""Synthetic TUM-LSI-style capture: an indoor floor, a six-camera trolley rig, ray-cast images, exact poses.

``synthesize(dest, ...)`` writes one capture folder readable by ``lsi convert navvis-indoor`` (the NavVis
Indoor release layout) and by ``lsi convert rig`` (rig.yaml + trajectory.txt + images.txt + georef.yaml),
plus ``ground_truth.parquet`` with every image's true pose. Needs the ``[3d]`` extra (trimesh, open3d, pillow).
"""

from lsi_tools.synth.capture import SynthResult, synthesize

__all__ = ["SynthResult", "synthesize"]
