"""microcell logs package."""
