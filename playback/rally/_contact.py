"""Ball–paddle contact in pybullet (:class:`ContactSimulator`) and the impact model fitted to it
(:func:`calibrate_paddle`).

Table frame as in :mod:`playback.ball`; the blade is the URDF paddle's collision cylinder, its pose
paddle → table with z the face normal.
"""
from __future__ import annotations

import numpy as np

from mocap.base import rotations as quat

from ..ball import DEFAULT_BALL, BallParams, PaddleModel, acceleration_one, hermite
from ..robot import PybulletClient

PADDLE_RADIUS = 0.076
"""Blade radius (m), as the URDF's paddle collision cylinder."""
PADDLE_THICKNESS = 0.012
"""Blade thickness (m), as the URDF's paddle collision cylinder."""


class ContactSimulator(PybulletClient):
    """Ball-paddle contact in pybullet (own DIRECT client).

    Parameters
    ----------
    physics_hz : float
        Physics rate (Hz), >= 1000.
    ball_restitution, paddle_restitution : float
        pybullet restitution of the ball and of the blade (bullet combines them as a product).
    paddle_friction : float
        Lateral friction of the blade (bullet combines ball and blade friction as a product;
        the ball's is 1).
    params : BallParams
        The ball (mass, radius, thin-shell inertia) and the air model applied as external forces.
    """

    def __init__(self, physics_hz: float = 2000.0, ball_restitution: float = 0.92, paddle_restitution: float = 0.92,
                 paddle_friction: float = 0.30, params: BallParams = DEFAULT_BALL):
        import pybullet as pb           # here, not at module level: pybullet prints a banner on import

        if physics_hz < 1000:
            raise ValueError("contact physics must run at >= 1 kHz")
        self._pb = pb
        self.physics_hz = physics_hz
        self.params = params
        self.client = c = pb.connect(pb.DIRECT)
        pb.setGravity(0, 0, 0, physicsClientId=c)               # gravity and air are ours
        pb.setTimeStep(1.0 / physics_hz, physicsClientId=c)
        # faithful restitution (no threshold, no warm start, split impulse; bullet3 issue #3094)
        # and no position-error feedback (ERP 0): otherwise the penetration at the step the contact
        # starts feeds back into the rebound and the effective restitution varies by +-3 % with the
        # phase of the contact within the step
        pb.setPhysicsEngineParameter(restitutionVelocityThreshold=0, warmStartingFactor=0, useSplitImpulse=1,
                                     contactSlop=0, erp=0.0, contactERP=0.0, frictionERP=0.0, physicsClientId=c)
        m, r = params.mass, params.radius
        inertia = params.inertia_factor * m * r * r
        shape = pb.createCollisionShape(pb.GEOM_SPHERE, radius=r, physicsClientId=c)
        self.ball = pb.createMultiBody(m, shape, -1, basePosition=(0, 0, 1), physicsClientId=c)
        pb.changeDynamics(self.ball, -1, linearDamping=0.0, angularDamping=0.0, restitution=ball_restitution,
                          lateralFriction=1.0, rollingFriction=0.0, spinningFriction=0.0,
                          localInertiaDiagonal=[inertia] * 3, ccdSweptSphereRadius=0.9 * r,
                          contactProcessingThreshold=0.0, physicsClientId=c)
        blade = pb.createCollisionShape(pb.GEOM_CYLINDER, radius=PADDLE_RADIUS, height=PADDLE_THICKNESS,
                                        physicsClientId=c)
        self.paddle = pb.createMultiBody(10.0, blade, -1, basePosition=(0, 0, -1), physicsClientId=c)
        pb.changeDynamics(self.paddle, -1, linearDamping=0.0, angularDamping=0.0, restitution=paddle_restitution,
                          lateralFriction=paddle_friction, rollingFriction=0.0, spinningFriction=0.0,
                          contactProcessingThreshold=0.0, physicsClientId=c)

    def run(self, paddle_t, paddle_p, paddle_q, paddle_v, paddle_w, p0, v0, w0, t0: float, t1: float):
        """Simulate ball and paddle from ``t0`` to ``t1``.

        Parameters
        ----------
        paddle_t : ndarray, shape (M,)
            Times (s) of the paddle samples (must cover [t0, t1]).
        paddle_p, paddle_q, paddle_v, paddle_w : ndarray, shapes (M, 3), (M, 4), (M, 3), (M, 3)
            Actual paddle (blade centre) pose ``[w,x,y,z]`` paddle → table, velocity and angular
            velocity, table frame.
        p0, v0, w0 : ndarray, shape (3,)
            Ball state at ``t0`` (table frame).

        Returns
        -------
        dict
            ``contact`` (bool), ``t_contact`` (s, NaN if none), ``p``, ``v``, ``w`` (ball state at
            ``t1``), ``p_contact`` (ball centre at the first contact).
        """
        pb, c = self._pb, self.client
        h = 1.0 / self.physics_hz
        steps = int(np.ceil((t1 - t0) / h))
        ts = t0 + h * np.arange(steps + 1)
        k = np.clip(np.searchsorted(paddle_t, ts, side="right") - 1, 0, len(paddle_t) - 2)
        dt = paddle_t[k + 1] - paddle_t[k]
        s = ((ts - paddle_t[k]) / dt)[:, None]
        pad_p, pad_v = hermite(paddle_p[k], paddle_v[k], paddle_p[k + 1], paddle_v[k + 1], dt[:, None], s)
        step_rotation = quat.log(quat.multiply(paddle_q[k + 1], quat.conjugate(paddle_q[k])))
        pad_q = quat.normalize(quat.multiply(quat.exp(s * step_rotation), paddle_q[k]))
        pad_w = paddle_w[k] + s * (paddle_w[k + 1] - paddle_w[k])
        pb.resetBasePositionAndOrientation(self.ball, list(p0), (0, 0, 0, 1), physicsClientId=c)
        pb.resetBaseVelocity(self.ball, list(v0), list(w0), physicsClientId=c)
        m = self.params.mass
        contact, t_contact, p_contact, i_contact = False, np.nan, np.full(3, np.nan), -10
        v_before = w_before = v_after = w_after = pad_contact = None
        # the paddle's states as lists once (pybullet takes sequences of floats)
        pad_pl, pad_ql, pad_vl, pad_wl = (a[:steps].tolist() for a in (pad_p, pad_q[:, [1, 2, 3, 0]], pad_v, pad_w))
        for i in range(steps):
            pb.resetBasePositionAndOrientation(self.paddle, pad_pl[i], pad_ql[i], physicsClientId=c)
            pb.resetBaseVelocity(self.paddle, pad_vl[i], pad_wl[i], physicsClientId=c)
            pos, _ = pb.getBasePositionAndOrientation(self.ball, physicsClientId=c)
            v, w = pb.getBaseVelocity(self.ball, physicsClientId=c)
            force = [m * a for a in acceleration_one(v, w, self.params)]
            pb.applyExternalForce(self.ball, -1, force, pos, pb.WORLD_FRAME, physicsClientId=c)
            pb.stepSimulation(physicsClientId=c)
            if not contact and pb.getContactPoints(self.ball, self.paddle, physicsClientId=c):
                contact, t_contact, i_contact = True, ts[i + 1], i
                p_contact = np.array(pb.getBasePositionAndOrientation(self.ball, physicsClientId=c)[0])
                v_before, w_before = np.array(v), np.array(w)
                pad_contact = (pad_v[i].copy(), pad_w[i].copy(), pad_q[i].copy(), pad_p[i].copy())
            if contact and i == i_contact + 4:
                v_after = np.array(pb.getBaseVelocity(self.ball, physicsClientId=c)[0])
                w_after = np.array(pb.getBaseVelocity(self.ball, physicsClientId=c)[1])
        pos, _ = pb.getBasePositionAndOrientation(self.ball, physicsClientId=c)
        v, w = pb.getBaseVelocity(self.ball, physicsClientId=c)
        return {"contact": contact, "t_contact": t_contact, "p_contact": p_contact, "v_before": v_before,
                "w_before": w_before, "v_after": v_after, "w_after": w_after, "paddle": pad_contact,
                "p": np.array(pos), "v": np.array(v), "w": np.array(w), "t": ts[-1]}


