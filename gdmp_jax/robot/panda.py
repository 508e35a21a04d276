"""The Franka Emika Panda: model file, kinematics in pure JAX, IK, and the MJX tracking robot.

Kinematics: modified DH (Craig), ``T_i = Dx(a_i) Rx(alpha_i) Dz(d_i) Rz(q_i)``, then the flange
(``d = 0.107``) and the hand's tool centre point (0.1034 m along z, rotated -pi/4 about z);
the parameters of facts.md §3. ``panda.xml`` is written from the same numbers, and the tests
check these functions against MuJoCo's own kinematics of that file.

:class:`MJXPanda` holds what both co-manipulation robots (:class:`~gdmp_jax.robot.Robot`) in MJX
share: each step a damped least-squares differential IK turns the GDMP output ``y`` into joint
targets, and the human force is applied at the TCP through ``xfrc_applied`` (force at the hand
body plus the moment of the TCP offset). :class:`PandaRobot` (``"panda-position"``) sends the
targets to the position actuators (kp, kv of facts.md §3): the low-bandwidth case;
:class:`gdmp_jax.robot.panda_torque.PandaTorqueRobot` (``"panda"``) tracks them with a joint
impedance on torque motors, as the real arm.
"""

from __future__ import annotations

import functools
import os

import jax
import jax.numpy as jnp
import numpy as np

from gdmp_jax import programs
from gdmp_jax._options import Option
from gdmp_jax._validation import is_concrete

__all__ = [
    "MODEL_PATH",
    "HOME",
    "Q_MIN",
    "Q_MAX",
    "QDOT_MAX",
    "QDDOT_MAX",
    "tcp_pose",
    "tcp_jacobian",
    "inverse_kinematics",
    "fit_joint_path",
    "MJXPanda",
    "PandaRobot",
    "OPTIONS",
    "for_path",
]

MODEL_PATH = os.path.join(os.path.dirname(os.path.abspath(__file__)), "panda.xml")
HOME = np.array([0.0, -np.pi / 4, 0.0, -3 * np.pi / 4, 0.0, np.pi / 2, np.pi / 4])
Q_MIN = np.array([-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973])
Q_MAX = np.array([2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973])
QDOT_MAX = np.array([2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61])
QDDOT_MAX = np.array([15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0])
_A = np.array([0.0, 0.0, 0.0, 0.0825, -0.0825, 0.0, 0.088])
_D = np.array([0.333, 0.0, 0.316, 0.0, 0.384, 0.0, 0.0])
_ALPHA = np.array([0.0, -np.pi / 2, np.pi / 2, np.pi / 2, -np.pi / 2, np.pi / 2, np.pi / 2])
_FLANGE, _TCP = 0.107, 0.1034
#: The fixed tool orientation of the authors' IK targets (hand pointing down).
DOWN = np.diag([1.0, -1.0, -1.0])


def tcp_pose(q):
    """TCP position ``(3,)`` and rotation ``(3, 3)`` for joint angles ``q (7,)`` (vmap for batches)."""
    dtype = q.dtype
    rot = jnp.eye(3, dtype=dtype)
    pos = jnp.zeros(3, dtype=dtype)
    for i in range(7):
        ca, sa = np.cos(_ALPHA[i]), np.sin(_ALPHA[i])
        cq, sq = jnp.cos(q[i]), jnp.sin(q[i])
        # Dx(a) Rx(alpha) Dz(d) Rz(q): origin a x + d Rx(alpha) z; rotation Rx(alpha) Rz(q).
        pos = pos + rot @ jnp.array([_A[i], -sa * _D[i], ca * _D[i]], dtype=dtype)
        rx = jnp.array([[1, 0, 0], [0, ca, -sa], [0, sa, ca]], dtype=dtype)
        rz = jnp.stack([jnp.stack([cq, -sq, 0 * cq]), jnp.stack([sq, cq, 0 * cq]), jnp.array([0, 0, 1], dtype=dtype)])
        rot = rot @ rx @ rz
    c, s = np.cos(-np.pi / 4), np.sin(-np.pi / 4)
    pos = pos + rot[:, 2] * (_FLANGE + _TCP)
    rot = rot @ jnp.array([[c, -s, 0], [s, c, 0], [0, 0, 1]], dtype=dtype)
    return pos, rot


