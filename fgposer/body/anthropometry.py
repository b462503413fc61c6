"""Segment dimensions as fractions of standing height.

Primary source: Winter, D. A. (2009). *Biomechanics and Motor Control of Human Movement*,
4th ed., Wiley, Fig. 4.1 ("segment lengths expressed as a fraction of body height H"), which
reproduces Drillis, R. & Contini, R. (1966), *Body Segment Parameters*, Tech. Rep. 1166.03,
New York University. Trunk subdivision: de Leva, P. (1996), "Adjustments to
Zatsiorsky-Seluyanov's segment inertia parameters", J. Biomech. 29(9):1223-1230, Table 1
(male means, stature 1741 mm: lower trunk MIDH-OMPH 145.7 mm, middle trunk OMPH-XYPH
215.5 mm, upper trunk XYPH-C7 170.7 mm). Hand: de Leva (1996), wrist joint centre to
3rd metacarpale 86.2 mm.

Entries marked ``assumed`` are not in those tables; they are our estimates of joint-centre
positions from the surface landmarks the tables give, stated with their reasoning.
"""

from __future__ import annotations

DE_LEVA_STATURE_MM = 1741.0

# fraction of height H; Winter (2009) Fig. 4.1 unless marked
RATIOS: dict[str, float] = {
    # vertical landmark heights above the floor (standing)
    "eye_height": 0.936,
    "chin_height": 0.870,
    "shoulder_height": 0.818,  # acromion level
    "hip_height": 0.530,  # greater trochanter, taken as the hip joint centre height
    "knee_height": 0.285,
    "ankle_height": 0.039,
    # lengths
    "upper_arm": 0.186,  # shoulder-elbow
    "forearm": 0.146,  # elbow-wrist
    "hand": 0.108,  # wrist-fingertip
    "thigh": 0.245,  # hip-knee
    "shank": 0.246,  # knee-ankle
    "foot_length": 0.152,
    "foot_width": 0.055,
    # breadths
    "shoulder_width": 0.259,  # outer (bideltoid) breadth
    "hip_width": 0.191,  # bitrochanteric breadth
    # de Leva (1996) trunk and hand, converted to fractions of his mean stature
    "lower_trunk": 145.7 / DE_LEVA_STATURE_MM,  # mid-hip to omphalion (~L3/L4)
    "middle_trunk": 215.5 / DE_LEVA_STATURE_MM,  # omphalion to xiphoid (~T9)
    "upper_trunk": 170.7 / DE_LEVA_STATURE_MM,  # xiphoid to C7
    "palm": 86.2 / DE_LEVA_STATURE_MM,  # wrist joint centre to 3rd metacarpale head
}

# assumed joint-centre placements, as fractions of H or of another dimension
ASSUMED: dict[str, float] = {
    # Glenohumeral centres lie inside the deltoids: about 80% of the bideltoid breadth apart
    # (0.207 H, 0.36 m at 1.75 m), 0.018 H (3 cm) below the acromion.
    "shoulder_centre_spacing_of_width": 0.80,
    "shoulder_centre_below_acromion": 0.018,
    # Hip joint centres about 0.10 H apart (0.175 m at 1.75 m; Harrington et al. 2007,
    # J. Biomech. 40:595-602, place each HJC ~0.33 pelvic widths from the midline).
    "hip_centre_spacing": 0.100,
    # Sternoclavicular joint: 0.015 H lateral of the midline on the upper thorax.
    "sternoclavicular_lateral": 0.015,
    # Neck (C7 to the atlanto-occipital joint): 0.060 H (10.5 cm at 1.75 m).
    "neck_length": 0.060,
    # Foot: the ankle (malleoli) sits 25% of the foot length ahead of the heel; the
    # metatarsophalangeal (ball) line 72% of the foot length from the heel; the MTP joint
    # centre 0.012 H above the sole.
    "heel_behind_ankle_of_foot": 0.25,
    "ball_from_heel_of_foot": 0.72,
    "mtp_height": 0.012,
}
