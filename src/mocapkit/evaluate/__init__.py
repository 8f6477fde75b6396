"""Benchmarks on ground truth: corruption of clean data, metrics and protocols.

- :mod:`mocapkit.evaluate.corruption`: gap masks, random dropout, pelvis-centred copies;
- :mod:`mocapkit.evaluate.metrics`: fill errors (seed RMSE in cm, per-coordinate RMSE,
  mean Euclidean error in mm);
- :mod:`mocapkit.evaluate.protocols`: the seed, Kucherenko and random gap protocols,
  comparing the fill methods of :mod:`mocapkit.fill`'s registry ``METHODS``;
- :mod:`mocapkit.evaluate.labeling`: labeling benchmarks.
"""
