"""Keypoint layouts of common 2D detectors and the body landmarks they correspond to.

A layout lists its keypoints in the detector's output order, the model landmark each one is
attached to, and its OKS constant sigma (COCO's per-keypoint standard deviation relative to
the object scale; the keypoint's kappa in the paper's Eq. 7 is 2 sigma).

OKS sigmas: COCO-17 from the COCO keypoint evaluation (cocodataset.org, `sigmas` in
pycocotools' COCOeval: nose .026, eyes .025, ears .035, shoulders .079, elbows .072, wrists
.062, hips .107, knees .087, ankles .089). Feet from COCO-WholeBody (Jin et al., ECCV 2020):
big toe .068, small toe .066, heel .066. Points without a published sigma borrow the nearest
body part's (neck and head top from the shoulders and nose, mid-hip from the hips, BlazePose
face points from the eyes, hand points from the wrist); those are marked ``borrowed``.

Landmark offsets are in each bone's frame at rest (x forward, y left, z up), in fractions of
standing height: the ``_LEFT`` table gives the left side and the midline; the right side is
its mirror image.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fgposer.body import anthropometry
from fgposer.errors import FgposerError


@dataclass(frozen=True)
class KeypointLayout:
    """A detector's keypoint order: names, attached landmarks and OKS sigmas (K,)."""

    name: str
    names: tuple[str, ...]
    landmarks: tuple[str, ...]
    oks_sigma: tuple[float, ...]

    def __post_init__(self) -> None:
        if not len(self.names) == len(self.landmarks) == len(self.oks_sigma):
            raise FgposerError(f"layout {self.name}: names, landmarks and sigmas differ in length")

    @property
    def n(self) -> int:
        return len(self.names)

    def index(self, name: str) -> int:
        return self.names.index(name)


def _foot_points() -> dict[str, tuple[str, tuple[float, float, float]]]:
    r, a = anthropometry.RATIOS, anthropometry.ASSUMED
    foot = r["foot_length"]
    heel_x = -a["heel_behind_ankle_of_foot"] * foot
    ball_x = (a["ball_from_heel_of_foot"] - a["heel_behind_ankle_of_foot"]) * foot
    toe_len = (1.0 - a["ball_from_heel_of_foot"]) * foot
    ankle_z = -r["ankle_height"]
    mtp_z = -a["mtp_height"]
    half_width = 0.5 * r["foot_width"]
    return {
        # sole points, on the floor when standing
        "l_sole_heel": ("l_ankle", (heel_x, 0.0, ankle_z)),
        "l_sole_ball": ("l_ankle", (ball_x, 0.0, ankle_z)),
        "l_sole_toe": ("l_toe", (toe_len, 0.0, mtp_z)),
        # surface keypoints (the left foot's medial side is -y)
        "l_heel": ("l_ankle", (heel_x, 0.0, ankle_z + 0.25 * r["ankle_height"])),
        "l_big_toe": ("l_toe", (toe_len, -0.35 * half_width, 0.5 * mtp_z)),
        "l_small_toe": ("l_toe", (0.6 * toe_len, 0.8 * half_width, 0.5 * mtp_z)),
        "l_foot_index": ("l_toe", (toe_len, 0.0, 0.5 * mtp_z)),
    }


def _left_and_midline() -> dict[str, tuple[str, tuple[float, float, float]]]:
    """Landmarks of the left side and the midline: name -> (segment, offset / H)."""
    r = anthropometry.RATIOS
    head_z = (r["hip_height"] + r["lower_trunk"] + r["middle_trunk"] + r["upper_trunk"]
              + anthropometry.ASSUMED["neck_length"])  # atlanto-occipital joint height / H
    eye_z = r["eye_height"] - head_z
    mouth_z = 0.5 * (r["chin_height"] + r["eye_height"]) - 0.025 - head_z
    spine3_z = r["hip_height"] + r["lower_trunk"] + r["middle_trunk"] + 0.5 * r["upper_trunk"]
    shoulder_z = r["shoulder_height"] - anthropometry.ASSUMED["shoulder_centre_below_acromion"]
    palm = r["palm"]
    return {
        # joint centres
        **{name: (name, (0.0, 0.0, 0.0)) for name in (
            "pelvis", "spine1", "spine2", "spine3", "neck", "head",
            "l_shoulder", "l_elbow", "l_wrist", "l_hip", "l_knee", "l_ankle", "l_toe")},
        "mid_hip": ("pelvis", (0.0, 0.0, 0.0)),
        # OpenPose's "Neck": midpoint of the shoulders, on the upper thorax
        "neck_base": ("spine3", (0.0, 0.0, shoulder_z - spine3_z)),
        # face, on the head (atlanto-occipital joint at the origin)
        "nose": ("head", (0.062, 0.0, 0.5 * (eye_z + mouth_z))),
        "l_eye": ("head", (0.050, 0.018, eye_z)),
        "l_eye_inner": ("head", (0.053, 0.010, eye_z)),
        "l_eye_outer": ("head", (0.045, 0.027, eye_z)),
        "l_ear": ("head", (0.000, 0.044, eye_z - 0.008)),
        "l_mouth": ("head", (0.055, 0.013, mouth_z)),
        "head_top": ("head", (0.005, 0.0, 1.0 - head_z)),
        # hand, on the wrist's bone; palm down in the T-pose, thumb forward (+x)
        "l_index": ("l_wrist", (0.012, palm, 0.0)),
        "l_pinky": ("l_wrist", (-0.014, 0.9 * palm, 0.0)),
        "l_thumb": ("l_wrist", (0.030, 0.55 * palm, -0.006)),
        **_foot_points(),
    }


