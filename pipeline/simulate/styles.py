"""Two team styles: formations in the team's own frame (attacking +x) and behaviour knobs.

A formation is where each unum stands when the ball is at the centre spot; it shifts with
the ball (each unum by its own factors) and with possession (``attack_push``/``defend_drop``). The tested team (left, the observer's) plays a high-pressing 4-3-3 that passes a
lot; the other team plays a deeper 4-4-2 that dribbles and clears more.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class TeamStyle:
    name: str
    formation: tuple[tuple[float, float, float, float], ...]  # unum 1..11: x, y at ball (0, 0), shift x, y
    attack_push: float  # extra +x when the team has the ball
    defend_drop: float  # extra -x when it has not
    dash_max: float  # dash power of a chaser
    formation_gain: float  # dash power per metre of distance to the home position
    pass_prob: float  # chance to pass when not shooting, else dribble
    shoot_distance: float
    pass_error_deg: float
    shot_error_deg: float
    dribble_speed: tuple[float, float]
    clear_prob: float  # under pressure in its own third: clear long
    pressers: int  # defenders who close down the holder besides the interceptor
    creativity: float  # randomness of the pass choice
    offside_prob: float  # chance that a forward pass into the last third is flagged offside

    def base(self) -> np.ndarray:
        return np.asarray(self.formation, dtype=np.float64)[:, :2]

    def shifts(self) -> np.ndarray:
        return np.asarray(self.formation, dtype=np.float64)[:, 2:]


#: helios-like 4-3-3 (x, y, shift_x, shift_y per unum; the shifts measured on real games):
#: 2-3 centre backs, 4-5 side backs, 6 defensive midfielder, 7-8 midfielders, 9-10 wingers, 11 striker
PASSING_433 = TeamStyle(
    name="passing-433",
    formation=((-49.9, 0.0, 0.01, 0.15), (-18.3, -5.9, 0.47, 0.35), (-18.3, 5.8, 0.47, 0.34),
               (-15.2, -16.0, 0.55, 0.31), (-15.4, 16.3, 0.55, 0.30), (-8.3, 0.0, 0.62, 0.43),
               (-1.9, -10.2, 0.63, 0.35), (-1.5, 10.4, 0.59, 0.33), (11.0, -21.1, 0.62, 0.22),
               (10.6, 21.3, 0.61, 0.22), (9.0, 0.0, 0.64, 0.43)),
    attack_push=8.0, defend_drop=8.0,
    dash_max=100.0, formation_gain=18.0, pass_prob=0.62, shoot_distance=32.0,
    pass_error_deg=6.0, shot_error_deg=5.0, dribble_speed=(0.6, 0.95), clear_prob=0.35,
    pressers=1, creativity=0.8, offside_prob=0.02,
)

#: a flatter, deeper 4-4-2 that dribbles and clears more: 9-10 wide midfielders, 7-11 strikers
DIRECT_442 = TeamStyle(
    name="direct-442",
    formation=((-49.9, 0.0, 0.01, 0.15), (-19.0, -6.0, 0.46, 0.35), (-19.0, 6.0, 0.46, 0.35),
               (-17.0, -18.0, 0.52, 0.30), (-17.0, 18.0, 0.52, 0.30), (-6.0, -6.0, 0.60, 0.40),
               (8.0, -5.0, 0.63, 0.40), (-6.0, 6.0, 0.60, 0.40), (-1.0, -22.0, 0.62, 0.22),
               (-1.0, 22.0, 0.62, 0.22), (9.0, 5.0, 0.64, 0.40)),
    attack_push=8.0, defend_drop=9.0,
    dash_max=100.0, formation_gain=17.0, pass_prob=0.45, shoot_distance=34.0,
    pass_error_deg=6.5, shot_error_deg=6.0, dribble_speed=(0.7, 1.05), clear_prob=0.5,
    pressers=2, creativity=0.9, offside_prob=0.035,
)

STYLES = {s.name: s for s in (PASSING_433, DIRECT_442)}
