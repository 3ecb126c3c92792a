"""The core every stage stands on: the schema, the one checked reader/writer of a dataset folder, typed
errors, atomic writing, geometry and trajectory interpolation (vectorised), geo-referencing, image headers,
pose-error metrics and the pure table checks. Nothing in ``core`` imports a stage."""
