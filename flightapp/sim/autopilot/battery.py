"""The mock autopilots' battery: charge used integrated from a current that follows the thrust,
the voltage linear in the charge left minus an IR drop (pure functions of the config and state)."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class BatteryConfig:
    cells: int = 4
    capacity_mah: float = 5000.0
    v_empty_cell: float = 3.5
    v_full_cell: float = 4.2
    internal_resistance_ohm: float = 0.02
    idle_current_a: float = 0.5  # avionics
    amps_per_newton: float = 1.0  # thrust -> current
    initial_remaining: float = 1.0


def initial_consumed_mah(b: BatteryConfig) -> float:
    return (1.0 - b.initial_remaining) * b.capacity_mah


def current_a(b: BatteryConfig, thrust_n: float) -> float:
    return b.idle_current_a + b.amps_per_newton * max(0.0, thrust_n)


def consumed_after(consumed_mah: float, current: float, dt: float) -> float:
    """Charge used [mAh] after drawing `current` [A] for dt [s]."""
    return consumed_mah + current * dt / 3.6


def remaining(b: BatteryConfig, consumed_mah: float) -> float:
    """Charge left, 0..1."""
    return max(0.0, min(1.0, 1.0 - consumed_mah / b.capacity_mah))


def voltage(b: BatteryConfig, consumed_mah: float, current: float) -> float:
    cell = b.v_empty_cell + (b.v_full_cell - b.v_empty_cell) * remaining(b, consumed_mah)
    return b.cells * cell - b.internal_resistance_ohm * current
