"""Robot stages of :func:`simulate_scene`: mount, captures, heading alignment, evaluation shots.

Frames: W (scene), TCS (tracker), RCS (robot), CCS (robot camera); lengths mm, angles deg.
"""

from __future__ import annotations

import math
import time

import numpy as np

from ..geometry import inv_H, transform_points
from .layout import base_robot_pose, robot_mount, robot_pose_w
from .readings import as_list, SimRobot, Setup
from .render import render_view
from .visibility import in_image, plate_ok


def make_robot(st: Setup, robot_seed: int | None) -> SimRobot:
    """The robot's mount (from ``robot_seed`` if given) and its nominal pose seeing P_n."""
    # robot_seed: the same robot (camera mount, reflector) in several set-ups, as in a study
    H_rcs_ccs, reflector_rcs = robot_mount(
        st.rng.robot if robot_seed is None else np.random.default_rng([int(robot_seed), 4711]))
    base_xy, base_yaw = base_robot_pose(st.pn, H_rcs_ccs, st.rng.robot)
    return SimRobot(H_rcs_ccs, reflector_rcs, base_xy, base_yaw)


def robot_captures(st: Setup, rob: SimRobot, captures: int,
              capture_spread_mm: float) -> tuple[list, list, list[float]]:
    """Render the robot captures of P_n (``robot/NN.png``) with their pose readings.

    The first capture is at the nominal pose, the others within +-``capture_spread_mm`` (x, y)
    and +-5 deg of it, each resampled until P_n is seen at 15-60 deg.

    Returns
    -------
    (bundle ``captures`` entries, truth entries with ``H_tcs_rcs``, ``H_ccs_p0`` (4, 4), render
    times [s])
    """
    cam_rob, pn, r_robot = st.cam_rob, st.pn, st.rng.robot
    caps, truth_caps, t_rob = [], [], []
    for k in range(max(0, int(captures))):
        tilt = st.tilt()
        for attempt in range(1000):
            if k == 0 and attempt == 0:
                xy, yaw = rob.base_xy.copy(), rob.base_yaw
            else:
                xy = rob.base_xy + r_robot.uniform(-capture_spread_mm, capture_spread_mm, 2)
                yaw = rob.base_yaw + r_robot.uniform(-5, 5)
            H_w_rcs = robot_pose_w(xy, yaw, tilt)
            H_w_ccs = H_w_rcs @ rob.H_rcs_ccs
            if plate_ok(cam_rob, H_w_ccs, pn, st.plates, (15.0, 60.0)):
                break
        else:
            raise RuntimeError("could not place the robot for a capture")
        t0 = time.perf_counter()
        img = render_view(cam_rob, inv_H(H_w_ccs), st.plates, st.rng.img, st.noise)
        rel = f"robot/{k + 1:02d}.png"
        st.write(rel, img)
        t_rob.append(time.perf_counter() - t0)
        H_tcs_rcs = st.H_tcs_w @ H_w_rcs
        caps.append({"image": rel, "camera": "robot", "plate": pn.name,
                     "robot_pose": st.read.pose(H_tcs_rcs, rob.reflector_rcs)})
        truth_caps.append({"image": rel, "H_tcs_rcs": as_list(H_tcs_rcs), "tilt_deg": list(tilt),
                           "yaw_deg": math.degrees(math.atan2(H_tcs_rcs[1, 0], H_tcs_rcs[0, 0])),
                           "reflector_tcs": as_list(transform_points(H_tcs_rcs, rob.reflector_rcs)[0]),
                           "H_ccs_p0": as_list(inv_H(H_w_ccs) @ st.p0.H_w_p)})
    return caps, truth_caps, t_rob


def heading_readings(st: Setup, rob: SimRobot) -> tuple[dict, dict]:
    """About 12 pose readings of the robot turning on the spot near its nominal position (IMU).

    Returns
    -------
    (bundle ``heading_alignment`` block, truth block: ``H_tcs_rcs`` (4, 4) per reading and the
    turning centre (3,) [mm, TCS])
    """
    r_imu, H_tcs_w = st.rng.imu, st.H_tcs_w
    c_w = np.array([rob.base_xy[0] + r_imu.uniform(-300, 300), rob.base_xy[1] - r_imu.uniform(300, 800)])
    start = r_imu.uniform(-180, 180)
    readings, truth_h = [], []
    for j in range(12):
        yaw = start + 30.0 * j + r_imu.uniform(-5, 5)
        H_tcs_rcs = H_tcs_w @ robot_pose_w(c_w, yaw)
        readings.append(st.read.pose(H_tcs_rcs, rob.reflector_rcs))
        truth_h.append(as_list(H_tcs_rcs))
    truth = {"H_tcs_rcs": truth_h, "centre_tcs": as_list(transform_points(H_tcs_w, [[*c_w, 0.0]])[0])}
    return {"readings": readings}, truth


