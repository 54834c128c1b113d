"""Trained models in the local store and on the Hub (`vt push` / `vt pull` of a model folder), and the
model card rendered from cards/model_card.md.

The model directories are fake but valid: a tiny safetensors file, an optimizer file and a checkpoint.json
with the fields vtmodels.train writes and the right sha256 of both; no training. The Hub is the loopback
server of tests/hub_server.py (every non-loopback connection is refused, caches are temporary).
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import stat
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from test_hub import SHA, hub  # noqa: F401  (fixture: loopback Hub + network guard + isolated HF caches)
from test_store import run_cli, tiny  # noqa: F401  (fixture: a tiny real LeRobot dataset)

IMMUTABLE_ID = "sha256:" + "5d" * 32
MODALITIES = ["rgb", "ft", "proprio"]
VAL_TOTAL = 1.2345678
VAL_FLOW = 0.0456789


@pytest.fixture(autouse=True)
def _isolated(hub, tmp_path, monkeypatch):
    monkeypatch.setenv("VT_HOME", str(tmp_path / "vt-home"))
    monkeypatch.setenv("HF_ENDPOINT", hub.url)


def _sha(path: Path) -> str:
    return "sha256:" + hashlib.sha256(path.read_bytes()).hexdigest()


def build_model(root: Path, *, seed: float = 0.0, reference: str | None = "peg-insertion@v1",
                modalities=MODALITIES, eval_json: dict | None = None) -> Path:
    """A fake-but-valid model directory as vtmodels.train writes it (no training)."""
    import torch
    from safetensors.torch import save_file

    root.mkdir(parents=True)
    weights = {"encoder.weight": torch.arange(12, dtype=torch.float32).reshape(3, 4) + seed,
               "head.bias": torch.full((5,), seed, dtype=torch.float32)}
    save_file(weights, str(root / "model.safetensors"))
    (root / "optimizer.pt").write_bytes(b"adam state " + str(seed).encode())
    (root / "metrics.jsonl").write_text(json.dumps({"epoch": 1, "train_total": 2.0}) + "\n")
    (root / "loss_curves.png").write_bytes(b"\x89PNG fake")
    meta = {
        "format_version": 1,
        "epoch": 2,
        "train_config": {"model": {}, "epochs": 4, "batch_size": 8, "lr": 3e-4, "val_fraction": 0.25,
                         "seed": 11, "num_workers": 0},
        "model_config": {"modalities": list(modalities), "fusion": "poe", "z_dim": 24, "image_size": 32,
                         "proprio_dim": 13, "action_dim": 3, "ee_dim": 3, "flow_weight": 10.0,
                         "flow_mask_weight": 1.0, "contact_weight": 1.0, "align_weight": 0.5,
                         "misalign_weight": 0.5, "ee_weight": 1.0, "kl_weight": 0.05},
        "normalization": {"ft": {"mean": [0.0] * 6, "std": [1.0] * 6},
                          "proprio": {"mean": [0.0] * 13, "std": [1.0] * 13}},
        "code_version": {"package": "0.1.0", "git_commit": "feedc0de", "git_dirty": False},
        "dataset": {"path": "/data/peg", "immutable_id": IMMUTABLE_ID, "reference": reference},
        "split": {"train": [0, 1, 2, 4, 5, 6], "val": [3, 7], "val_fraction": 0.25, "seed": 11},
        "metrics": {"epoch": 2, "train_total": 1.5 + seed, "val_total": VAL_TOTAL, "val_flow": VAL_FLOW,
                    "train_samples": 96, "val_samples": 32},
        "files": {"model.safetensors": _sha(root / "model.safetensors"), "optimizer.pt": _sha(root / "optimizer.pt")},
    }
    (root / "checkpoint.json").write_text(json.dumps(meta, indent=2) + "\n")
    if eval_json is not None:
        (root / "eval.json").write_text(json.dumps(eval_json))
    return root


@pytest.fixture
def model(tmp_path) -> Path:
    return build_model(tmp_path / "src" / "encoder")


def _files(root: Path) -> dict[str, bytes]:
    return {p.relative_to(root).as_posix(): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def _number(value: float) -> str:
    return f"{value:.4g}"


def _front_matter(card: str) -> dict:
    assert card.startswith("---\n")
    return yaml.safe_load(card.split("---\n")[1])


# --- the model card --------------------------------------------------------------------------------
def test_card_needs_only_checkpoint_json(model, tmp_path):
    from vtdata.model_cards import render_model_card

    only = tmp_path / "only-checkpoint"
    only.mkdir()
    shutil.copy(model / "checkpoint.json", only / "checkpoint.json")
    card = render_model_card(only, {"ref": "hf:me/encoder@v1"})
    front = _front_matter(card)
    assert front["library_name"] == "pytorch"
    assert {"robotics", "vision-and-touch", "self-supervised", "lerobot"} <= set(front["tags"])
    assert "datasets" not in front  # the training data is a local-store reference, not a Hub repo
    assert "- **Modalities:** `rgb`, `ft`, `proprio`" in card
    assert "- **Fusion:** `poe`" in card and "- **Representation size (z):** 24" in card
    assert "- **Image size:** 32 x 32" in card
    assert "Lee et al. (ICRA 2019)" in card and "@inproceedings{lee2019making" in card
    assert "- **Dataset:** `peg-insertion@v1`" in card and f"`{IMMUTABLE_ID}`" in card
    assert "  - train: 6 episodes (episodes 0-2, 4-6)" in card and "  - validation: 2 episodes (episodes 3, 7)" in card
    assert "| batch size | 8 |" in card and "| learning rate (Adam) | 0.0003 |" in card and "| seed | 11 |" in card
    assert "| epochs completed | 2 |" in card and "| epochs configured | 4 |" in card
    assert "git `feedc0de`" in card
    assert f"| `val_total` | {_number(VAL_TOTAL)} |" in card and f"| `val_flow` | {_number(VAL_FLOW)} |" in card
    assert "### Evaluation" not in card
    assert 'from vtmodels.train import FrozenEncoder' in card and 'enc = FrozenEncoder("DIR")' in card
    assert "`vt pull hf:me/encoder@v1 --to DIR`" in card
    recorded = json.loads((model / "checkpoint.json").read_text())["files"]["model.safetensors"]
    assert f"| `model.safetensors` | the model weights (all encoders and heads) | `{recorded}` |" in card
    # heads follow the modalities: no rgb -> no flow objective; no vision -> no alignment
    haptic = build_model(tmp_path / "haptic", modalities=["ft", "proprio"])
    haptic_card = render_model_card(haptic)
    assert "optical flow" not in haptic_card and "alignment" not in haptic_card
    assert "| KL to the N(0, I) prior | 0.05 |" in haptic_card


def test_card_shows_eval_json_and_a_hub_dataset(tmp_path):
    from vtdata.model_cards import render_model_card

    directory = build_model(tmp_path / "m", reference="hf:my-org/peg-insertion@v2",
                            eval_json={"completion_rate": 0.8125, "per_peg": {"square": {"inserted": 13}}})
    card = render_model_card(directory, {"repo_id": "me/encoder", "version": "v3", "license": "apache-2.0"})
    front = _front_matter(card)
    assert front["datasets"] == ["my-org/peg-insertion"] and front["license"] == "apache-2.0"
    assert "### Evaluation (`eval.json`)" in card
    assert "| `completion_rate` | 0.8125 |" in card and "| `per_peg.square.inserted` | 13 |" in card
    assert "- **Version:** `hf:me/encoder@v3`" in card and "Apache License 2.0" in card


def test_card_modules_do_not_import_torch():
    code = ("import sys, vtdata.model_cards, vtdata.model_store, vtdata.hub, pipelines.datasets_cli; "
            "assert 'torch' not in sys.modules, 'torch was imported'")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60,
                          cwd=Path(__file__).resolve().parents[1])
    assert done.returncode == 0, done.stderr


# --- the local store ---------------------------------------------------------------------------------
def test_local_round_trip_keeps_the_bytes_and_the_content_hash(model, tmp_path):
    from vtdata.model_store import ModelStore
    from vtdata.store import LocalStore, content_hash

    store = ModelStore()
    manifest = store.publish(model, "encoder", "v1")
    stored = Path(manifest["path"])
    assert stored == Path(os.environ["VT_HOME"]) / "models" / "encoder" / "v1"
    assert manifest["kind"] == "model" and manifest["ref"] == "encoder@v1"
    assert manifest["modalities"] == MODALITIES and manifest["dataset_immutable_id"] == IMMUTABLE_ID
    assert manifest["epoch"] == 2 and (manifest["train_episodes"], manifest["val_episodes"]) == (6, 2)
    assert json.loads((stored.parent / "v1.json").read_text())["content_hash"] == manifest["content_hash"]
    assert manifest["content_hash"] == content_hash(stored)
    # the store wrote the model card into its copy, not into the source
    assert manifest["card_written_by_store"] is True and not (model / "README.md").exists()
    card = (stored / "README.md").read_text()
    assert "`rgb`, `ft`, `proprio`" in card and IMMUTABLE_ID in card and "`vt pull encoder@v1 --to DIR`" in card
    assert not os.stat(stored / "model.safetensors").st_mode & stat.S_IWUSR
    assert not os.stat(stored / "README.md").st_mode & stat.S_IWUSR
    assert not any(p.name.startswith(".tmp") for p in stored.parent.iterdir())
    assert LocalStore().list() == []  # models do not appear among the datasets

    pulled, immutable_id = store.pull("encoder@v1", tmp_path / "pulled")
    assert immutable_id == manifest["content_hash"] == content_hash(pulled)
    assert (pulled / "model.safetensors").read_bytes() == (model / "model.safetensors").read_bytes()
    assert {k: v for k, v in _files(pulled).items() if k != "README.md"} == _files(model)
    assert store.verify("encoder", "v1")["ok"] is True
    assert [(m["name"], m["version"]) for m in store.list()] == [("encoder", "v1")]

    # a folder with its own card keeps it, and then the stored copy hashes like the source
    with_card = build_model(tmp_path / "with-card", seed=1.0)
    (with_card / "README.md").write_text("# my own card\n")
    second = store.publish(with_card, "encoder", "v2")
    assert second["card_written_by_store"] is False
    assert (Path(second["path"]) / "README.md").read_text() == "# my own card\n"
    assert second["content_hash"] == content_hash(with_card)


def test_a_version_is_published_once_and_never_overwritten(model, tmp_path):
    from vtdata.model_store import ModelStore
    from vtdata.store import VersionExistsError

    store = ModelStore()
    first = store.publish(model, "encoder", "v1")
    before = _files(Path(first["path"]))
    manifest_before = (Path(first["path"]).parent / "v1.json").read_text()
    other = build_model(tmp_path / "other", seed=5.0)
    assert (other / "model.safetensors").read_bytes() != (model / "model.safetensors").read_bytes()
    with pytest.raises(VersionExistsError) as info:
        store.publish(other, "encoder", "v1")
    assert "encoder@v1" in str(info.value) and "immutable" in str(info.value)
    assert _files(Path(first["path"])) == before
    assert (Path(first["path"]).parent / "v1.json").read_text() == manifest_before
    assert store.verify("encoder", "v1")["ok"] and store.versions("encoder") == ["v1"]
    leftovers = [p.name for p in Path(first["path"]).parent.iterdir() if p.name not in ("v1", "v1.json", ".lock")]
    assert leftovers == []


def test_a_tampered_or_incomplete_model_is_refused_naming_the_file(model, tmp_path):
    from vtdata.model_store import ModelIntegrityError, ModelStore, NotAModelError

    store = ModelStore()
    tampered = shutil.copytree(model, tmp_path / "tampered")
    blob = bytearray((tampered / "model.safetensors").read_bytes())
    blob[-1] ^= 0xFF
    (tampered / "model.safetensors").write_bytes(bytes(blob))
    with pytest.raises(ModelIntegrityError) as info:
        store.publish(tampered, "encoder", "v1")
    message = str(info.value)
    assert isinstance(info.value, ValueError)
    assert "model.safetensors does not match checkpoint.json" in message
    assert _sha(tampered / "model.safetensors") in message and _sha(model / "model.safetensors") in message
    assert "--resume" in message and "re-copy" in message  # says how to fix it

    missing = shutil.copytree(model, tmp_path / "missing")
    (missing / "model.safetensors").unlink()
    with pytest.raises(NotAModelError, match=r"model\.safetensors is missing"):
        store.publish(missing, "encoder", "v1")
    no_optimizer = shutil.copytree(model, tmp_path / "no-optimizer")
    (no_optimizer / "optimizer.pt").unlink()
    with pytest.raises(NotAModelError, match=r"optimizer\.pt is missing"):
        store.publish(no_optimizer, "encoder", "v1")
    with pytest.raises(NotAModelError, match=r"no checkpoint\.json"):
        store.publish(tmp_path / "src", "encoder", "v1")  # a folder that only holds a model folder
    assert store.list() == [] and store.versions("encoder") == []
    assert not (store.root / "encoder").exists()  # refused before anything was written


def test_a_copy_that_differs_from_its_checkpoint_is_not_stored(model, monkeypatch):
    """The copy is checked again before it becomes a version (the source may change while it is copied)."""
    from vtdata import store as store_module
    from vtdata.model_store import ModelIntegrityError, ModelStore

    real_copy = store_module.copy_dataset

    def copy_then_corrupt(src, dst, **kwargs):
        digest = real_copy(src, dst, **kwargs)
        target = Path(dst) / "model.safetensors"
        os.chmod(target, 0o644)
        target.write_bytes(target.read_bytes()[:-4])
        return digest

    monkeypatch.setattr(store_module, "copy_dataset", copy_then_corrupt)
    store = ModelStore()
    with pytest.raises(ModelIntegrityError, match="the copy of .*model.safetensors does not match"):
        store.publish(model, "encoder", "v1")
    assert store.versions("encoder") == []
    assert [p.name for p in (store.root / "encoder").iterdir()] == []  # the temporary copy is gone


# --- the Hub ------------------------------------------------------------------------------------------
def test_hub_push_then_pull_gives_identical_files_and_the_card(hub, model, tmp_path):
    from vtdata.hub import list_tags, pull_model, push_model
    from vtdata.store import VersionExistsError

    pushed = push_model(model, "me/encoder", "v1")
    assert pushed["kind"] == "model" and pushed["repo_type"] == "model" and SHA.fullmatch(pushed["commit"])
    repo = hub.repo("me/encoder", repo_type="model")
    assert repo.tags == {"v1": pushed["commit"]} and len(repo.commits) == 2  # initial + one version commit
    assert ("dataset", "me/encoder") not in hub.state.repos
    assert list_tags("me/encoder", repo_type="model") == {"v1": pushed["commit"]}
    card = repo.commits[pushed["commit"]].files["README.md"].decode()
    assert _front_matter(card)["library_name"] == "pytorch"
    assert "`rgb`, `ft`, `proprio`" in card and IMMUTABLE_ID in card
    assert f"| `val_total` | {_number(VAL_TOTAL)} |" in card and "hf:me/encoder@v1" in card

    path, sha = pull_model("me/encoder", "v1")
    assert sha == pushed["commit"]
    assert {k: v for k, v in _files(path).items() if k not in ("README.md", ".gitattributes")} == _files(model)
    copy, copy_sha = pull_model("me/encoder", "v1", tmp_path / "copy")
    assert copy_sha == sha and copy == (tmp_path / "copy").resolve()
    assert (copy / "model.safetensors").read_bytes() == (model / "model.safetensors").read_bytes()
    assert {k: v for k, v in _files(copy).items() if k != "README.md"} == _files(model)
    assert (copy / "README.md").read_text() == card

    other = build_model(tmp_path / "other", seed=3.0)
    with pytest.raises(VersionExistsError, match="hf:me/encoder@v1 exists already"):
        push_model(other, "me/encoder", "v1")
    assert repo.tags == {"v1": pushed["commit"]} and len(repo.commits) == 2


def test_hub_refuses_a_tampered_model_both_ways(hub, model, tmp_path):
    from vtdata.hub import pull_model, push_model
    from vtdata.model_store import ModelIntegrityError

    tampered = shutil.copytree(model, tmp_path / "tampered")
    (tampered / "model.safetensors").write_bytes((model / "model.safetensors").read_bytes() + b"\0")
    with pytest.raises(ModelIntegrityError, match="model.safetensors does not match"):
        push_model(tampered, "me/tampered", "v1")
    assert ("model", "me/tampered") not in hub.state.repos  # refused before anything was sent

    # a version on the Hub whose weights differ from its checkpoint.json: pull must refuse it
    good = push_model(model, "me/damaged", "v1")
    repo = hub.repo("me/damaged", repo_type="model")
    bad = hub.state.commit(repo, "main", "damage the weights", good["commit"],
                           {"model.safetensors": b"not the weights"}, [])
    repo.tags["v2"] = bad.sha
    with pytest.raises(ModelIntegrityError) as info:
        pull_model("me/damaged", "v2", tmp_path / "damaged")
    assert "hf:me/damaged@v2" in str(info.value) and "model.safetensors" in str(info.value)
    assert not (tmp_path / "damaged").exists()
    assert pull_model("me/damaged", "v1")[1] == good["commit"]  # the good version is untouched


# --- the CLI --------------------------------------------------------------------------------------------
def test_cli_push_detects_a_model_and_pull_finds_it(hub, model, tiny, tmp_path, capsys):
    from vtdata.store import content_hash

    local = run_cli(["push", str(model), "encoder@v1", "--json"])
    assert local["kind"] == "model" and local["target"] == "local"
    assert local["path"] == str(Path(os.environ["VT_HOME"]) / "models" / "encoder" / "v1")
    assert "published model encoder@v1" in capsys.readouterr().out
    dataset = run_cli(["push", str(tiny), "peg@v1"])
    assert dataset["kind"] == "dataset" and dataset["path"].endswith(os.path.join("datasets", "peg", "v1"))

    listed = run_cli(["models", "--verify"])
    out = capsys.readouterr().out
    assert [(m["name"], m["version"]) for m in listed["models"]] == [("encoder", "v1")]
    assert listed["all_verified"] is True and listed["models"][0]["modalities"] == MODALITIES
    assert "encoder@v1" in out and "rgb,ft,proprio" in out
    assert [(d["name"], d["version"]) for d in run_cli(["datasets"])["datasets"]] == [("peg", "v1")]

    pulled = run_cli(["pull", "encoder@v1", "--to", str(tmp_path / "enc-copy")])
    out = capsys.readouterr().out
    assert pulled["kind"] == "model" and pulled["immutable_id"] == local["immutable_id"]
    assert pulled["immutable_id"] == content_hash(tmp_path / "enc-copy")
    assert (tmp_path / "enc-copy" / "model.safetensors").read_bytes() == (model / "model.safetensors").read_bytes()
    assert "FrozenEncoder" in out and IMMUTABLE_ID in out
    assert run_cli(["pull", "peg@v1"])["kind"] == "dataset"

    hub_push = run_cli(["push", str(model), "hf:me/cli-encoder@v1", "--quiet"])
    assert hub_push["kind"] == "model" and hub_push["target"] == "hub" and SHA.fullmatch(hub_push["immutable_id"])
    readme = hub.repo("me/cli-encoder", repo_type="model").commits[hub_push["commit"]].files["README.md"].decode()
    assert "hf:me/cli-encoder@v1" in readme and IMMUTABLE_ID in readme
    # auto: no dataset repo of that name, so the model repo
    from_hub = run_cli(["pull", "hf:me/cli-encoder@v1", "--to", str(tmp_path / "hub-copy"), "--quiet"])
    assert from_hub["kind"] == "model" and from_hub["immutable_id"] == hub_push["commit"]
    assert from_hub["weights_sha256"] == _sha(model / "model.safetensors")
    assert (tmp_path / "hub-copy" / "model.safetensors").read_bytes() == (model / "model.safetensors").read_bytes()


def test_cli_pull_kind_errors_are_clear(hub, model, tiny, capsys):
    from vtdata.store import VersionNotFoundError

    run_cli(["push", str(model), "peg@v1"])  # a model and a dataset with the same name
    run_cli(["push", str(tiny), "peg@v2"])
    with pytest.raises(ValueError) as info:
        run_cli(["pull", "peg@v1"])
    message = str(info.value)
    assert "'peg' names both a dataset (v2) and a model (v1)" in message
    assert "--kind dataset or --kind model" in message
    assert run_cli(["pull", "peg@v1", "--kind", "model"])["kind"] == "model"
    assert run_cli(["pull", "peg@v2", "--kind", "dataset"])["kind"] == "dataset"
    with pytest.raises(VersionNotFoundError) as missing:
        run_cli(["pull", "peg@v1", "--kind", "dataset"])
    assert "peg@v1 is not in the local store" in str(missing.value) and "versions of peg: v2" in str(missing.value)
    assert "'peg' is a model in the local store too (v1): try --kind model" in str(missing.value)
    with pytest.raises(VersionNotFoundError, match="no dataset or model named 'nothing'; datasets: peg; models: peg"):
        run_cli(["pull", "nothing@v1"])

    run_cli(["push", str(model), "hf:me/only-model@v1", "--quiet"])
    with pytest.raises(VersionNotFoundError, match="no dataset repo me/only-model"):
        run_cli(["pull", "hf:me/only-model@v1", "--kind", "dataset", "--quiet"])
    with pytest.raises(VersionNotFoundError, match="no dataset repo and no model repo me/nowhere"):
        run_cli(["pull", "hf:me/nowhere@v1", "--quiet"])
    with pytest.raises(VersionNotFoundError, match="tags of me/only-model: v1"):
        run_cli(["pull", "hf:me/only-model@v9", "--quiet"])
    with pytest.raises(SystemExit) as exit_info:
        run_cli(["pull", "peg@v1", "--kind", "policy"])
    assert exit_info.value.code == 2 and "invalid choice: 'policy'" in capsys.readouterr().err


def test_cli_push_of_a_folder_that_is_neither_says_both(tmp_path):
    from vtdata.store import NotALeRobotDatasetError

    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(NotALeRobotDatasetError) as info:
        run_cli(["push", str(empty), "thing@v1"])
    assert "is not a LeRobot dataset" in str(info.value) and "no checkpoint.json" in str(info.value)


def test_cli_help_documents_models(capsys):
    from test_store import make_parser

    for command in ("push", "pull", "models"):
        with pytest.raises(SystemExit):
            make_parser().parse_args([command, "--help"])
        text = capsys.readouterr().out
        assert "model" in text and "--json" in text
        if command != "models":
            assert "--kind" in text and "NAME@VERSION" in text
