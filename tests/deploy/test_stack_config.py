"""The image and the compose stack, validated without a container engine (CI has none).

- docker-compose.yml parses (PyYAML: the compose CLI is not installed, and its `config` command
  is the only part of it that would run here) and has the services, replicas, published ports
  (loopback only), health checks and start-up order the stack needs; every file it mounts exists.
- deploy/nginx/nginx.conf passes ``nginx -t`` as it is (the upstream is a variable resolved at
  request time, so the name ``api`` need not resolve here), and a copy pointed at a local
  backend proxies, answers its own health check and keeps /metrics in.
- deploy/prometheus/prometheus.yml passes ``promtool check config``.
- The Grafana dashboard parses, its queries pass ``promtool check rules``, and every metric,
  label and label value they name is one a real app exports (scraped from the app's /metrics,
  not a list kept here); the provisioned datasource is the one the dashboard names.
- The Dockerfile (read as text) is multi-stage, installs the serve lock from the CPU wheel index,
  copies the shipped checkpoint, runs as a non-root user with a HEALTHCHECK on /health/ready;
  .dockerignore lets in what it copies and keeps the rest out.

nginx and promtool are installed from Debian by the set-up if missing (tests/debian.py); without
them the tests fail, they never skip.
"""

from __future__ import annotations

import http.server
import json
import os
import re
import shlex
import signal
import subprocess
import sys
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any, ClassVar

import httpx
import pytest
from fastapi.testclient import TestClient

from curve_client.processes import free_port, http_ok, running
from service.main import create_app
from service.settings import Settings
from tests.debian import ensure_tool
from tests.deploy.stack import (
    COMPOSE,
    DASHBOARD,
    DOCKERFILE,
    DOCKERIGNORE,
    GRAFANA_PROVISIONING,
    JOB,
    NGINX_CONF,
    PROMETHEUS_CONF,
    ROOT,
    TARGET_LABELS,
    dashboard_queries,
    exported_series,
    load_yaml,
    selectors,
    with_interval,
)
from tests.service.helpers import frame_json, random_sequence

SERVICES = {"api", "redis", "nginx", "prometheus", "grafana"}
PUBLISHED = {
    "nginx": ["127.0.0.1:8080:8080"],
    "prometheus": ["127.0.0.1:9090:9090"],
    "grafana": ["127.0.0.1:3000:3000"],
}
API_PORT = 8000  # CURVE_PORT in the image


@pytest.fixture(scope="module")
def compose() -> dict[str, Any]:
    return load_yaml(COMPOSE)


@pytest.fixture(scope="module")
def services(compose: dict[str, Any]) -> dict[str, Any]:
    return compose["services"]


def environment(service: dict[str, Any]) -> dict[str, str]:
    """A service's environment, whichever of compose's two forms it is written in."""
    env = service.get("environment") or {}
    if isinstance(env, list):
        env = dict(item.split("=", 1) for item in env)
    return {k: str(v) for k, v in env.items()}


def seconds(duration: str) -> float:
    """A compose duration (``35s``, ``1m30s``) in seconds."""
    units = {"h": 3600, "m": 60, "s": 1, "ms": 0.001}
    parts = re.findall(r"(\d+(?:\.\d+)?)(ms|h|m|s)", duration)
    assert parts and "".join(n + u for n, u in parts) == duration, duration
    return sum(float(n) * units[u] for n, u in parts)


def bind_mounts(service: dict[str, Any]) -> dict[str, str]:
    """``{container path: host path}`` of a service's bind mounts (short syntax)."""
    mounts = {}
    for volume in service.get("volumes", []):
        source, target = volume.split(":")[:2]
        if source.startswith((".", "/")):
            mounts[target] = source
    return mounts


# --- docker-compose.yml ---------------------------------------------------------------------------
def test_compose_has_the_stack_two_api_replicas_over_redis(services: dict[str, Any]) -> None:
    assert set(services) == SERVICES
    api = services["api"]
    assert api["build"] in (".", {"context": "."})
    assert api["deploy"]["replicas"] == 2
    assert environment(api)["CURVE_SESSION_STORE"] == "redis://redis:6379/0"
    assert "container_name" not in api  # it would forbid a second replica
    assert "ports" not in api  # two replicas cannot share a host port: nginx is the way in
    # The drain (CURVE_SHUTDOWN_GRACE_S, 30 s by default) must end before Docker's SIGKILL.
    grace = float(environment(api).get("CURVE_SHUTDOWN_GRACE_S", 30))
    assert seconds(api["stop_grace_period"]) > grace


