"""vt's additions for making z carry where the hole is, each against a hand-computed case: the hindsight hole
target, spatial-softmax keypoints and coordinate channels, the probe, the completion credit, the explore
policy, the privileged state's hole noise, the camera-less cell and the placement ranges."""

import math

import numpy as np
import pytest
import torch

from vtdata.loader import hole_targets


# ------------------------------------------------------------------------------------------ hole targets
def test_hole_targets_hand_computed():
    """Five frames: the tip descends; the next cycle of frame 3 is in contact with the tip at the floor
    (z = 0.010 m), so P = ee_next[3] and every frame gets P - ee[t]."""
    ee = np.array([[0.50, 0.00, 0.100], [0.51, 0.01, 0.060], [0.52, 0.01, 0.030], [0.52, 0.01, 0.015],
                   [0.521, 0.011, 0.010]])
    ee_next = np.r_[ee[1:], ee[-1:]]
    contact = np.array([0.0, 0.0, 1.0, 1.0, 1.0])  # frame 2's next cycle touches too, at 15 mm: a wall, not the floor
    offset, valid = hole_targets(ee, ee_next, contact, bottom_z=0.010)
    assert valid.tolist() == [1.0] * 5
    bottom = np.array([0.521, 0.011, 0.010])
    np.testing.assert_allclose(offset, bottom - ee, atol=1e-7)
    np.testing.assert_allclose(offset[0], [0.021, 0.011, -0.090], atol=1e-7)


def test_hole_targets_need_contact_at_the_floor_height():
    ee = np.array([[0.50, 0.0, 0.05], [0.50, 0.0, 0.011], [0.50, 0.0, 0.011]])
    ee_next = np.r_[ee[1:], ee[-1:]]
    # at the floor's height but no F/T contact: nothing
    assert hole_targets(ee, ee_next, np.zeros(3), 0.010)[1].sum() == 0
    # pressing on the table beside the box (z = 0, 10 mm under the floor): not a completion
    table = np.array([[0.50, 0.0, 0.05], [0.50, 0.0, 0.0], [0.50, 0.0, 0.0]])
    assert hole_targets(table, np.r_[table[1:], table[-1:]], np.ones(3), 0.010)[1].sum() == 0
    # within the 2 mm tolerance of the floor, in contact: the target
    offset, valid = hole_targets(ee, ee_next, np.array([0.0, 1.0, 1.0]), 0.010)
    assert valid.sum() == 3 and offset[0, 2] == pytest.approx(-0.039)


def test_hole_bottom_is_the_cells_fixture_height():
    """The floor's height used by the loader is where a completed insertion's tip really is in the cell."""
    from vtdata.cell.env import PegInsertionEnv
    from vtdata.cell.scene import HOLE_BOTTOM_Z

    env = PegInsertionEnv(peg="square", camera=False)
    try:
        env.reset(seed=3)
        bottom = env.data.site_xpos[env.model.site("hole_bottom").id]
        assert bottom[2] == pytest.approx(HOLE_BOTTOM_Z, abs=1e-9)
    finally:
        env.close()


# ------------------------------------------------------------------------------------------ keypoints
def test_spatial_softmax_finds_one_bright_spot():
    """An 8 x 8 map, zero but one pixel (row 2, column 5): with the identity 1 x 1 convolution and a cold
    softmax the keypoint is that pixel's centre, x = -1 + (2*5 + 1)/8 = 0.375, y = -1 + (2*2 + 1)/8 = -0.375."""
    from vtmodels.encoders import SpatialSoftmax

    ss = SpatialSoftmax(1, 1)
    with torch.no_grad():
        ss.conv.weight.fill_(1.0)
        ss.conv.bias.zero_()
        ss.log_temperature.fill_(math.log(0.01))
    x = torch.zeros(1, 1, 8, 8)
    x[0, 0, 2, 5] = 1.0
    out = ss(x)
    assert out.shape == (1, 2)
    assert out[0, 0].item() == pytest.approx(0.375, abs=1e-4)
    assert out[0, 1].item() == pytest.approx(-0.375, abs=1e-4)
    # a flat map: the centre (0, 0)
    assert ss(torch.zeros(1, 1, 8, 8)).abs().max().item() < 1e-6


def test_coordinate_channels_hand_computed():
    from vtmodels.encoders import coordinate_channels

    out = coordinate_channels(torch.zeros(2, 3, 2, 4))
    assert out.shape == (2, 5, 2, 4)
    assert out[1, 3, 0].tolist() == pytest.approx([-0.75, -0.25, 0.25, 0.75])  # columns
    assert out[1, 4, :, 0].tolist() == pytest.approx([-0.5, 0.5])  # rows


