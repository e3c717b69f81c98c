"""microcell cell package."""
