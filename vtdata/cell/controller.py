"""Operational-space impedance control of the iiwa, as in Lee et al. (2019).

The policy commands a Cartesian displacement at 20 Hz. `LinearTrajectory`
upsamples it to the 200 Hz controller: position, velocity and acceleration
along a straight line from the previous goal to the new one. The controller
turns each trajectory point into joint torques:

    a_u = a_des - kp (x - x_des) - kv (v - v_des)        (task-space acceleration, 6-D)
    F   = Lambda a_u                                      (Lambda = (J M^-1 J^T)^-1)
    tau = J^T F + c(q, qdot) + N^T M (kp_n (q0 - q) - kv_n qdot)

with c the gravity and Coriolis forces (MuJoCo's qfrc_bias) and N the dynamically
consistent null-space projector, which holds the elbow near a posture q0 without
disturbing the tip. Orientation is held at a fixed target. Gains are accelerations
per metre (1/s^2); the stiffness the tip feels is Lambda kp.

Call `torque` when MuJoCo's position- and velocity-dependent quantities match the
state (after mj_step1, or mj_forward): MuJoCo's split step computes them in mj_step1, before mj_step2 reads
the controls.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

# Floor of the Cholesky pivots of Lambda^-1 (1/kg): caps Lambda near singular poses.
MIN_PIVOT = 1e-6


@dataclass(frozen=True)
class ImpedanceGains:
    """Controller gains. kv = 2 zeta sqrt(kp) (critical damping for zeta = 1)."""

    kp_pos: float = 1500.0  # 1/s^2, translation
    kp_rot: float = 1500.0  # 1/s^2, rotation
    kp_null: float = 20.0  # 1/s^2, posture in the null space
    damping_ratio: float = 1.0
    null_damping_ratio: float = 1.0

    @property
    def kv_pos(self) -> float:
        return 2.0 * self.damping_ratio * np.sqrt(self.kp_pos)

    @property
    def kv_rot(self) -> float:
        return 2.0 * self.damping_ratio * np.sqrt(self.kp_rot)

    @property
    def kv_null(self) -> float:
        return 2.0 * self.null_damping_ratio * np.sqrt(self.kp_null)


class OperationalSpaceController:
    """Torques that make a site track a Cartesian position while holding an orientation."""

    def __init__(self, model: mujoco.MjModel, site: str, gains: ImpedanceGains, posture: np.ndarray):
        self.model = model
        self.site_id = model.site(site).id
        self.gains = gains
        self.posture = np.asarray(posture, dtype=float).copy()
        nv = model.nv
        self._jac = np.zeros((6, nv))
        self._jac_minv = np.zeros((6, nv))
        self._quat = np.zeros(4)
        self._rot_err = np.zeros(3)
        self._rot_des = np.zeros(9)
        self._quat_des = np.full(4, np.nan)
        self._quat_src = None
        self._m_vec = np.zeros(nv)
        self._a_u = np.zeros(6)
        self._force = np.zeros(6)
        self._null_force = np.zeros(6)
        self._lam_inv = np.zeros((6, 6))
        # Gains as plain floats: read every tick.
        self._kp, self._kv = gains.kp_pos, gains.kv_pos
        self._kp_rot, self._kv_rot = gains.kp_rot, gains.kv_rot
        self._kp_null, self._kv_null = gains.kp_null, gains.kv_null
        self.torque_low = model.actuator_ctrlrange[:, 0].copy()
        self.torque_high = model.actuator_ctrlrange[:, 1].copy()

    def torque(self, data: mujoco.MjData, x_des, v_des, a_des, quat_des) -> np.ndarray:
        """Joint torques (N m, clipped to the actuator limits) for one control tick.

        x_des, v_des, a_des: tip position (m), velocity (m/s), acceleration (m/s^2), world frame.
        quat_des: tip orientation (w, x, y, z), world frame.
        """
        m = self.model
        jac = self._jac
        mujoco.mj_jacSite(m, data, jac[:3], jac[3:], self.site_id)
        # J M^-1, row by row (M is symmetric), and Lambda^-1 = J M^-1 J^T, factorized
        # in place. Lambda is never formed: F = Lambda a is a Cholesky solve. Near a
        # singularity the factor's diagonal is floored (MIN_PIVOT), which bounds
        # Lambda instead of letting it blow up.
        mujoco.mj_solveM(m, data, self._jac_minv, jac)
        lam_inv = np.dot(self._jac_minv, jac.T, out=self._lam_inv)
        mujoco.mju_cholFactor(lam_inv, MIN_PIVOT)

        if quat_des is not self._quat_src:  # the target rarely changes: convert it once
            self._quat_src = quat_des
            self._quat_des = np.array(quat_des, dtype=float)
            mujoco.mju_quat2Mat(self._rot_des, self._quat_des)
        mujoco.mju_mat2Quat(self._quat, data.site_xmat[self.site_id])
        # Rotation taking the target to the current orientation: mju_subQuat gives it
        # in the target's frame; rotate it into the world.
        mujoco.mju_subQuat(self._rot_err, self._quat, self._quat_des)
        rot_err_world = self._rot_des.reshape(3, 3) @ self._rot_err

        twist = jac @ data.qvel
        a_u = self._a_u
        a_u[:3] = a_des - self._kp * (data.site_xpos[self.site_id] - x_des) - self._kv * (twist[:3] - v_des)
        a_u[3:] = -self._kp_rot * rot_err_world - self._kv_rot * twist[3:]
        force = self._force
        mujoco.mju_cholSolve(force, lam_inv, a_u)  # F = Lambda a_u

        # Null-space posture torque M (kp_n (q0 - q) - kv_n qdot), projected with
        # N^T = I - J^T Jbar^T, where Jbar^T y = Lambda (J M^-1) y.
        q = data.qpos[: m.nv]
        mujoco.mj_mulM(m, data, self._m_vec, self._kp_null * (self.posture - q) - self._kv_null * data.qvel)
        mujoco.mju_cholSolve(self._null_force, lam_inv, self._jac_minv @ self._m_vec)
        tau = jac.T @ (force - self._null_force)
        tau += data.qfrc_bias
        tau += self._m_vec
        np.minimum(tau, self.torque_high, out=tau)
        return np.maximum(tau, self.torque_low, out=tau)


class LinearTrajectory:
    """Straight-line upsampling of one 20 Hz displacement into controller ticks.

    From `start` to `goal` over `duration` seconds at constant velocity (so the
    desired acceleration is zero). `samples(n)` gives the targets of n evenly
    spaced ticks, each at the end of its interval, the last one at the goal.
    """

    def __init__(self, start: np.ndarray, goal: np.ndarray, duration: float):
        self.start = np.asarray(start, dtype=float).copy()
        self.goal = np.asarray(goal, dtype=float).copy()
        self.duration = duration
        self.velocity = (self.goal - self.start) / duration
        self.acceleration = np.zeros(3)

    def samples(self, n: int) -> np.ndarray:
        """(n, 3) positions (m) at t = duration * k / n, k = 1..n."""
        fractions = np.arange(1, n + 1)[:, None] / n
        return self.start + fractions * (self.goal - self.start)
