"""The gripper's geometry: one two-finger parallel gripper that every part reads.

``GEN3_GRIPPER`` (Robotiq-2F-85-like, the authors' gripper) is what ``study.worlds.gen3`` builds the simulated
arm's fingers from, what ``PyBulletWorld`` (its ``gripper``) judges a grasp with, what the kinematic world
(``study.worlds.kinematic``) models, and what the simulated participant (``study.simulated.SimulatedOperator``,
given it by whoever builds the world) sees of the gripper. A new gripper is a new ``GripperGeometry`` given to
all of them: the operator has no default, so one cannot be left with the old fingers.

Frames: the tool axis is the TCP's z (for the level gripper of the study, base +x); the fingers close along
the closing axis (base y). Units: metres, kilograms.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class GripperGeometry:
    """A two-finger parallel gripper.

    name: what it is. opening_m: the gap between the pads' inner faces when open. finger_thickness_m: each
    finger's thickness outside its pad, along the closing axis. finger_width_m: a finger's width across the
    closing axis. finger_length_m: a finger's length along the tool axis, from the body's end (the pads span
    it). fingertip_reach_m: how far the fingertips reach beyond the TCP along the tool axis (the TCP sits
    between the pads, this far back from the tips). body_size_m: the gripper body's (closing axis, across,
    tool axis) extent from the flange. body_mass_kg / finger_mass_kg: for the simulation's dynamics.
    grasp_tolerance_m: how far an object's extent along the closing axis may pass the pads' inner faces and
    still be between them. grasp_min_overlap_m: how far the pads must reach into an object along the tool axis
    to hold it.
    """

    name: str
    opening_m: float
    finger_thickness_m: float
    finger_width_m: float
    finger_length_m: float
    fingertip_reach_m: float
    body_size_m: tuple[float, float, float]
    body_mass_kg: float
    finger_mass_kg: float
    grasp_tolerance_m: float
    grasp_min_overlap_m: float

    @property
    def half_opening_m(self) -> float:
        """m: each finger's stroke, from the closed centre to its open pad's inner face."""
        return self.opening_m / 2.0

    @property
    def outer_half_width_m(self) -> float:
        """m: from the pads' centre to a finger's outer face, open (what a person sees of its width)."""
        return self.opening_m / 2.0 + self.finger_thickness_m

    @property
    def tcp_offset_m(self) -> float:
        """m: from the flange to the TCP along the tool axis (the body, the fingers, back by the reach)."""
        return self.body_size_m[2] + self.finger_length_m - self.fingertip_reach_m

    @property
    def pad_span_m(self) -> tuple[float, float]:
        """(near, far), m: where the pads span along the tool axis from the TCP, measured toward the palm
        (negative: beyond the TCP, toward the fingertips)."""
        return -self.fingertip_reach_m, self.finger_length_m - self.fingertip_reach_m


GEN3_GRIPPER = GripperGeometry(
    name="Robotiq-2F-85-like two-finger gripper",
    opening_m=0.085,
    finger_thickness_m=0.012,
    finger_width_m=0.022,
    finger_length_m=0.075,
    fingertip_reach_m=0.02,
    body_size_m=(0.09, 0.055, 0.075),
    body_mass_kg=0.9,
    finger_mass_kg=0.05,
    grasp_tolerance_m=0.002,
    grasp_min_overlap_m=0.005,
)