def test_api_sets_valid_settings_and_only_non_defaults(
    services: dict[str, Any], monkeypatch: pytest.MonkeyPatch
) -> None:
    for name in [n for n in os.environ if n.startswith("CURVE_")]:
        monkeypatch.delenv(name)  # the defaults, not the developer's
    env = {k.removeprefix("CURVE_").lower(): v for k, v in environment(services["api"]).items()}
    assert set(env) <= set(Settings.model_fields), set(env) - set(Settings.model_fields)
    parsed, defaults = Settings(**env), Settings()  # the values parse
    # A value equal to its default would be a second copy of it, free to drift.
    assert all(getattr(parsed, k) != getattr(defaults, k) for k in env), env


def test_redis_persists_with_aof_on_a_volume(compose: dict[str, Any]) -> None:
    redis = compose["services"]["redis"]
    command = redis["command"]
    command = shlex.split(command) if isinstance(command, str) else [str(c) for c in command]
    assert command[0] == "redis-server"
    assert command[command.index("--appendonly") + 1] == "yes"
    # Every acknowledged frame on disk before its answer (README, "When Redis fails").
    assert command[command.index("--appendfsync") + 1] == "always"
    volume = next(v for v in redis["volumes"] if v.endswith(":/data"))
    assert volume.split(":")[0] in compose["volumes"]  # a named volume, kept across restarts


def test_published_ports_are_loopback_only(services: dict[str, Any]) -> None:
    published = {name: s["ports"] for name, s in services.items() if "ports" in s}
    assert published == PUBLISHED
    for ports in published.values():
        assert all(str(p).startswith("127.0.0.1:") for p in ports)


def test_no_published_port_is_the_one_make_serve_listens_on(
    services: dict[str, Any], monkeypatch: pytest.MonkeyPatch
) -> None:
    for name in [n for n in os.environ if n.startswith("CURVE_")]:
        monkeypatch.delenv(name)
    serve_port = Settings().port  # `make serve` runs `curve serve` with the defaults
    host_ports = {int(p.split(":")[1]) for s in services.values() for p in s.get("ports", [])}
    assert serve_port not in host_ports, "the stack and `make serve` could not run side by side"


def test_grafana_has_no_default_password_and_compose_refuses_to_start_without_one(
    services: dict[str, Any],
) -> None:
    password = environment(services["grafana"])["GF_SECURITY_ADMIN_PASSWORD"]
    # `${VAR:?message}`: compose stops with the message when VAR is unset or empty.
    assert re.fullmatch(r"\$\{GRAFANA_ADMIN_PASSWORD:\?[^}]+\}", password), password
    # No secret anywhere with a default value (`${VAR:-x}`, `${VAR-x}`) or written in.
    text = COMPOSE.read_text()
    for name, operator in re.findall(r"\$\{(\w+)(:?[-?]|\})", text):
        if re.search(r"PASSWORD|SECRET|TOKEN|KEY", name):
            assert operator in (":?", "?"), (name, operator)
    assert "GF_SECURITY_ADMIN_PASSWORD: admin" not in text


def healthcheck_commands(services: dict[str, Any]) -> dict[str, list[str]]:
    """The api's health check in compose and the image's, as argv lists."""
    compose_test = services["api"]["healthcheck"]["test"]
    assert compose_test[0] == "CMD"
    runtime = stages(DOCKERFILE)[-1]
    image = [args for keyword, args in runtime if keyword == "HEALTHCHECK"][-1]
    return {"compose": compose_test[1:], "image": json.loads(image.split(" CMD ", 1)[1])}


