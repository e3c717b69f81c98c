"""Checking a log payload against its topic's JSON schema, without jsonschema (a dev-only dependency).

A small structural check of the JSON-schema keywords logs.schemas uses (type, properties, required,
additionalProperties as a schema, items, minItems, maxItems, enum, const, oneOf, minimum, maximum),
compiled once per schema into closures. A check returns None, or the path and reason of the first
mismatch (".nodes[3].id: expected a string, got 5"). `additionalProperties: false` is not enforced: a
field the analysis does not know does not make a message unusable.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

from logs.schemas import CAMERA_TOPIC, FOXGLOVE_COMPRESSED_IMAGE, TOPIC_SCHEMAS, JsonSchema

Check = Callable[[Any], "str | None"]

_TYPE_NAMES = {"object": "an object", "array": "an array", "string": "a string", "integer": "an integer",
               "number": "a number", "boolean": "a boolean", "null": "null"}
# The Python classes json.loads gives for each JSON type (bool is no integer here, as in JSON).
_TYPE_CLASSES: dict[str, tuple[type, ...]] = {
    "object": (dict,), "array": (list,), "string": (str,), "integer": (int,), "number": (int, float),
    "boolean": (bool,), "null": (type(None),),
}


def _type_check(names: tuple[str, ...]) -> Check:
    """The check of a `type` keyword: the value's class among those of `names` (+ the JSON number rules)."""
    classes = frozenset(c for n in names for c in _TYPE_CLASSES.get(n, ()))
    integral_floats = "integer" in names and "number" not in names  # 3.0 is an integer in JSON schema
    expected = " or ".join(_TYPE_NAMES.get(n, n) for n in names)
    if any(n not in _TYPE_CLASSES for n in names):
        return lambda value: None  # a type this check does not know: let it through

    def check_type(value: Any) -> str | None:
        cls = value.__class__
        if cls in classes:
            if cls is not float or math.isfinite(value):
                return None
        elif cls is float and integral_floats and value.is_integer():
            return None
        return f": expected {expected}, got {shown_value(value)}"

    return check_type


def shown_value(value: Any, limit: int = 40) -> str:
    """A short description of a JSON value for a reason: a scalar itself, a container by its size."""
    if isinstance(value, dict):
        return f"an object of {len(value)} field{'s' if len(value) != 1 else ''}"
    if isinstance(value, list):
        return f"an array of {len(value)} item{'s' if len(value) != 1 else ''}"
    return printable(repr(value), limit)


def printable(text: str, limit: int) -> str:
    """One line, no control characters, at most `limit` characters (the input may hold anything)."""
    shown = "".join(c if c.isprintable() else repr(c)[1:-1] for c in text[: limit * 2])
    return shown if len(shown) <= limit else shown[:limit] + "..."


def _sure_classes(schema: JsonSchema) -> frozenset[type]:
    """The classes of a value that pass `schema` whatever the value, when `schema` has only a `type`."""
    kinds = schema.get("type")
    if set(schema) != {"type"} or not isinstance(kinds, (str, list)):
        return frozenset()
    names = (kinds,) if isinstance(kinds, str) else tuple(kinds)
    return frozenset(c for n in names for c in _TYPE_CLASSES.get(n, ()) if c is not float)


def _let_through(value: Any) -> str | None:
    return None


def compile_check(schema: JsonSchema) -> Check:
    """A function that checks a decoded JSON value against `schema` (see above)."""
    steps: list[Check] = []
    kinds = schema.get("type")
    if kinds is not None:
        steps.append(_type_check((kinds,) if isinstance(kinds, str) else tuple(kinds)))
    if "enum" in schema or "const" in schema:
        allowed = tuple(schema["enum"]) if "enum" in schema else (schema["const"],)

        def check_enum(value: Any) -> str | None:
            if any(value == a and type(value) is type(a) for a in allowed):
                return None
            return f": expected one of {', '.join(map(repr, allowed))}, got {shown_value(value)}"

        steps.append(check_enum)
    if "oneOf" in schema:  # as anyOf: enough for the alternatives logs.schemas uses (consts)
        options = [compile_check(option) for option in schema["oneOf"]]

        def check_options(value: Any) -> str | None:
            if any(option(value) is None for option in options):
                return None
            return f": none of the allowed alternatives, got {shown_value(value)}"

        steps.append(check_options)
    if "minimum" in schema or "maximum" in schema:
        low, high = schema.get("minimum"), schema.get("maximum")

        def check_range(value: Any) -> str | None:
            if value.__class__ not in (int, float):
                return None
            if (low is not None and value < low) or (high is not None and value > high):
                return f": expected a value in [{low}, {high}], got {shown_value(value)}"
            return None

        steps.append(check_range)
    properties = {name: compile_check(sub) for name, sub in schema.get("properties", {}).items()}
    required = tuple(schema.get("required", ()))
    extra = schema.get("additionalProperties")
    extra_check = compile_check(extra) if isinstance(extra, dict) else None
    if properties or required or extra_check is not None:
        # (name, the classes that pass at once, the full check): a string field costs one set lookup
        listed = tuple((name, _sure_classes(schema["properties"][name]), check) for name, check in properties.items())
        unlisted = extra_check

        def check_object(value: Any) -> str | None:
            if value.__class__ is not dict:
                return None
            for name in required:
                if name not in value:
                    return f": the field {name!r} is missing"
            for name, sure, check in listed:
                if name in value:
                    item = value[name]
                    if item.__class__ in sure:
                        continue
                    error = check(item)
                    if error is not None:
                        return f".{name}{error}"
            if unlisted is not None:
                for name, item in value.items():
                    if name not in properties:
                        error = unlisted(item)
                        if error is not None:
                            return f".{printable(str(name), 40)}{error}"
            return None

        steps.append(check_object)
    items = compile_check(schema["items"]) if isinstance(schema.get("items"), dict) else None
    min_items, max_items = schema.get("minItems"), schema.get("maxItems")
    if items is not None or min_items is not None or max_items is not None:
        each = items if items is not _let_through else None

        def check_array(value: Any) -> str | None:
            if value.__class__ is not list:
                return None
            if (min_items is not None and len(value) < min_items) or (
                max_items is not None and len(value) > max_items
            ):
                return f": expected {min_items}..{max_items} items, got {len(value)}"
            if each is not None:
                for index, item in enumerate(value):
                    error = each(item)
                    if error is not None:
                        return f"[{index}]{error}"
            return None

        steps.append(check_array)
    if not steps:
        return _let_through
    if len(steps) == 1:
        return steps[0]
    if len(steps) == 2:
        first, second = steps

        def check_two(value: Any) -> str | None:
            error = first(value)
            return error if error is not None else second(value)

        return check_two

    def check_all(value: Any) -> str | None:
        for step in steps:
            error = step(value)
            if error is not None:
                return error
        return None

    return check_all


_CHECKS: dict[str, Check] = {}


def check_for(topic: str) -> Check | None:
    """The payload check of a microcell topic (compiled on first use), None for a topic microcell does not log."""
    check = _CHECKS.get(topic)
    if check is None:
        schema = TOPIC_SCHEMAS.get(topic)
        if schema is None and CAMERA_TOPIC.match(topic):
            schema = FOXGLOVE_COMPRESSED_IMAGE
        if schema is None:
            return None
        check = _CHECKS[topic] = compile_check(schema)
    return check
