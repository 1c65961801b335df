"""Presets shipped with the package (dataset presets in datasets.toml)."""
