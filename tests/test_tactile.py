"""The tactile pads (vtdata.cell: tactile=True): MuJoCo's touch_grid sensors at the grasp."""

import xml.etree.ElementTree as ET

import mujoco
import numpy as np
import pytest

import vtdata  # noqa: F401
from vtdata.cell.env import NOMINAL_QUAT, POSTURE, PegInsertionEnv
from vtdata.cell.kinematics import solve_ik
from vtdata.cell.scene import build_scene_xml


def _pad_force_in_tool_frame(env, reading: np.ndarray) -> np.ndarray:
    """Each pad's summed (normal, across, towards) channels as a force vector in the tool frame, (2, 3)."""
    m, d = env.model, env.data
    tool = d.xmat[m.body("tool").id].reshape(3, 3)
    out = []
    for k, name in enumerate(("left", "right")):
        n, tx, ty = reading[k].sum(axis=(1, 2))
        pad = d.site_xmat[m.site(f"tactile_{name}").id].reshape(3, 3)  # world from pad
        out.append(tool.T @ pad @ np.array([tx, ty, n]))
    return np.array(out)


@pytest.fixture(scope="module")
def tactile_env():
    env = PegInsertionEnv(peg="square", image_size=32, tactile=True, tactile_noise=0.0, tactile_size=(12, 12))
    yield env
    env.close()


def test_observation_has_the_configured_taxel_images_only_when_enabled():
    env = PegInsertionEnv(peg="round", image_size=32, tactile=True, tactile_size=(6, 10))
    plain = PegInsertionEnv(peg="round", image_size=32)
    try:
        obs, _ = env.reset(seed=0)
        assert env.observation_space["tactile"].shape == (2, 3, 6, 10)
        assert obs["tactile"].shape == (2, 3, 6, 10) and obs["tactile"].dtype == np.float32
        assert env.observation_space.contains(obs)
        assert "tactile" not in plain.observation_space.spaces
        assert "tactile" not in plain.reset(seed=0)[0]
    finally:
        env.close()
        plain.close()


def test_tactile_is_zero_without_contact_and_noise_has_its_spread():
    quiet = PegInsertionEnv(peg="square", image_size=32, tactile=True, tactile_noise=0.0)
    noisy = PegInsertionEnv(peg="square", image_size=32, tactile=True, tactile_noise=0.05)
    try:
        for env in (quiet, noisy):
            obs, info = env.reset(seed=3)
            for _ in range(5):
                obs, _, _, _, info = env.step(np.array([0.0, 0.0, 0.005]))  # up, away from the box
            assert not info["contact"]
            if env is quiet:
                assert np.count_nonzero(obs["tactile"]) == 0
            else:
                assert np.std(obs["tactile"]) == pytest.approx(0.05, rel=0.1)
                assert abs(float(np.mean(obs["tactile"]))) < 0.01
                assert np.count_nonzero(env.tactile_reading(noise=False)) == 0
    finally:
        quiet.close()
        noisy.close()


def test_tactile_grows_with_the_pressing_force_and_sums_to_the_contact_force(tactile_env):
    env = tactile_env
    obs, info = env.reset(seed=2)
    target = info["hole_pos"] + np.array([0.030, 0.0, 0.01])  # above the wall top, beside the hole
    for _ in range(40):
        obs, _, _, _, info = env.step(np.clip(target - obs["proprio"][:3], -0.01, 0.01))
    assert not info["contact"] and np.count_nonzero(obs["tactile"]) == 0
    totals, forces = [], []
    for depth in (0.002, 0.005, 0.009):  # the goal this far below the wall top: a harder press each time
        goal = target - np.array([0.0, 0.0, 0.01 + depth])
        for _ in range(30):
            obs, _, _, _, info = env.step(np.clip(goal - env._goal, -0.01, 0.01))
        assert info["contact"]
        reading = env.tactile_reading(noise=False)
        totals.append(float(np.abs(reading[:, 0]).sum()))
        tared = env._tare[:3] - env.raw_force_torque()[:3]  # the box's push on the peg, tool frame
        forces.append(tared[2])
        # Each pad sees every contact of the peg: its channels, rotated back to the tool frame, are the
        # contact force the wrist F/T sensor measures.
        for pad_force in _pad_force_in_tool_frame(env, reading):
            np.testing.assert_allclose(pad_force, tared, atol=0.02 * abs(tared[2]) + 0.3)
    assert forces[0] > 2.0 and forces[0] < forces[1] < forces[2]
    assert totals[0] > 1.0 and totals[0] < totals[1] < totals[2]


