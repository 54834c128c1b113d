"""The model's option names, without torch: the `vt` parser offers them as choices (vtmodels.model uses them)."""

MODALITIES = ("rgb", "depth", "ft", "proprio", "tactile")
DEFAULT_MODALITIES = ("rgb", "depth", "ft", "proprio")  # the paper's; "tactile" needs a dataset with pads
VISION = ("rgb", "depth")
HAPTIC = ("ft", "proprio", "tactile")
FUSIONS = ("poe", "concat")
HOLE_FRAMES = ("tip", "world")  # ModelConfig.hole_frame