def test_keypoint_options_leave_the_paper_encoder_unchanged_and_are_recorded():
    from vtmodels.model import ModelConfig, MultimodalModel
    from vtmodels.train import model_config_to_dict

    paper = MultimodalModel(ModelConfig(image_size=64))
    assert paper.encoder_parameter_counts()["rgb"] == 456_160  # the paper's table
    assert "image_keypoints" not in model_config_to_dict(paper.config)  # old fingerprints stay
    kp = MultimodalModel(ModelConfig(image_size=64, image_keypoints=8, coord_channels=True, hole_weight=1.0))
    # + 1x1 conv 64 -> 8 (520) + temperature (1) + 16 more inputs to the output layer (16 * 256) + 2 input channels
    # (2 * 16 * 7 * 7)
    assert kp.encoder_parameter_counts()["rgb"] == 456_160 + 520 + 1 + 16 * 256 + 2 * 16 * 49
    d = model_config_to_dict(kp.config)
    assert d["image_keypoints"] == 8 and d["coord_channels"] is True and d["hole_weight"] == 1.0
    batch = {"rgb": torch.rand(2, 3, 64, 64), "depth": torch.rand(2, 1, 64, 64), "ft": torch.zeros(2, 32, 6),
             "proprio": torch.zeros(2, 13), "action": torch.zeros(2, 3)}
    out = kp(batch)
    assert out["hole_offset"].shape == (2, 3) and out["z"].shape == (2, 128)
    with pytest.raises(ValueError, match="image_keypoints"):
        ModelConfig(image_keypoints=-1)


def test_hole_loss_by_hand():
    from vtmodels.losses import TOUCH_SCALE_M, compute_losses
    from vtmodels.model import ModelConfig

    config = ModelConfig(modalities=("ft", "proprio"), fusion="concat", z_dim=4, hole_weight=2.0)
    outputs = {"contact_logit": torch.zeros(2), "ee_next": torch.zeros(2, 3),
               "hole_offset": torch.tensor([[1.0, 0.0, 0.0], [5.0, 5.0, 5.0]])}
    batch = {"contact_next": torch.zeros(2), "ee_next": torch.zeros(2, 3),
             "hole_offset": torch.tensor([[0.0, 0.0, TOUCH_SCALE_M], [9.0, 9.0, 9.0]]),
             "has_hole": torch.tensor([1.0, 0.0])}
    terms = compute_losses(outputs, batch, config)
    # row 0 only: target (0, 0, 1) in 5 cm units, prediction (1, 0, 0): squared error 2 over 3 axes, times 2
    assert terms["hole"].item() == pytest.approx(2.0 * 2.0 / 3.0)


