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


def test_tight_clearance_is_stable():
    env = PegInsertionEnv(peg="square", clearance_mm=0.2, image_size=32)
    policy = make_policy("heuristic", env.config.max_displacement)
    results = [run_episode(env, policy, seed=0, episode=i) for i in range(2)]
    env.close()
    assert [r.sim_fault for r in results] == ["", ""]
    assert [r.outcome for r in results] == ["completed", "completed"]


@pytest.mark.parametrize("peg, lead, limit", [("square", 0.004, 0.035e-3), ("square", 0.01, 0.06e-3),
                                               ("round", 0.01, 0.04e-3)])
def test_walls_barely_yield_when_the_peg_is_shoved_into_them(peg, lead, limit):
    """A 0.2 mm clearance leaves a 0.1 mm gap per side; a hard shove must not eat it."""
    env = PegInsertionEnv(peg=peg, clearance_mm=0.2, image_size=32)
    env.reset(seed=0)
    env.teleport_tip(env.hole_position() + np.array([0.0, 0.0, -0.02]))  # halfway down the hole
    deepest, pushes = 0.0, 0
    for step in range(20):  # move the goal 2 x lead (at most 10 mm) beyond the +x wall, then hold it
        _, _, _, _, info = env.step(np.array([lead, 0.0, 0.0]) if step < 2 else np.zeros(3))
        d = env.data
        walls = np.abs(d.contact.frame[: d.ncon, 2]) < 0.5  # contact normals that are horizontal
        if walls.any():
            pushes += 1
            deepest = min(deepest, float(d.contact.dist[: d.ncon][walls].min()))
    force_x = env._tare[0] - env.raw_force_torque()[0]
    env.close()
    assert info["sim_fault"] == "" and pushes >= 15
    assert force_x < -30.0  # the wall pushes back along -x with tens of newtons
    assert deepest > -limit
