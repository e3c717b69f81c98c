"""Every topic's schema is a valid draft-07 schema that accepts exactly the documented payloads."""

from __future__ import annotations

import copy

import jsonschema
import pytest

from logs.schemas import FOXGLOVE_COMPRESSED_IMAGE, TOPIC_SCHEMAS, camera_topic, schema_for
from logs.testing import EXAMPLE_PAYLOADS


def _errors(topic: str, payload: dict) -> list[str]:
    _, schema = schema_for(topic)
    return [e.message for e in jsonschema.Draft7Validator(schema).iter_errors(payload)]


@pytest.mark.parametrize("topic", sorted(TOPIC_SCHEMAS))
def test_schema_is_valid_draft07(topic: str) -> None:
    jsonschema.Draft7Validator.check_schema(TOPIC_SCHEMAS[topic])


def test_every_topic_has_an_example() -> None:
    assert set(EXAMPLE_PAYLOADS) == set(TOPIC_SCHEMAS)


@pytest.mark.parametrize("topic", sorted(EXAMPLE_PAYLOADS))
def test_example_payload_validates(topic: str) -> None:
    assert _errors(topic, EXAMPLE_PAYLOADS[topic]) == []


@pytest.mark.parametrize(
    "topic", sorted(t for t, s in TOPIC_SCHEMAS.items() if s.get("additionalProperties") is False)
)
def test_closed_topics_reject_unknown_top_level_fields(topic: str) -> None:
    payload = {**EXAMPLE_PAYLOADS[topic], "surprise": 1}
    assert _errors(topic, payload)


@pytest.mark.parametrize("topic", sorted(t for t in EXAMPLE_PAYLOADS if t != "/log"))
def test_every_listed_field_is_required(topic: str) -> None:
    for key in TOPIC_SCHEMAS[topic]["required"]:
        payload = {k: v for k, v in EXAMPLE_PAYLOADS[topic].items() if k != key}
        assert _errors(topic, payload), f"{topic} accepted a payload without {key!r}"


def test_free_form_parts_accept_extra_fields() -> None:
    perception = copy.deepcopy(EXAMPLE_PAYLOADS["/perception"])
    perception["result"]["anything"] = {"nested": [1, 2]}
    perception["quality"]["psr"] = 12.5
    device = copy.deepcopy(EXAMPLE_PAYLOADS["/device"])
    device["args"]["speed_mm_s"] = 1.0
    truth = {**EXAMPLE_PAYLOADS["/sim/truth"], "w4_pose": [1.0, 2.0, 3.0]}
    assert _errors("/perception", perception) == []
    assert _errors("/device", device) == []
    assert _errors("/sim/truth", truth) == []


@pytest.mark.parametrize(
    ("topic", "field", "bad"),
    [
        ("/tree/tick", "root_status", "DONE"),
        ("/stage", "event", "middle"),
        ("/run/summary", "outcome", "meh"),
        ("/log", "level", 9),
        ("/controller", "error", ["x"]),
        ("/tree/tick", "tick", -1),
    ],
)
def test_bad_values_are_rejected(topic: str, field: str, bad: object) -> None:
    assert _errors(topic, {**EXAMPLE_PAYLOADS[topic], field: bad})


def test_nan_logged_as_null_is_accepted_where_numbers_are() -> None:
    payload = {**EXAMPLE_PAYLOADS["/controller"], "error": [None, 0.1]}
    assert _errors("/controller", payload) == []


def test_camera_topics_use_compressed_image() -> None:
    assert schema_for("/camera/top/preview") == ("foxglove.CompressedImage", FOXGLOVE_COMPRESSED_IMAGE)
    assert schema_for("/camera/side_3/full")[0] == "foxglove.CompressedImage"
    assert camera_topic("front", full=True) == "/camera/front/full"
    image = {"timestamp": {"sec": 1, "nsec": 2}, "frame_id": "top:used_by:X", "data": "AAAA", "format": "png"}
    assert _errors("/camera/top/full", image) == []


@pytest.mark.parametrize("topic", ["/camera/top", "/camera//preview", "/nope", "/camera/a/b/full"])
def test_unknown_topics_are_refused_by_name(topic: str) -> None:
    with pytest.raises(ValueError, match="Expected a microcell log topic"):
        schema_for(topic)


def test_bad_camera_name_is_refused() -> None:
    with pytest.raises(ValueError, match="camera name"):
        camera_topic("top/view", full=False)
