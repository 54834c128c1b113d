"""The cell against physics and contracts with exact expectations."""

import gymnasium as gym
import mujoco
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import vtdata
from vtdata.cell.env import PHYSICS_PER_STEP, PegInsertionEnv
from vtdata.cell.shapes import PEG_SHAPES
from vtdata.cell.kinematics import solve_ik
from vtdata.policies import make_policy

G = 9.81


@pytest.mark.parametrize("peg", PEG_SHAPES)
def test_check_env(peg):
    env = gym.make(vtdata.ENV_ID, peg=peg, render_mode="rgb_array")
    check_env(env.unwrapped, skip_render_check=False)
    env.close()


def test_gym_make_passes_options():
    env = gym.make(vtdata.ENV_ID, peg="hexagon", clearance_mm=0.5, image_size=64)
    obs, _ = env.reset(seed=0)
    assert env.unwrapped.config.peg == "hexagon"
    assert obs["rgb"].shape == (64, 64, 3) and obs["depth"].shape == (64, 64, 1)
    assert obs["ft"].shape == (32, 6) and obs["proprio"].shape == (13,)
    env.close()


def test_ft_reads_tool_weight_at_rest_and_zero_after_tare(square_env):
    env = square_env
    obs, _ = env.reset(seed=1)
    for _ in range(3):
        obs, *_ = env.step(np.zeros(3))
    # MuJoCo's raw reading: the flange holds the 0.15 kg peg up, sensor z = world z.
    np.testing.assert_allclose(env.raw_force_torque()[:3], [0.0, 0.0, 0.15 * G], atol=2e-3)
    np.testing.assert_allclose(env.raw_force_torque()[3:], 0.0, atol=2e-4)
    # The observation is tared: only the 0.05 N noise remains.
    assert np.abs(obs["ft"][:, :3].mean(axis=0)).max() < 0.05
    assert obs["ft"][:, :3].std() == pytest.approx(0.05, rel=0.3)


def _tool_box_contact_force(env) -> np.ndarray:
    """Sum of the box's contact forces on the tool (N, world), from MuJoCo's contacts."""
    m, d = env.model, env.data
    box = m.body("box").id
    tool_bodies = {m.body("tool").id, m.body("ft_housing").id}
    total = np.zeros(3)
    f6 = np.zeros(6)
    for i in range(d.ncon):
        c = d.contact[i]
        b1, b2 = m.geom_bodyid[c.geom1], m.geom_bodyid[c.geom2]
        if {b1, b2} & tool_bodies and box in (b1, b2):
            mujoco.mj_contactForce(m, d, i, f6)
            world = c.frame.reshape(3, 3).T @ f6[:3]  # force on geom2, world frame
            total += world if b2 in tool_bodies else -world
    return total


def test_ft_reads_the_contact_force_when_pressing_on_the_box(square_env):
    env = square_env
    obs, info = env.reset(seed=2)
    # Hover 30 mm to the side of the hole axis, above the wall top, then press straight down.
    target = info["hole_pos"] + np.array([0.030, 0.0, 0.01])
    for _ in range(40):
        obs, _, _, _, info = env.step(np.clip(target - obs["proprio"][:3], -0.01, 0.01))
    assert not info["contact"]
    for _ in range(2):  # goal 5 mm below the wall top, then hold it and let the arm settle
        obs, _, _, _, info = env.step(np.array([0.0, 0.0, -0.0075]))
    for _ in range(30):
        obs, _, _, _, info = env.step(np.zeros(3))
    assert info["contact"] and info["touched"]
    truth = _tool_box_contact_force(env)
    assert truth[2] > 10.0  # pressing hard, straight down
    # Sensor frame = world frame in the nominal pose: pressing down reads +F_z, the
    # box's push on the peg. Noise-free reading against MuJoCo's contact forces:
    # (x and y carry the friction that holds the tip; the tool's small vibration
    # on the contact makes them differ by tenths of a newton.)
    tared = env._tare[:3] - env.raw_force_torque()[:3]
    assert tared[2] == pytest.approx(truth[2], rel=0.01)
    np.testing.assert_allclose(tared[:2], truth[:2], atol=0.5)
    # and the observed (noisy) window agrees within its noise.
    assert obs["ft"][:, 2].mean() == pytest.approx(truth[2], rel=0.02)


def test_controller_tracks_a_free_space_displacement_within_1mm(square_env):
    env = square_env
    obs, _ = env.reset(seed=3)
    start = obs["proprio"][:3].astype(float).copy()
    commanded = np.zeros(3)
    worst = 0.0
    for k in range(20):
        a = np.array([0.005, -0.0025, 0.002]) if k < 10 else np.zeros(3)
        commanded += a
        obs, *_ = env.step(a)
        worst = max(worst, np.linalg.norm(obs["proprio"][:3] - (start + commanded)))
    assert worst < 0.001  # during and after the motion
    np.testing.assert_allclose(obs["proprio"][:3], start + [0.05, -0.025, 0.02], atol=2e-4)
    # Orientation held: the quaternion stays the identity (peg straight down).
    np.testing.assert_allclose(np.abs(obs["proprio"][6:10]), [1, 0, 0, 0], atol=2e-3)


