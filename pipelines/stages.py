"""The stages of a `vt run` pipeline: one small class per stage kind, in a registry.

A stage kind declares its config (a frozen dataclass, validated on construction, the same type the
matching `vt` subcommand builds: ``CollectConfig``, ``TrainConfig`` with its ``ModelConfig``, ...), an
optional runtime config (how to run it: workers, device; not part of the fingerprint, so changing it
reruns nothing), the kinds of artifact it takes and the kind it makes, and ``run(ctx)``. Adding a stage::

    @register
    class Smooth(Stage):
        kind = "smooth"                            # the name a spec uses
        config_type = "mypkg.smooth:SmoothConfig"  # "module:Class" (imported when a spec uses the stage)
        inputs = {"dataset": "dataset"}            # input slot -> artifact kind
        output = "dataset"                         # artifact kind it makes
        help = "one line for `vt run --help` and the docs"

        def run(self, ctx: StageContext) -> StageResult:
            out = ctx.out_dir / "dataset"
            ...                                    # write the output into ctx.out_dir
            return StageResult(Artifact("dataset", id=content_hash(out), path=str(out)),
                               figures={"frames": 123})

Artifacts are plain records: kind ("dataset", "model", "eval", "policy"), an immutable id (a content
hash), and a path and/or a store reference (``NAME@VERSION``). A stage's fingerprint is computed by the
runner (pipelines/run.py) from its kind and name, its validated config, the package version and the
immutable ids of its inputs.

Stage kinds whose code may be missing from a checkout (``train-policy`` and ``eval``: the TRPO policy in
vtrl/policy.py) probe for their module with importlib (``_NeedsModule``): a spec that uses them where the
module is missing is refused with a clear "not available yet" message, any other spec runs.
``_NotYet`` is the placeholder for a stage kind that has no implementation at all yet.
"""

from __future__ import annotations

import dataclasses
import difflib
import hashlib
import importlib
import importlib.util
import json
import shutil
import sys
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, ClassVar

from vtdata.labels import AlignmentParams, ContactParams


class SpecError(ValueError):
    """A pipeline spec (or --set, or a CLI flag) that does not validate; the message names the field."""


class StageError(RuntimeError):
    """A stage that ran and failed (e.g. a dataset that fails validation)."""


class NotAvailableError(SpecError):
    """A stage kind whose code is not in this checkout yet."""


# --- artifacts and results ---------------------------------------------------------------------------
@dataclass
class Artifact:
    """What a stage makes: kind, immutable id (content hash), and where it is (path and/or store ref)."""

    kind: str
    id: str
    path: str | None = None
    ref: str | None = None

    def to_dict(self) -> dict[str, Any]:
        return {k: v for k, v in dataclasses.asdict(self).items() if v is not None}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "Artifact":
        return cls(kind=d["kind"], id=d["id"], path=d.get("path"), ref=d.get("ref"))

    @property
    def locator(self) -> str:
        """What a library function takes: the store reference if there is one, else the path."""
        return self.ref or self.path or self.id


@dataclass
class StageResult:
    """``figures``: a few numbers for the summary; ``files``: name -> path of pictures for the report;
    ``details``: anything else worth keeping in the manifest (JSON-able)."""

    artifact: Artifact
    figures: dict[str, Any] = field(default_factory=dict)
    files: dict[str, str] = field(default_factory=dict)
    details: dict[str, Any] = field(default_factory=dict)


@dataclass
class StageContext:
    name: str  # the stage's name in the spec
    spec_name: str
    config: Any  # the validated config dataclass
    runtime: Any  # the validated runtime dataclass
    inputs: dict[str, Artifact]
    out_dir: Path  # this fingerprint's folder: kept across a failed run for resumable stages
    fingerprint: str
    payload: dict = field(default_factory=dict)  # what the fingerprint hashes (config, inputs, versions)
    progress: bool = True
    log: Callable[[str], None] = print


# --- configs: dict -> validated dataclass ----------------------------------------------------------------
def load_object(path: str):
    module, _, name = path.partition(":")
    return getattr(importlib.import_module(module), name)


def _suggest(word: str, choices) -> str:
    close = difflib.get_close_matches(str(word), list(choices), n=1, cutoff=0.6)
    return f" (did you mean {close[0]!r}?)" if close else ""


def _describe(value: Any) -> str:
    return repr(value)


def _convert(tp: Any, value: Any, where: str) -> Any:
    """`value` (from YAML or --set) as type `tp`, or SpecError naming `where`."""
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        args = typing.get_args(tp)
        if value is None and type(None) in args:
            return None
        errors = []
        for arg in args:
            if arg is type(None):
                continue
            try:
                return _convert(arg, value, where)
            except SpecError as exc:
                errors.append(str(exc))
        raise SpecError(errors[0] if len(errors) == 1 else
                        f"{where}: expected {' or '.join(_type_name(a) for a in args)}, got {_describe(value)}")
    if dataclasses.is_dataclass(tp):
        if isinstance(value, tp):
            return value
        return build_config(tp, value, where)
    if tp is Any or tp is None:
        return value
    if tp is bool:
        if isinstance(value, bool):
            return value
        raise SpecError(f"{where}: expected true or false, got {_describe(value)}")
    if tp is int:
        if isinstance(value, int) and not isinstance(value, bool):
            return value
        raise SpecError(f"{where}: expected a whole number, got {_describe(value)}")
    if tp is float:
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            return float(value)  # 1 and 1.0 must fingerprint alike
        if isinstance(value, str):  # PyYAML reads 1e-4 (no dot) as text
            try:
                return float(value)
            except ValueError:
                pass
        raise SpecError(f"{where}: expected a number, got {_describe(value)}")
    if tp is str:
        if isinstance(value, str):
            return value
        raise SpecError(f"{where}: expected text, got {_describe(value)} (quote it in YAML: '{value}')")
    if origin in (tuple, list):
        args = typing.get_args(tp)
        item = args[0] if args else Any
        if isinstance(value, str):
            value = [v.strip() for v in value.split(",") if v.strip()]
        if not isinstance(value, (list, tuple)):
            raise SpecError(f"{where}: expected a list, got {_describe(value)}")
        items = [_convert(item, v, f"{where}[{i}]") for i, v in enumerate(value)]
        return tuple(items) if origin is tuple else items
    if origin is dict or tp is dict:
        if not isinstance(value, dict):
            raise SpecError(f"{where}: expected a mapping, got {_describe(value)}")
        return dict(value)
    return value


