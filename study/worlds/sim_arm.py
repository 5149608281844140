"""The arm controller of the PyBullet world: resolved-rate velocity control holding the tool orientation,
and the authors' return to the sensing pose.

Each control tick computes the TCP's 6x7 Jacobian once (pybullet's ``calculateJacobian``) and solves damped least
squares for joint velocities that give the commanded linear velocity while an orientation error term holds the tool
at the sensing pose's orientation (the authors' reset angles give it: tool axis along base +x, level, fingers
closing along base y; their twists carry no rotation); a null-space term pulls the arm toward its sensing posture,
joints about to pass a limit are locked for the tick (the elbow, joint 4, may not straighten past
``gen3.GEN3_ELBOW_MIN_BEND_RAD``), and joint and Cartesian speeds are capped. The joints run under pybullet's
velocity motors, which sag under load; feedback (proportional and a bounded integral) on a reference that moves with
the command makes the TCP, a held object included, move at the commanded speed. Where a joint limit blocks the
commanded motion the arm stops and holds instead of drifting.

Homing is the authors' reset: first back off (a twist toward -x and +z, ``BACK_OFF_S`` seconds, the
orientation held), then a joint-space move to the sensing (reset) joint angles, every joint arriving
together.

Frames: base (x forward, y left, z up); the TCP between the finger pads (see ``study.worlds.gen3``).
"""

from __future__ import annotations

import math

import numpy as np

from study.worlds import gen3
from study.worlds.sim_render import p
from vosa.arrays import norm

# Control gains (1/s): position feedback on the integrated reference, orientation feedback, posture.
POSITION_GAIN = 3.0
# Integral action (1/s^2) removes the steady offset the few solver iterations leave under gravity (the joint
# motors sag by a few hundredths of a rad/s); its state is capped so a blocked arm does not wind it up.
INTEGRAL_GAIN = 4.0
INTEGRAL_LIMIT = 0.006  # m s
INTEGRAL_BAND = 0.005  # m: the integral only acts on errors smaller than this
# The position feedback may exceed the speed cap by this fraction: with none, a command at the cap (the
# study's 5 cm/s) saturates, the integral freezes at a stale value and a held payload rises 20 % slow.
FEEDBACK_HEADROOM = 0.3
# With joints locked at a limit, a linear velocity missed by more than this fraction: the arm cannot follow.
BLOCKED_TOLERANCE = 0.25
ORIENTATION_GAIN = 3.0
POSTURE_GAIN = 0.5
DLS_DAMPING = 0.03
_DAMPING_6 = DLS_DAMPING**2 * np.eye(6)  # the damping term of the 6x6 system every tick solves
PINV_RCOND = 1e-3  # singular values below this fraction of the largest span no task direction
JOINT_LIMIT_MARGIN = 0.03  # rad
JOINT_FORCE = 200.0  # N m: velocity motors strong enough to push objects and hold against gravity
_JOINT_FORCES = [JOINT_FORCE] * 7
_MAX_JOINT_SPEEDS: list[float] = gen3.GEN3_MAX_JOINT_SPEED.tolist()  # rad/s
# The authors' reset: back off toward -x and +z for 3 s (direction unit (-1, 0, 1) / sqrt 2, at the homing
# speed), then the joint move to the reset angles.
BACK_OFF_S = 3.0
BACK_OFF_DIRECTION = np.array([-1.0, 0.0, 1.0]) / math.sqrt(2.0)
# The joint move: proportional (1/s) toward the reset angles, all joints scaled together so they arrive
# together, the fastest at this fraction of its speed limit; done within this many radians on every joint.
JOINT_MOVE_GAIN = 1.5
# Integral action (1/s^2) on the joint error near the end: the velocity motors sag by up to 0.01 rad under
# gravity with proportional action alone. Only within JOINT_MOVE_INTEGRAL_BAND rad, capped at the limit.
JOINT_MOVE_INTEGRAL_GAIN = 4.0
JOINT_MOVE_INTEGRAL_BAND = 0.05
JOINT_MOVE_INTEGRAL_LIMIT = 0.01  # rad s
JOINT_MOVE_SPEED_FRACTION = 0.35
_JOINT_MOVE_SPEEDS = JOINT_MOVE_SPEED_FRACTION * gen3.GEN3_MAX_JOINT_SPEED  # rad/s, per joint
JOINT_MOVE_TOLERANCE_RAD = 0.003
HOMING_TIMEOUT_S = 30.0