def test_the_health_checks_ask_the_port_curve_port_names(
    services: dict[str, Any], backend: tuple[int, list[str]]
) -> None:
    """Run as the container would, against a server on another port than 8000: each check
    passes when CURVE_PORT names that port, and fails when nothing listens there."""
    port, seen = backend
    for name, argv in healthcheck_commands(services).items():
        assert argv[0] == "python"
        command = [sys.executable, "-S", *argv[1:]]  # stdlib only: no site-packages to load
        env = {"PATH": os.environ["PATH"], "CURVE_PORT": str(port)}
        done = subprocess.run(command, env=env, capture_output=True, text=True, timeout=30)
        assert done.returncode == 0, (name, done.stderr)
        assert seen[-1] == "/health/ready", name
        env["CURVE_PORT"] = str(free_port())  # nothing there
        done = subprocess.run(command, env=env, capture_output=True, text=True, timeout=30)
        assert done.returncode != 0, name


def test_every_service_has_a_health_check_and_starts_after_what_it_needs(
    services: dict[str, Any],
) -> None:
    for name, service in services.items():
        test = service["healthcheck"]["test"]
        assert test[0] in ("CMD", "CMD-SHELL") and len(test) > 1, name
    assert "/health/ready" in " ".join(services["api"]["healthcheck"]["test"])
    needs = {
        name: {dep: spec["condition"] for dep, spec in service.get("depends_on", {}).items()}
        for name, service in services.items()
    }
    assert needs == {
        "api": {"redis": "service_healthy"},
        "redis": {},
        "nginx": {"api": "service_healthy"},
        "prometheus": {"api": "service_started"},
        "grafana": {"prometheus": "service_healthy"},
    }


def test_mounted_files_exist_and_named_volumes_are_declared(compose: dict[str, Any]) -> None:
    services = compose["services"]
    for service in services.values():
        for source in bind_mounts(service).values():
            assert (ROOT / source).exists(), source
        for volume in service.get("volumes", []):
            source = volume.split(":")[0]
            if not source.startswith((".", "/")):
                assert source in compose["volumes"], source
    assert bind_mounts(services["nginx"]) == {"/etc/nginx/nginx.conf": "./deploy/nginx/nginx.conf"}
    assert bind_mounts(services["prometheus"]) == {
        "/etc/prometheus/prometheus.yml": "./deploy/prometheus/prometheus.yml"
    }
    command = services["prometheus"]["command"]
    assert "--config.file=/etc/prometheus/prometheus.yml" in command


# --- nginx ----------------------------------------------------------------------------------------
def conf_without_comments(path: Path) -> str:
    return "\n".join(line.split("#", 1)[0] for line in path.read_text().splitlines())


def test_nginx_config_passes_nginx_t(tmp_path: Path) -> None:
    nginx = ensure_tool("nginx", "nginx")
    done = subprocess.run(
        [nginx, "-t", "-c", str(NGINX_CONF), "-p", str(tmp_path), "-e", str(tmp_path / "err.log")],
        capture_output=True,
        text=True,
        timeout=30,
    )
    assert done.returncode == 0, done.stderr
    assert "test is successful" in done.stderr


def test_nginx_balances_round_robin_over_the_api_name(services: dict[str, Any]) -> None:
    conf = conf_without_comments(NGINX_CONF)
    # No stickiness: none of nginx's affinity directives.
    for directive in ("ip_hash", "hash", "sticky", "least_conn", "random"):
        assert not re.search(rf"^\s*{directive}\b", conf, re.MULTILINE), directive
    # The name is resolved at request time through Docker's DNS (a variable in proxy_pass),
    # so every replica's address is a peer, and a restarted replica's new one is picked up.
    assert re.search(r"^\s*resolver\s+127\.0\.0\.11\b.*\bvalid=", conf, re.MULTILINE)
    upstream = re.search(r"set\s+\$(\w+)\s+http://([\w-]+):(\d+);", conf)
    assert upstream is not None
    variable, host, port = upstream.groups()
    assert re.search(rf"proxy_pass\s+\${variable};", conf)
    assert host == "api" and host in services and int(port) == API_PORT
    listen = re.search(r"listen\s+(\d+);", conf)
    assert listen is not None
    (published,) = PUBLISHED["nginx"]
    assert services["nginx"]["ports"] == [f"{published.rsplit(':', 1)[0]}:{listen.group(1)}"]


