"""The observer's world model: what one player of the left team believes, cycle by cycle.

A librcsc-like model over a :class:`~pipeline.simulate.match.Trajectory`:

- **vision** (rcssserver classic visual model, synch mode): a see message every 1, 2 or 3
  cycles for a narrow, normal or wide view; objects inside the view cone (and anything within
  3 m) are seen with the distance quantised in log steps then to 0.1 m and the direction
  rounded to whole degrees; a far player may lose its number (20-40 m) or its team (40-60 m);
  velocity and body only come with the number; the radial velocity is quantised in steps of
  0.02 x distance.
- **view and neck policy** (helios-like): a normal view near the ball, wide when it is far; the
  neck scans towards the least recently seen objects while keeping a stale ball in view.
- **memory**: counts +1 every cycle; a player with vel_count < 5 is moved by its velocity; a
  player is forgotten when its pos_count reaches 30, or when the place it should be is in view
  and it is not there twice running; an unnamed seen player is matched to the nearest remembered one.
- **hearing**: teammates' say messages reset the pos_count of the players (and ball) they
  describe to 1.
- **self-localisation**: the observer's own position has a small error.

The output is the noisy block of every cycle: an array (cycles, 23 objects, 8 fields) with NaN
where the world model holds nothing.
"""

from __future__ import annotations

import math

import numpy as np

from pipeline import schema
from pipeline.simulate import constants as K
from pipeline.simulate.match import Trajectory

NP = 2 * schema.N_PLAYERS
#: candidate neck angles relative to the body, and the sectors used to remember where it looked
NECK_CANDIDATES = np.arange(-90.0, 90.1, 22.5)
N_SECTORS = 36
SECTOR_AGE_WEIGHT = 0.3  # scan bonus per cycle since a 10-degree sector was last in view
HEAR_PROB = 0.45  # chance per cycle that a teammate's say message about opponents is heard
HEAR_BALL_PROB = 0.5
GOALIE_GUESS_PROB = 0.3  # chance a see takes an unnamed player in a goal area for the goalkeeper
HEAR_SELF_PROB = 0.5  # a say message also carries the speaker's own position
SAY_PLAYERS = (1, 3)  # opponents one say message describes (the nearest to the speaker)
BALL_LOOK_COUNT = 1  # the neck keeps the ball in view once it has not been seen for this long
NORMAL_VIEW_BALL_DIST = 30.0  # closer: normal view; further: wide
NARROW_VIEW_BALL_DIST = 2.0
BALL_GHOST_DISTANCE = 12.0


def quantize_distance(d: np.ndarray) -> np.ndarray:
    """rcssserver: ``rint(exp(rint(ln(d) / 0.1) * 0.1) / 0.1) * 0.1``."""
    d = np.maximum(d, 1e-3)
    q = K.QUANTIZE_STEP
    return np.rint(np.exp(np.rint(np.log(d) / q) * q) / q) * q


def _wrap(a):
    return (a + 180.0) % 360.0 - 180.0


def _seen_velocity(rel, relv, dist, qd, seen_dir, self_vel):
    """Velocity as librcsc rebuilds it from the quantised distance and direction changes."""
    er = rel / np.maximum(dist, 1e-6)[..., None]
    vr = (relv * er).sum(-1)
    vt = relv[..., 1] * er[..., 0] - relv[..., 0] * er[..., 1]
    d = np.maximum(dist, 1e-6)
    dist_chng = np.rint(vr / d / K.DIST_CHNG_STEP) * K.DIST_CHNG_STEP * qd
    dir_chng = np.radians(np.rint(np.degrees(vt / d) / K.DIR_CHNG_STEP) * K.DIR_CHNG_STEP) * qd
    c, s = np.cos(np.radians(seen_dir)), np.sin(np.radians(seen_dir))
    vx = self_vel[..., 0] + dist_chng * c - dir_chng * s
    vy = self_vel[..., 1] + dist_chng * s + dir_chng * c
    return vx, vy