def landmark_offsets(height_m: float) -> dict[str, tuple[str, np.ndarray]]:
    """All landmarks for a subject of height ``height_m``: name -> (segment, offset (3,) m)."""
    out = {}
    for name, (segment, offset) in _left_and_midline().items():
        offset = np.array(offset) * height_m
        out[name] = (segment, offset)
        if name.startswith("l_"):
            mirrored = "r_" + segment[2:] if segment.startswith("l_") else segment
            out["r_" + name[2:]] = (mirrored, offset * np.array([1.0, -1.0, 1.0]))
    return out


# sigma per body part, see the module docstring
_SIGMA = {
    "nose": 0.026, "eye": 0.025, "ear": 0.035, "shoulder": 0.079, "elbow": 0.072,
    "wrist": 0.062, "hip": 0.107, "knee": 0.087, "ankle": 0.089,
    "big_toe": 0.068, "small_toe": 0.066, "heel": 0.066,
    # borrowed
    "neck_base": 0.079, "mid_hip": 0.107, "head_top": 0.026, "eye_inner": 0.025,
    "eye_outer": 0.025, "mouth": 0.025, "index": 0.062, "pinky": 0.062, "thumb": 0.062,
    "foot_index": 0.068,
}


def _layout(name: str, entries: list[tuple[str, str]]) -> KeypointLayout:
    def sigma(landmark: str) -> float:
        part = landmark[2:] if landmark[:2] in ("l_", "r_") else landmark
        return _SIGMA[part]

    return KeypointLayout(
        name=name,
        names=tuple(n for n, _ in entries),
        landmarks=tuple(lm for _, lm in entries),
        oks_sigma=tuple(sigma(lm) for _, lm in entries),
    )


def _sided(pairs: list[tuple[str, str]], fmt: str) -> list[tuple[str, str]]:
    """Expand (part name, landmark part) into left/right entries with the layout's naming."""
    out = []
    for part, landmark in pairs:
        for side, Side, word in (("l", "L", "left"), ("r", "R", "right")):
            out.append((fmt.format(s=side, S=Side, side=word, part=part), f"{side}_{landmark}"))
    return out


_COCO_LIMBS = [("shoulder", "shoulder"), ("elbow", "elbow"), ("wrist", "wrist"),
               ("hip", "hip"), ("knee", "knee"), ("ankle", "ankle")]

COCO17 = _layout("coco17", [("nose", "nose")]
                 + _sided([("eye", "eye"), ("ear", "ear")], "{side}_{part}")
                 + _sided(_COCO_LIMBS, "{side}_{part}"))

# OpenPose BODY_25: 0 Nose, 1 Neck, 2-4 right arm, 5-7 left arm, 8 MidHip, 9-11 right leg,
# 12-14 left leg, 15-18 eyes and ears (right first), 19-24 feet (left big toe first).
_OP = {"shoulder": "Shoulder", "elbow": "Elbow", "wrist": "Wrist", "hip": "Hip",
       "knee": "Knee", "ankle": "Ankle", "eye": "Eye", "ear": "Ear", "big_toe": "BigToe",
       "small_toe": "SmallToe", "heel": "Heel"}


def _op(side: str, part: str) -> tuple[str, str]:
    return (f"{side.upper()}{_OP[part]}", f"{side}_{part}")


