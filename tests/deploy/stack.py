"""The deployment files (docker-compose.yml, Dockerfile, deploy/) and what the tests read from them:
the dashboard's PromQL selectors and the series a service exports.

Shared by the stack validation (tests/deploy/test_stack_config.py) and the real Prometheus run
(tests/service/metrics/test_prometheus.py).
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml
from prometheus_client.parser import text_string_to_metric_families

ROOT = Path(__file__).resolve().parents[2]
COMPOSE = ROOT / "docker-compose.yml"
DOCKERFILE = ROOT / "Dockerfile"
DOCKERIGNORE = ROOT / ".dockerignore"
DEPLOY = ROOT / "deploy"
NGINX_CONF = DEPLOY / "nginx" / "nginx.conf"
PROMETHEUS_CONF = DEPLOY / "prometheus" / "prometheus.yml"
GRAFANA_PROVISIONING = DEPLOY / "grafana" / "provisioning"
DASHBOARD = DEPLOY / "grafana" / "dashboards" / "curve.json"
# The Prometheus job that scrapes the replicas (deploy/prometheus/prometheus.yml).
JOB = "curve"
# Labels Prometheus adds to every scraped series (they are not the service's).
TARGET_LABELS = frozenset({"job", "instance"})


def load_yaml(path: Path) -> Any:
    return yaml.safe_load(path.read_text())


def dashboard_queries(dashboard: dict[str, Any] | None = None) -> list[str]:
    """Every ``expr`` of the dashboard's panels (rows' nested panels included)."""
    dashboard = dashboard if dashboard is not None else json.loads(DASHBOARD.read_text())

    def walk(panels: list[dict[str, Any]]) -> list[str]:
        found = []
        for panel in panels:
            found += [t["expr"] for t in panel.get("targets", []) if "expr" in t]
            found += walk(panel.get("panels", []))
        return found

    return walk(dashboard["panels"])


def with_interval(expr: str, interval: str) -> str:
    """``expr`` with Grafana's interval variables replaced, as Prometheus itself would take it."""
    return re.sub(r"\$__(rate_)?interval|\$\{__(rate_)?interval\}", interval, expr)


# --- PromQL selectors -----------------------------------------------------------------------------
# Not a PromQL parser (promtool checks the syntax): a tokenizer good enough to tell which names in
# an expression are metrics, and which label matchers each carries.
_TOKEN = re.compile(
    r"""
    (?P<ws>\s+)
  | (?P<str>"(?:[^"\\]|\\.)*"|'(?:[^'\\]|\\.)*'|`[^`]*`)
  | (?P<var>\$\{?\w+\}?)
  | (?P<range>\[[^\]]*\])
  | (?P<num>\d[\w.]*)
  | (?P<ident>[A-Za-z_:][\w:]*)
  | (?P<op>=~|!~|!=|==|<=|>=|[-+*/%^<>=(){},])
    """,
    re.VERBOSE,
)
# Modifiers followed by a label list, e.g. ``sum by (le) (...)``, ``a / on (instance) b``.
_GROUPING = frozenset({"by", "without", "on", "ignoring", "group_left", "group_right"})
_KEYWORDS = frozenset({"and", "or", "unless", "bool", "offset", "inf", "nan", "atan2"})
_AGGREGATIONS = frozenset(
    {"sum", "min", "max", "avg", "group", "stddev", "stdvar", "count", "count_values"}
    | {"bottomk", "topk", "quantile"}
)


@dataclass(frozen=True)
class Selector:
    """One vector selector: ``metric{label op "value", ...}``."""

    metric: str
    matchers: tuple[tuple[str, str, str], ...]


def _tokens(expr: str) -> list[tuple[str, str]]:
    tokens, pos = [], 0
    while pos < len(expr):
        match = _TOKEN.match(expr, pos)
        if match is None:
            raise ValueError(f"cannot tokenize {expr!r} at {pos}: {expr[pos:]!r}")
        if match.lastgroup != "ws":
            tokens.append((match.lastgroup or "", match.group()))
        pos = match.end()
    return tokens


def _unquote(text: str) -> str:
    if text[0] == '"':
        return json.loads(text)
    return text[1:-1]


def _matchers(tokens: list[tuple[str, str]], i: int) -> tuple[list[tuple[str, str, str]], int]:
    """The matchers of the ``{...}`` opening at ``tokens[i]``, and the index after its ``}``."""
    found, i = [], i + 1
    while tokens[i][1] != "}":
        (_, label), (_, op), (kind, value) = tokens[i : i + 3]
        if kind != "str":
            raise ValueError(f"label matcher {label}{op}{value} has no string value")
        found.append((label, op, _unquote(value)))
        i += 3
        if tokens[i][1] == ",":
            i += 1
    return found, i + 1


def _after_parens(tokens: list[tuple[str, str]], i: int) -> int:
    """The index after the ``)`` matching the ``(`` at ``tokens[i]``."""
    depth = 0
    for j in range(i, len(tokens)):
        depth += {"(": 1, ")": -1}.get(tokens[j][1], 0)
        if depth == 0:
            return j + 1
    raise ValueError("unbalanced parentheses")


def selectors(expr: str) -> list[Selector]:
    """The vector selectors of a PromQL expression, in order."""
    tokens, found, i = _tokens(expr), [], 0
    while i < len(tokens):
        kind, text = tokens[i]
        following = tokens[i + 1][1] if i + 1 < len(tokens) else ""
        if kind == "ident" and text in _GROUPING:
            i = _after_parens(tokens, i + 1) if following == "(" else i + 1
        elif kind == "ident" and (
            text.lower() in _KEYWORDS
            or following == "("  # a function or an aggregation
            or (text in _AGGREGATIONS and following in ("by", "without"))
        ):
            i += 1
        elif kind == "ident":
            matchers: list[tuple[str, str, str]] = []
            i += 1
            if following == "{":
                matchers, i = _matchers(tokens, i)
            found.append(Selector(text, tuple(matchers)))
        elif text == "{":  # a bare ``{__name__="..."}``
            matchers, i = _matchers(tokens, i)
            names = [v for label, op, v in matchers if label == "__name__" and op == "="]
            rest = tuple(m for m in matchers if m[0] != "__name__")
            found.append(Selector(names[0] if names else "", rest))
        else:
            i += 1
    return found


# --- what a service exports -----------------------------------------------------------------------
def exported_series(exposition: str) -> dict[str, dict[str, set[str]]]:
    """``{sample name: {label: values seen}}`` of a Prometheus text exposition (a /metrics body).

    Sample names, not family names: ``curve_batch_size_bucket``, ``curve_frames_total``.
    """
    series: dict[str, dict[str, set[str]]] = {}
    for family in text_string_to_metric_families(exposition):
        for sample in family.samples:
            labels = series.setdefault(sample.name, {})
            for label, value in sample.labels.items():
                labels.setdefault(label, set()).add(value)
    return series
