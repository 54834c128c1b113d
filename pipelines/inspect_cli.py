"""`vt validate` and `vt inspect`: check a dataset and its labels, and look at it.

Wired into pipelines/cli.py with ``register(subparsers, common)``. Each command prints a human-readable
result and returns a dict (the caller prints it as the last JSON line with --json). Bad input (a path
that does not exist and is no dataset reference, an unknown version) raises ValueError. `vt validate`
returns "exit_code": 1 when a check fails, for main() to exit with.
"""

from __future__ import annotations

import argparse

from pipelines.argtypes import positive_int
import sys
from pathlib import Path
from typing import Any

REF_HELP = ("a dataset folder; or NAME@VERSION, a version in the local store ($VT_HOME, default ~/.cache/vt), "
            "e.g. peg-insertion@v1; or hf:OWNER/NAME@REVISION, a dataset repo on the Hugging Face Hub, "
            "e.g. hf:my-org/peg-insertion@v1")


def resolve_dataset(ref: str, quiet: bool = False) -> tuple[Path, dict[str, Any]]:
    """(dataset folder, {"ref", "source", "immutable_id"}) for a folder path or a dataset reference.

    An existing path is a folder, whatever it looks like; otherwise `ref` must parse as NAME@VERSION
    (resolved in the local store) or hf:OWNER/NAME@REVISION (downloaded into the Hugging Face cache).
    ValueError for anything else.
    """
    from vtdata.store import LocalStore, parse_ref

    text = str(ref).strip()
    if not text:
        raise ValueError(f"no dataset given; REF is {REF_HELP}")
    path = Path(text).expanduser()
    if path.exists():
        if not path.is_dir():
            raise ValueError(f"{path} is a file, not a dataset folder; REF is {REF_HELP}")
        return path, {"ref": text, "source": "path", "immutable_id": None}
    try:
        parsed = parse_ref(text)
    except ValueError as exc:
        raise ValueError(f"{text}: no such folder, and not a dataset reference ({exc})") from None
    if parsed.is_local:
        folder, immutable_id = LocalStore().resolve(parsed)
        return Path(folder), {"ref": str(parsed), "source": "local", "immutable_id": immutable_id}
    from vtdata.hub import pull_dataset

    if quiet:
        from huggingface_hub.utils import disable_progress_bars

        disable_progress_bars()
    folder, sha = pull_dataset(parsed.repo_id, parsed.revision)
    return Path(folder), {"ref": str(parsed), "source": "hub", "immutable_id": sha}


def cmd_validate(args) -> dict[str, Any]:
    from vtdata.validate import format_report, validate_dataset

    root, where = resolve_dataset(args.ref, quiet=getattr(args, "quiet", False))
    report = validate_dataset(root, max_pairs=args.pairs, stock_load=not args.no_lerobot)
    if getattr(args, "quiet", False):
        verdict = "OK" if report.ok else f"FAILED: {', '.join(c.name for c in report.failed)}"
        print(f"{where['ref']}: {verdict}")
    else:
        print(format_report(report))
    if not report.ok:
        print(f"\nvt validate: {len(report.failed)} check(s) failed for {where['ref']}:")
        for c in report.failed:
            print(f"  FAIL {c.name}: {c.detail}")
        print(f"vt validate: {where['ref']} FAILED ({', '.join(c.name for c in report.failed)})", file=sys.stderr)
    return {"command": "validate", **where, "path": str(root), **report.to_dict(),
            "exit_code": 0 if report.ok else 1}


