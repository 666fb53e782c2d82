"""Robot dynamics: quadrotor UAV (12 states) and car-like UGV (5 states)."""

from mrptree.models.car import Car, CarParams
from mrptree.models.quadrotor import GRAVITY_M_S2, Quadrotor, QuadrotorParams

__all__ = ["GRAVITY_M_S2", "Car", "CarParams", "Quadrotor", "QuadrotorParams"]
