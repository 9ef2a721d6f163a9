"""The app's OpenAPI document as YAML (``curve openapi`` / ``make openapi`` -> ``openapi.yaml``)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml

from service.main import create_app
from service.settings import Settings


def openapi_document() -> dict[str, Any]:
    """The schema the app serves at ``/openapi.json`` (independent of the environment)."""
    return create_app(Settings()).openapi()


class _Dumper(yaml.SafeDumper):
    """Multi-line strings (descriptions) as literal blocks, so the YAML reads like the docs."""


def _str(dumper: yaml.SafeDumper, value: str) -> yaml.ScalarNode:
    style = "|" if "\n" in value else None
    return dumper.represent_scalar("tag:yaml.org,2002:str", value, style=style)


_Dumper.add_representer(str, _str)


def to_yaml(document: dict[str, Any]) -> str:
    return yaml.dump(document, Dumper=_Dumper, sort_keys=False, allow_unicode=True, width=100)


def write_openapi(target: Path) -> None:
    target.write_text(to_yaml(openapi_document()))
