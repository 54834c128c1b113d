"""TRPO policies on a frozen representation: the observation wrappers, training, checkpoints, resume,
`vt train-policy`, `vt eval --policy DIR` (with --record), `vt bench policy`, and `vt push` / `vt pull` of a
policy directory. Everything at 32 px with a tiny encoder (z 16, one epoch on 4 short episodes) and tiny
TRPO budgets (8-step episodes, 16-step updates)."""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

import cv2
import gymnasium as gym
import numpy as np
import pytest
import torch

from pipelines.cli import main
from test_hub import hub  # noqa: F401  (fixture: loopback Hub + network guard + isolated HF caches)
from vtdata.cell.env import PegInsertionEnv
from vtdata.model_store import check_model_dir, file_sha256
from vtrl.encoded_env import PRIVILEGED_DIM, EncodedObservation, EncoderMismatchError, PrivilegedState
from vtrl.policy import PolicyConfig, PolicyExistsError, load_policy, read_policy_metadata, train_policy


def _last_json(out: str) -> dict:
    return json.loads(out.strip().splitlines()[-1])


def _tiny(**kw) -> PolicyConfig:
    base = dict(peg="square", episodes=3, seed=0, max_steps=8, image_size=32, steps_per_update=16, batch_size=8,
                eval_episodes=1, eval_every=2, z_norm_steps=64)  # 64 random-action steps: about 0.3 s, not 5
    base.update(kw)
    return PolicyConfig(**base)


def _params(module) -> dict[str, torch.Tensor]:
    return {k: v.detach().clone() for k, v in module.state_dict().items()}


@pytest.fixture(scope="module")
def encoder_dir(tmp_path_factory):
    from vtdata.collect import CollectConfig, collect
    from vtdata.labels import AlignmentParams
    from vtmodels.model import ModelConfig
    from vtmodels.train import TrainConfig, train

    root = tmp_path_factory.mktemp("policy")
    collect(CollectConfig(policy="mixed", pegs=("square",), episodes=4, seed=0, max_steps=15, image_size=32,
                          alignment=AlignmentParams(seed=0)), root / "ds", workers=1)
    train(root / "ds", root / "enc", TrainConfig(model=ModelConfig(z_dim=16, image_size=32), epochs=1, batch_size=8),
          progress=False)
    return root / "enc"


@pytest.fixture(scope="module")
def trained(encoder_dir, tmp_path_factory):
    """A tiny policy, the live model's deterministic actions at the last update, and the encoder's weights
    before training."""
    from vtmodels.train import FrozenEncoder
    from vtrl.policy import PolicyRunner

    before = _params(FrozenEncoder(encoder_dir))
    sha_before = file_sha256(encoder_dir / "model.safetensors")
    out = tmp_path_factory.mktemp("trained") / "policy"
    probe = np.random.default_rng(7).standard_normal((5, 16)).astype(np.float32)
    live = {}

    def on_update(row, model):
        live["rows"] = live.get("rows", []) + [row]
        runner = PolicyRunner(model.policy, None, 0.01, deterministic=True)
        live["actions"] = np.stack([runner.action(x) for x in probe])
        live["predict"] = model.policy.predict(probe, deterministic=True)[0]

    result = train_policy(encoder_dir, out, _tiny(), progress=False, on_update=on_update)
    return {"out": out, "result": result, "live": live, "probe": probe, "before": before, "sha_before": sha_before}


# ------------------------------------------------------------------------------------------------ wrappers
def test_encoded_observation_matches_the_encoder(encoder_dir):
    from vtmodels.train import FrozenEncoder

    env = EncodedObservation(PegInsertionEnv(image_size=32), encoder_dir)
    assert env.observation_space == gym.spaces.Box(-np.inf, np.inf, (16,), np.float32)
    z, info = env.reset(seed=3)
    assert z.shape == (16,) and z.dtype == np.float32 and np.all(np.isfinite(z))
    assert env.observation_space.contains(z)
    z2, *_ = env.step(np.zeros(3))
    raw = env.unwrapped._last_obs
    encoder = FrozenEncoder(encoder_dir)
    expected = encoder({"rgb": torch.from_numpy(raw["rgb"]).permute(2, 0, 1).float()[None] / 255.0,
                        "depth": torch.from_numpy(raw["depth"]).permute(2, 0, 1)[None],
                        "ft": torch.from_numpy(raw["ft"])[None], "proprio": torch.from_numpy(raw["proprio"])[None]})
    np.testing.assert_allclose(z2, expected[0].numpy(), rtol=1e-5, atol=1e-6)
    assert not any(p.requires_grad for p in env.encoder.parameters()) and not env.encoder.training
    env.close()


def test_privileged_state_is_the_documented_vector():
    env = PrivilegedState(PegInsertionEnv(image_size=32))
    assert env.observation_space.shape == (PRIVILEGED_DIM,) == (25,)
    x, info = env.reset(seed=1)
    np.testing.assert_allclose(x[:3], info["peg_pos_in_hole"] * 20.0, rtol=1e-5)
    x, _, _, _, info = env.step(np.array([0.0, 0.0, -0.01]))
    np.testing.assert_allclose(x[3:6], (info["goal_pos"] - env.unwrapped._last_obs["proprio"][:3]) * 100.0,
                               rtol=1e-4, atol=1e-5)
    env.close()


class _DropDepth(gym.ObservationWrapper):
    def __init__(self, env):
        super().__init__(env)
        self.observation_space = gym.spaces.Dict({k: v for k, v in env.observation_space.spaces.items()
                                                  if k != "depth"})

    def observation(self, obs):
        return {k: v for k, v in obs.items() if k != "depth"}


def test_wrapper_rejects_a_missing_modality_and_another_image_size(encoder_dir):
    with pytest.raises(EncoderMismatchError, match=r"64 px images but the encoder was trained on 32 px.*image_size=32"):
        EncodedObservation(PegInsertionEnv(image_size=64), encoder_dir)
    with pytest.raises(EncoderMismatchError, match=r"modality 'depth'.*--modalities"):
        EncodedObservation(_DropDepth(PegInsertionEnv(image_size=32)), encoder_dir)


@pytest.mark.parametrize("envs", [1, 3])
def test_encoded_dummy_vec_env_gives_each_env_its_own_z(encoder_dir, envs):
    """Raw cells in one process, encoded on a second thread in two halves (3 envs: a batch of 2, then 1):
    each env's z is the one-at-a-time z of that env's own observation (bit for bit with one env, to float
    rounding in a batch), the terminal observation of a truncated episode comes back encoded (the last
    step's, not the new episode's first), and the encoder stays frozen."""
    from vtrl.encoded_env import EncoderFeatures
    from vtrl.vec_encoded import EncodedDummyVecEnv

    features = EncoderFeatures(encoder_dir)
    cells = [PegInsertionEnv(image_size=32, max_steps=3) for _ in range(envs)]
    venv = EncodedDummyVecEnv([lambda c=c: c for c in cells], features)
    assert venv.observation_space == gym.spaces.Box(-np.inf, np.inf, (16,), np.float32)
    assert venv.chunk == (1 if envs == 1 else 2)
    before = _params(venv.encoder)
    venv.seed(5)

    def check(z):
        for i, cell in enumerate(cells):
            if envs == 1:
                assert np.array_equal(z[i], features(cell._last_obs))
            else:
                np.testing.assert_allclose(z[i], features(cell._last_obs), rtol=1e-5, atol=1e-5)

    z = venv.reset()
    assert z.shape == (envs, 16) and z.dtype == np.float32
    check(z)
    if envs > 1:
        assert not np.allclose(z[0], z[1])  # different episodes, not one observation twice
    actions = np.tile([[0.004, 0.0, -0.002]], (envs, 1)) * np.arange(1, envs + 1)[:, None]
    for step in range(3):
        last = [dict(c._last_obs) for c in cells]
        z, _r, dones, infos = venv.step(actions)
        if step < 2:
            check(z)
    assert dones.all()  # max_steps 3: all truncated and reset
    check(z)  # the new episodes' first observations
    for i in range(envs):
        t = infos[i]["terminal_observation"]
        assert t.shape == (16,) and not np.allclose(t, z[i]) and not np.allclose(t, features(last[i]))
    for k, v in _params(venv.encoder).items():
        assert torch.equal(before[k], v), k
    venv.close()


def _small_cell(rank: int, max_steps: int = 3):
    return PegInsertionEnv(image_size=32, max_steps=max_steps)


def _encoded_cell(rank: int, max_steps: int, spec: tuple):
    """A small cell wrapped in its own features, as a subprocess worker of the default VecEnv builds it."""
    from vtrl.encoded_env import make_features, wrap_features

    return wrap_features(_small_cell(rank, max_steps), make_features(spec))


class _FailingCell(PegInsertionEnv):
    """A cell whose third step raises (an env failing inside a grouped worker)."""

    def step(self, action):
        self._steps_taken = getattr(self, "_steps_taken", 0) + 1
        if self._steps_taken >= 3:
            raise FloatingPointError("the cell's third step failed")
        return super().step(action)


def _failing_cell(rank: int):
    return _FailingCell(image_size=32, max_steps=50) if rank == 2 else PegInsertionEnv(image_size=32, max_steps=50)