def _place_peg(env, offset):
    """Put the arm (at rest) so the peg tip sits at hole_top + offset (m)."""
    env.teleport_tip(env.hole_position() + np.asarray(offset))


def test_hand_placed_peg_at_the_hole_bottom_completes(square_env):
    env = square_env
    env.reset(seed=4)
    _place_peg(env, [0.0, 0.0, -0.0395])  # 0.5 mm above the bottom
    pos, _ = env.peg_in_hole()
    np.testing.assert_allclose(pos, [0.0, 0.0, -0.0395], atol=1e-5)
    obs, reward, terminated, truncated, info = env.step(np.zeros(3))
    assert info["outcome"] == "completed" and info["completed"] and terminated and not truncated
    assert reward == 10.0


def test_hand_placed_peg_halfway_in_is_inserted(square_env):
    env = square_env
    env.reset(seed=5)
    _place_peg(env, [0.0, 0.0, -0.02])
    obs, reward, terminated, _, info = env.step(np.zeros(3))
    assert info["outcome"] == "inserted" and not terminated
    assert reward == pytest.approx(4.0 - 2 * info["peg_pos_in_hole"][2] / 0.038, abs=1e-9)
    assert 4.9 < reward < 5.1


def test_peg_far_above_is_failed_and_outcome_never_regresses(square_env):
    env = square_env
    _, info = env.reset(seed=6)
    assert info["outcome"] == "failed" and info["failed"] and not info["contact"]
    _place_peg(env, [0.0, 0.0, -0.02])
    _, _, _, _, info = env.step(np.zeros(3))
    assert info["outcome"] == "inserted"
    _place_peg(env, [0.0, 0.0, 0.1])
    _, _, _, _, info = env.step(np.zeros(3))
    assert info["outcome"] == "inserted"  # the best so far


def _rollout(seed, steps=40):
    env = PegInsertionEnv(peg="triangle")
    policy = make_policy("heuristic", env.config.max_displacement)
    obs, info = env.reset(seed=seed)
    policy.reset(np.random.default_rng(seed), info)
    frames = [obs]
    rewards = []
    for _ in range(steps):
        obs, r, term, trunc, info = env.step(policy.act(obs, info))
        frames.append(obs)
        rewards.append(r)
        if term or trunc:
            break
    env.close()
    return frames, rewards


def test_same_seed_same_episode_bit_for_bit():
    a, ra = _rollout(7)
    b, rb = _rollout(7)
    assert ra == rb and len(a) == len(b)
    for fa, fb in zip(a, b):
        for key in fa:
            assert np.array_equal(fa[key], fb[key]), key
    c, _ = _rollout(8)
    assert not np.array_equal(a[0]["proprio"], c[0]["proprio"])


def test_reset_randomizes_box_and_start_within_ranges(square_env):
    env = square_env
    cfg = env.config
    holes, starts = [], []
    for seed in range(20):
        obs, info = env.reset(seed=seed)
        holes.append(info["hole_pos"])
        starts.append(obs["proprio"][:3] - info["hole_pos"])
    holes, starts = np.array(holes), np.array(starts)
    assert cfg.box_x_range[0] <= holes[:, 0].min() and holes[:, 0].max() <= cfg.box_x_range[1]
    assert cfg.box_y_range[0] <= holes[:, 1].min() and holes[:, 1].max() <= cfg.box_y_range[1]
    assert holes[:, :2].std(axis=0).min() > 0.02
    assert np.abs(starts[:, :2]).max() <= cfg.start_xy_offset + 1e-4
    assert cfg.start_height_range[0] - 1e-4 <= starts[:, 2].min()
    assert starts[:, 2].max() <= cfg.start_height_range[1] + 1e-4


def test_occlusion_blacks_out_the_camera_for_its_window():
    env = PegInsertionEnv(peg="round", occlude=(2, 4), image_size=32)
    obs, _ = env.reset(seed=0)
    seen = []
    for _ in range(5):
        obs, *_ = env.step(np.zeros(3))
        seen.append((obs["rgb"].max(), obs["depth"].max()))
    env.close()
    # obs after step k shows step k; steps 2 and 3 are blacked out
    assert [s[0] > 0 for s in seen] == [True, False, False, True, True]
    assert seen[1][1] == 0.0 and seen[0][1] > 0.5


def _heuristic_tips(peg, seed, **options):
    env = PegInsertionEnv(peg=peg, image_size=32, **options)
    policy = make_policy("heuristic", env.config.max_displacement)
    obs, info = env.reset(seed=seed)
    policy.reset(np.random.default_rng(seed), info)
    tips = [obs["proprio"][:3]]
    while True:
        obs, _, term, trunc, info = env.step(policy.act(obs, info))
        tips.append(obs["proprio"][:3])
        if term or trunc:
            break
    env.close()
    return np.array(tips), info


