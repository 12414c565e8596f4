"""Error models are deterministic per seed and keep ‖e‖ ≤ ε; the fitted OU model reproduces
the measured spread and time constant."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from safenav.errors import ConfigError
from safenav.localization import analyze, read_tum
from sim.error_models import (
    BoundedRandomWalk,
    ClippedOU,
    ConstantBias,
    ReplayError,
    fit_ou,
    fitted_ou_from_file,
)

ROOT = Path(__file__).resolve().parents[2]
EX = ROOT / "sim" / "data" / "localization"


def _measured() -> tuple[np.ndarray, np.ndarray]:
    a = analyze(read_tum(EX / "groundtruth.tum"), read_tum(EX / "estimate.tum"))
    return a.t_s - a.t_s[0], a.error_m


def test_fitted_model_in_a_simulator_loop_matches_the_measured_series() -> None:
    t, e = _measured()
    measured = fit_ou(t, e)
    eps = 0.25
    model = ClippedOU.from_fit(measured, eps)
    model.reset(3)
    dt = 0.01  # the simulator's 100 Hz step
    sim = np.array([model.sample(k * dt, dt) for k in range(500_000)])
    assert float(np.max(np.hypot(sim[:, 0], sim[:, 1]))) <= eps + 1e-12
    every = round(measured.dt_s / dt)
    refit = fit_ou(np.arange(0, sim.shape[0], every) * dt, sim[::every])
    for j in range(2):
        assert refit.std_m[j] == pytest.approx(float(np.std(e[:, j])), rel=0.10)
        assert refit.tau_s[j] == pytest.approx(measured.tau_s[j], rel=0.10)


def test_same_seed_same_series_and_file_loading(tmp_path: Path) -> None:
    t, e = _measured()
    p = tmp_path / "error_series.csv"
    p.write_text(
        "t_s,ex_m,ey_m\n" + "".join(f"{a},{b},{c}\n" for a, (b, c) in zip(t, e, strict=True))
    )
    m = fitted_ou_from_file(p, 0.25)
    runs = []
    for seed in (5, 5, 6):
        m.reset(seed)
        runs.append([m.sample(k * 0.01, 0.01) for k in range(200)])
    assert runs[0] == runs[1] != runs[2]
    assert all(math.hypot(*x) <= 0.25 for x in runs[0])


def test_unfittable_series_is_rejected() -> None:
    t = np.arange(50) * 0.1
    with pytest.raises(ConfigError, match="constant"):
        fit_ou(t, np.zeros((50, 2)))
    alt = np.column_stack([(-1.0) ** np.arange(50), (-1.0) ** np.arange(50)]) * 0.01
    with pytest.raises(ConfigError, match="autocorrelation"):
        fit_ou(t, alt)


def test_random_walk_is_bounded_and_reproducible() -> None:
    m = BoundedRandomWalk(0.25, 0.2)
    series = []
    for seed in (7, 7, 8):
        m.reset(seed)
        series.append([m.sample(k * 0.01, 0.01) for k in range(5000)])
    assert series[0] == series[1]
    assert series[0] != series[2]
    norms = [math.hypot(*e) for e in series[0]]
    assert max(norms) <= 0.25 + 1e-12
    assert max(norms) > 0.2  # it does explore the ball


def test_constant_bias() -> None:
    m = ConstantBias((0.0, -0.25))
    assert m.sample(3.0, 0.01) == (0.0, -0.25)


def test_replay_interpolates_holds_and_clips() -> None:
    m = ReplayError(np.array([0.0, 1.0]), np.array([[0.0, 0.0], [0.4, 0.0]]), clip_m=0.25)
    assert m.sample(0.5, 0.01) == pytest.approx((0.2, 0.0))
    assert m.sample(5.0, 0.01) == pytest.approx((0.25, 0.0))


def test_replay_rejects_unsorted_or_nan() -> None:
    with pytest.raises(ConfigError, match="increasing"):
        ReplayError(np.array([0.0, 0.0]), np.zeros((2, 2)))
    with pytest.raises(ConfigError, match="NaN"):
        ReplayError(np.array([0.0, 1.0]), np.array([[0.0, np.nan], [0.0, 0.0]]))


def test_a_replay_scenario_reads_its_series_with_the_one_reader(tmp_path: Path) -> None:
    from sim.error_models import make_error_model
    from sim.scenario import ReplaySpec, builtin_scenario, load_scenario

    series = tmp_path / "e.csv"
    series.write_text("t_s,ex_m,ey_m\n0,0.0,0.1\n1,0.2,0.1\n")
    scn = load_scenario(builtin_scenario("fig1_room"))
    spec = ReplaySpec(model="replay", file=str(series), clip_m=0.12)
    m = make_error_model(scn.model_copy(update={"localization": spec}))
    assert m.sample(0.5, 0.01) == pytest.approx((0.12 / math.sqrt(2.0),) * 2)  # (0.1, 0.1), clipped
    series.write_text("t_s,ex_m\n0,0.0\n")  # a column short
    with pytest.raises(ConfigError, match=r"e\.csv"):
        make_error_model(scn.model_copy(update={"localization": spec}))
