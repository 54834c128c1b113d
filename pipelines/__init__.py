"""pipelines: the `vt` command line and the pipeline specs that wire the stages together."""

from pathlib import Path

# The specs a bare name finds (`vt run NAME`): pipelines/*.yaml beside this file.
SHIPPED_SPECS = tuple(sorted(p.stem for p in Path(__file__).resolve().parent.glob("*.yaml")))
