"""The behavioural suite's fixtures: one torch thread, restored after each test."""

from __future__ import annotations

from collections.abc import Iterator

import pytest
import torch


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line(
        "markers", "ship_gate: the behavioural ship gate, run against the shipped checkpoint"
    )


@pytest.fixture(autouse=True)
def _one_thread() -> Iterator[None]:
    """The suite is sized for one CPU thread; other tests keep their own setting."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(threads)