@pytest.mark.parametrize("memory", [False, True], ids=["z", "z-and-remembered-hole"])
def test_grouped_vec_env_gives_each_env_its_own_z_in_any_grouping(encoder_dir, request, memory):
    """vec_env "grouped": 3 cells in 2 worker processes (a group of 2 encoded as one batch, and 1). Every z,
    terminal observation, reward and done equals what the same cells give in one process (EncodedDummyVecEnv,
    the same seeds and actions) to float rounding; attributes and methods reach each env by its global index.
    With --hole-memory too: each worker keeps its envs' memories through their resets as the one process does,
    and so does each process of the default VecEnv (one env per subprocess, its features' slot 0)."""
    import functools

    from stable_baselines3.common.vec_env import SubprocVecEnv

    from vtrl.encoded_env import EncoderFeatures
    from vtrl.vec_encoded import EncodedDummyVecEnv
    from vtrl.vec_grouped import GroupedSubprocVecEnv

    enc = request.getfixturevalue("hole_encoder_dir") if memory else encoder_dir
    features = EncoderFeatures(enc, hole_estimate=memory, hole_memory=memory)
    dim = 16 + (3 if memory else 0)
    # the envs end on different steps (2, 3, 3), so a worker encodes the terminal observations of some of its envs
    fns = [functools.partial(_small_cell, j, max_steps) for j, max_steps in enumerate((2, 3, 3))]
    spec = (str(enc), False, memory, memory)
    grouped = GroupedSubprocVecEnv(fns, workers=2, spec=spec, observation_space=features.space)
    local = EncodedDummyVecEnv([f for f in fns], features)
    seen = []  # the one process's z and terminal observations, step by step
    try:
        assert grouped.groups == [[0, 1], [2]] and grouped.observation_space == features.space
        for venv in (grouped, local):
            venv.seed(11)
        za, zb = grouped.reset(), local.reset()
        zb0 = zb.copy()
        assert za.shape == (3, dim) and za.dtype == np.float32
        np.testing.assert_allclose(za, zb, rtol=1e-5, atol=1e-5)
        assert not np.allclose(za[0], za[2])
        actions = np.tile([[0.5, 0.0, -0.3]], (3, 1)) * np.arange(1, 4)[:, None]
        ended = []
        for _ in range(3):
            (za, ra, da, ia), (zb, rb, db, ib) = grouped.step(actions), local.step(actions)
            np.testing.assert_allclose(za, zb, rtol=1e-5, atol=1e-5)
            np.testing.assert_allclose(ra, rb, rtol=1e-6)
            assert np.array_equal(da, db)
            ended.append(da.tolist())
            seen.append((zb, [b.get("terminal_observation") for b in ib]))
            for a, b in zip(ia, ib):
                assert ("terminal_observation" in a) == ("terminal_observation" in b)
                if "terminal_observation" in a:
                    assert a["terminal_observation"].shape == (dim,)
                    np.testing.assert_allclose(a["terminal_observation"], b["terminal_observation"], rtol=1e-5,
                                               atol=1e-5)
        assert ended == [[False, False, False], [True, False, False], [False, True, True]]
        assert len(grouped.reset_infos) == 3
        grouped.set_attr("tag", "a")
        grouped.set_attr("tag", "c", indices=[2])
        assert grouped.get_attr("tag") == ["a", "a", "c"]
        assert grouped.get_attr("tag", indices=[2, 0]) == ["c", "a"]
        assert grouped.env_method("get_wrapper_attr", "tag", indices=[1, 2]) == ["a", "c"]
    finally:
        grouped.close()
        local.close()
    if memory:
        sub = SubprocVecEnv([functools.partial(_encoded_cell, j, max_steps, spec)
                             for j, max_steps in enumerate((2, 3, 3))])
        try:
            sub.seed(11)
            np.testing.assert_allclose(sub.reset(), zb0, rtol=1e-5, atol=1e-5)
            for zb, terminal in seen:
                z, _r, _d, infos = sub.step(actions)
                np.testing.assert_allclose(z, zb, rtol=1e-5, atol=1e-5)
                for info, want in zip(infos, terminal):
                    assert ("terminal_observation" in info) == (want is not None)
                    if want is not None:
                        np.testing.assert_allclose(info["terminal_observation"], want, rtol=1e-5, atol=1e-5)
        finally:
            sub.close()
    with pytest.raises(ValueError, match=r"workers must be between 1 and the number of envs \(3\), got 4"):
        GroupedSubprocVecEnv(fns, workers=4)


def test_grouped_workers_act_the_rollouts_as_sb3_acts_them(encoder_dir):
    """vec_env "grouped" trains with the workers acting the rollouts (vtrl.vec_grouped.worker_acting): each
    worker runs the whole rollout of its cells with a copy of the policy. On the same cells and seeds (3 cells
    in 2 workers, episodes of 2 and 3 steps ending inside the rollouts, so the time-limit bootstrap runs), two
    updates' rollouts fill sb3's buffer as sb3's own loop does, to float rounding: observations, actions,
    rewards, values, log-probabilities, advantages, returns, starts. The second rollout runs the updated
    weights (so they reach the workers), the callbacks see the same dones and infos at the same step counts,
    and sb3's own loop never asks the workers to act."""
    import functools

    from sb3_contrib import TRPO
    from stable_baselines3.common.callbacks import BaseCallback

    from vtrl.encoded_env import EncoderFeatures
    from vtrl.vec_grouped import GroupedSubprocVecEnv, worker_acting

    features = EncoderFeatures(encoder_dir)
    fns = [functools.partial(_small_cell, j, max_steps) for j, max_steps in enumerate((2, 3, 3))]
    spec = (str(encoder_dir), False, False, False)
    keys = ("observations", "actions", "rewards", "values", "log_probs", "advantages", "returns", "episode_starts")
    records = {}
    for name, algorithm in (("sb3", TRPO), ("workers", worker_acting(TRPO))):
        venv = GroupedSubprocVecEnv(fns, workers=2, spec=spec, observation_space=features.space)
        rollouts, steps = [], []

        class Spy(BaseCallback):
            def _on_step(self) -> bool:
                steps.append((self.locals["dones"].tolist(), [sorted(i) for i in self.locals["infos"]],
                              self.model.num_timesteps))
                return True

            def _on_rollout_end(self) -> None:
                rollouts.append({k: getattr(self.model.rollout_buffer, k).copy() for k in keys})

        try:
            model = algorithm("MlpPolicy", venv, n_steps=4, batch_size=6, seed=3, verbose=0)
            weights = []
            for _ in range(2):
                weights.append(_params(model.policy))
                model.learn(total_timesteps=1, callback=Spy(), reset_num_timesteps=False)
            records[name] = (rollouts, steps, model.num_timesteps, getattr(venv, "_actor_token", None), weights)
        finally:
            venv.close()
    (ra, sa, na, token_a, wa), (rb, sb, nb, token_b, wb) = records["sb3"], records["workers"]
    assert token_a is None and token_b is not None  # sb3's loop stepped; worker_acting's workers acted
    assert na == nb == 24 and len(ra) == len(rb) == 2 and [s[0] for s in sa] == [s[0] for s in sb]
    assert [s[1:] for s in sa] == [s[1:] for s in sb]  # the same infos' keys at the same step counts
    assert sum(sum(d) for d, _, _ in sb) >= 6  # episodes ended inside the rollouts (bootstrapped values)
    assert not torch.equal(wb[0]["action_net.weight"], wb[1]["action_net.weight"])  # the update changed them
    for a, b in zip(ra, rb):
        for k in keys:
            np.testing.assert_allclose(b[k], a[k], rtol=1e-4, atol=1e-4, err_msg=k)
    assert not np.allclose(ra[0]["actions"], ra[1]["actions"])


def test_a_failing_env_in_a_grouped_worker_raises_its_error_and_close_does_not_hang():
    """The third env (second worker) raises on its third step: step raises WorkerError with the env's own
    error, the other worker's answer is read too, and close() ends both workers promptly."""
    import functools
    import time

    from vtrl.vec_grouped import GroupedSubprocVecEnv, WorkerError

    venv = GroupedSubprocVecEnv([functools.partial(_failing_cell, j) for j in range(3)], workers=2)
    try:
        venv.seed(0)
        venv.reset()
        assert venv.has_attr("config") and not venv.has_attr("no_such_attribute")
        with pytest.raises(WorkerError, match="no_such_attribute"):
            venv.get_attr("no_such_attribute")
        actions = np.zeros((3, 3))
        venv.step(actions)
        venv.step(actions)
        with pytest.raises(WorkerError, match=r"worker 1 \(envs 2-2\)(.|\n)*the cell's third step failed"):
            venv.step(actions)
    finally:
        started = time.perf_counter()
        venv.close()
        # a hang would be forever; 30 s leaves room for a machine loaded by other work (10 s failed once so)
        assert time.perf_counter() - started < 30
    assert not any(p.is_alive() for p in venv.processes)


def test_encoded_dummy_vec_env_rejects_cells_the_encoder_cannot_read(encoder_dir):
    from vtrl.encoded_env import EncoderFeatures
    from vtrl.vec_encoded import EncodedDummyVecEnv

    with pytest.raises(EncoderMismatchError, match=r"64 px images but the encoder was trained on 32 px"):
        EncodedDummyVecEnv([lambda: PegInsertionEnv(image_size=64)], EncoderFeatures(encoder_dir))


def test_a_batch_of_one_is_the_encoders_own_batch_bit_for_bit(encoder_dir):
    """The policy features give exactly the z of the encoder on a hand-built standard batch (channels
    first, contiguous), for one observation and inside a batch of three to float rounding: training
    (several envs) and evaluation (one observation) see the same numbers."""
    from vtrl.encoded_env import EncoderFeatures

    features = EncoderFeatures(encoder_dir)
    cell = PegInsertionEnv(image_size=32)
    obs, _ = cell.reset(seed=2)
    hand = {"rgb": torch.from_numpy(obs["rgb"]).permute(2, 0, 1).float().div(255.0)[None].contiguous(),
            "depth": torch.from_numpy(obs["depth"]).permute(2, 0, 1)[None].contiguous(),
            "ft": torch.from_numpy(obs["ft"])[None].contiguous(),
            "proprio": torch.from_numpy(obs["proprio"])[None].contiguous()}
    with torch.no_grad():
        expected = features.encoder(hand).numpy()[0]
    assert np.array_equal(features(obs), expected)
    others = [cell.step(np.array([0.003, 0.0, -0.002]))[0] for _ in range(2)]
    np.testing.assert_allclose(features.batch([obs, *others])[0], expected, rtol=1e-5, atol=1e-5)
    cell.close()


# ------------------------------------------------------------------------------------------------ training
def test_encoder_weights_are_unchanged_by_policy_training(trained, encoder_dir):
    from vtmodels.train import FrozenEncoder

    after_source = _params(FrozenEncoder(encoder_dir))
    after_copy = _params(FrozenEncoder(trained["out"] / "encoder"))
    for k, v in trained["before"].items():
        assert torch.equal(v, after_source[k]) and torch.equal(v, after_copy[k]), k
    assert file_sha256(encoder_dir / "model.safetensors") == trained["sha_before"]
    assert file_sha256(trained["out"] / "encoder" / "model.safetensors") == trained["sha_before"]


def test_encoder_stays_frozen_inside_a_trpo_update(encoder_dir):
    """The wrapper's in-memory encoder, used by a real TRPO update, keeps every parameter bit for bit."""
    from sb3_contrib import TRPO
    from stable_baselines3.common.vec_env import DummyVecEnv

    wrapped = EncodedObservation(PegInsertionEnv(image_size=32, max_steps=8), encoder_dir)
    before = _params(wrapped.encoder)
    venv = DummyVecEnv([lambda: gym.wrappers.RescaleAction(wrapped, np.full(3, -1.0, np.float32),
                                                           np.full(3, 1.0, np.float32))])
    model = TRPO("MlpPolicy", venv, n_steps=16, batch_size=8, seed=0, device="cpu")
    policy_before = _params(model.policy)
    model.learn(16)
    assert any(not torch.equal(policy_before[k], v) for k, v in _params(model.policy).items())  # it trained
    for k, v in _params(wrapped.encoder).items():
        assert torch.equal(before[k], v), k
    venv.close()


