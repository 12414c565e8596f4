"""The ``safenav`` command line: options checked before anything runs, each error with the usage
of the command it belongs to (issue 24, item 6)."""

from __future__ import annotations

import pytest

from app import cli


def test_a_bad_beta_is_refused_before_the_header_naming_the_option(
    capsys: pytest.CaptureFixture[str],
) -> None:
    for bad in ("-1", "2.5", "nan"):
        assert cli.main(["experiment", "beta-sweep", "--betas", "0.5", bad]) == 2
        out, err = capsys.readouterr()
        assert out == ""  # nothing ran, nothing printed
        assert err.startswith("safenav: error: --betas: each β must be in [0, 2]")
        assert "RcbfParams" not in err


@pytest.mark.parametrize(
    ("argv", "option"),
    [
        (["robot", "--betas", "0.5"], "--betas: for the beta-sweep experiment only"),
        (
            ["beta-sweep", "--configs", "robust"],
            "--configs: for the robot / monte-carlo / chaos / unmapped",
        ),
        (["robot", "--runs", "3"], "--runs: for the monte-carlo / chaos / unmapped experiments"),
    ],
)
def test_an_option_an_experiment_would_ignore_is_refused(
    argv: list[str], option: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert cli.main(["experiment", *argv]) == 2
    assert option in capsys.readouterr().err


def test_an_unknown_option_gets_the_usage_of_its_subcommand(
    capsys: pytest.CaptureFixture[str],
) -> None:
    with pytest.raises(SystemExit) as exc:
        cli.main(["up", "--bogus"])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert err.startswith("usage: safenav up ")
    assert "safenav up: error: unrecognized arguments: --bogus" in err


def test_the_top_level_help_says_what_the_command_does(
    capsys: pytest.CaptureFixture[str],
) -> None:
    with pytest.raises(SystemExit):
        cli.main(["--help"])
    out = capsys.readouterr().out
    assert "argument parsing only" not in out
    assert "Safe navigation of networked robots" in out


def test_warmup_fills_the_kernel_cache_and_says_so(capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main(["warmup"]) == 0
    assert "filter kernels ready in" in capsys.readouterr().out
