"""Car-like robot tracking law (paper Eq. 17, in body-frame error form).

The reference is a moving point ``r = [x_d, y_d, psi_d]``. The position error is
expressed in the body frame; the law is

* speed: ``v_d = clip(k_p * dist * cos(e_psi), v_turn, v_max)`` when the point is
  ahead, 0 when it is within ``stop_radius_m`` or behind and nearer than
  ``behind_stop_radius_m`` (braking, never a U-turn for a point just passed), and
  reverse, ``-clip(k_p * dist * |cos e_psi|, v_turn, v_reverse)``, with the rear aimed
  at a point farther behind; traction ``T = c v_d |v_d| + m k_v (v_d - v)``;
* steering: desired yaw rate ``r_d = k_psi * e_psi`` towards the point (or towards
  ``psi_d`` when holding), inverted through the steady state of Eq. 16
  (``sin delta = c_r r_d |r_d| / (b T)``) plus rate feedback ``k_r (r_d - r)``.

Both outputs are clipped by the model's input limits; with T < 0 the steering sign is
flipped because Eq. 16 turns the car with ``T sin delta``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from mrptree.models.car import NU, NX, CarParams


@dataclass(frozen=True)
class CarControllerParams:
    speed_gain_1_s: float = 1.2
    velocity_gain_1_s: float = 2.0
    max_speed_m_s: float = 1.2
    turn_speed_m_s: float = 0.3
    heading_gain_1_s: float = 2.0
    rate_gain: float = 0.5
    stop_radius_m: float = 0.25
    behind_stop_radius_m: float = 1.0
    max_reverse_speed_m_s: float = 0.5
    brake_gain_1_s: float = 8.0
    """Speed feedback gain when holding (braking); saturates at the force limit."""


@njit(cache=True)
def car_control(x, ref, P, C, out):  # pragma: no cover - compiled
    """Control law for one car. ``P`` car params array, ``C`` packed controller params."""
    m = P[0]
    b = P[2]
    c = P[3]
    cr = P[4]
    dx = ref[0] - x[0]
    dy = ref[1] - x[1]
    psi = x[3]
    dist = math.sqrt(dx * dx + dy * dy)
    hold = False
    if dist < C[6]:
        hold = True
        epsi = ref[2] - psi
    else:
        epsi = math.atan2(dy, dx) - psi
    epsi = math.atan2(math.sin(epsi), math.cos(epsi))
    ce = math.cos(epsi)
    reverse = False
    if not hold and ce < 0.0:
        if dist < C[7]:
            hold = True
        else:
            reverse = True
            epsi = math.atan2(math.sin(epsi + math.pi), math.cos(epsi + math.pi))
    if hold:
        vd = 0.0
    elif reverse:
        vd = -min(max(C[0] * dist * (-ce), C[3]), C[8])
    else:
        vd = min(max(C[0] * dist * ce, C[3]), C[2])
    if hold:
        T = -m * C[9] * x[2]
    else:
        T = c * vd * abs(vd) + m * C[1] * (vd - x[2])
    T = min(max(T, -P[6]), P[6])
    rd = C[4] * epsi
    if reverse:
        rd = -rd  # backing up: the heading turns opposite to the rear's bearing error
    if hold:
        rd = 0.0
    if abs(T) > 1e-6:
        sd = cr * rd * abs(rd) / (b * abs(T))
        sd = min(max(sd, -1.0), 1.0)
        delta = math.asin(sd) + C[5] * (rd - x[4])
        if T < 0.0:
            delta = -delta
    else:
        delta = 0.0
    out[0] = T
    out[1] = min(max(delta, -P[5]), P[5])


@njit(cache=True)
def _car_control_batch(x, ref, P, C, out):  # pragma: no cover - compiled
    for i in range(x.shape[0]):
        car_control(x[i], ref[i], P[i], C[i], out[i])


@dataclass(frozen=True)
class CarController:
    params: CarParams = field(default_factory=CarParams)
    cparams: CarControllerParams = field(default_factory=CarControllerParams)

    @property
    def packed(self) -> np.ndarray:
        c = self.cparams
        return np.array(
            [
                c.speed_gain_1_s,
                c.velocity_gain_1_s,
                c.max_speed_m_s,
                c.turn_speed_m_s,
                c.heading_gain_1_s,
                c.rate_gain,
                c.stop_radius_m,
                c.behind_stop_radius_m,
                c.max_reverse_speed_m_s,
                c.brake_gain_1_s,
            ]
        )

    def __call__(self, x: np.ndarray, ref: np.ndarray) -> np.ndarray:
        x = np.asarray(x, dtype=np.float64)
        ref = np.asarray(ref, dtype=np.float64)
        batch = np.broadcast_shapes(x.shape[:-1], ref.shape[:-1])
        xb = np.ascontiguousarray(np.broadcast_to(x, (*batch, NX)).reshape(-1, NX))
        rb = np.ascontiguousarray(np.broadcast_to(ref, (*batch, 3)).reshape(-1, 3))
        n = xb.shape[0]
        P = np.ascontiguousarray(np.broadcast_to(self.params.array, (n, self.params.array.size)))
        C = np.ascontiguousarray(np.broadcast_to(self.packed, (n, 10)))
        out = np.empty((n, NU))
        _car_control_batch(xb, rb, P, C, out)
        return out.reshape(*batch, NU)