def test_a_world_frame_hole_head_subtracts_the_tips_own_position():
    """hole_frame "world": the model's hole offset is the head's world position (about HOLE_WORLD_ORIGIN, in 5 cm
    units) minus the tip from the proprioception. By hand: a head that says "the hole is at (0.60, 0.02, 0.01)"
    gives the offset from each tip; the loss against the hindsight targets of a moving tip is then 0. The frame
    is recorded only when it is not the default (old fingerprints stay); without the hole head it is refused."""
    from vtmodels.losses import TOUCH_SCALE_M, compute_losses
    from vtmodels.model import HOLE_FRAMES, HOLE_WORLD_ORIGIN, ModelConfig, MultimodalModel
    from vtmodels.train import model_config_from_dict, model_config_to_dict, normalize_batch

    config = ModelConfig(modalities=("ft", "proprio"), fusion="concat", z_dim=4, hole_weight=1.0, hole_frame="world")
    model = MultimodalModel(config)
    hole = np.array([0.60, 0.02, 0.01])
    world = torch.as_tensor((hole - np.asarray(HOLE_WORLD_ORIGIN)) / TOUCH_SCALE_M, dtype=torch.float32)
    last = model.hole_head.net[-1]
    with torch.no_grad():  # a head that ignores z and always names that point
        for p in model.hole_head.parameters():
            p.zero_()
        last.bias.copy_(world)
    tips = torch.tensor([[0.50, 0.00, 0.20], [0.58, 0.03, 0.05], [0.60, 0.02, 0.01]])
    proprio = torch.zeros(3, 13)
    proprio[:, :3] = tips
    offset = model.hole_offset(torch.randn(3, 4), proprio)
    want = (torch.as_tensor(hole, dtype=torch.float32) - tips) / TOUCH_SCALE_M  # (0.1, 0.02, -0.19) / 0.05, ...
    torch.testing.assert_close(offset, want, rtol=0, atol=1e-5)
    torch.testing.assert_close(offset[0], torch.tensor([2.0, 0.4, -3.8]), rtol=0, atol=1e-5)
    # forward reads the raw tip that normalize_batch keeps beside the normalized proprio
    stats = {"proprio": (torch.full((13,), 0.3), torch.full((13,), 0.1))}
    batch = normalize_batch({"ft": torch.zeros(3, 32, 6), "proprio": proprio, "action": torch.zeros(3, 3)}, stats)
    torch.testing.assert_close(batch["tip"], tips)
    assert not torch.allclose(batch["proprio"][:, :3], tips)
    out = model(batch)
    targets = {"contact_next": torch.zeros(3), "ee_next": torch.zeros(3, 3), "has_hole": torch.ones(3),
               "hole_offset": torch.as_tensor(hole, dtype=torch.float32) - tips}
    assert compute_losses(out, targets, config)["hole"].item() == pytest.approx(0.0, abs=1e-9)
    tip_frame = MultimodalModel(ModelConfig(modalities=("ft", "proprio"), fusion="concat", z_dim=4, hole_weight=1.0))
    tip_frame.hole_head.load_state_dict(model.hole_head.state_dict())
    torch.testing.assert_close(tip_frame.hole_offset(torch.randn(3, 4), proprio), world.expand(3, 3))  # no tip
    assert model_config_to_dict(config)["hole_frame"] == "world"
    assert "hole_frame" not in model_config_to_dict(tip_frame.config)
    assert model_config_from_dict(model_config_to_dict(config)).hole_frame == "world"
    with pytest.raises(ValueError, match="hole_frame.*hole_weight"):
        ModelConfig(hole_frame="world")
    with pytest.raises(ValueError, match="hole_frame must be one of tip, world"):
        ModelConfig(hole_weight=1.0, hole_frame="camera")
    # the CLI offers exactly the model's frames (it does not import the model at parse time)
    from pipelines.cli import build_parser

    import argparse

    commands = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    train = next(a for a in commands.choices["train-repr"]._actions if a.dest == "hole_frame")
    assert tuple(train.choices) == HOLE_FRAMES
    # the origin is part of every world-frame checkpoint's meaning: changing it would move old models' estimates
    assert HOLE_WORLD_ORIGIN == (0.56, 0.0, 0.01)
    with pytest.raises(ValueError, match="needs the tip's position"):
        model.hole_offset(torch.randn(3, 4))


# ------------------------------------------------------------------------------------------ the probe
def test_probe_recovers_a_known_linear_answer_and_not_noise():
    from vtrl.probe import probe_features

    rng = np.random.default_rng(0)
    episodes = np.repeat(np.arange(40), 25)
    z = rng.normal(size=(len(episodes), 16))
    a = rng.normal(size=(16, 3)) * 0.01
    target = z @ a + rng.normal(size=(len(z), 3)) * 1e-5
    out = probe_features(z, target, episodes, mlp=False)
    assert out["fit_episodes"] == 28 and out["scored_episodes"] == 12
    assert min(out["linear"]["r2"].values()) > 0.999
    assert out["linear"]["xy_error_mm"] < 0.1 < out["linear"]["xy_baseline_mm"]
    noise = rng.normal(size=(len(z), 3)) * 0.01
    out = probe_features(z, noise, episodes, mlp=True)
    assert max(out["linear"]["r2"].values()) < 0.05 and max(out["mlp"]["r2"].values()) < 0.05


def test_probe_mlp_fits_a_nonlinear_answer_the_linear_probe_misses():
    from vtrl.probe import probe_features

    rng = np.random.default_rng(1)
    episodes = np.repeat(np.arange(60), 20)
    z = rng.uniform(-1, 1, size=(len(episodes), 4))
    target = 0.01 * np.c_[np.abs(z[:, 0]), z[:, 1] ** 2, np.abs(z[:, 2])]  # even functions: no linear signal
    out = probe_features(z, target, episodes, mlp=True)
    assert max(out["linear"]["r2"].values()) < 0.1
    assert min(out["mlp"]["r2"].values()) > 0.8


def test_probe_is_split_by_episode_and_needs_placements():
    from vtrl.probe import probe_features

    with pytest.raises(ValueError, match="4 episodes"):
        probe_features(np.zeros((6, 2)), np.zeros((6, 3)), np.array([0, 0, 1, 1, 2, 2]))


