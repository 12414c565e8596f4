"""Session set-up shared by every test directory."""

from __future__ import annotations

import logging

import pytest

log = logging.getLogger(__name__)


@pytest.fixture(scope="session", autouse=True)
def _compiled_filter_step() -> None:
    """Compile the filter's numba kernels once, into numba's cache, before any test.

    The first compile takes about a minute; every process started later (the filter
    nodes of tests/network) then loads them from the cache in about a second, well
    inside the launcher's liveliness wait.
    """
    from robot.safety_filter.warmup import warm_up

    log.info("filter kernels ready in %.1f s", warm_up())


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Under ``pytest -n N --dist loadgroup`` (``make test``), the tests that start real
    stacks (marked network or docker) run one after another on one worker, as they would
    alone, while the others share the remaining workers; without xdist this changes
    nothing."""
    for item in items:
        if item.get_closest_marker("network") or item.get_closest_marker("docker"):
            item.add_marker(pytest.mark.xdist_group("stacks"))
