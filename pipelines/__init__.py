"""pipelines: the `vt` command line and the pipeline specs that wire the stages together."""
