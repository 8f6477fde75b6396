"""Benchmarks on ground truth: corruption of clean data, metrics and protocols."""
