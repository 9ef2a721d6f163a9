"""The Kubernetes manifests (deploy/k8s/), validated offline and checked against the code.

- Every manifest, the Secret example included, validates against the Kubernetes API's JSON
  schemas (``kubernetes_validate``, strict: an unknown or misspelt field fails) for the oldest
  version the manifests need (1.30: the preStop ``sleep`` action on by default) and the newest
  the pinned package ships (1.37).
- What the schemas cannot know is read from the code: the probe paths are GET routes of the app
  and open without an API key; the container port is the settings' default and the image's; the
  kill deadline outlasts the preStop, the drain and the server's backstop; the pod runs as the
  image's uid/gid; every ``CURVE_*`` variable is a setting and the set parses; the Secret
  references resolve in the example; the HPA scales the Deployment; the Service and the PDB
  select its pods; the resources follow the measured CPU per frame (BENCHMARKS.md) as
  docs/deploy.md states the arithmetic.
"""

from __future__ import annotations

import math
import re
from pathlib import Path
from typing import Any

import kubernetes_validate
import pytest
import yaml
from fastapi.routing import iter_route_contexts
from fastapi.testclient import TestClient

from service.auth import AccessPolicy
from service.main import create_app
from service.server import BACKSTOP_S
from service.settings import Settings

ROOT = Path(__file__).resolve().parents[2]
K8S = ROOT / "deploy" / "k8s"
SECRET_EXAMPLE = K8S / "examples" / "secret.yaml"
DOCKERFILE = ROOT / "Dockerfile"
BENCHMARKS = ROOT / "BENCHMARKS.md"
DEPLOY_DOC = ROOT / "docs" / "deploy.md"
# The oldest Kubernetes the manifests need (lifecycle.preStop.sleep is beta and on by default
# from 1.30) and the newest schema set of the pinned kubernetes-validate (1.37.0).
KUBERNETES_VERSIONS = ("1.30", "1.37")
APPLIED = {"Deployment", "Service", "PodDisruptionBudget", "HorizontalPodAutoscaler"}


def load_all(path: Path) -> list[dict[str, Any]]:
    return [doc for doc in yaml.safe_load_all(path.read_text()) if doc is not None]


def manifest_files() -> list[Path]:
    return sorted(K8S.rglob("*.yaml")) + sorted(K8S.rglob("*.yml"))


@pytest.fixture(scope="module")
def applied() -> dict[str, dict[str, Any]]:
    """The resources ``kubectl apply -f deploy/k8s/`` creates (not recursive), by kind."""
    found: dict[str, dict[str, Any]] = {}
    for path in sorted(K8S.glob("*.y*ml")):
        for doc in load_all(path):
            assert doc["kind"] not in found, f"two {doc['kind']}s in deploy/k8s"
            found[doc["kind"]] = doc
    return found


@pytest.fixture(scope="module")
def deployment(applied: dict[str, dict[str, Any]]) -> dict[str, Any]:
    return applied["Deployment"]


@pytest.fixture(scope="module")
def pod(deployment: dict[str, Any]) -> dict[str, Any]:
    return deployment["spec"]["template"]["spec"]


@pytest.fixture(scope="module")
def container(pod: dict[str, Any]) -> dict[str, Any]:
    (only,) = pod["containers"]  # one process per pod: the service, no sidecar
    return only


@pytest.fixture(scope="module")
def secret() -> dict[str, Any]:
    (doc,) = load_all(SECRET_EXAMPLE)
    assert doc["kind"] == "Secret"
    return doc


def env_of(container: dict[str, Any], secret: dict[str, Any]) -> dict[str, str]:
    """The container's environment, Secret references resolved from the example."""
    env = {}
    for var in container["env"]:
        if "value" in var:
            env[var["name"]] = var["value"]
        else:
            ref = var["valueFrom"]["secretKeyRef"]
            assert ref["name"] == secret["metadata"]["name"], var["name"]
            env[var["name"]] = secret["stringData"][ref["key"]]
    return env


@pytest.fixture(scope="module")
def settings(container: dict[str, Any], secret: dict[str, Any]) -> Settings:
    """The pod's settings: the image's ``CURVE_*`` environment, then the container's."""
    image = {name: value for name, value in dockerfile_env().items() if name.startswith("CURVE_")}
    env = {**image, **env_of(container, secret)}
    with pytest.MonkeyPatch.context() as patch:
        for name in list(Settings.model_fields):
            patch.delenv(f"CURVE_{name.upper()}", raising=False)
        for name, value in env.items():
            patch.setenv(name, value)
        return Settings()


