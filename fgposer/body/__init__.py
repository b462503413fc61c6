"""The body model: skeleton, anthropometry, range of motion, keypoints, forward kinematics."""

from fgposer.body.keypoints import LAYOUTS, KeypointLayout
from fgposer.body.kinematics import Pose, forward_kinematics
from fgposer.body.segments import JOINT_NAMES, canonical_segment
from fgposer.body.skeleton import Skeleton

__all__ = [
    "JOINT_NAMES", "LAYOUTS", "KeypointLayout", "Pose", "Skeleton", "canonical_segment",
    "forward_kinematics",
]
