"""The success criterion of a rollout, applied to its measurements.

Checked at `monitor_rate` from the moment the force starts until the end of
the settling period; the robot fails at the first violation of any of:

1. base height: |z_base - z_base,ref| <= `base_height_tol` (0.10 m), where
   the reference is the commanded posture placed on the feet (Pinocchio);
2. trunk pitch: |pitch_base - pitch_ref| <= `pitch_tol` (0.30 rad);
3. both soles flat on the floor: tilt <= `sole_tilt_max` (0.05 rad) and the
   sole plane at most `sole_lift_max` (0.01 m) above the floor;
4. the centre of pressure from the MuJoCo contact forces lies inside the
   support polygon (convex hull of both soles) by at least
   `cop_margin_min` (1 mm), i.e. the feet are not rolling about an edge;
   no contact force at all also fails.

A violation of 1-3 (or lost contact) means the robot fell or is falling: the
rollout stops there (`fell`). A rollout that only touched the support edge
(4) is a failure too, but it continues, so the result also says whether the
robot recovered (`fell` False) or fell later.

`Verdict` also keeps the worst CoP margin, whether the CoP left the
problem's band [delta-, delta+] (relative to the soles' midpoint), the
largest sole slip, the largest base and pitch errors and the largest hand
drift from the person's grip (the hands' positions at the force onset).
"""

from __future__ import annotations

import math

import numpy as np

from stsopt.sim.measure import Measurement
from stsopt.sim.reference import Posture
from stsopt.sim.settings import Criterion


def fall_reason(m: Measurement, ref: Posture, crit: Criterion) -> str:
    """Why the robot has fallen or is falling (checks 1-3 and lost contact), or ''."""
    base_err, pitch_err = abs(m.base_z - ref.base_z), abs(m.pitch - ref.pitch)
    if base_err > crit.base_height_tol:
        return f"base height off by {base_err:.3f} m"
    if pitch_err > crit.pitch_tol:
        return f"trunk pitch off by {pitch_err:.3f} rad"
    if m.sole_tilt > crit.sole_tilt_max:
        return f"sole tilted {m.sole_tilt:.3f} rad"
    if m.sole_lift > crit.sole_lift_max:
        return f"sole lifted {m.sole_lift * 1e3:.1f} mm"
    if m.fz_total <= 0.0:
        return "no sole contact"
    return ""


def edge_reason(m: Measurement, crit: Criterion) -> str:
    """Why the CoP is at the support edge (check 4), or ''."""
    if m.cop_margin < crit.cop_margin_min:
        return f"CoP at the support edge (margin {m.cop_margin * 1e3:.1f} mm)"
    return ""


class Verdict:
    """The criterion applied tick by tick from the force onset, with the worst values seen.

    Attributes:
        failure_time: time of the first violation [s] (NaN while none).
        failure_reason: which check failed first ('' while none).
        fallen: checks 1-3 failed or contact was lost.
        fall_time: time of the fall [s] (NaN while standing).
        worst_margin: smallest CoP margin [m].
        cop_min: smallest CoP x relative to the soles' midpoint [m].
        cop_max: largest CoP x relative to the soles' midpoint [m].
        band_excess: largest distance of the CoP beyond the band (<= 0: it stayed inside) [m].
        max_slip: largest horizontal displacement of a sole from its start [m].
        max_base: largest |base height - reference| [m].
        max_pitch: largest |pitch - reference| [rad].
        max_hand_drift: largest distance of a hand from its position at the force onset (the grip) [m]
            (NaN without `hands_start`).
    """

    def __init__(self, crit: Criterion, band: tuple[float, float], soles_start: np.ndarray,
                 hands_start: np.ndarray | None = None):
        self.crit = crit
        self.band = band
        self.soles_start = soles_start
        self.hands_start = None if hands_start is None else np.array(hands_start, dtype=float)
        self.max_hand_drift = math.nan if hands_start is None else 0.0
        self.failure_time, self.failure_reason = math.nan, ""
        self.fallen, self.fall_time = False, math.nan
        self.worst_margin, self.band_excess = math.inf, 0.0
        self.cop_min, self.cop_max = math.inf, -math.inf
        self.max_slip = self.max_base = self.max_pitch = 0.0

    @property
    def success(self) -> bool:
        """No check has failed."""
        return math.isnan(self.failure_time)

    def update(self, t: float, m: Measurement, ref: Posture) -> bool:
        """Apply the criterion at time `t`; True when the robot falls at this tick."""
        lo_band, hi_band = self.band
        self.worst_margin = min(self.worst_margin, m.cop_margin)
        if m.fz_total > 0:
            x_rel = float(m.cop[0]) - float(m.mid[0])
            self.cop_min, self.cop_max = min(self.cop_min, x_rel), max(self.cop_max, x_rel)
            self.band_excess = max(self.band_excess, lo_band - x_rel, x_rel - hi_band)
        slip = float(np.max(np.linalg.norm(m.soles_xy - self.soles_start, axis=1)))
        self.max_slip = max(self.max_slip, slip)
        self.max_base = max(self.max_base, abs(m.base_z - ref.base_z))
        self.max_pitch = max(self.max_pitch, abs(m.pitch - ref.pitch))
        if self.hands_start is not None:
            drift = float(np.max(np.linalg.norm(m.hands - self.hands_start, axis=1)))
            self.max_hand_drift = max(self.max_hand_drift, drift)
        reason = fall_reason(m, ref, self.crit)
        falls = bool(reason)
        if falls:
            self.fallen, self.fall_time = True, t
        else:
            reason = edge_reason(m, self.crit)
        if reason and math.isnan(self.failure_time):
            self.failure_time, self.failure_reason = t, reason
        return falls