def test_hole_head_scores_by_hand():
    """Three frames: errors 3-4-5 (5 mm), 0 and 6-8-10 (10 mm); the second is near the hole, the third in
    contact: overall 5 mm, near 0, in contact 10; no contact frame gives None."""
    from vtrl.probe import hole_head_scores

    pred = np.array([[0.003, 0.004], [0.010, -0.020], [0.0, 0.0]])
    truth = np.array([[0.0, 0.0], [0.010, -0.020], [0.006, 0.008]])
    target = np.array([[0.05, 0.0, 0.03], [0.01, 0.0, 0.005], [0.0, 0.03, 0.0]])
    out = hole_head_scores(pred, truth, target, np.array([False, False, True]))
    assert out["xy_error_mm"] == pytest.approx(5.0) and out["near_frames"] == 1
    assert out["near_xy_error_mm"] == pytest.approx(0.0) and out["contact_xy_error_mm"] == pytest.approx(10.0)
    assert hole_head_scores(pred, truth, target, np.zeros(3, bool))["contact_xy_error_mm"] is None


def test_probe_frames_driven_by_a_trained_policy(tmp_path):
    """--policy: the episodes are the trained policy's own (here: privileged, deterministic), every frame with
    the truth and the world vector from the tip to the hole's axis, which is the hole-frame position's
    negative horizontally (the box is not rotated)."""
    from vtrl.policy import PolicyConfig, train_policy
    from vtrl.probe import collect_probe_frames

    out = tmp_path / "p"
    train_policy(None, out, PolicyConfig(peg="square", episodes=1, max_steps=8, image_size=32, steps_per_update=16,
                                         batch_size=8, eval_episodes=0), progress=False)
    data = collect_probe_frames(lambda obs, info: np.zeros(2, np.float32), episodes=2, steps=6, seed=3,
                                cell_options={"image_size": 32}, policy=out)
    assert data["z"].shape == (12, 2) and list(np.unique(data["episode"])) == [0, 1]
    np.testing.assert_allclose(data["to_hole_xy"], -data["target"][:, :2], atol=2e-3)
    assert data["contact"].dtype == bool
    # the frames are the policy's: replaying its actions from the same seeds gives the same truth
    from vtdata.cell.env import PegInsertionEnv
    from vtdata.seeding import episode_seeds
    from vtrl.policy import make_policy_runner

    env = PegInsertionEnv(peg="square", image_size=32, max_steps=6)
    try:
        env_seed, rng = episode_seeds(3, 1)
        obs, info = env.reset(seed=env_seed)
        runner = make_policy_runner(str(out), env)
        runner.reset(rng, info)
        replay = []
        for _ in range(6):
            replay.append(info["peg_pos_in_hole"])
            obs, _r, _te, _tr, info = env.step(runner.act(obs, info))
    finally:
        env.close()
    np.testing.assert_allclose(data["target"][data["episode"] == 1], np.asarray(replay), atol=1e-9)
# ------------------------------------------------------------------------------------------ RL parts
def test_completion_credit_hand_computed():
    """gamma 0.9, time limit 10: completing at step 8 leaves 2 steps, credit 10 (0.9 + 0.81) = 17.1."""
    from vtrl.policy import CompletionCredit

    class Cell:
        class config:
            max_steps = 10

            class reward:
                r_completion = 10.0

    class Env:
        unwrapped = Cell()

    wrapper = CompletionCredit.__new__(CompletionCredit)
    wrapper.env, wrapper.gamma = Env(), 0.9
    assert wrapper.credit(2) == pytest.approx(17.1)
    assert wrapper.credit(0) == 0.0
    wrapper.gamma = 1.0
    assert wrapper.credit(3) == pytest.approx(30.0)


def test_completion_credit_in_the_cell():
    """The heuristic completes; the training env pays the cell's reward plus the credit on that step only."""
    from vtdata.cell.env import PegInsertionEnv
    from vtdata.policies import HeuristicPolicy
    from vtrl.policy import CompletionCredit

    env = CompletionCredit(PegInsertionEnv(peg="square", camera=False, max_steps=150), gamma=0.99)
    try:
        obs, info = env.reset(seed=0)
        policy = HeuristicPolicy(0.01)
        policy.reset(np.random.default_rng(0), info)
        for _ in range(150):
            before = env.unwrapped._return
            obs, reward, terminated, truncated, info = env.step(policy.act(obs, info))
            paid = env.unwrapped._return - before
            if terminated:
                left = 150 - info["step"]
                assert info["completed"] and left > 0
                assert reward == pytest.approx(paid + 10.0 * 0.99 * (1 - 0.99 ** left) / 0.01)
                break
            assert reward == pytest.approx(paid)
        else:
            pytest.fail("the heuristic did not complete")
    finally:
        env.close()


