"""Suite scores of the schemes: a balance episode scores high, a seeded episode is deterministic."""

from __future__ import annotations

import math

import pytest

from cartpole_mj.core.params import ParameterError
from cartpole_mj.envs.score import run_episode, scheme_combinations, score
from cartpole_mj.envs.suite_design import design_for_suite
from cartpole_mj.plant.suite_plant import load_suite, suite_pendulum


@pytest.fixture(scope="module")
def thesis_design():
    return design_for_suite(suite_pendulum(load_suite("balance", 0).physics), candidates=0, refine=0)


@pytest.mark.parametrize("stabilizer", ["pid-pbc", "lqr"])
def test_balance_episode_scores_high(thesis_design, stabilizer: str) -> None:
    res = run_episode("balance", 4, thesis_design, "explicit", stabilizer)
    assert res.episode_return >= 995.0
    assert res.t_switch == 0.0 and res.t_upright == 0.0
    assert res.saturated == 0.0 and res.max_abs_x < 0.2


def test_seeded_swingup_episode_is_deterministic(thesis_design) -> None:
    a = run_episode("swingup", 3, thesis_design)
    b = run_episode("swingup", 3, thesis_design)
    c = run_episode("swingup", 4, thesis_design)
    assert a == b
    assert a.episode_return != c.episode_return
    assert 0.0 < a.episode_return < 1000.0 and math.isfinite(a.t_escape)
    # the upright bound can only exceed what the episode earned
    assert math.isnan(a.upright_bound) or a.upright_bound >= a.episode_return


def test_combinations_start_with_the_thesis_pairing() -> None:
    combos = scheme_combinations()
    assert combos[0] == ("explicit", "pid-pbc")
    assert len(set(combos)) == len(combos) and ("explicit", "lqr") in combos


def test_score_statistics_over_seeds(thesis_design) -> None:
    rows = score("balance", 2, thesis_design, [("explicit", "lqr")], first_seed=5)
    (row,) = rows
    rets = [e["episode_return"] for e in row["episodes"]]
    assert [e["seed"] for e in row["episodes"]] == [5, 6]
    assert row["return"]["mean"] == pytest.approx(sum(rets) / 2)
    assert row["return"]["std"] == pytest.approx(abs(rets[0] - rets[1]) / math.sqrt(2))
    assert row["reached"] == 2


def test_bad_score_arguments_name_the_field(thesis_design) -> None:
    with pytest.raises(ParameterError, match=r"^task"):
        score("walk", 1, thesis_design)
    with pytest.raises(ParameterError, match=r"^seeds"):
        score("balance", 0, thesis_design)


def test_a_small_design_search_already_beats_the_thesis_gains(thesis_design) -> None:
    """CI-size version of the study below: 12 candidates, 8 refinement steps, 2 seeds.

    Since the suite hands over through the basin selector (issue 13; before: the thesis gates times a
    searched scale), the thesis gains are caught too (2 seeds: 453.7, before 373 and never caught),
    so the small search's margin is smaller than the 100 it had against the thesis gates (488.0 vs
    453.7 measured); the full search keeps its margin (slow test below).
    """
    designed = design_for_suite(thesis_design.pendulum, candidates=12, refine=8)
    combo = [("explicit", "pid-pbc")]
    ours = score("swingup", 2, designed, combo)[0]
    thesis = score("swingup", 2, thesis_design, combo)[0]
    assert ours["reached"] == 2 and thesis["reached"] == 2
    assert ours["return"]["mean"] > thesis["return"]["mean"] + 25.0
    assert ours["saturated"] == 0.0


@pytest.mark.slow
def test_designed_gains_beat_the_thesis_gains_on_the_suite(thesis_design) -> None:
    designed = design_for_suite(thesis_design.pendulum)  # the CLI's default search (about 12 s)
    combo = [("explicit", "pid-pbc")]
    ours = score("swingup", 5, designed, combo)[0]
    thesis = score("swingup", 5, thesis_design, combo)[0]
    assert ours["reached"] == 5
    assert ours["return"]["mean"] > thesis["return"]["mean"] + 100.0
    assert ours["saturated"] == 0.0
