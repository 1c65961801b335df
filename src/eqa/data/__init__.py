"""Datasets: building, saving, loading and validating; frame and feature caches."""
