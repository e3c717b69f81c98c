"""Measuring A's thickness in the side views (behaviors.thickness): the subtree on the simulated cell, the
leaf on scripted fakes, and its failures."""

from __future__ import annotations

import numpy as np
import py_trees
import pytest
from py_trees.common import Status

from behaviors.testing import make_context, tick_until_done, write_blackboard
from behaviors.thickness import FocusSideViewsOnA, MeasureAThickness, measure_a_thickness
from cell.calibration_store import load_calibration
from cell.preparation import preparation_of
from devices.clock import SimClock
from devices.fakes import FakeCamera, FakeStage, fake_cell
from tests.perception.hover_scene import HoverScene, focus_on_a, grab, hover_scene


@pytest.fixture(autouse=True)
def _clean_blackboard() -> None:
    py_trees.blackboard.Blackboard.clear()


def _on_the_sim(scene: HoverScene) -> tuple[py_trees.behaviour.Behaviour, object]:
    ctx = make_context(clock=scene.clock, devices=scene.cell.devices, calibration=load_calibration(None),
                       preparation=preparation_of(scene.cell))
    write_blackboard({"b/center_mm": scene.b_centre_xy_mm})
    return measure_a_thickness(ctx.process), ctx


@pytest.mark.parametrize("seed", [1, 3])
def test_the_subtree_refocuses_the_side_views_and_measures_a_on_the_sim(seed: int) -> None:
    scene = hover_scene(seed)
    tree, ctx = _on_the_sim(scene)
    result = tick_until_done(tree, ctx)  # type: ignore[arg-type]
    assert result.status == Status.SUCCESS, result.feedback
    measured_um = py_trees.blackboard.Blackboard.storage["/a/thickness_mm"] * 1000.0
    assert abs(measured_um - scene.a_thickness_um) < 0.3
    # W2 and W3 took the lenses over from B's edge (~4 mm away) at 1 mm/s; 4 exposures per view in parallel.
    assert scene.cell.w2.focus_mm() is not None
    assert scene.cell.w3.focus_mm() is not None
    assert 3.0 < result.elapsed_s < 6.0
    slab = [p for topic, p in result.events if topic == "/perception" and p["kind"] == "slab"]
    assert slab[-1]["ok"]
    assert set(slab[-1]["result"]["views"]) == {"c2", "c3"}
    assert slab[-1]["quality"]["sigma_um"] < 0.3


def test_a_not_in_the_side_views_fails_a_not_seen() -> None:
    scene = hover_scene(2, clearance_mm=1.6)  # A far above the frames
    tree, ctx = _on_the_sim(scene)
    result = tick_until_done(tree, ctx)  # type: ignore[arg-type]
    assert result.status == Status.FAILURE
    assert ctx.failures[-1].leaf == "MeasureAThickness"  # type: ignore[attr-defined]
    assert ctx.failures[-1].reason == "a_not_seen"  # type: ignore[attr-defined]
    assert "/a/thickness_mm" not in py_trees.blackboard.Blackboard.storage


def _frames_of_a(seed: int) -> tuple[np.ndarray, np.ndarray, float]:
    scene = hover_scene(seed)
    focus_on_a(scene)
    return grab(scene, "c2"), grab(scene, "c3"), scene.a_thickness_um


def test_the_leaf_on_fakes_writes_the_thickness_and_keeps_its_frames() -> None:
    front, side, true_um = _frames_of_a(4)
    clock = SimClock()
    devices = fake_cell(clock, c2=FakeCamera("c2", [front], front.shape, clock=clock, um_per_px=2.5),
                        c3=FakeCamera("c3", [side], side.shape, clock=clock, um_per_px=2.5))
    ctx = make_context(clock=clock, devices=devices, calibration=load_calibration(None))
    kept: list[tuple[str, str, object]] = []
    ctx.emit_frame = lambda camera, image, *, full=False, reason="", roi=None: kept.append((camera, reason, roi))
    frames = {}
    for key, camera in (("front/frame", devices.c2), ("side/frame", devices.c3)):
        camera.trigger()
        frames[key] = camera.read_frame()
    write_blackboard(frames)
    result = tick_until_done(MeasureAThickness("MeasureAThickness"), ctx)
    assert result.status == Status.SUCCESS
    assert abs(py_trees.blackboard.Blackboard.storage["/a/thickness_mm"] * 1000.0 - true_um) < 0.3
    assert [(c, r) for c, r, _ in kept] == [("c2", "used_by:MeasureAThickness"), ("c3", "used_by:MeasureAThickness")]