def _pressed_on_probes(probes_xy, size=(9, 9)) -> np.ndarray:
    """Tactile reading (2, 3, rows, cols) with the peg tip pressed 0.5 mm into small fixed spheres at the given
    tool-frame (x, y) offsets under the tip (mj_forward: the contact forces of that penetration)."""
    env = PegInsertionEnv(peg="square", image_size=32, tactile=True, tactile_noise=0.0, tactile_size=size)
    try:
        root = ET.fromstring(build_scene_xml(env.config.scene_spec()))
    finally:
        env.close()
    tip = np.array([0.55, 0.0, 0.3])  # in the arm's plane of symmetry (world xz = the plane between the pads)
    radius = 0.003
    m = mujoco.MjModel.from_xml_string(ET.tostring(root, encoding="unicode"))
    d = mujoco.MjData(m)
    qpos = solve_ik(m, d, m.site("peg_tip").id, tip, NOMINAL_QUAT, POSTURE)
    d.qpos[:] = qpos
    mujoco.mj_kinematics(m, d)
    # the probes in the tip's actual frame (IK is exact to a fraction of a mm only): an exactly symmetric press
    site = m.site("peg_tip").id
    frame, origin = d.site_xmat[site].reshape(3, 3), d.site_xpos[site]
    world = root.find("worldbody")
    for i, (x, y) in enumerate(probes_xy):
        pos = origin + frame @ np.array([x, y, -radius + 0.0005])
        ET.SubElement(world, "geom", name=f"probe{i}", type="sphere", size=str(radius),
                      pos=" ".join(f"{v:.12g}" for v in pos), contype="1", conaffinity="1", condim="1", priority="1")
    m = mujoco.MjModel.from_xml_string(ET.tostring(root, encoding="unicode"))
    m.opt.gravity[:] = 0.0  # the penetration alone presses (frictionless probes: forces along the normals)
    d = mujoco.MjData(m)
    d.qpos[:] = qpos
    mujoco.mj_forward(m, d)
    assert d.ncon == len(probes_xy)
    rows, cols = size
    start = int(m.sensor("tactile_left").adr[0])
    return d.sensordata[start:start + 2 * 3 * rows * cols].reshape(2, 3, rows, cols).copy()


def test_left_and_right_pads_are_mirror_images_for_a_centred_press():
    # Two contacts symmetric about the tool's xz plane (the plane between the pads), off the axis in x.
    t = _pressed_on_probes([(0.008, 0.006), (0.008, -0.006)])
    left, right = t[0], t[1]
    assert np.abs(left[0]).sum() > 1.0
    assert np.count_nonzero(np.abs(left[0]) > 1e-9) == 2  # the two contacts in two different taxels
    # The right pad is the left one turned about the peg axis: the same taxels with columns reversed, the
    # across-pad shear flipped. The two contact forces themselves differ by a few per cent (the arm's inertia
    # is not exactly symmetric), hence the tolerance, 10 % of the image's total.
    mirrored = left[:, :, ::-1] * np.array([1.0, -1.0, 1.0])[:, None, None]
    for c in range(3):
        assert set(map(tuple, np.argwhere(np.abs(right[c]) > 1e-9))) == \
            set(map(tuple, np.argwhere(np.abs(mirrored[c]) > 1e-9)))
    assert np.abs(right - mirrored).sum() <= 0.10 * np.abs(left).sum()


def test_an_off_centre_press_is_not_mirrored():
    t = _pressed_on_probes([(0.008, 0.006)])
    left, right = t[0], t[1]
    assert np.abs(left[0]).sum() > 1.0 and np.abs(right[0]).sum() > 1.0
    mirrored = left[:, :, ::-1] * np.array([1.0, -1.0, 1.0])[:, None, None]
    assert np.abs(right - mirrored).sum() > 0.5 * np.abs(left).sum()