def test_explore_policy_switches_to_the_heuristic():
    from vtdata.policies import ExplorePolicy

    info = {"hole_pos": np.array([0.55, 0.0, 0.05]), "goal_pos": np.array([0.5, 0.0, 0.2])}
    obs = {"proprio": np.r_[0.5, 0.0, 0.2, np.zeros(10)], "ft": np.zeros((32, 6))}
    a, b = ExplorePolicy(0.01), ExplorePolicy(0.01)
    a.reset(np.random.default_rng(3), info)
    b.reset(np.random.default_rng(3), info)
    assert a.switch_at == b.switch_at and 0 <= a.switch_at <= 80
    acts = [a.act(obs, info) for _ in range(a.switch_at + 1)]
    assert all(np.abs(x).max() <= 0.01 for x in acts)
    # after the switch: the heuristic's approach, straight at the point above the (perceived) hole
    last = acts[-1]
    assert last[0] > 0 and abs(last[1]) < 0.005


def test_privileged_hole_noise_is_constant_over_an_episode():
    from vtrl.encoded_env import PrivilegedFeatures

    obs = {"proprio": np.zeros(13), "ft": np.zeros((32, 6))}
    info = {"peg_pos_in_hole": np.array([0.01, 0.02, 0.03]), "goal_pos": np.zeros(3)}
    clean = PrivilegedFeatures()
    noisy = PrivilegedFeatures(hole_noise_mm=5.0)
    noisy.new_episode(np.random.default_rng(0))
    first, again = noisy(obs, info), noisy(obs, info)
    np.testing.assert_array_equal(first, again)
    error = (first[:3] - clean(obs, info)[:3]) / 20.0  # the part's scale is x 20
    expected = np.random.default_rng(0).normal(0.0, 0.005, 2)
    np.testing.assert_allclose(error, [*expected, 0.0], atol=1e-6)
    with pytest.raises(ValueError, match="hole_noise_mm"):
        PrivilegedFeatures(hole_noise_mm=-1.0)


def test_camera_off_cell_has_the_same_physics_and_no_images():
    from vtdata.cell.env import PegInsertionEnv

    on, off = PegInsertionEnv(peg="square", image_size=32), PegInsertionEnv(peg="square", image_size=32, camera=False)
    try:
        assert "rgb" not in off.observation_space.spaces and "depth" not in off.observation_space.spaces
        a, _ = on.reset(seed=4)
        b, _ = off.reset(seed=4)
        assert set(b) == {"ft", "proprio"}
        for _ in range(3):
            a, *_ = on.step([0.0, 0.0, -0.005])
            b, *_ = off.step([0.0, 0.0, -0.005])
        np.testing.assert_array_equal(a["proprio"], b["proprio"])
        np.testing.assert_array_equal(a["ft"], b["ft"])
        with pytest.raises(ValueError, match="camera"):
            PegInsertionEnv(camera="no")
    finally:
        on.close()
        off.close()


def test_box_range_option_hand_computed():
    from vtrl.policy import PolicyConfig

    assert PolicyConfig().placement_options() == {}
    opts = PolicyConfig(box_range_mm=20).placement_options()
    assert opts["box_x_range"] == pytest.approx((0.54, 0.58)) and opts["box_y_range"] == pytest.approx((-0.02, 0.02))
    assert PolicyConfig(box_range_mm=0).placement_options()["box_x_range"] == pytest.approx((0.56, 0.56))
    assert "box_range_mm" not in PolicyConfig().to_dict() and PolicyConfig(box_range_mm=0).to_dict()["box_range_mm"] == 0
    with pytest.raises(ValueError, match="box_range_mm"):
        PolicyConfig(box_range_mm=-5)


def test_a_keypoint_option_on_paper_model_weights_is_named(tmp_path):
    """A checkpoint whose config asks for keypoints (or CoordConv, or the hole head) but whose weights are the
    paper model's: loading names the option instead of a bare state-dict error."""
    import json

    from safetensors.torch import save_file

    from vtmodels.model import ModelConfig, MultimodalModel
    from vtmodels.train import load_checkpoint, model_config_to_dict

    paper = MultimodalModel(ModelConfig(image_size=32, z_dim=16))
    save_file({k: v.contiguous() for k, v in paper.state_dict().items()}, str(tmp_path / "model.safetensors"))
    for option, value in (("image_keypoints", 4), ("coord_channels", True), ("hole_weight", 1.0)):
        config = model_config_to_dict(ModelConfig(image_size=32, z_dim=16, **{option: value}))
        (tmp_path / "checkpoint.json").write_text(json.dumps({"model_config": config}))
        with pytest.raises(ValueError, match=option):
            load_checkpoint(tmp_path)
    (tmp_path / "checkpoint.json").write_text(json.dumps({"model_config": model_config_to_dict(paper.config)}))
    model, _ = load_checkpoint(tmp_path)  # the matching config loads
    assert model.config.image_keypoints == 0


