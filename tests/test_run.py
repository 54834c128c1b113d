"""`vt run` / `vt lineage`: spec validation, plans (what reruns after which change), failures, resume, lineage.

One tiny pipeline (3 episodes x 12 steps at 32 px, a 2-epoch representation with z = 16, a 2-update TRPO
policy and 2 evaluation episodes) is run once
through a failure, a kill in the middle of training and the resumed rerun; the plan tests are dry runs
against its work directory.
"""

from __future__ import annotations

import dataclasses
import json
import re
from pathlib import Path

import pytest

from pipelines import lineage, run as runner, stages
from pipelines.run import compute_plan, load_spec, run_pipeline, spec_from_dict
from pipelines.stages import SpecError

TINY = {
    "name": "tiny",
    "description": "a tiny end-to-end pipeline",
    "stages": [
        {"name": "collect", "config": {"policy": "mixed", "pegs": ["square", "round"], "episodes": 3, "seed": 0,
                                       "max_steps": 12, "image_size": 32}, "runtime": {"workers": 1}},
        {"name": "label", "config": {"contact": {"on_force": 2.5}}},
        {"name": "validate", "config": {"stock_load": False, "max_pairs": 8}},
        {"name": "push"},
        {"name": "train-repr", "config": {"epochs": 2, "batch_size": 8, "val_fraction": 0.34,
                                          "model": {"image_size": 32, "z_dim": 16}}},
        {"name": "eval-repr", "config": {"batch_size": 16}},
        {"name": "train-policy", "config": {"peg": "square", "episodes": 2, "max_steps": 10, "steps_per_update": 16,
                                            "batch_size": 8, "eval_episodes": 1, "z_norm_steps": 64}},
        {"name": "eval", "config": {"episodes": 2}},
    ],
}
POLICY = ("train-policy", "eval")
UPSTREAM = ("collect", "label", "validate", "push")


def tiny(*overrides: str):
    return spec_from_dict(json.loads(json.dumps(TINY)), path="tiny.yaml", overrides=overrides)


def actions(spec, workdir, **kw) -> dict[str, str]:
    return {p.stage.name: p.action for p in compute_plan(spec, workdir, **kw)}


# --- spec validation ------------------------------------------------------------------------------------------
@pytest.mark.parametrize("edit, overrides, expected", [
    (lambda s: s["stages"].append({"name": "trian-repr"}), (),
     "trian-repr: unknown stage kind 'trian-repr' (did you mean 'train-repr'?)"),
    (lambda s: s["stages"][0]["config"].update(episode=3), (), "collect.config.episode: unknown field"),
    (lambda s: s["stages"][4]["config"]["model"].update(zdim=8), (),
     "train-repr.config.model.zdim: unknown field of ModelConfig (did you mean 'z_dim'?)"),
    (lambda s: s["stages"][0]["config"].update(episodes=0), (), "collect.config.episodes: episodes must be"),
    (lambda s: s["stages"][0]["config"].update(episodes="ten"), (),
     "collect.config.episodes: expected a whole number, got 'ten'"),
    (lambda s: s["stages"][0]["config"].update(pegs=["square", "hex"]), (), "collect.config.pegs: unknown peg 'hex'"),
    (lambda s: None, ("train-repr.model.z_dim=0",), "train-repr.config.model.z_dim: z_dim must be a positive int"),
    (lambda s: None, ("train-repr.lr=fast",), "train-repr.config.lr: expected a number, got 'fast'"),
    (lambda s: None, ("label.alignment.min_shift=12",), "label.config.alignment.min_shift: need 1 <= min_shift"),
    (lambda s: None, ("label.contact.off_force=5",), "label.config.contact.off_force: off_force must be < on_force"),
    (lambda s: None, ("train-repr.runtime.device=tpu",), "train-repr.runtime.device: device must be"),
    (lambda s: None, ("collect.runtime.worker=2",), "collect.runtime.worker: unknown field of CollectRuntime"),
    (lambda s: None, ("trainrepr.epochs=2",), "no stage 'trainrepr' (did you mean 'train-repr'?)"),
    (lambda s: None, ("collect.seed",), "expected STAGE.FIELD=VALUE"),
    (lambda s: None, ("pol-*.episodes=3",), "the pattern 'pol-*' matches no stage"),
    (lambda s: s["stages"][5].update(inputs={"model": "collect"}), (),
     "eval-repr.inputs.model: stage 'collect' makes a dataset, eval-repr needs a model"),
    (lambda s: s["stages"][5].update(inputs={"modle": "train-repr"}), (), "eval-repr.inputs.modle: eval-repr has no input"),
    (lambda s: s["stages"][1].update(confg={}), (), "label: unknown key 'confg' (did you mean 'config'?)"),
    (lambda s: s.update(stage=[]), (), "unknown key 'stage' (did you mean 'stages'?)"),
    (lambda s: s["stages"].append({"name": "push"}), (), "two stages are named 'push'"),
    (lambda s: s["stages"].insert(0, {"name": "train-repr"}), (),
     "train-repr.inputs.dataset: train-repr needs a dataset and no earlier stage makes one"),
])
def test_spec_errors_name_the_field(edit, overrides, expected):
    data = json.loads(json.dumps(TINY))
    edit(data)
    with pytest.raises(SpecError) as info:
        spec_from_dict(data, path="tiny.yaml", overrides=overrides)
    assert expected in str(info.value)