def tcp_jacobian(q):
    """Position Jacobian ``d p_tcp / d q``, shape ``(3, 7)``."""
    return jax.jacfwd(lambda x: tcp_pose(x)[0])(q)


def _orientation_error(rot, target):
    """Rotation-vector-like error ``1/2 sum_i r_i x t_i`` (zero when ``rot == target``), shape (3,)."""
    return 0.5 * jnp.sum(jnp.cross(rot.T, target.T), axis=0)


def _ik_step(q, position, rotation, damping, weight):
    """One damped Gauss-Newton step on the pose residual; joints clipped to their limits."""

    def residual(x):
        pos, rot = tcp_pose(x)
        return jnp.concatenate([pos - position, weight * _orientation_error(rot, rotation)])

    err = residual(q)
    jac = jax.jacfwd(residual)(q)
    step = jac.T @ jnp.linalg.solve(jac @ jac.T + damping**2 * jnp.eye(6, dtype=q.dtype), err)
    return jnp.clip(q - step, Q_MIN, Q_MAX), jnp.linalg.norm(err)


@functools.partial(programs.jit, static_argnames="iterations")
def _ik_along(positions, rotation, q_start, iterations: int):
    """:func:`inverse_kinematics` before its check, one compiled program (an eager ``lax.scan``
    traced its body anew on every call: 0.6-0.9 s of a second ``gdmp demo``)."""

    def solve(q, target):
        position, orientation = target

        def body(_, state):
            return _ik_step(state[0], position, orientation, 1e-3, 0.3)

        q, _ = jax.lax.fori_loop(0, iterations, body, (q, jnp.asarray(np.inf)))
        _, res = _ik_step(q, position, orientation, 1e-3, 0.3)
        return q, (q, res)

    _, (q, residual) = jax.lax.scan(solve, q_start, (positions, rotation))
    return q, residual


#: The largest IK residual [m] of a target counted as reached (:func:`inverse_kinematics`).
IK_TOL = 1e-6


def inverse_kinematics(positions, q_start=HOME, rotation=DOWN, iterations: int = 100, tol: float = IK_TOL):
    """Damped least-squares IK along a sequence of TCP positions, warm-started sample to sample.

    Parameters
    ----------
    positions : (n, 3) TCP targets [m] (e.g. the scaled spatial samples ``eta y_Delta,k``).
    q_start : (7,) initial guess for the first target (default the home pose of facts.md §2).
    rotation : (3, 3) fixed TCP orientation (default ``diag(1, -1, -1)``, pointing down), or
        (n, 3, 3) one per target (an orientation that varies along the path, ``R*(s)``).
    iterations : Gauss-Newton iterations per target. tol : position/orientation residual [m].

    Returns
    -------
    q : (n, 7) joint angles within the joint limits. residual : (n,) final pose error.

    Raises
    ------
    ValueError
        A target is out of reach: the message gives its index and residual.
    """
    positions = jnp.asarray(positions, dtype=float)
    rotation = jnp.broadcast_to(jnp.asarray(rotation, dtype=float), (positions.shape[0], 3, 3))
    q, residual = _ik_along(positions, rotation, jnp.asarray(q_start, dtype=float), int(iterations))
    if is_concrete(positions):
        _check_reach(positions, residual, tol)
    return q, residual


def _check_reach(positions, residual, tol: float) -> None:
    """``ValueError`` naming the first IK target whose residual exceeds ``tol``."""
    bad = np.flatnonzero(np.asarray(residual) > tol)
    if bad.size:
        k = int(bad[0])
        raise ValueError(
            f"IK target {k} at {np.asarray(positions[k]).round(4).tolist()} is out of reach: residual {float(residual[k]):.3g}"
        )