@pytest.mark.parametrize("options, message", [
    ({"tactile_size": (0, 8)}, "tactile_size"),
    ({"tactile_size": (8,)}, "tactile_size"),
    ({"tactile_fov": (30.0, 120.0)}, "tactile_fov"),
    ({"tactile_noise": -1.0}, "tactile_noise"),
    ({"tactile": "yes"}, "tactile must be"),
])
def test_bad_tactile_options_name_the_field(options, message):
    with pytest.raises(ValueError, match=message):
        PegInsertionEnv(**options)


# ------------------------------------------------------------------------------------------- dataset
from vtdata import schema  # noqa: E402
from vtdata.collect import CollectConfig, collect, simulate_episode  # noqa: E402

TACTILE_CONFIG = CollectConfig(policy="heuristic", pegs=("square",), episodes=2, seed=5, max_steps=40, image_size=32,
                               tactile=True, tactile_size=(6, 8), tactile_noise=0.01)


@pytest.fixture(scope="module")
def tactile_dataset(tmp_path_factory):
    root = tmp_path_factory.mktemp("tactile") / "ds"
    collect(TACTILE_CONFIG, root, workers=1)
    return root


def test_the_dataset_round_trips_the_tactile_feature(tactile_dataset):
    import json

    import pyarrow.parquet as pq
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from vtdata.loader import TrainingSamples
    from vtdata.merge import column_to_numpy
    from vtdata.validate import validate_dataset

    root = tactile_dataset
    info = json.loads((root / "meta" / "info.json").read_text())
    spec = info["features"][schema.TACTILE]
    assert spec["dtype"] == "float32" and tuple(spec["shape"]) == (2, 3, 6, 8)
    assert "touch_grid" in spec["description"]
    vt = json.loads((root / "meta" / "vt.json").read_text())
    assert vt["config"]["tactile"] is True and vt["config"]["tactile_size"] == [6, 8]
    # what the cell gave, frame by frame, is what the parquet holds
    expected = np.concatenate([simulate_episode(TACTILE_CONFIG, i)[0][schema.TACTILE] for i in range(2)])
    import pyarrow as pa

    table = pa.concat_tables([pq.read_table(f) for f in sorted((root / "data").rglob("*.parquet"))])
    stored = column_to_numpy(table.column(schema.TACTILE)).reshape(-1, 2, 3, 6, 8)
    order = np.argsort(column_to_numpy(table.column("index")))
    np.testing.assert_array_equal(stored[order], expected)
    assert np.abs(expected).max() > 5.0  # the heuristic presses the peg in: real contact forces are in there
    # stock LeRobot reads it back
    ds = LeRobotDataset("vt/test", root=root, video_backend="pyav")
    np.testing.assert_array_equal(np.asarray(ds[3][schema.TACTILE]), expected[3])
    # vt's loader gives it (and the partner frame's) to the trainer
    samples = TrainingSamples(root)
    item = samples[3]
    assert tuple(item["tactile"].shape) == (2, 3, 6, 8)
    np.testing.assert_array_equal(item["tactile"].numpy(), expected[3])
    partner = int(table.column(schema.PARTNER).to_numpy()[order][3])
    np.testing.assert_array_equal(item["tactile_partner"].numpy(), expected[partner])
    report = validate_dataset(root)
    assert report.ok, [(c.name, c.detail) for c in report.failed]


def test_a_dataset_without_pads_has_no_tactile_feature_and_keeps_its_config_dict():
    plain = CollectConfig(episodes=1)
    assert "tactile" not in plain.to_dict()
    assert schema.TACTILE not in schema.features(32)
    assert CollectConfig.from_dict(TACTILE_CONFIG.to_dict()) == TACTILE_CONFIG


# ------------------------------------------------------------------------------------------- model
import torch  # noqa: E402

from vtmodels.encoders import TactileEncoder  # noqa: E402
from vtmodels.model import DEFAULT_MODALITIES, ModelConfig, MultimodalModel  # noqa: E402