def cmd_inspect(args) -> dict[str, Any]:
    from vtdata.inspect import inspect_dataset

    root, where = resolve_dataset(args.ref, quiet=getattr(args, "quiet", False))
    out = Path(args.out).expanduser()
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {out} is a file; give a folder (it is created if needed)")
    result = inspect_dataset(root, out, n_frames=args.frames, n_traces=args.traces)
    validation = result["validation"]
    outcomes = ", ".join(f"{k} {v}" for k, v in result["outcomes"].items())
    print(f"{where['ref']}: {result['episodes']} episodes, {result['frames']} frames; outcomes: {outcomes}")
    print(f"pegs: {', '.join(f'{k} {v}' for k, v in result['pegs'].items())}; policies: "
          f"{', '.join(f'{k} {v}' for k, v in result['policies'].items())}; contact in "
          f"{result['contact']['truth_rate']:.1%} of the frames (truth), {result['contact']['label_rate']:.1%} (label)")
    print("validation: " + ("OK" if validation["ok"] else f"FAILED ({', '.join(validation['failed'])})")
          + (f", warnings: {', '.join(validation['warnings'])}" if validation["warnings"] else "")
          + f" (details in {Path(result['files']['summary']).name})")
    for name, path in result["files"].items():
        print(f"  {name:10s} {path}")
    return {"command": "inspect", **where, **result}


VALIDATE_DESCRIPTION = """\
Check a vt dataset and its automatic labels; one line per check with the measured numbers:

  structure  a finalized LeRobot v3.0 dataset that the stock LeRobotDataset opens
  schema     every vt feature with its dtype and shape; the vt block (meta/vt.json)
  values     no NaN/inf, actions within the cell's bound, F/T windows, timestamps, indices
  flow       the flow label explains the next frame (photometric error against zero flow),
             follows the peg tip's projected motion, and is not zero while the arm moves
  contact    label.contact_next against the simulator's truth.contact_next
  pairs      misaligned partners in the same episode within the recorded time shifts

Exit status 1 when a check fails (warnings pass), 2 on bad input.

examples:
  vt validate out/peg-v1
  vt validate peg-insertion@v1 --json
"""

INSPECT_DESCRIPTION = """\
Write a look at a dataset into --out: summary.md (counts per peg, policy and outcome,
contact rates, label parameters, the validation table), frames.png (RGB, depth, flow and
flow mask of a few frames), ft_traces.png (|F| over time with the contact labels) and
outcomes.png (episode outcomes by policy).

examples:
  vt inspect out/peg-v1 --out out/peg-v1-look
  vt inspect hf:my-org/peg-insertion@v1 --out /tmp/look
"""


def register(subparsers, common: argparse.ArgumentParser) -> None:
    """Add the `validate` and `inspect` subcommands to the `vt` parser."""
    from vtdata.validate import DEFAULT_MAX_PAIRS

    raw = argparse.RawDescriptionHelpFormatter
    va = subparsers.add_parser("validate", parents=[common], formatter_class=raw, description=VALIDATE_DESCRIPTION,
                               help="check a dataset and its labels (exit 1 when a check fails)")
    va.add_argument("ref", metavar="REF", help=REF_HELP)
    va.add_argument("--pairs", type=positive_int, default=DEFAULT_MAX_PAIRS,
                    help=f"most frame pairs decoded for the photometric flow check (default: {DEFAULT_MAX_PAIRS})")
    va.add_argument("--no-lerobot", action="store_true",
                    help="skip opening the dataset with the stock LeRobotDataset (faster)")
    va.set_defaults(func=cmd_validate)

    ins = subparsers.add_parser("inspect", parents=[common], formatter_class=raw, description=INSPECT_DESCRIPTION,
                                help="write a summary and figures of a dataset into a folder")
    ins.add_argument("ref", metavar="REF", help=REF_HELP)
    ins.add_argument("--out", required=True, metavar="DIR", help="output folder (created if needed; files in it "
                                                                 "are overwritten)")
    ins.add_argument("--frames", type=positive_int, default=4, help="frames shown in frames.png (default: 4)")
    ins.add_argument("--traces", type=positive_int, default=3, help="episodes in ft_traces.png (default: 3)")
    ins.set_defaults(func=cmd_inspect)


def positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number >= 1, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a whole number >= 1, got {text}")
    return value
