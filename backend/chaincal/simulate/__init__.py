"""Synthetic bundles of the paper's set-up: rendered ChArUco chain, robot captures, tracker readings.

:func:`simulate_scene` lays out Scene A (reference plate P0, one intermediate plate, observed plate
P2, about 0.9 m apart) or Scene B (P0 turned by about 180 degrees about the vertical, two
intermediate plates, observed plate P3, about 1.3 m apart), renders the auxiliary-camera chain
images and the robot-camera captures with a physically based ray caster, simulates the laser
tracker (Leica AT901 noise), the robot heading (or IMU plus heading alignment) and, optionally, an
evaluation with a tracker-measured reference point. It writes a ``chaincal-bundle/1`` folder plus
``truth.json`` with every true transform.

Frames (all lengths mm, angles deg, ``H_a_b`` maps points of frame b into frame a):

* ``W``   -- internal scene frame (floor, z up); not written.
* ``TCS`` -- laser tracker, levelled (z up), a few metres from the plates.
* ``PCS`` -- plate frame = OpenCV ChArUco board frame (origin top-left outer corner, x right,
  y down, z into the board). The printed face looks towards -z.
* ``RCS`` -- robot, z up, on the floor (zero roll and pitch).
* ``CCS`` / ``ACS`` -- OpenCV camera frames (x right, y down, z forward) of the robot and the
  auxiliary camera.

Rendering: for every output pixel the undistorted normalised image coordinates are interpolated
from a coarse grid computed with :meth:`CameraModel.normalize`; the ray is intersected with each
plate plane (a homography per plate), mapped into a pre-filtered texture of the board made with
:func:`targets.render_plate` at about twice the image's sampling and averaged over 2 x 2 samples
per pixel (the sensor integrates over the pixel's area), composited by depth over a textured
grey background, then blurred (sigma 0.6 px) and corrupted with Gaussian noise (sigma 8 grey
levels; render.py says why).

Print errors (``print_scale``): a plate may be printed at a scale factor ``s`` other than 1 (the
chessboard and markers are ``s`` times their nominal size, scaled about the plate origin, the
board's top-left outer corner, in the plate plane). The bundle states the nominal plate sizes,
``truth.json`` the printed ones (``plates``) and the factors (``plate_scale``); the plates' poses,
the reflector nests (physical objects at their stated positions) and the white margins do not
change.

Package layout: :mod:`.cameras` (cameras, plates, print scales, tracker noise), :mod:`.render`
(:class:`ScenePlate` and the ray caster :func:`render_view`), :mod:`.visibility` (checks used
while sampling poses), :mod:`.layout` (plates, camera and robot poses in W) and :mod:`.scene`
(:func:`simulate_scene` and its set-up and aux-image stages), :mod:`.robot` (its robot stages)
and :mod:`.readings` (random streams, instrument readings, shared state).
"""

from __future__ import annotations

from ..geometry import Rz_deg
from .cameras import (MAX_PRINT_ERROR, NEST_OFFSET_MM, PIXEL_SIGMA, YAW_SIGMA_DEG, look_at, plate_pose,
                      scaled_camera, wrap_deg, aux_camera, plate_specs, print_scales, robot_camera,
                      scaled_spec, tracker_sigma_mm)
from .layout import (base_robot_pose, plate_centre, plate_layout, nest_camera, robot_mount, robot_pose_w,
                     sample_chain_camera)
from .render import IMAGE_BLUR_SIGMA, IMAGE_NOISE_SIGMA, ScenePlate, render_view
from .readings import as_list
from .scene import BUNDLE_FORMAT, simulate_scene
from .visibility import in_image, occluded, plate_ok, plate_points, r_max, view_angle_deg

__all__ = [
    "simulate_scene",
    "robot_camera",
    "aux_camera",
    "plate_specs",
    "tracker_sigma_mm",
    "render_view",
    "ScenePlate",
    "NEST_OFFSET_MM",
    "print_scales",
]

# names other modules use as ``simulate.<name>`` (planner) or import directly; see __all__ for
# the public ones
_REEXPORTED = (Rz_deg, MAX_PRINT_ERROR, PIXEL_SIGMA, YAW_SIGMA_DEG, look_at, plate_pose,
               scaled_camera, wrap_deg, scaled_spec, base_robot_pose, plate_centre, plate_layout,
               nest_camera, robot_mount, robot_pose_w, sample_chain_camera, IMAGE_BLUR_SIGMA,
               IMAGE_NOISE_SIGMA, BUNDLE_FORMAT, as_list, in_image, occluded, plate_ok,
               plate_points, r_max, view_angle_deg)
