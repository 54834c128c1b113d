"""`vt/PegInsertion-v0`: a torque-controlled iiwa 7 inserting a peg into a box, seen by an RGB-D camera.

Timing (fixed, as in Lee et al. 2019): the policy acts at 20 Hz, the impedance
controller runs at 200 Hz, physics at 1 kHz. One `step` = 50 physics steps.

Action: the 3-D displacement of the peg tip's goal (m, world frame), each
component within +-max_displacement. The new goal is the old goal plus the
action, held no farther than max_goal_lead from the tip (this bounds the force
the arm can press with) and inside the workspace box.

Observation (dict):
- "rgb": (S, S, 3) uint8, the fixed camera "front" (S = image_size).
- "depth": (S, S, 1) float32, metres along the camera's optical axis, at most
  MAX_DEPTH (3 m; the sky reads 3 m).
  (Neither with camera=False: nothing is rendered, for policies on the privileged state.)
- "ft": (32, 6) float32, the last 32 wrist F/T readings at 1 kHz, oldest first:
  force (N) then torque (N m) that the environment exerts on the tool (peg),
  in the sensor frame, tared at reset, with Gaussian noise. The sensor frame is
  the tool frame: in the nominal orientation (peg straight down) it is the world
  frame, so pressing the peg down onto the box reads +F_z.
- "proprio": (13,) float32, the peg tip in the world frame: position (m, 3),
  linear velocity (m/s, 3), orientation quaternion (w, x, y, z, 4), angular
  velocity (rad/s, 3).
- "tactile" (only with tactile=True): (2, 3, rows, columns) float32, two taxel pads at the
  grasp on either side of the peg's root, looking down the peg (MuJoCo's touch_grid sensor:
  each taxel sums the peg's contact forces whose direction from the pad falls in it), channels
  normal / tangential-across / tangential-towards the peg, N, with Gaussian noise; see
  PegInsertionEnv.tactile_reading and vtdata.cell.scene.tactile_pad_frames.

Reward: the paper's staged reward (vtdata.cell.reward). Termination: on
completion (configurable) or on a simulation fault; truncation at max_steps.
`info` carries the outcome so far and the ground truth (see PegInsertionEnv.step).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np

from vtdata.cell.controller import ImpedanceGains, LinearTrajectory, OperationalSpaceController
from vtdata.cell.kinematics import solve_ik
from vtdata.cell.render import MAX_DEPTH, CameraRenderer
from vtdata.cell.reward import (
    OUTCOME_LABELS,
    Outcome,
    OutcomeParams,
    RewardParams,
    instant_outcome,
    staged_reward,
)
from vtdata.cell.scene import DEFAULT_PEG_SIZE, SceneSpec, build_scene_xml
from vtdata.cell.shapes import PEG_SHAPES, PegGeometry

POLICY_HZ = 20
CONTROL_HZ = 200
PHYSICS_HZ = 1000
PHYSICS_PER_CONTROL = PHYSICS_HZ // CONTROL_HZ  # 5
CONTROL_PER_STEP = CONTROL_HZ // POLICY_HZ  # 10
PHYSICS_PER_STEP = PHYSICS_HZ // POLICY_HZ  # 50
FT_WINDOW = 32
PROPRIO_DIM = 13
NOMINAL_QUAT = np.array([1.0, 0.0, 0.0, 0.0])  # tool frame = world frame: peg straight down
# Elbow-up posture the null-space term holds (rad); also the IK seed at reset.
POSTURE = np.array([0.0, 0.55, 0.0, -1.75, 0.0, 0.85, 0.0])
MAX_JOINT_SPEED = 20.0  # rad/s; above this the simulation has exploded (the iiwa's limit is < 2.5)


def _range(name: str, value, low_bound=-math.inf) -> tuple[float, float]:
    lo, hi = (float(v) for v in value)
    if not (math.isfinite(lo) and math.isfinite(hi)) or lo > hi or lo < low_bound:
        raise ValueError(f"{name} must be a (low, high) pair of finite numbers with low <= high"
                         f"{'' if low_bound == -math.inf else f' and low >= {low_bound}'}, got {value!r}")
    return lo, hi


@dataclass(frozen=True)
class CellConfig:
    """Every option of the cell, with its default. Lengths in mm where the name says so, else m."""

    peg: str = "square"  # one of PEG_SHAPES
    clearance_mm: float = 2.0  # diametral clearance between peg and hole
    hole_depth_mm: float = 40.0
    peg_size_mm: float | None = None  # characteristic width; None: DEFAULT_PEG_SIZE[peg]
    peg_length_mm: float = 80.0
    peg_mass_kg: float = 0.15
    friction: float = 0.3  # sliding friction coefficient, peg and box
    image_size: int = 128
    max_steps: int = 500  # time limit (20 Hz steps): 25 s
    max_displacement: float = 0.01  # m, bound of each action component per step
    max_goal_lead: float = 0.01  # m, how far the goal may run ahead of the tip
    ft_noise_force: float = 0.05  # N, standard deviation per sample
    ft_noise_torque: float = 0.002  # N m
    box_x_range: tuple[float, float] = (0.50, 0.62)  # m, box centre, world
    box_y_range: tuple[float, float] = (-0.12, 0.12)
    start_xy_offset: float = 0.10  # m, tip start within +- this of the hole axis (x and y)
    start_height_range: tuple[float, float] = (0.08, 0.18)  # m, tip start above the hole's mouth
    occlude: tuple[int, int] | None = None  # camera blacked out for steps [start, end)
    push_step: int | None = None  # step at which an external push on the arm starts
    push_force: tuple[float, float, float] = (0.0, 30.0, 0.0)  # N, world, applied at the flange
    push_duration: float = 0.2  # s
    terminate_on_completion: bool = True
    reward: RewardParams = field(default_factory=RewardParams)
    outcome: OutcomeParams = field(default_factory=OutcomeParams)
    gains: ImpedanceGains = field(default_factory=ImpedanceGains)
    camera_pos: tuple[float, float, float] = (1.35, 1.15, 0.95)
    camera_target: tuple[float, float, float] = (0.45, 0.0, 0.30)
    camera_fovy: float = 45.0  # degrees
    tactile: bool = False  # tactile pads at the grasp: observation "tactile"
    tactile_size: tuple[int, int] = (16, 16)  # taxels per pad (rows, columns)
    tactile_fov: tuple[float, float] = (30.0, 30.0)  # degrees, half-angles across / towards the peg
    tactile_noise: float = 0.02  # N, standard deviation per taxel and channel
    camera: bool = True  # False: no rendering, the observation has no rgb / depth (privileged-state policies)

    def __post_init__(self):
        if self.peg not in PEG_SHAPES:
            raise ValueError(f"unknown peg {self.peg!r}; choose one of: {', '.join(PEG_SHAPES)}")
        if not (isinstance(self.image_size, (int, np.integer)) and not isinstance(self.image_size, bool)
                and 16 <= self.image_size <= 1024):
            raise ValueError(f"image_size must be an integer in [16, 1024] pixels, got {self.image_size!r}")
        checks = {
            "clearance_mm": (self.clearance_mm, 0.0, 20.0),
            "hole_depth_mm": (self.hole_depth_mm, 5.0, 100.0),
            "peg_length_mm": (self.peg_length_mm, 20.0, 300.0),
            "peg_mass_kg": (self.peg_mass_kg, 0.01, 5.0),
            "friction": (self.friction, 0.0, 2.0),
            "max_displacement": (self.max_displacement, 1e-4, 0.05),
            "max_goal_lead": (self.max_goal_lead, 1e-4, 0.05),
            "push_duration": (self.push_duration, 0.0, 10.0),
            "camera_fovy": (self.camera_fovy, 1.0, 170.0),
        }
        for name, (value, lo, hi) in checks.items():
            if not (isinstance(value, (int, float, np.number)) and math.isfinite(value) and lo <= value <= hi):
                raise ValueError(f"{name} must be a number in [{lo:g}, {hi:g}], got {value!r}")
        if self.clearance_mm <= 0:
            raise ValueError(f"clearance_mm must be > 0 (a peg cannot fit a hole of its own size), "
                             f"got {self.clearance_mm!r}")
        if self.peg_size_mm is not None and not (5.0 <= self.peg_size_mm <= 100.0):
            raise ValueError(f"peg_size_mm must be in [5, 100] or None, got {self.peg_size_mm!r}")
        if self.peg_length_mm <= self.hole_depth_mm:
            raise ValueError(f"peg_length_mm ({self.peg_length_mm}) must exceed hole_depth_mm "
                             f"({self.hole_depth_mm}) or the peg cannot reach the bottom")
        if not (isinstance(self.max_steps, (int, np.integer)) and self.max_steps >= 1):
            raise ValueError(f"max_steps must be an integer >= 1, got {self.max_steps!r}")
        for name in ("ft_noise_force", "ft_noise_torque"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"{name} must be >= 0, got {v!r}")
        _range("box_x_range", self.box_x_range)
        _range("box_y_range", self.box_y_range)
        _range("start_height_range", self.start_height_range, low_bound=0.0)
        if not (0.0 <= self.start_xy_offset <= 0.3):
            raise ValueError(f"start_xy_offset must be in [0, 0.3] m, got {self.start_xy_offset!r}")
        if self.occlude is not None:
            start, end = self.occlude
            if not (0 <= start < end):
                raise ValueError(f"occlude must be (start, end) steps with 0 <= start < end, got {self.occlude!r}")
        if self.push_step is not None and self.push_step < 0:
            raise ValueError(f"push_step must be >= 0 or None, got {self.push_step!r}")
        if not isinstance(self.tactile, bool):
            raise ValueError(f"tactile must be true or false, got {self.tactile!r}")
        if not isinstance(self.camera, bool):
            raise ValueError(f"camera must be true or false, got {self.camera!r}")
        if len(tuple(self.tactile_size)) != 2 or not all(
                isinstance(n, (int, np.integer)) and not isinstance(n, bool) and 1 <= n <= 64
                for n in self.tactile_size):
            raise ValueError(f"tactile_size must be (rows, columns), whole numbers in [1, 64], got "
                             f"{self.tactile_size!r}")
        if len(tuple(self.tactile_fov)) != 2 or not (0 < float(self.tactile_fov[0]) <= 180
                                                     and 0 < float(self.tactile_fov[1]) <= 90):
            raise ValueError(f"tactile_fov must be (across, towards) half-angles in degrees, in (0, 180] and "
                             f"(0, 90], got {self.tactile_fov!r}")
        if not (math.isfinite(self.tactile_noise) and self.tactile_noise >= 0):
            raise ValueError(f"tactile_noise must be >= 0 (N), got {self.tactile_noise!r}")
        if len(self.push_force) != 3 or not all(math.isfinite(f) for f in self.push_force):
            raise ValueError(f"push_force must be 3 finite numbers (N), got {self.push_force!r}")

    @property
    def peg_size(self) -> float:
        """Characteristic peg width (m)."""
        return DEFAULT_PEG_SIZE[self.peg] if self.peg_size_mm is None else self.peg_size_mm / 1000.0

    @property
    def hole_depth(self) -> float:
        return self.hole_depth_mm / 1000.0

    def scene_spec(self) -> SceneSpec:
        return SceneSpec(
            peg=self.peg, peg_size=self.peg_size, peg_length=self.peg_length_mm / 1000.0,
            clearance=self.clearance_mm / 1000.0, hole_depth=self.hole_depth, friction=self.friction,
            image_size=self.image_size, camera_pos=tuple(self.camera_pos),
            camera_target=tuple(self.camera_target), camera_fovy=self.camera_fovy,
            timestep=1.0 / PHYSICS_HZ, peg_mass=self.peg_mass_kg, housing_mass=0.25,
            tactile_size=tuple(int(n) for n in self.tactile_size) if self.tactile else None,
            tactile_fov=tuple(float(v) for v in self.tactile_fov),
        )

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


class PegInsertionEnv(gym.Env):
    """The MuJoCo peg-insertion cell. Options are the fields of CellConfig, as keywords."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": POLICY_HZ}

    def __init__(self, render_mode: str | None = None, **options):
        try:
            self.config = CellConfig(**options)
        except TypeError as exc:  # an unknown keyword
            known = ", ".join(f.name for f in dataclasses.fields(CellConfig))
            raise TypeError(f"{exc}; PegInsertion-v0 accepts: {known}") from None
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.render_mode = render_mode
        cfg = self.config
        self.model = mujoco.MjModel.from_xml_string(build_scene_xml(cfg.scene_spec()))
        self.data = mujoco.MjData(self.model)
        m = self.model
        self._tip = m.site("peg_tip").id
        self._hole_top = m.site("hole_top").id
        self._box = m.body("box").id
        self._push_body = m.body("flange").id
        # sensordata: F/T force (3), torque (3), then the tool-box contact count (1).
        self._sensor_view = self.data.sensordata[:7]
        self._sensor_buffer = np.zeros((PHYSICS_PER_STEP, 7))
        self.hole_radius = PegGeometry(cfg.peg, cfg.peg_size).inscribed_radius + cfg.clearance_mm / 2000.0
        self.controller = OperationalSpaceController(m, "peg_tip", cfg.gains, POSTURE)
        self.renderer = CameraRenderer(m, "front", cfg.image_size) if cfg.camera else None

        s = cfg.image_size
        spaces = {
            "rgb": gym.spaces.Box(0, 255, (s, s, 3), np.uint8),
            "depth": gym.spaces.Box(0.0, MAX_DEPTH, (s, s, 1), np.float32),
            "ft": gym.spaces.Box(-np.inf, np.inf, (FT_WINDOW, 6), np.float32),
            "proprio": gym.spaces.Box(-np.inf, np.inf, (PROPRIO_DIM,), np.float32),
        }
        if not cfg.camera:
            del spaces["rgb"], spaces["depth"]
        self._tactile_view = None
        if cfg.tactile:
            rows, cols = (int(n) for n in cfg.tactile_size)
            start = int(m.sensor("tactile_left").adr[0])
            n = 3 * rows * cols
            if int(m.sensor("tactile_right").adr[0]) != start + n:
                raise RuntimeError("the tactile sensors' data are not contiguous")
            self._tactile_view = self.data.sensordata[start:start + 2 * n]
            self._tactile_shape = (2, 3, rows, cols)
            spaces["tactile"] = gym.spaces.Box(-np.inf, np.inf, self._tactile_shape, np.float32)
        self.observation_space = gym.spaces.Dict(spaces)
        d = cfg.max_displacement
        self.action_space = gym.spaces.Box(-d, d, (3,), np.float32)
        # Goals stay in this box (m, world): above the table, in front of the robot.
        self.workspace_low = np.array([0.30, -0.35, 0.005])
        self.workspace_high = np.array([0.80, 0.35, 0.45])

        self._ft_buffer = self._sensor_buffer[:, :6]  # raw F/T readings of the last step (a view)
        self._ft_window = np.zeros((FT_WINDOW, 6))
        self._tare = np.zeros(6)
        self._goal = np.zeros(3)
        self._step = 0
        self._outcome = Outcome.FAILED
        self._return = 0.0
        self._last_obs = None
        self._fault = ""
        self.controller_log: list | None = None  # when a list, every control tick's torques go in it

    # ------------------------------------------------------------------ reset
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        cfg, m, d = self.config, self.model, self.data
        rng = self.np_random
        box_xy = np.array([rng.uniform(*cfg.box_x_range), rng.uniform(*cfg.box_y_range)])
        m.body_pos[self._box, :2] = box_xy
        mujoco.mj_resetData(m, d)
        mujoco.mj_kinematics(m, d)
        hole_top = d.site_xpos[self._hole_top].copy()
        start = hole_top + np.array([
            rng.uniform(-cfg.start_xy_offset, cfg.start_xy_offset),
            rng.uniform(-cfg.start_xy_offset, cfg.start_xy_offset),
            rng.uniform(*cfg.start_height_range),
        ])
        q = solve_ik(m, d, self._tip, start, NOMINAL_QUAT, POSTURE)
        d.qpos[:] = q
        d.qvel[:] = 0.0
        mujoco.mj_forward(m, d)
        self._goal = d.site_xpos[self._tip].copy()
        self._step = 0
        self._outcome = Outcome.FAILED
        self._return = 0.0
        self._fault = ""
        # Hold the start pose for one policy period: the F/T window fills with
        # real readings, and the tare is their noise-free mean at rest.
        self._simulate(LinearTrajectory(self._goal, self._goal, 1.0 / POLICY_HZ))
        self._tare = self._ft_buffer[-FT_WINDOW:].mean(axis=0)
        d.time = 0.0
        self._fill_ft_window()
        obs = self._observation()
        self._last_obs = obs
        return obs, self._info(contact=False)

    # ------------------------------------------------------------------- step
    def step(self, action):
        """Move the tip's goal by `action` (m, world, 3 components) and simulate 50 ms.

        info: `outcome` (the best so far: "failed", "touched", "inserted",
        "completed") and the same as one-hot booleans; `contact` (ground truth:
        the tool touched the box during this step); `peg_pos_in_hole` (m) and
        `peg_quat_in_hole` (w, x, y, z), the tip in the hole frame; `hole_pos`
        (m, world); `goal_pos` (m, world: where the impedance controller pulls the tip);
        `step`; `episode_return`; `sim_fault` ("" or the fault that
        ended the episode: "nan_state", "mujoco_warning:...", "exploded_velocity").
        """
        if self._last_obs is None:
            raise RuntimeError("call reset() before step()")
        action = self._check_action(action)
        cfg, d = self.config, self.data
        if self._fault:
            raise RuntimeError(f"the episode ended with a simulation fault ({self._fault}); call reset()")
        tip = d.site_xpos[self._tip]
        goal = np.clip(self._goal + action, self.workspace_low, self.workspace_high)
        lead = goal - tip
        dist = float(np.linalg.norm(lead))
        if dist > cfg.max_goal_lead:
            goal = tip + lead * (cfg.max_goal_lead / dist)
        trajectory = LinearTrajectory(self._goal, goal, 1.0 / POLICY_HZ)
        self._goal = goal

        contact = self._simulate(trajectory, push=True)
        self._step += 1
        fault = self._fault or self._detect_fault()
        if fault:
            self._fault = fault
            info = self._info(contact=contact)
            return self._last_obs, 0.0, True, False, info

        self._fill_ft_window()
        obs = self._observation()
        self._last_obs = obs
        s = self.peg_in_hole()[0]
        reward = staged_reward(s, cfg.hole_depth, cfg.reward)
        self._return += reward
        self._outcome = max(self._outcome, instant_outcome(s, contact, cfg.hole_depth, self.hole_radius,
                                                           cfg.outcome))
        terminated = cfg.terminate_on_completion and self._outcome == Outcome.COMPLETED
        truncated = not terminated and self._step >= cfg.max_steps
        return obs, reward, terminated, truncated, self._info(contact=contact)

    # ---------------------------------------------------------------- helpers
    def _check_action(self, action) -> np.ndarray:
        a = np.asarray(action, dtype=np.float64)
        if a.shape != (3,):
            raise ValueError(f"action must have shape (3,) (a tip displacement in m), got shape {a.shape}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"action must be finite, got {a.tolist()}")
        bound = self.config.max_displacement
        return np.clip(a, -bound, bound)

    def _simulate(self, trajectory: LinearTrajectory, push: bool = False) -> bool:
        """Run one policy period (50 physics steps). Returns whether the tool touched the box.

        The controller acts every 5th physics step; every physics step's sensor
        reading (F/T and the tool-box contact sensor) goes into the step buffer.
        """
        m, d, cfg = self.model, self.data, self.config
        push_window = None
        if push and cfg.push_step is not None:
            t0 = cfg.push_step / POLICY_HZ
            push_window = (t0, t0 + cfg.push_duration)
        buffer, sensors = self._sensor_buffer, self._sensor_view
        step1, step2, step, torque = mujoco.mj_step1, mujoco.mj_step2, mujoco.mj_step, self.controller.torque
        targets = trajectory.samples(CONTROL_PER_STEP)
        v_des, a_des = trajectory.velocity, trajectory.acceleration
        i = 0
        for tick in range(CONTROL_PER_STEP):
            x_des = targets[tick]
            step1(m, d)
            d.ctrl[:] = torque(d, x_des, v_des, a_des, NOMINAL_QUAT)
            if self.controller_log is not None:
                self.controller_log.append(d.ctrl.copy())
            if push_window is not None:
                t = self._step / POLICY_HZ + tick / CONTROL_HZ
                inside = push_window[0] <= t < push_window[1]
                d.xfrc_applied[self._push_body, :3] = cfg.push_force if inside else 0.0
            step2(m, d)
            buffer[i] = sensors
            for j in range(1, PHYSICS_PER_CONTROL):
                step(m, d)
                buffer[i + j] = sensors
            i += PHYSICS_PER_CONTROL
        d.xfrc_applied[self._push_body, :3] = 0.0
        return bool(buffer[:, 6].any())

    def _fill_ft_window(self):
        cfg = self.config
        raw = self._ft_buffer[-FT_WINDOW:]
        noise = self.np_random.standard_normal((FT_WINDOW, 6))
        noise[:, :3] *= cfg.ft_noise_force
        noise[:, 3:] *= cfg.ft_noise_torque
        # MuJoCo reports what the flange side exerts on the tool; the environment's
        # wrench on the tool is its change from rest, with the opposite sign.
        self._ft_window = (self._tare - raw) + noise

    def _detect_fault(self) -> str:
        d = self.data
        if not (np.all(np.isfinite(d.qpos)) and np.all(np.isfinite(d.qvel))):
            return "nan_state"
        counts = d.warning.number
        if counts.any():
            bad = [mujoco.mjtWarning(i).name for i in np.flatnonzero(counts)]
            return "mujoco_warning:" + ",".join(bad)
        if np.max(np.abs(d.qvel)) > MAX_JOINT_SPEED:
            return "exploded_velocity"
        return ""

    def _observation(self) -> dict[str, np.ndarray]:
        d = self.data
        cfg = self.config
        obs = {}
        if cfg.camera:
            rgb, depth = self.renderer.render(d)
            if cfg.occlude is not None and cfg.occlude[0] <= self._step < cfg.occlude[1]:
                rgb = np.zeros_like(rgb)
                depth = np.zeros_like(depth)
            obs = {"rgb": rgb, "depth": depth[..., None]}
        obs["ft"] = self._ft_window.astype(np.float32)
        obs["proprio"] = self._proprio().astype(np.float32)
        if self._tactile_view is not None:
            obs["tactile"] = self.tactile_reading()
        return obs

    def tactile_reading(self, noise: bool = True) -> np.ndarray:
        """(2, 3, rows, columns) float32: the left and right pads' taxel images now, channels normal force,
        tangential force across the pad (x), tangential force towards the peg (y), in N, each the sum of the
        peg's contact forces whose direction from the pad falls in the taxel (MuJoCo's touch_grid), in the
        pad's frame; plus Gaussian noise of tactile_noise N (drawn from the env's generator) unless
        noise=False."""
        if self._tactile_view is None:
            raise RuntimeError("this cell has no tactile pads: make it with tactile=True")
        reading = self._tactile_view.reshape(self._tactile_shape).astype(np.float64)
        if noise and self.config.tactile_noise > 0:
            reading = reading + self.config.tactile_noise * self.np_random.standard_normal(reading.shape)
        return reading.astype(np.float32)

    def _proprio(self) -> np.ndarray:
        m, d = self.model, self.data
        vel = np.zeros(6)  # MuJoCo's order: angular then linear
        mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_SITE, self._tip, vel, 0)
        quat = np.zeros(4)
        mujoco.mju_mat2Quat(quat, d.site_xmat[self._tip])
        return np.concatenate([d.site_xpos[self._tip], vel[3:], quat, vel[:3]])

    def peg_in_hole(self) -> tuple[np.ndarray, np.ndarray]:
        """Peg tip position (m) and orientation quaternion (w, x, y, z) in the hole frame."""
        d = self.data
        pos = d.site_xpos[self._tip] - d.site_xpos[self._hole_top]
        quat = np.zeros(4)
        mujoco.mju_mat2Quat(quat, d.site_xmat[self._tip])
        return pos, quat

    def teleport_tip(self, position) -> None:
        """Put the arm at rest with the peg tip at `position` (m, world), peg straight down.

        The controller's goal moves there too. For tests and hand-placed studies;
        penetrating the box is the caller's responsibility.
        """
        m, d = self.model, self.data
        d.qpos[:] = solve_ik(m, d, self._tip, np.asarray(position, float), NOMINAL_QUAT, POSTURE)
        d.qvel[:] = 0.0
        mujoco.mj_forward(m, d)
        self._goal = d.site_xpos[self._tip].copy()

    def hole_position(self) -> np.ndarray:
        """World position of the centre of the hole's mouth (m): ground truth, for scripted policies."""
        return self.data.site_xpos[self._hole_top].copy()

    def body_poses(self) -> np.ndarray:
        """(nbody, 4, 4) world-from-body transforms of every body now (body 0 is the world)."""
        d = self.data
        poses = np.zeros((self.model.nbody, 4, 4))
        poses[:, :3, :3] = d.xmat.reshape(-1, 3, 3)
        poses[:, :3, 3] = d.xpos
        poses[:, 3, 3] = 1.0
        return poses

    def raw_force_torque(self) -> np.ndarray:
        """The newest untared, noise-free F/T reading (MuJoCo's sign: flange on tool), sensor frame."""
        return self._ft_buffer[-1].copy()

    def _info(self, contact: bool) -> dict[str, Any]:
        pos, quat = self.peg_in_hole()
        outcome = self._outcome
        info = {label: outcome.label == label for label in OUTCOME_LABELS}
        info.update(
            outcome=outcome.label,
            contact=bool(contact),
            peg_pos_in_hole=pos.copy(),
            peg_quat_in_hole=quat,
            hole_pos=self.hole_position(),
            goal_pos=self._goal.copy(),
            step=self._step,
            episode_return=self._return,
            sim_fault=self._fault,
        )
        return info

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        if self.renderer is None:
            raise RuntimeError("this cell was made with camera=False: it renders nothing")
        return self.renderer.render(self.data)[0]

    def close(self):
        if getattr(self, "renderer", None) is not None:
            self.renderer.close()
            self.renderer = None