def runtime_stage() -> str:
    """The Dockerfile's last stage (what the image runs)."""
    return re.split(r"^FROM .*$", DOCKERFILE.read_text(), flags=re.MULTILINE)[-1]


def dockerfile_env() -> dict[str, str]:
    stage = re.sub(r"\\\n", " ", runtime_stage())
    env: dict[str, str] = {}
    for line in re.findall(r"^ENV (.*)$", stage, flags=re.MULTILINE):
        env.update(re.findall(r"(\w+)=(\S+)", line))
    return env


def quantity(value: str | int | float) -> float:
    """A Kubernetes quantity in base units (cores, bytes). The schema types it as any string."""
    match = re.fullmatch(r"([0-9.]+)(m|k|M|G|Ki|Mi|Gi)?", str(value))
    assert match, f"not a quantity: {value!r}"
    factor = {
        None: 1,
        "m": 1e-3,
        "k": 1e3,
        "M": 1e6,
        "G": 1e9,
        "Ki": 2**10,
        "Mi": 2**20,
        "Gi": 2**30,
    }
    return float(match[1]) * factor[match[2]]


def kubernetes_section() -> str:
    text = DEPLOY_DOC.read_text()
    match = re.search(r"^## Kubernetes\n(.*?)(?=^## |\Z)", text, flags=re.MULTILINE | re.DOTALL)
    assert match, "docs/deploy.md has no '## Kubernetes' section"
    return match[1]


# --- the schemas ----------------------------------------------------------------------------------


@pytest.mark.parametrize("version", KUBERNETES_VERSIONS)
@pytest.mark.parametrize("path", manifest_files(), ids=lambda p: str(p.relative_to(K8S)))
def test_manifest_validates_against_the_kubernetes_schema(path: Path, version: str) -> None:
    docs = load_all(path)
    assert docs, f"{path} is empty"
    for doc in docs:
        try:
            checked = kubernetes_validate.validate(doc, version, strict=True)
        except kubernetes_validate.ValidationError as exc:
            pytest.fail(f"{path.name} {doc.get('kind')} (Kubernetes {version}): {exc.message}")
        assert checked == version  # a schema of that very version, not an older fallback


def test_the_schemas_refuse_a_misspelt_field(deployment: dict[str, Any]) -> None:
    """Strict validation is what catches a typo (a field Kubernetes would silently drop)."""
    broken = yaml.safe_load(yaml.safe_dump(deployment))
    broken["spec"]["template"]["spec"]["terminationGracePeriodSecond"] = 45
    with pytest.raises(kubernetes_validate.ValidationError):
        kubernetes_validate.validate(broken, KUBERNETES_VERSIONS[-1], strict=True)


def test_the_applied_set_and_the_secret_example(applied: dict[str, dict[str, Any]]) -> None:
    # The Secret is an example in a subfolder: `kubectl apply -f deploy/k8s/` never creates one
    # with placeholder credentials.
    assert set(applied) == APPLIED
    names = {doc["metadata"]["name"] for doc in applied.values()}
    assert names == {"curve-risk"}
    assert [p.relative_to(K8S) for p in K8S.rglob("*.y*ml") if p.parent != K8S] == [
        SECRET_EXAMPLE.relative_to(K8S)
    ]


# --- the Deployment against the code --------------------------------------------------------------


def test_probes_are_routes_of_the_app_and_need_no_key(
    container: dict[str, Any], settings: Settings
) -> None:
    app = create_app(settings)
    # The routes as included (routers are kept nested: tests/service/http/test_frame_path.py).
    routes = {route.path for route in iter_route_contexts(app.routes) if "GET" in route.methods}
    policy = AccessPolicy.from_settings(settings)
    assert policy.tenants.enabled  # the example Secret turns keys on, as production would
    probes = {
        kind: container[kind]["httpGet"]
        for kind in ("startupProbe", "livenessProbe", "readinessProbe")
    }
    # No lifespan (no model loaded): liveness answers 200 and readiness 503, but neither 401.
    client = TestClient(app)
    for kind, probe in probes.items():
        assert probe["path"] in routes, f"{kind} {probe['path']} is not a GET route of the app"
        assert not policy.needs_key(probe["path"]), f"{kind} would get 401: probes send no key"
        assert client.get(probe["path"]).status_code in (200, 503), kind
    assert probes["readinessProbe"]["path"] == "/health/ready"  # model, store, not draining
    # Liveness never restarts a pod for what a restart cannot fix (Redis down: readiness).
    assert probes["livenessProbe"]["path"] == probes["startupProbe"]["path"] == "/health/live"