class _Backend(http.server.BaseHTTPRequestHandler):
    """Answers every GET with its path; records the paths it was asked for."""

    seen: ClassVar[list[str]] = []

    def do_GET(self) -> None:
        self.seen.append(self.path)
        body = json.dumps({"path": self.path}).encode()
        self.send_response(200)
        self.send_header("Content-Type", "application/json")
        self.send_header("Content-Length", str(len(body)))
        self.end_headers()
        self.wfile.write(body)

    def log_message(self, *args: Any) -> None:
        pass


@pytest.fixture
def backend() -> Iterator[tuple[int, list[str]]]:
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), _Backend)
    _Backend.seen = []
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        yield server.server_address[1], _Backend.seen
    finally:
        server.shutdown()
        server.server_close()


def test_nginx_config_proxies_to_a_replica(tmp_path: Path, backend: tuple[int, list[str]]) -> None:
    # The same file with `api:8000` replaced by a local backend (an address needs no resolver)
    # and the listener moved to a free loopback port: what the replicas get through it.
    nginx = ensure_tool("nginx", "nginx")
    backend_port, seen = backend
    port = free_port()
    conf = NGINX_CONF.read_text()
    conf = conf.replace("http://api:8000", f"http://127.0.0.1:{backend_port}")
    conf = re.sub(r"listen\s+\d+;", f"listen 127.0.0.1:{port};", conf)
    conf = conf.replace("pid /tmp/nginx.pid;", f"pid {tmp_path / 'nginx.pid'};")
    conf = conf.replace("access_log /dev/stdout", f"access_log {tmp_path / 'access.log'}")
    (tmp_path / "nginx.conf").write_text(conf)
    command = [nginx, "-c", str(tmp_path / "nginx.conf"), "-p", str(tmp_path)]
    url = f"http://127.0.0.1:{port}"
    with (tmp_path / "stderr.log").open("wb") as stderr, running(
        [*command, "-e", str(tmp_path / "err.log"), "-g", "daemon off;"],
        http_ok(f"{url}/nginx/health"), what="nginx", timeout_s=10, every_s=0.05,
        sig=signal.SIGQUIT,  # graceful stop of this master (and its workers)
        grace_s=10, log=(tmp_path / "stderr.log").read_text,
        stdout=subprocess.DEVNULL, stderr=stderr,
    ):  # fmt: skip
        assert seen == []
        ready = httpx.get(f"{url}/health/ready?x=1", timeout=5)
        assert ready.status_code == 200 and ready.json() == {"path": "/health/ready?x=1"}
        assert httpx.get(f"{url}/metrics", timeout=5).status_code == 404
        assert seen == ["/health/ready?x=1"]  # /metrics never reached the replica


# --- Prometheus -----------------------------------------------------------------------------------
def test_prometheus_config_passes_promtool() -> None:
    promtool = ensure_tool("promtool", "prometheus")
    done = subprocess.run(
        [promtool, "check", "config", str(PROMETHEUS_CONF)],
        capture_output=True,
        text=True,
        timeout=30,
    )
    assert done.returncode == 0, done.stdout + done.stderr


def test_prometheus_scrapes_every_api_replica(services: dict[str, Any]) -> None:
    (job,) = load_yaml(PROMETHEUS_CONF)["scrape_configs"]
    assert job["job_name"] == JOB and job.get("metrics_path", "/metrics") == "/metrics"
    # Service discovery by the compose name: one target per replica's A record.
    (sd,) = job["dns_sd_configs"]
    assert sd["names"] == ["api"] and sd["type"] == "A" and sd["port"] == API_PORT
    assert "api" in services


# --- Grafana --------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def exported(checkpoint_path: Path) -> dict[str, dict[str, set[str]]]:
    """What a real app's /metrics exports after some traffic: ``{sample: {label: values}}``."""
    with pytest.MonkeyPatch.context() as patch:
        for name in [n for n in os.environ if n.startswith("CURVE_")]:
            patch.delenv(name)
        with TestClient(create_app(Settings(checkpoint=checkpoint_path))) as client:
            frames = [frame_json(f) for f in random_sequence(3, 3)]
            for frame in frames:
                assert client.post("/v1/sessions/d/frames", json=frame).status_code == 200
            assert client.post("/v1/sessions/d/frames", json=frames[0]).status_code == 409
            assert client.post("/v1/predict", json={"frames": frames}).status_code == 200
            assert client.get("/health/ready").status_code == 200
            return exported_series(client.get("/metrics").text)