def test_judge_is_pure_and_reads_a_kept_band_as_the_whole_frame() -> None:
    # `cell reperceive` judges the kept band (a crop at `origin`) again: the same thickness.
    front, _, _ = _frames_of_a(5)
    ctx = make_context(calibration=load_calibration(None))
    leaf = MeasureAThickness("MeasureAThickness")
    leaf.setup(context=ctx)
    whole = leaf.judge(front, ctx.calibration, ctx.process)
    top = int(whole.result["top_v_px"])
    crop = front[top - 60:top + 60]
    again = leaf.judge(crop, ctx.calibration, ctx.process, origin=(0, top - 60))
    assert whole.ok
    assert again.ok
    assert again.result["thickness_px"] == pytest.approx(whole.result["thickness_px"], abs=0.02)
    assert again.result["top_v_px"] == pytest.approx(whole.result["top_v_px"], abs=0.05)


def test_a_band_blurred_by_the_lens_focused_on_b_is_not_seen() -> None:
    scene = hover_scene(4)  # the lenses still on B's edge, ~4 mm behind or before A
    ctx = make_context(calibration=load_calibration(None))
    leaf = MeasureAThickness("MeasureAThickness")
    judgement = leaf.judge(grab(scene, "c2"), ctx.calibration, ctx.process)
    assert (judgement.ok, judgement.reason) == (False, "a_not_seen")


def test_views_that_disagree_are_untrusted() -> None:
    ctx = make_context()
    leaf = MeasureAThickness("MeasureAThickness")
    leaf.setup(context=ctx)
    assert leaf.combine([(30.1, 0.1), (30.2, 0.1)])[2] == ""
    assert "disagree" in leaf.combine([(30.1, 0.1), (31.5, 0.1)])[2]
    assert "standard error" in leaf.combine([(30.1, 0.6), (30.2, 0.6)])[2]
    assert "from the nominal" in leaf.combine([(45.0, 0.1), (45.1, 0.1)])[2]
    mean, sigma, _ = leaf.combine([(30.0, 0.1), (30.3, 0.2)])
    assert mean == pytest.approx(30.06)
    assert sigma == pytest.approx((1 / (100 + 25)) ** 0.5)


def test_focus_sends_each_stage_to_the_depth_of_a_centre_along_its_optic_axis() -> None:
    clock = SimClock()
    w2 = FakeStage("w2", ("y",), {"y": 4.0})
    w3 = FakeStage("w3", ("x",), {"x": -3.8})
    ctx = make_context(clock=clock, devices=fake_cell(clock, extras={"w2": w2, "w3": w3}))
    write_blackboard({"b/center_mm": (0.1, -0.2)})  # the preparation's nominal B is at (0, 0)
    assert tick_until_done(FocusSideViewsOnA("Focus"), ctx).status == Status.SUCCESS
    assert w2.called("move_to") == [{"y": pytest.approx(-0.2)}]
    assert w3.called("move_to") == [{"x": pytest.approx(0.1)}]


def test_focus_without_focus_stages_leaves_the_lenses_and_says_so() -> None:
    ctx = make_context()
    write_blackboard({"b/center_mm": (0.0, 0.0)})
    result = tick_until_done(FocusSideViewsOnA("Focus"), ctx)
    assert result.status == Status.SUCCESS
    assert "no focus stage w2, w3" in result.feedback