def _type_name(tp) -> str:
    return {int: "a whole number", float: "a number", str: "text", bool: "true/false",
            type(None): "null"}.get(tp, getattr(tp, "__name__", str(tp)))


def config_fields(cls) -> dict[str, Any]:
    """name -> resolved type of the init fields of a config dataclass."""
    hints = typing.get_type_hints(cls)
    return {f.name: hints.get(f.name, Any) for f in dataclasses.fields(cls) if f.init}


def build_config(cls, data: Any, where: str):
    """An instance of the config dataclass `cls` from a mapping (missing fields take their defaults).

    Unknown fields, values of the wrong type and values the dataclass itself refuses raise SpecError,
    whose message starts with the dotted name of the field, e.g. ``train-repr.config.model.z_dim: ...``.
    """
    if data is None:
        data = {}
    if isinstance(data, cls):
        return data
    if not isinstance(data, dict):
        raise SpecError(f"{where}: expected a mapping of {cls.__name__} fields, got {_describe(data)}")
    fields = config_fields(cls)
    kwargs = {}
    for key, value in data.items():
        if key not in fields:
            raise SpecError(f"{where}.{key}: unknown field of {cls.__name__}{_suggest(key, fields)} "
                            f"(fields: {', '.join(fields)})")
        kwargs[key] = _convert(fields[key], value, f"{where}.{key}")
    try:
        return cls(**kwargs)
    except (ValueError, TypeError) as exc:
        raise SpecError(f"{where}{_blame(cls, kwargs, exc)}: {exc}") from None


def _blame(cls, kwargs: dict, exc: Exception) -> str:
    """'.field' for the field a dataclass's ValueError is about ('' when it cannot be told)."""
    message = str(exc)
    fields = list(config_fields(cls))
    for name in sorted(fields, key=len, reverse=True):
        if message.startswith(name + " ") or message.startswith(name + ":") or message.startswith(name + "="):
            return f".{name}"
    implicated = []
    for key in kwargs:  # which given value, put back to its default, makes the config valid?
        try:
            cls(**{k: v for k, v in kwargs.items() if k != key})
            implicated.append(key)
        except (ValueError, TypeError):
            pass
    if len(implicated) == 1:
        return f".{implicated[0]}"
    if implicated:
        return f".{{{','.join(implicated)}}}"
    named = [n for n in fields if n in message.replace("(", " ").replace(",", " ").split()]
    return f".{named[0]}" if len(named) == 1 else ""


def config_to_dict(config: Any) -> Any:
    """A config dataclass as plain JSON (its own to_dict when it has one; tuples as lists)."""
    if config is None:
        return None
    if hasattr(config, "to_dict"):
        return json.loads(json.dumps(config.to_dict()))
    if dataclasses.is_dataclass(config):
        return json.loads(json.dumps(dataclasses.asdict(config)))
    return json.loads(json.dumps(config))


# --- the registry --------------------------------------------------------------------------------------------
REGISTRY: dict[str, type["Stage"]] = {}


def register(cls: type["Stage"]) -> type["Stage"]:
    if cls.kind in REGISTRY:
        raise ValueError(f"stage kind {cls.kind!r} is registered twice")
    REGISTRY[cls.kind] = cls
    return cls


def stage_class(kind: str, where: str = "stage") -> type["Stage"]:
    if kind not in REGISTRY:
        raise SpecError(f"{where}: unknown stage kind {kind!r}{_suggest(kind, REGISTRY)}; "
                        f"the kinds are: {', '.join(REGISTRY)}")
    return REGISTRY[kind]


@dataclass(frozen=True)
class NoRuntime:
    """This stage has no runtime options."""