def test_checkpoint_files_metadata_and_logs(trained, encoder_dir):
    out, result = trained["out"], trained["result"]
    for name in ("checkpoint.json", "model.safetensors", "trpo.zip", "train_state.pt", "episodes.jsonl",
                 "eval.jsonl", "training_curve.png", "README.md", "encoder/checkpoint.json",
                 "encoder/model.safetensors"):
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    assert not [p for p in out.rglob("*") if p.name.endswith(".tmp")]
    # the only hidden entries are the trainer's lock and the committed checkpoint: one generation and its pointer
    assert {p.name for p in out.iterdir() if p.name.startswith(".")} <= {".vt-lock", ".checkpoint"}
    area = sorted(p.name for p in (out / ".checkpoint").iterdir())
    assert len(area) == 2 and area[0] == "current" and area[1].startswith("gen-"), area
    meta = read_policy_metadata(out)
    enc_meta = json.loads((encoder_dir / "checkpoint.json").read_text())
    assert meta["kind"] == "policy" and meta["peg"] == "square" and meta["image_size"] == 32 and meta["seed"] == 0
    assert meta["encoder"]["weights_sha256"] == file_sha256(encoder_dir / "model.safetensors")
    assert meta["encoder"]["checkpoint_sha256"] == file_sha256(encoder_dir / "checkpoint.json")
    assert meta["encoder"]["dataset_immutable_id"] == enc_meta["dataset"]["immutable_id"]
    assert meta["encoder"]["source_path"] == str(encoder_dir.resolve())
    assert meta["code_version"]["package"]
    assert check_model_dir(out)["kind"] == "policy"  # what vt push / vt pull check
    episodes = [json.loads(x) for x in (out / "episodes.jsonl").read_text().splitlines()]
    assert len(episodes) == meta["progress"]["episodes"] == result["episodes"] >= 3
    assert all(e["steps"] == 8 and e["outcome"] in ("completed", "inserted", "touched", "failed") for e in episodes)
    evals = [json.loads(x) for x in (out / "eval.jsonl").read_text().splitlines()]
    assert evals and evals[-1]["episodes"] == len(episodes)
    for mode in ("deterministic", "stochastic"):
        s = evals[-1][mode]
        assert s["episodes"] == 1 and sum(s[k] for k in ("completed", "inserted", "touched", "failed")) == 1
    assert meta["progress"]["updates"] == len(trained["live"]["rows"]) == result["updates"]
    assert meta["progress"]["timesteps"] == 16 * result["updates"]
    assert cv2.imread(str(out / "training_curve.png")) is not None
    assert "TRPO" in (out / "README.md").read_text() and meta["encoder"]["weights_sha256"] in (out / "README.md").read_text()


def test_reloaded_policy_gives_identical_deterministic_actions(trained):
    from vtrl.policy import PolicyRunner

    live = trained["live"]["actions"]
    for _ in range(2):
        loaded = load_policy(trained["out"])
        runner = PolicyRunner(loaded.policy, loaded.features, 0.01, deterministic=True)
        actions = np.stack([runner.action(x) for x in trained["probe"]])
        np.testing.assert_array_equal(actions, live)
        np.testing.assert_array_equal(loaded.policy.predict(trained["probe"], deterministic=True)[0],
                                      trained["live"]["predict"])
    from safetensors.torch import load_file

    weights = load_file(str(trained["out"] / "model.safetensors"))
    for k, v in loaded.policy.state_dict().items():
        assert torch.equal(weights[k], v), k
    # the same through the cell: two runs of one episode give the same actions
    env = PegInsertionEnv(image_size=32, max_steps=8)
    runs = []
    for _ in range(2):
        obs, info = env.reset(seed=5)
        r = loaded.runner(env)
        r.reset(np.random.default_rng(0), info)
        acts = []
        for _ in range(3):
            a = r.act(obs, info)
            acts.append(a)
            obs, _, _, _, info = env.step(a)
        runs.append(np.stack(acts))
    np.testing.assert_array_equal(runs[0], runs[1])
    assert np.all(np.abs(runs[0]) <= 0.01 + 1e-12)
    env.close()


def test_same_seed_gives_the_same_policy(trained, encoder_dir, tmp_path):
    again = tmp_path / "again"
    train_policy(encoder_dir, again, _tiny(), progress=False)
    a, b = read_policy_metadata(trained["out"]), read_policy_metadata(again)
    assert a["files"]["model.safetensors"] == b["files"]["model.safetensors"]
    assert (again / "episodes.jsonl").read_text() == (trained["out"] / "episodes.jsonl").read_text()


def test_resume_continues_and_refuses_other_settings(encoder_dir, tmp_path):
    out = tmp_path / "policy"
    first = train_policy(encoder_dir, out, _tiny(episodes=2), progress=False)
    episodes_first = (out / "episodes.jsonl").read_text().splitlines()
    with pytest.raises(PolicyExistsError, match="--resume"):
        train_policy(encoder_dir, out, _tiny(episodes=2), progress=False)
    with pytest.raises(ValueError, match="seed"):
        train_policy(encoder_dir, out, _tiny(episodes=6, seed=1), resume=True, progress=False)
    with pytest.raises(ValueError, match="encoder"):
        train_policy(None, out, _tiny(episodes=6), resume=True, progress=False)
    loaded_weights = _params(load_policy(out).policy)
    first_meta = read_policy_metadata(out)
    assert first_meta["progress"]["sessions"] == 1 and first_meta["earlier_code_versions"] == []
    assert 0 < first_meta["progress"]["seconds"] <= first["seconds"] + 0.1
    seen = []
    resumed = train_policy(encoder_dir, out, _tiny(episodes=6), resume=True, progress=False,
                           on_update=lambda row, model: seen.append(row["update"]))
    assert seen[0] == first["updates"] + 1 and resumed["updates"] == seen[-1]
    assert resumed["episodes"] >= 6 and resumed["timesteps"] == 16 * resumed["updates"]
    assert (out / "episodes.jsonl").read_text().splitlines()[:len(episodes_first)] == episodes_first
    assert any(not torch.equal(loaded_weights[k], v) for k, v in _params(load_policy(out).policy).items())
    # the wall time and the code versions add up over the two sessions, in the record and on the card
    meta = read_policy_metadata(out)
    assert meta["progress"]["sessions"] == 2
    assert meta["earlier_code_versions"] == [first_meta["code_version"]]
    assert first_meta["progress"]["seconds"] < meta["progress"]["seconds"] \
        <= first_meta["progress"]["seconds"] + resumed["seconds"] + 0.1
    assert f"{meta['progress']['seconds']:.0f} s of training over 2 sessions (resumed)" in \
        (out / "README.md").read_text()
    # resuming a finished run with the same budget does nothing
    again = train_policy(encoder_dir, out, _tiny(episodes=6), resume=True, progress=False)
    assert again["updates"] == resumed["updates"]
    assert read_policy_metadata(out)["progress"] == meta["progress"]
    # a damaged file is detected
    (out / "trpo.zip").write_bytes(b"broken")
    with pytest.raises(RuntimeError, match="trpo.zip"):
        load_policy(out)


@pytest.fixture(scope="module")
def two_envs(encoder_dir, tmp_path_factory):
    """A tiny run with two envs in subprocesses (the default VecEnv): its folder's parent, its config, its result."""
    root = tmp_path_factory.mktemp("two-envs")
    config = _tiny(envs=2, episodes=2, eval_episodes=0)
    return root, config, train_policy(encoder_dir, root / "sub", config, progress=False)


def test_two_envs_in_subprocesses(two_envs):
    root, _, result = two_envs
    meta = read_policy_metadata(root / "sub")
    assert result["episodes"] >= 2 and meta["progress"]["timesteps"] == 16 * result["updates"]
    envs = {json.loads(x)["env"] for x in (root / "sub" / "episodes.jsonl").read_text().splitlines()}
    assert envs == {0, 1}


def _first_rollout(root, names, steps: int) -> dict[str, list]:
    """(env, return) of each run's episodes that ended within its first `steps` timesteps, by run name."""
    rows = {name: [json.loads(x) for x in (root / name / "episodes.jsonl").read_text().splitlines()]
            for name in names}
    return {name: sorted((r["env"], r["episode_return"]) for r in rs if r["timesteps"] <= steps)
            for name, rs in rows.items()}


def test_dummy_vec_env_batches_the_encoder_and_sees_what_subprocesses_see(encoder_dir, two_envs):
    """--vec-env dummy: both envs in this process, encoded as one batch. Its first rollout (same seeds, the
    same untrained policy) gives the episodes the subprocess workers give, each encoding on its own, to
    float rounding; how the envs ran is recorded only when not the default."""
    root, config, _ = two_envs
    train_policy(encoder_dir, root / "dummy", dataclasses.replace(config, vec_env="dummy"), progress=False)
    first = _first_rollout(root, ("sub", "dummy"), 16)
    assert [e for e, _ in first["dummy"]] == [e for e, _ in first["sub"]] == [0, 1]
    for (_, a), (_, b) in zip(first["dummy"], first["sub"]):
        assert a == pytest.approx(b, rel=1e-4, abs=1e-4)
    assert "vec_env" not in read_policy_metadata(root / "sub")["policy_config"]
    assert read_policy_metadata(root / "dummy")["policy_config"]["vec_env"] == "dummy"
    with pytest.raises(ValueError, match="vec_env must be one of subproc, dummy, grouped"):
        _tiny(vec_env="threads")


def test_grouped_vec_env_trains_and_sees_what_subprocesses_see(encoder_dir, tmp_path, monkeypatch):
    """--vec-env grouped with 3 envs: the first rollout's episodes (same seeds, the same untrained policy)
    are the one-process VecEnv's to float rounding (which are the subprocess workers', the test above), and
    the run records how its envs ran."""
    import vtrl.vec_grouped

    monkeypatch.setattr(vtrl.vec_grouped, "usable_cores", lambda: 2)  # 3 envs in 2 workers: a batch of 2 and 1
    config = _tiny(envs=3, episodes=3, eval_episodes=0, steps_per_update=24)
    train_policy(encoder_dir, tmp_path / "dummy", dataclasses.replace(config, vec_env="dummy"), progress=False)
    train_policy(encoder_dir, tmp_path / "grouped", dataclasses.replace(config, vec_env="grouped"), progress=False)
    first = _first_rollout(tmp_path, ("dummy", "grouped"), 24)
    assert [e for e, _ in first["grouped"]] == [e for e, _ in first["dummy"]] == [0, 1, 2]
    for (_, a), (_, b) in zip(first["grouped"], first["dummy"]):
        assert a == pytest.approx(b, rel=1e-4, abs=1e-4)
    assert read_policy_metadata(tmp_path / "grouped")["policy_config"]["vec_env"] == "grouped"


