"""Device layer: Protocols of the cell's hardware, the simulated cell (`devices.sim`) and scripted fakes.

Imports nothing of the project. Lengths are mm, angles deg, times ns (integers) or s (floats) as named.
"""