class Stage:
    kind: ClassVar[str]
    help: ClassVar[str] = ""
    config_type: ClassVar[str | type | None] = None  # None: a free mapping (placeholders)
    runtime_type: ClassVar[str | type] = NoRuntime
    inputs: ClassVar[dict[str, str]] = {}
    optional_inputs: ClassVar[tuple[str, ...]] = ()  # slots used only when the spec names them
    explicit_inputs: ClassVar[tuple[str, ...]] = ()  # slots the spec must name (no earlier stage by default)
    output: ClassVar[str] = "dataset"
    resumable: ClassVar[bool] = False  # True: a failed run's folder is kept and the rerun continues it
    unfingerprinted: ClassVar[tuple[str, ...]] = ()  # config fields that change how fast, not what
    version: ClassVar[int] = 1  # bump when the stage's code changes what it makes: reruns it everywhere
    figure_names: ClassVar[dict[str, str]] = {}

    @classmethod
    def available(cls) -> str | None:
        """None when the stage can run here, else why not."""
        return None

    @classmethod
    def config_class(cls):
        return load_object(cls.config_type) if isinstance(cls.config_type, str) else cls.config_type

    @classmethod
    def runtime_class(cls):
        return load_object(cls.runtime_type) if isinstance(cls.runtime_type, str) else cls.runtime_type

    @classmethod
    def defaults(cls, spec_name: str, stage_name: str, upstream: dict[str, Any]) -> dict[str, Any]:
        """Config values that depend on the spec (below the spec's own values). `upstream`: input slot -> the
        validated config of the earlier stage that feeds it (None for an input from outside the spec)."""
        return {}

    @classmethod
    def build(cls, raw: Any, where: str, spec_name: str, stage_name: str, upstream: dict[str, Any] | None = None):
        config_cls = cls.config_class()
        if config_cls is None:
            if raw is not None and not isinstance(raw, dict):
                raise SpecError(f"{where}: expected a mapping, got {_describe(raw)}")
            return dict(raw or {})
        if isinstance(raw, dict) or raw is None:
            raw = {**cls.defaults(spec_name, stage_name, upstream or {}), **(raw or {})}
        return build_config(config_cls, raw, where)

    @classmethod
    def fingerprint_config(cls, config: Any) -> Any:
        d = config_to_dict(config)
        for dotted in cls.unfingerprinted:
            node = d
            *parents, last = dotted.split(".")
            for p in parents:
                node = node.get(p, {}) if isinstance(node, dict) else {}
            if isinstance(node, dict):
                node.pop(last, None)
        return d

    @classmethod
    def describe_partial(cls, out_dir: Path, config: Any) -> str | None:
        """For resumable stages: what an interrupted run left in out_dir, e.g. 'checkpoint at epoch 1/3'."""
        return None

    @classmethod
    def output_present(cls, artifact: Artifact) -> bool:
        """Whether a recorded output still exists (a skipped stage's output is used downstream)."""
        if artifact.ref:
            try:
                from vtdata.store import LocalStore

                _, digest = LocalStore().resolve(artifact.ref)
                return digest == artifact.id
            except Exception:
                return False
        return artifact.path is None or Path(artifact.path).exists()

    def run(self, ctx: StageContext) -> StageResult:  # pragma: no cover - abstract
        raise NotImplementedError


# --- helpers -----------------------------------------------------------------------------------------
def _bar(total: int, desc: str, enabled: bool, unit: str = "ep"):
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit=unit, file=sys.stderr, disable=not enabled, dynamic_ncols=True,
                leave=False)


def file_id(path: Path) -> str:
    digest = hashlib.sha256(Path(path).read_bytes()).hexdigest()
    return f"sha256:{digest}"


def model_id(model_dir: Path) -> str:
    """A model's immutable id: the sha256 of its weights, as checkpoint.json records it."""
    meta = json.loads((Path(model_dir) / "checkpoint.json").read_text())
    return meta["files"]["model.safetensors"]


def _dataset_figures(path: Path) -> dict[str, Any]:
    from vtdata.merge import read_info

    info = read_info(Path(path))
    return {"episodes": info.get("total_episodes"), "frames": info.get("total_frames")}


def _num(value, digits=3):
    return round(float(value), digits) if isinstance(value, (int, float)) and value is not None else value


# --- collect ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class CollectRuntime:
    """workers: simulation processes; publish_every: seconds between progress merges (neither changes the
    dataset: the same config gives the same dataset whatever the workers)."""

    workers: int = 1
    publish_every: float = 30.0

    def __post_init__(self):
        if self.workers < 1:
            raise ValueError(f"workers must be a whole number >= 1, got {self.workers!r}")
        if self.publish_every < 0:
            raise ValueError(f"publish_every must be >= 0 seconds, got {self.publish_every!r}")


@register
class Collect(Stage):
    kind = "collect"
    help = "roll out scripted policies and write a labelled LeRobot dataset (config: vt collect's CollectConfig)"
    config_type = "vtdata.collect:CollectConfig"
    runtime_type = CollectRuntime
    # inputs: {policy: STAGE}: a trained policy drives the explore policy's first phase (vt collect --explore-with),
    # so the dataset holds the states that policy visits, labelled in hindsight by the heuristic's insertion
    inputs = {"policy": "policy"}
    optional_inputs = ("policy",)
    output = "dataset"
    resumable = True

    @classmethod
    def build(cls, raw, where, spec_name, stage_name, upstream=None):
        if "policy" in (upstream or {}) and isinstance(raw, dict) and raw.get("explore_with") is not None:
            raise SpecError(f"{where}.explore_with: the stage's policy input already names the explorer; drop one "
                            f"of them")
        config = super().build(raw, where, spec_name, stage_name, upstream)
        if "policy" in (upstream or {}):
            if config.policy != "explore":
                raise SpecError(f"{where}.policy: the policy input drives the explore policy's first phase; set "
                                f"{where}.policy to explore (it is {config.policy!r}) or drop the stage's policy "
                                f"input")
        return config

    @classmethod
    def describe_partial(cls, out_dir, config):
        from vtdata.collect import finished_shards, work_dir

        work = work_dir(out_dir / "dataset")
        if work.exists():
            return f"{len(finished_shards(work))}/{config.episodes} episodes collected"
        return None

    def run(self, ctx):
        import time

        from vtdata.collect import collect
        from vtdata.store import content_hash

        out = ctx.out_dir / "dataset"
        config = ctx.config
        if "policy" in ctx.inputs:
            config = dataclasses.replace(config, explore_with=ctx.inputs["policy"].path)
        bar = _bar(config.episodes, f"{ctx.name}", ctx.progress)
        counts = {"completed": 0, "inserted": 0, "touched": 0, "failed": 0}

        def tick(summary):
            counts[summary["outcome"]] += 1
            bar.set_postfix(counts, refresh=False)
            bar.update()

        started = time.perf_counter()
        result = collect(config, out, workers=ctx.runtime.workers, resume=True, progress=tick,
                         publish_every=ctx.runtime.publish_every)
        bar.close()
        figures = {**_dataset_figures(out), "seed": config.seed, "policy": config.policy, "pegs": list(config.pegs)}
        if config.explore_with is not None:
            figures["explore_with"] = ctx.inputs["policy"].id if "policy" in ctx.inputs else config.explore_with
        if "outcomes" in result:
            figures["outcomes"] = result["outcomes"]
        if result.get("simulated"):
            figures["frames_per_s"] = _num(result["frames"] / max(time.perf_counter() - started, 1e-9), 1)
        return StageResult(Artifact("dataset", id=content_hash(out), path=str(out)), figures=figures,
                           details={k: v for k, v in result.items() if k not in ("policies",)})


