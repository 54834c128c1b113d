"""Inverse kinematics for start poses: damped least squares on a site's full pose."""

from __future__ import annotations

import mujoco
import numpy as np


def solve_ik(model: mujoco.MjModel, data: mujoco.MjData, site: int, target_pos, target_quat,
             seed: np.ndarray, *, iterations: int = 300, tol: float = 1e-6, damping: float = 1e-3,
             posture_gain: float = 0.05) -> np.ndarray:
    """Joint angles that put `site` at target_pos (m, world) with target_quat (w, x, y, z).

    Starts from `seed` and pulls the redundant degree of freedom towards it in
    the null space, so the same target always gives the same arm configuration.
    Leaves `data` at the solution (kinematics computed). Raises ValueError if the
    target is out of reach.
    """
    target_pos = np.asarray(target_pos, dtype=float)
    target_quat = np.asarray(target_quat, dtype=float)
    nv = model.nv
    q = np.asarray(seed, dtype=float).copy()
    jac = np.zeros((6, nv))
    err = np.zeros(6)
    quat = np.zeros(4)
    low, high = model.jnt_range[:, 0], model.jnt_range[:, 1]
    for it in range(iterations):
        # The posture pull can stall the last fraction of a millimetre; the
        # second half of the iterations solves the pose alone.
        pull = posture_gain if it < iterations // 2 else 0.0
        data.qpos[:nv] = q
        mujoco.mj_kinematics(model, data)
        mujoco.mj_comPos(model, data)
        err[:3] = target_pos - data.site_xpos[site]
        mujoco.mju_mat2Quat(quat, data.site_xmat[site])
        mujoco.mju_subQuat(err[3:], target_quat, quat)
        # mju_subQuat gives the error in the current site frame; the Jacobian is in the world.
        err[3:] = data.site_xmat[site].reshape(3, 3) @ err[3:]
        if np.linalg.norm(err) < tol:
            break
        mujoco.mj_jacSite(model, data, jac[:3], jac[3:], site)
        jjt = jac @ jac.T + damping * np.eye(6)
        dq = jac.T @ np.linalg.solve(jjt, err)
        null = np.eye(nv) - jac.T @ np.linalg.solve(jjt, jac)
        dq += null @ (pull * (seed - q))
        q = np.clip(q + dq, low, high)
    if np.linalg.norm(err[:3]) > 1e-4 or np.linalg.norm(err[3:]) > 1e-3:
        raise ValueError(f"target {target_pos.tolist()} is out of the arm's reach "
                         f"(residual {np.linalg.norm(err[:3]) * 1000:.1f} mm)")
    return q
