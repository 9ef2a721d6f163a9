"""The client's typed results cover the app's response schemas, read from ``openapi.yaml`` now.

The client may not import the service, so its result classes are its own; these tests keep them
the schemas' mirror: every route the client calls exists with the document it decodes, and every
field of every schema reachable from those documents is a field of the client class of the same
name, of the same type. A field added to a response schema fails here until the client has it.
"""

from __future__ import annotations

import dataclasses
import types
import typing
from pathlib import Path
from typing import Any

import pytest
import yaml

import curve_client
from curve_client import results
from curve_client.calls import ROUTES, Route

ROOT = Path(__file__).resolve().parents[2]
SCALARS = {"integer": int, "number": float, "boolean": bool, "string": str}


@pytest.fixture(scope="module")
def spec() -> dict[str, Any]:
    return yaml.safe_load((ROOT / "openapi.yaml").read_text())


def success(spec: dict[str, Any], route: Route) -> tuple[str, str | None]:
    """The status and the schema name of the route's documented success."""
    operation = spec["paths"][route.path][route.method.lower()]
    status = next(s for s in operation["responses"] if s.startswith("2"))
    content = operation["responses"][status].get("content")
    if content is None:
        return status, None
    return status, content["application/json"]["schema"]["$ref"].rsplit("/", 1)[-1]


def expected_hint(prop: dict[str, Any]) -> Any:
    """The Python type a JSON-schema property decodes to in the client."""
    if "$ref" in prop:
        return getattr(results, prop["$ref"].rsplit("/", 1)[-1])
    if "anyOf" in prop:
        options = [o for o in prop["anyOf"] if o.get("type") != "null"]
        (inner,) = options
        nullable = len(options) < len(prop["anyOf"])
        return expected_hint(inner) | None if nullable else expected_hint(inner)
    kind = prop.get("type")
    if kind == "array" and "prefixItems" in prop:
        return tuple[tuple(expected_hint(p) for p in prop["prefixItems"])]  # type: ignore[misc]
    if kind == "array":
        return tuple[expected_hint(prop["items"]), ...]  # type: ignore[misc]
    if kind == "object":
        return dict[str, Any]
    if "const" in prop:
        return type(prop["const"])
    return SCALARS[kind]


def references(schema: dict[str, Any]) -> set[str]:
    found: set[str] = set()

    def walk(node: Any) -> None:
        if isinstance(node, dict):
            if "$ref" in node:
                found.add(node["$ref"].rsplit("/", 1)[-1])
            for value in node.values():
                walk(value)
        elif isinstance(node, list):
            for value in node:
                walk(value)

    walk(schema.get("properties", {}))
    return found


def read_schemas(spec: dict[str, Any]) -> set[str]:
    """Every schema the client decodes: the routes' documents, the problem, what they refer to."""
    schemas = spec["components"]["schemas"]
    todo = {name for route in ROUTES if (name := success(spec, route)[1])} | {"Problem"}
    seen: set[str] = set()
    while todo:
        name = todo.pop()
        seen.add(name)
        todo |= references(schemas[name]) - seen
    return seen


def test_every_route_the_client_calls_answers_the_document_it_decodes(
    spec: dict[str, Any],
) -> None:
    for route in ROUTES:
        assert route.method.lower() in spec["paths"].get(route.path, {}), route
        status, schema = success(spec, route)
        expected = None if route.result is None else route.result.__name__
        assert schema == expected, (route, status)


def test_every_schema_field_is_a_client_field_of_the_same_type(spec: dict[str, Any]) -> None:
    schemas = spec["components"]["schemas"]
    names = read_schemas(spec)
    assert {"FrameResponse", "FrameGraph", "GraphEdge", "Problem", "FieldError"} <= names
    for name in sorted(names):
        schema, cls = schemas[name], getattr(results, name, None)
        assert cls is not None, f"the client has no class for the schema {name}"
        hints = typing.get_type_hints(cls)
        fields = {f.name: f for f in dataclasses.fields(cls) if f.name != "extra"}
        required = set(schema.get("required", []))
        for prop, definition in schema["properties"].items():
            assert prop in fields, f"{name}.{prop} is in openapi.yaml but not in the client"
            assert hints[prop] == expected_hint(definition), (name, prop, hints[prop])
            if prop not in required:  # a server may leave it out: the client must not need it
                assert fields[prop].default is not dataclasses.MISSING, (name, prop)
        for extra in set(fields) - set(schema["properties"]):
            # A field the server does not send (yet, or any more) is tolerated only as optional.
            hint = hints[extra]
            assert typing.get_origin(hint) in (typing.Union, types.UnionType), (name, extra)
            assert fields[extra].default is None, (name, extra)


def test_unknown_fields_are_kept_in_extra_and_missing_optional_ones_are_none() -> None:
    answer = {
        "session_id": "s",
        "frame_index": 3,
        "window": {"capacity": 10, "frames": 4, "complete": False, "new_window_field": 1},
        "collision_probability": 1,  # a JSON integer for a float
        "uncertainty": 0.25,
        "uncertain": False,
        "graph": None,
        "model": {"name": "curve", "version": "3.1.0"},
        "aleatoric": 0.1,
    }
    decoded = results.FrameResponse.from_json(answer)
    assert decoded.extra == {"aleatoric": 0.1}
    assert decoded.window.extra == {"new_window_field": 1}
    assert decoded.shift_score is None and decoded.graph is None
    assert decoded.collision_probability == 1.0 and isinstance(decoded.collision_probability, float)
    with pytest.raises(results.ResponseError, match="session_id"):
        results.FrameResponse.from_json({k: v for k, v in answer.items() if k != "session_id"})
    with pytest.raises(results.ResponseError, match="expected a JSON object"):
        results.SessionInfo.from_json([1, 2])


def test_the_examples_of_openapi_decode(spec: dict[str, Any]) -> None:
    schemas = spec["components"]["schemas"]
    for name in read_schemas(spec):
        for example in schemas[name].get("examples", []):
            decoded = getattr(results, name).from_json(example)
            if not schemas[name].get("additionalProperties"):  # the problem's extensions
                assert not decoded.extra, (name, decoded.extra)


def test_the_package_exports_resolve() -> None:
    for name in curve_client.__all__:
        assert getattr(curve_client, name) is not None
    with pytest.raises(AttributeError):
        _ = curve_client.Nothing  # type: ignore[attr-defined]