# --- label --------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class LabelConfig:
    """`vt label`'s parameters: the contact detector and the misaligned-partner draws."""

    contact: ContactParams = field(default_factory=ContactParams)
    alignment: AlignmentParams = field(default_factory=AlignmentParams)


@register
class Label(Stage):
    kind = "label"
    help = "recompute the contact and misalignment labels with new parameters (vt label)"
    config_type = LabelConfig
    inputs = {"dataset": "dataset"}
    output = "dataset"

    def run(self, ctx):
        from vtdata.merge import merge_datasets
        from vtdata.store import content_hash

        source = Path(ctx.inputs["dataset"].path)
        out = ctx.out_dir / "dataset"
        merge_datasets([source], out, contact=ctx.config.contact, alignment=ctx.config.alignment,
                       vt_meta={"relabeled_from": ctx.inputs["dataset"].id})
        figures = {**_dataset_figures(out), "contact_on_n": ctx.config.contact.on_force,
                   "contact_off_n": ctx.config.contact.off_force,
                   "shifts": f"{ctx.config.alignment.min_shift}..{ctx.config.alignment.max_shift}"}
        return StageResult(Artifact("dataset", id=content_hash(out), path=str(out)), figures=figures)


@register
class Merge(Label):
    kind = "merge"
    help = "append one dataset's episodes to another's and relabel both with the same parameters (vt merge); " \
           "inputs: dataset (first) and add"
    inputs = {"dataset": "dataset", "add": "dataset"}
    explicit_inputs = ("dataset", "add")  # no default: the latest dataset would be merged with itself

    def run(self, ctx):
        from vtdata.merge import merge_datasets
        from vtdata.store import content_hash

        first, add = ctx.inputs["dataset"], ctx.inputs["add"]
        if first.id == add.id:
            raise StageError(f"inputs dataset and add are the same dataset ({first.id}): merging it with itself "
                             f"would repeat every episode; name two datasets")
        out = ctx.out_dir / "dataset"
        merge_datasets([Path(first.path), Path(add.path)], out, contact=ctx.config.contact,
                       alignment=ctx.config.alignment, vt_meta={"merged_from": [first.id, add.id]})
        figures = {**_dataset_figures(out), "from": {"dataset": _dataset_figures(Path(first.path)),
                                                    "add": _dataset_figures(Path(add.path))},
                   "shifts": f"{ctx.config.alignment.min_shift}..{ctx.config.alignment.max_shift}"}
        return StageResult(Artifact("dataset", id=content_hash(out), path=str(out)), figures=figures)


# --- validate -----------------------------------------------------------------------------------------
@dataclass(frozen=True)
class ValidateConfig:
    """`vt validate`'s options. figures: also write `vt inspect`'s summary and pictures (for the report)."""

    max_pairs: int = 64
    stock_load: bool = True
    figures: bool = True

    def __post_init__(self):
        if self.max_pairs < 1:
            raise ValueError(f"max_pairs must be a whole number >= 1, got {self.max_pairs!r}")


@register
class Validate(Stage):
    kind = "validate"
    help = "check the dataset and its labels (vt validate); fails the run when a check fails"
    config_type = ValidateConfig
    inputs = {"dataset": "dataset"}
    output = "dataset"  # the same dataset, now validated

    def run(self, ctx):
        from vtdata.validate import format_report, validate_dataset

        source = ctx.inputs["dataset"]
        root = Path(source.path)
        report = validate_dataset(root, max_pairs=ctx.config.max_pairs, stock_load=ctx.config.stock_load)
        (ctx.out_dir / "validation.json").write_text(json.dumps(report.to_dict(), indent=2) + "\n")
        (ctx.out_dir / "validation.txt").write_text(format_report(report) + "\n")
        if not report.ok:
            raise StageError(f"{len(report.failed)} check(s) failed: " + "; ".join(
                f"{c.name}: {c.detail}" for c in report.failed) + f" (full report: {ctx.out_dir / 'validation.txt'})")
        files = {}
        if ctx.config.figures:
            from vtdata.inspect import inspect_dataset

            looked = inspect_dataset(root, ctx.out_dir / "inspect", report=report)
            files = {k: v for k, v in looked["files"].items() if str(v).endswith(".png")}
        figures = {"checks": f"{len(report.checks) - len(report.failed)}/{len(report.checks)} ok",
                   "warnings": [c.name for c in report.warnings], "episodes": report.episodes,
                   "frames": report.frames}
        return StageResult(Artifact("dataset", id=source.id, path=source.path, ref=source.ref), figures=figures,
                           files=files, details={"validation": report.to_dict()})


# --- push ---------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class PushConfig:
    """Publish the dataset to the local store ($VT_HOME) as name@version. name: default the spec's name;
    version: default ``fp-<12 hex of the stage's fingerprint>``, so the store stays immutable (a changed
    dataset is a new version)."""

    name: str | None = None
    version: str | None = None

    def __post_init__(self):
        from vtdata.store import _check_name_version

        if self.name is not None or self.version is not None:
            _check_name_version(self.name or "name", self.version or "v")


