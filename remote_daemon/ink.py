"""Real ink: every point where the marker tip touches the board, in the board's own frame
(spec 02 scoring), with the contact force, the time and the operator sample the robot was
executing. The record is a :class:`shared.ink.InkStore`: memory bounded (spilled to disk
every few thousand points), its CSV written at shutdown."""

from __future__ import annotations

from shared.ink import InkStore


class InkRecorder(InkStore):
    """Append-only real-ink record: ``t_s``, ``x_m``, ``y_m`` (board frame), ``force_n``, and
    ``seq``: the operator sample whose command the robot was executing (−1: none), so real
    ink can be paired with the virtual ink made from the same sample."""
