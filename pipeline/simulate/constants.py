"""Simulator-only constants (rcssserver defaults and AutoTest habits).

Constants the rest of the project shares (pitch size, decays, speed caps, match length,
forget count) live in :mod:`pipeline.schema`; they are imported, never redeclared.
"""

from __future__ import annotations

import datetime as dt

# -- rcssserver server.conf defaults (protocol 14) ---------------------------------------
PLAYER_ACCEL_MAX = 1.0
DASH_POWER_RATE = 0.006
MAX_DASH_POWER = 100.0
INERTIA_MOMENT = 5.0
PLAYER_RAND = 0.1
BALL_RAND = 0.05
BALL_ACCEL_MAX = 2.7
KICK_POWER_RATE = 0.027
KICK_RAND = 0.1
PLAYER_SIZE = 0.3
BALL_SIZE = 0.085
KICKABLE_MARGIN = 0.7
KICKABLE_AREA = PLAYER_SIZE + BALL_SIZE + KICKABLE_MARGIN  # 1.085 m
CATCHABLE_AREA = 1.3  # goalie_catchable_area_l 1.2 with the width, as a radius
GOAL_HALF_WIDTH = 7.01
PENALTY_AREA_LENGTH = 16.5
PENALTY_AREA_HALF_WIDTH = 20.16
GOAL_AREA_LENGTH = 5.5
GOAL_AREA_HALF_WIDTH = 9.16
KICK_OFF_CLEAR = 9.15
AFTER_GOAL_CYCLES = 50
DROP_BALL_CYCLES = 200
#: shortest match the simulator plays: both halves must get past their kick-off to PlayOn
MIN_CYCLES = 100

# -- visual sensor (classic model) -----------------------------------------------------------
QUANTIZE_STEP = 0.1  # quantize_step for players and ball
VISIBLE_DISTANCE = 3.0
UNUM_FAR_LENGTH = 20.0
UNUM_TOO_FAR_LENGTH = 40.0
TEAM_FAR_LENGTH = 40.0
TEAM_TOO_FAR_LENGTH = 60.0
DIST_CHNG_STEP = 0.02
DIR_CHNG_STEP = 0.1
#: view width name -> (cone width in degrees, cycles between see messages in synch mode)
VIEW_WIDTHS = {"narrow": (60.0, 1), "normal": (120.0, 2), "wide": (180.0, 3)}
NECK_MAX = 90.0

# -- librcsc world model ----------------------------------------------------------------------
VEL_EXTRAPOLATE_COUNT = 5  # a player is moved by its velocity while vel_count < 5
SELF_POS_SIGMA = 0.032  # per axis: mean self-localisation error about 0.04 m
FACE_SIGMA_DEG = 0.6  # the face angle librcsc estimates from the lines it sees
GHOST_DISTANCE = 30.0  # a remembered player inside the view cone this near, not seen: removed
GHOST_ANGLE_MARGIN = 8.0
GHOST_SEES = 2  # see messages in a row that must miss a remembered player before it is removed
MATCH_GATE_BASE = 2.5  # an unnamed seen player matches a remembered one within this + speed * count
#: an unnamed player this deep in a goal area (and this central) is taken for the goalkeeper
GOALIE_AREA_DEPTH = 16.5
GOALIE_AREA_HALF_WIDTH = 12.0
HEAR_NOISE = 0.15  # m, say-message position resolution

# -- AutoTest -----------------------------------------------------------------------------
BASE_PORT = 6000
PORT_STEP = 10
DEFAULT_SERVERS = 8
BATCH_EPOCH = dt.datetime(2026, 12, 12, 10, 0, 0)
#: wall-clock seconds of one synch-mode match, plus server start-up between matches
MATCH_WALL_SECONDS = (115, 150)
