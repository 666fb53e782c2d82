"""Closed-loop behaviour of the controllers (Eqs. 11, 17)."""

from __future__ import annotations

import numpy as np
import pytest

from mrptree.control import CarController, QuadrotorController
from mrptree.control.quadrotor import linearize_hover, zoh_discretize
from mrptree.models import Car, Quadrotor
from mrptree.world import World


def test_lqr_closed_loop_is_stable():
    ctl = QuadrotorController()
    A, B = linearize_hover(ctl.params)
    Ad, Bd = zoh_discretize(A, B, ctl.dt)
    eig = np.abs(np.linalg.eigvals(Ad - Bd @ ctl.K))
    assert eig.max() < 1.0


def _fly(ref, x0, wind, T, dt=0.02):
    q = Quadrotor()
    ctl = QuadrotorController(dt=dt)
    x = x0.copy()
    traj = [x]
    for _ in range(int(T / dt)):
        x = q.step(x, ctl(x, ref), wind, dt)
        traj.append(x)
    return np.array(traj)


def test_quadrotor_reaches_setpoint_10m_away_inside_workspace():
    x0 = np.zeros(12)
    x0[:3] = [5.0, 10.0, 1.0]
    ref = np.array([15.0, 10.0, 3.0, 0.5])
    traj = _fly(ref, x0, np.zeros(3), 20.0)
    np.testing.assert_allclose(traj[-1, :3], ref[:3], atol=0.01)
    assert abs(traj[-1, 8] - 0.5) < 0.01
    world = World(size_m=(30.0, 40.0, 5.0))
    assert world.in_bounds(traj[:, :3], 0.3).all()
    assert np.abs(traj[:, 6:8]).max() < 0.6  # tilt stays bounded
    assert traj[:, 2].max() < 3.3  # little altitude overshoot


def test_quadrotor_holds_position_in_5ms_wind():
    x0 = np.zeros(12)
    x0[:3] = [10.0, 10.0, 2.0]
    ref = np.array([10.0, 10.0, 2.0, 0.0])
    traj = _fly(ref, x0, np.array([5.0, 0.0, 0.0]), 30.0)
    err = np.linalg.norm(traj[-500:, :3] - ref[:3], axis=1)
    assert err.max() < 0.5
    assert traj[-1, 0] > ref[0]  # pushed downwind: no integral action (the correction h helps)


def test_car_follows_moving_reference_at_1ms():
    c = Car()
    ctl = CarController()
    x = np.zeros(5)
    dt = 0.02
    lags = []
    for i in range(int(40 / dt)):
        t = i * dt
        ref = np.array([2.0 + 1.0 * t, 1.0, 0.0])
        x = c.step(x, ctl(x, ref), None, dt)
        if t > 25:
            lags.append(ref[:2] - x[:2])
    lags = np.array(lags)
    assert lags[:, 0].max() < 1.0 and lags[:, 0].min() > 0.5  # steady along-track lag
    assert np.abs(lags[:, 1]).max() < 0.02  # on the line
    assert x[2] == pytest.approx(1.0, abs=0.01)


def test_car_brakes_to_stop_at_its_reference():
    c = Car()
    ctl = CarController()
    x = np.array([0.0, 0.0, 1.0, 0.0, 0.0])
    for _ in range(200):
        x = c.step(x, ctl(x, np.array([0.0, 0.0, 0.0])), None, 0.02)
    assert abs(x[2]) < 1e-3
    assert x[0] < 0.5  # full braking: stops within half a metre from 1 m/s


def test_car_reverses_to_a_point_behind():
    c = Car()
    ctl = CarController()
    x = np.zeros(5)
    for _ in range(1500):
        x = c.step(x, ctl(x, np.array([-5.0, 0.0, 0.0])), None, 0.02)
    assert x[0] < -3.9 and abs(x[1]) < 1e-6
