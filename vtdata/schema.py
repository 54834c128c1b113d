"""The dataset schema: LeRobot v3.0 features of a vt collection, as data.

Conventions (LeRobot's where it has them):
- `observation.images.front` RGB video (the one camera), `observation.depth`
  the depth map (metres, float32 (H, W, 1), exact, in the parquet data),
  `observation.state` proprioception, `observation.force_torque` the F/T window,
  `action` the commanded displacement, `next.reward` / `next.done` /
  `next.success` for the transition from this frame to the next.
- Depth is not a video: LeRobot turns every video or image feature into a camera
  input, and its vision policies (ACT, diffusion) feed each camera to an RGB
  backbone, which a 1-channel depth camera crashes. As an array it is an
  observation that stock policies carry and normalize but do not feed to the
  backbone; vt's loader and models read it as before.
- `label.*`: automatic self-supervision targets (kept out of `observation.*`,
  which stock LeRobot policies would treat as inputs).
- `truth.*`: the simulator's ground truth, for analysis and for reporting how
  well the labels agree with it; never an input.
- `info.*`: bookkeeping per frame (which scripted policy acted).
Frame t holds the observation at t, the action taken at t and the labels of the
transition t -> t+1.
"""

from __future__ import annotations

from vtdata.cell.env import FT_WINDOW, PROPRIO_DIM
from vtdata.cell.reward import OUTCOME_LABELS
from vtdata.cell.shapes import PEG_SHAPES

FPS = 20
CAMERA = "front"
RGB = f"observation.images.{CAMERA}"
DEPTH = "observation.depth"
# vt collections made before depth moved out of the cameras: a 1-channel depth video that stock LeRobot
# vision policies took for an RGB camera. `vt label OLD --out NEW` rewrites such a dataset in this layout.
LEGACY_DEPTH = f"observation.images.{CAMERA}_depth"
STATE = "observation.state"
FORCE_TORQUE = "observation.force_torque"
TACTILE = "observation.tactile"  # only in collections made with tactile pads (CollectConfig.tactile)
ACTION = "action"
REWARD = "next.reward"
DONE = "next.done"
SUCCESS = "next.success"
FLOW = "label.flow"
FLOW_MASK = "label.flow_mask"
CONTACT_NEXT = "label.contact_next"
PARTNER = "label.misaligned_partner"
PARTNER_SHIFT = "label.misaligned_shift"
TRUTH_CONTACT_NEXT = "truth.contact_next"
TRUTH_PEG_POS = "truth.peg_pos_in_hole"
TRUTH_PEG_QUAT = "truth.peg_quat_in_hole"
TRUTH_OUTCOME = "truth.outcome"
POLICY = "info.policy"

POLICY_IDS = {"random": 0, "heuristic": 1, "explore": 2}
STATE_NAMES = ["tip_x", "tip_y", "tip_z", "tip_vx", "tip_vy", "tip_vz",
               "tip_qw", "tip_qx", "tip_qy", "tip_qz", "tip_wx", "tip_wy", "tip_wz"]
FT_NAMES = ["fx", "fy", "fz", "tx", "ty", "tz"]


def task_sentence(peg: str) -> str:
    """The `task` string of every frame of an episode with this peg."""
    if peg not in PEG_SHAPES:
        raise ValueError(f"unknown peg {peg!r}; choose one of: {', '.join(PEG_SHAPES)}")
    article = "an" if peg[0] in "aeiou" else "a"
    return f"Insert {article} {peg} peg into the matching hole in the box."


# The per-pixel arrays, written by vt itself rather than through lerobot's writer (its per-row embedding
# pass costs about 9 ms a frame for a 128 x 128 x 2 field): see vtdata.merge.
DENSE_COLUMNS = (DEPTH, FLOW, FLOW_MASK)


def shard_features(image_size: int, tactile_size: tuple[int, int] | None = None) -> dict[str, dict]:
    """The features a collection worker writes through lerobot: all but DENSE_COLUMNS."""
    return {k: v for k, v in features(image_size, tactile_size).items() if k not in DENSE_COLUMNS}


def stock_load(spec: dict) -> tuple[str, tuple]:
    """(dtype, shape) of a feature in an item of stock ``LeRobotDataset`` (lerobot 0.6.1): cameras come back
    float32 (channels, height, width) in [0, 1]; a shape-(1,) feature as a 0-d tensor (LeRobot stores it as
    a scalar); integers of other widths as int64, float16/float64 as float32; the rest as declared."""
    dtype, shape = spec["dtype"], tuple(spec["shape"])
    if dtype in ("video", "image"):
        return "float32", (shape[2], shape[0], shape[1])
    if dtype in ("uint8", "int8", "int16", "int32", "uint16", "uint32", "int64"):
        dtype = "int64"
    elif dtype in ("float16", "float64"):
        dtype = "float32"
    return dtype, (() if shape == (1,) else shape)