def test_compare_groups_seeds_and_sweeps_by_hand():
    """Three seeds of one arm give mean and sample spread; the privileged arms that vary the hole error form a
    sweep (no option = 0 mm), the box-range arm stays out of it, and so does an arm with another option on."""
    from vtrl.experiments import _sweep, arm_groups, policy_options

    def arm(stage, seed, completed, rep="none (privileged state)", options=None, encoder_stage=None):
        return {"stage": stage, "seed": seed, "representation": rep, "encoder_stage": encoder_stage, "peg": "square",
                "options": options or {}, "budget": {"max_steps": 200, "envs": 2},
                "eval": {"episodes": 50, "completion_rate": completed / 50, "completed": completed,
                         "inserted": 50 - completed, "touched": 0, "failed": 0}}

    arms = [arm("p0", 0, 45), arm("p1", 1, 48), arm("p2", 2, 42),
            arm("n5", 0, 30, options={"hole_noise_mm": 5.0}), arm("r0", 0, 50, options={"box_range_mm": 0}),
            arm("h0", 0, 10, rep="rgb+depth+ft+proprio (concat, z 128, + hole target)", encoder_stage="repr-hole"),
            arm("s0", 0, 5, options=policy_options({"box_range_mm": 0, "shaping": 20.0, "seed": 0})),
            arm("s1", 1, 7, options=policy_options({"box_range_mm": None, "shaping": 0.0, "with_proprio": True}))]
    longer = arm("L1", 1, 44)  # the plain arm's config with a longer RL budget: another experiment, too
    longer["budget"] = {**longer["budget"], "episodes_budget": 2000}
    with_longer = arm_groups(arms + [longer])
    assert with_longer[-1]["stages"] == ["L1"] and with_longer[-1]["episodes_budget"] == 2000
    groups = arm_groups(arms)
    # shaping and the proprioception make other experiments, not more seeds of the fixed-box or plain arm
    assert [g["stages"] for g in groups] == [g["stages"] for g in with_longer[:-1]] == \
        [["p0", "p1", "p2"], ["n5"], ["r0"], ["h0"], ["s0"], ["s1"]]
    assert groups[4]["options"] == {"box_range_mm": 0, "shaping": 20.0}
    g = groups[0]
    assert g["completion_mean"] == pytest.approx(0.9)
    assert g["completion_std"] == pytest.approx(np.std([0.9, 0.96, 0.84], ddof=1))
    assert g["shares_mean"]["inserted"] == pytest.approx(0.1)
    assert groups[1]["completion_std"] is None
    noise = _sweep(groups, "hole_noise_mm")
    assert list(noise) == ["none (privileged state)"]
    assert [(v, round(m, 3)) for v, m, _ in noise["none (privileged state)"]] == [(0.0, 0.9), (5.0, 0.6)]
    ranges = _sweep(groups, "box_range_mm")
    assert [(v, m) for v, m, _ in ranges["none (privileged state)"]] == [(0.0, 1.0), (999.0, pytest.approx(0.9))]


def test_compare_sweeps_the_evaluation_placement_range_over_seeds_by_hand():
    """Two seeds evaluated on a fixed box and within +-20 mm beside their headline (the default placements):
    per range the seeds' completions, mean and sample spread; a drawn-action or other-peg evaluation on a range
    is no point, and a group evaluated only on its own placements has no sweep."""
    from vtrl.experiments import _condition, arm_groups, eval_range_sweep

    def ev(stage, completed, r=None, stochastic=False, pegs=("square",)):
        return {"stage": stage, "box_range_mm": r, "pegs": list(pegs),
                "condition": _condition({}, stochastic, r), "overall": {"completion_rate": completed / 50}}

    def arm(stage, seed, completed, evaluations, rep="z"):
        return {"stage": stage, "seed": seed, "representation": rep, "encoder_stage": rep, "peg": "square",
                "options": {}, "budget": {"max_steps": 200, "envs": 2},
                "eval": {"episodes": 50, "completion_rate": completed / 50, "completed": completed,
                         "inserted": 0, "touched": 50 - completed, "failed": 0},
                "evaluations": [ev(stage + "-default", completed), *evaluations]}

    arms = [arm("a0", 0, 40, [ev("a0-r0", 50, 0), ev("a0-r20", 45, 20), ev("a0-r20-drawn", 10, 20, True)]),
            arm("a1", 1, 30, [ev("a1-r0", 48, 0), ev("a1-r20", 35, 20), ev("a1-r0-round", 1, 0, pegs=("round",))]),
            arm("b0", 0, 20, [], rep="other")]
    assert _condition({}, False, 0) == "fixed box" and _condition({}, True, 20) == "stochastic actions; box within +-20 mm"
    [sweep] = eval_range_sweep(arms, arm_groups(arms))
    assert sweep["stages"] == ["a0", "a1"]
    got = {p["box_range_mm"]: p for p in sweep["points"]}
    assert sorted(got) == [0.0, 20.0, 999.0]
    assert got[0.0]["completion_rates"] == [1.0, 0.96] and got[0.0]["mean"] == pytest.approx(0.98)
    assert got[20.0]["completion_rates"] == [0.9, 0.7]
    assert got[20.0]["std"] == pytest.approx(np.std([0.9, 0.7], ddof=1))
    assert got[999.0]["completion_rates"] == [0.8, 0.6] and got[999.0]["mean"] == pytest.approx(0.7)


