"""``safenav up``'s exit status: one per outcome (README § exit codes)."""

from __future__ import annotations

import pytest

from app.cli import main
from app.up import exit_code


@pytest.mark.parametrize(
    ("doc", "code"),
    [
        ({"outcome": "reached", "true_violation": False}, 0),
        ({"outcome": "violated", "true_violation": True}, 1),
        ({"outcome": "stuck", "true_violation": False}, 3),
        ({"outcome": "deadlock", "true_violation": False}, 3),
        ({"outcome": "reached", "true_violation": True}, 1),  # a fleet robot violated
        ({"outcome": "interrupted", "true_violation": False, "interrupted": True}, 130),
        ({"outcome": "violated", "true_violation": True, "interrupted": True}, 130),
    ],
)
def test_each_outcome_has_its_exit_status(doc: dict[str, object], code: int) -> None:
    assert exit_code(doc) == code


def test_a_scenario_that_cannot_run_exits_2_naming_the_reason(
    capsys: pytest.CaptureFixture[str],
) -> None:
    assert main(["up", "no_such_scenario", "--out", "/nonexistent/out"]) == 2
    assert "no_such_scenario" in capsys.readouterr().err