@register
class Push(Stage):
    kind = "push"
    help = "publish the dataset to the local store as NAME@VERSION (vt push)"
    config_type = PushConfig
    inputs = {"dataset": "dataset"}
    output = "dataset"

    @classmethod
    def defaults(cls, spec_name, stage_name, upstream):
        return {"name": spec_name}

    def run(self, ctx):
        from vtdata.store import LocalStore, VersionExistsError

        source = ctx.inputs["dataset"]
        version = ctx.config.version or f"fp-{ctx.fingerprint[:12]}"
        name = ctx.config.name or ctx.spec_name
        store = LocalStore()
        if store.manifest_path(name, version).exists():
            path, digest = store.resolve(f"{name}@{version}")
            if digest != source.id:
                raise VersionExistsError(f"{name}@{version} exists in the local store ({path}) with other content "
                                         f"({digest}, this dataset is {source.id}); versions are immutable: set "
                                         f"{ctx.name}.config.version to a new version (or leave it unset)")
            manifest = store.manifest(name, version)
            published = False
        else:
            manifest = store.publish(source.path, name, version)
            published = True
        if manifest["content_hash"] != source.id:
            raise StageError(f"the stored copy hashes to {manifest['content_hash']}, the dataset to {source.id}")
        ref = f"{name}@{version}"
        ctx.log(f"{'published' if published else 'already in the store:'} {ref} ({manifest['path']})")
        return StageResult(Artifact("dataset", id=manifest["content_hash"], path=manifest["path"], ref=ref),
                           figures={"ref": ref, "episodes": manifest.get("total_episodes"),
                                    "frames": manifest.get("total_frames")},
                           details={"store": str(store.home), "published": published})


# --- train-repr -------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class TrainRuntime:
    """How to train (not what): device (cpu, cuda, cuda:N, auto), nproc data-parallel CPU processes,
    cache_mb of decoded episodes per process (default: half the memory)."""

    device: str = "cpu"
    nproc: int = 1
    cache_mb: float | None = None

    def __post_init__(self):
        if self.nproc < 1:
            raise ValueError(f"nproc must be a whole number >= 1, got {self.nproc!r}")
        if not (self.device in ("cpu", "cuda", "auto") or self.device.startswith("cuda:")):
            raise ValueError(f"device must be cpu, cuda, cuda:N or auto, got {self.device!r}")
        if self.cache_mb is not None and self.cache_mb <= 0:
            raise ValueError(f"cache_mb must be > 0, got {self.cache_mb!r}")


@register
class TrainRepr(Stage):
    kind = "train-repr"
    help = "train the self-supervised multimodal representation (vt train-repr; config: TrainConfig with model: " \
           "ModelConfig); resumes its checkpoint after an interruption"
    config_type = "vtmodels.train:TrainConfig"
    runtime_type = TrainRuntime
    inputs = {"dataset": "dataset"}
    output = "model"
    resumable = True
    unfingerprinted = ("num_workers",)

    @classmethod
    def describe_partial(cls, out_dir, config):
        checkpoint = out_dir / "model" / "checkpoint.json"
        if checkpoint.is_file():
            try:
                epoch = json.loads(checkpoint.read_text())["epoch"]
            except (OSError, ValueError, KeyError):
                return None
            return f"checkpoint at epoch {epoch}/{config.epochs}"
        return None

    @classmethod
    def output_present(cls, artifact):
        try:
            return model_id(Path(artifact.path)) == artifact.id
        except (OSError, ValueError, KeyError):
            return False

    @staticmethod
    def fewer_epochs(ctx) -> Path | None:
        """A finished or partial model of this stage with everything equal but fewer epochs (the most)."""
        def without_epochs(payload):
            p = json.loads(json.dumps(payload))
            p.get("config", {}).pop("epochs", None)
            return p

        want = without_epochs(ctx.payload)
        best, best_epoch = None, 0
        for sibling in ctx.out_dir.parent.iterdir() if ctx.out_dir.parent.is_dir() else ():
            if sibling == ctx.out_dir:
                continue
            try:
                payload = json.loads((sibling / "stage.json").read_text())["fingerprint_payload"]
                epoch = int(json.loads((sibling / "model" / "checkpoint.json").read_text())["epoch"])
            except (OSError, ValueError, KeyError):
                continue
            if without_epochs(payload) == want and best_epoch < epoch <= ctx.config.epochs:
                best, best_epoch = sibling / "model", epoch
        return best

    def run(self, ctx):
        from vtmodels.train import train, train_multiprocess

        out = ctx.out_dir / "model"
        resumed_from = 0
        if not (out / "checkpoint.json").is_file():
            earlier = self.fewer_epochs(ctx)
            if earlier is not None:  # the same training with fewer epochs: continue it (resume is exact)
                from vtdata.files import copy_into_place

                copy_into_place(earlier, out, ignore=(".vt-lock",))  # whole or not at all, if killed
                ctx.log(f"{ctx.name}: continuing {earlier} (the same training, fewer epochs)")
        if (out / "checkpoint.json").is_file():
            resumed_from = int(json.loads((out / "checkpoint.json").read_text())["epoch"])
            ctx.log(f"{ctx.name}: resuming the checkpoint at epoch {resumed_from}/{ctx.config.epochs}")
        kwargs = dict(resume=True, progress=ctx.progress, cache_mb=ctx.runtime.cache_mb, device=ctx.runtime.device)
        dataset = ctx.inputs["dataset"].locator
        if ctx.runtime.nproc > 1:
            result = train_multiprocess(dataset, out, ctx.config, ctx.runtime.nproc, **kwargs)
        else:
            result = train(dataset, out, ctx.config, **kwargs)
        metrics = result.get("metrics") or {}
        figures = {"epochs": result["epochs_completed"], "resumed_from_epoch": resumed_from,
                   "modalities": ",".join(ctx.config.model.modalities), "z_dim": ctx.config.model.z_dim}
        for key in ("train_total", "val_total", "samples_per_s"):
            if key in metrics:
                figures[key] = _num(metrics[key], 4 if key != "samples_per_s" else 1)
        files = {name: str(out / name) for name in ("loss_curves.png", "flow_examples.png") if (out / name).is_file()}
        return StageResult(Artifact("model", id=model_id(out), path=str(out)), figures=figures, files=files,
                           details={"split": result.get("split"), "metrics": metrics,
                                    "dataset": result.get("dataset")})