def observe(tr: Trajectory, observer: int, rng: np.random.Generator) -> np.ndarray:
    """Noisy world of player index ``observer`` (0..10, left team) for every cycle.

    Returns an array (cycles, 23, 8): ball, teammates 1..11, opponents 1..11, fields in
    schema.FIELDS order, NaN where the world model holds nothing.
    """
    C = tr.n_cycles
    me = observer
    # -- per-cycle quantities, vectorised over the whole match --------------------------------
    my_pos = tr.ppos[:, me]
    my_vel = tr.pvel[:, me]
    self_est = my_pos + rng.normal(0.0, K.SELF_POS_SIGMA, (C, 2))
    self_vel = my_vel + rng.normal(0.0, 0.003, (C, 2))
    face_err = rng.normal(0.0, K.FACE_SIGMA_DEG, C)
    rel = tr.ppos - my_pos[:, None, :]
    dist = np.hypot(rel[..., 0], rel[..., 1])
    ang = np.degrees(np.arctan2(rel[..., 1], rel[..., 0]))
    qd = quantize_distance(dist)
    seen_dir = ang + rng.uniform(-0.5, 0.5, (C, NP)) + face_err[:, None]
    seen_pos = self_est[:, None, :] + qd[..., None] * np.stack([np.cos(np.radians(seen_dir)),
                                                                 np.sin(np.radians(seen_dir))], -1)
    svx, svy = _seen_velocity(rel, tr.pvel - my_vel[:, None, :], dist, qd, seen_dir, self_vel[:, None, :])
    seen_vel = np.stack([svx, svy], -1)
    sp = np.hypot(svx, svy)
    over = sp > 1.5 * schema.PLAYER_SPEED_MAX
    seen_vel[over] *= (1.5 * schema.PLAYER_SPEED_MAX / sp[over])[:, None]
    seen_body = _wrap(np.rint(tr.pbody - tr.pbody[:, me:me + 1]) + tr.pbody[:, me:me + 1] + face_err[:, None])
    p_unum = np.clip((qd - K.UNUM_FAR_LENGTH) / (K.UNUM_TOO_FAR_LENGTH - K.UNUM_FAR_LENGTH), 0.0, 1.0)
    p_team = np.clip((qd - K.TEAM_FAR_LENGTH) / (K.TEAM_TOO_FAR_LENGTH - K.TEAM_FAR_LENGTH), 0.0, 1.0)
    r = rng.random((C, NP, 2))
    has_unum = r[..., 0] >= p_unum
    has_team = has_unum | (r[..., 1] >= p_team)
    # ball
    brel = tr.bpos - my_pos
    bdist = np.hypot(brel[:, 0], brel[:, 1])
    bang = np.degrees(np.arctan2(brel[:, 1], brel[:, 0]))
    bqd = quantize_distance(bdist)
    bdir = bang + rng.uniform(-0.5, 0.5, C) + face_err
    bseen = self_est + bqd[:, None] * np.stack([np.cos(np.radians(bdir)), np.sin(np.radians(bdir))], -1)
    bvx, bvy = _seen_velocity(brel, tr.bvel - my_vel, bdist, bqd, bdir, self_vel)
    bseen_vel = np.stack([bvx, bvy], -1)
    # hearing: who speaks, about whom (the opponents nearest to the speaker)
    hear = rng.random(C) < HEAR_PROB
    hear_ball = rng.random(C) < HEAR_BALL_PROB
    hear_self = rng.random(C) < HEAR_SELF_PROB
    goalie_guess = rng.random(C) < GOALIE_GUESS_PROB
    speakers = rng.integers(0, schema.N_PLAYERS - 1, C)
    speakers = speakers + (speakers >= me)
    n_said = rng.integers(SAY_PLAYERS[0], SAY_PLAYERS[1] + 1, C)
    hear_noise = rng.normal(0.0, K.HEAR_NOISE, (C, SAY_PLAYERS[1] + 1, 2))
    ghost_ok = rng.random(C) < 0.5

    # -- memory ---------------------------------------------------------------------------------
    known = np.zeros(NP, dtype=bool)
    mpos = np.zeros((NP, 2))
    mvel = np.zeros((NP, 2))
    pc = np.zeros(NP)
    vc = np.full(NP, float(schema.NEVER_KNOWN))
    body = np.zeros(NP)
    bc = np.full(NP, float(schema.NEVER_KNOWN))
    ball_known = False
    bpos = np.zeros(2)
    bvel = np.zeros(2)
    bpc = float(schema.NEVER_KNOWN)
    bvc = float(schema.NEVER_KNOWN)
    ghost_n = np.zeros(NP, dtype=np.int64)
    sector_age = np.zeros(N_SECTORS)
    sector_ang = np.arange(N_SECTORS) * (360.0 / N_SECTORS) - 180.0 + 5.0
    width_name = "normal"
    next_see = 0
    out = np.full((C, 1 + NP, 8), np.nan)
    others = np.arange(NP) != me
    is_tm = np.arange(NP) < schema.N_PLAYERS
    opp_idx = np.arange(schema.N_PLAYERS, NP)
    never = float(schema.NEVER_KNOWN)
    forget = float(schema.FORGET_COUNT)
    decay = schema.BALL_DECAY
    pbody = tr.pbody

    for c in range(C):
        # 1. the world model's own update: counts, extrapolation, forgetting
        move = known & (vc < K.VEL_EXTRAPOLATE_COUNT)
        mpos[move] += mvel[move]
        pc += 1.0
        vc = np.minimum(vc + 1.0, never)
        bc = np.minimum(bc + 1.0, never)
        known &= pc < forget
        if ball_known:
            bpos += bvel
            bvel *= decay
            bpc = min(bpc + 1.0, never)
            bvc = min(bvc + 1.0, never)
        sector_age += 1.0
        # 2. a see message
        if c >= next_see:
            my_body = pbody[c, me]
            # neck: which face angle sees the most stale objects (keeping a stale ball in view)
            faces = _wrap(my_body + NECK_CANDIDATES)
            half = K.VIEW_WIDTHS[width_name][0] / 2.0
            mang = np.degrees(np.arctan2(mpos[:, 1] - self_est[c, 1], mpos[:, 0] - self_est[c, 0]))
            inc = np.abs(_wrap(mang[None, :] - faces[:, None])) <= half - 5.0
            w = np.where(known & others, np.minimum(pc, 10.0) + 1.0, 0.0)
            score = inc @ w + SECTOR_AGE_WEIGHT * (np.abs(_wrap(sector_ang[None, :] - faces[:, None])) <= half) @ sector_age
            if ball_known and bpc >= BALL_LOOK_COUNT:
                ba = math.degrees(math.atan2(bpos[1] - self_est[c, 1], bpos[0] - self_est[c, 0]))
                ball_in = np.abs(_wrap(ba - faces)) <= half - 5.0
                if ball_in.any():
                    score = np.where(ball_in, score, -np.inf)
            face = faces[int(np.argmax(score))]
            cone = np.abs(_wrap(ang[c] - face)) <= half
            near = dist[c] <= K.VISIBLE_DISTANCE
            vis = (cone | near) & others
            ident = vis & cone & has_unum[c]
            updated = ident.copy()
            # named players: position, velocity, body
            mpos[ident] = seen_pos[c, ident]
            mvel[ident] = seen_vel[c, ident]
            body[ident] = seen_body[c, ident]
            pc[ident] = 0.0
            vc[ident] = 0.0
            bc[ident] = 0.0
            known |= ident
            # unnamed players: matched to the nearest remembered player of the same team
            unnamed = np.flatnonzero(vis & ~ident)
            if len(unnamed):
                for j in unnamed[np.argsort(dist[c, unnamed])]:
                    if near[j] and not cone[j]:
                        cand = known & ~updated
                    elif has_team[c, j]:
                        cand = known & ~updated & (is_tm if j < schema.N_PLAYERS else ~is_tm)
                    else:
                        cand = known & ~updated
                    cand &= others
                    s = -1
                    if cand.any():
                        ci = np.flatnonzero(cand)
                        dd = np.hypot(mpos[ci, 0] - seen_pos[c, j, 0], mpos[ci, 1] - seen_pos[c, j, 1])
                        k = int(np.argmin(dd))
                        if dd[k] <= K.MATCH_GATE_BASE + schema.PLAYER_SPEED_MAX * pc[ci[k]]:
                            s = ci[k]
                    if s < 0 and has_team[c, j]:
                        # librcsc takes an unnamed player standing in a goal area for that goalkeeper
                        g = 0 if j < schema.N_PLAYERS else schema.N_PLAYERS
                        gx = -1.0 if g == 0 else 1.0
                        sx, sy = seen_pos[c, j]
                        if (goalie_guess[c] and not updated[g] and g != me and sx * gx > schema.PITCH_HALF_LENGTH - K.GOALIE_AREA_DEPTH
                                and abs(sy) < K.GOALIE_AREA_HALF_WIDTH):
                            s = g
                            if not known[g]:
                                known[g] = True
                                vc[g] = never
                                bc[g] = never
                                mvel[g] = 0.0
                                body[g] = 0.0
                    if s >= 0:
                        mpos[s] = seen_pos[c, j]
                        pc[s] = 0.0
                        updated[s] = True
            # ghosts: remembered inside the cone, close, yet not seen there
            gang = np.abs(_wrap(mang - face))
            gdist = np.hypot(mpos[:, 0] - self_est[c, 0], mpos[:, 1] - self_est[c, 1])
            ghost = known & ~updated & others & (gang <= half - K.GHOST_ANGLE_MARGIN) & (gdist < K.GHOST_DISTANCE)
            ghost_n = np.where(ghost, ghost_n + 1, np.where(updated, 0, ghost_n))
            gone = ghost_n >= K.GHOST_SEES
            known &= ~gone
            ghost_n[gone] = 0
            # the ball
            b_in = abs(_wrap(bang[c] - face)) <= half or bdist[c] <= K.VISIBLE_DISTANCE
            if b_in:
                ball_known = True
                bpos = bseen[c].copy()
                bvel = bseen_vel[c].copy()
                bpc = 0.0
                bvc = 0.0
            elif ball_known and bpc < never:
                ga = math.degrees(math.atan2(bpos[1] - self_est[c, 1], bpos[0] - self_est[c, 0]))
                gd = math.hypot(bpos[0] - self_est[c, 0], bpos[1] - self_est[c, 1])
                if abs(_wrap(ga - face)) <= half - 10.0 and gd < BALL_GHOST_DISTANCE and ghost_ok[c]:
                    bpc = never
            sector_age[np.abs(_wrap(sector_ang - face)) <= half] = 0.0
            # view width for the next see
            bd = math.hypot(bpos[0] - self_est[c, 0], bpos[1] - self_est[c, 1]) if ball_known else 99.0
            if bd < NARROW_VIEW_BALL_DIST:
                width_name = "narrow"
            elif bd < NORMAL_VIEW_BALL_DIST or bpc > 3:
                width_name = "normal"
            else:
                width_name = "wide"
            next_see = c + K.VIEW_WIDTHS[width_name][1]
        # 3. say messages heard this cycle (information of the previous cycle)
        if hear[c] and c > 0:
            spk = speakers[c]
            sp = tr.ppos[c - 1, spk]
            od = np.hypot(tr.ppos[c - 1, opp_idx, 0] - sp[0], tr.ppos[c - 1, opp_idx, 1] - sp[1])
            said = opp_idx[np.argsort(od)[:n_said[c]]]
            fresh = said[~known[said] | (pc[said] > 1.0)]
            if len(fresh):
                spd = od[fresh - schema.N_PLAYERS]
                noise = hear_noise[c, :len(fresh)] * (1.0 + 0.03 * spd)[:, None]
                new = fresh[~known[fresh]]
                vc[new] = never
                bc[new] = never
                mvel[new] = 0.0
                body[new] = 0.0
                mpos[fresh] = tr.ppos[c - 1, fresh] + noise
                pc[fresh] = 1.0
                known[fresh] = True
            if hear_self[c] and (not known[spk] or pc[spk] > 1.0):  # the speaker's own position
                if not known[spk]:
                    vc[spk] = never
                    bc[spk] = never
                    mvel[spk] = 0.0
                    body[spk] = 0.0
                mpos[spk] = tr.ppos[c - 1, spk] + hear_noise[c, 0] * 0.5
                pc[spk] = 1.0
                known[spk] = True
            if hear_ball[c] and (not ball_known or bpc > 1.0):
                ball_known = True
                bpos = tr.bpos[c - 1] + hear_noise[c, -1] + tr.bvel[c - 1]
                bvel = tr.bvel[c - 1] * decay
                bpc = 1.0
                bvc = 1.0
        # 4. the row (a ghost ball leaves librcsc's player arrays empty)
        ghost_row = ball_known and bpc >= never
        row = out[c]
        if ball_known:
            row[0] = (bpos[0], bpos[1], bpc, bvel[0], bvel[1], bvc, 0.0, 0.0)
        if not ghost_row:
            kn = np.flatnonzero(known)
            blk = row[1 + kn]
            blk[:, 0:2] = mpos[kn]
            blk[:, 2] = pc[kn]
            blk[:, 3:5] = np.where((vc[kn] >= never)[:, None], 0.0, mvel[kn])
            blk[:, 5] = vc[kn]
            blk[:, 6] = body[kn]
            blk[:, 7] = bc[kn]
            row[1 + kn] = blk
            row[1 + me] = (self_est[c, 0], self_est[c, 1], 0.0, self_vel[c, 0], self_vel[c, 1], 0.0,
                           round(pbody[c, me], 1), 0.0)
    return out
