"""Benchmarks on ground truth: corruption of clean data, metrics and protocols.

- :mod:`mocapkit.evaluate.corruption`: gap masks, random dropout, pelvis-centred copies;
- :mod:`mocapkit.evaluate.metrics`: fill errors (seed RMSE in cm, per-coordinate RMSE,
  mean Euclidean error in mm);
- :mod:`mocapkit.evaluate.protocols`: the seed, Kucherenko and random gap protocols and
  the registry ``METHODS`` of fill methods they compare;
- :mod:`mocapkit.evaluate.labeling`: labeling benchmarks.
"""