# --- eval-repr ----------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class EvalReprConfig:
    """`vt eval-repr`'s options: batch_size, max_frames (evaluate at most this many frames; null: all)."""

    batch_size: int = 64
    max_frames: int | None = None

    def __post_init__(self):
        if self.batch_size < 1:
            raise ValueError(f"batch_size must be a whole number >= 1, got {self.batch_size!r}")
        if self.max_frames is not None and self.max_frames < 1:
            raise ValueError(f"max_frames must be a whole number >= 1 or null, got {self.max_frames!r}")


EVAL_FIGURES = ("flow_epe_px", "flow_zero_epe_px", "contact_accuracy", "contact_majority_accuracy", "contact_f1",
                "align_accuracy", "ee_error_mm", "ee_no_motion_error_mm", "touch_xy_error_mm",
                "touch_xy_mean_baseline_mm", "hole_xy_error_mm", "hole_xy_mean_baseline_mm", "frames")


@register
class EvalRepr(Stage):
    kind = "eval-repr"
    help = "evaluate the representation on held-out frames (vt eval-repr); writes eval.json"
    config_type = EvalReprConfig
    inputs = {"model": "model", "dataset": "dataset"}
    output = "eval"

    def run(self, ctx):
        from vtmodels.evaluate import evaluate

        result = evaluate(ctx.inputs["model"].path, ctx.inputs["dataset"].locator, batch_size=ctx.config.batch_size,
                          progress=ctx.progress, max_frames=ctx.config.max_frames)
        out = ctx.out_dir / "eval.json"
        out.write_text(json.dumps(result, indent=2, default=str) + "\n")
        figures = {k: _num(result[k]) for k in EVAL_FIGURES if k in result}
        return StageResult(Artifact("eval", id=file_id(out), path=str(out)), figures=figures)


@dataclass(frozen=True)
class ProbeConfig:
    """`vt probe`'s options (vtrl.probe): fresh episodes (one placement each), their length, seed, peg, and
    the share of the episodes the probes are fitted on (scored on the rest)."""

    episodes: int = 300
    steps: int = 40
    seed: int = 99
    peg: str = "square"
    fit_share: float = 0.7

    def __post_init__(self):
        from vtdata.cell.shapes import PEG_SHAPES

        if not isinstance(self.episodes, int) or self.episodes < 4:
            raise ValueError(f"episodes must be a whole number >= 4 (placements to fit and score), got "
                             f"{self.episodes!r}")
        if not isinstance(self.steps, int) or self.steps < 1:
            raise ValueError(f"steps must be a whole number >= 1, got {self.steps!r}")
        if not isinstance(self.seed, int) or self.seed < 0:
            raise ValueError(f"seed must be a whole number >= 0, got {self.seed!r}")
        if self.peg not in PEG_SHAPES:
            raise ValueError(f"unknown peg {self.peg!r}; choose one of: {', '.join(PEG_SHAPES)}")
        if not 0.0 < self.fit_share < 1.0:
            raise ValueError(f"fit_share must be in (0, 1), got {self.fit_share!r}")


@register
class Probe(Stage):
    kind = "probe"
    help = "probe a frozen representation for the tip's position relative to the hole on fresh placements " \
           "(vt probe; linear and MLP, R2 and mm): the leading indicator before RL"
    config_type = ProbeConfig
    # inputs: {policy: STAGE}: that trained policy drives every probe episode (vt probe --policy), so the
    # representation is scored on the states the policy visits rather than random and heuristic ones
    inputs = {"model": "model", "policy": "policy"}
    optional_inputs = ("policy",)
    output = "probe"

    def run(self, ctx):
        from vtrl.probe import probe_encoder

        c = ctx.config
        policy = ctx.inputs["policy"].path if "policy" in ctx.inputs else None
        result = probe_encoder(ctx.inputs["model"].path, episodes=c.episodes, steps=c.steps, seed=c.seed, peg=c.peg,
                               fit_share=c.fit_share, progress=ctx.progress, policy=policy)
        out = ctx.out_dir / "probe.json"
        out.write_text(json.dumps(result, indent=2) + "\n")
        figures = {"frames": result["frames"], "episodes": result["episodes"]}
        for name in ("linear", "mlp"):
            if name in result:
                figures[f"{name}_r2"] = [result[name]["r2"][a] for a in ("x", "y", "z")]
                figures[f"{name}_xy_error_mm"] = result[name]["xy_error_mm"]
        figures["xy_baseline_mm"] = result["linear"]["xy_baseline_mm"]
        head = result.get("hole_head")
        if head:
            figures["hole_head_xy_error_mm"] = [head["xy_error_mm"], head["near_xy_error_mm"],
                                                head["contact_xy_error_mm"]]
        return StageResult(Artifact("probe", id=file_id(out), path=str(out)), figures=figures)


# --- the TRPO policy (vtrl/policy.py) ------------------------------------------------------------------------
class _NeedsModule(Stage):
    """A stage whose code lives in a module that may not be in this checkout yet: refused (with a clear
    "not available yet") only when a spec uses it and the module is missing."""

    module: ClassVar[str] = ""
    needs: ClassVar[tuple[str, ...]] = ()  # names the module must define

    @classmethod
    def available(cls):
        try:
            found = importlib.util.find_spec(cls.module) is not None
        except (ImportError, ValueError):
            found = False
        if not found:
            return (f"stage {cls.kind!r} is not available yet: its code ({cls.module}) is not in this checkout; "
                    f"remove the stage from the spec until it lands")
        if cls.needs:
            try:
                module = importlib.import_module(cls.module)
            except Exception as exc:  # noqa: BLE001 - say why, do not crash the spec check
                return f"stage {cls.kind!r} is not available: importing {cls.module} failed ({type(exc).__name__}: {exc})"
            missing = [n for n in cls.needs if not hasattr(module, n)]
            if missing:
                return (f"stage {cls.kind!r} is not available yet: {cls.module} lacks {', '.join(missing)} "
                        f"(it is still being written)")
        return None


