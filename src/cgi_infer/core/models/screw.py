"""Screw (helical) joint (a bottle cap, a screw, a vice): the body turns about a fixed
world axis and advances along it by the pitch times the turn.

With ``R = exp(skew([wx, wy, 0]))``, axis ``a = R e_z`` and the body point
``s* = r + A s_bar`` on the axis:

* ``Phi_1 = dx - (R e_x) . s*``, ``Phi_2 = dy - (R e_y) . s*`` (s* on the axis line),
* ``Phi_3 = dz + p theta - a . s*`` (the helix: s* advances ``p`` per radian of turn),
* ``Phi_4 = (A t_bar) . a``, ``Phi_5 = (A s_bar) . a`` (the body turns about ``a`` only)

(5 equations, 1 DOF left) and the parameter equations ``s_bar . t_bar = 0``,
``t_bar . t_bar - 1 = 0``.
``alpha = (t_bar (0:3), s_bar (3:6), dx, dy, dz (6:9), wx, wy (9:11), p (11))``;
``p`` in m/rad, signed (positive: right-handed, advancing along ``a`` when turning
positively about it).

The turn ``theta``: the angle of ``A t_bar`` about ``a`` from ``R e_x``,
``atan2((A t_bar) . R e_y, (A t_bar) . R e_x)``, unwrapped along the batch (batches are
in time order, :func:`~cgi_infer.core.fit.fit_sample_indices`: consecutive samples less
than half a turn apart), and the whole batch then moved by the whole turns ``2 pi k``
that put its median helix residual nearest zero. The pose alone cannot tell which turn of
the thread the body is on (the same orientation repeats every turn, the position every
``2 pi p``): continuity along the motion tells, and the choice of ``k`` makes the
equations the same for any time-ordered subset of a segment (the fit's samples, the
whole segment), without a reference pose in ``alpha``. ``dz`` is the axial offset of s*
at ``theta = 0`` (defined modulo ``2 pi p``).

The reaction spans the five wrenches that do no work on the helical twist
``omega = a thetadot``, ``v = p a thetadot + omega x (r - s*)``: the forces normal to the
axis, the moments normal to it, and the axial force ``f`` with the axial moment
``-p f`` about s*.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from cgi_infer.core.arrays import FloatArray
from cgi_infer.core.errors import InvalidParametersError
from cgi_infer.core.models._terms import (
    Evaluation,
    Frame,
    PoseBatch,
    TermStack,
    dot_residual,
    unit,
    unit_normal_to,
    unit_residual,
)
from cgi_infer.core.models.base import (
    DirectionalModel,
    ReportParameters,
    ReportParams,
    Vec3,
    dominant_rotation_axis,
    turn_about,
    upper,
)
from cgi_infer.core.rotations import (
    exp_coords_from_axis,
    matrices_from_quats_xyzw,
    matrices_from_rotvecs,
)

T = slice(0, 3)
S = slice(3, 6)
DX, DY, DZ = 6, 7, 8
W = slice(9, 11)
PITCH = 11
_TWO_PI = 2.0 * np.pi
#: Below this thread lead (m per turn) the turn is not anchored to a thread turn.
_MIN_LEAD_M = 1e-9


@dataclass(frozen=True)
class ScrewParameters(ReportParameters):
    """The report's parameters of this constraint (docs/format.md, Report)."""

    axis_direction_world: Vec3
    axis_point_world: Vec3
    pitch_m_per_rad: float


