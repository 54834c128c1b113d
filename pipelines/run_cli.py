"""`vt run SPEC` and `vt lineage ARTIFACT` (wired into pipelines/cli.py with ``register(subparsers, common)``).

Bad input (a spec that does not validate, an unknown stage in --only/--from/--set) raises ValueError (exit
2); a stage that fails ends the run with exit status 1 after the summary (74 when a write failed: a full disk,
a read-only target); Ctrl-C exits 130 (rerun continues).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from pipelines import SHIPPED_SPECS

RUN_DESCRIPTION = """\
Run a pipeline spec (pipelines/*.yaml) stage by stage: collect, label, validate, push, train-repr,
eval-repr, train-policy, eval. A stage whose inputs are unchanged - its config, the vt package version
and the immutable ids of its input artifacts - is skipped and says so. A failed stage stops the run and
leaves every earlier output as it was; rerunning continues where it stopped (collect, train-repr and
train-policy resume their partial output). Each completed stage writes a manifest (config, input and
output ids, code version, time, figures); the run ends with a summary and writes report.md (with the
figures' PNGs) into the work directory.

SPEC is a YAML file or the name of a shipped spec (pipelines/*.yaml):
  {shipped}.
--set STAGE.FIELD=VALUE changes a config field (VALUE is YAML: 3, 0.5, true, [square, round]);
STAGE.runtime.FIELD a runtime option (workers, device: not fingerprinted), STAGE.inputs.SLOT an input;
STAGE may be a pattern ('pol-*.episodes=1200' sets every stage whose name matches).

examples:
  vt run pipelines/quickstart.yaml
  vt run quickstart --dry-run --set collect.seed=1        # what would rerun
  vt run quickstart --from train-repr --set train-repr.epochs=5
  vt run paper --set train-repr.runtime.device=cuda
work directory: runs/<spec name> (--workdir); datasets are published to the local store ($VT_HOME).""".format(
    shipped=", ".join(SHIPPED_SPECS))

LINEAGE_DESCRIPTION = """\
Print the chain of stages that made ARTIFACT, back to the dataset version and the collection config
(with its seed) it came from: each stage with its config, figures, output id and time.

ARTIFACT: a work directory (runs/quickstart: its final stage) or a spec file; a model directory, eval.json
or manifest.json inside a work directory; a store reference NAME@VERSION (dataset or model); a sha256 id.

examples:
  vt lineage runs/quickstart
  vt lineage pipelines/quickstart.yaml
  vt lineage quickstart@fp-0123456789ab"""


def cmd_run(args) -> dict[str, Any]:
    from pipelines.run import load_spec, run_pipeline

    spec = load_spec(args.spec, args.set or [])
    record = run_pipeline(spec, Path(args.workdir) if args.workdir else None, only=args.only, from_=args.from_,
                          upto=args.upto, force=args.force, dry_run=args.dry_run, progress=not args.quiet)
    record["command"] = "run"
    if record["status"] == "failed":
        print(f"vt run: stage {record.get('failed_stage')} failed: {record.get('error')}", file=sys.stderr)
        from vtdata.files import EXIT_IO

        record["exit_code"] = EXIT_IO if record.get("io_error") else 1
    return record


def cmd_lineage(args) -> dict[str, Any]:
    from pipelines.lineage import format_chain, summarize, trace

    node = trace(args.artifact, args.workdir)
    print(format_chain(node))
    return {"command": "lineage", "artifact": args.artifact, "chain": node, **summarize(node)}


def register(subparsers, common: argparse.ArgumentParser) -> None:
    """Add the `run` and `lineage` subcommands to the `vt` parser."""
    raw = argparse.RawDescriptionHelpFormatter
    r = subparsers.add_parser("run", parents=[common], formatter_class=raw, description=RUN_DESCRIPTION,
                              help="run a pipeline spec stage by stage, skipping what is up to date")
    r.add_argument("spec", metavar="SPEC", help="a pipeline spec (YAML file) or a shipped spec's name")
    r.add_argument("--only", metavar="STAGE", default=None, help="run this stage only (its inputs must be up to date)")
    r.add_argument("--upto", metavar="STAGE", default=None,
                   help="run this stage and the stages it needs that are not up to date (none of the others)")
    r.add_argument("--from", dest="from_", metavar="STAGE", default=None,
                   help="run from this stage on (the stages before it must be up to date)")
    r.add_argument("--dry-run", action="store_true", help="print the plan (what would run, resume or be skipped)")
    r.add_argument("--set", action="append", metavar="STAGE.FIELD=VALUE", default=[],
                   help="override a config field (repeatable), e.g. collect.seed=1, train-repr.model.z_dim=64")
    r.add_argument("--workdir", metavar="DIR", default=None, help="run directory (default: runs/<spec name>)")
    r.add_argument("--force", action="store_true",
                   help="rerun the selected stages even when unchanged (their output for this config is replaced)")
    r.set_defaults(func=cmd_run)

    ln = subparsers.add_parser("lineage", parents=[common], formatter_class=raw, description=LINEAGE_DESCRIPTION,
                               help="print the chain from a model/policy back to its dataset and collection seed")
    ln.add_argument("artifact", metavar="ARTIFACT", help="work directory, spec, artifact path, NAME@VERSION or id")
    ln.add_argument("--workdir", metavar="DIR", default=None, help="with a spec file: its run directory")
    ln.set_defaults(func=cmd_lineage)