class _NotYet(_NeedsModule):
    """A placeholder for a stage whose code is not written at all yet."""

    def run(self, ctx):  # pragma: no cover - refused at spec validation
        raise NotAvailableError(self.available() or f"stage {self.kind!r} has no implementation")


def policy_id(policy_dir: Path) -> str:
    meta = json.loads((Path(policy_dir) / "checkpoint.json").read_text())
    return meta["files"]["model.safetensors"]


@register
class TrainPolicy(_NeedsModule):
    kind = "train-policy"
    help = "train a TRPO policy on the frozen representation (vt train-policy; config: PolicyConfig); resumes " \
           "its last update after an interruption"
    module = "vtrl.policy"
    needs = ("PolicyConfig", "train_policy")
    config_type = "vtrl.policy:PolicyConfig"
    inputs = {"model": "model", "start": "policy"}
    # inputs: {model: none}: the privileged-state baseline (no representation at all); {model: end-to-end}: the
    # encoder trained by TRPO with the policy (the paper's comparison)
    special_inputs = {"model": ("none", "end-to-end")}
    # inputs: {start: STAGE}: train on from that policy's last checkpoint (a copy; it stays as it is) up to this
    # stage's episodes - a longer budget without training the first part again. Its config must be this one's
    # but for the budget (episodes, eval_every, eval_episodes, threads), as for a resume.
    optional_inputs = ("start",)
    output = "policy"
    resumable = True
    unfingerprinted = ("threads", "device", "vec_env")

    @classmethod
    def defaults(cls, spec_name, stage_name, upstream):
        model = getattr(upstream.get("model"), "model", None)  # a train-repr stage's ModelConfig
        return {"image_size": model.image_size} if model is not None else {}

    @classmethod
    def describe_partial(cls, out_dir, config):
        checkpoint = out_dir / "policy" / "checkpoint.json"
        try:
            progress = json.loads(checkpoint.read_text())["progress"]
        except (OSError, ValueError, KeyError):
            return None
        return f"checkpoint after {progress['updates']} updates, {progress['episodes']}/{config.episodes} episodes"

    @classmethod
    def output_present(cls, artifact):
        try:
            return policy_id(Path(artifact.path)) == artifact.id
        except (OSError, ValueError, KeyError):
            return False

    def run(self, ctx):
        from vtrl.policy import train_policy

        out = ctx.out_dir / "policy"
        resumed = (out / "checkpoint.json").is_file()
        if resumed:
            ctx.log(f"{ctx.name}: resuming the policy checkpoint in {out}")
        elif "start" in ctx.inputs:
            self._start_from(ctx, out)
        result = train_policy(ctx.inputs["model"].locator, out, ctx.config, resume=True, progress=ctx.progress)
        m = result.get("metrics") or {}
        figures = {"updates": result["updates"], "episodes": result["episodes"], "timesteps": result["timesteps"],
                   "resumed": resumed, "peg": ctx.config.peg}
        for key in ("recent_reward_percent", "recent_completion_rate"):
            if m.get(key) is not None:
                figures[key] = _num(m[key], 3)
        ev = result.get("last_eval") or {}
        if ev.get("deterministic"):
            figures["eval_completion_rate"] = _num(ev["deterministic"]["completion_rate"])
            figures["eval_reward_percent"] = _num(ev["deterministic"]["reward_percent_mean"], 1)
        files = {n: str(out / n) for n in ("training_curve.png",) if (out / n).is_file()}
        if "start" in ctx.inputs:
            figures["started_from_episodes"] = self._start_episodes(Path(ctx.inputs["start"].path))
        return StageResult(Artifact("policy", id=policy_id(out), path=str(out)), figures=figures, files=files,
                           details={"metrics": m, "last_eval": ev, "encoder": result.get("encoder")})

    @staticmethod
    def _start_episodes(start: Path) -> int:
        from vtrl.policy import read_policy_metadata

        return int(read_policy_metadata(start)["progress"]["episodes"])

    def _start_from(self, ctx, out: Path) -> None:
        """Copy the start policy's folder (whole, or not at all) into this stage's output; train_policy then
        resumes it and refuses, naming them, config fields other than the budget that differ."""
        from vtdata.files import copy_into_place
        from vtrl.policy import LOCK_FILE, config_differences, load_policy, read_policy_metadata

        start = Path(ctx.inputs["start"].path)
        load_policy(start)  # whole: every file matches its checkpoint.json
        # checked before the copy (train_policy checks again, the encoder's weights too); the tactile pads are
        # set from the encoder when training starts, so a stored config may have them on where this one has not
        diffs = [k for k in config_differences(read_policy_metadata(start)["policy_config"], ctx.config.to_dict())
                 if k not in ("tactile", "tactile_size")]
        if diffs:
            raise SpecError(f"{ctx.name}.inputs.start: {', '.join(diffs)} differ(s) from the start policy's "
                            f"config ({start}); a stage that trains on from a policy takes its config but for the budget "
                            f"(episodes, eval_every, eval_episodes, threads)")
        done = self._start_episodes(start)
        if done >= ctx.config.episodes:
            raise SpecError(f"{ctx.name}.inputs.start: {start} has trained {done} episodes already, and this stage's "
                            f"episodes is {ctx.config.episodes}; set {ctx.name}.config.episodes above {done} to "
                            f"train on from it")
        ctx.log(f"{ctx.name}: training on from the start policy's {done} episodes (a copy of {start})")
        copy_into_place(start, out, ignore=(LOCK_FILE,))


