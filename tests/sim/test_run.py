"""Closed-loop runs: outcomes as defined in sim.run, determinism, the paper's β pattern."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from sim.experiments import beta_sweep
from sim.run import prepare, run
from sim.scenario import builtin_scenario, load_scenario, scenario_from_dict

OPEN_ROOM = {
    "name": "open",
    "map": {"bounds": [0, 0, 6, 4], "resolution_m": 0.05, "circles": [[3.0, 2.5, 0.4]]},
    "start": [0.6, 2.0],
    "goal": [5.4, 2.0],
    "path": [[0.6, 2.0], [5.4, 2.0]],  # through the pillar, off-centre: unsafe if followed
    "filter": {"epsilon_m": 0.25, "beta": 0.5, "gamma_m": 0.29, "alpha_per_s": 1.0},
    "localization": {"model": "random_walk", "epsilon_m": 0.25, "sigma_m_per_sqrt_s": 0.1},
    "run": {"max_time_s": 60, "seed": 3},
}


def test_robust_filter_goes_around_an_obstacle_on_the_path() -> None:
    prep = prepare(scenario_from_dict(OPEN_ROOM))
    res = run(prep)
    assert res.outcome == "reached"
    assert res.min_true_h_m >= 0
    assert res.path_length_m > 4.8  # it had to deviate
    errs = np.hypot(*(res.xhat_m - res.x_m).T)
    assert errs.max() <= 0.25 + 1e-12


def test_runs_are_deterministic_per_seed() -> None:
    prep = prepare(scenario_from_dict(OPEN_ROOM))
    a, b, c = run(prep, seed=1), run(prep, seed=1), run(prep, seed=2)
    assert np.array_equal(a.x_m, b.x_m)
    assert not np.array_equal(a.x_m, c.x_m)


def test_blocked_robot_is_stuck_not_reached() -> None:
    spec = {
        **OPEN_ROOM,
        "map": {"bounds": [0, 0, 6, 4], "polygons": [[[2.9, 0], [3.1, 0], [3.1, 4], [2.9, 4]]]},
    }
    spec["run"] = {"max_time_s": 60, "stuck_window_s": 5}
    res = run(prepare(scenario_from_dict(spec)))
    assert res.outcome == "stuck"
    assert not res.reached
    assert res.time_s < 60


def test_nominal_filter_violates_under_bias_where_the_robust_one_does_not() -> None:
    scn = load_scenario(builtin_scenario("beta_sweep"))
    prep = prepare(scn)
    nominal = run(prep, filter_spec=scn.filter.model_copy(update={"epsilon_m": 0.0, "beta": 0.0}))
    robust = run(prep)
    assert nominal.violated
    assert nominal.min_true_h_m < -0.05
    assert nominal.first_violation is not None
    assert not robust.violated
    assert robust.outcome == "reached"


@pytest.mark.slow
def test_beta_sweep_reproduces_the_papers_pattern(tmp_path: Path) -> None:
    doc = beta_sweep.main(None, tmp_path, [0.0, 0.8, 0.95, 1.0, 1.05, 2.0])
    # the default table is the paper's setting: the follower without the progress check
    assert doc["sweeps"]["paper"]["blocked_time_s"] is None
    paper = {r["beta"]: r for r in doc["runs"]}
    for beta in (0.0, 0.8):
        assert paper[beta]["outcome"] == "violated", beta
        assert paper[beta]["min_true_h_m"] < 0
    assert paper[0.95]["outcome"] == "reached"
    assert paper[0.95]["min_true_h_m"] >= 0
    # β ≥ 1 cannot slide along the wall the reference pushes it onto
    for beta in (1.0, 1.05, 2.0):
        assert paper[beta]["outcome"] == "stuck", beta
        assert paper[beta]["min_true_h_m"] >= 0
    # the second, labelled table: the progress check lets 1.0 and 1.05 creep along the
    # wall; the map-independent bound stays stuck even when offered every later carrot
    progress = {r["beta"]: r for r in doc["runs_progress_check"]}
    assert doc["sweeps"]["progress_check"]["blocked_time_s"] == 3.0
    for beta in (0.95, 1.0, 1.05):
        assert progress[beta]["outcome"] == "reached", beta
        assert progress[beta]["min_true_h_m"] >= 0
    assert progress[2.0]["outcome"] == "stuck"
    assert progress[0.0]["outcome"] == "violated"
    on_disk = json.loads((tmp_path / "results.json").read_text())
    assert on_disk["runs"] == doc["runs"]
    assert on_disk["runs_progress_check"] == doc["runs_progress_check"]
    for name in ("beta_sweep", "beta_sweep_h", "beta_sweep_progress", "beta_sweep_progress_h"):
        assert (tmp_path / f"{name}.png").stat().st_size > 10_000, name


def test_scenario_driven_by_an_error_model_fitted_from_a_measurement(tmp_path: Path) -> None:
    from safenav.localization.cli import localization_main

    data = Path(__file__).parents[2] / "sim" / "data" / "localization"
    argv = ["analyze", "--estimate", str(data / "estimate.tum")]
    argv += ["--reference", str(data / "groundtruth.tum"), "--out", str(tmp_path)]
    assert localization_main(argv) == 0
    spec = {
        **OPEN_ROOM,
        "localization": {
            "model": "fitted_ou",
            "file": str(tmp_path / "error_series.csv"),
            "epsilon_m": 0.25,
        },
    }
    res = run(prepare(scenario_from_dict(spec)))
    errs = np.hypot(*(res.xhat_m - res.x_m).T)
    assert errs.max() <= 0.25 + 1e-12
    assert errs.std() > 0.01  # a real, moving error
    assert res.min_true_h_m >= 0