# ------------------------------------------------------------------------------------------------ CLI
def test_eval_policy_dir_counts_add_up_and_records(trained, tmp_path, capsys):
    video = tmp_path / "episode.mp4"
    assert main(["eval", "--policy", str(trained["out"]), "--episodes", "3", "--seed", "2", "--record", str(video),
                 "--json", "--quiet"]) == 0
    result = _last_json(capsys.readouterr().out)
    s = result["pegs"]["square"]
    assert sum(s[k] for k in ("completed", "inserted", "touched", "failed")) == s["episodes"] == 3
    assert result["options"]["image_size"] == 32 and result["options"]["max_steps"] == 8
    assert result["trained"]["encoder_weights_sha256"].startswith("sha256:")
    cap = cv2.VideoCapture(str(video))
    frames = 0
    while cap.read()[0]:
        frames += 1
    assert frames == result["record"]["frames"] == result["record"]["steps"] + 1 == 9
    # the same deterministic policy and seed give the same results
    assert main(["eval", "--policy", str(trained["out"]), "--episodes", "3", "--seed", "2", "--json", "--quiet"]) == 0
    assert _last_json(capsys.readouterr().out)["pegs"] == result["pegs"]


def test_eval_stochastic_draws_actions_from_each_episodes_generator(trained, capsys):
    """--stochastic: the same seed gives the same episodes; its actions are not the deterministic ones; the result
    says so; a scripted policy is refused by name."""
    from vtdata.cell.env import PegInsertionEnv
    from vtdata.seeding import episode_seeds
    from vtrl.policy import make_policy_runner

    env = PegInsertionEnv(peg="square", image_size=32, max_steps=8)
    try:
        acts = {}
        for mode, deterministic in (("mean", True), ("draw", False), ("again", False)):
            obs, info = env.reset(seed=episode_seeds(2, 0)[0])
            runner = make_policy_runner(str(trained["out"]), env, deterministic=deterministic)
            runner.reset(episode_seeds(2, 0)[1], info)
            acts[mode] = [runner.act(obs, info) for _ in range(3)]
        np.testing.assert_array_equal(acts["draw"], acts["again"])
        assert not np.allclose(acts["draw"], acts["mean"])
        assert not np.allclose(acts["draw"][0], acts["draw"][1])  # a fresh draw every step
    finally:
        env.close()
    args = ["eval", "--policy", str(trained["out"]), "--episodes", "2", "--seed", "2", "--stochastic", "--json",
            "--quiet"]
    assert main(args) == 0
    first = _last_json(capsys.readouterr().out)
    assert first["stochastic"] is True
    assert main(args) == 0
    assert _last_json(capsys.readouterr().out)["pegs"] == first["pegs"]
    assert main(args[:-3] + ["--json", "--quiet"]) == 0  # the same episodes, the mean actions: --stochastic is used
    mean = _last_json(capsys.readouterr().out)
    assert not mean.get("stochastic")
    assert mean["pegs"]["square"]["reward_percent_mean"] != first["pegs"]["square"]["reward_percent_mean"]
    assert main(["eval", "--stochastic", "--episodes", "1", "--json", "--quiet"]) == 2
    assert "--stochastic samples a trained policy's actions" in capsys.readouterr().err


@pytest.mark.parametrize("extra, message", [
    (["--peg", "round"], "trained on the 'square' peg, the cell has 'round': evaluate with --peg square"),
    (["--image-size", "64"], "trained with 32 px images, the cell renders 64 px: use --image-size 32"),
    (["--record", "x.gif"], "--record must name an .mp4 file"),
])
def test_eval_policy_bad_input_exits_2(trained, capsys, extra, message):
    assert main(["eval", "--policy", str(trained["out"]), "--episodes", "1", "--json", "--quiet", *extra]) == 2
    captured = capsys.readouterr()
    assert message in captured.err and message in _last_json(captured.out)["error"]


def test_eval_rejects_a_representation_dir(encoder_dir, capsys):
    assert main(["eval", "--policy", str(encoder_dir), "--episodes", "1", "--json", "--quiet"]) == 2
    assert "is a representation checkpoint" in capsys.readouterr().err


def test_train_policy_cli_privileged_and_bad_input(encoder_dir, tmp_path, capsys):
    out = tmp_path / "priv"
    argv = ["train-policy", "--encoder", "none", "--episodes", "2", "--max-steps", "8", "--steps-per-update", "16",
            "--batch-size", "8", "--eval-episodes", "1", "--out", str(out), "--json", "--quiet"]
    assert main(argv) == 0
    result = _last_json(capsys.readouterr().out)
    assert result["episodes"] >= 2 and result["encoder"]["kind"] == "privileged" and result["image_size"] == 32
    assert read_policy_metadata(out)["observation"]["dim"] == 25
    assert main(argv) == 2  # exists, no --resume
    assert "--resume" in capsys.readouterr().err
    assert main(["train-policy", "--encoder", str(encoder_dir), "--episodes", "1", "--image-size", "64",
                 "--out", str(tmp_path / "x"), "--json", "--quiet"]) == 2
    assert "--image-size 64 differs from the encoder's 32 px" in capsys.readouterr().err
    assert main(["train-policy", "--encoder", str(tmp_path / "nothing"), "--episodes", "1",
                 "--out", str(tmp_path / "y"), "--json", "--quiet"]) == 2
    assert "neither a representation checkpoint directory" in capsys.readouterr().err
    assert not (tmp_path / "x").exists() and not (tmp_path / "y").exists()
    # the privileged policy evaluates at its own image size and peg
    assert main(["eval", "--policy", str(out), "--episodes", "2", "--json", "--quiet"]) == 0
    s = _last_json(capsys.readouterr().out)["overall"]
    assert sum(s[k] for k in ("completed", "inserted", "touched", "failed")) == 2


def test_bench_policy_reports_both_rates_and_ratio(encoder_dir, capsys):
    assert main(["bench", "policy", "--encoder", str(encoder_dir), "--steps", "32", "--repeats", "1",
                 "--max-steps", "10", "--json", "--quiet"]) == 0
    out = capsys.readouterr().out
    result = _last_json(out)
    assert result["env_steps_per_s"] > 0 and result["trpo_steps_per_s"] > 0
    assert result["ratio"] == pytest.approx(result["trpo_steps_per_s"] / result["env_steps_per_s"])
    assert result["image_size"] == 32 and result["features_ms_per_obs"] > 0
    assert "TRPO loop / bare env" in out


def test_bench_gpu_sets_each_device_beside_the_first_and_refuses_a_missing_cuda(encoder_dir, capsys, monkeypatch):
    """The GPU script's assembly, run here with the CPU as both devices: training figures and TRPO-loop figures
    per device and the CPU's grouped layout, each ratio to the first device computed from them. Without
    CUDA, `vt bench gpu` and `--device cuda` on the other benches stop at once with a message that says so."""
    import torch

    from vtrl.bench import bench_gpu

    r = bench_gpu(str(encoder_dir), devices=("cpu", "cpu"), batch_size=2, image_size=32, steps=1, repeats=1,
                  policy_steps=16, envs=2, max_steps=10, threads=1, cpu_layout=(2, "grouped"))
    assert r["devices"] == ["cpu", "cpu"] and set(r["training"]) == {"cpu"}
    loops = r["policy_loop"]
    assert set(loops) == {"cpu 2 dummy", "cpu 2 grouped"}
    assert loops["cpu 2 dummy"]["device"] == "cpu" and loops["cpu 2 dummy"]["encoder_device"] == "cpu"
    assert loops["cpu 2 grouped"]["encoder_device"] == "cpu (each worker)"
    for k, v in loops.items():
        assert v["trpo_steps_per_s"] > 0
        assert r["policy_loop_vs_first"][k] == pytest.approx(v["trpo_steps_per_s"] /
                                                             loops["cpu 2 dummy"]["trpo_steps_per_s"])
    assert r["training_vs_first"]["cpu"] == {k: pytest.approx(1.0) for k in r["training"]["cpu"]["samples_per_s"]}
    assert r["training"]["cpu"]["device"] == "cpu" and r["host"]["gpu"] is None
    import vtrl.bench
    from pipelines.policy_cli import cmd_bench_gpu

    monkeypatch.setattr(vtrl.bench, "bench_gpu", lambda *a, **k: r)  # the printing, on this run's figures
    cmd_bench_gpu(argparse.Namespace(encoder=None, device="cpu", batch_size=2, image_size=32, steps=1, repeats=1,
                                     policy_steps=16, envs=2, max_steps=10, threads=1, quiet=True))
    out = capsys.readouterr().out
    c = r["training"]["cpu"]["samples_per_s"]["reference"]
    assert f"reference          cpu {c:8.1f}   cpu {c:8.1f}   (1.0x)" in out
    assert "cpu 2 grouped" in out and "x the first row" in out
    monkeypatch.undo()
    if torch.cuda.is_available():
        return
    for argv in (["bench", "gpu"], ["bench", "train", "--device", "cuda"],
                 ["bench", "policy", "--device", "cuda", "--steps", "8"]):
        assert main(argv + ["--quiet"]) == 2
        err = capsys.readouterr().err
        assert "CUDA is not available here" in err, argv