BODY25 = _layout("body25", [
    ("Nose", "nose"), ("Neck", "neck_base"),
    _op("r", "shoulder"), _op("r", "elbow"), _op("r", "wrist"),
    _op("l", "shoulder"), _op("l", "elbow"), _op("l", "wrist"),
    ("MidHip", "mid_hip"),
    _op("r", "hip"), _op("r", "knee"), _op("r", "ankle"),
    _op("l", "hip"), _op("l", "knee"), _op("l", "ankle"),
    _op("r", "eye"), _op("l", "eye"), _op("r", "ear"), _op("l", "ear"),
    _op("l", "big_toe"), _op("l", "small_toe"), _op("l", "heel"),
    _op("r", "big_toe"), _op("r", "small_toe"), _op("r", "heel"),
])

# The COCO-17 points in COCO's order with OpenPose's names (BODY_25B and Halpe start so).
_COCO_ORDER_OP = [("Nose", "nose")] + [
    _op(s, p) for p in ("eye", "ear", "shoulder", "elbow", "wrist", "hip", "knee", "ankle")
    for s in ("l", "r")]
_FOOT_PARTS = ("big_toe", "small_toe", "heel")

# OpenPose BODY_25B (used by the Pose2Sim demo data): COCO order first (left before right),
# then Neck, HeadTop and the six foot points.
BODY25B = _layout("body25b", _COCO_ORDER_OP
                  + [("Neck", "neck_base"), ("Head", "head_top")]
                  + [_op(s, p) for s in ("l", "r") for p in _FOOT_PARTS])

# MediaPipe BlazePose, 33 landmarks (Bazarevsky et al. 2020), left before right in each pair.
BLAZEPOSE33 = _layout("blazepose33", [("nose", "nose")]
                      + [(f"{side}_{part}", f"{s}_{part}") for s, side in
                         (("l", "left"), ("r", "right"))
                         for part in ("eye_inner", "eye", "eye_outer")]
                      + _sided([("ear", "ear")], "{side}_{part}")
                      + [("mouth_left", "l_mouth"), ("mouth_right", "r_mouth")]
                      + _sided([("shoulder", "shoulder"), ("elbow", "elbow"),
                                ("wrist", "wrist"), ("pinky", "pinky"), ("index", "index"),
                                ("thumb", "thumb"), ("hip", "hip"), ("knee", "knee"),
                                ("ankle", "ankle"), ("heel", "heel"),
                                ("foot_index", "foot_index")], "{side}_{part}"))

# Halpe full-body, 26 points (AlphaPose's Halpe_26; RTMPose "body7-halpe26", the default of
# Pose2Sim and Sports2D). Order from Fang-Haoshu/Halpe-FullBody README.md ("26 body keypoints"),
# the same in open-mmlab/mmpose configs/_base_/datasets/halpe26.py and (ids) in
# perfanalytics/pose2sim Pose2Sim/skeletons.py HALPE_26: 0-16 the COCO points (as in BODY_25B,
# left before right), 17 Head (top of the head), 18 Neck, 19 Hip (mid-hip), 20/21 left/right big
# toe, 22/23 small toe, 24/25 heel. Names as Pose2Sim spells them (its TRC markers; the Halpe
# README writes "Rknee"). Sigmas from our table; the sources disagree on points 17-25 (Halpe's
# HalpeCOCOAPI cocoeval.py: .08 head, neck, hip, .089 feet; MMPose: .026, .026, .066, .079).
HALPE26 = _layout("halpe26", _COCO_ORDER_OP
                  + [("Head", "head_top"), ("Neck", "neck_base"), ("Hip", "mid_hip")]
                  + [_op(s, p) for p in _FOOT_PARTS for s in ("l", "r")])

# COCO-WholeBody's body and feet: the first 23 of its 133 points (jin-s13/COCO-WholeBody
# data_format.md and evaluation/myeval_wholebody.py: body 17, foot 6, face 68, left hand 21,
# right hand 21; foot names from open-mmlab/mmpose configs/_base_/datasets/coco_wholebody.py):
# 0-16 COCO-17, 17-19 left big toe, small toe, heel, 20-22 the right ones. The face and hand
# points are not read: the body model has no face or finger landmarks to attach them to.
# Foot sigmas from our table (COCO-WholeBody's left foot; its evaluation gives the right foot
# .092, .094, .094).
COCO23 = _layout("coco23", list(zip(COCO17.names, COCO17.landmarks, strict=True))
                 + [(f"{side}_{part}", f"{s}_{part}")
                    for s, side in (("l", "left"), ("r", "right")) for part in _FOOT_PARTS])

LAYOUTS: dict[str, KeypointLayout] = {
    layout.name: layout for layout in (COCO17, BODY25, BODY25B, BLAZEPOSE33, HALPE26, COCO23)
}
