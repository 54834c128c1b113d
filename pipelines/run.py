"""`vt run SPEC`: a pipeline spec (YAML) run stage by stage, skipping what is up to date.

A spec (pipelines/*.yaml) names its stages in order, each with a kind (collect, label, validate, push,
train-repr, eval-repr, train-policy, eval; pipelines/stages.py), a config (the stage's config dataclass,
e.g. vt collect's CollectConfig), a runtime section (how to run it: workers, device; never fingerprinted)
and its inputs (an earlier stage's name, a store reference NAME@VERSION or a folder; by default the
nearest earlier stage that makes the kind of artifact the slot takes)::

    name: demo
    stages:
      - name: collect
        config: {policy: mixed, pegs: [square, round], episodes: 12, seed: 0, max_steps: 80, image_size: 64}
        runtime: {workers: 2}
      - name: validate                 # kind defaults to the name; input: collect's dataset
      - name: push                     # publishes demo@fp-<12 hex> to the local store
      - name: train-repr
        config: {epochs: 2, batch_size: 32, model: {image_size: 64, z_dim: 64}}
      - name: eval-repr                # inputs: train-repr's model, push's dataset

Fingerprint of a stage = sha256 of (its name and kind, the stage class's version, the vt package
version, its validated config minus the fields that change only speed, and the immutable ids of its
inputs). The package version is used rather than the git commit: an edit anywhere in the tree (or a
dirty checkout) would otherwise rerun every stage; bump the package version, or the stage class's
``version``, when a change must rerun existing results. The full code version (commit, dirty flag) is
still recorded in every manifest.

Run state lives in the work directory (default ``runs/<spec name>/``, --workdir to change):

    stages/<stage>/<fingerprint[:16]>/           the stage's outputs for that fingerprint
    stages/<stage>/<fingerprint[:16]>/manifest.json   written last, atomically, once the stage succeeded
    stages/<stage>/latest.json                   the fingerprint of its latest success (for "what changed")
    run.json, history.jsonl, report.md           the latest run, every run, and the human-readable report

A stage is skipped when the manifest of its current fingerprint exists and its output is still there.
Outputs of other fingerprints are kept (switching a parameter back skips again). A failed stage stops the
run; nothing of the earlier stages is touched. Resumable stages (collect, train-repr) keep their folder
after a failure or a kill, and the rerun continues it (train-repr resumes its last epoch checkpoint).
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import fcntl
import hashlib
import json
import os
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

from pipelines import SHIPPED_SPECS
from pipelines import stages as st
from pipelines.stages import Artifact, SpecError, StageContext

SPEC_KEYS = ("name", "description", "stages", "workdir")
STAGE_KEYS = ("name", "kind", "config", "runtime", "inputs", "description")
MANIFEST = "manifest.json"
FORMAT = 1


# --- the spec ----------------------------------------------------------------------------------------------
@dataclass
class InputSpec:
    slot: str
    kind: str  # artifact kind the slot takes
    stage: str | None = None  # an earlier stage's name
    external: str | None = None  # NAME@VERSION or a folder


@dataclass
class StageSpec:
    name: str
    kind: str
    cls: type
    config: Any
    runtime: Any
    inputs: dict[str, InputSpec]
    description: str = ""


@dataclass
class Spec:
    name: str
    path: str | None
    stages: list[StageSpec]
    description: str = ""
    workdir: str | None = None
    overrides: list[str] = field(default_factory=list)

    def stage(self, name: str) -> StageSpec:
        for s in self.stages:
            if s.name == name:
                return s
        raise SpecError(f"no stage {name!r} in {self.name}{st._suggest(name, self.names)}; "
                        f"the stages are: {', '.join(self.names)}")

    @property
    def names(self) -> list[str]:
        return [s.name for s in self.stages]


def find_spec(text: str) -> Path:
    """A spec file: a path, or a bare name looked up as pipelines/<name>.yaml (here, then in the package)."""
    path = Path(text).expanduser()
    if path.is_file():
        return path
    if "/" not in text and not text.endswith((".yaml", ".yml")):
        for folder in (Path("pipelines"), Path(__file__).resolve().parent):
            for ext in (".yaml", ".yml"):
                if (folder / f"{text}{ext}").is_file():
                    return folder / f"{text}{ext}"
    raise SpecError(f"no spec file {text!r}; give a path to a YAML file or one of: {', '.join(SHIPPED_SPECS)}")


def parse_set(item: str) -> tuple[list[str], Any]:
    """'STAGE.a.b=VALUE' -> (['STAGE', 'a', 'b'], VALUE parsed as YAML: 3, 0.5, true, [a, b], text)."""
    import yaml

    key, sep, value = item.partition("=")
    if not sep or not key.strip():
        raise SpecError(f"--set {item!r}: expected STAGE.FIELD=VALUE (e.g. collect.seed=3, "
                        f"train-repr.model.z_dim=64, train-repr.runtime.device=cuda)")
    parts = [p for p in key.strip().split(".")]
    if len(parts) < 2 or not all(parts):
        raise SpecError(f"--set {item!r}: expected STAGE.FIELD=VALUE; {key!r} names no field of a stage")
    try:
        parsed = yaml.safe_load(value) if value.strip() else ""
    except yaml.YAMLError as exc:
        raise SpecError(f"--set {item!r}: the value is not valid YAML ({exc})") from None
    return parts, parsed


def _apply_set(raw_stages: list[dict], item: str) -> None:
    """One --set: STAGE may be a shell-style pattern (`pol-*.episodes=1200`), which sets every matching stage."""
    import fnmatch

    parts, value = parse_set(item)
    names = [s.get("name", s.get("kind")) for s in raw_stages]
    stage_name, path = parts[0], parts[1:]
    if any(c in stage_name for c in "*?["):
        matched = [n for n in names if isinstance(n, str) and fnmatch.fnmatchcase(n, stage_name)]
        if not matched:
            raise SpecError(f"--set {item!r}: the pattern {stage_name!r} matches no stage; the stages are: "
                            f"{', '.join(map(str, names))}")
        for name in matched:
            _apply_set(raw_stages, f"{name}.{item.partition('.')[2]}")
        return
    if stage_name not in names:
        raise SpecError(f"--set {item!r}: no stage {stage_name!r}{st._suggest(stage_name, names)}; "
                        f"the stages are: {', '.join(map(str, names))}")
    entry = raw_stages[names.index(stage_name)]
    section = "config"
    if path[0] in ("runtime", "inputs", "config"):
        section, path = path[0], path[1:]
        if not path:
            raise SpecError(f"--set {item!r}: name a field of {stage_name}.{section}")
    node = entry.setdefault(section, {})
    if node is None:
        node = entry[section] = {}
    for p in path[:-1]:
        child = node.get(p)
        if not isinstance(child, dict):
            child = node[p] = {}
        node = child
    node[path[-1]] = value


def load_spec(path: str | os.PathLike, overrides: list[str] | tuple[str, ...] = ()) -> Spec:
    """Read and validate a spec file; apply --set overrides first. SpecError naming the field otherwise."""
    import yaml

    file = find_spec(str(path))
    try:
        data = yaml.safe_load(file.read_text(encoding="utf-8"))
    except yaml.YAMLError as exc:
        raise SpecError(f"{file}: not valid YAML: {exc}") from None
    return spec_from_dict(data, path=str(file), overrides=overrides)


def spec_from_dict(data: Any, *, path: str | None = None, overrides=()) -> Spec:
    where = path or "spec"
    if not isinstance(data, dict):
        raise SpecError(f"{where}: a spec is a mapping with 'name' and 'stages', got {type(data).__name__}")
    for key in data:
        if key not in SPEC_KEYS:
            raise SpecError(f"{where}: unknown key {key!r}{st._suggest(key, SPEC_KEYS)}; a spec has: "
                            f"{', '.join(SPEC_KEYS)}")
    name = data.get("name") or (Path(path).stem if path else None)
    if not isinstance(name, str) or not name:
        raise SpecError(f"{where}.name: give the spec a name (text)")
    from vtdata.store import parse_ref

    try:
        parse_ref(f"{name}@v")
    except ValueError:
        raise SpecError(f"{where}.name: {name!r} may use letters, digits, '-', '_', '.' only") from None
    raw_stages = data.get("stages")
    if not isinstance(raw_stages, list) or not raw_stages:
        raise SpecError(f"{where}.stages: expected a list of stages, got {raw_stages!r}")
    entries = []
    for i, entry in enumerate(raw_stages):
        if isinstance(entry, str):
            entry = {"name": entry}
        if not isinstance(entry, dict):
            raise SpecError(f"{where}.stages[{i}]: expected a mapping (name, kind, config, runtime, inputs) or a "
                            f"stage name, got {entry!r}")
        entry = json.loads(json.dumps(entry))  # a deep copy (YAML anchors share objects)
        if "name" not in entry and "kind" not in entry:
            raise SpecError(f"{where}.stages[{i}]: give the stage a name (and a kind, if it is not the name)")
        entries.append(entry)
    for item in overrides:
        _apply_set(entries, item)

    built: list[StageSpec] = []
    seen: dict[str, StageSpec] = {}
    for i, entry in enumerate(entries):
        stage_name = entry.get("name", entry.get("kind"))
        label = f"stages[{i}]"
        if not isinstance(stage_name, str) or not stage_name:
            raise SpecError(f"{label}.name: expected text, got {stage_name!r}")
        label = stage_name
        for key in entry:
            if key not in STAGE_KEYS:
                raise SpecError(f"{label}: unknown key {key!r}{st._suggest(key, STAGE_KEYS)}; a stage has: "
                                f"{', '.join(STAGE_KEYS)}")
        if stage_name in seen:
            raise SpecError(f"{label}: two stages are named {stage_name!r}; give each a distinct name (and the "
                            f"same kind)")
        kind = entry.get("kind", stage_name)
        cls = st.stage_class(kind, f"{label}.kind" if "kind" in entry else label)
        why = cls.available()
        if why:
            raise st.NotAvailableError(f"{label}: {why}")
        inputs = _resolve_inputs(cls, entry.get("inputs"), label, built)
        upstream = {slot: (seen[i.stage].config if i.stage else None) for slot, i in inputs.items()}
        config = cls.build(entry.get("config"), f"{label}.config", name, stage_name, upstream)
        runtime = st.build_config(cls.runtime_class(), entry.get("runtime"), f"{label}.runtime")
        spec_stage = StageSpec(stage_name, kind, cls, config, runtime, inputs, str(entry.get("description") or ""))
        built.append(spec_stage)
        seen[stage_name] = spec_stage
    workdir = data.get("workdir")
    if workdir is not None and not isinstance(workdir, str):
        raise SpecError(f"{where}.workdir: expected a folder (text), got {workdir!r}")
    return Spec(name=name, path=path, stages=built, description=str(data.get("description") or "").strip(),
                workdir=workdir, overrides=list(overrides))


def _resolve_inputs(cls, raw: Any, label: str, earlier: list[StageSpec]) -> dict[str, InputSpec]:
    raw = raw or {}
    if not isinstance(raw, dict):
        raise SpecError(f"{label}.inputs: expected a mapping of input -> stage name or NAME@VERSION, got {raw!r}")
    for slot in raw:
        if slot not in cls.inputs:
            raise SpecError(f"{label}.inputs.{slot}: {cls.kind} has no input {slot!r}"
                            f"{st._suggest(slot, cls.inputs)}; its inputs: {', '.join(cls.inputs) or 'none'}")
    names = {s.name: s for s in earlier}
    resolved = {}
    for slot, kind in cls.inputs.items():
        where = f"{label}.inputs.{slot}"
        value = raw.get(slot)
        if value is None and slot in getattr(cls, "optional_inputs", ()):
            continue  # used only when the spec names it
        if value is None and slot in getattr(cls, "explicit_inputs", ()):
            raise SpecError(f"{where}: {cls.kind} needs its inputs named ({', '.join(cls.explicit_inputs)}): set "
                            f"{where} to an earlier stage, a store reference NAME@VERSION or a folder")
        if value is None:
            producers = [s for s in earlier if s.cls.output == kind]
            if not producers:
                raise SpecError(f"{where}: {cls.kind} needs a {kind} and no earlier stage makes one; set "
                                f"{where} to an earlier stage, a store reference NAME@VERSION or a folder")
            resolved[slot] = InputSpec(slot, kind, stage=producers[-1].name)
            continue
        if not isinstance(value, str):
            raise SpecError(f"{where}: expected a stage name, NAME@VERSION or a folder, got {value!r}")
        if value in getattr(cls, "special_inputs", {}).get(slot, ()):
            resolved[slot] = InputSpec(slot, kind, external=value)
        elif value in names:
            if names[value].cls.output != kind:
                raise SpecError(f"{where}: stage {value!r} makes a {names[value].cls.output}, {cls.kind} needs a "
                                f"{kind} here")
            resolved[slot] = InputSpec(slot, kind, stage=value)
        elif "@" in value or "/" in value or Path(value).exists():
            resolved[slot] = InputSpec(slot, kind, external=value)
        else:
            raise SpecError(f"{where}: {value!r} is not an earlier stage{st._suggest(value, names)} (earlier "
                            f"stages: {', '.join(names) or 'none'}), a store reference NAME@VERSION or a folder")
    return resolved


# model inputs that name no checkpoint: the policy baselines (vt train-policy --encoder none / end-to-end)
SPECIAL_MODELS = ("none", "end-to-end")


def external_artifact(spec_input: InputSpec) -> Artifact:
    """The immutable id of an input that no stage of the spec makes: a store version or a folder."""
    text = spec_input.external
    path = Path(text).expanduser()
    if spec_input.kind == "model" and text in SPECIAL_MODELS:
        return Artifact("model", id=text, ref=text)
    if spec_input.kind == "model":
        from vtdata.model_store import ModelStore

        if path.is_dir():
            return Artifact("model", id=st.model_id(path), path=str(path.resolve()))
        folder, digest = ModelStore().resolve(text)
        return Artifact("model", id=st.model_id(Path(folder)), path=str(folder), ref=text)
    if spec_input.kind == "dataset":
        from vtdata.store import LocalStore, content_hash

        if path.is_dir():
            return Artifact("dataset", id=content_hash(path), path=str(path.resolve()))
        folder, digest = LocalStore().resolve(text)
        return Artifact("dataset", id=digest, path=str(folder), ref=text)
    if path.exists():
        return Artifact(spec_input.kind, id=st.file_id(path) if path.is_file() else str(path.resolve()),
                        path=str(path.resolve()))
    raise SpecError(f"input {spec_input.slot}: {text!r} does not exist")


# --- fingerprints and manifests --------------------------------------------------------------------------------
def package_version() -> str:
    from vtdata.provenance import code_version

    return code_version()["package"]


def fingerprint_payload(stage: StageSpec, input_ids: dict[str, str]) -> dict[str, Any]:
    return {"stage": stage.name, "kind": stage.kind, "stage_version": stage.cls.version,
            "package": package_version(), "config": stage.cls.fingerprint_config(stage.config),
            "inputs": dict(sorted(input_ids.items()))}


def fingerprint(payload: dict[str, Any]) -> str:
    return hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()


def stage_root(workdir: Path, name: str) -> Path:
    return workdir / "stages" / name


def stage_dir(workdir: Path, name: str, fp: str) -> Path:
    return stage_root(workdir, name) / fp[:16]


def read_json(path: Path) -> dict | None:
    try:
        return json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None


def write_json_atomic(path: Path, data: Any) -> None:
    """Temporary file, fsync, rename, folder fsync (vtdata.files.atomic_write): a kill or a full disk leaves
    the previous file or the new one, and no temporary file."""
    from vtdata.files import atomic_write

    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write(path, (json.dumps(data, indent=2, default=str) + "\n").encode("utf-8"))


def current_manifest(workdir: Path, stage: StageSpec, fp: str) -> dict | None:
    """The manifest of `stage` at fingerprint `fp`, if the stage succeeded with it and its output is there."""
    manifest = read_json(stage_dir(workdir, stage.name, fp) / MANIFEST)
    if not manifest or manifest.get("fingerprint") != fp:
        return None
    if not stage.cls.output_present(Artifact.from_dict(manifest["output"])):
        return None
    return manifest


def latest_manifest(workdir: Path, name: str) -> dict | None:
    pointer = read_json(stage_root(workdir, name) / "latest.json")
    if not pointer:
        return None
    return read_json(stage_root(workdir, name) / pointer["dir"] / MANIFEST)


def _diff(old: Any, new: Any, prefix: str = "") -> list[str]:
    if isinstance(old, dict) and isinstance(new, dict):
        out = []
        for key in sorted(set(old) | set(new), key=str):
            out += _diff(old.get(key), new.get(key), f"{prefix}{key}.")
        return out
    if old != new:
        return [f"{prefix[:-1]} {_short(old)} -> {_short(new)}"]
    return []


def _short(value: Any) -> str:
    if isinstance(value, str) and value.startswith("sha256:"):
        return value[7:19]
    text = json.dumps(value)
    return text if len(text) <= 40 else text[:37] + "..."


def explain_change(previous: dict | None, payload: dict) -> str:
    """Why a stage reruns, against its latest successful run."""
    if previous is None:
        return "never run"
    old = previous.get("fingerprint_payload") or {}
    reasons = []
    config = _diff(old.get("config"), payload["config"])
    if config:
        reasons.append("config changed: " + ", ".join(config[:4]) + (" ..." if len(config) > 4 else ""))
    inputs = _diff(old.get("inputs"), payload["inputs"])
    if inputs:
        reasons.append("input changed: " + ", ".join(inputs))
    if old.get("package") != payload["package"]:
        reasons.append(f"code version {old.get('package')} -> {payload['package']}")
    if old.get("stage_version") != payload["stage_version"]:
        reasons.append(f"stage version {old.get('stage_version')} -> {payload['stage_version']}")
    return "; ".join(reasons) or "its output is missing"


# --- the plan --------------------------------------------------------------------------------------------------
@dataclass
class PlanItem:
    stage: StageSpec
    selected: bool
    action: str  # skip | run | resume | keep (not selected, up to date) | stale (not selected, not up to date)
    reason: str
    fingerprint: str | None = None
    manifest: dict | None = None

    def to_dict(self) -> dict[str, Any]:
        return {"stage": self.stage.name, "kind": self.stage.kind, "selected": self.selected,
                "action": self.action, "reason": self.reason, "fingerprint": self.fingerprint}


def select(spec: Spec, only: str | None = None, from_: str | None = None, upto: str | None = None) -> list[bool]:
    """Which stages are selected: all; `only` one; `from_` it and every stage after it; `upto` it and every stage
    it needs, directly or through others (those that are up to date are skipped as always)."""
    if sum(x is not None for x in (only, from_, upto)) > 1:
        raise SpecError("--only, --from and --upto cannot be combined: give one of them")
    if upto:
        spec.stage(upto)
        needed = {upto}
        for s in reversed(spec.stages):  # a stage's inputs come before it in the spec
            if s.name in needed:
                needed |= {inp.stage for inp in s.inputs.values() if inp.stage is not None}
        return [s.name in needed for s in spec.stages]
    if only:
        spec.stage(only)
        return [s.name == only for s in spec.stages]
    if from_:
        spec.stage(from_)
        index = spec.names.index(from_)
        return [i >= index for i in range(len(spec.stages))]
    return [True] * len(spec.stages)


def _input_artifacts(stage: StageSpec, outputs: dict[str, Artifact | None],
                     externals: dict[str, Artifact]) -> dict[str, Artifact | None]:
    found = {}
    for slot, inp in stage.inputs.items():
        if inp.stage is not None:
            found[slot] = outputs.get(inp.stage)
        else:
            key = f"{inp.kind}:{inp.external}"
            if key not in externals:
                externals[key] = external_artifact(inp)
            found[slot] = externals[key]
    return found


def compute_plan(spec: Spec, workdir: Path, *, only: str | None = None, from_: str | None = None,
                 upto: str | None = None, force: bool = False) -> list[PlanItem]:
    """What `vt run` would do, stage by stage, given what the work directory holds."""
    selected = select(spec, only, from_, upto)
    outputs: dict[str, Artifact | None] = {}
    externals: dict[str, Artifact] = {}
    plan: list[PlanItem] = []
    for stage, chosen in zip(spec.stages, selected):
        inputs = _input_artifacts(stage, outputs, externals)
        unknown = [slot for slot, art in inputs.items() if art is None]
        if unknown:
            slot = unknown[0]
            producer = stage.inputs[slot].stage
            upstream = next(p for p in plan if p.stage.name == producer)
            outputs[stage.name] = None
            if chosen and upstream.action == "stale":
                raise SpecError(f"{stage.name} needs the {slot} made by {producer!r}, which is not up to date "
                                f"({upstream.reason}) and not selected; run with --upto {stage.name} (it and what "
                                f"it needs) or --from {producer}")
            plan.append(PlanItem(stage, chosen, "run" if chosen else "stale",
                                 f"input {slot} is rebuilt by {producer}"))
            continue
        payload = fingerprint_payload(stage, {slot: art.id for slot, art in inputs.items()})
        fp = fingerprint(payload)
        manifest = current_manifest(workdir, stage, fp)
        if manifest is not None and not (force and chosen):
            outputs[stage.name] = Artifact.from_dict(manifest["output"])
            when = manifest.get("finished", "?")
            plan.append(PlanItem(stage, chosen, "skip" if chosen else "keep",
                                 f"unchanged (fingerprint {fp[:12]}, done {when})", fp, manifest))
            continue
        outputs[stage.name] = None
        if not chosen:
            plan.append(PlanItem(stage, False, "stale", explain_change(latest_manifest(workdir, stage.name), payload),
                                 fp))
            continue
        reason = "--force" if manifest is not None else explain_change(latest_manifest(workdir, stage.name), payload)
        partial = None
        if stage.cls.resumable and not force:
            partial = stage.cls.describe_partial(stage_dir(workdir, stage.name, fp), stage.config)
        if partial:
            plan.append(PlanItem(stage, True, "resume", f"continues an interrupted run: {partial}", fp))
        else:
            plan.append(PlanItem(stage, True, "run", reason, fp))
    return plan


def format_plan(spec: Spec, workdir: Path, plan: list[PlanItem]) -> str:
    width = max(len(p.stage.name) for p in plan)
    lines = [f"plan for {spec.name} ({spec.path or 'spec'}), work directory {workdir}:"]
    for p in plan:
        shown = {"keep": "keep", "stale": "-"}.get(p.action, p.action)
        note = p.reason if p.selected else f"not selected; {p.reason}"
        lines.append(f"  {p.stage.name:<{width}}  {shown:<6}  {note}")
    counts = {a: sum(p.action == a for p in plan if p.selected) for a in ("run", "resume", "skip")}
    lines.append(f"{counts['run']} to run, {counts['resume']} to resume, {counts['skip']} to skip")
    if any(p.reason.startswith("input ") and " is rebuilt by " in p.reason for p in plan):
        lines.append("(a stage whose input is rebuilt is still skipped if that input comes out identical)")
    return "\n".join(lines)


# --- running ---------------------------------------------------------------------------------------------------
def default_workdir(spec: Spec) -> Path:
    return Path(spec.workdir).expanduser() if spec.workdir else Path("runs") / spec.name


def _now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).replace(microsecond=0).isoformat().replace("+00:00", "Z")


@contextlib.contextmanager
def _locked(workdir: Path):
    workdir.mkdir(parents=True, exist_ok=True)
    with open(workdir / ".lock", "a+") as handle:
        try:
            fcntl.flock(handle.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise SpecError(f"another `vt run` is using {workdir}; wait for it or pass another --workdir") from None
        try:
            yield
        finally:
            fcntl.flock(handle.fileno(), fcntl.LOCK_UN)


def _rel(path: str | None, base: Path) -> str | None:
    if path is None:
        return None
    try:
        return os.path.relpath(Path(path).resolve(), base.resolve())
    except ValueError:
        return str(path)


def format_figures(figures: dict[str, Any], limit: int = 6) -> str:
    parts = []
    for key, value in list(figures.items())[:limit]:
        if isinstance(value, dict):
            value = "/".join(f"{k} {v}" for k, v in value.items())
        elif isinstance(value, list):
            value = ",".join(map(str, value)) or "none"
        elif isinstance(value, float):
            value = f"{value:g}"
        parts.append(f"{key} {value}")
    return ", ".join(parts)


def run_pipeline(spec: Spec, workdir: Path | None = None, *, only: str | None = None, from_: str | None = None,
                 upto: str | None = None, force: bool = False, dry_run: bool = False, progress: bool = True,
                 echo: Callable[[str], None] = print) -> dict[str, Any]:
    """Run (or with dry_run, plan) the spec; returns the run record. Never raises for a failed stage: the
    record says "status": "failed" with the error (SpecError for a spec that cannot run at all)."""
    workdir = (Path(workdir).expanduser() if workdir is not None else default_workdir(spec)).absolute()
    plan = compute_plan(spec, workdir, only=only, from_=from_, upto=upto, force=force)
    echo(format_plan(spec, workdir, plan))
    record: dict[str, Any] = {"spec": spec.name, "spec_path": spec.path, "workdir": str(workdir),
                              "overrides": spec.overrides, "only": only, "from": from_, "force": force,
                              "plan": [p.to_dict() for p in plan]}
    if upto is not None:  # recorded only when given (earlier records have no such key)
        record["upto"] = upto
    if dry_run:
        record["status"] = "dry-run"
        return record
    with _locked(workdir), _sigterm_interrupts():
        return _execute(spec, workdir, plan, record, force=force, progress=progress, echo=echo)


@contextlib.contextmanager
def _sigterm_interrupts():
    """`kill PID` (SIGTERM) behaves like Ctrl-C: the stage stops cleanly and run.json says interrupted."""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum, frame):
        raise KeyboardInterrupt(f"signal {signum}")

    previous = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def _execute(spec, workdir, plan, record, *, force, progress, echo) -> dict[str, Any]:
    from vtdata.provenance import code_version

    started = time.perf_counter()
    record.update(status="running", started=_now(), code_version=code_version(), stages=[])
    outputs: dict[str, Artifact | None] = {}
    manifests: dict[str, dict] = {}
    externals: dict[str, Artifact] = {}

    def save():
        record["seconds"] = round(time.perf_counter() - started, 1)
        write_json_atomic(workdir / "run.json", record)

    for item in plan:
        stage = item.stage
        if not item.selected:
            if item.manifest is not None:
                outputs[stage.name] = Artifact.from_dict(item.manifest["output"])
                manifests[stage.name] = item.manifest
            continue
        inputs = _input_artifacts(stage, outputs, externals)
        missing = [slot for slot, art in inputs.items() if art is None]
        if missing:  # cannot happen after compute_plan's checks, unless an upstream stage failed
            raise SpecError(f"{stage.name}: input {missing[0]} is not available")
        payload = fingerprint_payload(stage, {slot: art.id for slot, art in inputs.items()})
        fp = fingerprint(payload)
        entry = {"stage": stage.name, "kind": stage.kind, "fingerprint": fp}
        record["stages"].append(entry)
        manifest = None if force else current_manifest(workdir, stage, fp)
        if manifest is not None:
            entry.update(status="skipped", reason=f"unchanged (fingerprint {fp[:12]})",
                         figures=manifest.get("figures", {}), seconds=None, seconds_when_ran=manifest.get("seconds"),
                         manifest=str(stage_dir(workdir, stage.name, fp) / MANIFEST))
            echo(f"-- {stage.name}: skipped, unchanged (fingerprint {fp[:12]}, done {manifest.get('finished')})")
            outputs[stage.name] = Artifact.from_dict(manifest["output"])
            manifests[stage.name] = manifest
            save()
            continue
        out_dir = stage_dir(workdir, stage.name, fp)
        previous = latest_manifest(workdir, stage.name)
        partial = stage.cls.describe_partial(out_dir, stage.config) if stage.cls.resumable and not force else None
        if out_dir.exists() and (force or not stage.cls.resumable):
            st.clear_dir(out_dir)  # a non-resumable stage starts over
        out_dir.mkdir(parents=True, exist_ok=True)
        why = partial if partial else explain_change(previous, payload)
        echo(f"-- {stage.name} ({stage.kind}): {'resume' if partial else 'run'}, {why}")
        write_json_atomic(out_dir / "stage.json", {"stage": stage.name, "fingerprint": fp, "started": _now(),
                                                   "fingerprint_payload": payload})
        entry.update(status="running", started=_now(), reason=why)
        save()
        ctx = StageContext(name=stage.name, spec_name=spec.name, config=stage.config, runtime=stage.runtime,
                           inputs=inputs, out_dir=out_dir, fingerprint=fp, payload=payload, progress=progress,
                           log=echo)
        t0 = time.perf_counter()
        try:
            result = stage.cls().run(ctx)
        except KeyboardInterrupt:
            entry.update(status="interrupted", seconds=round(time.perf_counter() - t0, 1))
            record.update(status="interrupted", finished=_now(), failed_stage=stage.name)
            save()
            _append_history(workdir, record)
            echo(f"-- {stage.name}: interrupted; rerun `vt run` to continue"
                 + (" (it resumes this stage)" if stage.cls.resumable else ""))
            raise
        except Exception as exc:
            from vtdata.files import io_problem

            seconds = round(time.perf_counter() - t0, 1)
            error = f"{type(exc).__name__}: {exc}"
            with contextlib.suppress(OSError):  # best effort: the disk may be the problem
                (out_dir / "error.txt").write_text(traceback.format_exc())
            entry.update(status="failed", seconds=seconds, error=error)
            record.update(status="failed", finished=_now(), failed_stage=stage.name, error=f"{stage.name}: {error}")
            if io_problem(exc):
                record["io_error"] = io_problem(exc)
            save()
            echo(f"-- {stage.name}: FAILED after {seconds:.1f} s: {error}")
            echo(f"   earlier stages' outputs are kept; traceback in {out_dir / 'error.txt'}; fix and rerun "
                 f"`vt run` to continue from {stage.name}")
            break
        seconds = round(time.perf_counter() - t0, 1)
        input_records = {}
        for slot, art in inputs.items():
            inp = stage.inputs[slot]
            rec = {"artifact": art.to_dict()}
            if inp.stage is not None:
                rec["stage"] = inp.stage
                up = manifests.get(inp.stage)
                if up is not None:
                    rec["manifest"] = str(stage_dir(workdir, inp.stage, up["fingerprint"]).resolve() / MANIFEST)
            else:
                rec["external"] = inp.external
            input_records[slot] = rec
        manifest = {
            "format": FORMAT,
            "spec": spec.name,
            "spec_path": str(Path(spec.path).resolve()) if spec.path else None,
            "stage": stage.name,
            "kind": stage.kind,
            "fingerprint": fp,
            "fingerprint_payload": payload,
            "config": st.config_to_dict(stage.config),
            "runtime": st.config_to_dict(stage.runtime),
            "inputs": input_records,
            "output": result.artifact.to_dict(),
            "code_version": code_version(),
            "started": entry["started"],
            "finished": _now(),
            "seconds": seconds,
            "figures": result.figures,
            "files": {k: _rel(v, out_dir) for k, v in result.files.items()},
            "details": result.details,
        }
        write_json_atomic(out_dir / MANIFEST, manifest)  # the commit point
        write_json_atomic(stage_root(workdir, stage.name) / "latest.json",
                          {"fingerprint": fp, "dir": out_dir.name, "finished": manifest["finished"]})
        from pipelines import lineage

        lineage.index_manifest(out_dir / MANIFEST, manifest)
        outputs[stage.name] = result.artifact
        manifests[stage.name] = manifest
        entry.update(status="ran", seconds=seconds, figures=result.figures,
                     manifest=str(out_dir / MANIFEST), output=result.artifact.to_dict())
        echo(f"-- {stage.name}: done in {seconds:.1f} s: {format_figures(result.figures)}")
        save()
    else:
        record["status"] = "ok"
    record["finished"] = _now()
    record["seconds"] = round(time.perf_counter() - started, 1)
    final = next((manifests[s.name] for s in reversed(spec.stages) if s.name in manifests), None)
    if final is not None:
        record["final"] = {"stage": final["stage"], "output": final["output"],
                           "manifest": str(stage_dir(workdir, final["stage"], final["fingerprint"]) / MANIFEST)}
    record["report"] = str(write_report(spec, workdir, record, manifests))
    save()
    _append_history(workdir, record)
    echo(format_summary(record))
    return record


def _append_history(workdir: Path, record: dict) -> None:
    with open(workdir / "history.jsonl", "a", encoding="utf-8") as handle:
        handle.write(json.dumps({k: record.get(k) for k in ("spec", "started", "finished", "status", "seconds",
                                                             "overrides", "failed_stage", "error")}) + "\n")


def format_summary(record: dict[str, Any]) -> str:
    rows = record.get("stages", [])
    counts = {s: sum(r["status"] == s for r in rows) for s in ("ran", "skipped", "failed")}
    lines = [f"vt run {record['spec']}: {record['status']}, {counts['ran']} ran, {counts['skipped']} skipped"
             + (f", 1 failed ({record.get('failed_stage')})" if counts["failed"] else "")
             + f" in {record.get('seconds', 0):.1f} s"]
    if rows:
        width = max(len(r["stage"]) for r in rows)
        for r in rows:
            secs = r.get("seconds")
            shown = f"{secs:7.1f} s" if isinstance(secs, (int, float)) else "        "
            status = r["status"]
            text = r.get("error") if status == "failed" else format_figures(r.get("figures") or {}, 8)
            lines.append(f"  {r['stage']:<{width}}  {status:<8} {shown}  {text}")
    if record.get("report"):
        lines.append(f"report: {record['report']}")
    return "\n".join(lines)


# --- the report ------------------------------------------------------------------------------------------------
def write_report(spec: Spec, workdir: Path, record: dict, manifests: dict[str, dict]) -> Path:
    from pipelines import lineage

    path = workdir / "report.md"
    lines = [f"# vt run: {spec.name}", ""]
    if spec.description:
        lines += [spec.description, ""]
    code = record.get("code_version") or {}
    lines += [f"- spec: `{spec.path}`" + (f" with `--set {' '.join(spec.overrides)}`" if spec.overrides else ""),
              f"- run: {record.get('started')} to {record.get('finished')}, status **{record['status']}**, "
              f"{record.get('seconds', 0):.1f} s",
              f"- code: vt {code.get('package')}, git {str(code.get('git_commit'))[:12]}"
              + (" (uncommitted changes)" if code.get("git_dirty") else ""),
              f"- work directory: `{workdir}`", ""]
    lines += ["| stage | kind | status | seconds | figures |", "|---|---|---|---|---|"]
    for r in record.get("stages", []):
        text = r.get("error") if r["status"] == "failed" else format_figures(r.get("figures") or {}, 10)
        secs = r.get("seconds")
        lines.append(f"| {r['stage']} | {r['kind']} | {r['status']} | "
                     f"{secs if secs is not None else ''} | {str(text).replace('|', '/')} |")
    lines.append("")
    for s in spec.stages:
        m = manifests.get(s.name)
        if m is None:
            continue
        here = stage_dir(workdir, s.name, m["fingerprint"])
        out = m["output"]
        where = out.get("ref") or _rel(out.get("path"), workdir)
        lines += [f"## {s.name} ({s.kind})", "",
                  f"fingerprint `{m['fingerprint'][:16]}`, done {m.get('finished')} in {m.get('seconds')} s; output: "
                  f"{out['kind']} `{where}` (`{out['id'][:19]}`)", ""]
        if m.get("figures"):
            lines += ["| figure | value |", "|---|---|"]
            for k, v in m["figures"].items():
                lines.append(f"| {k} | {format_figures({'': v}).strip()} |")
            lines.append("")
        config = m.get("config")
        if config:
            import yaml

            lines += ["<details><summary>config</summary>", "", "```yaml",
                      yaml.safe_dump(config, sort_keys=False).rstrip(), "```", "", "</details>", ""]
        for name, rel in (m.get("files") or {}).items():
            lines += [f"![{s.name}: {name}]({_rel(str(here / rel), workdir)})", ""]
    final = record.get("final")
    if final:
        try:
            text = lineage.format_chain(lineage.chain(Path(final["manifest"])))
            lines += ["## Lineage of the final artifact", "", "```", text, "```", ""]
        except Exception as exc:  # the report is best effort
            lines += [f"(lineage unavailable: {exc})", ""]
    path.write_text("\n".join(lines), encoding="utf-8")
    return path