class MJXPanda:
    """What both MJX Pandas share: the model, the state at rest, the hand's output, the
    differential IK from the command ``y`` to joint targets, and the human force at the TCP.

    Parameters
    ----------
    dt : control step [s] (one :meth:`step`).
    q0 : (7,) initial joints whose TCP is the loop's initial ``y`` (see :func:`inverse_kinematics`).
    gain : differential-IK gain per step (1 = move the target fully onto ``y`` each step).
    orientation : optional ``(positions (n, 3), rotations (n, 3, 3))``, an orientation field
        along the task: the hand then also turns to the rotation of the table point nearest its
        command (the 6-D differential IK; e.g. ``R*(s)`` at the points ``y*(s)`` of a fine grid),
        instead of leaving its orientation to the null-space pull toward the home pose.
    orientation_weight : weight [m/rad] of the orientation error against the position error.
    impl : ``"jax"`` (MJX's JAX implementation: jit, vmap and grad) or ``"warp"`` (MuJoCo Warp
        through MJX, ``pip install warp-lang``: forward only, float32, for sweeps; on the GPU, or
        on the CPU through Warp's CPU backend).
    joint_limits : keep the model's joint limits, i.e. the constraint solver on, as on the real
        arm (for forward sweeps). Off by default: the arm in free space, the only way reverse
        mode through ``mjx.step`` works (:mod:`gdmp_jax.tuning`).

    Attributes
    ----------
    reads : ``()``: the arm reads no ``LoopParams`` (its delay and low-pass are those of the
        command path in front). differentiable : ``impl == "jax"`` and not ``joint_limits``.
    """

    reads: tuple[str, ...] = ()

    def __init__(self, dt: float, q0, gain: float = 1.0, orientation=None, orientation_weight: float = 0.3,
                 impl: str = "jax", joint_limits: bool = False):
        import mujoco
        from mujoco import mjx

        if impl not in ("jax", "warp"):
            raise ValueError(f"impl must be 'jax' or 'warp', got {impl!r}")
        if impl == "warp":
            try:
                import warp  # noqa: F401
            except ImportError as error:
                raise ImportError("impl='warp' needs the warp-lang package: pip install warp-lang") from error
        self._mjx = mjx
        model = self._load_model(dt)
        if not joint_limits:
            model.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONSTRAINT)  # free space
        self.impl, self.joint_limits = impl, joint_limits
        self._mj_model = model  # Warp data is made from the MjModel
        self.model = mjx.put_model(model, impl=impl)
        self.hand = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "hand")
        self.q0 = jnp.asarray(q0)
        self.gain = gain
        self.orientation = None if orientation is None else tuple(jnp.asarray(a) for a in orientation)
        self.orientation_weight = orientation_weight

    def _load_model(self, dt: float):
        """The ``MjModel`` of :data:`MODEL_PATH` stepping once per control step (timestep ``dt``)."""
        import mujoco

        model = mujoco.MjModel.from_xml_path(MODEL_PATH)
        model.opt.timestep = dt
        return model

    @property
    def mj_model(self):
        """The ``mujoco.MjModel`` this arm steps (its actuators, options and timestep)."""
        return self._mj_model

    @property
    def differentiable(self) -> bool:
        return self.impl == "jax" and not self.joint_limits

    def init(self, y0, params):
        data = self._mjx.make_data(self._mj_model if self.impl == "warp" else self.model, impl=self.impl)
        data = data.replace(qpos=self.q0.astype(data.qpos.dtype), ctrl=self._rest_ctrl(data))
        return self._mjx.forward(self.model, data)

    def _rest_ctrl(self, data):
        """The actuators' command at rest in the pose ``q0`` (the position arm's: ``q0``)."""
        return self.q0.astype(data.ctrl.dtype)

    def _tcp(self, data):
        """TCP position and position Jacobian ``(3, 7)`` from the kinematics MJX already computed."""
        pos = data.site_xpos[0]
        jacp, _ = self._mjx.jac(self.model, data, pos, jnp.asarray(self.hand))
        return pos, jacp.T

    def output(self, data, params):
        pos, jac = self._tcp(data)
        return pos, jac @ data.qvel

    def _task_error(self, data, y, pos, jac):
        """The task error and its Jacobian: position only, or position and orientation (6-D)."""
        if self.orientation is None:
            return y - pos, jac
        positions, rotations = (a.astype(pos.dtype) for a in self.orientation)
        wanted = rotations[jnp.argmin(jnp.sum((positions - y) ** 2, axis=-1))]
        rotation = data.site_xmat[0].reshape(3, 3)
        _, jacr = self._mjx.jac(self.model, data, pos, jnp.asarray(self.hand))
        w = self.orientation_weight
        return (jnp.concatenate([y - pos, w * _orientation_error(rotation, wanted)]),
                jnp.concatenate([jac, w * jacr.T]))

    def _joint_target(self, data, y):
        """The differential-IK joint target ``(7,)`` for the command ``y``: one damped
        least-squares step from the current joints, plus a null-space pull toward :data:`HOME`."""
        q = data.qpos
        pos, jac = self._tcp(data)
        error, jac = self._task_error(data, y, pos, jac)
        eye = jnp.eye(jac.shape[0], dtype=q.dtype)
        dls = jac.T @ jnp.linalg.solve(jac @ jac.T + 1e-4 * eye, eye)
        null = jnp.eye(7, dtype=q.dtype) - dls @ jac
        return q + self.gain * dls @ error + null @ (0.05 * (jnp.asarray(HOME, q.dtype) - q))

    def _actuate(self, data, ctrl, force):
        """``data`` with the actuators' command ``ctrl`` and the human force at the TCP
        (``xfrc_applied`` of the hand: the force and the moment of the TCP offset)."""
        pos = data.site_xpos[0]
        moment = jnp.cross(pos - data.xipos[self.hand], force)
        xfrc = data.xfrc_applied.at[self.hand].set(jnp.concatenate([force, moment]).astype(data.xfrc_applied.dtype))
        return data.replace(ctrl=ctrl.astype(data.ctrl.dtype), xfrc_applied=xfrc)


