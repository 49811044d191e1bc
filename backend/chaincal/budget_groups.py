"""Names of the uncertainty budget's groups, shared by the adjustment that makes them and the code
that reads them (checks, advice, planner).

Every observation row and every consider parameter of the joint adjustment belongs to one group;
``adjusted.budget.groups[].group`` is the group's name and is shown to the operator as it is, so
the names are both identifiers and display strings. Code that looks a group up uses these
constants (and :func:`chain_link` / :func:`camera_intrinsics`), never a copy of the text: a group
renamed here is renamed everywhere.

The module imports nothing, so :mod:`chaincal.checks` can use it without importing the
adjustment.
"""

from __future__ import annotations

#: Prefix of every systematic (consider) group.
SYSTEMATIC = "systematic: "

# random groups: observation rows
ROBOT_CAPTURES = "robot captures"  #: corners of the robot camera's images
ROBOT_POSE_READINGS = "robot pose readings"  #: reflector readings and headings of the captures
TRACKER_REGISTRATION = "tracker registration"  #: nest readings
PLATE_SCALE_PRIOR = "plate scale prior"  #: prior rows of the estimated print scales
FLOOR_TILT_ESTIMATED = "floor tilt (per pose, estimated)"  #: tilt prior rows of the captures
CHAIN_LINK = "chain link"  #: prefix of the chain links' groups, :func:`chain_link`

#: The random groups that are each capture's own (the captures' consistency check reads them).
PER_CAPTURE = (ROBOT_CAPTURES, ROBOT_POSE_READINGS)

# systematic groups: consider parameters
PRINT_SCALE = SYSTEMATIC + "plate print scale"
FLOOR_TILT_COMMON = SYSTEMATIC + "floor tilt (common to the poses)"
FLOOR_TILT_PER_POSE = SYSTEMATIC + "floor tilt (per pose)"
TRACKER_LEVELLING = SYSTEMATIC + "tracker levelling"
HEADING_OFFSET = SYSTEMATIC + "heading offset"
_INTRINSICS = " camera intrinsics"


def chain_link(pair: str) -> str:
    """Group of the chain images of link ``pair`` (e.g. ``"P0-P1"``)."""
    return f"{CHAIN_LINK} {pair}"


def camera_intrinsics(camera: str) -> str:
    """Systematic group of the intrinsics of ``camera``."""
    return f"{SYSTEMATIC}{camera}{_INTRINSICS}"


def intrinsics_camera(group: str) -> str | None:
    """The camera whose intrinsics group ``group`` is (None for any other group)."""
    if group.startswith(SYSTEMATIC) and group.endswith(_INTRINSICS):
        return group[len(SYSTEMATIC):-len(_INTRINSICS)]
    return None


def is_floor_tilt(group: str) -> bool:
    """True for the floor tilt's groups (estimated per pose, held per pose, common)."""
    return group in (FLOOR_TILT_ESTIMATED, FLOOR_TILT_COMMON, FLOOR_TILT_PER_POSE)