def tactile_feature(tactile_size: tuple[int, int]) -> dict:
    rows, cols = (int(n) for n in tactile_size)
    return {"dtype": "float32", "shape": (2, 3, rows, cols), "names": ["pads", "channels", "rows", "columns"],
            "description": "tactile pads at the grasp (left: tool +y, right: tool -y), each a touch_grid taxel "
                           "array looking down the peg; channels: normal force, tangential force across the "
                           "pad, tangential force towards the peg (N, pad frame), with noise"}


def tactile_size_of(feature_specs: dict) -> tuple[int, int] | None:
    """(rows, columns) of a dataset's tactile feature, None when it has none."""
    spec = feature_specs.get(TACTILE)
    if spec is None:
        return None
    shape = tuple(spec["shape"])
    return int(shape[2]), int(shape[3])


def features(image_size: int, tactile_size: tuple[int, int] | None = None) -> dict[str, dict]:
    """LeRobot feature specs (dtype, shape, names, description) for images of image_size pixels, with the
    tactile feature when tactile_size (rows, columns of taxels per pad) is given."""
    out = _features(image_size)
    if tactile_size is not None:
        out[TACTILE] = tactile_feature(tactile_size)
    return out


def _features(image_size: int) -> dict[str, dict]:
    s = image_size
    assert len(STATE_NAMES) == PROPRIO_DIM
    return {
        RGB: {"dtype": "video", "shape": (s, s, 3), "names": ["height", "width", "channels"],
              "description": "fixed camera 'front', RGB"},
        DEPTH: {"dtype": "float32", "shape": (s, s, 1), "names": ["height", "width", "channels"],
                "description": "fixed camera 'front', depth along the optical axis (m, as rendered), at most "
                               "3 m (the sky); an array, not a camera, so stock vision policies do not take it "
                               "for RGB"},
        STATE: {"dtype": "float32", "shape": (PROPRIO_DIM,), "names": STATE_NAMES,
                "description": "peg tip, world frame: position (m), linear velocity (m/s), orientation "
                               "quaternion (w, x, y, z), angular velocity (rad/s)"},
        FORCE_TORQUE: {"dtype": "float32", "shape": (FT_WINDOW, 6), "names": ["samples", "axes"],
                       "description": "last 32 wrist F/T readings at 1 kHz, oldest first: force (N) and torque "
                                      "(N m) the environment exerts on the tool, sensor frame (= world frame "
                                      "with the peg straight down), tared at reset, with noise"},
        ACTION: {"dtype": "float32", "shape": (3,), "names": ["dx", "dy", "dz"],
                 "description": "commanded displacement of the tip's goal at this step (m, world frame)"},
        REWARD: {"dtype": "float32", "shape": (1,), "names": None,
                 "description": "staged reward of the transition from this frame to the next"},
        DONE: {"dtype": "bool", "shape": (1,), "names": None,
               "description": "the episode ends after this frame's transition"},
        SUCCESS: {"dtype": "bool", "shape": (1,), "names": None,
                  "description": "the transition ends with a completed insertion"},
        FLOW: {"dtype": "float32", "shape": (s, s, 2), "names": ["height", "width", "uv"],
               "description": "optical flow from this frame to the next caused by the action, from kinematics "
                              "(pixels: columns right, rows down)"},
        FLOW_MASK: {"dtype": "bool", "shape": (s, s, 1), "names": ["height", "width", "valid"],
                    "description": "true where the flow is defined (not occluded at t+1, stays in the image)"},
        CONTACT_NEXT: {"dtype": "bool", "shape": (1,), "names": None,
                       "description": "contact in the next control cycle, detected from the F/T stream"},
        PARTNER: {"dtype": "int64", "shape": (1,), "names": None,
                  "description": "global index of the frame whose F/T and proprioception pair with this "
                                 "frame's images as a time-misaligned sample (-1: none)"},
        PARTNER_SHIFT: {"dtype": "int64", "shape": (1,), "names": None,
                        "description": "partner frame index minus this frame index (steps)"},
        TRUTH_CONTACT_NEXT: {"dtype": "bool", "shape": (1,), "names": None,
                             "description": "simulator truth: the tool touches the box during the transition"},
        TRUTH_PEG_POS: {"dtype": "float32", "shape": (3,), "names": ["x", "y", "z"],
                        "description": "peg tip relative to the centre of the hole's mouth (m, world axes)"},
        TRUTH_PEG_QUAT: {"dtype": "float32", "shape": (4,), "names": ["w", "x", "y", "z"],
                         "description": "peg orientation relative to the hole frame"},
        TRUTH_OUTCOME: {"dtype": "int64", "shape": (1,), "names": None,
                        "description": "outcome so far, after this frame's transition (the last frame: the episode's): "
                                       + ", ".join(f"{i} {o}" for i, o in enumerate(OUTCOME_LABELS))},
        POLICY: {"dtype": "int64", "shape": (1,), "names": None,
                 "description": "scripted policy that acted: " + ", ".join(f"{v} {k}" for k, v in POLICY_IDS.items())},
    }