def _turn_parts(batch: PoseBatch, alpha: FloatArray, frame: Frame
                ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
    """``u = A t_bar`` (n, 3), its coordinates ``x = u . R e_x``, ``y = u . R e_y`` and
    their rates ``xdot``, ``ydot`` (``udot = omega x u``)."""
    t_bar = alpha[T]
    u = batch.body_to_world(t_bar)
    udot = (batch.wa_rows @ t_bar).reshape(-1, 3)
    ex, ey = frame.col("x"), frame.col("y")
    return u, np.stack([u @ ex, u @ ey]), np.stack([udot @ ex, udot @ ey]), ex, ey


def turn_angles(batch: PoseBatch, alpha: FloatArray) -> FloatArray:
    """``theta`` ``(n,)`` (rad) of the module docstring, anchored to the thread turn."""
    frame = Frame.from_w(alpha[W])
    _, xy, _, _, _ = _turn_parts(batch, alpha, frame)
    return _anchored(batch, alpha, frame, np.unwrap(np.arctan2(xy[1], xy[0])))


def _anchored(batch: PoseBatch, alpha: FloatArray, frame: Frame, theta: FloatArray
              ) -> FloatArray:
    pitch = float(alpha[PITCH])
    lead = _TWO_PI * pitch
    if abs(lead) < _MIN_LEAD_M or theta.size == 0:
        return theta
    axial = (batch.r + batch.body_to_world(alpha[S])) @ frame.col("z")
    k = np.round(float(np.median(axial - alpha[DZ] - pitch * theta)) / lead)
    out: FloatArray = theta + _TWO_PI * k
    return out


def _alpha(axis: FloatArray, point: FloatArray, s_bar: FloatArray, body_axis: FloatArray,
           pitch: float) -> FloatArray:
    """alpha (with ``dz`` = the axial coordinate of ``point``) from a world axis, a world
    point on it, a body point, the body axis and the pitch."""
    a = upper(axis)
    w = exp_coords_from_axis(a)
    rot = matrices_from_rotvecs(np.array([w[0], w[1], 0.0]))
    t_bar = unit_normal_to(body_axis, s_bar)
    return np.concatenate([t_bar, s_bar, rot.T @ point, w, [pitch]])


class Screw(DirectionalModel):
    name: ClassVar[str] = "screw"
    dof: ClassVar[int] = 1
    n_rows: ClassVar[int] = 5
    n_params: ClassVar[int] = 12
    parameters_type: ClassVar[type[ReportParameters]] = ScrewParameters
    w_slice: ClassVar[slice] = W
    orientation_rows: ClassVar[tuple[tuple[int, bool], ...]] = ((3, True), (4, False))
    rotation_freedom: ClassVar[str] = "axis"
    nests: ClassVar[str | None] = "axial_rotation"
    #: The criterion measures s* = r + A s_bar (its lever carries the orientation noise).
    body_point_slice: ClassVar[slice | None] = S
    #: Below this turn (rad) of the body about the axis its pitch is not determined.
    min_turn_rad: ClassVar[float] = np.deg2rad(10.0)
    #: A screw whose advance over the segment, |p| times the turn, is below this (m) is
    #: a hinge to the data (the pitch is not determined): it cannot win.
    min_advance_m: ClassVar[float] = 1e-3

    def evaluate(self, batch: PoseBatch, alpha: FloatArray, *, jacobians: bool = True,
                 basis: bool = True, velocity: bool = True) -> Evaluation:
        frame = Frame.from_w(alpha[W])
        stack = TermStack(batch, self.n_params, self.n_rows, jacobians=jacobians,
                          basis=basis, velocity=velocity)
        stack.offset(alpha, frame, "x", c_index=DX, w_slice=W, b_slice=S)
        stack.offset(alpha, frame, "y", c_index=DY, w_slice=W, b_slice=S)
        self._helix(stack, alpha, frame)
        stack.align(alpha, frame, "z", b_slice=T, w_slice=W)
        stack.align(alpha, frame, "z", b_slice=S, w_slice=W)
        return stack.finish()

    def _helix(self, stack: TermStack, alpha: FloatArray, frame: Frame) -> None:
        """``Phi_3 = dz + p theta - a . (r + A s_bar)`` into ``stack``."""
        batch, i = stack.batch, stack.row
        p = float(alpha[PITCH])
        a = frame.col("z")
        ab, wab = stack.body_vector(alpha, S)
        point = batch.r + ab
        vel = batch.v + wab if stack.velocity else batch.v
        u, xy, xy_dot, ex, ey = _turn_parts(batch, alpha, frame)
        x, y = xy
        xd, yd = xy_dot
        rho2 = np.maximum(x * x + y * y, 1e-300)
        theta = _anchored(batch, alpha, frame, np.unwrap(np.arctan2(y, x)))
        theta_dot = (x * yd - y * xd) / rho2
        stack.rows[0, :, i] = alpha[DZ] + p * theta - point @ a
        if stack.velocity:
            stack.rows[1, :, i] = p * theta_dot - vel @ a
        if stack.jac is not None:
            jac = stack.jac
            da = frame.dcol("z")
            dex, dey = frame.dcol("x"), frame.dcol("y")
            # d theta / d t_bar and / d w
            at_ex, at_ey = batch.world_to_body(ex), batch.world_to_body(ey)
            th_t = (x[:, None] * at_ey - y[:, None] * at_ex) / rho2[:, None]
            dx_w, dy_w = u @ dex, u @ dey
            th_w = (x[:, None] * dy_w - y[:, None] * dx_w) / rho2[:, None]
            # d theta_dot / d t_bar and / d w
            udot = (batch.wa_rows @ alpha[T]).reshape(-1, 3)
            wat_ex = (batch.wat_rows @ ex).reshape(-1, 3)
            wat_ey = (batch.wat_rows @ ey).reshape(-1, 3)

            def d_rate(dx: FloatArray, dy: FloatArray, dxd: FloatArray, dyd: FloatArray
                       ) -> FloatArray:
                out: FloatArray = ((dx * yd[:, None] + x[:, None] * dyd - dy * xd[:, None]
                                    - y[:, None] * dxd) / rho2[:, None]
                                   - theta_dot[:, None] * 2.0 * (x[:, None] * dx
                                                                 + y[:, None] * dy)
                                   / rho2[:, None])
                return out

            thd_t = d_rate(at_ex, at_ey, wat_ex, wat_ey)
            thd_w = d_rate(dx_w, dy_w, udot @ dex, udot @ dey)
            jac[0, :, i, DZ] = 1.0
            jac[0, :, i, PITCH] = theta
            jac[0, :, i, S] = -batch.world_to_body(a)
            jac[0, :, i, T] = p * th_t
            jac[0, :, i, W] = -(point @ da) + p * th_w
            if stack.velocity:
                jac[1, :, i, PITCH] = theta_dot
                jac[1, :, i, S] = -(batch.wat_rows @ a).reshape(-1, 3)
                jac[1, :, i, T] = p * thd_t
                jac[1, :, i, W] = -(vel @ da) + p * thd_w
        if stack.phi_r is not None and stack.phi_pi is not None:
            stack.phi_r[:, i, :] = -a
            # d theta / d pi: du = d_pi x u, so dx = d_pi . (u x e_x), dy = d_pi . (u x e_y)
            th_pi = (x[:, None] * np.cross(u, ey) - y[:, None] * np.cross(u, ex)) \
                / rho2[:, None]
            stack.phi_pi[:, i, :] = np.cross(a, ab) + p * th_pi
        stack.row += 1

    def parameter_equations(self, alpha: FloatArray) -> tuple[FloatArray, FloatArray]:
        r1, g1 = dot_residual(alpha, S, T, self.n_params)
        r2, g2 = unit_residual(alpha, T, self.n_params)
        return np.array([r1, r2]), np.array([g1, g2])

    def kinematic_error(self, batch: PoseBatch, alpha: FloatArray) -> FloatArray:
        """Distance (m) of the body point s* from where the helix puts it at the body's
        turn: off the axis line, and along it from ``dz + p theta``."""
        phi = self.phi(batch, alpha)
        out: FloatArray = np.sqrt(np.sum(np.square(phi[:, :3]), axis=1))
        return out

    def advance(self, batch: PoseBatch, alpha: FloatArray) -> tuple[float, float]:
        """The body's turn about the axis (rad, 5th to 95th percentile) and the advance
        along it the pitch implies (m, |p| times that turn)."""
        turn = turn_about(batch, alpha[T], self.direction(alpha))
        return turn, abs(float(alpha[PITCH])) * turn

    def identifiable(self, batch: PoseBatch, alpha: FloatArray) -> str | None:
        far = super().identifiable(batch, alpha)
        if far is not None:
            return far
        turn, _ = self.advance(batch, alpha)
        if turn < self.min_turn_rad:
            return (f"turn {np.degrees(turn):.1f} deg < {np.degrees(self.min_turn_rad):.0f} "
                    "deg: the axis and pitch are not determined")
        return None

    def kinematic_support(self, batch: PoseBatch, alpha: FloatArray) -> str | None:
        """A screw that barely turns, or whose advance is below :attr:`min_advance_m`, is
        a hinge to the data (the hinge, with one parameter fewer, explains the motion as
        well)."""
        turn, advance = self.advance(batch, alpha)
        if turn < self.min_turn_rad:
            return (f"turn {np.degrees(turn):.1f} deg < {np.degrees(self.min_turn_rad):.0f} "
                    "deg: the pitch is not determined")
        if advance < self.min_advance_m:
            return (f"the pitch advances the body {1000 * advance:.2f} mm over its "
                    f"{np.degrees(turn):.0f} deg turn (< {1000 * self.min_advance_m:g} mm): "
                    "a hinge")
        return None

    def guess_for_direction(self, batch: PoseBatch, direction: FloatArray) -> FloatArray:
        """Linear least squares for ``r_i + A_i s_bar - c - p theta_i a = 0`` with the turns
        ``theta_i`` about the axis relative to the first sample (unwrapped in time)."""
        a = unit(direction)
        n = len(batch)
        # the turn about a, continuous in time: the angle about a of the body vector
        # that is normal to a at the first sample
        e = unit_normal_to(a, np.array([1.0, 0.0, 0.0]))
        we = batch.body_to_world(batch.A[0].T @ e)
        theta = np.unwrap(np.arctan2(we @ np.cross(a, e), we @ e))
        design = np.zeros((n, 3, 7))
        design[:, :, :3] = batch.A
        design[:, :, 3:6] = -np.eye(3)
        design[:, :, 6] = -theta[:, None] * a[None, :]
        sol = np.linalg.lstsq(design.reshape(-1, 7), -batch.r.reshape(-1), rcond=1e-10)[0]
        s_bar, point, pitch = sol[:3], sol[3:6], float(sol[6])
        body_axis = unit(np.einsum("nji,j->i", batch.A, a))
        shift = s_bar @ body_axis
        # Slide s* along the axis to the foot of the perpendicular from the body origin
        # (at the first sample, where theta = 0; point is s* there).
        s_bar = s_bar - shift * body_axis
        point = point - shift * a
        alpha = _alpha(a, point, s_bar, body_axis, pitch)
        # dz: the helix's axial offset at theta = 0 of the model's own turn angle (the
        # pitch does not change when the axis is flipped to upper(a): theta flips too).
        frame = Frame.from_w(alpha[W])
        _, xy, _, _, _ = _turn_parts(batch, alpha, frame)
        th = np.unwrap(np.arctan2(xy[1], xy[0]))
        axial = (batch.r + batch.body_to_world(alpha[S])) @ frame.col("z")
        alpha[DZ] = float(np.median(axial - pitch * th))
        return alpha

    def candidate_directions(self, batch: PoseBatch) -> list[FloatArray]:
        rot_axis, _ = dominant_rotation_axis(batch)
        return [rot_axis]

    def normalize(self, alpha: FloatArray, batch: PoseBatch) -> FloatArray:
        out = np.array(alpha, dtype=np.float64)
        out[T] = unit(out[T])
        return out

    def report_parameters(self, alpha: FloatArray, batch: PoseBatch) -> ReportParams:
        rot = Frame.from_w(alpha[W]).R
        a = rot[:, 2]
        point = rot @ alpha[DX:DZ + 1]
        return {
            "axis_direction_world": a.tolist(),
            "axis_point_world": (point - (point @ a) * a).tolist(),
            "pitch_m_per_rad": float(alpha[PITCH]),
        }

    def alpha_from_report(
        self, params: ReportParams, reference_pose: tuple[FloatArray, FloatArray] | None = None
    ) -> FloatArray:
        if reference_pose is None:
            raise InvalidParametersError("screw parameters need a reference pose")
        a = unit(np.asarray(params["axis_direction_world"], float))
        point = np.asarray(params["axis_point_world"], float)
        pitch = float(params["pitch_m_per_rad"])
        r0 = np.asarray(reference_pose[0], float)
        foot = point + ((r0 - point) @ a) * a  # s* for the reference pose
        a_ref = matrices_from_quats_xyzw(reference_pose[1])
        s_bar = a_ref.T @ (foot - r0)
        alpha = _alpha(a, foot, s_bar, a_ref.T @ a, pitch)
        # dz such that the helix row vanishes at the reference pose (its turn unanchored)
        frame = Frame.from_w(alpha[W])
        u = a_ref @ alpha[T]
        theta0 = float(np.arctan2(u @ frame.col("y"), u @ frame.col("x")))
        alpha[DZ] = float(foot @ frame.col("z")) - pitch * theta0
        return alpha