def test_dashboard_queries_name_only_exported_metrics_and_labels(
    exported: dict[str, dict[str, set[str]]],
) -> None:
    queries = dashboard_queries()
    assert queries
    for expr in queries:
        found = selectors(expr)
        assert found, expr
        for selector in found:
            assert selector.metric in exported, (selector.metric, expr)
            labels = exported[selector.metric]
            for label, op, value in selector.matchers:
                if label == "job":
                    assert (op, value) == ("=", JOB), expr
                elif label not in TARGET_LABELS:
                    assert label in labels, (label, expr)
                    if op == "=":
                        assert value in labels[label], (label, value, sorted(labels[label]))


def test_dashboard_shows_traffic_latency_inference_drift_and_sessions() -> None:
    named = {s.metric for expr in dashboard_queries() for s in selectors(expr)}
    families = {re.sub(r"_(bucket|sum|count|total)$", "", name) for name in named}
    assert {
        "curve_http_request_duration_seconds",  # request rate and latency quantiles
        "curve_inference_duration_seconds",  # queue vs compute
        "curve_batch_size",
        "curve_uncertainty_drift",
        "curve_uncertainty_drift_detected",
        "curve_sessions_active",
        "curve_sessions_evicted",
    } <= families
    queries = " ".join(dashboard_queries())
    assert "histogram_quantile(" in queries and "stage)" in queries  # queue and compute apart


def test_dashboard_queries_are_valid_promql(tmp_path: Path) -> None:
    # promtool parses each query as a recording rule's expression (the syntax check; the names
    # are checked above).
    promtool = ensure_tool("promtool", "prometheus")
    rules = [
        {"record": f"curve:dashboard_query_{i}", "expr": with_interval(expr, "1m")}
        for i, expr in enumerate(dashboard_queries())
    ]
    path = tmp_path / "dashboard-rules.yml"
    path.write_text(json.dumps({"groups": [{"name": "dashboard", "rules": rules}]}))  # YAML
    done = subprocess.run(
        [promtool, "check", "rules", str(path)], capture_output=True, text=True, timeout=30
    )
    assert done.returncode == 0, done.stdout + done.stderr


def test_grafana_provisions_the_datasource_and_the_dashboard(services: dict[str, Any]) -> None:
    dashboard = json.loads(DASHBOARD.read_text())
    (datasource,) = load_yaml(GRAFANA_PROVISIONING / "datasources" / "prometheus.yml")[
        "datasources"
    ]
    assert datasource["type"] == "prometheus"
    assert datasource["url"] == "http://prometheus:9090" and "prometheus" in services
    # $__rate_interval is four of Grafana's scrape intervals: it must know the job's.
    (job,) = load_yaml(PROMETHEUS_CONF)["scrape_configs"]
    assert datasource["jsonData"]["timeInterval"] == job["scrape_interval"]

    def uids(panels: list[dict[str, Any]]) -> set[str]:
        found = set()
        for panel in panels:
            for item in [panel, *panel.get("targets", [])]:
                if "datasource" in item:
                    found.add(item["datasource"]["uid"])
            found |= uids(panel.get("panels", []))
        return found

    assert uids(dashboard["panels"]) == {datasource["uid"]}
    (provider,) = load_yaml(GRAFANA_PROVISIONING / "dashboards" / "curve.yml")["providers"]
    mounts = bind_mounts(services["grafana"])
    assert mounts[provider["options"]["path"]] == "./deploy/grafana/dashboards"
    assert mounts["/etc/grafana/provisioning"] == "./deploy/grafana/provisioning"