def quat_matrix(q: tuple[float, ...] | np.ndarray) -> np.ndarray:
    """3x3 rotation of quaternion ``q`` (x, y, z, w)."""
    # pybullet takes any sequence; a tuple (what getLinkState gives) is the cheapest to hand it.
    return np.array(p.getMatrixFromQuaternion(q if isinstance(q, tuple) else list(q))).reshape(3, 3)


class ArmController:
    """Velocity control of the simulated Gen3's seven joints in one physics client.

    client, robot: the physics client and the arm's body id. arm_joints: the 7 arm joints' indices;
    tcp_link: the TCP link's index; movable: every movable DoF's joint index in pybullet's order (for
    ``calculateJacobian``). dt: the control period (s). home_speed_m_s: the back-off speed. one_svd: take the
    damped least-squares inverse and the null-space projector from one SVD of the Jacobian (the same
    matrices to rounding; ``SimSettings.one_svd_solve``) instead of an inverse and a pseudo-inverse.
    """

    def __init__(
        self,
        client: int,
        robot: int,
        arm_joints: list[int],
        tcp_link: int,
        movable: list[int],
        dt: float,
        home_speed_m_s: float,
        one_svd: bool = False,
    ) -> None:
        self.client, self.robot, self.dt = client, robot, dt
        self.one_svd = one_svd
        self.arm_joints, self.tcp_link, self.movable = arm_joints, tcp_link, movable
        self._arm_cols = [movable.index(j) for j in arm_joints]
        # The arm's columns among the movable DoFs: a slice where they are consecutive (a view, no copy).
        first = self._arm_cols[0]
        consecutive = self._arm_cols == list(range(first, first + 7))
        self._arm_span: slice | list[int] = slice(first, first + 7) if consecutive else self._arm_cols
        self.home_speed_m_s = home_speed_m_s
        self._zero_rates = [0.0] * len(movable)  # the Jacobian's joint velocities and accelerations
        self.q_rest = np.zeros(7)
        self.limits = gen3.GEN3_LOWER.copy(), gen3.GEN3_UPPER.copy()
        self.rot_des = np.eye(3)
        self._integral = np.zeros(3)
        self._x_ref = np.zeros(3)
        self._phase = ""  # "" (not homing), "back_off", "joint_move"
        self._joint_integral = np.zeros(7)
        self._phase_started = 0.0
        self._homing_started = 0.0
        self.commanded = np.zeros(7)  # rad/s: the joint velocities last commanded

    def reset(self, sensing_q: np.ndarray) -> None:
        """Start over at the sensing posture ``sensing_q`` (7,) rad (the arm already there): hold its tool
        orientation, no integral action, not homing."""
        self.q_rest = np.asarray(sensing_q, dtype=float).copy()
        self.limits = gen3.gen3_working_limits(self.q_rest)
        self.rot_des = gen3.gen3_forward_kinematics(self.q_rest)[:3, :3]
        self._integral = np.zeros(3)
        self._phase = ""
        self.set_joint_velocities(np.zeros(7))
        self._x_ref = self.tcp_pose()[0]

    # ------------------------------------------------------------------ state

    def joint_positions(self) -> np.ndarray:
        """The seven arm joints' positions (7,) rad."""
        states = p.getJointStates(self.robot, self.arm_joints, physicsClientId=self.client)
        return np.array([s[0] for s in states])

    def tcp_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """The TCP's position (3,) m and orientation (4,) xyzw, base frame."""
        x, quat = self._tcp_state()
        return x, np.array(quat)

    def _tcp_state(self) -> tuple[np.ndarray, tuple[float, ...]]:
        """The TCP's position (3,) m and its orientation as pybullet gives it (an xyzw tuple), base frame."""
        ls = p.getLinkState(self.robot, self.tcp_link, computeForwardKinematics=True, physicsClientId=self.client)
        return np.array(ls[4]), ls[5]

    def _movable_positions(self) -> list[float]:
        """Every movable DoF's position (rad or m), in pybullet's order (``movable``): the Jacobian's input,
        and the arm joints' positions among them (``_arm_cols``), read once a tick."""
        return [s[0] for s in p.getJointStates(self.robot, self.movable, physicsClientId=self.client)]

    @property
    def homing(self) -> bool:
        return bool(self._phase)

    @property
    def limits(self) -> tuple[np.ndarray, np.ndarray]:
        """The joints' (lower, upper) limits, each (7,) rad (infinite: none)."""
        return self._lower, self._upper

    @limits.setter
    def limits(self, lower_upper: tuple[np.ndarray, np.ndarray]) -> None:
        self._lower, self._upper = lower_upper
        # The limits less the margin, as arrays and as floats, for the solve's check on every tick.
        self._lower_band, self._upper_band = self._lower + JOINT_LIMIT_MARGIN, self._upper - JOINT_LIMIT_MARGIN
        self._bands = list(zip(self._lower_band.tolist(), self._upper_band.tolist(), strict=True))

    # ------------------------------------------------------------------ commands

    def set_joint_velocities(self, qdot: np.ndarray) -> None:
        """Command the seven joints' velocity motors to ``qdot`` (7,) rad/s (kept as ``commanded``)."""
        self.commanded = np.array(qdot, dtype=float)
        p.setJointMotorControlArray(
            self.robot,
            self.arm_joints,
            p.VELOCITY_CONTROL,
            targetVelocities=self.commanded.tolist(),
            forces=_JOINT_FORCES,
            physicsClientId=self.client,
        )

    def stop(self) -> None:
        """Zero joint velocities and cancel homing. The integral is kept (it holds the arm against its sag);
        the reference is where the TCP is now."""
        self._phase = ""
        self.set_joint_velocities(np.zeros(7))
        self._x_ref = self.tcp_pose()[0]

    def start_homing(self, time_s: float) -> None:
        """Begin the authors' return: back off, then the joint move to the sensing posture."""
        self._phase, self._phase_started, self._homing_started = "back_off", time_s, time_s
        self._x_ref = self.tcp_pose()[0]

    def step(self, v: np.ndarray, cap: float, time_s: float) -> str | None:
        """Set this tick's joint velocities: TCP linear velocity ``v`` (3,) m/s (ignored while homing) under
        the speed cap ``cap`` m/s. Returns "homing finished" on the tick homing ends, else None."""
        if not self._phase:
            self.set_joint_velocities(self._resolved_rate(v, cap))
            return None
        if time_s - self._homing_started > HOMING_TIMEOUT_S:
            self.stop()
            return "homing finished"
        if self._phase == "back_off":
            if time_s - self._phase_started < BACK_OFF_S - 1e-9:
                v = BACK_OFF_DIRECTION * self.home_speed_m_s
                self.set_joint_velocities(self._resolved_rate(v, max(cap, self.home_speed_m_s)))
                return None
            self._phase, self._phase_started = "joint_move", time_s
            self._joint_integral = np.zeros(7)
        qdot = self._joint_move_velocity()
        if qdot is None:
            self.stop()
            self._x_ref = self.tcp_pose()[0]
            return "homing finished"
        self.set_joint_velocities(qdot)
        return None

    def _joint_move_velocity(self) -> np.ndarray | None:
        """Joint velocities (7,) rad/s toward the sensing posture along a straight line in joint space; None
        once every joint is within ``JOINT_MOVE_TOLERANCE_RAD`` of it."""
        d = self.q_rest - self.joint_positions()
        worst = np.abs(d).max()
        if worst < JOINT_MOVE_TOLERANCE_RAD:
            return None
        if worst < JOINT_MOVE_INTEGRAL_BAND:
            self._joint_integral = np.clip(
                self._joint_integral + d * self.dt, -JOINT_MOVE_INTEGRAL_LIMIT, JOINT_MOVE_INTEGRAL_LIMIT
            )
        qdot = JOINT_MOVE_GAIN * d + JOINT_MOVE_INTEGRAL_GAIN * self._joint_integral
        scale = (np.abs(qdot) / _JOINT_MOVE_SPEEDS).max()
        limited: np.ndarray = qdot / scale if scale > 1.0 else qdot
        return limited

    # ------------------------------------------------------------------ resolved rate
    # Every tick runs this; it reads the joints once and keeps numpy's own order of floating-point operations
    # (np.linalg.norm's dot and root in ``norm``, np.trace's left-to-right sum, np.linalg.pinv's steps):
    # a last bit changed here changes the simulated person's decisions and whole attempts.

    def _jacobian(self, movable_q: list[float] | None = None) -> np.ndarray:
        """6x7 TCP Jacobian (linear; angular) from pybullet, for the arm joints only, at the movable DoFs'
        positions ``movable_q`` (``_movable_positions``; default: read now)."""
        all_q = self._movable_positions() if movable_q is None else movable_q
        zeros = self._zero_rates
        # The TCP link's centre of mass coincides with its frame (see gen3._dummy_link), so local offset 0.
        lin, ang = p.calculateJacobian(
            self.robot, self.tcp_link, [0.0, 0.0, 0.0], all_q, zeros, zeros, physicsClientId=self.client
        )
        # Column-major, as the solve's products have always seen it (their BLAS paths, and so their last
        # bits, depend on the layout).
        return np.array(lin + ang, order="F")[:, self._arm_span]

    def _resolved_rate(self, v: np.ndarray, cap: float) -> np.ndarray:
        """Joint velocities (7,) rad/s for TCP linear velocity ``v`` (3,) m/s, the tool orientation held.

        The feed-forward ``v`` is already within ``cap`` m/s; the feedback on the reference may add up to
        ``FEEDBACK_HEADROOM`` of ``cap`` on top, so that a sagging arm (a held payload) still moves at the
        commanded speed. Where a joint limit blocks the commanded motion (the edge of the workspace for
        this orientation) the arm stops along that direction instead of trading the command for a drift.
        """
        all_q = self._movable_positions()
        q = np.array(all_q)[self._arm_span]
        x, quat = self._tcp_state()
        # The error is to the reference now; the feed-forward carries the tick's motion. (Advancing the
        # reference first made the feedback add a third of ``v`` again and the TCP ran ahead of it.) A blocked
        # arm must not wind up its reference: it is kept within 2 cm of where the TCP is.
        error = self._x_ref - x
        error_norm = norm(error)
        if error_norm > 0.02:
            self._x_ref = x + error * (0.02 / error_norm)
            error = self._x_ref - x
            error_norm = norm(error)
        self._x_ref = self._x_ref + v * self.dt
        linear = v + POSITION_GAIN * error + INTEGRAL_GAIN * self._integral
        limit = cap * (1.0 + FEEDBACK_HEADROOM)
        speed = norm(linear)
        if speed > limit:
            linear *= limit / speed
            speed = norm(linear)
        elif error_norm < INTEGRAL_BAND:
            # Anti-windup: integrate only unsaturated and near the reference. The integral is for the small
            # steady sag; a transient lag (a start from rest) wound it up and the TCP then overshot the command.
            self._integral = self._integral + error * self.dt
            n = norm(self._integral)
            if n > INTEGRAL_LIMIT:
                self._integral *= INTEGRAL_LIMIT / n
        twist = np.concatenate((linear, ORIENTATION_GAIN * gen3.rotation_error(self.rot_des, quat_matrix(quat))))
        jac = self._jacobian(all_q)
        qdot, _ = self._solve(jac, twist, q)
        # Where the arm cannot give the twist (joints locked at a limit, the six left singular) damped least
        # squares answers with motion elsewhere: a held bottle commanded up sank and slid 17 cm sideways. Then
        # the arm stops at the edge: the command's lead is dropped, the rest of the reference is held with all
        # seven joints, and only as far as the limits let that go.
        achieved = jac[:3] @ qdot
        if norm(achieved - linear) > BLOCKED_TOLERANCE * max(speed, 0.01):
            lag = self._x_ref - x
            heading = v / max(norm(v), 1e-12)
            self._x_ref = x + lag - max(0.0, float(lag @ heading)) * heading
            hold = POSITION_GAIN * (self._x_ref - x) + INTEGRAL_GAIN * self._integral
            twist = np.concatenate((hold, twist[3:]))
            free, _ = self._solve(jac, twist, q, lock=False)
            qdot = free * self._limit_fraction(q, free)
        scale = max([abs(w) / top for w, top in zip(qdot.tolist(), _MAX_JOINT_SPEEDS, strict=True)])
        if scale > 1.0:
            qdot /= scale
        return qdot

    def _solve(self, jac: np.ndarray, twist: np.ndarray, q: np.ndarray, lock: bool = True) -> tuple[np.ndarray, bool]:
        """Damped least squares for ``twist`` (6,) plus the posture term: joint velocities (7,) rad/s, and
        whether joints about to pass a limit were locked for the tick (``lock``)."""
        active: np.ndarray | None = None  # the joints solved for; None: all seven (no copy of the Jacobian)
        full_posture = POSTURE_GAIN * (self.q_rest - q)
        qdot = np.zeros(7)
        for _ in range(2 if lock else 1):
            ja, posture = (jac, full_posture) if active is None else (jac[:, active], full_posture[active])
            # Posture in the null space keeps the redundant DoF near the sensing posture, away from limits.
            # The projector comes from the exact pseudo-inverse: the damped one leaks into the task space and
            # would leave a steady offset against the position feedback.
            if ja.shape[1] == 0:
                qa = np.zeros(0)  # every joint locked at a limit: nothing left to move (an SVD has no sv[0] here)
            elif self.one_svd:
                u, sv, vt = np.linalg.svd(ja, full_matrices=False)
                qa = vt.T @ ((sv / (sv * sv + DLS_DAMPING**2)) * (u.T @ twist))
                # numpy's pinv keeps the same singular values; they come largest first, so the last says
                # whether all are kept (nearly every tick: then no copy).
                cutoff = PINV_RCOND * sv[0]
                kept = vt if sv[-1] > cutoff else vt[sv > cutoff]
                qa += posture - kept.T @ (kept @ posture)
            else:
                inv = ja.T @ np.linalg.inv(ja @ ja.T + _DAMPING_6)
                qa = inv @ twist
                qa += (_identity(ja.shape[1]) - _pinv(ja) @ ja) @ posture
            if active is None:
                qdot = qa
            else:
                qdot = np.zeros(7)
                qdot[active] = qa
            nxt = q + qdot * self.dt
            # Nearly every tick every joint stays inside its band: floats tell that at a third of the cost.
            if not lock or not any(n < lo or n > hi for n, (lo, hi) in zip(nxt.tolist(), self._bands, strict=True)):
                break
            hitting = ((nxt < self._lower_band) & (qdot < 0)) | ((nxt > self._upper_band) & (qdot > 0))
            if not hitting.any():
                break
            active = ~hitting if active is None else active & ~hitting
        return qdot, active is not None

    def _limit_fraction(self, q: np.ndarray, qdot: np.ndarray) -> float:
        """The largest s in [0, 1] for which ``q + s qdot dt`` stays inside the joint limits' margin."""
        s = 1.0
        lower, upper = self._lower_band, self._upper_band
        for i in range(7):
            step = qdot[i] * self.dt
            if step < 0 and np.isfinite(lower[i]):
                s = min(s, max(0.0, (lower[i] - q[i]) / step))
            elif step > 0 and np.isfinite(upper[i]):
                s = min(s, max(0.0, (upper[i] - q[i]) / step))
        return s


_IDENTITY_7 = np.eye(7)


def _identity(n: int) -> np.ndarray:
    """The n x n identity (the seven joints' one made once)."""
    return _IDENTITY_7 if n == 7 else np.eye(n)


def _pinv(a: np.ndarray) -> np.ndarray:
    """``np.linalg.pinv(a, rcond=PINV_RCOND)`` for a real matrix, its steps in its order (the same matrix to
    the last bit) without its checks and wrapping, which cost as much as its SVD for the 6x7 Jacobian."""
    if a.size == 0:  # every joint locked
        return np.empty(a.shape[::-1])
    u, s, vt = np.linalg.svd(a, full_matrices=False)
    cutoff = PINV_RCOND * s.max()
    # Largest first: where the last is kept, all are (nearly every tick).
    s = 1.0 / s if s[-1] > cutoff else np.divide(1.0, s, where=s > cutoff, out=np.zeros_like(s))
    pinv: np.ndarray = vt.T @ (s[:, np.newaxis] * u.T)
    return pinv