def test_a_set_pattern_sets_every_matching_stage():
    """`--set 'train-*.FIELD=V'` sets the field of each stage whose name matches (the paper's budget is one
    short list of overrides for a spec with many policy arms); the others keep theirs."""
    spec = tiny("train-*.seed=7", "*-repr.batch_size=12")
    by = {st.name: st for st in spec.stages}
    assert by["train-repr"].config.seed == 7 and by["train-policy"].config.seed == 7
    assert by["train-repr"].config.batch_size == 12 and by["eval-repr"].config.batch_size == 12
    assert by["collect"].config.seed == 0 and by["train-policy"].config.batch_size == 8


def test_a_stage_whose_code_is_missing_is_refused_only_when_used(monkeypatch):
    class Later(stages._NotYet):
        kind = "later"
        module = "vtrl.no_such_module_yet"
        inputs = {"model": "model"}
        output = "policy"

    monkeypatch.setitem(stages.REGISTRY, "later", Later)
    tiny()  # not used: fine
    data = json.loads(json.dumps(TINY))
    data["stages"].append({"name": "later"})
    with pytest.raises(SpecError, match="'later' is not available yet: its code .vtrl.no_such_module_yet. is not"):
        spec_from_dict(data)


def test_set_values_are_yaml_and_floats_fingerprint_like_ints(tmp_path):
    spec = tiny("collect.pegs=[round]", "collect.heuristic_share=1", "train-repr.model.modalities=rgb,ft",
                "train-repr.lr=3e-4")
    assert spec.stage("train-repr").config.lr == 3e-4  # PyYAML reads 3e-4 as text
    assert spec.stage("collect").config.pegs == ("round",)
    assert spec.stage("train-repr").config.model.modalities == ("rgb", "ft")
    a = runner.fingerprint_payload(tiny("collect.heuristic_share=1").stage("collect"), {})
    b = runner.fingerprint_payload(tiny("collect.heuristic_share=1.0").stage("collect"), {})
    assert runner.fingerprint(a) == runner.fingerprint(b)
    # how, not what: runtime options and num_workers are not fingerprinted
    c = runner.fingerprint_payload(tiny("collect.runtime.workers=2").stage("collect"), {})
    assert runner.fingerprint(c) == runner.fingerprint(runner.fingerprint_payload(tiny().stage("collect"), {}))
    d = runner.fingerprint_payload(tiny("train-repr.num_workers=2").stage("train-repr"), {"dataset": "x"})
    e = runner.fingerprint_payload(tiny().stage("train-repr"), {"dataset": "x"})
    assert runner.fingerprint(d) == runner.fingerprint(e)


def test_shipped_specs_validate():
    for name in ("quickstart", "paper", "ablation-modalities", "transfer", "robustness", "tactile"):
        spec = load_spec(name)
        assert spec.name == name and spec.stages
    ablation = load_spec("ablation-modalities")
    assert [ablation.stage(s).config.model.modalities for s in ("repr-all", "repr-vision", "repr-haptic")] == \
        [("rgb", "depth", "ft", "proprio"), ("rgb", "depth"), ("ft", "proprio")]
    assert ablation.stage("repr-vision").config.epochs == ablation.stage("repr-all").config.epochs
    # every arm gets the same TRPO budget; the no-representation arm names no model
    policies = [ablation.stage(f"pol-{arm}") for arm in ("all", "vision", "haptic", "none")]
    assert len({p.config for p in policies}) == 1
    assert policies[-1].inputs["model"].external == "none" and policies[0].inputs["model"].stage == "repr-all"
    tactile = load_spec("tactile")
    assert tactile.stage("collect").config.tactile and tactile.stage("collect").config.tactile_size == (16, 16)
    assert tactile.stage("pol-both").config == ablation.stage("pol-all").config  # the ablation's budget
    assert tactile.stage("repr-both").config.model.modalities == ("rgb", "depth", "ft", "proprio", "tactile")


