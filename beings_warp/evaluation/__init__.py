"""Evaluation: the built-in scenes with their ground truth, the simulated robot and episodes, the metrics, the
benchmark sweep and its tables and figures, and the speed benchmark."""
