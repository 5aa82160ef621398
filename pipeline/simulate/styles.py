"""Two team styles: formations in the team's own frame (attacking +x) and behaviour knobs.

A formation is where each unum stands when the ball is at the centre spot; it shifts with
the ball (``shift``) and with possession (``attack_push``/``defend_drop``), and it stretches
(``stretch``). The tested team (left, the observer's) plays a high-pressing 4-3-3 that passes a
lot; the other team plays a deeper 4-4-2 that dribbles and clears more.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class TeamStyle:
    name: str
    formation: tuple[tuple[float, float], ...]  # unum 1..11, own frame, ball at (0, 0)
    shift: tuple[float, float]  # home += ball * shift
    stretch: tuple[float, float]  # home = base * stretch + ...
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
        return np.asarray(self.formation, dtype=np.float64)


PASSING_433 = TeamStyle(
    name="passing-433",
    formation=((-50.0, 0.0), (-13.0, -6.0), (-13.0, 6.0), (-11.0, -22.0), (-11.0, 22.0), (-5.0, 0.0),
               (1.0, -11.0), (1.0, 11.0), (11.0, -3.0), (9.0, -26.0), (9.0, 26.0)),
    shift=(0.55, 0.30), stretch=(0.90, 1.05), attack_push=6.0, defend_drop=2.0,
    dash_max=100.0, formation_gain=28.0, pass_prob=0.62, shoot_distance=27.0,
    pass_error_deg=6.0, shot_error_deg=5.0, dribble_speed=(0.6, 0.95), clear_prob=0.35,
    pressers=1, creativity=0.8, offside_prob=0.02,
)

DIRECT_442 = TeamStyle(
    name="direct-442",
    formation=((-50.0, 0.0), (-16.0, -6.0), (-16.0, 6.0), (-15.0, -21.0), (-15.0, 21.0), (-5.0, -7.0),
               (-5.0, 7.0), (-3.0, -25.0), (-3.0, 25.0), (8.0, -5.0), (8.0, 5.0)),
    shift=(0.45, 0.35), stretch=(0.80, 0.95), attack_push=4.0, defend_drop=4.0,
    dash_max=90.0, formation_gain=22.0, pass_prob=0.45, shoot_distance=30.0,
    pass_error_deg=8.0, shot_error_deg=6.5, dribble_speed=(0.7, 1.05), clear_prob=0.55,
    pressers=1, creativity=1.2, offside_prob=0.035,
)

STYLES = {s.name: s for s in (PASSING_433, DIRECT_442)}
