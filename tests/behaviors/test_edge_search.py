"""The raster-and-bisection search of where a probe leaves a face (behaviors.edge_search), on made-up faces."""

from __future__ import annotations

import math

import pytest

from behaviors.edge_search import NO_EDGE, NO_FACE, EdgeSearch, spot_edge_inset_um


def _run(search: EdgeSearch, leaves_at_um: float) -> list[float]:
    """Feed the search a face that the probe leaves below `leaves_at_um`; the positions it read."""
    read = []
    while not search.done:
        read.append(search.position_um)
        search.report(search.position_um > leaves_at_um)
    return read


@pytest.mark.parametrize("leaves_at_um", [-37.3, -12.0, 0.0, 4.8, 21.7, 39.0])
def test_the_crossing_is_bracketed_to_the_resolution(leaves_at_um: float) -> None:
    search = EdgeSearch(40.0, 10.0, 2.5)
    read = _run(search, leaves_at_um)
    assert search.reason == ""
    assert search.edge_um is not None
    assert abs(search.edge_um - leaves_at_um) <= 1.25 + 1e-9
    on_um, off_um = search.bracket_um
    assert on_um is not None
    assert off_um is not None
    assert on_um - off_um <= 2.5 + 1e-9
    assert read[0] == 40.0
    assert search.readings == len(read)
    # Coarse steps down to the first reading off the face, then two halvings of the 10 um bracket.
    assert len(read) == math.ceil((40.0 - leaves_at_um) / 10.0) + 1 + 2


def test_no_reading_at_the_start_is_no_face() -> None:
    search = EdgeSearch(40.0, 10.0, 2.5)
    assert _run(search, 45.0) == [40.0]
    assert (search.done, search.reason, search.edge_um) == (True, NO_FACE, None)


def test_a_face_that_never_ends_within_reach_is_no_edge() -> None:
    search = EdgeSearch(40.0, 10.0, 2.5)
    read = _run(search, -100.0)
    assert (search.reason, search.edge_um) == (NO_EDGE, None)
    assert read == [40.0, 30.0, 20.0, 10.0, 0.0, -10.0, -20.0, -30.0, -40.0]
    with pytest.raises(RuntimeError, match="after the search is done"):
        search.report(True)


@pytest.mark.parametrize(("half", "step", "resolution"), [(0.0, 10.0, 2.5), (40.0, -1.0, 2.5), (40.0, 10.0, math.nan)])
def test_search_figures_must_be_positive(half: float, step: float, resolution: float) -> None:
    with pytest.raises(ValueError, match="positive finite search figures"):
        EdgeSearch(half, step, resolution)


def test_the_spot_stops_reading_inside_an_edge_by_the_chord_of_its_lost_share() -> None:
    assert spot_edge_inset_um(30.0, 0.5) == pytest.approx(0.0, abs=1e-9)  # half the disc off: at the edge
    inset = spot_edge_inset_um(30.0, 0.7)
    h = inset / 15.0
    assert (math.acos(h) - h * math.sqrt(1 - h * h)) / math.pi == pytest.approx(0.3, abs=1e-9)
    assert inset == pytest.approx(4.80, abs=0.01)
    assert spot_edge_inset_um(60.0, 0.7) == pytest.approx(2 * inset)
    with pytest.raises(ValueError, match="share"):
        spot_edge_inset_um(30.0, 1.0)