def test_the_port_is_the_settings_and_the_images(
    container: dict[str, Any], applied: dict[str, dict[str, Any]], settings: Settings
) -> None:
    (port,) = container["ports"]
    image_port = int(dockerfile_env()["CURVE_PORT"])
    assert port["containerPort"] == settings.port == image_port == Settings().port
    assert re.search(rf"^EXPOSE {image_port}$", runtime_stage(), flags=re.MULTILINE)
    for kind in ("startupProbe", "livenessProbe", "readinessProbe"):
        assert container[kind]["httpGet"]["port"] in (port["name"], port["containerPort"])
    (service_port,) = applied["Service"]["spec"]["ports"]
    assert service_port["targetPort"] in (port["name"], port["containerPort"])
    assert settings.host == "0.0.0.0"  # the image's, so the kubelet and the Service reach it


def test_the_kill_deadline_outlasts_prestop_and_drain(
    pod: dict[str, Any], container: dict[str, Any], settings: Settings
) -> None:
    pre_stop = container["lifecycle"]["preStop"]["sleep"]["seconds"]
    # SIGTERM comes after the preStop: by then the endpoints have had the whole lame duck to
    # drop the pod, and the service's own lame duck is a second margin.
    assert pre_stop >= settings.shutdown_lame_duck_s
    # The kubelet counts the grace from the deletion, preStop included; the service answers
    # every request by CURVE_SHUTDOWN_GRACE_S after SIGTERM, uvicorn's backstop after that.
    needed = pre_stop + settings.shutdown_grace_s + BACKSTOP_S
    assert pod["terminationGracePeriodSeconds"] > needed
    # The values the doc explains are the ones in the file.
    doc = kubernetes_section()
    assert f"`terminationGracePeriodSeconds: {pod['terminationGracePeriodSeconds']}`" in doc
    assert f"{pre_stop} s" in doc


def test_the_pod_runs_as_the_images_user(pod: dict[str, Any], container: dict[str, Any]) -> None:
    stage = runtime_stage()
    (user,) = re.findall(r"^USER (\d+):(\d+)$", stage, flags=re.MULTILINE)
    uid, gid = int(user[0]), int(user[1])
    assert re.search(rf"useradd [^\n]*--uid {uid}\b", stage)
    assert re.search(rf"groupadd [^\n]*--gid {gid}\b", stage)
    security = pod["securityContext"]
    assert security["runAsNonRoot"] is True
    assert (security["runAsUser"], security["runAsGroup"]) == (uid, gid)
    assert uid != 0 and gid != 0
    assert security["seccompProfile"] == {"type": "RuntimeDefault"}
    box = container["securityContext"]
    assert box["allowPrivilegeEscalation"] is False
    assert box.get("privileged", False) is False
    assert box["readOnlyRootFilesystem"] is True
    assert box["capabilities"] == {"drop": ["ALL"]}
    assert "add" not in box["capabilities"]
    # The read-only root keeps a writable /tmp, as the compose stack does, on a bounded volume.
    (mount,) = container["volumeMounts"]
    assert mount["mountPath"] == "/tmp"
    (volume,) = pod["volumes"]
    assert volume["name"] == mount["name"] and "sizeLimit" in volume["emptyDir"]
    assert pod["automountServiceAccountToken"] is False


def test_env_names_are_settings_and_parse(
    container: dict[str, Any], pod: dict[str, Any], settings: Settings
) -> None:
    names = [var["name"] for var in container["env"]]
    assert len(names) == len(set(names))
    for name in names:
        assert name.startswith("CURVE_"), name
        assert name.removeprefix("CURVE_").lower() in Settings.model_fields, f"{name}: no setting"
    # Service links would add CURVE_PORT=tcp://... for a Service named `curve`.
    assert pod["enableServiceLinks"] is False
    assert settings.session_store.startswith(("redis://", "rediss://"))  # shared by every pod
    assert settings.workers == 1  # one process a pod: one /metrics target each
    assert settings.shutdown_lame_duck_s < settings.shutdown_grace_s


def test_credentials_come_from_the_secret(
    container: dict[str, Any], secret: dict[str, Any]
) -> None:
    by_name = {var["name"]: var for var in container["env"]}
    for name in ("CURVE_SESSION_STORE", "CURVE_API_KEYS"):
        assert "value" not in by_name[name], f"{name} inline: it belongs in the Secret"
        ref = by_name[name]["valueFrom"]["secretKeyRef"]
        assert ref.get("optional", False) is False  # no pod without a store or without keys
        assert ref["key"] in secret["stringData"]
    assert secret["metadata"]["name"] == "curve-risk"
    # An example, no credentials: every secret value is a placeholder.
    for key, value in secret["stringData"].items():
        assert "REPLACE" in value, f"{key} looks like a real credential"


