import numpy as np
import pytest

from vtdata.cell.env import PegInsertionEnv
from vtdata.policies import make_policy
from vtrl.evaluation import run_episode


@pytest.mark.parametrize("peg", ["square", "semicircle"])
def test_heuristic_completes_at_half_a_millimetre(peg):
    env = PegInsertionEnv(peg=peg, clearance_mm=0.5, image_size=32)
    policy = make_policy("heuristic", env.config.max_displacement)
    results = [run_episode(env, policy, seed=0, episode=i) for i in range(3)]
    env.close()
    assert [r.outcome for r in results] == ["completed"] * 3


def test_random_policy_is_bounded_and_makes_contact():
    env = PegInsertionEnv(peg="square", image_size=32, max_steps=200)
    policy = make_policy("random", env.config.max_displacement)
    obs, info = env.reset(seed=0)
    policy.reset(np.random.default_rng(0), info)
    touched = False
    for _ in range(200):
        a = policy.act(obs, info)
        assert np.all(np.abs(a) <= env.config.max_displacement + 1e-12)
        obs, _, term, trunc, info = env.step(a)
        touched |= info["contact"]
        if term or trunc:
            break
    env.close()
    assert touched


def test_unknown_policy_names_the_choices():
    with pytest.raises(ValueError, match="unknown scripted policy 'greedy'; choose one of: random, heuristic"):
        make_policy("greedy", 0.01)


def test_tight_clearance_is_stable_and_walls_barely_penetrate():
    env = PegInsertionEnv(peg="square", clearance_mm=0.2, image_size=32)
    policy = make_policy("heuristic", env.config.max_displacement)
    obs, info = env.reset(seed=0)
    policy.reset(np.random.default_rng(0), info)
    deepest = 0.0
    for _ in range(500):
        obs, _, term, trunc, info = env.step(policy.act(obs, info))
        d = env.data
        if d.ncon:
            deepest = min(deepest, float(d.contact.dist[: d.ncon].min()))
        if term or trunc:
            break
    env.close()
    assert info["sim_fault"] == ""
    assert info["outcome"] == "completed"
    assert deepest > -0.00005  # under 0.05 mm, half the 0.1 mm radial gap