def test_the_tactile_switch_adds_exactly_its_encoder_and_its_expert():
    for fusion in ("poe", "concat"):
        base = MultimodalModel(ModelConfig(fusion=fusion, z_dim=32, image_size=32))
        both = MultimodalModel(ModelConfig(modalities=DEFAULT_MODALITIES + ("tactile",), fusion=fusion, z_dim=32,
                                           image_size=32))
        assert "tactile" not in base.encoders and isinstance(both.encoders["tactile"], TactileEncoder)
        extra = sum(p.numel() for p in both.parameters()) - sum(p.numel() for p in base.parameters())
        tactile = sum(p.numel() for p in both.encoders["tactile"].parameters())
        fusion_extra = 0 if fusion == "poe" else 2 * 32 * 32  # concat's first layer takes one more 2 z code
        assert extra == tactile + fusion_extra
    assert ModelConfig().modalities == ("rgb", "depth", "ft", "proprio")
    assert ModelConfig(modalities=("tactile", "rgb")).has_alignment  # tactile is haptic
    assert not ModelConfig(modalities=("tactile", "ft")).has_alignment


def test_the_tactile_encoder_shares_its_cnn_over_the_pads_and_tells_them_apart():
    torch.manual_seed(0)
    enc = TactileEncoder(z_dim=16)
    x = torch.zeros(3, 2, 3, 8, 8)
    x[:, 0, 0, 2, 5] = 20.0  # a press seen by the left pad only
    swapped = x.flip(1)  # the same image on the right pad instead
    out, out_swapped = enc(x), enc(swapped)
    assert out.shape == (3, 32)
    assert not torch.allclose(out, out_swapped)  # pad order matters
    # the CNN is shared: the per-pad features of the swapped input are the original's, in the other order
    feats = enc.pad_out(torch.nn.functional.adaptive_avg_pool2d(enc.convs(torch.tanh(x.flatten(0, 1) / 10.0)), 4)
                        .flatten(1)).reshape(3, 2, -1)
    feats_s = enc.pad_out(torch.nn.functional.adaptive_avg_pool2d(
        enc.convs(torch.tanh(swapped.flatten(0, 1) / 10.0)), 4).flatten(1)).reshape(3, 2, -1)
    torch.testing.assert_close(feats_s, feats.flip(1))
    assert enc(torch.zeros(1, 2, 3, 16, 12)).shape == (1, 32)  # any taxel resolution
    with pytest.raises(ValueError, match="tactile must be"):
        enc(torch.zeros(1, 3, 8, 8))


def test_a_tactile_model_needs_a_dataset_with_pads(tmp_path):
    from vtmodels.train import SchemaMismatchError, check_dataset_for_model

    plain = tmp_path / "plain"
    collect(CollectConfig(episodes=1, max_steps=5, image_size=32), plain, workers=1)
    with pytest.raises(SchemaMismatchError, match="observation.tactile .*--tactile"):
        check_dataset_for_model(plain, ModelConfig(modalities=("rgb", "tactile"), image_size=32))


def test_a_tactile_representation_trains_and_encodes_the_cell_for_a_policy(tactile_dataset, tmp_path):
    from vtmodels.train import TrainConfig, train
    from vtrl.encoded_env import EncodedObservation, EncoderMismatchError
    from vtrl.policy import PolicyConfig, with_encoder_sensors
    from vtrl.encoded_env import EncoderFeatures

    torch.manual_seed(0)
    out = tmp_path / "enc"
    result = train(tactile_dataset, out, TrainConfig(model=ModelConfig(modalities=("rgb", "ft", "proprio", "tactile"),
                                                                       z_dim=16, image_size=32, fusion="concat"),
                                                     epochs=1, batch_size=8, val_fraction=0.5),
                   progress=False)
    assert result["epochs_completed"] == 1
    meta = __import__("json").loads((out / "checkpoint.json").read_text())
    assert meta["tactile_size"] == [6, 8]
    features = EncoderFeatures(out)
    # the policy's cell gets the pads the encoder was trained with
    config = with_encoder_sensors(PolicyConfig(image_size=32), features)
    assert config.tactile and config.tactile_size == (6, 8)
    env = PegInsertionEnv(**config.cell_options())
    wrapped = EncodedObservation(env, features)
    z, _ = wrapped.reset(seed=0)
    assert z.shape == (16,) and wrapped.observation_space.shape == (16,)
    for bad, message in (({}, "'tactile'.*tactile=True"), ({"tactile": True, "tactile_size": (8, 8)},
                                                                    r"\(2, 3, 6, 8\)")):
        other = PegInsertionEnv(image_size=32, **bad)
        with pytest.raises(EncoderMismatchError, match=message):
            EncodedObservation(other, features)
        other.close()
    wrapped.close()
