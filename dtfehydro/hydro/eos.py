"""Ideal-gas equation of state, P = (gamma - 1) rho u."""
import numpy as np


def pressure(rho, u, gamma):
    return (gamma - 1.0) * rho * u


def sound_speed(u, gamma):
    return np.sqrt(gamma * (gamma - 1.0) * np.maximum(u, 0.0))