def test_compare_names_the_parts_a_policy_sees_with_and_without_z():
    """An arm's options text: the parts beside z read "z + ..."; without z they are all the policy sees, so they
    are named alone; the F/T mean and z's principal components are named; options that are off (the config's defaults) are not."""
    from vtrl.experiments import _options_text, policy_options

    on = {"shaping": 100.0, "with_proprio": True, "with_hole_estimate": True, "hole_memory": True, "with_ft": True}
    assert _options_text(policy_options(on)) == ("shaping 100, z + proprioception, z + its hole estimate remembered "
                                                 "over the episode, z + the F/T window's mean")
    assert _options_text(policy_options({**on, "without_z": True})) == (
        "shaping 100, proprioception, its hole estimate remembered over the episode, the F/T window's mean, "
        "without z itself")
    assert _options_text(policy_options({"with_ft": True, "z_components": 8})) == (
        "z's 8 leading principal components, z + the F/T window's mean")
    assert policy_options({"with_ft": False, "without_z": False, "z_components": 0, "seed": 3}) == {}


def test_compare_names_every_session_of_a_resumed_policy():
    """A policy resumed at another commit: its "Exact versions" line names the earlier session's commit (dirty
    included) and the wall time over both sessions; a policy trained in one go names neither."""
    from vtrl.experiments import _earlier, _sessions

    last = {"package": "0.1.0", "git_commit": "b" * 40, "git_dirty": False}
    early = {"package": "0.1.0", "git_commit": "a" * 40, "git_dirty": True}
    resumed = {"code_version": last, "earlier_code_versions": [early, last], "train_sessions": 3}
    assert _earlier(resumed) == f" (earlier sessions: {'a' * 12} with uncommitted changes)"
    assert _sessions(resumed) == " over 3 sessions"
    # resumed from a checkpoint without the counter: the time is the last session's, and says so
    assert _sessions({**resumed, "train_seconds_all_sessions": False}) == " (the last of 3 sessions)"
    once = {"code_version": last, "earlier_code_versions": [], "train_sessions": 1}
    assert _earlier(once) == _sessions(once) == ""
    assert _sessions({"code_version": last}) == ""  # a record from before the counter


def test_settled_collection_gives_every_completed_episode_its_hole_target(tmp_path):
    """A heuristic collection that stops at completion has no frame at the floor in contact (the tip is within
    the 2 mm tolerance when the cell ends the episode, before it touches the floor), so no hole target; with
    settle_steps the episode goes on pressed on the floor, and the hindsight target is within the clearance
    of the truth (the tip in the hole frame, stored beside it: -s - (0, 0, depth))."""
    import pyarrow.parquet as pq

    from vtdata.collect import CollectConfig, collect
    from vtdata.labels import AlignmentParams
    from vtdata.loader import TrainingSamples

    base = dict(policy="heuristic", pegs=("square",), episodes=2, seed=3, max_steps=120, image_size=16,
                alignment=AlignmentParams(seed=0))
    collect(CollectConfig(**base), tmp_path / "plain", workers=1)
    collect(CollectConfig(**base, settle_steps=3), tmp_path / "settled", workers=1)
    plain = TrainingSamples(tmp_path / "plain")
    assert all(plain._episode(e).has_hole.sum() == 0 for e in plain.episodes)
    settled = TrainingSamples(tmp_path / "settled")
    truth = {}
    for f in sorted((tmp_path / "settled" / "data").rglob("*.parquet")):
        t = pq.read_table(f, columns=["episode_index", "truth.peg_pos_in_hole"])
        for e, v in zip(t.column("episode_index").to_pylist(), t.column("truth.peg_pos_in_hole").to_pylist()):
            truth.setdefault(e, []).append(v)
    for e in settled.episodes:
        ep = settled._episode(e)
        assert ep.has_hole.min() == 1.0
        assert len(ep.has_hole) == len(plain._episode(e).has_hole) + 3  # 3 steps more than the plain episode
        want = -np.asarray(truth[e]) - np.array([0.0, 0.0, 0.04])
        assert np.abs(ep.hole_offset - want)[:, :2].max() < 0.0011  # the 1 mm of clearance on each side
        assert np.abs(ep.hole_offset - want)[:, 2].max() < 0.0005
    with pytest.raises(ValueError, match="settle_steps"):
        CollectConfig(settle_steps=-1)


