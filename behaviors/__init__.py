"""microcell behaviors package."""
