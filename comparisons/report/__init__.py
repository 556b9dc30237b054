"""Presentation: the verification report (:mod:`.build`, :mod:`.html`, :mod:`.figures`) and
the figures of the studies (:mod:`.study_figures`)."""
