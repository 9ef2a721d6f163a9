"""``/metrics``: every SPEC name, parsed with prometheus_client; uncertainty drift."""

from __future__ import annotations

import pytest
from fastapi.testclient import TestClient
from prometheus_client.parser import text_string_to_metric_families

from service.metrics import METRIC_NAMES
from tests.service.helpers import domain_windows, frame_json, random_sequence


def families(client: TestClient) -> dict[str, object]:
    response = client.get("/metrics")
    assert response.status_code == 200
    assert response.headers["content-type"].startswith("text/plain")
    return {f.name: f for f in text_string_to_metric_families(response.text)}


def exposed_names(found: dict[str, object]) -> set[str]:
    """Family names as exposed: counters carry ``_total``, infos ``_info``."""
    names = set()
    for name, family in found.items():
        suffix = {"counter": "_total", "info": "_info"}.get(family.type, "")  # type: ignore[attr-defined]
        names.add(name + suffix)
    return names


def test_every_named_metric_is_exposed(client: TestClient) -> None:
    for frame in random_sequence(0, 2):
        client.post("/v1/sessions/m/frames", json=frame_json(frame))
    client.post("/v1/sessions/m/frames", json=frame_json(random_sequence(0, 1)[0]))  # 409
    found = families(client)
    assert set(METRIC_NAMES) <= exposed_names(found)

    def value(metric: str, suffix: str | None = None, **labels: str) -> float:
        """The family's sample with ``labels``; of a histogram, the ``suffix`` one (``_count``,
        ``_sum``), never a bucket."""
        for s in found[metric].samples:  # type: ignore[attr-defined]
            named = suffix is None or s.name == metric + suffix
            if named and all(s.labels.get(k) == v for k, v in labels.items()):
                return s.value
        raise KeyError((metric, suffix, labels))

    assert value("curve_frames") == 2
    assert value("curve_sessions_active") == 1
    assert value("curve_model_info", name="curve-test", version="0.1.0") == 1
    route = "/v1/sessions/{session_id}/frames"
    assert value("curve_http_request_duration_seconds", "_sum", route=route, status="200") > 0
    counts = {
        (s.labels["route"], s.labels["status"]): s.value
        for s in found["curve_http_request_duration_seconds"].samples  # type: ignore[attr-defined]
        if s.name.endswith("_count")
    }
    assert counts[(route, "200")] == 2
    assert counts[(route, "409")] == 1
    # Two frames computed (in one batch or two), each frame's kept edges observed once.
    assert 1 <= value("curve_inference_duration_seconds", "_count", stage="compute") <= 2
    assert value("curve_inference_duration_seconds", "_sum", stage="compute") > 0
    assert value("curve_graph_edges", "_count") == 2
    assert value("curve_uncertainty_drift_detected") == 0
    assert value("curve_http_requests_in_flight") == 1  # the /metrics scrape itself
    assert value("curve_requests_rejected", reason="tenant_quota") == 0


def drift_after(make_client, windows: list) -> tuple[float, float, float]:
    # Each /v1/predict window is independent of the others: one prediction, one sample.
    client = make_client(drift_window=200, drift_min_samples=100, drift_frames_per_sample=1)
    for window in windows:
        body = {"frames": [frame_json(f) for f in window]}
        assert client.post("/v1/predict", json=body).status_code == 200
    found = families(client)
    by_stat = {
        s.labels["statistic"]: s.value
        for s in found["curve_uncertainty_drift"].samples  # type: ignore[attr-defined]
    }
    detected = found["curve_uncertainty_drift_detected"].samples[0].value  # type: ignore[attr-defined]
    return by_stat["psi"], by_stat["ks"], detected


@pytest.mark.slow  # a few hundred frames through the app
def test_shifted_frames_raise_drift_and_source_frames_do_not(make_client) -> None:
    # The reference is the test checkpoint's own uncertainty on source windows (seed 123).
    psi, ks, detected = drift_after(make_client, domain_windows("source", 7, 200))
    assert detected == 0, (psi, ks)
    assert psi < 0.25 and ks < 0.2
    psi, ks, detected = drift_after(make_client, domain_windows("shifted", 7, 200))
    assert detected == 1, (psi, ks)
    assert psi > 0.25 or ks > 0.2
