"""The humanoid robot arm: URDF model in a headless pybullet client, kinematics in float64.

Frames
------
* **world** = the table frame of recording v1 (origin at the centre of the player's end line on the
  table surface, x towards the opponent, y to the player's left, z up).  The pybullet world *is*
  the table frame.
* **base** = the URDF root link ``base`` (pedestal; origin on the floor under the chest, x forward,
  y left, z up).  It is placed in the world by ``base_position`` / ``base_orientation`` — the calibration
  that relates the robot to the capture frame, as in the paper.  The base link's inertial frame is
  its link frame, so pybullet's base pose and the URDF base pose coincide.
* **paddle** = the URDF link ``paddle`` whose link frame is the mocap paddle frame (origin at the
  blade centre, z = forehand-face normal, y = handle → tip).

Kinematics are computed here in float64 from the parsed URDF (pybullet's ``getLinkState`` returns
float32-rounded values, and ``calculateJacobian`` takes its point in the link's centre-of-mass
frame); :meth:`Arm.fk_pybullet` and :meth:`Arm.jacobian_pybullet` give pybullet's own answers for
cross-checks.  Joint vectors ``q`` are the 7 arm joints in :attr:`Arm.joint_names` order (rad).
"""
from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mocap.base import rotations as quat
from mocap.base.rotations import cross
from mocap.base import InputError
from mocap.io import DATA_DIR

from ._batch import body_distances
from ._client import PybulletClient
from ._distance import CollisionShapes, body_witnesses, gjk_scratch
from ._kernels import chain_kinematics

DEFAULT_URDF = DATA_DIR / "robots" / "humanoid_right_arm.urdf"
"""The strokelab humanoid (torso, head, 7-DOF right arm, paddle)."""

DEFAULT_BASE_POSITION = np.array([-0.80, 0.15, -0.76])
"""Robot base (floor under the chest) in the table frame (m): behind the end line where the
right-handed backhand player stood; the floor is 0.76 m below the table surface, so the right
shoulder (1.29 m above the floor in the crouched ready stance) is at z ≈ 0.53 m in the table frame.
Chosen so the demo's backhand patterns stay inside the workspace, clear of joint limits and body."""

DEFAULT_BASE_ORIENTATION = np.array([np.cos(0.1), 0.0, 0.0, np.sin(0.1)])
"""Base orientation ``[w, x, y, z]`` (base → table): a backhand stance, turned 0.2 rad (11°) to
the robot's left from facing the net (+x)."""

PADDLE_LINK = "paddle"
BODY_LINKS = ("base", "torso", "head")
"""Links of the robot's own body the arm must keep away from."""
ARM_COLLISION_LINKS = ("r_upper_arm", "r_forearm", "r_hand", "paddle")
"""Arm links checked against :data:`BODY_LINKS` (the shoulder links touch the torso by design)."""


def _rpy_matrix(rpy) -> np.ndarray:
    """URDF fixed-axis roll-pitch-yaw → rotation matrix ``Rz(y) Ry(p) Rx(r)``, shape (3, 3)."""
    return quat.rpy_matrix(rpy)


def rotation_error(R_des: np.ndarray, R: np.ndarray) -> np.ndarray:
    """Rotation vector (3,) in the table frame taking ``R`` to ``R_des``: ``exp(e) R = R_des``.

    Both are (3, 3) body → table matrices; the angle |e| is in [0, π].
    """
    return quat.log_matrix(R_des @ R.T)


def _floats(text: str | None, default, source, field) -> np.ndarray:
    if text is None:
        return np.array(default, dtype=float)
    try:
        return np.array([float(x) for x in text.split()], dtype=float)
    except ValueError:
        raise InputError("not a list of numbers", file=source, field=field) from None


@dataclass
class _Joint:
    name: str
    kind: str
    parent: str
    child: str
    xyz: np.ndarray
    R: np.ndarray
    axis: np.ndarray
    lower: float
    upper: float
    velocity: float