@dataclass(frozen=True)
class PolicyEvalConfig:
    """`vt eval --policy DIR`'s options: episodes per peg, seed, pegs (default: the policy's own peg;
    others need cross_peg), clearance_mm. Images and time limit are the policy's training cell's."""

    episodes: int = 20
    seed: int = 0
    pegs: tuple[str, ...] = ()
    cross_peg: bool = False
    clearance_mm: float = 2.0
    occlude: tuple[int, ...] = ()  # (START, END) policy steps with the camera blacked out, as --occlude
    push_step: int = -1  # with push_force_n: a sideways push on the arm at this step, as --push
    push_force_n: float = 0.0
    box_range_mm: float | None = None  # box placements as --box-range-mm (None: the policy's training range)
    stochastic: bool = False  # actions drawn from the policy's Gaussian, as --stochastic

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        if d["box_range_mm"] is None:  # evaluations without the option keep their fingerprints
            d.pop("box_range_mm")
        if not d["stochastic"]:
            d.pop("stochastic")
        return d

    def __post_init__(self):
        from vtdata.cell.shapes import PEG_SHAPES

        if self.box_range_mm is not None and not (isinstance(self.box_range_mm, (int, float))
                                                  and 0 <= self.box_range_mm <= 60):
            raise ValueError(f"box_range_mm must be a number in [0, 60] (mm) or null, got {self.box_range_mm!r}")

        if not isinstance(self.stochastic, bool):
            raise ValueError(f"stochastic must be true or false, got {self.stochastic!r}")
        if self.occlude and (len(self.occlude) != 2 or not 0 <= self.occlude[0] < self.occlude[1]):
            raise ValueError(f"occlude must be [START, END] steps with 0 <= START < END, got {list(self.occlude)!r}")
        if (self.push_step >= 0) != (self.push_force_n != 0.0):
            raise ValueError("push_step and push_force_n go together: give both (a step >= 0 and a force in N) or "
                             "neither")

        if self.episodes < 1:
            raise ValueError(f"episodes must be a whole number >= 1, got {self.episodes!r}")
        if self.seed < 0:
            raise ValueError(f"seed must be a whole number >= 0, got {self.seed!r}")
        bad = [p for p in self.pegs if p not in PEG_SHAPES]
        if bad:
            raise ValueError(f"pegs: unknown peg {', '.join(map(repr, bad))}; choose from: {', '.join(PEG_SHAPES)}")
        if not self.clearance_mm > 0:
            raise ValueError(f"clearance_mm must be > 0, got {self.clearance_mm!r}")


@dataclass(frozen=True)
class PolicyEvalRuntime:
    workers: int = 1

    def __post_init__(self):
        if self.workers < 1:
            raise ValueError(f"workers must be a whole number >= 1, got {self.workers!r}")


@register
class EvalPolicy(_NeedsModule):
    kind = "eval"
    help = "run the learned policy in the cell and count the paper's outcomes (vt eval --policy DIR)"
    module = "vtrl.policy"
    needs = ("load_policy", "make_policy_runner")
    config_type = PolicyEvalConfig
    runtime_type = PolicyEvalRuntime
    inputs = {"policy": "policy"}
    output = "eval"

    def run(self, ctx):
        import functools

        from pipelines.cli import make_cell
        from vtdata.cell.env import CellConfig
        from vtrl.evaluation import as_dicts, rollouts, summarize
        from vtrl.policy import load_policy, make_policy_runner

        directory = ctx.inputs["policy"].path
        trained = load_policy(directory)
        pegs = list(ctx.config.pegs) or [trained.config.peg]
        options = {"clearance_mm": ctx.config.clearance_mm, "image_size": trained.config.image_size,
                   "max_steps": trained.config.max_steps, **trained.config.sensor_options(),
                   **trained.config.placement_options()}
        if ctx.config.box_range_mm is not None:
            from vtrl.policy import PolicyConfig

            options.update(PolicyConfig(box_range_mm=ctx.config.box_range_mm).placement_options())
        if trained.features.kind == "privileged":
            options["camera"] = False  # the privileged state uses no image
        if ctx.config.occlude:  # the cell's perturbations, as `vt eval --occlude / --push`
            options["occlude"] = tuple(ctx.config.occlude)
        if ctx.config.push_step >= 0:
            options["push_step"], options["push_force"] = ctx.config.push_step, (0.0, ctx.config.push_force_n, 0.0)
        for peg in pegs:
            trained.check_cell(CellConfig(peg=peg, **options), cross_peg=ctx.config.cross_peg)
        bar = _bar(len(pegs) * ctx.config.episodes, ctx.name, ctx.progress)
        results = rollouts(functools.partial(make_cell, **options),
                           functools.partial(make_policy_runner, str(directory), cross_peg=ctx.config.cross_peg,
                                             deterministic=not ctx.config.stochastic),
                           pegs, ctx.config.episodes, ctx.config.seed, workers=ctx.runtime.workers,
                           progress=lambda _r: bar.update())
        bar.close()
        by_peg = {peg: summarize(r for r in results if r.peg == peg) for peg in pegs}
        overall = summarize(results)
        out = ctx.out_dir / "eval.json"
        record = {"policy": str(directory), "seed": ctx.config.seed, "pegs": by_peg, "overall": overall,
                  "options": options, "episodes": as_dicts(results)}
        if ctx.config.stochastic:
            record["stochastic"] = True
        if ctx.config.box_range_mm is not None:  # placements other than the policy's own (vt compare's range sweep)
            record["box_range_mm"] = ctx.config.box_range_mm
        out.write_text(json.dumps(record, indent=2, default=str) + "\n")
        figures = {"episodes": overall["episodes"], "completion_rate": _num(overall["completion_rate"]),
                   "reward_percent": _num(overall["reward_percent_mean"], 1),
                   "outcomes": {k: overall[k] for k in ("completed", "inserted", "touched", "failed")}}
        return StageResult(Artifact("eval", id=file_id(out), path=str(out)), figures=figures)


def clear_dir(path: Path) -> None:
    if path.exists():
        shutil.rmtree(path)