def test_only_train_policy_takes_none_for_a_model():
    base = {"name": "t", "stages": [{"name": "pol", "kind": "train-policy", "inputs": {"model": "none"}}]}
    spec = spec_from_dict(base)
    assert spec.stage("pol").inputs["model"].external == "none"
    bad = {"name": "t", "stages": [{"name": "collect", "config": {"episodes": 1}},
                                   {"name": "ev", "kind": "eval-repr", "inputs": {"model": "none"}}]}
    with pytest.raises(SpecError, match="'none' is not an earlier stage"):
        spec_from_dict(bad)


# --- a run through a failure, a kill and the resumed rerun ---------------------------------------------------------
@dataclasses.dataclass
class Story:
    workdir: Path
    failed: dict
    interrupted_plan: dict
    resumed: dict
    again: dict
    hashes_before: dict
    hashes_after: dict
    cli_exit: int


def _hashes(workdir: Path) -> dict[str, str]:
    from vtdata.store import content_hash

    out = {}
    for name in ("collect", "label"):
        manifest = runner.latest_manifest(workdir, name)
        out[name] = content_hash(manifest["output"]["path"])
    push = runner.latest_manifest(workdir, "push")
    out["push"] = content_hash(push["output"]["path"])
    return out


@pytest.fixture(scope="module")
def story(tmp_path_factory):
    import vtmodels.train as vt_train

    root = tmp_path_factory.mktemp("run")
    mp = pytest.MonkeyPatch()
    mp.setenv("VT_HOME", str(root / "home"))
    mp.chdir(root)
    workdir = root / "runs" / "tiny"
    real_train = vt_train.train
    try:
        def boom(*args, **kwargs):
            raise RuntimeError("boom: the trainer failed")

        mp.setattr(vt_train, "train", boom)
        failed = run_pipeline(tiny(), progress=False, echo=lambda *_: None)
        hashes_before = _hashes(workdir)

        (root / "tiny.yaml").write_text(json.dumps(TINY))
        from pipelines.cli import main

        cli_exit = main(["run", "tiny.yaml", "--quiet"])  # fails again, through the CLI

        def killed_after_one_epoch(dataset, out_dir, config, **kwargs):
            real_train(dataset, out_dir, dataclasses.replace(config, epochs=1), **kwargs)
            raise KeyboardInterrupt

        mp.setattr(vt_train, "train", killed_after_one_epoch)
        with pytest.raises(KeyboardInterrupt):
            run_pipeline(tiny(), progress=False, echo=lambda *_: None)
        interrupted_plan = {p.stage.name: (p.action, p.reason) for p in compute_plan(tiny(), workdir)}
        interrupted_plan["status"] = json.loads((workdir / "run.json").read_text())["status"]

        mp.setattr(vt_train, "train", real_train)
        resumed = run_pipeline(tiny(), progress=False, echo=lambda *_: None)
        again = run_pipeline(tiny(), progress=False, echo=lambda *_: None)
        yield Story(workdir, failed, interrupted_plan, resumed, again, hashes_before, _hashes(workdir), cli_exit)
    finally:
        mp.undo()


def test_a_failed_stage_stops_the_run_and_keeps_earlier_outputs(story):
    failed = story.failed
    assert failed["status"] == "failed" and failed["failed_stage"] == "train-repr"
    assert "boom: the trainer failed" in failed["error"]
    status = {s["stage"]: s["status"] for s in failed["stages"]}
    assert status == {"collect": "ran", "label": "ran", "validate": "ran", "push": "ran", "train-repr": "failed"}
    assert story.cli_exit == 1
    for name in UPSTREAM:  # the rerun after the failure skipped them, and their outputs are unchanged
        assert story.resumed["stages"][UPSTREAM.index(name)]["status"] == "skipped"
    assert story.hashes_after == story.hashes_before


def test_a_killed_training_stage_resumes_its_checkpoint(story):
    plan = story.interrupted_plan
    assert plan["status"] == "interrupted"
    assert plan["train-repr"][0] == "resume" and "checkpoint at epoch 1/2" in plan["train-repr"][1]
    assert all(plan[name][0] == "skip" for name in UPSTREAM)
    train = next(s for s in story.resumed["stages"] if s["stage"] == "train-repr")
    assert train["status"] == "ran"
    assert train["figures"]["resumed_from_epoch"] == 1 and train["figures"]["epochs"] == 2
    model = Path(train["output"]["path"])
    assert len((model / "metrics.jsonl").read_text().splitlines()) == 2
    assert story.resumed["status"] == "ok"


