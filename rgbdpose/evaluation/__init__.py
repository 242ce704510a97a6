"""Scoring predicted poses: angular error, pose accuracy, summaries, paired bootstrap, collapse flags.

Read by the CNN baseline's learning-rate sweep, the experiment's ``metrics.json`` and the
reports; see :mod:`rgbdpose.evaluation.metrics`.
"""