def _parse_urdf(path: Path) -> tuple[str, dict[str, _Joint]]:
    """Root link name and joints by child link name."""
    try:
        root = ET.parse(path).getroot()
    except (ET.ParseError, OSError) as exc:
        raise InputError(f"not a readable URDF ({exc})", file=path) from None
    joints = {}
    for j in root.findall("joint"):
        origin = j.find("origin")
        xyz = _floats(origin.get("xyz") if origin is not None else None, [0, 0, 0], path, "origin")
        rpy = _floats(origin.get("rpy") if origin is not None else None, [0, 0, 0], path, "origin")
        axis_el = j.find("axis")
        axis = _floats(axis_el.get("xyz") if axis_el is not None else None, [1, 0, 0], path, "axis")
        limit = j.find("limit")
        lim = lambda k, d: float(limit.get(k, d)) if limit is not None else d  # noqa: E731
        child = j.find("child").get("link")
        joints[child] = _Joint(j.get("name"), j.get("type"), j.find("parent").get("link"), child,
                               xyz, _rpy_matrix(rpy), axis / np.linalg.norm(axis),
                               lim("lower", -np.inf), lim("upper", np.inf), lim("velocity", np.inf))
    links = {l.get("name") for l in root.findall("link")}
    roots = links - set(joints)
    if len(roots) != 1:
        raise InputError("URDF must have exactly one root link", file=path)
    return roots.pop(), joints