def _reference_point(st: Setup, rob: SimRobot) -> tuple[np.ndarray, float, np.ndarray]:
    """Home pose of the evaluation and the reference point 2-4 m in front of it.

    Returns
    -------
    (home position (2,) [mm, W], home yaw [deg, W], reference point (3,) [mm, W])
    """
    r_eval = st.rng.evaluation
    home_xy = rob.base_xy + r_eval.uniform(-500, 500, 2)
    home_yaw = rob.base_yaw + r_eval.uniform(-60, 60)
    H_w_home = robot_pose_w(home_xy, home_yaw) @ rob.H_rcs_ccs
    fwd = H_w_home[:3, 2].copy()
    fwd[2] = 0
    fwd /= np.linalg.norm(fwd)
    side = np.array([-fwd[1], fwd[0], 0.0])
    p_ref_w = (H_w_home[:3, 3] + fwd * r_eval.uniform(2000, 4000)
               + side * r_eval.uniform(-500, 500))
    p_ref_w[2] = r_eval.uniform(200, 1200)
    return home_xy, home_yaw, p_ref_w


def _shots(st: Setup, rob: SimRobot, shots: int, shot_images: bool, home_xy: np.ndarray,
           home_yaw: float, p_ref_w: np.ndarray) -> tuple[list, list]:
    """Evaluation shots of the reference point ``p_ref_w`` (3,) [mm, W] from around the home pose.

    Each shot: the point's pixel reading and the robot's pose reading; with ``shot_images`` also
    ``eval/NN.png`` showing the reference mark.

    Returns
    -------
    (bundle ``shots``, truth shots with ``H_tcs_rcs`` (4, 4) and the exact ``point_px`` (2,))
    """
    cam_rob, r_eval = st.cam_rob, st.rng.evaluation
    if shot_images:
        (st.out_dir / "eval").mkdir(parents=True, exist_ok=True)
    shot_list, truth_shots = [], []
    for m in range(int(shots)):
        tilt = st.tilt()
        for attempt in range(2000):
            xy = home_xy + r_eval.uniform(-600, 600, 2)
            yaw = home_yaw + r_eval.uniform(-12, 12)
            H_w_rcs = robot_pose_w(xy, yaw, tilt)
            H_ccs_w = inv_H(H_w_rcs @ rob.H_rcs_ccs)
            p_c = transform_points(H_ccs_w, p_ref_w)
            if 1500 < p_c[0, 2] < 4500 and in_image(cam_rob, p_c, 0.05):
                break
        else:
            raise RuntimeError("could not place the robot for an evaluation shot")
        uv = cam_rob.project(p_c)[0]
        H_tcs_rcs = st.H_tcs_w @ H_w_rcs
        shot = {"point_px": as_list(st.read.px(uv)), "robot_pose": st.read.pose(H_tcs_rcs, rob.reflector_rcs)}
        if shot_images:
            rel = f"eval/{m + 1:02d}.png"
            img = render_view(cam_rob, H_ccs_w, [], st.rng.img, st.noise, marks=[(p_ref_w, 6.0)])
            st.write(rel, img)
            shot["image"] = rel
        shot_list.append(shot)
        truth_shots.append({"H_tcs_rcs": as_list(H_tcs_rcs), "point_px": as_list(uv)})
    return shot_list, truth_shots


def evaluation_block(st: Setup, rob: SimRobot, shots: int, shot_images: bool) -> tuple[list, dict, dict]:
    """The evaluation: a tracker-measured reference point and ``shots`` robot shots of it.

    Returns
    -------
    (true reference point (3,) [mm, TCS], bundle ``evaluation`` block, truth ``evaluation`` block)
    """
    home_xy, home_yaw, p_ref_w = _reference_point(st, rob)
    p_ref_tcs = transform_points(st.H_tcs_w, p_ref_w)[0]
    shot_list, truth_shots = _shots(st, rob, shots, shot_images, home_xy, home_yaw, p_ref_w)
    block = {"reference_point_tcs": as_list(st.read.track(p_ref_tcs)), "shots": shot_list}
    return as_list(p_ref_tcs), block, {"shots": truth_shots}
