"""Errors the command line turns into one clear line and exit code 2 (kept light: no heavy imports)."""


class ConfigError(ValueError):
    """A configuration that cannot be used; the message names the file, the key and the problem."""