class Arm(PybulletClient):
    """The humanoid's 7-DOF right arm in its own pybullet DIRECT client.

    Parameters
    ----------
    urdf : str or Path
        Robot model; the chain root → ``paddle_link`` must hold exactly 7 revolute joints.
    base_position : array_like, shape (3,)
        URDF root in the table frame (m).
    base_orientation : array_like, shape (4,)
        ``[w, x, y, z]`` base → table.
    paddle_link : str
        The link whose frame is the paddle frame.

    Attributes
    ----------
    client, body : int
        pybullet client and body ids.
    joint_names : list of str
        The 7 arm joints, root to tip (q order).
    lower, upper, velocity_limits : ndarray, shape (7,)
        Joint position limits (rad) and velocity limits (rad/s) from the URDF.
    """

    n_joints = 7

    def __init__(self, urdf=DEFAULT_URDF, base_position=DEFAULT_BASE_POSITION,
                 base_orientation=DEFAULT_BASE_ORIENTATION, paddle_link: str = PADDLE_LINK):
        import pybullet as pb           # here, not at module level: pybullet prints a banner on import

        self._pb = pb
        self.urdf = Path(urdf).resolve()
        if not self.urdf.is_file():
            raise InputError("URDF not found", file=self.urdf)
        self.base_position = np.asarray(base_position, dtype=float).reshape(3)
        self.base_orientation = quat.normalize(np.asarray(base_orientation, dtype=float).reshape(4))
        self.paddle_link = paddle_link
        root, joints = _parse_urdf(self.urdf)
        chain, link = [], paddle_link
        while link != root:
            if link not in joints:
                raise InputError(f"link '{link}' is not connected to the root", file=self.urdf, field=paddle_link)
            chain.append(joints[link])
            link = joints[link].parent
        chain.reverse()
        revolute = [j for j in chain if j.kind in ("revolute", "continuous")]
        if len(revolute) != self.n_joints or any(j.kind not in ("revolute", "continuous", "fixed") for j in chain):
            raise InputError(f"chain to '{paddle_link}' must have {self.n_joints} revolute joints",
                             file=self.urdf)
        self.joint_names = [j.name for j in revolute]
        self.lower = np.array([j.lower for j in revolute])
        self.upper = np.array([j.upper for j in revolute])
        self.velocity_limits = np.array([j.velocity for j in revolute])
        self._build_chain(chain)

        self.client = pb.connect(pb.DIRECT)
        xyzw = self.base_orientation[[1, 2, 3, 0]]
        self.body = pb.loadURDF(str(self.urdf), self.base_position.tolist(), xyzw.tolist(),
                                useFixedBase=True, physicsClientId=self.client)
        self._link_index = {pb.getBodyInfo(self.body, physicsClientId=self.client)[0].decode(): -1}
        name_to_joint = {}
        for i in range(pb.getNumJoints(self.body, physicsClientId=self.client)):
            info = pb.getJointInfo(self.body, i, physicsClientId=self.client)
            name_to_joint[info[1].decode()] = i
            self._link_index[info[12].decode()] = i
        self.joint_indices = [name_to_joint[n] for n in self.joint_names]
        self.paddle_index = self._link_index[paddle_link]
        # arm joints that move each link: link index -> number of leading arm joints
        self._moved_by = {}
        for name in self._link_index:
            k, link = 0, name
            while link in joints:
                if joints[link].kind in ("revolute", "continuous"):
                    k = max(k, self.joint_names.index(joints[link].name) + 1) if joints[link].name in self.joint_names else k
                link = joints[link].parent
            self._moved_by[self._link_index[name]] = k
        self.body_link_indices = [self._link_index[n] for n in BODY_LINKS if n in self._link_index]
        self.arm_link_indices = [self._link_index[n] for n in ARM_COLLISION_LINKS if n in self._link_index]
        self._body_boxes = None
        self._pb_q = None
        self._build_shapes(root, joints)

    @property
    def pybullet(self):
        """The pybullet module this arm's client belongs to (imported on first use: it prints a
        banner on import)."""
        return self._pb

    # ------------------------------------------------------------------ model
    def _build_chain(self, chain):
        """Pre-multiply the fixed transforms so FK is 7 joint rotations plus constants."""
        Rb = quat.to_matrix(self.base_orientation)
        R, p = Rb, self.base_position.copy()
        pre = []  # (R_before, p_before) constants between revolute joints, in the previous joint frame
        acc_R, acc_p = R, p
        for j in chain:
            acc_p = acc_p + acc_R @ j.xyz
            acc_R = acc_R @ j.R
            if j.kind != "fixed":
                pre.append((acc_R, acc_p, j.axis))
                acc_R, acc_p = np.eye(3), np.zeros(3)
        self._pre = [(r.copy(), t.copy()) for r, t, _ in pre]
        self._axes = np.ascontiguousarray([a for _, _, a in pre], dtype=float)
        self._tip = (acc_R.copy(), acc_p.copy())
        K = np.array([quat.skew(a) for a in self._axes])
        K2 = np.einsum("nij,njk->nik", K, K)
        # frame of joint i (before its rotation) = frame after joint i-1 · (Rc_i, pc_i); the first
        # constant (base pose + origin of joint 1) starts the product.
        Rc = np.array([r for r, _ in self._pre])
        pc = np.array([t for _, t in self._pre])
        # homogeneous form: M_i = [[Rc_i Rot(a_i, q_i), pc_i], [0, 1]] = H0_i + sin q_i H1_i + (1 − cos q_i) H2_i
        H = np.zeros((3, 7, 4, 4))
        H[0, :, :3, :3] = Rc
        H[0, :, :3, 3] = pc
        H[0, :, 3, 3] = 1.0
        H[1, :, :3, :3] = np.einsum("nij,njk->nik", Rc, K)
        H[2, :, :3, :3] = np.einsum("nij,njk->nik", Rc, K2)
        self._H = H
        tip = np.eye(4)
        tip[:3, :3], tip[:3, 3] = self._tip
        self._tip_h = tip

    def _build_shapes(self, root: str, joints: dict) -> None:
        """Collision shapes of :data:`ARM_COLLISION_LINKS` (in the frames of :meth:`link_transforms`) and
        of :data:`BODY_LINKS` (table frame), for :meth:`body_witnesses`."""
        base = np.eye(4)
        base[:3, :3], base[:3, 3] = quat.to_matrix(self.base_orientation), self.base_position

        def frame_of(name):      # (frame index, link frame in it): fixed joints up to a moving one
            T = np.eye(4)
            while name != root and joints[name].kind == "fixed":
                J = np.eye(4)
                J[:3, :3], J[:3, 3] = joints[name].R, joints[name].xyz
                T, name = J @ T, joints[name].parent
            if name == root:
                return -1, base @ T
            return self.joint_names.index(joints[name].name), T

        def shapes(names):
            return CollisionShapes.from_urdf(self.urdf, {self._link_index[n]: (n, *frame_of(n)) for n in names
                                                         if n in self._link_index})
        L = len(self.arm_link_indices)
        self._distance_out = (np.empty(L, dtype=np.int64), np.empty((L, 3)), np.empty((L, 3)), np.empty((L, 3)),
                              np.empty(L), np.empty((L, 3)))
        self._distance_work = (np.empty((7, 4, 4)), np.empty((7, 3)), np.empty((7, 3)), np.empty(3), np.empty((3, 3)),
                               np.empty((6, 7)))
        try:
            a, b = shapes(ARM_COLLISION_LINKS), shapes(BODY_LINKS)
        except ValueError:      # a geometry the compiled distances do not model (e.g. a mesh): pybullet's
            self.shape_arrays = None
            return
        assert (b.frame == -1).all(), "the body links must not move with the arm"
        self.shape_arrays = (a.link, a.frame, a.start, a.vertices, a.radius, a.center, a.bound,
                             np.asarray(self.arm_link_indices, dtype=np.int64), b.start, b.vertices, b.radius, b.center,
                             b.bound, np.empty((len(a.vertices) + len(a.link) + len(a.axes), 3)), *gjk_scratch(),
                             a.axis_start, a.faces, a.axes, b.axis_start, b.faces, b.axes)
        """The arguments of :func:`~playback.robot._distance.body_witnesses` after ``M``: 13 shape arrays
        before ``max_distance``, 3 scratch arrays and 6 axis arrays after the outputs (None when the URDF
        has a collision geometry the compiled distances do not model: pybullet answers every query)."""

    def body_witnesses(self, M, max_distance: float, out) -> int:
        """:meth:`body_contacts` from the arm's own collision geometry (compiled,
        :func:`~playback.robot._distance.body_witnesses`), at the link frames ``M`` (7, 4, 4).

        ``out`` = (k, local, N, body, d, P) arrays of at least 4 rows, filled in for the C links found:
        moved-by counts, arm point in its link frame, unit normal body → arm, body point, distance (m),
        arm point (table frame).  Returns C, or −1 when a pair's penetration has no unique answer
        (:func:`~playback.robot._distance.core_penetration`) or the shapes are not modelled
        (``shape_arrays`` None): ask pybullet.
        """
        s = self.shape_arrays
        if s is None:
            return -1
        return body_witnesses(M, *s[:13], max_distance, *out, *s[13:])

    def link_transforms(self, q) -> np.ndarray:
        """World frames of the links after each joint, shape (7, 4, 4) homogeneous (table frame).

        Entry i is the child link frame of joint i (its origin is joint i's origin), from one pass
        of the compiled chain (:func:`~playback.robot._kernels.chain_kinematics`).
        """
        return self._chain(q)[0]

    def _chain(self, q, out=None):
        """``(M, origins, axes, p, R, J)`` of :func:`~playback.robot._kernels.chain_kinematics`,
        in new arrays or in the arrays ``out``."""
        if out is None:
            n = self.n_joints
            out = (np.empty((n, 4, 4)), np.empty((n, 3)), np.empty((n, 3)), np.empty(3), np.empty((3, 3)),
                   np.empty((6, n)))
        chain_kinematics(np.asarray(q, dtype=float), self._H, self._axes, self._tip_h, *out)
        return out

    def frames(self, q) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Joint origins, joint axes and the paddle pose (world frame).

        Parameters
        ----------
        q : array_like, shape (7,)
            Joint angles (rad).

        Returns
        -------
        origins : ndarray, shape (7, 3)
            Joint origins (m).
        axes : ndarray, shape (7, 3)
            Unit joint axes (positive rotation direction).
        p : ndarray, shape (3,)
            Paddle-frame origin (m).
        R : ndarray, shape (3, 3)
            Paddle → world rotation.
        """
        _, origins, axes, p, R, _ = self._chain(q)
        return origins, axes, p, R

    def fk(self, q) -> tuple[np.ndarray, np.ndarray]:
        """Paddle pose: position (3,) in m and quaternion (4,) ``[w,x,y,z]`` paddle → table."""
        _, _, p, R = self.frames(q)
        return p, quat.from_matrix(R)

    def fk_matrix(self, q) -> tuple[np.ndarray, np.ndarray]:
        """Paddle pose: position (3,) and rotation matrix (3, 3), paddle → table."""
        _, _, p, R = self.frames(q)
        return p, R

    def jacobian(self, q) -> np.ndarray:
        """Geometric Jacobian of the paddle frame, shape (6, 7): rows ``[v; ω]`` in the table frame.

        ``[v; ω] = J q̇`` with v the velocity of the paddle origin (m/s) and ω the angular velocity
        (rad/s), both in the table frame.
        """
        return self._chain(q)[5]

    def kinematics(self, q, reuse: bool = False):
        """Everything one control step needs: ``(p (3,), R (3,3), J (6,7), origins (7,3), axes (7,3))``,
        from one pass of the chain (frames and Jacobian together).

        The link frames (:meth:`link_transforms`) of this ``q`` are kept in ``last_transforms_``.
        ``reuse``: write into this arm's work arrays instead of new ones (no allocation; the arrays
        are overwritten by the next ``reuse`` call — for the control loop).
        """
        if reuse and getattr(self, "_work", None) is None:
            self._work = self._chain(q)
        M, origins, axes, p, R, J = self._chain(q, self._work if reuse else None)
        self.last_transforms_ = M
        return p, R, J, origins, axes

    def moved_by(self, link_index: int) -> int:
        """Number of leading arm joints that move a link (0 for the body); the link is rigidly
        attached to the frame after joint ``moved_by − 1`` (:meth:`link_transforms`)."""
        return self._moved_by[link_index]

    def point_jacobian(self, origins, axes, link_index: int, point) -> np.ndarray:
        """Positional Jacobian (3, 7) of a world point fixed to a link (columns of later joints zero)."""
        J = np.zeros((3, 7))
        k = self._moved_by[link_index]
        if k:
            J[:, :k] = cross(axes[:k], np.asarray(point) - origins[:k]).T
        return J

    def distance_gradient(self, origins, axes, link_index: int, point, normal) -> np.ndarray:
        """∂d/∂q = n̂ᵀ J_p (7,) of a distance measured along ``normal`` at a point fixed to a link.

        Uses n̂ · (a_j × (p − o_j)) = −a_j · (n̂ × (p − o_j)) for the joints that move the link.
        """
        g = np.zeros(7)
        k = self._moved_by[link_index]
        if k:
            nx, ny, nz = normal
            S = np.array([[0.0, -nz, ny], [nz, 0.0, -nx], [-ny, nx, 0.0]])
            d = point - origins[:k]
            g[:k] = -np.einsum("ij,ij->i", axes[:k], d @ S.T)
        return g

    # --------------------------------------------------------------- pybullet
    def set_joints(self, q) -> None:
        """Place the pybullet model at joint angles ``q`` (7,) (kinematic reset, zero velocity)."""
        q = np.asarray(q, dtype=float)
        self._pb.resetJointStatesMultiDof(self.body, self.joint_indices, [[float(a)] for a in q],
                                          targetVelocities=[[0.0]] * 7, physicsClientId=self.client)
        self._pb_q = q.copy()

    def joint_states(self) -> tuple[np.ndarray, np.ndarray]:
        """pybullet joint positions (7,) rad and velocities (7,) rad/s."""
        states = self._pb.getJointStates(self.body, self.joint_indices, physicsClientId=self.client)
        return np.array([s[0] for s in states]), np.array([s[1] for s in states])

    def paddle_state(self) -> tuple[np.ndarray, np.ndarray]:
        """pybullet's paddle link frame (URDF frame, not the COM frame): position (3,), ``[w,x,y,z]``.

        Values come back float32-rounded (~1e-7 relative).
        """
        s = self._pb.getLinkState(self.body, self.paddle_index, computeForwardKinematics=True,
                                  physicsClientId=self.client)
        pos, xyzw = np.array(s[4]), np.array(s[5])
        return pos, quat.normalize(xyzw[[3, 0, 1, 2]])

    def fk_pybullet(self, q) -> tuple[np.ndarray, np.ndarray]:
        """Paddle pose from pybullet (sets the joints first): position (3,), quaternion (4,)."""
        self.set_joints(q)
        return self.paddle_state()

    def jacobian_pybullet(self, q) -> np.ndarray:
        """pybullet ``calculateJacobian`` of the paddle-frame origin, shape (6, 7), table frame.

        pybullet returns the rows in the base frame; they are rotated into the table frame here.
        pybullet wants the point in the link's centre-of-mass frame (position of the point relative
        to the COM, axes of the inertial frame); the paddle link's inertial frame is its link frame,
        but the offset is computed anyway so the method is right for any link.
        """
        pb = self._pb
        self.set_joints(q)
        s = pb.getLinkState(self.body, self.paddle_index, computeForwardKinematics=True,
                            physicsClientId=self.client)
        com_p, com_xyzw = np.array(s[0]), np.array(s[1])
        frame_p = np.array(s[4])
        Rcom = quat.to_matrix(com_xyzw[[3, 0, 1, 2]])
        local = Rcom.T @ (frame_p - com_p)
        n = pb.getNumJoints(self.body, physicsClientId=self.client)
        movable = [i for i in range(n) if pb.getJointInfo(self.body, i, physicsClientId=self.client)[2] != pb.JOINT_FIXED]
        full = {i: 0.0 for i in movable}
        for i, a in zip(self.joint_indices, q):
            full[i] = float(a)
        qs = [full[i] for i in movable]
        Jt, Jr = pb.calculateJacobian(self.body, self.paddle_index, local.tolist(), qs, [0.0] * len(qs),
                                      [0.0] * len(qs), physicsClientId=self.client)
        cols = [movable.index(i) for i in self.joint_indices]
        # trap: for a fixed base pybullet returns the Jacobian in the *base* frame, not the world
        _, base_xyzw = pb.getBasePositionAndOrientation(self.body, physicsClientId=self.client)
        Rb = quat.to_matrix(np.array(base_xyzw)[[3, 0, 1, 2]])
        return np.vstack([Rb @ np.array(Jt)[:, cols], Rb @ np.array(Jr)[:, cols]])

    def body_contacts(self, q=None, max_distance: float = 0.3):
        """Closest points between arm links and the robot's body (pybullet ``getClosestPoints``).

        Parameters
        ----------
        q : array_like, shape (7,), optional
            Set the joints first (kinematic reset); None uses the current pybullet state.
        max_distance : float
            Pairs farther apart than this (m) are not reported.

        Returns
        -------
        list of (distance, arm_link_index, point_on_arm (3,), normal (3,))
            ``normal`` is the unit vector from the body towards the arm (table frame), so
            ``∂distance/∂q = normalᵀ J_p(point_on_arm)``. Negative distance = penetration.
        """
        if q is not None:
            self.set_joints(q)
        pb = self._pb
        c = self.client
        if self._body_boxes is None:   # the body is the fixed base: its boxes never move
            self._body_boxes = [(b, tuple(pb.getAABB(self.body, b, physicsClientId=c)))
                                for b in self.body_link_indices]
        d2 = max_distance * max_distance
        out = []
        for a in self.arm_link_indices:
            (ax0, ay0, az0), (ax1, ay1, az1) = pb.getAABB(self.body, a, physicsClientId=c)
            best = None
            for b, ((bx0, by0, bz0), (bx1, by1, bz1)) in self._body_boxes:
                # axis-aligned boxes contain the shapes: their gap is a lower bound of the distance
                gx = max(bx0 - ax1, ax0 - bx1, 0.0)
                gy = max(by0 - ay1, ay0 - by1, 0.0)
                gz = max(bz0 - az1, az0 - bz1, 0.0)
                if gx * gx + gy * gy + gz * gz >= d2:
                    continue
                for r in pb.getClosestPoints(self.body, self.body, max_distance, linkIndexA=a, linkIndexB=b,
                                             physicsClientId=c):
                    if best is None or r[8] < best[0]:
                        best = (r[8], r[5], r[7])
            if best is not None:
                out.append((best[0], a, np.array(best[1]), np.array(best[2])))
        return out

    def body_distance(self, q=None, max_distance: float = 1.0, distances: str = "compiled") -> float:
        """Minimum arm–body distance (m); ``max_distance`` when nothing is nearer.

        ``q`` (7,) joint angles (rad), or None for pybullet's current joint state.  ``distances``:
        "compiled" from the arm's collision shapes (:meth:`body_witnesses`; pybullet's distances to
        within 50 µm, pybullet itself where a penetration has no unique answer), "pybullet" from
        :meth:`body_contacts` (which also places the pybullet model at ``q``).
        """
        if distances == "compiled":
            q = self.joint_states()[0] if q is None else np.asarray(q, dtype=float)
            out = self._distance_out
            C = self.body_witnesses(self._chain(q, self._distance_work)[0], max_distance, out)
            if C >= 0:
                return float(out[4][:C].min()) if C else float(max_distance)
        elif distances != "pybullet":
            raise ValueError(f"distances must be 'compiled' or 'pybullet', got {distances!r}")
        contacts = self.body_contacts(q, max_distance)
        return min((c[0] for c in contacts), default=float(max_distance))

    def body_distances(self, Q, max_distance: float = 1.0) -> np.ndarray:
        """:meth:`body_distance` of each posture ``Q`` (N, 7) (rad), shape (N,) m, in one compiled call
        (:func:`~playback.robot._batch.body_distances`; the same numbers). Rows whose penetration has
        no unique answer are asked of pybullet (:meth:`body_contacts`, which places the model there)."""
        Q = np.ascontiguousarray(Q, dtype=float).reshape(-1, self.n_joints)
        out = np.empty(len(Q))
        s = self.shape_arrays
        if s is None:
            out[:] = np.nan
        else:
            body_distances(Q, self._H, self._axes, self._tip_h, *s[:13], float(max_distance), *self._distance_out,
                           *s[13:], *self._distance_work, out)
        for i in np.flatnonzero(np.isnan(out)):
            out[i] = self.body_distance(Q[i], max_distance, distances="pybullet")
        return out

    # --------------------------------------------------------------- helpers
    def limit_margin(self, q) -> np.ndarray:
        """Distance to the nearer joint limit (rad), shape like ``q`` (negative = violation)."""
        q = np.asarray(q, dtype=float)
        return np.minimum(q - self.lower, self.upper - q)

    def _geometry(self) -> tuple:
        """``(shoulder, wrist_offset, reach)`` of the chain (made once: the chain is fixed at
        construction, and every workspace clip reads them)."""
        got = getattr(self, "_geometry_", None)
        if got is None:
            origins, _, p, R = self.frames(np.zeros(7))
            l1 = np.linalg.norm(origins[3] - origins[0])
            l2 = np.linalg.norm(origins[6] - origins[3])
            e = max(abs(self.lower[3]), abs(self.upper[3]))
            reach = (float(math.sqrt(l1 * l1 + l2 * l2 + 2 * l1 * l2 * math.cos(e))), float(l1 + l2))
            got = self._geometry_ = (origins[0].copy(), R.T @ (origins[-1] - p), reach)
        return got

    @property
    def shoulder(self) -> np.ndarray:
        """Shoulder centre (first joint origin) in the table frame (m), shape (3,)."""
        return self._geometry()[0].copy()

    @property
    def wrist_offset(self) -> np.ndarray:
        """Wrist centre relative to the paddle origin, in the paddle frame (m), shape (3,)."""
        return self._geometry()[1].copy()

    @property
    def reach(self) -> tuple[float, float]:
        """Shoulder → wrist distance range (m): (elbow at its upper limit, arm straight)."""
        return self._geometry()[2]

    def clone(self) -> "Arm":
        """A new Arm (own pybullet client) with the same model and calibration."""
        return Arm(self.urdf, self.base_position, self.base_orientation, self.paddle_link)

    def info(self) -> dict:
        """The model and calibration as plain JSON-ready values."""
        return {"urdf": str(self.urdf), "base_position": self.base_position.tolist(),
                "base_orientation": self.base_orientation.tolist(), "paddle_link": self.paddle_link,
                "joints": list(self.joint_names)}

