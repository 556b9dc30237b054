"""The dynamics study: attractors, transitions and spectra per engine (issue #21)."""
