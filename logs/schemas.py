"""JSON schemas (draft-07) of every topic in a microcell log.

One schema per topic, registered once per file by the recorder (schema encoding "jsonschema",
message encoding "json"), so Foxglove and any JSON-schema validator can read the log without
microcell. Draft-07 because it is what both Python's `jsonschema` and Node's `ajv` default to.

The top level of each payload is closed (`additionalProperties: false`): a field the runner adds
without updating its schema shows up in the schema checks rather than silently. The free-form
parts (`result`, `quality`, `args`, `measured`, `truth`, `/sim/truth`, blackboard values) are open.
"""

from __future__ import annotations

import re
from typing import Any

JsonSchema = dict[str, Any]

DRAFT_07 = "http://json-schema.org/draft-07/schema#"

TICK: JsonSchema = {"type": "integer", "minimum": 0}
INT_NS: JsonSchema = {"type": "integer"}
STRING: JsonSchema = {"type": "string"}
OPTIONAL_STRING: JsonSchema = {"type": ["string", "null"]}
NUMBER_OR_NULL: JsonSchema = {"type": ["number", "null"]}  # NaN and inf are logged as null
OBJECT: JsonSchema = {"type": "object"}
TREE_STATUS: JsonSchema = {"type": "string", "enum": ["SUCCESS", "FAILURE", "RUNNING", "INVALID"]}


def _record(title: str, properties: dict[str, JsonSchema], *, closed: bool = True,
            optional: tuple[str, ...] = ()) -> JsonSchema:
    """A draft-07 object schema whose listed properties are required, but for those in `optional`."""
    schema: JsonSchema = {
        "$schema": DRAFT_07,
        "title": title,
        "type": "object",
        "properties": properties,
        "required": [name for name in properties if name not in optional],
    }
    if closed:
        schema["additionalProperties"] = False
    return schema


def _item(properties: dict[str, JsonSchema]) -> JsonSchema:
    """A closed nested object schema (no $schema/title) whose properties are all required."""
    return {
        "type": "object",
        "properties": properties,
        "required": list(properties),
        "additionalProperties": False,
    }


TREE_STRUCTURE = _record(
    "microcell.TreeStructure",
    {
        "tick": TICK,
        "root_id": STRING,
        "nodes": {
            "type": "array",
            "items": _item(
                {
                    "id": STRING,
                    "name": STRING,
                    "type": STRING,
                    "parent": OPTIONAL_STRING,
                    "children": {"type": "array", "items": STRING},
                }
            ),
        },
    },
)

TREE_TICK = _record(
    "microcell.TreeTick",
    {
        "tick": TICK,
        "sim_time_ns": INT_NS,
        "wall_time_ns": INT_NS,
        "wall_duration_ns": {"type": "integer", "minimum": 0},
        "root_status": TREE_STATUS,
        "tip": OPTIONAL_STRING,
        "tip_id": OPTIONAL_STRING,
        "nodes": {
            "type": "array",
            "items": _item(
                {"id": STRING, "name": STRING, "status": STRING, "feedback": STRING, "reason": STRING}
            ),
        },
    },
)

BLACKBOARD = _record(
    "microcell.BlackboardChanges",
    {
        "tick": TICK,
        "changes": {
            "type": "array",
            # old/new are any JSON value, including null for a key that did not exist yet
            "items": {
                "type": "object",
                "properties": {"key": STRING, "old": {}, "new": {}, "writer": STRING},
                "required": ["key", "old", "new", "writer"],
                "additionalProperties": False,
            },
        },
    },
)

CELL_STATE = _record(
    "microcell.CellState",
    {"tick": TICK, "source": STRING, "target": STRING, "event": STRING, "reason": STRING},
)

CONTROLLER = _record(
    "microcell.ControllerPeriod",
    {
        "tick": TICK,
        # "attitude" | "centre" | "depth", open to further controllers
        "controller": STRING,
        "period": {"type": "integer", "minimum": 0},
        "error": {"type": "array", "items": NUMBER_OR_NULL},
        "output": {"type": "array", "items": NUMBER_OR_NULL},
        "unit": STRING,
        "in_tolerance": {"type": "boolean"},
        "settled_count": {"type": "integer", "minimum": 0},
        # true in the period the settle rule on the mean stepped (ServoParams.settle_mean_tolerance)
        "mean_step": {"type": "boolean"},
    },
    optional=("mean_step",),  # logs written before the rule existed do not have it
)

PERCEPTION = _record(
    "microcell.PerceptionResult",
    {
        "tick": TICK,
        "leaf": STRING,
        "kind": STRING,
        "ok": {"type": "boolean"},
        "reason": STRING,
        "result": OBJECT,
        "quality": OBJECT,
    },
)

DEVICE = _record(
    "microcell.DeviceCommand",
    {"tick": TICK, "device": STRING, "command": STRING, "args": OBJECT},
)

FAILURE = _record(
    "microcell.LeafFailure",
    {
        "tick": TICK,
        "leaf": STRING,
        "leaf_id": STRING,
        "reason": STRING,
        "message": STRING,
        "handled_by": {"type": "array", "items": STRING},
    },
)

STAGE = _record(
    "microcell.StageEvent",
    {
        "tick": TICK,
        "stage": STRING,
        "event": {"type": "string", "enum": ["start", "end"]},
        "sim_time_ns": INT_NS,
        "status": {"type": "string", "enum": ["RUNNING", "SUCCESS", "FAILURE", "INVALID"]},
    },
    optional=("status",),
)

