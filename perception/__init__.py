"""Perception for the micro-assembly cell: pure functions on numpy arrays.

Modules, one concept each:

- ``focus``: sharpness measures of an image (or a region) and the sub-step peak of a focus sweep.
- ``circles``: subpixel, stain-robust circle measurement (A's rims, B's counterbore and hole).
- ``edges``: subpixel angle of the nearly horizontal silhouette edge in the front/side views.
- ``matching``: normalized cross-correlation with confidence figures, and A's inner-circle template.
- ``attitude``: the plane normal from three LTMI points and the attitudes seen by C2/C3 (eqs 1-7).
- ``rotation``: the camera rotation matrix from three angles (eq 12).
- ``calibration``: Levenberg-Marquardt telecentric calibration (eqs 13-19) and the cell calibration record.
- ``errors``: ``PerceptionError`` (a measurement found nothing trustworthy) and ``CalibrationError``.

Every measurement returns a frozen dataclass that carries its own quality figures; nothing here imports
another package of the project, reads a clock or touches a device.
"""
