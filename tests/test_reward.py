import math

import numpy as np
import pytest

from vtdata.cell.reward import Outcome, RewardParams, instant_outcome, reward_percent, staged_reward

H = 0.04  # hole depth (m)
P = RewardParams()  # c_r 1, lambda 10/m, eps1 1 cm, c_a 100/m, eps2 2 mm


def test_reaching_far_from_the_hole():
    # s = (0.1, 0, 0.1): |s| = 0.1414, |s_xy| = 0.1
    expected = 1.0 - 0.5 * (math.tanh(1.414213562) + math.tanh(1.0))
    assert staged_reward(np.array([0.1, 0.0, 0.1]), H) == pytest.approx(expected, rel=1e-6)
    assert expected == pytest.approx(0.1750, abs=1e-4)  # tanh(1.414) = 0.8884, tanh(1) = 0.7616


def test_alignment_above_the_hole():
    assert staged_reward(np.array([0.0, 0.0, 0.05]), H) == pytest.approx(2.0)
    assert staged_reward(np.array([0.006, 0.008, 0.05]), H) == pytest.approx(1.0)  # |s_xy| = eps1


def test_insertion_grows_with_depth():
    assert staged_reward(np.array([0.0, 0.0, -0.019]), H) == pytest.approx(4.0 + 2 * 0.019 / 0.038)  # 5.0
    assert staged_reward(np.array([0.0, 0.0, -0.003]), H) == pytest.approx(4.0 + 2 * 0.003 / 0.038)


def test_a_peg_tilted_into_the_mouth_on_the_box_top_is_not_inserted():
    # Measured: a policy pressing a square peg on the box top 3.3 mm off the axis sat at s_z = -0.3 mm, paid
    # 4.01 a step as "inserted" with insert_depth 0. Above the 2 mm insert depth it is alignment: 2 - 100 |s_xy|.
    s = np.array([-0.0033, 0.0, -0.0003])
    assert staged_reward(s, H) == pytest.approx(2.0 - 100 * 0.0033)  # 1.67
    assert staged_reward(s, H, RewardParams(insert_depth=0.0)) == pytest.approx(4.0 + 2 * 0.0003 / 0.038)
    assert staged_reward(np.array([0.0, 0.0, -0.0021]), H) == pytest.approx(4.0 + 2 * 0.0021 / 0.038)
    assert staged_reward(np.array([0.0, 0.0, -0.0019]), H) == pytest.approx(2.0)


def test_completion_within_eps2_of_the_bottom():
    assert staged_reward(np.array([0.0, 0.0, -0.0385]), H) == 10.0
    assert staged_reward(np.array([0.0, 0.0, -0.0375]), H) < 10.0


def test_below_the_mouth_but_beside_the_box_is_reaching():
    s = np.array([0.05, 0.0, -0.03])
    r = staged_reward(s, H)
    assert r == pytest.approx(1.0 - 0.5 * (math.tanh(10 * math.hypot(0.05, 0.03)) + math.tanh(0.5)))


def test_reward_params_reject_non_positive():
    with pytest.raises(ValueError, match="eps1"):
        RewardParams(eps1=0.0)
    with pytest.raises(ValueError, match="insert_depth"):
        RewardParams(insert_depth=-0.001)


@pytest.mark.parametrize(
    "s, touching, expected",
    [
        ((0.2, 0.0, 0.1), False, Outcome.FAILED),
        ((0.03, 0.0, 0.0), True, Outcome.TOUCHED),  # resting on the box top, next to the hole
        ((0.0, 0.0, -0.001), True, Outcome.TOUCHED),  # 1 mm in: not yet "inserted" (2 mm)
        ((0.0, 0.0, -0.01), True, Outcome.INSERTED),
        ((0.0005, 0.0, -0.0385), False, Outcome.COMPLETED),
        ((0.03, 0.0, -0.0385), False, Outcome.FAILED),  # down beside the box: never in the hole
    ],
)
def test_instant_outcome(s, touching, expected):
    assert instant_outcome(np.array(s), touching, H, hole_radius=0.016) == expected


def test_reward_percent_credits_the_steps_a_completion_saves():
    assert reward_percent(10.0 * 500, 500, 500, completed=True) == pytest.approx(100.0)
    # finished at step 100 with a return of 300: (300 + 10 * 400) / 5000
    assert reward_percent(300.0, 100, 500, completed=True) == pytest.approx(86.0)
    assert reward_percent(300.0, 500, 500, completed=False) == pytest.approx(6.0)