def test_a_second_run_skips_every_stage(story):
    assert story.again["status"] == "ok"
    assert [s["status"] for s in story.again["stages"]] == ["skipped"] * 8
    assert actions(tiny(), story.workdir) == {s["name"]: "skip" for s in TINY["stages"]}


@pytest.mark.parametrize("override, reruns", [
    ("collect.seed=1", ("collect", "label", "validate", "push", "train-repr", "eval-repr", *POLICY)),
    ("label.contact.on_force=3", ("label", "validate", "push", "train-repr", "eval-repr", *POLICY)),
    ("validate.max_pairs=4", ("validate", "push", "train-repr", "eval-repr", *POLICY)),
    ("push.version=v1", ("push", "train-repr", "eval-repr", *POLICY)),
    ("train-repr.epochs=3", ("train-repr", "eval-repr", *POLICY)),
    ("train-repr.model.z_dim=8", ("train-repr", "eval-repr", *POLICY)),
    ("eval-repr.batch_size=4", ("eval-repr",)),
    ("train-policy.episodes=3", POLICY),
    ("eval.seed=5", ("eval",)),
    ("collect.runtime.workers=2", ()),
    ("train-repr.runtime.device=auto", ()),
    ("train-policy.threads=2", ()),
])
def test_plan_reruns_the_changed_stage_and_everything_after_it(story, override, reruns):
    plan = compute_plan(tiny(override), story.workdir)
    assert {p.stage.name for p in plan if p.action == "run"} == set(reruns)
    assert {p.stage.name for p in plan if p.action == "skip"} == {s["name"] for s in TINY["stages"]} - set(reruns)
    if reruns:
        first = next(p for p in plan if p.action == "run")
        assert first.reason.startswith("config changed: ")


def test_only_and_from_use_the_outputs_before_them(story):
    assert actions(tiny("train-repr.epochs=3"), story.workdir, from_="train-repr") == {
        "collect": "keep", "label": "keep", "validate": "keep", "push": "keep", "train-repr": "run",
        "eval-repr": "run", "train-policy": "run", "eval": "run"}
    assert actions(tiny(), story.workdir, only="eval-repr")["eval-repr"] == "skip"
    with pytest.raises(SpecError, match="needs the model made by 'train-repr', which is not up to date"):
        compute_plan(tiny("train-repr.epochs=3"), story.workdir, only="eval-repr")
    with pytest.raises(SpecError, match="no stage 'evl-repr'"):
        compute_plan(tiny(), story.workdir, only="evl-repr")
    # --upto: the stage and what it needs, not what comes after it nor what it does not need
    assert actions(tiny("train-repr.epochs=3"), story.workdir, upto="eval-repr") == {
        "collect": "skip", "label": "skip", "validate": "skip", "push": "skip", "train-repr": "run",
        "eval-repr": "run", "train-policy": "stale", "eval": "stale"}
    assert actions(tiny("train-repr.epochs=3"), story.workdir, upto="push") == {
        "collect": "skip", "label": "skip", "validate": "skip", "push": "skip", "train-repr": "stale",
        "eval-repr": "stale", "train-policy": "stale", "eval": "stale"}
    with pytest.raises(SpecError, match="--only, --from and --upto cannot be combined"):
        compute_plan(tiny(), story.workdir, only="push", upto="push")
    before = sorted(p.name for p in (story.workdir / "stages" / "collect").iterdir())
    dry = run_pipeline(tiny("collect.seed=1"), story.workdir, dry_run=True, echo=lambda *_: None)
    assert dry["status"] == "dry-run" and [p["action"] for p in dry["plan"]] == ["run"] * 8
    assert sorted(p.name for p in (story.workdir / "stages" / "collect").iterdir()) == before  # nothing written


