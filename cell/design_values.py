"""The cell's design values: what the drawings and the optics' data sheets say, before anything is measured.

Calibration starts from these and measures the as-built values; nothing here is read from the simulator,
and nothing the tree uses comes from here directly (it uses the calibration record). Each value is where a
search starts or how wide it looks, so it only has to be near the truth, within the stated tolerance.
"""

from __future__ import annotations

C1_DESIGN_UM_PER_PX = 3.5
"""Top view's nominal pixel equivalent, um/px (SPEC section 3: the lens's nominal magnification on the
sensor's pixel pitch). A fixed telecentric lens's magnification is made to a tolerance of a few per cent;
the calibration measures the as-built value (cell.calibration.top_view_pixel_um)."""

SIDE_VIEW_DESIGN_UM_PER_PX = 2.5
"""Front (C2) and side (C3) views' nominal pixel equivalent, um/px (SPEC section 3), same caveat: the ball
scene measures each view's as-built value (cell.telecentric_routine.view_pixel_um)."""

PIXEL_DESIGN_TOLERANCE = 0.12
"""How far (share) an as-built pixel equivalent may be from its design value for the circle searches sized
from it to still find their circle (they look for radii within 0.85..1.15 of the design radius)."""

LTMI_DESIGN_OFFSET_MM = (-12.0, 3.0)
"""The LTMI's laser spot minus C1's optic axis on the mount's drawing, world (dx, dy) mm (the paper's
preparation 1 calibrates the as-built (delta_x, delta_y))."""

LTMI_MOUNT_TOLERANCE_MM = 0.4
"""How far the as-built spot may sit from the drawing's, mm (radius): the brackets, clamps and the lens's
optic axis against its barrel add up to a few tenths of a mm. The offset search is built to cover it: its
start (B's hole centre by the drawing's offset) must lie inside B's hole (radius 0.5 mm)."""

J1_DESIGN = ((1.0, 0.0), (0.0, 1.0))
"""J1 (eq 20) by design: W5's theta_x and theta_y are built parallel to C3's y and C2's x axes (the paper:
"substantially parallel"; its J1 ~ I), so each view's attitude follows its own tilt axis one to one."""

J1_DESIGN_TOLERANCE = 0.1
"""How far (per element) a measured J1 may be from J1_DESIGN: mounting W5 and the views within a degree or
two of their drawing gives cross terms of a few hundredths (tan 2 deg = 0.035) and a goniometer's scale is
its own to a few tenths of a per cent; 0.1 (a 6 deg misalignment) means the measurement, not the machine,
is wrong."""

W5_TILT_TRAVEL_DEG = 5.0
"""W5's tilt travel, +- deg about zero on theta_x and theta_y (the goniometer's soft limits)."""
