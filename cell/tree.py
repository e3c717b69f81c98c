"""The assembly tree: the paper's sequence (Fig. 4) with a safe-abort branch, and its text/dot views."""

from __future__ import annotations

import py_trees
from py_trees.composites import Selector, Sequence

from behaviors import stages
from behaviors.context import Preparation
from behaviors.params import ControlParams, ProcessParams
from behaviors.safety import SafeStop
from behaviors.stages_optimised import optimised_assembly
from perception.calibration import CellCalibration

ASSEMBLY = "Assembly"
SAFE_ABORT = "SafeAbort"


PROFILES = ("optimised", "paper")


def assembly_tree(prep: Preparation, process: ProcessParams, control: ControlParams,
                  cal: CellCalibration, profile: str = "paper") -> py_trees.behaviour.Behaviour:
    """Root: try the assembly; if any part of it fails, stop safely (SafeAbort) and report why.

    `profile` "paper" is the paper's sequence; "optimised" the cycle-time optimised one
    (behaviors.stages_optimised).
    """
    if profile not in PROFILES:
        raise ValueError(f"Unknown profile {profile!r}; expected one of {PROFILES}")
    if profile == "optimised":
        safe_abort = Sequence(SAFE_ABORT, memory=True, children=[SafeStop("SafeStop")])
        assembly = Sequence(ASSEMBLY, memory=True, children=optimised_assembly(prep, process, control, cal))
        return Selector("Root", memory=True, children=[assembly, safe_abort])
    assembly = Sequence(ASSEMBLY, memory=True, children=[
        stages.preparation(),
        Sequence("StageI_Attitude", memory=True, children=[
            stages.measure_a_attitude(prep, process),
            stages.attitude_servo(control, process, cal),
        ]),
        Sequence("StageII_Alignment", memory=True, children=[
            stages.measure_b(prep, process),
            stages.coarse_alignment(process),
            stages.refocus(process),
            stages.fine_centre(control, process, cal),
            stages.measure_p2_prime(process),
            stages.fine_depth(control, process, samples=stages.PAPER_DEPTH_SAMPLES),
        ]),
        stages.cure_and_release(process),
        stages.verify(process),
    ])
    safe_abort = Sequence(SAFE_ABORT, memory=True, children=[SafeStop("SafeStop")])
    return Selector("Root", memory=True, children=[assembly, safe_abort])


def render_text(root: py_trees.behaviour.Behaviour) -> str:
    """The tree as indented text, one node a line."""
    return str(py_trees.display.unicode_tree(root, show_status=False))


_DOT_SHAPES = {"Sequence": "box", "Selector": "octagon", "Parallel": "parallelogram"}


def render_dot(root: py_trees.behaviour.Behaviour) -> str:
    """The tree in Graphviz dot (composites shaped by kind, decorators as ellipses, leaves plain)."""
    lines = ["digraph assembly {", "  rankdir=TB; node [fontname=Helvetica, fontsize=10];"]
    for node in root.iterate():
        kind = type(node).__name__
        shape = _DOT_SHAPES.get(kind, "ellipse" if node.children else "plaintext")
        lines.append(f'  "{node.id}" [label="{node.name}\\n({kind})", shape={shape}];')
        lines.extend(f'  "{node.id}" -> "{child.id}";' for child in node.children)
    lines.append("}")
    return "\n".join(lines)
