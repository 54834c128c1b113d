"""A vt dataset in stock LeRobot 0.6.1: what a LeRobot user's first commands do with it (issue 13).

- `LeRobotDataset(repo_id, root=DIR)` gives every feature the dtype and shape `vtdata.schema.stock_load`
  states (the schema table and the dataset card print the same), depth in metres, and no warning.
- `lerobot-train` trains ACT and diffusion with lerobot's defaults for a couple of steps: the one camera is
  RGB (depth is the observation.depth array, not a camera a ResNet would take for RGB).
- `lerobot-dataset-viz` records an episode.

The commands run as the installed console scripts, in subprocesses that are kept off the network
(tests/network_guard: loopback only, every blocked attempt logged and asserted absent) and offline for the
Hub. lerobot's ACT and diffusion default to torchvision's ImageNet ResNet-18 weights, which torchvision
downloads once into $TORCH_HOME/hub/checkpoints; no network here, so the test puts a ResNet-18 state dict
made on the spot (random weights, the file name torchvision looks for) into a temporary TORCH_HOME: the
loading code is torchvision's own, the values are not ImageNet's.
"""

from __future__ import annotations

import json
import logging
import os
import shutil
import subprocess
import sys
import warnings
from pathlib import Path

import pytest
import torch

from vtdata import schema

TESTS = Path(__file__).resolve().parent
BIN = Path(sys.executable).parent
SIZE = 64  # diffusion's ResNet-18 needs >= 64 px: at 32 px its 1 x 1 feature map breaks BatchNorm when built


def _console_script(name: str) -> str:
    path = BIN / name
    if not path.exists():
        found = shutil.which(name)
        if found is None:
            pytest.fail(f"{name} is not installed; install the project with its test extra (pip install -e '.[test]')")
        return found
    return str(path)


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> Path:
    from vtdata.collect import CollectConfig, collect

    out = tmp_path_factory.mktemp("stock") / "pegs"
    collect(CollectConfig(policy="mixed", pegs=("square", "round"), episodes=2, seed=0, max_steps=20,
                          image_size=SIZE), out)
    return out


@pytest.fixture(scope="module")
def env(tmp_path_factory) -> dict:
    """Environment of the stock commands: offline, network-guarded, caches in a temporary folder."""
    import torchvision

    home = tmp_path_factory.mktemp("stock-home")
    torch_home = home / "torch"
    weights = torchvision.models.ResNet18_Weights.IMAGENET1K_V1
    checkpoint = torch_home / "hub" / "checkpoints" / weights.url.rsplit("/", 1)[-1]
    checkpoint.parent.mkdir(parents=True)
    torch.manual_seed(0)
    torch.save(torchvision.models.resnet18().state_dict(), checkpoint)
    out = dict(os.environ)
    out.update(PYTHONPATH=os.pathsep.join([str(TESTS / "network_guard"), *filter(None, [os.environ.get("PYTHONPATH")])]),
               VT_NETWORK_GUARD_LOG=str(home / "blocked.log"), HF_HUB_OFFLINE="1", HF_HOME=str(home / "hf"),
               HF_LEROBOT_HOME=str(home / "lerobot"), TORCH_HOME=str(torch_home), WANDB_MODE="disabled")
    return out


def _run(args: list[str], env: dict, cwd: Path, timeout: float = 420) -> str:
    proc = subprocess.run(args, env=env, cwd=cwd, capture_output=True, text=True, timeout=timeout)
    output = proc.stdout + proc.stderr
    assert proc.returncode == 0, f"{' '.join(args)} exited {proc.returncode}:\n{output[-4000:]}"
    blocked = Path(env["VT_NETWORK_GUARD_LOG"])
    assert not blocked.exists() or not blocked.read_text(), f"tried to leave the machine: {blocked.read_text()}"
    return output


def test_stock_load_gives_the_schema_dtypes_shapes_and_units_without_warnings(dataset, caplog):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from vtdata.loader import TrainingSamples

    with caplog.at_level(logging.WARNING), warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        ds = LeRobotDataset("local/pegs", root=dataset)
        item = ds[25]
    assert [r.getMessage() for r in caplog.records] == []
    assert [str(w.message) for w in caught if "lerobot" in (w.filename or "")] == []
    for key, spec in schema.features(SIZE).items():
        dtype, shape = schema.stock_load(spec)
        assert item[key].dtype == getattr(torch, dtype), (key, item[key].dtype, dtype)
        assert tuple(item[key].shape) == shape, (key, tuple(item[key].shape), shape)
    assert ds.meta.camera_keys == [schema.RGB]  # the one camera is RGB: depth is no camera
    # Depth in metres, as rendered and as vt's loader gives it, whatever depth_output_unit says (it applies
    # to depth videos only).
    depth = item[schema.DEPTH]
    assert 0.3 < float(depth.min()) and float(depth.max()) <= 3.0
    ours = TrainingSamples(dataset)[25]["depth"]
    assert torch.equal(ours, depth.permute(2, 0, 1))
    assert item[schema.FLOW_MASK].dtype == torch.bool and bool(item[schema.FLOW_MASK].any())


@pytest.mark.parametrize("policy", ["act", "diffusion"])
def test_stock_lerobot_train_trains_act_and_diffusion(policy, dataset, env, tmp_path):
    out = tmp_path / "train"
    args = [_console_script("lerobot-train"), f"--policy.type={policy}", "--dataset.repo_id=local/pegs",
            f"--dataset.root={dataset}", "--policy.push_to_hub=false",
            # the budget of a test: two steps of two samples, in the main process, with narrow networks (the
            # defaults build 52M (ACT) and 263M (diffusion) parameters; what is tested is that the stock trainer
            # reads vt's dataset, not its capacity)
            "--steps=2", "--batch_size=2", "--num_workers=0", f"--output_dir={out}"]
    if policy == "act":
        args += ["--policy.dim_model=64", "--policy.dim_feedforward=128", "--policy.n_encoder_layers=1"]
    if policy == "diffusion":
        args += ["--policy.down_dims=[32,64,128]", "--policy.diffusion_step_embed_dim=32"]
    text = _run(args, env, tmp_path)
    assert "End of training" in text
    if policy == "act":
        config = json.loads((out / "checkpoints" / "last" / "pretrained_model" / "config.json").read_text())
        inputs = config["input_features"]
        assert [k for k, f in inputs.items() if f["type"] == "VISUAL"] == [schema.RGB]
        assert inputs[schema.RGB]["shape"] == [3, SIZE, SIZE]
        assert inputs[schema.DEPTH] == {"type": "STATE", "shape": [SIZE, SIZE, 1]}
        assert not any(k.startswith(("label.", "truth.", "info.")) for k in inputs)


def test_lerobot_dataset_viz_records_an_episode(dataset, env, tmp_path):
    out = tmp_path / "viz"
    _run([_console_script("lerobot-dataset-viz"), "--repo-id", "local/pegs", "--root", str(dataset),
          "--episode-index", "0", "--save", "1", "--output-dir", str(out)], env, tmp_path)
    recordings = list(out.glob("*.rrd"))
    assert len(recordings) == 1 and recordings[0].stat().st_size > 1000
