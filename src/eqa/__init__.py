"""Embodied Question Answering on procedurally generated, license-free houses."""
