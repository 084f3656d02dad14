"""Virtual ink: where the operator's proxy touches the twin board (spec 02 scoring), in the
twin board's own frame, with the rendered force and the operator sample published in the same
tick. The remote's real ink (:mod:`remote_daemon.ink`) carries the sample the robot executed,
so the two inks can be paired point by point. The record is a :class:`shared.ink.InkStore`:
memory bounded (spilled to disk every few thousand points), its CSV written at shutdown."""

from __future__ import annotations

from shared.ink import InkPoint, InkStore

__all__ = ["InkPoint", "VirtualInk"]


class VirtualInk(InkStore):
    """Proxy contact points with the twin board, in the twin board's frame, with force and
    ``seq``, the operator sample published in the same tick (the remote's real ink carries
    the sample it executed, so the two inks can be paired point by point)."""