def test_potential_shaping_hand_computed():
    """Phi(s) = -k ||s - (0, 0, -h)||: a step from 50 mm above the mouth (on the axis, 90 mm from the bottom
    of the 40 mm hole) to 40 mm above adds gamma (-k 0.080) - (-k 0.090); a terminal step adds -Phi(s)."""
    from vtrl.policy import PotentialShaping

    class Cell:
        class config:
            hole_depth = 0.04

    class Env:
        unwrapped = Cell()

    w = PotentialShaping.__new__(PotentialShaping)
    w.env, w.k, w.gamma = Env(), 10.0, 0.99
    assert w.potential({"peg_pos_in_hole": [0.0, 0.0, 0.05]}) == pytest.approx(-0.9)
    assert w.potential({"peg_pos_in_hole": [0.003, 0.004, -0.04]}) == pytest.approx(-0.05)
    w._phi = -0.9

    class Inner:
        unwrapped = Cell()

        def __init__(self, info, terminated):
            self.result = ({}, 1.0, terminated, False, info)

        def step(self, action):
            return self.result

    w.env = Inner({"peg_pos_in_hole": [0.0, 0.0, 0.04]}, False)
    reward = w.step(None)[1]
    assert reward == pytest.approx(1.0 + 0.99 * -0.8 + 0.9)
    w.env = Inner({"peg_pos_in_hole": [0.0, 0.0, -0.039]}, True)
    assert w.step(None)[1] == pytest.approx(1.0 + 0.0 + 0.8)


def test_explore_with_a_trained_policy_drives_the_first_steps_then_the_heuristic(tmp_path):
    """--explore-with: the first explore_steps actions of every episode are the trained policy's own
    (replayed here from the same seeds), the rest the heuristic's; the dataset records the policy's weights;
    bad combinations are refused before anything is created."""
    import pyarrow.parquet as pq

    from vtdata.cell.env import PegInsertionEnv
    from vtdata.collect import CollectConfig, collect
    from vtdata.labels import AlignmentParams
    from vtdata.seeding import episode_seeds
    from vtrl.policy import PolicyConfig, make_policy_runner, read_policy_metadata, train_policy

    pol = tmp_path / "pol"
    train_policy(None, pol, PolicyConfig(peg="square", episodes=1, max_steps=8, image_size=16, steps_per_update=16,
                                         batch_size=8, eval_episodes=0), progress=False)
    config = CollectConfig(policy="explore", pegs=("square",), episodes=2, seed=4, max_steps=10, image_size=16,
                           explore_with=str(pol), explore_steps=(3, 3), alignment=AlignmentParams(seed=0))
    assert config.to_dict()["explore_with_weights"] == read_policy_metadata(pol)["files"]["model.safetensors"]
    assert CollectConfig.from_dict(config.to_dict()) == config
    collect(config, tmp_path / "ds", workers=1)
    actions = {}
    for f in sorted((tmp_path / "ds" / "data").rglob("*.parquet")):
        t = pq.read_table(f, columns=["episode_index", "action"])
        for e, a in zip(t.column("episode_index").to_pylist(), t.column("action").to_pylist()):
            actions.setdefault(e, []).append(a)
    env = PegInsertionEnv(peg="square", image_size=16, max_steps=10)
    try:
        for e in (0, 1):
            env_seed, rng = episode_seeds(4, e)
            obs, info = env.reset(seed=env_seed)
            runner = make_policy_runner(str(pol), env)
            runner.reset(rng, info)
            for t in range(3):
                a = runner.act(obs, info)
                np.testing.assert_allclose(actions[e][t], a, rtol=1e-5, atol=1e-7)
                obs, _r, _te, _tr, info = env.step(a)
    finally:
        env.close()
    with pytest.raises(ValueError, match="--policy explore"):
        CollectConfig(policy="mixed", explore_with=str(pol))
    with pytest.raises(ValueError, match="not a trained policy"):
        CollectConfig(policy="explore", explore_with=str(tmp_path))
    with pytest.raises(ValueError, match="explore_steps"):
        CollectConfig(policy="explore", explore_steps=(5, 2))
