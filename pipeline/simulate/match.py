"""The match: rcssserver physics, a referee, and two teams' behaviour, one cycle at a time.

State is kept as numpy arrays over the 22 players (index 0..10 = left unum 1..11, 11..21 =
right unum 1..11) and the ball, in the server's global frame (the left team attacks +x). The
per-cycle work is vectorised over players; only the ball holder's decision is scalar code.
The result is a :class:`Trajectory`: the exact state of every cycle and whether it is PlayOn.

Why one file of ~580 lines: ``Match`` is one state machine (the referee's play modes, the
holder's decision, the players' targets and the physics) over one set of arrays, each method a
step of a cycle; split into modules, every step would pass that state around, and the
simulator's output (byte-identical for a seed, which docs/simulator.md and tests rely on) is
easiest to keep so in one place.

Examples
--------
>>> import numpy as np
>>> from pipeline.simulate.match import simulate_match
>>> tr = simulate_match(np.random.default_rng(1), n_cycles=300)
>>> tr.ppos.shape, bool(tr.playon.any())
((300, 22, 2), True)
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pipeline import schema
from pipeline.simulate import constants as K
from pipeline.simulate.styles import DIRECT_442, PASSING_433, TeamStyle

# play modes (only whether a cycle is PlayOn reaches the file)
PLAYON, KICKOFF, KICKIN, CORNER, GOALKICK, FREEKICK, OFFSIDE, AFTER_GOAL, CATCH = range(9)
MODE_NAMES = ("play_on", "kick_off", "kick_in", "corner_kick", "goal_kick", "free_kick", "offside",
              "after_goal", "goalie_catch")

HL, HW = schema.PITCH_HALF_LENGTH, schema.PITCH_HALF_WIDTH
N = 2 * schema.N_PLAYERS
GK = (0, schema.N_PLAYERS)  # player index of each team's goalkeeper (unum 1)
T_PRED = 40  # cycles of ball prediction for interception
_K = np.arange(T_PRED, dtype=np.float64)
_BALL_TRAVEL = (1.0 - schema.BALL_DECAY ** _K) / (1.0 - schema.BALL_DECAY)
# bounds (x, y) of home positions, interception points and player positions
_HOME_LO, _HOME_HI = np.array([-HL + 1.0, -HW + 1.0]), np.array([HL - 1.0, HW - 1.0])
_PT_LO, _PT_HI = np.array([-HL - 2.0, -HW - 2.0]), np.array([HL + 2.0, HW + 2.0])
_POS_LO, _POS_HI = np.array([-HL - 5.0, -HW - 5.0]), np.array([HL + 5.0, HW + 5.0])

#: waiting time (cycles) of each set piece before the taker may kick: (low, high) of a uniform
SET_PIECE_WAIT = {KICKIN: (10, 40), CORNER: (20, 48), GOALKICK: (15, 45), FREEKICK: (1, 20),
                  OFFSIDE: (10, 35), CATCH: (12, 40)}
START_WAIT = (22, 32)  # first kick-off of each half
KICKOFF_WAIT = ((2, 13), (35, 47), 0.55)  # after a goal: quick (p) or slow
FOUL_PROB = 0.1  # per contested cycle (both teams can kick)
FOUL_PRESSURE_PROB = 0.08  # per kick of a holder with an opponent within 2 m
FOUL_SETTLE, FOUL_RAMP = 40, 120  # cycles of PlayOn without fouls, then the hazard's ramp
FORMATION_DASH_MAX = (80.0, 60.0)  # dash power of players who keep their formation place (stamina): with, without the ball
HOLDER_WINS = 0.6  # a contested ball stays with the team that touched it last
THROUGH_LEAD = 10.0  # metres ahead of a teammate a through pass is played
T_PASS = 30  # cycles of a pass course the passer evaluates
SHOT_TARGETS = np.array([-6.2, -4.5, -2.5, 2.5, 4.5, 6.2])  # goal-line y a shooter aims at (own frame)
DRIBBLE_ANGLES = np.arange(-75.0, 75.1, 25.0)  # candidate dribble directions (own frame)
CATCH_PROB = 0.45


@dataclass
class Trajectory:
    """Exact state of every cycle (index i is cycle i + 1)."""

    cycles: np.ndarray  # (C,) int
    playon: np.ndarray  # (C,) bool
    mode: np.ndarray  # (C,) int8
    ppos: np.ndarray  # (C, 22, 2)
    pvel: np.ndarray  # (C, 22, 2) velocity after the cycle's decay (what fullstate reports)
    pbody: np.ndarray  # (C, 22) degrees
    bpos: np.ndarray  # (C, 2)
    bvel: np.ndarray  # (C, 2)
    score: tuple[int, int]
    styles: tuple[str, str]

    @property
    def n_cycles(self) -> int:
        return len(self.cycles)


def _wrap_deg(a):
    return (a + 180.0) % 360.0 - 180.0


class Match:
    """One match between two styles; ``run()`` returns its :class:`Trajectory`."""

    def __init__(self, rng: np.random.Generator, n_cycles: int = schema.CYCLES_PER_MATCH,
                 styles: tuple[TeamStyle, TeamStyle] = (PASSING_433, DIRECT_442)):
        if n_cycles < K.MIN_CYCLES:
            raise ValueError(f"a match needs at least {K.MIN_CYCLES} cycles (two kick-offs and some PlayOn), "
                             f"got {n_cycles}")
        self.rng = rng
        self.n_cycles = n_cycles
        self.half = max(1, round(n_cycles * schema.CYCLES_PER_HALF / schema.CYCLES_PER_MATCH))
        self.styles = styles
        self.sign = np.array([1.0] * 11 + [-1.0] * 11)[:, None]  # own frame = sign * global
        self.team = np.array([0] * 11 + [1] * 11)
        self.base = np.concatenate([styles[0].base(), styles[1].base()])
        per = lambda f: np.array([f(styles[0])] * 11 + [f(styles[1])] * 11, dtype=np.float64)
        self.shift = np.concatenate([styles[0].shifts(), styles[1].shifts()])
        self.push = per(lambda s: s.attack_push)
        self.drop = per(lambda s: s.defend_drop)
        self.gain = per(lambda s: s.formation_gain)
        self.dash_max = per(lambda s: s.dash_max)
        # steady running speed of a chaser: accel / (1 - decay) per cycle, capped
        self.run_speed = np.minimum(self.dash_max * K.DASH_POWER_RATE / (1.0 - schema.PLAYER_DECAY),
                                    schema.PLAYER_SPEED_MAX) * 0.95
        # player state
        self.pos = np.zeros((N, 2))
        self.vel = np.zeros((N, 2))
        self.body = np.where(self.team == 0, 0.0, 180.0)
        self.ball = np.zeros(2)
        self.bvel = np.zeros(2)
        self.cooldown = np.zeros(N, dtype=np.int64)
        # game state
        self.mode = KICKOFF
        self.mode_team = 0
        self.spot = np.zeros(2)
        self.taker = -1
        self.wait_until = 0
        self.mode_start = 0
        self.after_goal_until = 0
        self.last_touch = 0
        self.offside_at = -1
        self.offside_spot = np.zeros(2)
        self.offside_team = 0
        self.score = [0, 0]
        self.playon_start = 0

    # -- formation -------------------------------------------------------------------------
    def homes(self, ball: np.ndarray, poss_team: int | None) -> np.ndarray:
        b_own = ball[None, :] * self.sign
        h = self.base + b_own * self.shift
        if poss_team is not None:
            attacking = self.team == poss_team
            h[:, 0] += np.where(attacking, self.push, -self.drop)
        # offside trap: no field player ahead of the opponents' second-last defender (or the ball)
        for k in (0, 1):
            opp_x = np.sort(self.pos[self.team != k, 0] * (1.0 if k == 0 else -1.0))
            line = max(opp_x[-2], b_own[11 * k, 0]) - 0.3
            sl = slice(11 * k + 1, 11 * k + 11)
            h[sl, 0] = np.minimum(h[sl, 0], line)
        # goalkeepers: on the line from their goal to the ball
        for g in GK:
            s = self.sign[g, 0]
            bx, by = b_own[g]
            gx = -HL + 1.5 + min(max((bx + HL) * 0.06, 0.0), 5.0)
            h[g] = (gx, min(max(by * 0.15, -4.0), 4.0))
        np.minimum(np.maximum(h, _HOME_LO), _HOME_HI, out=h)
        return h * self.sign

    def kickoff_positions(self, kick_team: int) -> np.ndarray:
        h = self.base * self.sign  # ball at the centre
        own = h * self.sign
        own[:, 0] = np.minimum(own[:, 0], -1.0)
        r = np.hypot(own[:, 0], own[:, 1])
        far = (self.team != kick_team) & (r < K.KICK_OFF_CLEAR + 0.5)
        if far.any():
            own[far] *= ((K.KICK_OFF_CLEAR + 0.5) / np.maximum(r[far], 1e-6))[:, None]
        taker = self._kickoff_taker(kick_team)
        own[taker] = (-0.4, 0.0)
        return own * self.sign

    def _kickoff_taker(self, team: int) -> int:
        d = np.hypot(self.base[11 * team + 1:11 * team + 11, 0], self.base[11 * team + 1:11 * team + 11, 1])
        return 11 * team + 1 + int(np.argmin(d))

    # -- interception ------------------------------------------------------------------------
    def intercept(self) -> tuple[np.ndarray, np.ndarray]:
        """Cycles each player needs to reach the ball's path, and where."""
        bp = self.ball[None, :] + self.bvel[None, :] * _BALL_TRAVEL[:, None]  # (T, 2)
        d = np.hypot(bp[None, :, 0] - self.pos[:, None, 0], bp[None, :, 1] - self.pos[:, None, 1])
        reach = (d - K.KICKABLE_AREA) / self.run_speed[:, None] + 1.0
        ok = reach <= _K[None, :]
        first = np.argmax(ok, axis=1)
        none = ~ok[np.arange(N), first]
        t = np.where(none, T_PRED + reach[:, -1], first)
        idx = np.where(none, T_PRED - 1, first)
        pt = bp[idx]
        np.minimum(np.maximum(pt, _PT_LO), _PT_HI, out=pt)
        return t, pt

    # -- kicks -------------------------------------------------------------------------------
    def kick(self, i: int, vdes: np.ndarray) -> None:
        acc = vdes - self.bvel
        a = math.hypot(acc[0], acc[1])
        dist = math.hypot(self.ball[0] - self.pos[i, 0], self.ball[1] - self.pos[i, 1])
        eff = 1.0 - 0.25 * max(dist - K.PLAYER_SIZE - K.BALL_SIZE, 0.0) / K.KICKABLE_MARGIN
        amax = K.BALL_ACCEL_MAX * eff
        if a > amax:
            acc = acc * (amax / a)
            a = amax
        acc = acc + self.rng.normal(0.0, K.KICK_RAND * 0.25 * a / K.BALL_ACCEL_MAX + 1e-3, 2)
        v = self.bvel + acc
        s = math.hypot(v[0], v[1])
        if s > schema.BALL_SPEED_MAX:
            v *= schema.BALL_SPEED_MAX / s
        self.bvel = v
        self.last_touch = int(self.team[i])
        self.cooldown[i] = 3

    def _dir(self, deg: float) -> np.ndarray:
        r = math.radians(deg)
        return np.array([math.cos(r), math.sin(r)])

    def choose_pass(self, i: int, *, set_piece: bool = False) -> tuple[int, np.ndarray] | None:
        """Best pass (teammate and target point): to the feet or into the space ahead of a
        teammate, scored by openness, progress and a free lane, with the style's randomness."""
        k = int(self.team[i])
        st = self.styles[k]
        s = self.sign[i, 0]
        own = self.pos * s
        b = self.ball * s
        mates = np.arange(11 * k, 11 * k + 11)
        mates = mates[mates != i]
        opps = np.arange(11 * (1 - k), 11 * (1 - k) + 11)
        feet = own[mates] + self.vel[mates] * s * 2.0
        ahead = feet + np.array([THROUGH_LEAD, 0.0])
        ahead[:, 0] = np.minimum(ahead[:, 0], HL - 3.0)
        m = np.concatenate([feet, ahead])
        who = np.concatenate([mates, mates])
        vec = m - b
        dist = np.hypot(vec[:, 0], vec[:, 1])
        o = own[opps]
        open_ = np.min(np.hypot(m[:, None, 0] - o[None, :, 0], m[:, None, 1] - o[None, :, 1]), axis=1)
        # who gets to each pass first: the interception model along the hypothetical ball path
        speed = np.minimum(K.BALL_ACCEL_MAX, 0.06 * dist + 1.0)
        u = vec / np.maximum(dist, 1e-6)[:, None]
        path = b[None, None, :] + (u * speed[:, None])[:, None, :] * _BALL_TRAVEL[None, :T_PASS, None]  # (M, T, 2)
        rel = own[None, :, None, :] - path[:, None, :, :]  # (M, 22, T, 2)
        reach = (np.hypot(rel[..., 0], rel[..., 1]) - K.KICKABLE_AREA) / self.run_speed[None, :, None] + 1.0
        ok = reach <= _K[None, None, :T_PASS]
        first = np.where(ok.any(-1), np.argmax(ok, axis=-1), T_PASS + 5)  # (M, 22)
        team_first = first[:, mates].min(1)
        opp_first = first[:, opps].min(1)
        margin = np.clip(opp_first - team_first, -3, 4)
        score = (0.5 * (m[:, 0] - b[0]) + 0.25 * np.minimum(open_, 8.0) + 3.0 * margin - 0.04 * dist
                 + st.creativity * self.rng.gumbel(size=len(m)))
        bad = (dist < 4.0) | (dist > (45.0 if set_piece else 38.0)) | (np.abs(m[:, 1]) > HW - 3.0)
        n = len(mates)
        bad[n:] |= own[mates, 0] < b[0] + 2.0  # through balls only to players ahead of the ball
        keeper = who == GK[k]
        bad[n:][keeper[n:]] = True
        if not set_piece and b[0] > -30.0:
            bad[keeper] = True
        score[bad] = -np.inf
        if not set_piece:
            bad |= margin < 1  # an outfield passer only plays passes a teammate reaches first
        score[bad] = -np.inf
        j = int(np.argmax(score))
        if not np.isfinite(score[j]):
            return None
        return int(who[j]), m[j] * s

    def do_pass(self, i: int, target: np.ndarray, j: int, *, set_piece: bool = False) -> None:
        k = int(self.team[i])
        st = self.styles[k]
        err = st.pass_error_deg * (0.5 if set_piece else 1.0)
        vec = target - self.ball
        d = math.hypot(vec[0], vec[1])
        speed = min(K.BALL_ACCEL_MAX, 0.06 * d + 1.0 + self.rng.normal(0.0, 0.1))
        ang = math.degrees(math.atan2(vec[1], vec[0])) + self.rng.normal(0.0, err * (0.5 + d / 25.0))
        self.kick(i, speed * self._dir(ang))
        s = self.sign[i, 0]
        if (target[0] * s > 17.0 and (target[0] - self.ball[0]) * s > 3.0
                and self.rng.random() < st.offside_prob):
            self.offside_at = self.cycle + max(2, int(d / max(speed, 0.5)))
            self.offside_spot = self.pos[j].copy()
            self.offside_team = 1 - k

    def decide(self, i: int, pressure: float) -> None:
        """The ball holder's action: shoot, pass, clear or dribble."""
        k = int(self.team[i])
        st = self.styles[k]
        s = self.sign[i, 0]
        b = self.ball * s
        rng = self.rng
        dgoal = math.hypot(HL - b[0], b[1])
        if dgoal < st.shoot_distance:
            # shoot courses: how long the ball needs to the goal line against how soon an
            # opponent (the goalkeeper first) reaches the path
            ys = SHOT_TARGETS
            vec = np.stack([np.full(len(ys), HL - b[0]), ys - b[1]], 1)
            dist = np.hypot(vec[:, 0], vec[:, 1])
            path = b[None, None, :] + (vec / dist[:, None] * K.BALL_ACCEL_MAX)[:, None, :] * _BALL_TRAVEL[None, :T_PASS, None]
            own = self.pos[self.team != k] * s
            rel = own[None, :, None, :] - path[:, None, :, :]
            reach = (np.hypot(rel[..., 0], rel[..., 1]) - K.CATCHABLE_AREA) / self.run_speed[self.team != k][None, :, None] + 1.0
            ok = reach <= _K[None, None, :T_PASS]
            first = np.where(ok.any(-1), np.argmax(ok, axis=-1), T_PASS + 5).min(1)
            arrive = np.argmax(path[:, :, 0] >= HL, axis=1)
            arrive = np.where(path[:, -1, 0] >= HL, arrive, T_PASS + 5)
            gain = first - arrive
            j = int(np.argmax(gain + rng.normal(0.0, 0.5, len(ys))))
            if gain[j] > 0 or rng.random() < 0.5 - dgoal / (2.0 * st.shoot_distance):
                ang = math.degrees(math.atan2(ys[j] - b[1], HL - b[0])) + rng.normal(0.0, st.shot_error_deg)
                self.kick(i, K.BALL_ACCEL_MAX * self._dir(ang if s > 0 else ang + 180.0))
                return
        if b[0] < 0.0 and pressure < 3.0 and rng.random() < st.clear_prob:
            ang = rng.normal(math.copysign(25.0, b[1]), 40.0) + (0.0 if s > 0 else 180.0)
            self.kick(i, rng.uniform(2.2, 2.7) * self._dir(ang))
            return
        if pressure < 1.8 or (rng.random() < st.pass_prob and not (pressure > 5.0 and rng.random() < 0.5)):
            p = self.choose_pass(i)
            if p is not None:
                self.do_pass(i, p[1], p[0])
                return
        # dribble: forward into the direction with the most room, away from the touch line
        ang = DRIBBLE_ANGLES + rng.normal(0.0, 8.0, len(DRIBBLE_ANGLES))
        ahead = b[None, :] + 5.0 * np.stack([np.cos(np.radians(ang)), np.sin(np.radians(ang))], 1)
        o = self.pos[self.team != k] * s
        room = np.min(np.hypot(ahead[:, None, 0] - o[None, :, 0], ahead[:, None, 1] - o[None, :, 1]), axis=1)
        room -= 3.0 * (np.abs(ahead[:, 1]) > HW - 3.0) + 0.05 * np.abs(ang)
        a = float(ang[int(np.argmax(room))])
        speed = rng.uniform(*st.dribble_speed)
        self.kick(i, speed * self._dir(a if s > 0 else a + 180.0))
        self.cooldown[i] = 2

    # -- referee -----------------------------------------------------------------------------
    def set_piece(self, mode: int, team: int, spot, *, taker: int | None = None) -> None:
        self.mode = mode
        self.mode_team = team
        self.spot = np.asarray(spot, dtype=np.float64).copy()
        self.ball = self.spot.copy()
        self.bvel = np.zeros(2)
        self.mode_start = self.cycle
        lo, hi = SET_PIECE_WAIT.get(mode, (1, 10))
        self.wait_until = self.cycle + int(self.rng.integers(lo, hi + 1))
        if taker is None:
            idx = np.arange(11 * team + 1, 11 * team + 11)
            d = np.hypot(self.pos[idx, 0] - self.spot[0], self.pos[idx, 1] - self.spot[1])
            taker = int(idx[np.argmin(d)])
        self.taker = taker
        self.offside_at = -1

    def kick_off(self, team: int, wait: int) -> None:
        self.pos = self.kickoff_positions(team)
        self.vel[:] = 0.0
        self.body = np.where(self.team == 0, 0.0, 180.0)
        self.mode = KICKOFF
        self.mode_team = team
        self.ball = np.zeros(2)
        self.bvel = np.zeros(2)
        self.spot = np.zeros(2)
        self.taker = self._kickoff_taker(team)
        self.mode_start = self.cycle
        self.wait_until = self.cycle + wait
        self.offside_at = -1

    def referee(self) -> None:
        bx, by = self.ball
        if abs(bx) > HL:
            side = 0 if bx > 0 else 1  # team that attacks this goal
            if abs(by) < K.GOAL_HALF_WIDTH:
                self.score[side] += 1
                self.mode = AFTER_GOAL
                self.mode_team = 1 - side
                self.after_goal_until = self.cycle + K.AFTER_GOAL_CYCLES
                self.bvel *= 0.0
                self.ball[0] = math.copysign(HL + 0.5, bx)
                return
            sx = math.copysign(1.0, bx)
            if self.last_touch == side:  # the attackers touched it last: goal kick
                self.set_piece(GOALKICK, 1 - side, (sx * (HL - K.GOAL_AREA_LENGTH), math.copysign(K.GOAL_AREA_HALF_WIDTH, by)),
                               taker=GK[1 - side])
            else:
                self.set_piece(CORNER, side, (sx * (HL - 0.5), math.copysign(HW - 0.5, by)))
            return
        if abs(by) > HW:
            self.set_piece(KICKIN, 1 - self.last_touch, (float(np.clip(bx, -HL + 0.5, HL - 0.5)), math.copysign(HW - 0.2, by)))
            return
        if self.offside_at == self.cycle:
            spot = self.offside_spot.copy()
            spot[0] = np.clip(spot[0], -HL + 1, HL - 1)
            spot[1] = np.clip(spot[1], -HW + 1, HW - 1)
            self.set_piece(OFFSIDE, self.offside_team, spot)
            return
        for k in (0, 1):
            g = GK[k]
            if self.last_touch == k:
                continue
            d = math.hypot(self.pos[g, 0] - bx, self.pos[g, 1] - by)
            own_x = bx * self.sign[g, 0]
            if d < K.CATCHABLE_AREA and own_x < -HL + K.PENALTY_AREA_LENGTH and abs(by) < K.PENALTY_AREA_HALF_WIDTH \
                    and self.rng.random() < CATCH_PROB:
                spot = (float(np.clip(bx, -HL + 1, HL - 1)), float(by))
                self.set_piece(CATCH, k, spot, taker=g)
                return

    # -- one cycle -----------------------------------------------------------------------------
    def targets(self) -> tuple[np.ndarray, np.ndarray]:
        """Where each player goes this cycle and with what dash power."""
        pos = self.pos
        if self.mode == PLAYON:
            t_int, pt = self.intercept()
            field = np.ones(N, dtype=bool)
            for g in GK:  # a goalkeeper chases only inside its penalty area
                field[g] = pt[g, 0] * self.sign[g, 0] < -HL + K.PENALTY_AREA_LENGTH and abs(pt[g, 1]) < K.PENALTY_AREA_HALF_WIDTH
            tt = np.where(field, t_int, np.inf)
            c0 = int(np.argmin(tt[:11]))
            c1 = 11 + int(np.argmin(tt[11:]))
            poss = 0 if tt[c0] < tt[c1] else 1 if tt[c1] < tt[c0] else self.last_touch
            home = self.homes(self.ball, poss)
            d = np.hypot(home[:, 0] - pos[:, 0], home[:, 1] - pos[:, 1])
            power = np.minimum(d * self.gain, np.where(self.team == poss, FORMATION_DASH_MAX[0], FORMATION_DASH_MAX[1]))
            target = home
            for c in (c0, c1):
                target[c] = pt[c]
                power[c] = self.dash_max[c]
            # pressers of the defending team close the ball down from the goal side
            dk = 1 - poss
            st = self.styles[dk]
            if st.pressers:
                idx = np.arange(11 * dk + 1, 11 * dk + 11)
                idx = idx[idx != (c0 if dk == 0 else c1)]
                dd = np.hypot(pos[idx, 0] - self.ball[0], pos[idx, 1] - self.ball[1])
                goal = np.array([-HL * (1 if dk == 0 else -1), 0.0])
                for p in idx[np.argsort(dd)[:st.pressers]]:
                    if dd[np.where(idx == p)[0][0]] < 15.0:
                        v = goal - self.ball
                        target[p] = self.ball + v * (2.0 / max(math.hypot(*v), 1e-6))
                        power[p] = 0.8 * self.dash_max[p]
            return target, power
        if self.mode == AFTER_GOAL:
            home = self.homes(np.zeros(2), None)
            d = np.hypot(home[:, 0] - pos[:, 0], home[:, 1] - pos[:, 1])
            return home, np.minimum(d * self.gain * 0.6, 60.0)
        home = self.homes(self.spot, self.mode_team)
        # the other team keeps its distance from the ball
        other = self.team != self.mode_team
        rel = home - self.spot
        r = np.hypot(rel[:, 0], rel[:, 1])
        near = other & (r < K.KICK_OFF_CLEAR + 0.5)
        if near.any():
            home[near] = self.spot + rel[near] * ((K.KICK_OFF_CLEAR + 0.5) / np.maximum(r[near], 1e-3))[:, None]
        d = np.hypot(home[:, 0] - pos[:, 0], home[:, 1] - pos[:, 1])
        power = np.minimum(d * self.gain, 100.0)
        if self.taker >= 0:
            s = self.sign[self.taker, 0]
            home[self.taker] = self.spot - np.array([0.6 * s, 0.0])
            power[self.taker] = 100.0
        return home, power

    def move(self, target: np.ndarray, power: np.ndarray, noise: np.ndarray) -> None:
        """Turn or dash towards the targets; then rcssserver's player movement."""
        pos, vel = self.pos, self.vel
        dx = target[:, 0] - pos[:, 0]
        dy = target[:, 1] - pos[:, 1]
        d = np.hypot(dx, dy)
        arrived = d < 0.6
        want = np.where(arrived, np.degrees(np.arctan2(self.ball[1] - pos[:, 1], self.ball[0] - pos[:, 0])),
                        np.degrees(np.arctan2(dy, dx)))
        diff = _wrap_deg(want - self.body)
        speed = np.hypot(vel[:, 0], vel[:, 1])
        max_turn = 180.0 / (1.0 + K.INERTIA_MOMENT * speed)
        # dash backwards towards a near target behind, like agents do when they step back
        back = (~arrived) & (np.abs(diff) > 135.0) & (d < 4.0)
        turn = (~back) & (np.abs(diff) > np.where(arrived, 30.0, np.where(d > 8.0, 12.0, 25.0)))
        self.body = np.where(turn, _wrap_deg(self.body + np.minimum(np.maximum(diff, -max_turn), max_turn)), self.body)
        dash = (~turn) & (~arrived) & (power > 1.0)
        acc = np.where(dash, np.minimum(power, K.MAX_DASH_POWER) * K.DASH_POWER_RATE, 0.0)
        acc = np.where(back, -acc * 0.6, acc)
        b = np.radians(self.body)
        vel[:, 0] += acc * np.cos(b)
        vel[:, 1] += acc * np.sin(b)
        speed = np.hypot(vel[:, 0], vel[:, 1])
        over = speed > schema.PLAYER_SPEED_MAX
        if over.any():
            vel[over] *= (schema.PLAYER_SPEED_MAX / speed[over])[:, None]
            speed = np.minimum(speed, schema.PLAYER_SPEED_MAX)
        vel += noise * (K.PLAYER_RAND * speed)[:, None]
        pos += vel
        np.minimum(np.maximum(pos, _POS_LO), _POS_HI, out=pos)
        vel *= schema.PLAYER_DECAY

    def ball_step(self, noise: np.ndarray) -> None:
        if self.mode != PLAYON:
            if self.mode != AFTER_GOAL:
                self.ball = self.spot.copy()
            self.bvel = np.zeros(2)
            return
        v = self.bvel
        s = math.hypot(v[0], v[1])
        if s > schema.BALL_SPEED_MAX:
            v = v * (schema.BALL_SPEED_MAX / s)
            s = schema.BALL_SPEED_MAX
        v = v + noise * (K.BALL_RAND * s)
        self.ball = self.ball + v
        self.bvel = v * schema.BALL_DECAY

    def play(self) -> None:
        """Kicks of this cycle: the set-piece taker, or the ball holder(s) in PlayOn."""
        if self.mode == AFTER_GOAL:
            return
        dball = np.hypot(self.pos[:, 0] - self.ball[0], self.pos[:, 1] - self.ball[1])
        if self.mode != PLAYON:
            i = self.taker
            if self.cycle - self.mode_start > K.DROP_BALL_CYCLES:
                self.mode = PLAYON  # drop ball
                self.playon_start = self.cycle
                return
            if self.cycle >= self.wait_until and dball[i] < K.KICKABLE_AREA:
                p = self.choose_pass(i, set_piece=True)
                self.mode = PLAYON
                self.playon_start = self.cycle
                if p is None:
                    self.decide(i, 10.0)
                else:
                    self.do_pass(i, p[1], p[0], set_piece=True)
                self.cooldown[i] = 4
            return
        can = (dball < K.KICKABLE_AREA) & (self.cooldown == 0)
        if not can.any():
            return
        cand = np.flatnonzero(can)
        teams = set(self.team[cand].tolist())
        # fouls get likelier as a spell of play gets older (players tire and tackle late)
        age = (self.cycle - self.playon_start - FOUL_SETTLE) / FOUL_RAMP
        foul = min(max(age, 0.0), 2.0)
        if len(teams) == 2:  # contested: one kicks, the other tackles
            if self.rng.random() < FOUL_PROB * foul:
                self.set_piece(FREEKICK, self.last_touch, self.ball.copy())
                return
            keep = cand[self.team[cand] == self.last_touch]
            i = int(keep[0] if self.rng.random() < HOLDER_WINS else self.rng.choice(cand[self.team[cand] != self.last_touch]))
        else:
            i = int(cand[np.argmin(dball[cand])])
        opp = self.team != self.team[i]
        pressure = float(np.min(dball[opp]))
        if pressure < 2.0 and self.rng.random() < FOUL_PRESSURE_PROB * foul:  # a late tackle: foul
            self.set_piece(FREEKICK, int(self.team[i]), self.ball.copy())
            return
        self.decide(i, pressure)

    def run(self) -> Trajectory:
        C = self.n_cycles
        rng = self.rng
        ppos = np.empty((C, N, 2))
        pvel = np.empty((C, N, 2))
        pbody = np.empty((C, N))
        bpos = np.empty((C, 2))
        bvel = np.empty((C, 2))
        mode = np.empty(C, dtype=np.int8)
        pnoise = rng.uniform(-1.0, 1.0, (C, N, 2))
        bnoise = rng.uniform(-1.0, 1.0, (C, 2))
        self.cycle = 1
        self.kick_off(0, int(rng.integers(*START_WAIT)))
        for ci in range(C):
            self.cycle = cyc = ci + 1
            if cyc == self.half + 1:
                self.kick_off(1, int(rng.integers(*START_WAIT)))
            elif self.mode == AFTER_GOAL and cyc >= self.after_goal_until:
                lo, hi, p = KICKOFF_WAIT
                w = rng.integers(*lo) if rng.random() < p else rng.integers(*hi)
                self.kick_off(self.mode_team, int(w))
            np.maximum(self.cooldown - 1, 0, out=self.cooldown)
            self.play()
            target, power = self.targets()
            self.move(target, power, pnoise[ci])
            self.ball_step(bnoise[ci])
            if self.mode == PLAYON:
                self.referee()
            ppos[ci] = self.pos
            pvel[ci] = self.vel
            pbody[ci] = self.body
            bpos[ci] = self.ball
            bvel[ci] = self.bvel
            mode[ci] = self.mode
        # the half-time whistle: the last cycle of the first half is not PlayOn
        if self.half < C:
            mode[self.half - 1] = KICKOFF
        return Trajectory(cycles=np.arange(1, C + 1), playon=mode == PLAYON, mode=mode, ppos=ppos, pvel=pvel,
                          pbody=pbody, bpos=bpos, bvel=bvel, score=tuple(self.score),
                          styles=(self.styles[0].name, self.styles[1].name))


def simulate_match(rng: np.random.Generator, n_cycles: int = schema.CYCLES_PER_MATCH,
                   styles: tuple[TeamStyle, TeamStyle] = (PASSING_433, DIRECT_442)) -> Trajectory:
    """Play one match; deterministic for the generator's state."""
    return Match(rng, n_cycles, styles).run()