def calibrate_paddle(sim: ContactSimulator, n: int = 40, seed: int = 0) -> PaddleModel:
    """Fit the :class:`~playback.ball.PaddleModel` to pybullet impacts (map 2 of Matsushima,
    Hashimoto, Takeuchi & Miyazaki, *A Learning Approach to Robotic Table Tennis*: the ball
    velocity change at the paddle).

    Random incoming velocities, spins, blade normals and blade velocities around those of the rally
    are simulated on a blade moving at constant velocity; the model's restitution and friction are
    fitted to pybullet's outgoing velocities.
    """
    rng = np.random.default_rng(seed)
    ball = sim.params
    vin, win, nrm, vpad, vout = [], [], [], [], []
    for _ in range(n):
        normal = np.array([1.0, rng.normal(0, 0.2), rng.normal(0.2, 0.2)])
        normal /= np.linalg.norm(normal)
        q = quat.from_matrix(frame_with_z(normal))
        v_in = np.array([rng.uniform(-3.0, -1.5), rng.normal(0, 0.4), rng.normal(0.3, 0.6)])
        w_in = rng.normal(0, 60, 3)
        v_p = normal * rng.uniform(0.5, 2.0) + rng.normal(0, 0.5, 3)
        t = np.array([0.0, 0.1])
        gap = ball.radius + PADDLE_THICKNESS / 2 + 0.01
        rel = v_in - v_p
        closing = -np.dot(rel, normal)
        if closing < 0.3:
            continue
        p_ball = normal * gap + rel * (-0.01 / closing) * 1.0
        p_pad = np.stack([np.zeros(3), v_p * 0.1])
        res = sim.run(t, p_pad, np.stack([q, q]), np.stack([v_p, v_p]), np.zeros((2, 3)),
                      p_ball, v_in, w_in, 0.0, 0.03)
        if not res["contact"]:
            continue
        # the ball state just before and 2 ms after the contact (air and gravity act over 2 ms only)
        vin.append(res["v_before"]), win.append(res["w_before"]), nrm.append(normal), vpad.append(v_p)
        vout.append(res["v_after"])
    return PaddleModel(params=ball).fit(np.array(vin), np.array(win), np.array(nrm), np.array(vpad), np.array(vout))


def frame_with_z(z: np.ndarray, x_hint=(0.0, 0.0, 1.0)) -> np.ndarray:
    """A rotation matrix (paddle → table) whose third column is ``z``."""
    z = z / np.linalg.norm(z)
    x = np.cross(np.asarray(x_hint, float), z)
    if np.linalg.norm(x) < 1e-6:
        x = np.cross([0.0, 1.0, 0.0], z)
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(z, x), z])
