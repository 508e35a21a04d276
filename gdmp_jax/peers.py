"""Reference min-time solvers from peer packages (the ``compare`` extra): TOPP-RA and CasADi/IPOPT.

They solve the same problems as :func:`gdmp_jax.min_time.min_time_phase` on the same paths, so
tests and benchmarks can compare durations. Both import their package lazily and raise
``ImportError`` naming the extra when it is missing.
"""

from __future__ import annotations

import numpy as np
import jax.numpy as jnp

from gdmp_jax.min_time.limits import Limits
from gdmp_jax.path import GeometricPath, evaluate

__all__ = ["toppra_min_time", "ipopt_min_time"]


def _require(module: str):
    try:
        return __import__(module)
    except ImportError as exc:  # pragma: no cover - exercised only without the extra
        raise ImportError(f"{module} is needed for this comparison: pip install 'gdmp_jax[compare]'") from exc


def _box_path(s_f: float, joint_path: GeometricPath | None):
    """``[s, q*(s)]`` as a toppra geometric path: the phase itself is the first coordinate."""
    toppra = _require("toppra")
    n_joints = 0 if joint_path is None else joint_path.weights.shape[-1]

    class BoxPath(toppra.interpolator.AbstractGeometricPath):
        def __call__(self, path_positions, order=0):
            s = np.atleast_1d(np.asarray(path_positions, dtype=float))
            columns = [[s, np.ones_like(s), np.zeros_like(s)][order][:, None]]
            if joint_path is not None:
                columns.append(np.asarray(evaluate(joint_path, jnp.asarray(s), order=order)[order]))
            values = np.concatenate(columns, axis=1)
            return values if np.ndim(path_positions) else values[0]

        @property
        def dof(self):
            return 1 + n_joints

        @property
        def path_interval(self):
            return np.array([0.0, s_f])

    return BoxPath()


def toppra_min_time(s_f, lim: Limits, joint_path: GeometricPath | None = None, n_grid: int = 2000,
                    inverse_dynamics=None, sdot_start: float = 0.0, sdot_end: float = 0.0) -> float:
    """TOPP-RA (``ParametrizeConstAccel``) duration under the phase, joint (box) and joint torque limits.

    Parameters
    ----------
    s_f : path length. lim : Limits; only ``sdot``, ``sddot``, ``joint_v``, ``joint_a`` and
    ``joint_torque`` are used (TOPP-RA takes linear second-order constraints: no jerk, no
    task-space norms). joint_path : GeometricPath ``q*(s)`` on ``[0, s_f]``. n_grid : grid intervals.
    inverse_dynamics : NumPy ``(q, qdot, qddot) -> tau`` of the joint path's robot, for a finite
        ``joint_torque`` (``JointTorqueConstraint``, without dry friction, interpolated at both
        ends of each interval as :mod:`gdmp_jax.min_time.topp` does).
    sdot_start, sdot_end : the boundary velocities of ``compute_trajectory``.

    Returns
    -------
    T_f : float (``ValueError`` when TOPP-RA finds no parameterisation, e.g. infeasible ends).
    """
    _require("toppra")
    import toppra.algorithm
    import toppra.constraint as constraint

    path = _box_path(float(s_f), joint_path)
    big = 1e12  # toppra needs finite bounds: an unset limit becomes one that never binds
    vel = np.minimum(np.concatenate([[float(lim.sdot)], np.broadcast_to(np.asarray(lim.joint_v, float), (path.dof - 1,))]), big)
    acc = np.minimum(np.concatenate([[float(lim.sddot)], np.broadcast_to(np.asarray(lim.joint_a, float), (path.dof - 1,))]), big)
    constraints = [constraint.JointVelocityConstraint(np.stack([-vel, vel], 1)),
                   constraint.JointAccelerationConstraint(np.stack([-acc, acc], 1))]
    torque = np.asarray(lim.joint_torque, float)
    if joint_path is not None and np.any(np.isfinite(torque)):
        if inverse_dynamics is None:
            raise ValueError("a finite joint_torque needs inverse_dynamics")
        # the phase coordinate of the path has no torque: 0 within wide bounds; an unset joint never binds
        tau = np.minimum(np.concatenate([[big], np.broadcast_to(torque, (path.dof - 1,))]), big)
        dynamics = lambda p, v, a: np.concatenate([[0.0], inverse_dynamics(p[1:], v[1:], a[1:])])  # noqa: E731
        constraints.append(constraint.JointTorqueConstraint(dynamics, np.stack([-tau, tau], 1), np.zeros(path.dof),
                                                            constraint.DiscretizationType.Interpolation))
    solver = toppra.algorithm.TOPPRA(constraints, path, gridpoints=np.linspace(0.0, float(s_f), n_grid + 1),
                                     parametrizer="ParametrizeConstAccel")
    trajectory = solver.compute_trajectory(float(sdot_start), float(sdot_end))
    if trajectory is None:
        raise ValueError("TOPP-RA found no feasible parameterisation")
    return float(trajectory.duration)