class PandaRobot(MJXPanda):
    """The Panda in MJX following ``y(t)`` through differential IK and its position actuators:
    the low-bandwidth arm (registered as ``"panda-position"``).

    The joint targets of the differential IK go to the model's position actuators (kp, kv of
    facts.md §3); the model steps once per control step at the timestep ``dt``, gravity off (the
    real arm's controller compensates it). Parameters and attributes as :class:`MJXPanda`;
    ``name`` is ``"panda-position"``.
    """

    name = "panda-position"

    def step(self, data, params, y, ydot, force):
        data = self._actuate(data, self._joint_target(data, y), force)
        return self._mjx.step(self.model, data)


#: The command-line options of :func:`for_path` (``gdmp sweep --robot panda|panda-position``).
OPTIONS = (
    Option("--mjx-impl", "impl", str, "jax", choices=("jax", "warp"),
           help="the Panda on MJX's JAX implementation or on MuJoCo Warp (needs warp-lang; float32)"),
    Option("--joint-limits", "joint_limits", None, False, help="keep the Panda's joint limits (constraint solver on)"),
)


def for_path(path, *, dt: float, impl: str = "jax", joint_limits: bool = False, start=None,
             orientation=None, arm: type = PandaRobot) -> MJXPanda:
    """The Panda whose TCP starts at the loop's initial ``y``: joints by IK at ``start``.

    Parameters
    ----------
    path : GeometricPath of the task. dt : control step [s].
    impl, joint_limits : as :class:`MJXPanda` (:data:`OPTIONS`).
    start : (3,) the scaled task's start (default ``path.start``), the loop's initial ``y``.
    orientation : optional ``(positions (n, 3), rotations (n, 3, 3))`` field of
        :class:`MJXPanda`; the IK then holds the rotation of the table point nearest
        ``start``, else the hand points down (:data:`DOWN`).
    arm : the class built (an :class:`MJXPanda`: :class:`PandaRobot`, the position arm, or
        :class:`gdmp_jax.robot.panda_torque.PandaTorqueRobot`).

    Returns
    -------
    ``arm``; raises ``ValueError`` when ``start`` is out of reach.
    """
    start = path.start if start is None else jnp.asarray(start)
    rotation = DOWN
    if orientation is not None:
        positions, rotations = (np.asarray(a) for a in orientation)
        rotation = rotations[np.argmin(np.sum((positions - np.asarray(start)) ** 2, axis=-1))]
    q0, _ = inverse_kinematics(jnp.asarray(start)[None], rotation=rotation)
    return arm(dt, q0[0], orientation=orientation, impl=impl, joint_limits=joint_limits)