# --- Dockerfile and .dockerignore -----------------------------------------------------------------
def instructions(path: Path) -> list[tuple[str, str]]:
    """``(INSTRUCTION, arguments)`` of a Dockerfile: comments dropped, continuations joined."""
    text = re.sub(r"^\s*#.*\n", "", path.read_text(), flags=re.MULTILINE)
    text = re.sub(r"\\\n", " ", text)
    found = []
    for line in text.splitlines():
        if line.strip():
            keyword, _, rest = line.strip().partition(" ")
            found.append((keyword.upper(), " ".join(rest.split())))
    return found


def stages(path: Path) -> list[list[tuple[str, str]]]:
    """The instructions of each build stage (each opens with its FROM)."""
    found: list[list[tuple[str, str]]] = []
    for keyword, args in instructions(path):
        if keyword == "FROM":
            found.append([])
        if found:
            found[-1].append((keyword, args))
    return found


def test_dockerfile_is_multi_stage_cpu_torch_non_root_with_a_health_check() -> None:
    build, runtime = stages(DOCKERFILE)
    build_text = " ".join(args for _, args in build)
    assert "https://download.pytorch.org/whl/cpu" in build_text
    assert "-r requirements/serve.lock" in build_text
    assert any(k == "COPY" and args.startswith("--from=build ") for k, args in runtime)

    def last(keyword: str) -> str:
        return [args for k, args in runtime if k == keyword][-1]

    user = last("USER").split(":")[0]
    assert user not in ("root", "0")
    copies = [args.split() for k, args in runtime if k == "COPY"]
    weights = next(c for c in copies if "weights/curve-v3.safetensors" in c)
    assert "weights/curve-v3.json" in weights and weights[-1] == "/app/weights/"
    env = " ".join(args for k, args in runtime if k == "ENV")
    assert "CURVE_HOST=0.0.0.0" in env and "CURVE_CHECKPOINT=/app/weights/curve-v3" in env
    assert "/health/ready" in last("HEALTHCHECK")
    assert json.loads(last("ENTRYPOINT")) == ["curve", "serve"]


def ignored(path: str, patterns: list[str]) -> bool:
    """Whether .dockerignore ``patterns`` keep ``path`` (relative, with /) out of the context.

    Docker's rules: the last pattern that matches decides, ``!`` lets back in, and a pattern
    that matches a folder matches everything under it.
    """

    def regex(pattern: str) -> re.Pattern[str]:
        out, i = "", 0
        while i < len(pattern):
            if pattern.startswith("**/", i):
                out, i = out + "(?:.*/)?", i + 3
            elif pattern.startswith("**", i):
                out, i = out + ".*", i + 2
            else:
                out += {"*": "[^/]*", "?": "[^/]"}.get(pattern[i], re.escape(pattern[i]))
                i += 1
        return re.compile(out)

    parts = path.split("/")
    prefixes = ["/".join(parts[: n + 1]) for n in range(len(parts))]
    verdict = False
    for pattern in patterns:
        negated = pattern.startswith("!")
        compiled = regex(pattern.lstrip("!").strip("/"))
        if any(compiled.fullmatch(p) for p in prefixes):
            verdict = not negated
    return verdict


def test_dockerignore_lets_in_what_the_image_copies_and_nothing_else() -> None:
    patterns = [
        line.strip()
        for line in DOCKERIGNORE.read_text().splitlines()
        if line.strip() and not line.startswith("#")
    ]
    sources = []
    for keyword, args in instructions(DOCKERFILE):
        if keyword == "COPY" and not args.startswith("--from="):
            sources += [a for a in args.split()[:-1] if not a.startswith("--")]
    copied = []
    for source in sources:
        path = ROOT / source
        assert path.exists(), source
        files = [path] if path.is_file() else [p for p in path.rglob("*") if p.is_file()]
        copied += [p.relative_to(ROOT).as_posix() for p in files]
    copied = [p for p in copied if "__pycache__" not in p and not p.endswith(".pyc")]
    assert "weights/curve-v3.safetensors" in copied
    assert [p for p in copied if ignored(p, patterns)] == []
    for kept_out in (
        ".venv/bin/python",
        ".git/HEAD",
        "tests/conftest.py",
        "weights/curve-v1.safetensors",
        "service/__pycache__/main.cpython-311.pyc",
        "reports/x.md",
        "docker-compose.yml",
    ):
        assert ignored(kept_out, patterns), kept_out
