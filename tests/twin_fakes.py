"""Shared helpers for the operator tests: model messages of a small scene."""

from __future__ import annotations

from shared.wire.messages import Impedance, ObjectAdded, Primitive

IMP = Impedance(stiffness_n_m=2000.0, damping_n_s_m=5.0, friction=0.3, mass_kg=0.0)
BOARD_HALF = (0.15, 0.10, 0.005)


def board(
    version: int = 1, position: tuple[float, float, float] = (0.35, 0.0, 0.05), object_id: int = 1
) -> ObjectAdded:
    return ObjectAdded(
        object_id,
        version,
        "whiteboard",
        Primitive.box(*BOARD_HALF),
        IMP,
        position,
        (0.0, 0.0, 0.0, 1.0),
        False,
    )


def ball(
    version: int = 1, position: tuple[float, float, float] = (0.0, 0.5, 0.1), object_id: int = 2
) -> ObjectAdded:
    return ObjectAdded(
        object_id,
        version,
        "ball",
        Primitive.sphere(0.05),
        IMP,
        position,
        (0.0, 0.0, 0.0, 1.0),
        False,
    )