def fit_joint_path(samples, path, start=None, goal=None, n_basis: int = 22, rotation=DOWN, orientation=None):
    """The joint path ``q*(s)`` (Sect. 5, eq. 26): IK at the scaled spatial samples, fitted with RBFs.

    The TCP targets are ``g + E (y_Delta,k - g_r)`` (the spatial samples scaled like the GDMP,
    eq. 9, 14) with the fixed ``rotation`` or, given ``orientation`` (an OrientationPath,
    :func:`gdmp_jax.orientation.adapt` it first for a new start or goal), ``R*(s_k)``; the IK is warm-started from the home pose and along the
    path, and the joint angles are fitted by the same endpoint-constrained RBF least squares as
    ``y*(s)`` (eq. 10-11), so ``q*'`` and ``q*''`` come from :func:`gdmp_jax.path.evaluate`.

    Parameters
    ----------
    samples : SpatialSamples of one demonstration (position columns first).
    path : its GeometricPath. start, goal : (3,) new start and goal (default the demonstrated ones).

    Returns
    -------
    GeometricPath over ``s`` with 7 output columns (radians); raises ``ValueError`` for a target
    out of reach (see :func:`inverse_kinematics`).
    """
    from gdmp_jax.scaling import check_scaling

    start = path.start if start is None else jnp.asarray(start)
    goal = path.goal if goal is None else jnp.asarray(goal)
    if is_concrete(path, start, goal):
        check_scaling(path, start, goal)  # the program's scaling cannot raise: checked here
    count = int(samples.count)
    joint_path, targets, residual = _joint_path(samples, path, start, goal, jnp.asarray(rotation, dtype=float),
                                                orientation, count, n_basis)
    if is_concrete(targets):
        _check_reach(targets, residual, IK_TOL)
    return joint_path


@functools.partial(programs.jit, static_argnames=("count", "n_basis"))
def _joint_path(samples, path, start, goal, rotation, orientation, count: int, n_basis: int):
    """:func:`fit_joint_path` before its checks, one compiled program (its eager steps were a
    dozen small programs and three loads); the path, the IK targets and their residuals."""
    from gdmp_jax.path import fit_path
    from gdmp_jax.scaling import scaling

    targets = goal + scaling(path, start, goal) * (samples.y[:count, :3] - path.goal)
    if orientation is not None:
        from gdmp_jax.orientation import evaluate_orientation
        from gdmp_jax.quaternion import to_matrix

        rotation = to_matrix(evaluate_orientation(orientation, samples.s[:count])[0])
    q, residual = inverse_kinematics(targets, rotation=rotation)  # traced: its check is fit_joint_path's
    joints = jnp.concatenate([q, jnp.broadcast_to(q[-1], (samples.s.shape[0] - count, 7))], axis=0)
    return fit_path(samples._replace(y=joints), n_basis), targets, residual