def test_manifests_and_lineage_name_the_dataset_version_and_seed(story, capsys):
    push = runner.latest_manifest(story.workdir, "push")
    ref = push["output"]["ref"]
    assert ref == f"tiny@fp-{push['fingerprint'][:12]}"
    evaluation = runner.latest_manifest(story.workdir, "eval-repr")
    for key in ("stage", "config", "inputs", "output", "code_version", "finished", "figures"):
        assert key in evaluation
    assert evaluation["inputs"]["dataset"]["artifact"]["ref"] == ref

    node = lineage.trace(str(story.workdir))  # the final artifact: the policy's evaluation
    assert node["stage"] == "eval" and node["inputs"]["policy"]["stage"] == "train-policy"
    assert node["inputs"]["policy"]["inputs"]["model"]["stage"] == "train-repr"
    facts = lineage.summarize(node)
    assert facts["datasets"] == [{"ref": ref, "id": push["output"]["id"]}]
    assert [c["config"]["seed"] for c in facts["collections"]] == [0]

    from pipelines.cli import main

    assert main(["lineage", ref]) == 0  # from the store reference, through the lineage index
    text = capsys.readouterr().out
    assert f"dataset version: {ref}" in text and "collection: seed 0, policy mixed" in text
    model = Path(runner.latest_manifest(story.workdir, "train-repr")["output"]["path"])
    assert lineage.trace(str(model))["stage"] == "train-repr"


def test_report_and_summary(story):
    report = Path(story.again["report"])
    text = report.read_text()
    assert "| train-repr | train-repr | skipped |" in text and "## Lineage of the final artifact" in text
    images = [line[line.index("(") + 1:-1] for line in text.splitlines() if line.startswith("![")]
    for picture in ("loss_curves.png", "frames.png", "training_curve.png"):
        assert any(i.endswith(picture) for i in images), picture
    assert all((report.parent / i).is_file() for i in images)
    summary = runner.format_summary(story.resumed)
    assert "vt run tiny: ok, 4 ran, 4 skipped" in summary and "flow_epe_px" in summary


def test_more_epochs_continue_the_shorter_training(story, tmp_path):
    import shutil

    workdir = tmp_path / "copy"
    shutil.copytree(story.workdir, workdir)  # leave the shared work directory as it is
    record = run_pipeline(tiny("train-repr.epochs=3"), workdir, only="train-repr", progress=False,
                          echo=lambda *_: None)
    train = record["stages"][0]
    assert record["status"] == "ok" and train["status"] == "ran"
    assert train["figures"]["resumed_from_epoch"] == 2 and train["figures"]["epochs"] == 3
    assert len((Path(train["output"]["path"]) / "metrics.jsonl").read_text().splitlines()) == 3


def test_policy_eval_perturbations_are_validated():
    from pipelines.stages import PolicyEvalConfig

    assert PolicyEvalConfig(occlude=(40, 80), push_step=60, push_force_n=30.0).occlude == (40, 80)
    with pytest.raises(ValueError, match="occlude"):
        PolicyEvalConfig(occlude=(80, 40))
    with pytest.raises(ValueError, match="push_step and push_force_n"):
        PolicyEvalConfig(push_step=60)