def _casadi_path(ca, path: GeometricPath, s):
    """``y*(s)`` of a GeometricPath as a CasADi expression (eq. 10): normalised Gaussian RBFs."""
    centres, widths = np.asarray(path.basis.centres), np.asarray(path.basis.widths)
    psi = ca.exp(-((s - centres) ** 2) / (2 * widths))
    phi = psi / ca.sum1(psi)
    return ca.mtimes(np.asarray(path.weights).T, phi)


def ipopt_min_time(path: GeometricPath, lim: Limits, eta=None, joint_path: GeometricPath | None = None,
                   n_grid: int = 500, T_guess: float | None = None, sdot_start: float = 0.0,
                   sdot_end: float = 0.0, sddot_start: float = 0.0, sddot_end: float = 0.0) -> float:
    """CasADi Opti + IPOPT on the authors' formulation (facts.md section 2).

    State ``[s, sdot, sddot]``, input jerk held constant on each of ``n_grid`` intervals of
    ``dt = T / n_grid`` (integrated exactly), ``T`` free; ``s(0) = 0``, ``s(T) = s_f``,
    ``sdot = sdot_start`` and ``sdot_end`` (default rest) and ``sddot = sddot_start`` and
    ``sddot_end`` (default 0) at the ends,
    ``sdot >= 0``; every limit of ``lim`` imposed at the grid points (task-space norms squared,
    joint limits per coordinate).

    Returns
    -------
    T_f : float (raises ``ValueError`` when IPOPT does not converge).
    """
    ca = _require("casadi")
    s_f = float(path.s_f)
    eta = np.ones(path.weights.shape[-1]) if eta is None else np.asarray(eta, float)
    opti = ca.Opti()
    x = opti.variable(3, n_grid + 1)
    u = opti.variable(1, n_grid)
    T = opti.variable()
    dt = T / n_grid
    s_sym = ca.MX.sym("s")
    y = _casadi_path(ca, path, s_sym) * eta
    dy = ca.jacobian(y, s_sym)
    task = ca.Function("task", [s_sym], [dy, ca.jacobian(dy, s_sym)])
    if joint_path is not None:
        q = _casadi_path(ca, joint_path, s_sym)
        dq = ca.jacobian(q, s_sym)
        joint = ca.Function("joint", [s_sym], [dq, ca.jacobian(dq, s_sym)])
    for k in range(n_grid):
        s, v, a = x[0, k], x[1, k], x[2, k]
        opti.subject_to(x[:, k + 1] == ca.vertcat(s + v * dt + a * dt**2 / 2 + u[k] * dt**3 / 6,
                                                  v + a * dt + u[k] * dt**2 / 2, a + u[k] * dt))
    opti.subject_to(x[:, 0] == ca.vertcat(0, float(sdot_start), float(sddot_start)))
    opti.subject_to(x[:, -1] == ca.vertcat(s_f, float(sdot_end), float(sddot_end)))
    opti.subject_to(x[1, :] >= 0)
    opti.subject_to(T >= 1e-3)
    finite = lambda value: np.all(np.isfinite(np.asarray(value, float)))  # noqa: E731
    if finite(lim.sdot):
        opti.subject_to(x[1, :] <= float(lim.sdot))
    if finite(lim.sddot):
        opti.subject_to(opti.bounded(-float(lim.sddot), x[2, :], float(lim.sddot)))
    if finite(lim.sdddot):
        opti.subject_to(opti.bounded(-float(lim.sdddot), u, float(lim.sdddot)))
    task_v, task_a = finite(lim.task_v), finite(lim.task_a)
    joint_v = joint_path is not None and finite(lim.joint_v)
    joint_a = joint_path is not None and finite(lim.joint_a)
    for k in range(1, n_grid):
        s, v, a = x[0, k], x[1, k], x[2, k]
        if task_v or task_a:
            dy_k, ddy_k = task(s)
            if task_v:
                opti.subject_to(ca.sumsqr(dy_k * v) <= float(lim.task_v) ** 2)
            if task_a:
                opti.subject_to(ca.sumsqr(ddy_k * v**2 + dy_k * a) <= float(lim.task_a) ** 2)
        if joint_v or joint_a:
            dq_k, ddq_k = joint(s)
            if joint_v:
                vmax = np.asarray(lim.joint_v, float)
                opti.subject_to(opti.bounded(-vmax, dq_k * v, vmax))
            if joint_a:
                amax = np.asarray(lim.joint_a, float)
                opti.subject_to(opti.bounded(-amax, ddq_k * v**2 + dq_k * a, amax))
    T0 = 2.0 * s_f if T_guess is None else T_guess
    tau = np.linspace(0, 1, n_grid + 1)
    opti.set_initial(T, T0)
    opti.set_initial(x[0, :], s_f * (3 * tau**2 - 2 * tau**3))
    opti.set_initial(x[1, :], s_f * 6 * (tau - tau**2) / T0)
    opti.set_initial(x[2, :], s_f * 6 * (1 - 2 * tau) / T0**2)
    opti.minimize(T)
    opti.solver("ipopt", {"print_time": False}, {"print_level": 0, "sb": "yes", "max_iter": 3000, "tol": 1e-10})
    try:
        solution = opti.solve()
    except RuntimeError as exc:
        raise ValueError(f"IPOPT did not converge: {exc}") from exc
    return float(solution.value(T))
