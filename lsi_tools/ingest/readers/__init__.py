"""Readers the converters share, one module per file format: rig calibrations (``rigs`` and its ``rig_*``
modules), trajectories, image lists, geo-reference files, NavVis XML, and the strict text parsers."""
