"""Shared driver: comparisons between engines, spectra by perturbation, studies, CLI."""
