"""The column layout of InterMimic's (T, 591) reference tensors (formats.md §5), written down once.

Integer starts (plain ints, so numba kernels read them as compile-time constants) and the slices built from them.
Quaternions are stored xyzw; everything is float32.
"""

from __future__ import annotations

import numpy as np

NUM_BODIES = 52  # the SMPL-X humanoid's bodies (InterMimic order)
NUM_DOF_BODIES = NUM_BODIES - 1  # one exp-map per non-root body
ROOT_POS_START = 0  # root position (3), m
ROOT_ROT_START = 3  # root rotation, quaternion xyzw (4)
PAD_A = (7, 9)  # always-zero columns
DOF_START = 9  # 51 x 3 exp-maps, bodies 1..51, rad
BODY_POS_START = DOF_START + 3 * NUM_DOF_BODIES  # 162: 52 x 3 body positions, m
OBJ_POS_START = BODY_POS_START + 3 * NUM_BODIES  # 318: object position (3), m
OBJ_ROT_START = OBJ_POS_START + 3  # 321: object rotation xyzw (4)
PAD_B = (OBJ_ROT_START + 4, OBJ_ROT_START + 9)  # (325, 330): always-zero columns
CONTACT_OBJ_COL = PAD_B[1]  # 330: object contact label {0, 1}
CONTACT_HUMAN_START = CONTACT_OBJ_COL + 1  # 331: 52 per-body contact labels {-1, 0, 1}
BODY_ROT_START = CONTACT_HUMAN_START + NUM_BODIES  # 383: 52 x 4 body rotations xyzw
NUM_COLS = BODY_ROT_START + 4 * NUM_BODIES  # 591

ROOT_POS, ROOT_ROT = slice(ROOT_POS_START, ROOT_POS_START + 3), slice(ROOT_ROT_START, ROOT_ROT_START + 4)
DOF_POS = slice(DOF_START, BODY_POS_START)
BODY_POS = slice(BODY_POS_START, OBJ_POS_START)
OBJ_POS, OBJ_ROT = slice(OBJ_POS_START, OBJ_ROT_START), slice(OBJ_ROT_START, OBJ_ROT_START + 4)
CONTACT_OBJ = CONTACT_OBJ_COL
CONTACT_HUMAN = slice(CONTACT_HUMAN_START, BODY_ROT_START)
BODY_ROT = slice(BODY_ROT_START, NUM_COLS)
ZERO_COLS = (slice(*PAD_A), slice(*PAD_B))
POSE_COLS = np.r_[0:CONTACT_HUMAN_START, BODY_ROT_START:NUM_COLS]  # everything but the per-body contact labels