def test_compare_tabulates_the_run_policies_from_their_records(story, tmp_path, capsys):
    from pipelines.cli import main
    import numpy as np

    from vtrl.experiments import CompareError, compare

    out = tmp_path / "cmp"
    result = compare(story.workdir, out)
    [arm] = result["arms"]
    policy_dir = Path(runner.latest_manifest(story.workdir, "train-policy")["output"]["path"])
    episodes = [json.loads(line) for line in (policy_dir / "episodes.jsonl").read_text().splitlines()]
    ev = json.loads(Path(runner.latest_manifest(story.workdir, "eval")["output"]["path"]).read_text())["overall"]
    assert arm["stage"] == "train-policy" and arm["encoder_stage"] == "train-repr"
    assert arm["budget"]["episodes"] == len(episodes)
    assert arm["train_last50_reward_percent"] == pytest.approx(np.mean([e["reward_percent"] for e in episodes[-50:]]))
    assert {k: arm["eval"][k] for k in ("completed", "inserted", "touched", "failed")} == \
        {k: ev[k] for k in ("completed", "inserted", "touched", "failed")}
    assert sum(arm["eval"][k] for k in ("completed", "inserted", "touched", "failed")) == arm["eval"]["episodes"]
    repr_eval = runner.latest_manifest(story.workdir, "eval-repr")["figures"]
    assert arm["repr_eval"]["contact_accuracy"] == repr_eval["contact_accuracy"]
    text = (out / "comparison.md").read_text()
    assert "| train-policy | rgb+depth+ft+proprio (poe, z 16) |" in text and "about 77 % completed" in text
    row = next(line for line in text.splitlines() if line.startswith("| train-policy |")).split(" | ")
    n = arm["eval"]["episodes"]
    assert [cell.split(" ")[0] for cell in row[-5:-1]] == [f"{ev[k]}/{n}" for k in ("completed", "inserted",
                                                                                      "touched", "failed")]
    assert arm["dataset"]["immutable_id"] in text
    stored = (out / "comparison.json").read_text()  # records name no path of this machine
    assert str(story.workdir.parent) not in stored and str(story.workdir.parent) not in text
    record = json.loads(stored)
    assert record["run_dir"] == f"<outside the repository>/{story.workdir.name}"
    assert record["arms"][0]["policy_dir"].startswith(record["run_dir"] + "/stages/train-policy/")
    assert record["code_version"]["git_commit"] and "git_dirty" in record["code_version"]
    for png in ("training_curves.png", "outcomes.png"):
        assert (out / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "Every evaluation" not in text and not (out / "evaluations.png").exists()  # one plain eval only
    assert main(["compare", str(story.workdir), "--out", str(tmp_path / "cli")]) == 0
    assert "train-policy" in capsys.readouterr().out
    with pytest.raises(CompareError, match="not a `vt run` work directory"):
        compare(tmp_path, tmp_path / "x")


ON_POLICY = [  # the DAgger-style round: the story's policy explores, its episodes join the data, probed on its states
    {"name": "collect-on", "kind": "collect", "inputs": {"policy": "train-policy"},
     "config": {"policy": "explore", "pegs": ["square"], "episodes": 2, "seed": 5, "max_steps": 12,
                "image_size": 32, "explore_steps": [4, 4]}},
    {"name": "merge-on", "kind": "merge", "inputs": {"dataset": "push", "add": "collect-on"},
     "config": {"contact": {"on_force": 2.5}}},
    {"name": "probe-on", "kind": "probe", "inputs": {"model": "train-repr", "policy": "train-policy"},
     "config": {"episodes": 4, "steps": 6}},
]


def test_optional_inputs_are_used_only_when_the_spec_names_them():
    spec = json.loads(json.dumps(TINY))
    spec["stages"] += [{"name": "probe", "config": {"episodes": 4}}, {"name": "collect-2", "kind": "collect"}]
    built = {s.name: s for s in spec_from_dict(spec, path="t.yaml").stages}
    assert set(built["probe"].inputs) == {"model"} and built["probe"].inputs["model"].stage == "train-repr"
    assert built["collect-2"].inputs == {}  # a train-policy stage before it is not picked up
    spec["stages"] = TINY["stages"] + ON_POLICY
    built = {s.name: s for s in spec_from_dict(spec, path="t.yaml").stages}
    assert built["collect-on"].inputs["policy"].stage == "train-policy"
    assert {k: v.stage for k, v in built["merge-on"].inputs.items()} == {"dataset": "push", "add": "collect-on"}


@pytest.mark.parametrize("edit, expected", [
    (lambda c: c.update(policy="mixed"), "collect-on.config.policy: the policy input drives the explore policy's"),
    (lambda c: c.update(explore_with="/somewhere"), "collect-on.config.explore_with: the stage's policy input "
                                                    "already names the explorer"),
])
def test_a_collect_stage_with_a_policy_input_must_explore(edit, expected):
    spec = json.loads(json.dumps(TINY))
    spec["stages"] += json.loads(json.dumps(ON_POLICY[:1]))
    edit(spec["stages"][-1]["config"])
    with pytest.raises(SpecError, match=re.escape(expected)):
        spec_from_dict(spec, path="t.yaml")


def _run_in_story(story, extra_stages: list[dict]) -> dict:
    """The story's spec plus `extra_stages`, run in its work directory (its earlier stages are skipped)."""
    spec = json.loads(json.dumps(TINY))
    spec["stages"] += json.loads(json.dumps(extra_stages))
    mp = pytest.MonkeyPatch()
    mp.setenv("VT_HOME", str(story.workdir.parent.parent / "home"))
    mp.chdir(story.workdir.parent.parent)
    try:
        return run_pipeline(spec_from_dict(spec, path="tiny.yaml"), progress=False, echo=lambda *_: None)
    finally:
        mp.undo()


def test_an_on_policy_round_collects_with_the_policy_merges_and_probes_on_its_states(story):
    """collect with a policy input records that policy's weights; merge appends its episodes to the pushed
    dataset's; the probe with a policy input drives its episodes with it."""
    from vtdata.store import read_info
    from vtrl.policy import read_policy_metadata

    result = _run_in_story(story, ON_POLICY)
    assert {s["stage"] for s in result["stages"] if s["status"] == "ran"} == {"collect-on", "merge-on", "probe-on"}
    out = {name: runner.latest_manifest(story.workdir, name)["output"] for name in
           ("push", "collect-on", "merge-on", "probe-on", "train-policy")}
    weights = read_policy_metadata(out["train-policy"]["path"])["files"]["model.safetensors"]
    collected = read_info(out["collect-on"]["path"])
    assert collected["vt"]["config"]["explore_with_weights"] == weights
    assert collected["total_episodes"] == 2
    pushed, merged = read_info(out["push"]["path"]), read_info(out["merge-on"]["path"])
    assert merged["total_episodes"] == pushed["total_episodes"] + 2 == 5
    assert merged["total_frames"] == pushed["total_frames"] + collected["total_frames"]
    assert merged["vt"]["merged_from"] == [out["push"]["id"], out["collect-on"]["id"]]
    probe = json.loads(Path(out["probe-on"]["path"]).read_text())
    assert probe["policy"] == out["train-policy"]["path"] and probe["episodes"] == 4


def test_a_policy_stage_trains_on_from_a_start_policy_which_stays_as_it_was(story):
    """inputs: {start: STAGE}: the stage copies that policy's checkpoint and trains on to its own episodes; the
    copy's episodes begin with the start's, its record counts two sessions, the start's folder is untouched.
    A config that differs but for the budget, or a budget the start has reached, is refused by name."""
    from vtrl.policy import read_policy_metadata

    base = next(s for s in TINY["stages"] if s["name"] == "train-policy")["config"]

    def on(name, **config):
        return {"name": name, "kind": "train-policy", "inputs": {"model": "train-repr", "start": "train-policy"},
                "config": {**base, **config}}

    start = Path(runner.latest_manifest(story.workdir, "train-policy")["output"]["path"])
    before = {p.name: p.read_bytes() for p in start.iterdir() if p.is_file()}
    done = read_policy_metadata(start)["progress"]["episodes"]
    result = _run_in_story(story, [on("pol-on", episodes=done + 2)])
    ran = [s for s in result["stages"] if s["status"] == "ran"]
    assert [s["stage"] for s in ran] == ["pol-on"] and ran[0]["figures"]["started_from_episodes"] == done
    out = Path(ran[0]["output"]["path"])
    meta = read_policy_metadata(out)
    assert meta["progress"]["episodes"] >= done + 2 and meta["progress"]["sessions"] == 2
    lines = (out / "episodes.jsonl").read_text().splitlines()
    assert lines[:done] == (start / "episodes.jsonl").read_text().splitlines() and len(lines) > done
    assert {p.name: p.read_bytes() for p in start.iterdir() if p.is_file()} == before
    assert read_policy_metadata(start)["progress"]["episodes"] == done

    bad = _run_in_story(story, [on("pol-on-seed", episodes=done + 2, seed=7)])
    assert bad["status"] == "failed" and bad["failed_stage"] == "pol-on-seed"
    assert "pol-on-seed.inputs.start: seed differ(s) from the start policy's config" in bad["error"]
    short = _run_in_story(story, [on("pol-on-short", episodes=done)])
    assert short["status"] == "failed"
    assert f"has trained {done} episodes already" in short["error"]
    assert f"set pol-on-short.config.episodes above {done}" in short["error"]


def test_compare_tables_every_evaluation_of_a_policy_other_pegs_and_perturbations(story, tmp_path):
    """Runs last in this module: two more eval stages of the story's policy (an unseen peg, an occluded
    camera) in its work directory - everything else is skipped - then the comparison lists each per peg,
    and the arm's headline stays the plain evaluation on its own peg."""
    from vtrl.experiments import compare

    result = _run_in_story(story, [
        {"name": "eval-round", "kind": "eval", "inputs": {"policy": "train-policy"},
         "config": {"episodes": 2, "pegs": ["round"], "cross_peg": True}},
        {"name": "eval-occluded", "kind": "eval", "inputs": {"policy": "train-policy"},
         "config": {"episodes": 2, "occlude": [2, 6]}},
        {"name": "eval-fixed", "kind": "eval", "inputs": {"policy": "train-policy"},
         "config": {"episodes": 2, "box_range_mm": 0}},
    ])
    ran = {s["stage"] for s in result["stages"] if s["status"] == "ran"}
    assert ran == {"eval-round", "eval-occluded", "eval-fixed"}
    out = tmp_path / "cmp"
    data = compare(story.workdir, out)
    [arm] = data["arms"]
    assert arm["eval"]["stage"] == "eval"
    by_stage = {e["stage"]: e for e in arm["evaluations"]}
    assert set(by_stage) == {"eval", "eval-round", "eval-occluded", "eval-fixed"}
    assert by_stage["eval-round"]["pegs"] == ["round"] and by_stage["eval-round"]["condition"] == "as trained"
    assert by_stage["eval-occluded"]["condition"] == "camera occluded, steps 2-6"
    # the evaluation's own placement range: named, out of the headline, and a point of the range sweep
    fixed = json.loads(Path(runner.latest_manifest(story.workdir, "eval-fixed")["output"]["path"]).read_text())
    assert fixed["box_range_mm"] == 0
    assert fixed["options"]["box_x_range"][0] == fixed["options"]["box_x_range"][1]  # one placement
    assert by_stage["eval-fixed"]["condition"] == "fixed box" and by_stage["eval-fixed"]["box_range_mm"] == 0
    [sweep] = data["placement_range"]
    assert sweep["stages"] == ["train-policy"]
    assert [(p["box_range_mm"], p["completion_rates"]) for p in sweep["points"]] == [
        (0.0, [by_stage["eval-fixed"]["overall"]["completion_rate"]]),
        (999.0, [arm["eval"]["completion_rate"]])]
    assert (out / "placement_range.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "## Completion against the evaluation's placement range" in (out / "comparison.md").read_text()
    for e in arm["evaluations"]:
        for counts in e["by_peg"].values():
            assert sum(counts[k] for k in ("completed", "inserted", "touched", "failed")) == counts["episodes"]
    text = (out / "comparison.md").read_text()
    rows = [line for line in text.split("## Every evaluation")[1].splitlines() if line.startswith("| train-policy |")]
    assert len(rows) == 4
    assert any("| square | round (unseen) | as trained |" in r for r in rows)
    assert any("| square | square | fixed box |" in r for r in rows)
    assert any("| square | square | camera occluded, steps 2-6 |" in r for r in rows)
    assert (out / "evaluations.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "evaluations.png" in data["files"]
    # --spec: the stages of the named spec, not of the one that ran last (tiny.yaml has no extra evaluations)
    again = compare(story.workdir, tmp_path / "cmp-spec", spec=story.workdir.parent.parent / "tiny.yaml")
    assert {e["stage"] for e in again["arms"][0]["evaluations"]} == {"eval"}
    assert again["run"]["spec"] == data["run"]["spec"] and again["run"]["overrides"] == data["run"]["overrides"]


def test_compare_lists_hole_estimates_and_keeps_on_policy_probes_out_of_the_probe_column(tmp_path):
    from vtrl.experiments import _probes, hole_estimates

    def probe(name, model, policy=None, head=None, started="2026-01-01T00:00:0"):
        path = tmp_path / f"{name}.json"
        result = {"episodes": 40, "steps": 200, "frames": 7000, "mlp": {"xy_error_mm": 17.7},
                  "linear": {"xy_baseline_mm": 49.4}}
        if head:
            result["hole_head"] = head
        path.write_text(json.dumps(result))
        inputs = {"model": {"stage": model}, **({"policy": {"stage": policy}} if policy else {})}
        return {"stage": name, "kind": "probe", "inputs": inputs, "output": {"path": str(path)},
                "started": started + str(len(name) % 10)}

    head = {"xy_error_mm": 56.5, "near_xy_error_mm": 16.6, "contact_xy_error_mm": 31.8}
    manifests = {m["stage"]: m for m in (
        probe("probe-paper", "repr-paper"),
        probe("probe-hole", "repr-hole", head={**head, "xy_error_mm": 11.6}),
        probe("probe-hole-onpolicy", "repr-hole", policy="pol-hole-s0", head=head))}
    probes = _probes(manifests)
    assert set(probes) == {"repr-paper", "repr-hole"} and probes["repr-hole"]["hole_head"]["xy_error_mm"] == 11.6
    rows = {r["stage"]: r for r in hole_estimates(manifests)}
    assert set(rows) == {"probe-hole", "probe-hole-onpolicy"}
    assert rows["probe-hole-onpolicy"]["policy_stage"] == "pol-hole-s0"
    assert rows["probe-hole-onpolicy"]["hole_head"] == head and rows["probe-hole"]["policy_stage"] is None


def test_a_merge_stage_must_name_both_datasets():
    spec = json.loads(json.dumps(TINY))
    spec["stages"].append({"name": "merge-x", "kind": "merge", "inputs": {"add": "push"}})
    with pytest.raises(SpecError, match=r"merge-x.inputs.dataset: merge needs its inputs named \(dataset, add\)"):
        spec_from_dict(spec, path="t.yaml")