def test_no_replica_count_against_the_hpa(deployment: dict[str, Any]) -> None:
    assert "replicas" not in deployment["spec"]  # `kubectl apply` would reset the HPA's count
    assert deployment["spec"]["strategy"]["rollingUpdate"]["maxUnavailable"] == 0


# --- Service, PDB, HPA ----------------------------------------------------------------------------


def test_selectors_match_the_pods(applied: dict[str, dict[str, Any]]) -> None:
    deployment = applied["Deployment"]
    labels = deployment["spec"]["template"]["metadata"]["labels"]
    selector = deployment["spec"]["selector"]
    assert set(selector) == {"matchLabels"}
    assert selector["matchLabels"].items() <= labels.items()
    assert applied["Service"]["spec"]["selector"] == selector["matchLabels"]
    assert applied["PodDisruptionBudget"]["spec"]["selector"] == selector
    for spread in deployment["spec"]["template"]["spec"]["topologySpreadConstraints"]:
        assert spread["labelSelector"] == selector
    assert applied["Service"]["spec"].get("sessionAffinity", "None") == "None"


def test_the_hpa_scales_the_deployment_on_cpu(applied: dict[str, dict[str, Any]]) -> None:
    hpa = applied["HorizontalPodAutoscaler"]
    assert hpa["apiVersion"] == "autoscaling/v2"
    deployment = applied["Deployment"]
    assert hpa["spec"]["scaleTargetRef"] == {
        "apiVersion": deployment["apiVersion"],
        "kind": "Deployment",
        "name": deployment["metadata"]["name"],
    }
    (metric,) = hpa["spec"]["metrics"]
    assert metric["type"] == "Resource" and metric["resource"]["name"] == "cpu"
    assert metric["resource"]["target"]["type"] == "Utilization"
    pdb = applied["PodDisruptionBudget"]["spec"]
    # One pod may go at a time, and at least one more is always there.
    assert pdb["maxUnavailable"] < hpa["spec"]["minReplicas"] <= hpa["spec"]["maxReplicas"]


# --- resources from the measured CPU per frame ----------------------------------------------------


def one_worker_over_redis() -> tuple[str, float, float]:
    """BENCHMARKS.md's scaling rows of one worker over Redis with the most server CPU per frame:
    (the figure as written, ms per frame, frames/s measured)."""
    rows = []
    for line in BENCHMARKS.read_text().splitlines():
        cells = [cell.strip() for cell in line.strip().strip("|").split("|")]
        if len(cells) >= 4 and cells[0].endswith("1 worker") and cells[1].startswith("Redis"):
            rows.append((cells[3], float(cells[3]), float(cells[2])))
    assert rows, "BENCHMARKS.md has no one-worker-over-Redis row in its scaling table"
    return max(rows, key=lambda row: row[1])


def test_resources_follow_the_measured_cpu_per_frame(
    container: dict[str, Any], applied: dict[str, dict[str, Any]], settings: Settings
) -> None:
    resources = container["resources"]
    for kind in ("cpu", "memory"):
        assert quantity(resources["limits"][kind]) >= quantity(resources["requests"][kind])
    written, ms_per_frame, measured_fps = one_worker_over_redis()
    utilization = applied["HorizontalPodAutoscaler"]["spec"]["metrics"][0]["resource"]["target"][
        "averageUtilization"
    ]
    cpu = quantity(resources["requests"]["cpu"])
    # The frames/s one pod serves at the HPA's target: its share of the request / CPU per frame.
    per_pod = math.floor(utilization / 100 * cpu * 1000 / ms_per_frame + 0.5)
    assert per_pod <= measured_fps, "a one-worker pod was never measured that fast"
    doc = kubernetes_section()
    assert f"{written} ms" in doc, (
        f"BENCHMARKS.md's one-worker CPU per frame is now {written} ms: re-size the pod and "
        "restate the arithmetic in docs/deploy.md (Kubernetes)"
    )
    assert f"{per_pod} frames/s" in doc
    # Memory: the limit holds the measured process and every body the concurrency limit admits.
    match = re.search(r"RSS of (\d+) MB", doc)
    assert match, "docs/deploy.md states no measured RSS"
    bodies = settings.limit_concurrency * settings.max_body_bytes
    assert settings.limit_concurrency > 0
    assert quantity(resources["limits"]["memory"]) >= int(match[1]) * 1e6 + bodies
    assert quantity(resources["requests"]["memory"]) >= int(match[1]) * 1e6
