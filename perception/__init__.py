"""Perception for the micro-assembly cell: pure functions on numpy arrays.

Public modules (the API other packages call):

- ``focus``: gain-invariant sharpness measures of an image or a region, and the sub-step peak of a
  focus sweep with its significance.
- ``circles``: subpixel, stain-robust measurement of one circle (A's rims, B's hole or counterbore).
- ``edges``: subpixel angle of the nearly horizontal silhouette edge in the front/side views.
- ``matching``: normalized cross-correlation with confidence figures, and A's inner-circle template.
- ``attitude``: the plane normal from three LTMI points and the attitudes seen by C2/C3 (eqs 1-7).
- ``calibration``: the camera rotation (eq 12), Levenberg-Marquardt telecentric calibration
  (eqs 13-19) and the cell calibration record ``CellCalibration``.
- ``errors``: ``PerceptionError`` (a measurement found nothing trustworthy; carries a ``reason``) and
  ``CalibrationError``.

Building blocks: ``rotation``, ``telecentric``, ``cell_calibration`` (behind ``calibration``);
``circle_coarse``, ``radial_edges``, ``circle_fit`` (behind ``circles``); ``subpixel`` (peak
interpolation) and ``image_input`` (image and ROI checks).

Conventions: pixel coordinates (u, v) = (column, row), (0, 0) the centre of the top-left pixel; a
region of interest is (u0, v0, u1, v1) and results are always in full-image coordinates. Every
measurement returns a frozen dataclass carrying its quality figures. Nothing here imports another
package of the project, reads a clock or touches a device.
"""
