"""Candidate intents: what perception (or an oracle list) offers the predictor."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from vosa.arrays import FloatArray


@dataclass(frozen=True, eq=False)
class Intent:
    """One candidate goal in the base frame.

    position: (3,) metres, the goal the robot drives the end effector to (a perceived cluster's centroid plus
    the configured intent offset, an oracle object position or a placement intent). point_count: points in the
    cluster (0 when not perceived). extent: (3,) metres, axis-aligned size of the cluster. top_height: metres,
    highest point of the cluster. lower: (3,) metres, the cluster's lowest corner (the minimum x, y and z of its
    points; the box ``lower`` to ``lower + extent`` holds every point), None when not perceived.
    """

    position: FloatArray
    point_count: int = 0
    extent: FloatArray = field(default_factory=lambda: np.zeros(3))
    top_height: float = 0.0
    lower: FloatArray | None = None


@dataclass(frozen=True, eq=False)
class IntentSet:
    """The intents perceived in one frame (or carried over from an earlier one).

    frozen: True when this frame did not update the set (camera too close, too few points...), in which
    case ``intents`` are the ones carried over and ``reason`` says why. count: the object count the
    counter gave for this frame (None when frozen before counting). time: seconds, the frame's time.
    """

    intents: tuple[Intent, ...]
    frozen: bool = False
    reason: str = ""
    count: int | None = None
    time: float = 0.0

    @property
    def positions(self) -> FloatArray:
        """(K, 3) goal positions, metres, base frame."""
        if not self.intents:
            return np.zeros((0, 3))
        return np.stack([i.position for i in self.intents])
