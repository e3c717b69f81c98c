"""microcell perception package."""
