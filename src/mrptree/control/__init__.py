"""Stabilizing control laws ``u = K(x_d - x)`` for the quadrotor and the car (Eqs. 11, 17)."""

from mrptree.control.car import CarController, CarControllerParams
from mrptree.control.quadrotor import QuadrotorController, QuadrotorControllerParams

__all__ = [
    "CarController",
    "CarControllerParams",
    "QuadrotorController",
    "QuadrotorControllerParams",
]