def test_push_displaces_the_arm_and_the_heuristic_still_completes():
    calm, _ = _heuristic_tips("round", 0)
    pushed, info = _heuristic_tips("round", 0, push_step=3, push_force=(0.0, 40.0, 0.0), push_duration=0.2)
    n = min(len(calm), len(pushed), 10)
    assert np.array_equal(calm[:4], pushed[:4])  # identical until the push starts
    assert (pushed[:n, 1] - calm[:n, 1]).max() > 0.003  # shoved along +y by millimetres
    assert info["outcome"] == "completed"  # closed loop: it comes back and inserts


def test_simulation_fault_ends_the_episode_with_a_flag(square_env):
    env = square_env
    obs, _ = env.reset(seed=0)
    env.data.qvel[2] = np.nan
    obs2, reward, terminated, truncated, info = env.step(np.zeros(3))
    assert terminated and not truncated and reward == 0.0
    assert info["sim_fault"] in ("nan_state",) or info["sim_fault"].startswith("mujoco_warning")
    assert all(np.all(np.isfinite(v)) for v in obs2.values())
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(3))
    obs, info = env.reset(seed=0)  # a reset recovers
    assert info["sim_fault"] == ""


def test_exploded_velocity_is_a_fault(square_env):
    env = square_env
    env.reset(seed=0)
    env.data.qvel[6] = 400.0
    _, _, terminated, _, info = env.step(np.zeros(3))
    assert terminated and info["sim_fault"] != ""


@pytest.mark.parametrize(
    "options, message",
    [
        ({"peg": "star"}, "unknown peg 'star'; choose one of: round, square"),
        ({"clearance_mm": -1.0}, "clearance_mm must be"),
        ({"clearance_mm": 0.0}, "clearance_mm must be > 0"),
        ({"image_size": 0}, "image_size must be an integer in \\[16, 1024\\] pixels, got 0"),
        ({"hole_depth_mm": 90.0}, "peg_length_mm \\(80.0\\) must exceed hole_depth_mm"),
        ({"box_x_range": (0.7, 0.5)}, "box_x_range must be"),
    ],
)
def test_bad_options_are_rejected_with_the_value(options, message):
    with pytest.raises(ValueError, match=message):
        PegInsertionEnv(**options)


def test_unknown_keyword_lists_the_known_ones():
    with pytest.raises(TypeError, match="accepts: peg, clearance_mm"):
        PegInsertionEnv(pegg="square")


@pytest.mark.parametrize(
    "action, message",
    [
        (np.zeros(2), "shape \\(3,\\)"),
        (np.zeros((3, 1)), "shape \\(3,\\)"),
        (np.array([0.0, np.nan, 0.0]), "finite"),
        (np.array([np.inf, 0.0, 0.0]), "finite"),
    ],
)
def test_bad_actions_are_rejected(square_env, action, message):
    square_env.reset(seed=0)
    with pytest.raises(ValueError, match=message):
        square_env.step(action)


def test_ft_window_is_the_last_32_of_50_samples(square_env):
    assert PHYSICS_PER_STEP == 50
    env = square_env
    obs, _ = env.reset(seed=0)
    obs, *_ = env.step(np.zeros(3))
    raw = env._ft_buffer[-32:]
    noise_free = env._tare - raw
    assert np.abs(obs["ft"] - noise_free).max() < 0.05 * 6  # only the added noise differs


def test_envs_dropped_without_close_in_any_order_leave_the_others_rendering():
    # MuJoCo frees a dropped renderer's GL objects in whatever context is current: another env's, whose
    # camera then read all-zero RGB and 3 m depth from the third env on (issue 13, item 6).
    import gc

    reference = gym.make("vt/PegInsertion-v0", image_size=32)
    expected = reference.reset(seed=1)[0]
    assert expected["rgb"].max() > 0 and expected["depth"].min() < 2.0

    def check(obs, what):
        assert np.array_equal(obs["rgb"], expected["rgb"]), f"{what}: RGB differs (max {obs['rgb'].max()})"
        assert np.array_equal(obs["depth"], expected["depth"]), f"{what}: depth differs"

    for s in range(4):  # the loop: each env replaces (drops) the previous one
        env = gym.make("vt/PegInsertion-v0", image_size=32)
        check(env.reset(seed=1)[0], f"loop env {s}")
    del env
    envs = [PegInsertionEnv(image_size=32) for _ in range(4)]
    for drop in (2, 0, 1):  # out of creation order, some collected by the cycle collector
        envs[drop] = None
        gc.collect()
        for i, e in enumerate(envs):
            if e is not None:
                check(e.reset(seed=1)[0], f"env {i} after dropping env {drop}")
    check(reference.reset(seed=1)[0], "the first env, after all that")
    envs[3].close()
    envs[3].close()  # closing twice is harmless
    reference.close()