def test_push_and_pull_a_policy_through_the_local_store(trained, tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("VT_HOME", str(tmp_path / "home"))
    assert main(["push", str(trained["out"]), "peg-policy@v1", "--json", "--quiet"]) == 0
    pushed = _last_json(capsys.readouterr().out)
    assert pushed["kind"] == "model"
    assert main(["pull", "peg-policy@v1", "--to", str(tmp_path / "copy"), "--json", "--quiet"]) == 0
    capsys.readouterr()
    copy = tmp_path / "copy"
    assert read_policy_metadata(copy)["files"] == read_policy_metadata(trained["out"])["files"]
    assert main(["eval", "--policy", str(copy), "--episodes", "1", "--json", "--quiet"]) == 0
    assert _last_json(capsys.readouterr().out)["overall"]["episodes"] == 1


def test_push_and_pull_a_policy_through_the_hub(trained, hub, tmp_path, capsys):  # noqa: F811 (loopback Hub)
    assert main(["push", str(trained["out"]), "hf:me/peg-policy@v1", "--json", "--quiet"]) == 0
    capsys.readouterr()
    assert main(["pull", "hf:me/peg-policy@v1", "--kind", "model", "--to", str(tmp_path / "hub-copy"), "--json",
                 "--quiet"]) == 0
    capsys.readouterr()
    copy = tmp_path / "hub-copy"
    assert (copy / "encoder" / "model.safetensors").is_file()
    assert (copy / "README.md").read_text() == (trained["out"] / "README.md").read_text()
    loaded = load_policy(copy)
    np.testing.assert_array_equal(
        loaded.policy.predict(trained["probe"], deterministic=True)[0], trained["live"]["predict"])


def test_the_policy_sees_z_standardized_by_the_stored_random_action_statistics(trained, encoder_dir, tmp_path):
    from vtrl.encoded_env import NORMALIZATION_FILE, EncoderFeatures
    from vtrl.policy import load_policy, z_statistics

    out = trained["out"]
    stored = json.loads((out / "encoder" / NORMALIZATION_FILE).read_text())
    assert stored["steps"] == _tiny().z_norm_steps and len(stored["mean"]) == 16
    meta = json.loads((out / "checkpoint.json").read_text())
    assert f"encoder/{NORMALIZATION_FILE}" in meta["files"]  # checked on load like the weights
    # the statistics are those of the documented random-action rollout, recomputed here
    raw = EncoderFeatures(encoder_dir)
    env = PegInsertionEnv(image_size=32, max_steps=8)
    again = z_statistics(raw, env, stored["steps"], 0)
    np.testing.assert_allclose(again["mean"], stored["mean"], rtol=1e-6)
    np.testing.assert_allclose(again["std"], stored["std"], rtol=1e-6)
    # the loaded policy's features apply them: (z - mean) / std, clipped at 10
    loaded = load_policy(out)
    obs, _ = env.reset(seed=11)
    z = raw(obs)
    expected = np.clip((z - np.array(stored["mean"], np.float32)) / np.array(stored["std"], np.float32), -10, 10)
    np.testing.assert_allclose(loaded.features(obs), expected, rtol=1e-5, atol=1e-6)
    assert not np.allclose(loaded.features(obs), z)
    env.close()
    # z_norm_steps=0: the raw z, no file
    plain = train_policy(encoder_dir, tmp_path / "plain", _tiny(episodes=1, z_norm_steps=0), progress=False)
    assert not (Path(plain["out_dir"]) / "encoder" / NORMALIZATION_FILE).exists()
    np.testing.assert_allclose(load_policy(plain["out_dir"]).features(obs), z, rtol=1e-6)


def test_the_end_to_end_baseline_trains_its_encoder_and_reloads_exactly(tmp_path, monkeypatch):
    import vtrl.end_to_end as e2e
    from vtrl.end_to_end import RawFeatures
    from vtrl.policy import PolicyRunner

    out = tmp_path / "e2e"
    config = _tiny(episodes=1, max_steps=8, steps_per_update=16, batch_size=8, eval_episodes=0)
    live = {}

    def on_update(row, model):
        live["extractor"] = {k: v.detach().clone() for k, v in model.policy.features_extractor.state_dict().items()}

    torch.manual_seed(0)
    first = {}

    class Spy(e2e.EndToEndTRPO):
        def _setup_model(self):
            super()._setup_model()
            first.update({k: v.detach().clone() for k, v in self.policy.features_extractor.state_dict().items()})

    monkeypatch.setattr(e2e, "EndToEndTRPO", Spy)  # train_policy imports the class when it runs
    result = train_policy("end-to-end", out, config, progress=False, on_update=on_update)
    monkeypatch.undo()
    assert result["encoder"]["kind"] == "end-to-end" and result["updates"] >= 1
    # the encoder is the policy's: TRPO changed the CNN's weights (a frozen encoder's never move)
    conv = next(k for k in first if k.startswith("encoders.rgb") and k.endswith("weight"))
    assert not torch.equal(first[conv], live["extractor"][conv])
    meta = read_policy_metadata(out)
    assert meta["encoder"]["kind"] == "end-to-end" and "encoder/model.safetensors" not in meta["files"]
    loaded = load_policy(out)
    assert isinstance(loaded.features, RawFeatures)
    assert set(loaded.policy.observation_space.spaces) == {"rgb", "depth", "ft", "proprio"}
    for k, v in loaded.policy.features_extractor.state_dict().items():
        torch.testing.assert_close(v, live["extractor"][k], rtol=0, atol=0)
    env = PegInsertionEnv(image_size=32, max_steps=8)
    obs, info = env.reset(seed=4)
    runner = PolicyRunner(loaded.policy, loaded.features, env.config.max_displacement)
    a1 = runner.act(obs, info)
    a2 = load_policy(out).runner(env).act(obs, info)
    np.testing.assert_array_equal(a1, a2)
    assert "end-to-end baseline" in (out / "README.md").read_text()
    env.close()


def test_a_privileged_state_without_the_hole_is_a_smaller_state_end_to_end(tmp_path):
    from vtrl.encoded_env import PrivilegedFeatures

    with pytest.raises(ValueError, match="unknown part 'hole'"):
        PolicyConfig(privileged_without=("hole",))
    full = PrivilegedFeatures()
    blind = PrivilegedFeatures(("peg_in_hole",))
    env = PegInsertionEnv(image_size=32, max_steps=8)
    obs, info = env.reset(seed=2)
    np.testing.assert_array_equal(blind(obs, info), full(obs, info)[3:])  # peg_in_hole is the first part
    env.close()
    out = tmp_path / "blind"
    train_policy(None, out, _tiny(episodes=1, eval_episodes=0, privileged_without=("peg_in_hole",)), progress=False)
    meta = read_policy_metadata(out)
    assert meta["encoder"]["without"] == ["peg_in_hole"] and meta["observation"]["dim"] == 22
    loaded = load_policy(out)
    assert loaded.features.dim == 22 and loaded.config.privileged_without == ("peg_in_hole",)
    with pytest.raises(ValueError, match="applies to --encoder none"):
        train_policy("end-to-end", tmp_path / "x", _tiny(privileged_without=("peg_in_hole",)), progress=False)


def test_with_proprio_puts_the_raw_proprioception_beside_z(encoder_dir, tmp_path):
    """--with-proprio: the policy's features are z followed by the cell's 13 proprio values, standardized
    together with the stored statistics; the loaded policy rebuilds the same features."""
    from vtdata.cell.env import PegInsertionEnv
    from vtrl.encoded_env import EncoderFeatures

    result = train_policy(encoder_dir, tmp_path / "p", _tiny(episodes=1, with_proprio=True, eval_episodes=0),
                          progress=False)
    meta = read_policy_metadata(tmp_path / "p")
    assert meta["policy_config"]["with_proprio"] is True and result["updates"] >= 1
    loaded = load_policy(tmp_path / "p")
    plain = EncoderFeatures(encoder_dir)
    assert loaded.features.dim == plain.dim + 13 == loaded.policy.observation_space.shape[0]
    env = PegInsertionEnv(peg="square", image_size=32, max_steps=8)
    try:
        obs, _ = env.reset(seed=5)
        x = loaded.features(obs)
        mean, std = loaded.features.normalization
        raw = np.r_[plain(obs), obs["proprio"]]
        np.testing.assert_allclose(x, np.clip((raw - mean) / std, -10, 10), rtol=1e-5, atol=1e-5)
    finally:
        env.close()
    with pytest.raises(ValueError, match="with_proprio"):
        train_policy(None, tmp_path / "q", _tiny(with_proprio=True), progress=False)


@pytest.fixture(scope="module")
def hole_encoder_dir(encoder_dir):
    """An encoder with vt's hindsight hole head, trained on encoder_dir's dataset."""
    from vtmodels.model import ModelConfig
    from vtmodels.train import TrainConfig, train

    enc = encoder_dir.parent / "enc-hole"
    train(encoder_dir.parent / "ds", enc, TrainConfig(model=ModelConfig(z_dim=16, image_size=32, hole_weight=1.0),
                                                       epochs=1, batch_size=8), progress=False)
    return enc


def test_with_hole_estimate_ends_the_features_with_the_encoders_own_hole_head(encoder_dir, hole_encoder_dir,
                                                                              tmp_path):
    """--with-hole-estimate: the features are z followed by the frozen hole head's output on that z (3 numbers),
    standardized together; the loaded policy rebuilds them; an encoder without a hole head is refused by name."""
    import torch

    from vtdata.cell.env import PegInsertionEnv
    from vtmodels.train import FrozenEncoder
    from vtrl.encoded_env import EncoderFeatures, EncoderMismatchError

    with pytest.raises(EncoderMismatchError, match="no hole head.*--hole-weight"):
        EncoderFeatures(encoder_dir, hole_estimate=True)
    enc = hole_encoder_dir
    result = train_policy(enc, tmp_path / "p", _tiny(episodes=1, with_hole_estimate=True, eval_episodes=0),
                          progress=False)
    meta = read_policy_metadata(tmp_path / "p")
    assert meta["policy_config"]["with_hole_estimate"] is True and result["updates"] >= 1
    loaded = load_policy(tmp_path / "p")
    assert loaded.features.dim == 16 + 3 == loaded.policy.observation_space.shape[0]
    frozen = FrozenEncoder(enc)
    env = PegInsertionEnv(peg="square", image_size=32, max_steps=8)
    try:
        obs, _ = env.reset(seed=5)
        x = loaded.features(obs)
        z = EncoderFeatures(enc)(obs)  # raw z: the training folder has no z normalization
        with torch.no_grad():
            hole = frozen.model.hole_head(torch.as_tensor(z)[None])[0]
        raw = np.r_[z, hole.numpy()]
        mean, std = loaded.features.normalization
        np.testing.assert_allclose(x, np.clip((raw - mean) / std, -10, 10), rtol=1e-4, atol=1e-4)
        assert not np.allclose(hole.numpy(), 0)  # a real head's output, not padding
    finally:
        env.close()
    with pytest.raises(ValueError, match="with_hole_estimate"):
        train_policy(None, tmp_path / "q", _tiny(with_hole_estimate=True), progress=False)


def _trains_and_rebuilds_its_features(encoder_dir, out, config, obs, bare, dim):
    """A policy trained with `config` on `encoder_dir`: the loaded policy, and the features a subprocess or
    grouped worker builds from the picklable spec, have `dim` inputs; the loaded policy's features are `bare`'s
    (the same parts, unnormalized) standardized with the policy's stored normalization."""
    from vtrl.encoded_env import FeatureSpec, make_features

    train_policy(encoder_dir, out, config, progress=False)
    loaded = load_policy(out)
    assert loaded.features.dim == dim == loaded.policy.observation_space.shape[0]
    assert make_features(FeatureSpec(str(encoder_dir), **config.feature_options())).dim == dim
    mean, std = loaded.features.normalization
    np.testing.assert_allclose(loaded.features(obs), np.clip((bare(obs) - mean) / std, -10, 10), rtol=1e-5, atol=1e-5)


def test_without_z_keeps_only_what_goes_beside_z(hole_encoder_dir, tmp_path):
    """--without-z: the features are the proprioception and the hole estimate alone, the same numbers as the
    last 16 of the features with z; the loaded policy rebuilds them; leaving z out with nothing beside it, or
    without an encoder, is refused by name; off, the policy's config (its fingerprint) is as before."""
    from vtdata.cell.env import PegInsertionEnv
    from vtrl.encoded_env import EncoderFeatures

    with pytest.raises(ValueError, match="--with-proprio.*--with-hole-estimate"):
        EncoderFeatures(hole_encoder_dir, z=False)
    with pytest.raises(ValueError, match="without_z"):
        _tiny(without_z=True)
    with pytest.raises(ValueError, match="without_z.*frozen encoder"):
        train_policy(None, tmp_path / "q", _tiny(without_z=True, with_proprio=True), progress=False)
    assert "without_z" not in _tiny().to_dict()
    options = dict(proprio=True, hole_estimate=True)
    full, bare = EncoderFeatures(hole_encoder_dir, **options), EncoderFeatures(hole_encoder_dir, z=False, **options)
    assert (full.dim, bare.dim) == (16 + 13 + 3, 13 + 3) and bare.describe()["z"] is False
    env = PegInsertionEnv(peg="square", image_size=32, max_steps=8)
    try:
        obs, _ = env.reset(seed=5)
        np.testing.assert_array_equal(bare(obs), full(obs)[16:])
        config = _tiny(episodes=1, with_proprio=True, with_hole_estimate=True, without_z=True, eval_episodes=0)
        assert config.to_dict()["without_z"] is True
        _trains_and_rebuilds_its_features(hole_encoder_dir, tmp_path / "p", config, obs, bare, 16)
    finally:
        env.close()


def _an_encoder_option_checked(option: str, tmp_path) -> None:
    """A true/false option of the policy's encoder features: absent from the config (its fingerprint) when off,
    a non-bool refused by name, and refused by name for the privileged state."""
    assert option not in _tiny().to_dict()
    with pytest.raises(ValueError, match=f"{option} must be true or false"):
        _tiny(**{option: 1})
    with pytest.raises(ValueError, match=f"{option}.*frozen encoder"):
        train_policy(None, tmp_path / "q", _tiny(**{option: True}), progress=False)


def test_with_ft_puts_the_ft_windows_mean_between_the_proprioception_and_the_hole_estimate(hole_encoder_dir, tmp_path):
    """--with-ft: the features hold the F/T window's mean (6) after z and the proprioception and before the hole
    estimate, by hand from the observation's window; a policy with it (and without z) trains, and the loaded
    policy rebuilds the same 22 features; the privileged state refuses it by name; off, the config is as before."""
    from vtdata.cell.env import PegInsertionEnv
    from vtrl.encoded_env import EncoderFeatures

    _an_encoder_option_checked("with_ft", tmp_path)
    plain = EncoderFeatures(hole_encoder_dir, proprio=True, hole_estimate=True)
    with_ft = EncoderFeatures(hole_encoder_dir, proprio=True, hole_estimate=True, ft=True)
    only_ft = EncoderFeatures(hole_encoder_dir, z=False, ft=True)
    assert (plain.dim, with_ft.dim, only_ft.dim) == (16 + 13 + 3, 16 + 13 + 6 + 3, 6)
    assert with_ft.describe()["ft_mean"] is True and "ft_mean" not in plain.describe()
    env = PegInsertionEnv(peg="square", image_size=32, max_steps=8)
    try:
        obs, _ = env.reset(seed=5)
        for _ in range(3):
            obs, *_ = env.step(np.array([0.0, 0.0, -0.01]))
        window = np.asarray(obs["ft"], np.float64)
        by_hand = window.sum(axis=0) / window.shape[0]
        assert window.shape == (32, 6) and np.abs(by_hand).max() > 0.01  # the peg's weight at least
        a, b = plain(obs), with_ft(obs)
        np.testing.assert_array_equal(b[:29], a[:29])  # z and the proprioception
        np.testing.assert_allclose(b[29:35], by_hand, rtol=1e-5, atol=1e-6)
        np.testing.assert_array_equal(b[35:], a[29:])  # the hole estimate, last
        np.testing.assert_allclose(only_ft(obs), by_hand, rtol=1e-5, atol=1e-6)
        config = _tiny(episodes=1, with_proprio=True, with_hole_estimate=True, with_ft=True, without_z=True,
                       eval_episodes=0)
        assert config.to_dict()["with_ft"] is True
        bare = EncoderFeatures(hole_encoder_dir, z=False, proprio=True, hole_estimate=True, ft=True)
        _trains_and_rebuilds_its_features(hole_encoder_dir, tmp_path / "p", config, obs, bare, 22)
    finally:
        env.close()


def test_principal_components_recover_known_directions():
    """Seven dimensions, each shifted and scaled differently: four copies of one signal s1, a second signal s2 and
    its negative, and an independent one, plus a little noise. Standardized, s1 spreads along (1,1,1,1,0,0,0)/2
    with variance 4 and s2 along (0,0,0,0,1,-1,0)/sqrt(2) with variance 2, of 7 in all: the two components are
    those directions (s1's first, signed so its largest entry is positive), carry 4/7 and 2/7 of the variance,
    and project a row onto 2 s1 and +-sqrt(2) s2; k out of range is refused."""
    from vtrl.encoded_env import principal_components

    rng = np.random.default_rng(0)
    n = 4000
    s1, s2, e = rng.normal(size=(3, n, 1))
    x = np.concatenate([s1, s1, s1, s1, s2, -s2, e], axis=1) + rng.normal(0, 0.01, (n, 7))
    z = np.arange(7) - 3.0 + x * np.array([2.0, 0.5, 1.0, 3.0, 0.2, 5.0, 1.5])
    pc = principal_components(z, 2)
    assert pc["vectors"].shape == (2, 7) and pc["mean"].shape == pc["std"].shape == (7,)
    a = np.array([1, 1, 1, 1, 0, 0, 0]) / 2.0
    b = np.array([0, 0, 0, 0, 1, -1, 0]) / np.sqrt(2.0)
    assert pc["vectors"][0] @ a > 0.999  # positive: its largest entry is
    assert abs(pc["vectors"][1] @ b) > 0.999
    assert pc["vectors"][1][np.abs(pc["vectors"][1]).argmax()] > 0
    np.testing.assert_allclose(pc["explained"], [4 / 7, 2 / 7], atol=0.01)
    projected = ((z[:5] - pc["mean"]) / pc["std"]) @ pc["vectors"].T
    np.testing.assert_allclose(projected[:, 0], 2 * s1[:5, 0], atol=0.1)
    np.testing.assert_allclose(np.abs(projected[:, 1]), np.sqrt(2) * np.abs(s2[:5, 0]), atol=0.1)
    for k in (0, 8, True, 1.5):
        with pytest.raises(ValueError, match="k must be a whole number"):
            principal_components(z, k)


def test_z_components_give_the_policy_zs_leading_principal_components(hole_encoder_dir, tmp_path):
    """--z-components K: the policy's features are z's K leading principal components (fitted on the random-action
    frames that standardize the features, stored with that standardization) followed by the other parts; a
    policy with it trains and the loaded policy, and a worker's spec, rebuild the same K + 16 features by hand
    from the stored projection; options that do not fit are refused by name; off, the config is as before."""
    import json

    from vtdata.cell.env import PegInsertionEnv
    from vtrl.encoded_env import NORMALIZATION_FILE, EncoderFeatures, EncoderMismatchError, FeatureSpec, make_features
    from vtrl.policy import ENCODER_DIR

    assert "z_components" not in _tiny().to_dict()
    with pytest.raises(ValueError, match="z_components must be a whole number"):
        _tiny(z_components=-1)
    with pytest.raises(ValueError, match="z_components.*without_z"):
        _tiny(z_components=4, without_z=True, with_proprio=True)
    with pytest.raises(ValueError, match="z_norm_steps"):
        _tiny(z_components=4, z_norm_steps=0)
    with pytest.raises(ValueError, match="z_components.*frozen encoder"):
        train_policy(None, tmp_path / "q", _tiny(z_components=4), progress=False)
    with pytest.raises(EncoderMismatchError, match="z_components.*17.*z_dim 16"):
        EncoderFeatures(hole_encoder_dir, z_components=17)
    features = EncoderFeatures(hole_encoder_dir, proprio=True, hole_estimate=True, z_components=4)
    assert features.dim == 4 + 13 + 3 and features.describe()["z_components"] == 4
    env = PegInsertionEnv(peg="square", image_size=32, max_steps=8)
    try:
        obs, _ = env.reset(seed=5)
        with pytest.raises(ValueError, match="need their projection"):
            features(obs)
        config = _tiny(episodes=1, with_proprio=True, with_hole_estimate=True, z_components=4, eval_episodes=0)
        assert config.to_dict()["z_components"] == 4
        out = tmp_path / "p"
        train_policy(hole_encoder_dir, out, config, progress=False)
        stored = json.loads((out / ENCODER_DIR / NORMALIZATION_FILE).read_text())
        proj = {k: np.asarray(v, np.float64) for k, v in stored["projection"].items()}
        assert proj["vectors"].shape == (4, 16) and len(stored["mean"]) == 20
        np.testing.assert_allclose(proj["vectors"] @ proj["vectors"].T, np.eye(4), atol=1e-5)
        assert np.all(np.diff(proj["explained"]) <= 1e-7) and 0 < proj["explained"].sum() <= 1
        full = EncoderFeatures(hole_encoder_dir, proprio=True, hole_estimate=True)(obs).astype(np.float64)
        by_hand = np.concatenate([((full[:16] - proj["mean"]) / proj["std"]) @ proj["vectors"].T, full[16:]])
        by_hand = np.clip((by_hand - np.asarray(stored["mean"])) / np.asarray(stored["std"]), -10, 10)
        loaded = load_policy(out)
        assert loaded.features.dim == 20 == loaded.policy.observation_space.shape[0]
        np.testing.assert_allclose(loaded.features(obs), by_hand, rtol=1e-4, atol=1e-4)
        worker = make_features(FeatureSpec(str(out / ENCODER_DIR), **config.feature_options()))
        np.testing.assert_array_equal(worker(obs), loaded.features(obs))
        with pytest.raises(ValueError, match="z_components=4"):  # the projected copy without the option
            EncoderFeatures(out / ENCODER_DIR, proprio=True, hole_estimate=True)
    finally:
        env.close()


def test_a_world_frame_encoder_gives_the_policy_its_offset_from_the_tip(encoder_dir, tmp_path):
    """An encoder trained with hole_frame "world": the policy's hole estimate (and the probe's) is the head's world
    position minus the observed tip, by hand from the frozen head."""
    import torch

    from vtdata.cell.env import PegInsertionEnv
    from vtmodels.losses import TOUCH_SCALE_M
    from vtmodels.model import HOLE_WORLD_ORIGIN, ModelConfig
    from vtmodels.train import FrozenEncoder, TrainConfig, train
    from vtrl.encoded_env import EncoderFeatures

    enc = tmp_path / "enc-world"
    train(encoder_dir.parent / "ds", enc, TrainConfig(model=ModelConfig(z_dim=16, image_size=32, hole_weight=1.0,
                                                                        hole_frame="world"), epochs=1, batch_size=8),
          progress=False)
    frozen = FrozenEncoder(enc)
    assert frozen.model.config.hole_frame == "world"
    features = EncoderFeatures(enc, hole_estimate=True)
    env = PegInsertionEnv(peg="square", image_size=32, max_steps=8)
    try:
        obs, _ = env.reset(seed=5)
        x = features(obs)
        with torch.no_grad():
            head = frozen.model.hole_head(torch.as_tensor(x[:16])[None])[0].numpy()
        tip = obs["proprio"][:3].astype(np.float64)
        want = head - (tip - np.asarray(HOLE_WORLD_ORIGIN)) / TOUCH_SCALE_M
        np.testing.assert_allclose(x[16:], want, rtol=1e-5, atol=1e-5)
        assert np.abs(x[16:] - head).max() > 0.1  # the tip is subtracted
    finally:
        env.close()


def test_hole_memory_averages_the_world_estimate_over_frames_without_contact():
    """HoleMemory against a hand-computed episode: tip + offset averaged over the free frames so far, minus
    the current tip; the frame's own offset before any free frame; start() forgets; a terminal frame is
    scored on the ended episode's memory and leaves it alone; slots are independent."""
    from vtrl.encoded_env import HoleMemory

    m = HoleMemory()
    m.start(0)
    # frame 0 in contact, nothing remembered yet: its own offset
    np.testing.assert_allclose(m.update(0, [0.5, 0.0, 0.2], [0.01, 0.02, -0.1], free=False), [0.01, 0.02, -0.1])
    # frame 1 free: the hole at tip + offset = (0.52, 0.01, 0.1); relative to this tip: the offset itself
    np.testing.assert_allclose(m.update(0, [0.5, 0.0, 0.2], [0.02, 0.01, -0.1], free=True), [0.02, 0.01, -0.1])
    # frame 2 free, estimate (0.6 + 0.0, 0.0 + 0.03, 0.1): the mean (0.56, 0.02, 0.1) minus the tip (0.6, 0, 0.2)
    np.testing.assert_allclose(m.update(0, [0.6, 0.0, 0.2], [0.0, 0.03, -0.1], free=True), [-0.04, 0.02, -0.1],
                               atol=1e-12)
    # frame 3 in contact with a wild estimate: ignored; the mean (0.56, 0.02, 0.1) minus the tip (0.55, 0.02, 0.12)
    np.testing.assert_allclose(m.update(0, [0.55, 0.02, 0.12], [0.3, -0.3, 0.0], free=False), [0.01, 0.0, -0.02],
                               atol=1e-12)
    # another slot knows nothing of slot 0
    np.testing.assert_allclose(m.update(1, [0.0, 0.0, 0.0], [0.1, 0.1, 0.1], free=False), [0.1, 0.1, 0.1])
    m.start(0)  # slot 0's next episode; its last frame arrives after (a VecEnv's terminal observation)
    np.testing.assert_allclose(m.update(0, [0.56, 0.02, 0.2], [0.0, 0.0, 0.0], free=False, ended=True),
                               [0.0, 0.0, -0.1], atol=1e-12)
    np.testing.assert_allclose(m.update(0, [0.56, 0.02, 0.2], [0.0, 0.0, 0.0], free=False, ended=True),
                               [0.0, 0.0, -0.1], atol=1e-12)  # unchanged by the terminal frame
    np.testing.assert_allclose(m.update(0, [0.4, 0.0, 0.2], [0.05, 0.0, 0.0], free=False), [0.05, 0.0, 0.0])


def test_remembered_offsets_and_the_ft_contact_they_use():
    """The probe's remembered estimate is HoleMemory over each episode in turn; the contact that gates it is
    the labels' F/T detector on the frame's window (2 N to switch on)."""
    from vtrl.encoded_env import ft_contact
    from vtrl.probe import remembered_offsets

    window = np.zeros((32, 6))
    assert ft_contact(window) is False
    window[20:, 2] = 5.0  # 5 N for the last 12 ms
    assert ft_contact(window) is True
    window[:, 2] = 1.5  # below the 2 N threshold throughout
    assert ft_contact(window) is False
    offset = np.array([[0.01, 0.0, 0.0], [0.03, 0.0, 0.0], [0.2, 0.2, 0.0], [0.0, 0.01, 0.0]])
    tip = np.zeros((4, 3))
    out = remembered_offsets(offset, tip, np.array([0, 0, 0, 1]), np.array([False, False, True, True]))
    np.testing.assert_allclose(out, [[0.01, 0, 0], [0.02, 0, 0], [0.02, 0, 0], [0.0, 0.01, 0]], atol=1e-12)


def test_ft_contacts_is_the_labels_detector_on_each_window_alone():
    """The batched gate equals contact_from_ft on one-window episodes (forces around the 2 N threshold, spikes
    the 4-sample filter smooths away), and differs from the labels' stream detector exactly where its
    hysteresis carries a contact across windows (a press held at 1.5 N after a 5 N one)."""
    from vtdata.labels.contact import contact_from_ft
    from vtrl.encoded_env import ft_contacts

    rng = np.random.default_rng(0)
    windows = np.zeros((64, 32, 6))
    windows[:, :, :3] = rng.uniform(-1.6, 1.6, (64, 32, 3))
    windows[::3, 10, 2] = 12.0  # one 12 N sample: smoothed to 3 N plus the rest
    windows[1::3, 10, 2] = 6.0  # smoothed to about 1.5 N plus the rest
    want = np.array([contact_from_ft(w[None])[0] for w in windows])
    assert 10 < want.sum() < 54  # both outcomes occur
    np.testing.assert_array_equal(ft_contacts(windows), want)
    held = np.zeros((2, 32, 6))
    held[0, :, 2], held[1, :, 2] = 5.0, 1.5
    assert contact_from_ft(held).tolist() == [True, True]  # the episode's stream: still on at 1.5 N
    assert ft_contacts(held).tolist() == [True, False]  # each window alone: 1.5 N never switches on
    with pytest.raises(ValueError, match=r"\(N, S, 6\)"):
        ft_contacts(np.zeros((32, 6)))


def test_hole_memory_features_follow_each_env_through_resets(hole_encoder_dir, tmp_path):
    """--hole-memory end to end: the features' last 3 numbers are the remembered estimate (recomputed here from
    the per-frame hole head, the tip and the F/T window), per env across an episode's end in the batched
    VecEnv; a policy trains with it and loads with it; without --with-hole-estimate it is refused by name."""
    from vtdata.cell.env import PegInsertionEnv
    from vtrl.encoded_env import EncoderFeatures, HoleMemory, ft_contact
    from vtrl.vec_encoded import EncodedDummyVecEnv
    from vtmodels.losses import TOUCH_SCALE_M

    with pytest.raises(ValueError, match="hole_memory.*with_hole_estimate"):
        EncoderFeatures(hole_encoder_dir, hole_memory=True)
    with pytest.raises(ValueError, match="hole_memory.*with-hole-estimate"):
        _tiny(hole_memory=True)
    plain = EncoderFeatures(hole_encoder_dir, hole_estimate=True)
    kept = EncoderFeatures(hole_encoder_dir, hole_estimate=True, hole_memory=True)

    def expected(frames):  # frames of one env, in order, the first of each episode flagged
        memory, out = HoleMemory(), []
        for obs, start in frames:
            if start:
                memory.start(0)
            offset = plain(obs)[-3:].astype(np.float64) * TOUCH_SCALE_M
            free = not ft_contact(obs["ft"])
            out.append(memory.update(0, obs["proprio"][:3], offset, free) / TOUCH_SCALE_M)
        return np.asarray(out)

    steps = 12  # episodes of 5 steps: two resets inside each env
    rng = np.random.default_rng(0)
    actions = rng.uniform(-0.01, 0.01, (steps, 2, 3)).astype(np.float32)
    fns = [lambda: PegInsertionEnv(peg="square", image_size=32, max_steps=5) for _ in range(2)]
    venv = EncodedDummyVecEnv(fns, kept)
    seen, terminal = [], {}
    try:
        venv.seed(3)
        z = venv.reset()
        for t in range(steps):
            seen.append(z[:, -3:].copy())
            z, _r, dones, infos = venv.step(actions[t])
            for i, info in enumerate(infos):
                if "terminal_observation" in info:
                    terminal[(t, i)] = info["terminal_observation"][-3:]
    finally:
        venv.close()
    seen = np.asarray(seen)  # (steps, 2, 3), normalized only if the features are: here raw (no statistics)
    for i in range(2):  # the same env, the same seeds and actions, one frame at a time
        env = PegInsertionEnv(peg="square", image_size=32, max_steps=5)
        frames, ends = [], {}
        try:
            obs, _ = env.reset(seed=3 + i)
            start = True
            for t in range(steps):
                frames.append((obs, start))
                obs, _r, term, trunc, _ = env.step(actions[t, i])
                start = term or trunc
                if start:
                    ends[t] = len(frames)
                    frames.append((obs, False))  # the terminal frame, scored on its own episode
                    obs, _ = env.reset()
        finally:
            env.close()
        want = expected(frames)
        live = [k for k in range(len(frames)) if k not in ends.values()]
        np.testing.assert_allclose(seen[:, i], want[live], rtol=1e-4, atol=1e-4)
        assert set(t for t, j in terminal if j == i) == set(ends)
        for t, k in ends.items():
            np.testing.assert_allclose(terminal[(t, i)], want[k], rtol=1e-4, atol=1e-4)
    assert not np.allclose(seen[1:, 0], seen[:-1, 0])  # the estimate moves with the tip
    # by hand, in a fresh slot: a free frame a, then a pressed frame b (5 N) whose own estimate is ignored
    env = PegInsertionEnv(peg="square", image_size=32, max_steps=5)
    try:
        a, _ = env.reset(seed=11)
        b, *_ = env.step(np.array([0.01, -0.01, 0.0], np.float32))
    finally:
        env.close()
    b = {**b, "ft": np.zeros_like(b["ft"])}
    b["ft"][20:, 2] = 5.0
    a = {**a, "ft": np.zeros_like(a["ft"])}
    off_a = plain.batch([a])[0, -3:].astype(np.float64)
    got = kept.batch([a, b], [5, 5], [True, False])[:, -3:]
    tip_a, tip_b = a["proprio"][:3].astype(np.float64), b["proprio"][:3].astype(np.float64)
    np.testing.assert_allclose(got[0], off_a, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(got[1], (tip_a + off_a * TOUCH_SCALE_M - tip_b) / TOUCH_SCALE_M, rtol=1e-5, atol=1e-5)
    assert np.abs(tip_a - tip_b).max() > 5e-3  # the tip moved: the memory keeps the world point, not the offset
    with pytest.raises(ValueError, match="one memory per env.*batch"):
        kept(a)
    result = train_policy(hole_encoder_dir, tmp_path / "p",
                          _tiny(episodes=2, envs=2, vec_env="dummy", with_hole_estimate=True, hole_memory=True,
                                eval_episodes=1, eval_every=1), progress=False)
    meta = read_policy_metadata(tmp_path / "p")
    assert meta["policy_config"]["hole_memory"] is True and result["updates"] >= 1
    assert load_policy(tmp_path / "p").features.hole_memory is True


def test_contact_counter_counts_frames_in_a_row_in_contact_per_slot():
    """By hand: contact, contact, free, contact gives 1, 2, 0, 1; a start begins at 0; a terminal frame
    (ended) is scored on its slot's previous episode and changes nothing; slots do not share counts."""
    from vtrl.encoded_env import ContactCounter

    c = ContactCounter()
    c.start(0)
    assert [c.update(0, f) for f in (True, True, False, True)] == [1, 2, 0, 1]
    assert [c.update(3, f) for f in (True, True, True)] == [1, 2, 3]  # another slot, never started
    c.start(0)  # slot 0's next episode; its last frame arrives after (a VecEnv's terminal observation)
    assert c.update(0, True, ended=True) == 2 and c.update(0, True, ended=True) == 2  # 1 + 1, nothing kept
    assert c.update(0, True) == 1 and c.update(3, False) == 0 and c.update(3, True) == 1


def _free_and_pressed() -> tuple[dict, dict]:
    """One cell observation twice: with an F/T window of zeros (free) and with 5 N down the whole window
    (in contact, by the labels' 2 N threshold)."""
    env = PegInsertionEnv(peg="square", image_size=32, max_steps=8)
    try:
        obs, _ = env.reset(seed=5)
    finally:
        env.close()
    free = {**obs, "ft": np.zeros_like(obs["ft"])}
    pressed = {**obs, "ft": np.zeros_like(obs["ft"])}
    pressed["ft"][:, 2] = 5.0
    return free, pressed


def test_contact_steps_give_the_policy_how_long_it_has_pressed(hole_encoder_dir, tmp_path):
    """--contact-steps: the features end with one number, the frames in a row in contact (the F/T window over
    2 N), in seconds (20 steps a unit), per slot and reset by an episode's start: pressing on one spot, a
    deterministic policy's input changes each step. Its normalization is fixed (mean 0, spread 1) whatever
    the random-action frames say; a trained policy stores that, loads with the option and rebuilds the
    features from its picklable spec; the privileged state refuses it by name; off, the config is as before."""
    from vtrl.encoded_env import CONTACT_STEPS_SCALE, EncoderFeatures, FeatureSpec, make_features

    assert CONTACT_STEPS_SCALE == 20
    _an_encoder_option_checked("contact_steps", tmp_path)
    plain = EncoderFeatures(hole_encoder_dir, proprio=True, ft=True)
    counted = EncoderFeatures(hole_encoder_dir, proprio=True, ft=True, contact_steps=True)
    assert (plain.dim, counted.dim) == (16 + 13 + 6, 16 + 13 + 6 + 1)
    assert counted.describe()["contact_steps"] is True and "contact_steps" not in plain.describe()
    assert counted.fixed_scale().tolist() == [False] * 35 + [True]
    free, pressed = _free_and_pressed()
    frames = [free, pressed, pressed, pressed, free, pressed]
    got = counted.batch(frames, [4] * 6, [True] + [False] * 5)
    np.testing.assert_allclose(got[:, -1] * 20, [0, 1, 2, 3, 0, 1])
    np.testing.assert_array_equal(got[:, :-1], plain.batch(frames))  # the other parts as they were
    assert not np.array_equal(got[1], got[3])  # the same observation, pressed: another input each step
    again = counted.batch([pressed, pressed], [4, 9], [True, False])  # slot 4 starts over; slot 9 is new
    np.testing.assert_allclose(again[:, -1] * 20, [1, 1])
    with pytest.raises(ValueError, match="one memory per env.*batch"):
        counted(pressed)
    config = _tiny(episodes=2, envs=2, vec_env="dummy", with_proprio=True, with_ft=True, contact_steps=True,
                   eval_episodes=1, eval_every=1)
    assert config.to_dict()["contact_steps"] is True and config.feature_options()["contact_steps"] is True
    result = train_policy(hole_encoder_dir, tmp_path / "p", config, progress=False)
    assert result["updates"] >= 1 and read_policy_metadata(tmp_path / "p")["policy_config"]["contact_steps"] is True
    loaded = load_policy(tmp_path / "p")
    assert loaded.features.contact_steps is True and loaded.features.dim == 36 == loaded.policy.observation_space.shape[0]
    mean, std = loaded.features.normalization
    assert (mean[-1], std[-1]) == (0.0, 1.0) and np.all(std[:-1] > 0)
    assert make_features(FeatureSpec(str(hole_encoder_dir), **config.feature_options())).dim == 36
    z = loaded.features.batch([pressed] * 3, [0] * 3, [True, False, False])
    np.testing.assert_allclose(z[:, -1], [0.05, 0.10, 0.15], rtol=1e-6)  # 1, 2, 3 steps: not standardized


def test_bounded_contact_steps_are_one_minus_exp_of_the_seconds_pressed(hole_encoder_dir, tmp_path):
    """--contact-steps bounded: the count is given as 1 - exp(-steps / 20), by hand 0, 0.0488, 0.0952, 0.1393
    for 0-3 steps and 0.9502 for 60 (three seconds); the rest of the features is unchanged, its scale fixed.
    The form is in the config only when not "seconds" (the old stages' fingerprints stay), is refused without
    the count and when unknown, and `vt train-policy --contact-steps [FORM]` parses to it; a trained policy
    loads with it."""
    from pipelines import policy_cli
    from pipelines.cli import build_parser
    from vtrl.encoded_env import CONTACT_FORMS, EncoderFeatures, FeatureSpec, contact_feature, make_features

    assert policy_cli.CONTACT_FORMS == CONTACT_FORMS == ("seconds", "bounded")
    np.testing.assert_allclose(contact_feature([0, 1, 2, 3, 60], "bounded"),
                               [0.0, 0.048771, 0.095163, 0.139292, 0.950213], atol=1e-6)
    np.testing.assert_allclose(contact_feature([0, 1, 60]), [0.0, 0.05, 3.0])
    seconds = EncoderFeatures(hole_encoder_dir, proprio=True, ft=True, contact_steps=True)
    bounded = EncoderFeatures(hole_encoder_dir, proprio=True, ft=True, contact_steps=True, contact_form="bounded")
    assert bounded.describe()["contact_form"] == "bounded" and "contact_form" not in seconds.describe()
    assert bounded.fixed_scale().tolist() == [False] * 35 + [True]
    free, pressed = _free_and_pressed()
    frames = [free, pressed, pressed, pressed, free, pressed]
    got = bounded.batch(frames, [2] * 6, [True] + [False] * 5)
    np.testing.assert_allclose(got[:, -1], [0, 0.048771, 0.095163, 0.139292, 0, 0.048771], atol=1e-6)
    np.testing.assert_array_equal(got[:, :-1], seconds.batch(frames, [2] * 6, [True] + [False] * 5)[:, :-1])
    long = bounded.batch([pressed] * 60, [7] * 60, [True] + [False] * 59)
    assert long[-1, -1] == pytest.approx(0.950213, abs=1e-6) and long[:, -1].max() < 1
    with pytest.raises(ValueError, match="contact_form 'bounded'.*needs contact_steps"):
        _tiny(contact_form="bounded")
    with pytest.raises(ValueError, match="contact_form must be one of seconds, bounded.*'log'"):
        _tiny(contact_steps=True, contact_form="log")
    with pytest.raises(ValueError, match="contact_form must be one of"):
        EncoderFeatures(hole_encoder_dir, contact_steps=True, contact_form="minutes")
    assert "contact_form" not in _tiny(contact_steps=True).to_dict()
    parser = build_parser()
    for given, want in (([], (False, "seconds")), (["--contact-steps"], (True, "seconds")),
                        (["--contact-steps", "bounded"], (True, "bounded"))):
        args = parser.parse_args(["train-policy", "--encoder", "x", "--out", "y", "--episodes", "2", *given])
        assert (args.contact_steps is not None, args.contact_steps or "seconds") == want
    config = _tiny(episodes=1, envs=2, vec_env="dummy", with_proprio=True, with_ft=True, contact_steps=True,
                   contact_form="bounded", eval_episodes=0)
    assert config.to_dict()["contact_form"] == "bounded" and config.feature_options()["contact_form"] == "bounded"
    assert make_features(FeatureSpec(str(hole_encoder_dir), **config.feature_options())).contact_form == "bounded"
    train_policy(hole_encoder_dir, tmp_path / "p", config, progress=False)
    loaded = load_policy(tmp_path / "p")
    assert loaded.features.contact_form == "bounded"
    z = loaded.features.batch([pressed] * 2, [0] * 2, [True, False])
    np.testing.assert_allclose(z[:, -1], [0.048771, 0.095163], atol=1e-6)  # fixed scale: as computed


def test_recorded_video_is_h264_yuv420p_with_the_index_first(tmp_path):
    """`vt eval --record` writes what browsers play: H.264 in yuv420p, moov before mdat (mp4v did not play)."""
    import av

    from vtrl.evaluation import write_video

    frames = [np.full((32, 32, 3), 10 * i, np.uint8) for i in range(7)]
    info = write_video(tmp_path / "v.mp4", frames)
    assert (info["width"], info["height"], info["frames"]) == (256, 256, 7)
    with av.open(str(tmp_path / "v.mp4")) as container:
        stream = container.streams.video[0]
        assert stream.codec_context.name == "h264" and stream.codec_context.pix_fmt == "yuv420p"
        decoded = [f.to_ndarray(format="rgb24") for f in container.decode(stream)]
    assert len(decoded) == 7 and abs(int(decoded[3].mean()) - 30) <= 2
    data = (tmp_path / "v.mp4").read_bytes()
    assert data.index(b"moov") < data.index(b"mdat")  # faststart: playable while it downloads
    with pytest.raises(ValueError, match="could not open"):
        write_video(tmp_path / "missing" / "v.mp4", frames)