SIM_TRUTH: JsonSchema = {
    "$schema": DRAFT_07,
    "title": "microcell.SimTruth",
    "type": "object",
    "properties": {
        "tick": TICK,
        "center_um": NUMBER_OR_NULL,
        "depth_um": NUMBER_OR_NULL,
        "attitude_deg": NUMBER_OR_NULL,
        "collisions": {"type": "integer", "minimum": 0},
        "released_uncured": {"type": "boolean"},
        "bonded": {"type": "boolean"},
        # Poses for the path-of-A plot (paper Fig. 11a); a_rel_b_um wins over the difference of the two.
        "a_position_um": {"type": "array", "items": NUMBER_OR_NULL, "minItems": 3, "maxItems": 3},
        "b_position_um": {"type": "array", "items": NUMBER_OR_NULL, "minItems": 3, "maxItems": 3},
        "a_rel_b_um": {"type": "array", "items": NUMBER_OR_NULL, "minItems": 3, "maxItems": 3},
    },
    "required": ["tick"],
}

RUN_SUMMARY = _record(
    "microcell.RunSummary",
    {
        "outcome": {"type": "string", "enum": ["success", "rejected", "failed", "aborted"]},
        "reason": STRING,
        "failed_leaf": OPTIONAL_STRING,
        "ticks": {"type": "integer", "minimum": 0},
        "sim_time_s": NUMBER_OR_NULL,
        "wall_time_s": NUMBER_OR_NULL,
        "stages": {"type": "object", "additionalProperties": NUMBER_OR_NULL},
        "measured": OBJECT,
        "truth": {"type": ["object", "null"]},
        "seed": {"type": ["integer", "null"]},
        "log": STRING,
        "supervisor": STRING,
        "failures": {"type": "array", "items": OBJECT},
        "final_state": OBJECT,
        "cycle_time_s": NUMBER_OR_NULL,
        "log_error": OPTIONAL_STRING,
    },
    optional=("log", "supervisor", "failures", "final_state", "cycle_time_s", "log_error"),
)

_FOXGLOVE_TIME: JsonSchema = {
    "type": "object",
    "title": "time",
    "properties": {
        "sec": {"type": "integer", "minimum": 0},
        "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999},
    },
    "required": ["sec", "nsec"],
}

# As published by Foxglove (foxglove/schemas, jsonschema flavour), with `required` added.
FOXGLOVE_COMPRESSED_IMAGE: JsonSchema = {
    "$schema": DRAFT_07,
    "title": "foxglove.CompressedImage",
    "description": "A compressed image",
    "type": "object",
    "properties": {
        "timestamp": {**_FOXGLOVE_TIME, "description": "Timestamp of image"},
        "frame_id": {"type": "string", "description": "Frame of reference for the image."},
        "data": {"type": "string", "contentEncoding": "base64", "description": "Compressed image data"},
        "format": {"type": "string", "description": "Image format: png, jpeg, webp or avif"},
        "roi_px": {
            "type": "array", "items": {"type": "integer"}, "minItems": 4, "maxItems": 4,
            "description": "microcell: (u0, v0, u1, v1) of a cropped frame in the camera's full image",
        },
    },
    "required": ["timestamp", "frame_id", "data", "format"],
}

LOG_LEVELS = {"UNKNOWN": 0, "DEBUG": 1, "INFO": 2, "WARNING": 3, "ERROR": 4, "FATAL": 5}

FOXGLOVE_LOG: JsonSchema = {
    "$schema": DRAFT_07,
    "title": "foxglove.Log",
    "description": "A log message",
    "type": "object",
    "properties": {
        "timestamp": {**_FOXGLOVE_TIME, "description": "Timestamp of log message"},
        "level": {
            "title": "foxglove.LogLevel",
            "description": "Log level: 1 DEBUG, 2 INFO, 3 WARNING, 4 ERROR, 5 FATAL",
            "oneOf": [{"title": name, "const": value} for name, value in LOG_LEVELS.items() if value > 0],
        },
        "message": {"type": "string", "description": "Log message"},
        "name": {"type": "string", "description": "Process or node name"},
        "file": {"type": "string", "description": "Filename"},
        "line": {"type": "integer", "minimum": 0, "description": "Line number in the file"},
    },
    "required": ["timestamp", "level", "message", "name", "file", "line"],
}

TOPIC_SCHEMAS: dict[str, JsonSchema] = {
    "/tree/structure": TREE_STRUCTURE,
    "/tree/tick": TREE_TICK,
    "/blackboard": BLACKBOARD,
    "/cell/state": CELL_STATE,
    "/controller": CONTROLLER,
    "/perception": PERCEPTION,
    "/device": DEVICE,
    "/failure": FAILURE,
    "/stage": STAGE,
    "/sim/truth": SIM_TRUTH,
    "/run/summary": RUN_SUMMARY,
    "/log": FOXGLOVE_LOG,
}

CAMERA_TOPIC = re.compile(r"^/camera/(?P<camera>[A-Za-z0-9_\-]+)/(?P<kind>preview|full)$")


def camera_topic(camera: str, *, full: bool) -> str:
    """The topic of a camera's previews (`full=False`) or lossless full-size frames (`full=True`)."""
    topic = f"/camera/{camera}/{'full' if full else 'preview'}"
    if not CAMERA_TOPIC.match(topic):
        raise ValueError(f"Expected a camera name of letters, digits, '_' or '-', got {camera!r}")
    return topic


def schema_for(topic: str) -> tuple[str, JsonSchema]:
    """The (schema name, JSON schema) of a topic; raises ValueError for a topic microcell does not log."""
    schema = TOPIC_SCHEMAS.get(topic)
    if schema is None and CAMERA_TOPIC.match(topic):
        schema = FOXGLOVE_COMPRESSED_IMAGE
    if schema is None:
        known = ", ".join([*TOPIC_SCHEMAS, "/camera/<name>/preview", "/camera/<name>/full"])
        raise ValueError(f"Expected a microcell log topic ({known}), got {topic!r}")
    return schema["title"], schema
