"""The JSON schema in configs/ is generated from the models and kept fresh."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest
import yaml

from rpv_async.config._render import connection_schema, schema_text

CONFIGS = Path(__file__).resolve().parents[2] / "configs"


def test_schema_file_is_fresh() -> None:
    on_disk = (CONFIGS / "connection.schema.json").read_text()
    assert on_disk == schema_text(), (
        "configs/connection.schema.json is stale: run "
        "`rpv-conn schema -o configs/connection.schema.json`")


def _resolve(schema: dict[str, Any], node: dict[str, Any]) -> dict[str, Any]:
    ref = node.get("$ref")
    if ref:
        return _resolve(schema, schema["$defs"][ref.rsplit("/", 1)[1]])
    return node


def _keys_allowed(schema: dict[str, Any], node: dict[str, Any], data: Any) -> None:
    """A tiny structural check: every mapping key in ``data`` is a property the schema
    declares, and required properties are there (no jsonschema package needed)."""
    node = _resolve(schema, node)
    if "anyOf" in node:
        options = [_resolve(schema, o) for o in node["anyOf"]]
        objects = [o for o in options if o.get("type") == "object"]
        arrays = [o for o in options if o.get("type") == "array"]
        if isinstance(data, dict) and objects:
            _keys_allowed(schema, objects[0], data)
        elif isinstance(data, list) and arrays:
            _keys_allowed(schema, arrays[0], data)
        return
    if isinstance(data, dict) and "properties" in node:
        assert set(data) <= set(node["properties"]), (set(data) - set(node["properties"]))
        assert set(node.get("required", [])) <= set(data), node.get("required")
        for key, value in data.items():
            _keys_allowed(schema, node["properties"][key], value)
    elif isinstance(data, dict) and isinstance(node.get("additionalProperties"), dict):
        for value in data.values():
            _keys_allowed(schema, node["additionalProperties"], value)
    elif isinstance(data, list) and "items" in node:
        for item in data:
            _keys_allowed(schema, node["items"], item)


def test_examples_fit_the_schema() -> None:
    schema = connection_schema()
    paths = sorted(CONFIGS.glob("*.yaml"))
    assert paths, f"no example configs in {CONFIGS}"  # else the loop proves nothing
    for path in paths:
        _keys_allowed(schema, schema, yaml.safe_load(path.read_text()))
    # The checker itself must be able to fail: a stray key, top level and nested.
    example = yaml.safe_load(paths[0].read_text())
    with pytest.raises(AssertionError):
        _keys_allowed(schema, schema, {**example, "bogus": 1})
    with pytest.raises(AssertionError):
        _keys_allowed(schema, schema, {**example, "cluster": {**example["cluster"], "bogus": 1}})


def test_schema_spells_the_yaml_words() -> None:
    schema = json.loads(schema_text())
    defs = schema["$defs"]
    assert "from" in defs["InputSpec"]["properties"]
    assert "async" in defs["OutputSpec"]["properties"]
    assert "pc" not in defs["NodeSpec"].get("required", [])
    assert defs["ClusterSpec"]["required"] == ["sync"]
    string_form = defs["OutputRef"]["anyOf"][0]
    assert string_form["type"] == "string" and "pattern" in string_form
