"""A structured Jacobian: the features as points of one plane moved by a serial arm, fitted online.

The secant estimators (RLS, Broyden, Kalman) learn each entry of J from feature differences.
On a plate tilted in six DOF their weak directions (the tilts: 2-12 px/rad against 1100) are
buried in the pixel noise of those differences, and J changes faster than a memory long
enough to average the noise allows. This estimator learns the geometry instead, from the
feature *levels*: any rigid motion of the plate is a product of exponentials of the joints'
screws (Brockett's formula, about the configuration q_r of the episode's first frame),

    g(q) = exp(xi_1 (q_1 - q_r1)) ... exp(xi_n (q_n - q_rn)),   xi_i = (w_i, v_i),

with every screw in the camera frame (eye-to-hand: the camera is fixed, the plate moves). The
points X_j of the plate lie on the plane ``b . X = 1`` (b = (b_x, b_y, 1): depth 1 on the
optical axis fixes the scale monocular vision cannot see) and are seen at ``s_r`` at q_r through a
pinhole of focal length f and principal point (cx, cy):

    X_j = d_j / (b . d_j),   d_j = ((s_rj - c) / f, 1),
    s_j(q) = pi(g(q) X_j),   pi(X) = f (X_x, X_y) / X_z + c       (thesis eq. 3.10-3.12).

Nothing of this is calibrated: f, c, the plane, the reference image and the screws are all
fitted (by Levenberg-Marquardt on every frame seen so far, to the noise level), and J = ds/dq
is then the model's, exact in every direction the model fits. A rigid plate moved by revolute
or prismatic joints and seen by a fixed pinhole is all it assumes: the features must be the
(x, y) image points, at least 3, of one plane.

The model is global, so it also tells where the law is heading. A plane seen by a pinhole
shows the same image in two poses (the mirrored tilt), and a law descending ||s - s*|| from
the wrong side stalls a few px off. :meth:`ScrewEstimator.joint_goal` finds both poses of the
plate that show s* (OpenCV's IPPE on the fitted points and pinhole), the joint angles that
reach each (inverse kinematics of the fitted screws) and the law's own minimum (Gauss-Newton
on the model from the encoders now); where another minimum is predicted much better, the agent
moves there in joint space first (``agents.controllers.ModelFreeAgent``) and servos from it.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from agents.estimators import JacobianEstimator, _finite, _positive, condition_number
from agents.pipeline import Frame, ServoState, Stage

FloatArray = NDArray[np.float64]

FOCAL_GUESSES = (250.0, 500.0, 1000.0, 2000.0, 4000.0)  # px: the fit starts from the best
FOCAL_RANGE = 4.0  # the fitted f stays within this factor of the guesses' range
MIN_FRAMES = 8  # frames of data before the geometry is fitted (the probe gives more)
KEEP_FIRST = 60  # the first frames are always fitted (the probe moves each joint alone)
STEP = 1e-6  # relative step of the numeric derivatives in the screws and the points
LM_TRIALS = 8  # damping increases per Levenberg-Marquardt iteration
MAX_DAMPING = 1e10  # ... up to this (a step that small changes nothing)
MAX_COND = 2e3  # a fitted J worse conditioned is not used (the last J, at first J0, is kept)
RIVAL_FRAMES = 90  # frames after the first fit that every start is followed for
RIVAL_ITERATIONS = 5  # ... with at most this many iterations each per frame
RIVAL_RATIO = 4.0  # ... unless its mean square residual is this many times the best's
REFIT_RATIO = 3.0  # a fit whose rms residual stays above this x the noise starts afresh
REFIT_FRAMES = 10  # ... at most once in this many frames
CONVERGED = 1e-3  # an iteration that lowers the mean square residual by less has converged
GOAL_ITERATIONS = 40  # Levenberg-Marquardt iterations of a joint goal's search at most
GOAL_STEP_RAD = 0.3  # ... each step at most this far in any joint
STEP_Q = 1e-6  # rad: the search's forward-difference step
GOAL_PX = 0.5  # a joint goal is sought only where the law's own minimum is predicted worse
GOAL_RATIO = 0.5  # ... and taken when it is predicted this much better
GOAL_APART_RAD = 0.05  # ... and lies this far from the law's own (another basin)


def skew(w: FloatArray) -> FloatArray:
    """[w]x (3 x 3)."""
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def exp_twist(w: FloatArray, v: FloatArray, theta: FloatArray) -> tuple[FloatArray, FloatArray]:
    """(R (N, 3, 3), t (N, 3)) of ``exp([w v] theta)`` for each angle of ``theta`` (N,):
    Rodrigues' formula for the rotation and its integral for the translation (|w| = 0: a
    prismatic joint, R = I, t = v theta)."""
    return exp_twists(np.asarray(w, float), np.asarray(v, float), np.asarray(theta, float))


def exp_twists(W: FloatArray, V: FloatArray, theta: FloatArray) -> tuple[FloatArray, FloatArray]:
    """:func:`exp_twist` for a batch: twists ``W, V`` (..., 3), angles ``theta`` (..., N)
    (the leading axes broadcast); (R (..., N, 3, 3), t (..., N, 3))."""
    n = np.linalg.norm(W, axis=-1)[..., None]
    prismatic = n < 1e-12
    n = np.where(prismatic, 1.0, n)
    phi = n * theta
    s, c = np.sin(phi), np.cos(phi)
    a = np.where(prismatic, theta, s / n)[..., None, None]
    b = np.where(prismatic, theta**2 / 2, (1 - c) / n**2)[..., None, None]
    d = np.where(prismatic, theta**3 / 6, (phi - s) / n**3)[..., None, None]
    K = np.zeros((*W.shape[:-1], 3, 3))
    K[..., 0, 1], K[..., 0, 2], K[..., 1, 2] = -W[..., 2], W[..., 1], -W[..., 0]
    K[..., 1, 0], K[..., 2, 0], K[..., 2, 1] = W[..., 2], -W[..., 1], W[..., 0]
    K = K[..., None, :, :]
    K2 = K @ K
    eye = np.eye(3)
    R = eye + a * K + b * K2
    T = theta[..., None, None] * eye + b * K + d * K2
    return R, (T @ V[..., None, :, None])[..., 0]


class PlateModel:
    """The parameters' layout and the features they predict (module docstring).

    ``p = [log f, cx, cy, b_x, b_y, w_1..w_n, v_1..v_n, s_r]`` for n joints and m/2 points.
    """

    def __init__(self, n_joints: int, n_features: int) -> None:
        if n_features % 2 or n_features < 6:
            raise ValueError(
                f"the plate model needs (x, y) pairs of at least 3 points, got {n_features} values"
            )
        self.n, self.m = n_joints, n_features
        self.size = 5 + 6 * n_joints + n_features

    def unpack(
        self, p: FloatArray
    ) -> tuple[float, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
        n = self.n
        f = float(np.exp(p[0]))
        c = p[1:3]
        b = np.array([p[3], p[4], 1.0])
        W = p[5 : 5 + 3 * n].reshape(n, 3)
        V = p[5 + 3 * n : 5 + 6 * n].reshape(n, 3)
        return f, c, b, W, V, p[5 + 6 * n :]

    def pack(
        self, f: float, c: ArrayLike, b: ArrayLike, W: ArrayLike, V: ArrayLike, s_r: ArrayLike
    ) -> FloatArray:
        bb = np.asarray(b, dtype=float)
        return np.r_[
            np.log(f), np.asarray(c, float), bb[:2] / bb[2], np.ravel(W), np.ravel(V), np.ravel(s_r)
        ]

    @staticmethod
    def points(f: float, c: FloatArray, b: FloatArray, s_r: FloatArray) -> FloatArray:
        """The plate's points X_j (k x 3) at the reference configuration."""
        P = s_r.reshape(-1, 2)
        d = np.column_stack([(P - c) / f, np.ones(len(P))])
        return d / (d @ b)[:, None]

    def _chain(
        self, W: FloatArray, V: FloatArray, dq: FloatArray, X0: FloatArray
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """The points moved by the factors after each joint, ``Y[i] = E_i+1 ... E_n X0``
        ((n + 1) x N x k x 3: Y[0] is the moved plate), and the prefixes ``E_1 ... E_i``
        as rotations (n + 1) x N x 3 x 3 and translations (n + 1) x N x 3."""
        N, n = len(dq), self.n
        R, t = exp_twists(W[:, None, :], V[:, None, :], dq.T[..., None, :])  # (n, 1, N, ...)
        R, t = R[:, 0], t[:, 0]
        Y = np.empty((n + 1, N, *X0.shape))
        Y[n] = X0
        for i in range(n - 1, -1, -1):
            Y[i] = Y[i + 1] @ R[i].swapaxes(-1, -2) + t[i][:, None, :]
        PR, Pt = np.empty((n + 1, N, 3, 3)), np.empty((n + 1, N, 3))
        PR[0], Pt[0] = np.eye(3), 0.0
        for i in range(n):
            PR[i + 1] = PR[i] @ R[i]
            Pt[i + 1] = Pt[i] + (PR[i] @ t[i][..., None])[..., 0]
        return Y, PR, Pt

    @staticmethod
    def _project(f: float, c: FloatArray, X: FloatArray) -> FloatArray:
        return f * X[..., :2] / X[..., 2:3] + c

    def predict(self, p: FloatArray, dq: FloatArray) -> FloatArray:
        """The features (N x m) at the joint offsets ``dq`` (N x n) from q_r."""
        f, c, b, W, V, s_r = self.unpack(p)
        Y, _, _ = self._chain(W, V, dq, self.points(f, c, b, s_r))
        return self._project(f, c, Y[0]).reshape(len(dq), self.m)

    def predict_with_jacobian(self, p: FloatArray, dq: FloatArray) -> tuple[FloatArray, FloatArray]:
        """The features (N m,) and their derivative in p (N m x size): the screws' by numeric
        steps of their one factor (the others reused; all 6 n steps in one batch), the
        points' through the total motion, the projection's analytically."""
        f, c, b, W, V, s_r = self.unpack(p)
        N, n = len(dq), self.n
        X0 = self.points(f, c, b, s_r)
        Y, PR, Pt = self._chain(W, V, dq, X0)
        X = Y[0]
        dX = np.empty((*X.shape, self.size))
        bump = STEP * np.eye(6)  # one step per screw coordinate: (w, v)
        R, t = exp_twists(W[:, None] + bump[:, :3], V[:, None] + bump[:, 3:], dq.T[:, None, :])
        Z = Y[1:, None] @ R.swapaxes(-1, -2) + t[..., None, :]  # (n, 6, N, k, 3)
        moved = Z @ PR[:n, None].swapaxes(-1, -2) + Pt[:n, None, :, None, :]
        cols = np.r_[5 : 5 + 6 * n].reshape(2, n, 3).transpose(1, 0, 2).reshape(n, 6)
        dX[..., cols] = np.moveaxis((moved - X) / STEP, (0, 1), (-2, -1))
        rest = [0, 1, 2, 3, 4, *range(5 + 6 * n, self.size)]
        dX0 = np.empty((*X0.shape, len(rest)))
        for j, col in enumerate(rest):
            q = p.copy()
            h = STEP * max(1.0, abs(p[col]))
            q[col] += h
            f2, c2, b2, _, _, s2 = self.unpack(q)
            dX0[..., j] = (self.points(f2, c2, b2, s2) - X0) / h
        dX[..., rest] = np.einsum("nij,kjc->nkic", PR[n], dX0)
        z = X[..., 2:3]
        uv = X[..., :2] / z  # (N, k, 2)
        d_uv = f * (dX[..., :2, :] - uv[..., None] * dX[..., 2:3, :]) / z[..., None]
        d_uv[..., 0] += f * uv  # d / d log f of the projection itself
        d_uv[..., 0, 1] += 1.0  # d / d cx
        d_uv[..., 1, 2] += 1.0  # d / d cy
        pred = (f * uv + c).reshape(N * self.m)
        return pred, d_uv.reshape(N * self.m, self.size)

    def jacobian(self, p: FloatArray, dq: FloatArray) -> FloatArray:
        """J = ds/dq (m x n) at the joint offset ``dq`` (n,), by central differences."""
        h = 1e-5
        steps = dq + h * np.eye(self.n)
        back = dq - h * np.eye(self.n)
        return ((self.predict(p, steps) - self.predict(p, back)) / (2 * h)).T

    def solve(
        self, p: FloatArray, dq: FloatArray, target: FloatArray, iterations: int = GOAL_ITERATIONS
    ) -> tuple[FloatArray, float]:
        """The joint offset nearest ``dq`` (Levenberg-Marquardt from it) whose predicted
        features are closest to ``target`` (m,); (offset, ||predicted - target|| px there)."""
        return self._least_squares(lambda x: self.predict(p, x[None])[0] - target, dq, iterations)

    def plate_poses(self, p: FloatArray, target: FloatArray) -> list[FloatArray]:
        """The plate's points (k x 3, camera frame) in each pose that shows ``target``: a
        plane seen by a pinhole has two (OpenCV's IPPE, the mirrored tilt being the other)."""
        f, c, b, _, _, s_r = self.unpack(p)
        X0 = self.points(f, c, b, s_r)
        K = np.array([[f, 0.0, c[0]], [0.0, f, c[1]], [0.0, 0.0, 1.0]])
        image = target.reshape(-1, 2).astype(np.float64)
        n, rvecs, tvecs, _ = cv2.solvePnPGeneric(X0, image, K, None, flags=cv2.SOLVEPNP_IPPE)
        poses = zip(rvecs[:n], tvecs[:n], strict=True)
        return [X0 @ cv2.Rodrigues(r)[0].T + t.ravel() for r, t in poses]

    def reach(
        self, p: FloatArray, dq: FloatArray, points: FloatArray, iterations: int = GOAL_ITERATIONS
    ) -> FloatArray:
        """The joint offset (from ``dq``) that moves the plate's points onto ``points`` (k x 3):
        the screws' inverse kinematics, on the points in space, where a tilt is as plain as a
        shift (in the image it is a few px)."""
        f, c, b, W, V, s_r = self.unpack(p)
        X0 = self.points(f, c, b, s_r)
        scale = f / float(np.mean(points[:, 2]))  # metres of depth 1 to px, as in the image

        def residual(x: FloatArray) -> FloatArray:
            Y, _, _ = self._chain(W, V, x[None], X0)
            return scale * (Y[0, 0] - points).ravel()

        return self._least_squares(residual, dq, iterations)[0]

    def _least_squares(
        self, residual: Callable[[FloatArray], FloatArray], x: FloatArray, iterations: int
    ) -> tuple[FloatArray, float]:
        """Levenberg-Marquardt on joint offsets (forward differences, steps of at most
        ``GOAL_STEP_RAD`` per joint); (x, ||residual(x)||)."""
        x = np.array(x, dtype=float)
        r = residual(x)
        cost, damping = float(r @ r), 1e-3
        for _ in range(iterations):
            A = np.column_stack([(residual(x + STEP_Q * d) - r) / STEP_Q for d in np.eye(x.size)])
            H, g = A.T @ A, A.T @ r
            for _ in range(LM_TRIALS):
                step = np.linalg.solve(H + damping * np.diag(np.diag(H) + 1e-12), -g)
                step *= min(1.0, GOAL_STEP_RAD / max(float(np.max(np.abs(step))), 1e-300))
                r_new = residual(x + step)
                if np.all(np.isfinite(r_new)) and float(r_new @ r_new) < cost:
                    x, r, cost = x + step, r_new, float(r_new @ r_new)
                    damping = max(damping / 3, 1e-9)
                    break
                damping *= 4
            else:
                break  # no step lowers the cost: converged
        return x, float(np.sqrt(cost))

    def linear_start(
        self, f: float, c: FloatArray, dq: FloatArray, s: FloatArray, s_r: FloatArray
    ) -> FloatArray:
        """The screws for a frontal plate at focal length f: least squares on the features'
        first-order motion ``s - s_r = sum_i dq_i A_i xi_i`` (A_i: a screw's image motion, the
        point velocity ``w x X + v`` (eq. 3.7) through the projection's derivative, eq. 3.12)."""
        X0 = self.points(f, c, np.array([0.0, 0.0, 1.0]), s_r)
        rows = []
        for X in X0:
            x, y, z = X
            D = f * np.array([[1 / z, 0, -x / z**2], [0, 1 / z, -y / z**2]])
            rows.append(np.hstack([-D @ skew(X), D]))  # point velocity w x X + v, projected
        A = np.vstack(rows)  # (m, 6)
        design = np.einsum("ni,mk->nmik", dq, A).reshape(len(dq) * self.m, 6 * self.n)
        xi = np.linalg.lstsq(design, (s - s_r).ravel(), rcond=None)[0].reshape(self.n, 6)
        return self.pack(f, c, [0.0, 0.0, 1.0], xi[:, :3], xi[:, 3:], s_r)


@dataclass
class _Fit:
    """One start of the fit: its parameters and its Levenberg-Marquardt damping."""

    p: FloatArray
    damping: float


class ScrewEstimator(JacobianEstimator):
    """J from the plate model fitted to every frame seen (module docstring).

    The agent hands it the feature levels with the encoders they show (:meth:`observe`);
    after the probe (:meth:`start`) the fit starts from a frontal plate at each of
    ``focal_guesses`` (the screws by linear least squares) and keeps the best; every
    :meth:`update` then iterates Levenberg-Marquardt on all frames (the first ``KEEP_FIRST``
    and an even spread of the rest, ``max_frames`` in all) until the residual's rms is within
    ``tolerance`` times the pixel noise (the probe's, ``match_noise``) or an iteration lowers
    its mean square by less than ``CONVERGED``, at most ``max_iterations`` times. The differences
    ``dq, de`` of the secant estimators are not needed (the levels hold them).

    Two guards keep the fit out of the wrong basin while the plate moves fast after the probe:
    f stays within ``FOCAL_RANGE`` times the guesses' range (through the affine limit, f ->
    inf, the plane's tilt and J flip), and a fit whose rms residual is above ``REFIT_RATIO``
    times the noise starts again from every guess (at most once in ``REFIT_FRAMES`` frames).

    Args:
        max_frames: frames fitted at most (cost per update ~ max_frames).
        max_iterations: Levenberg-Marquardt iterations per update at most.
        tolerance: stop iterating when rms(residual) <= tolerance x noise.
        focal_guesses: focal lengths (px) the first fit starts from.
        principal_point: (cx, cy) px, the prior of the principal point (the image centre:
            the factory takes the middle of the feature space's bounds); None: no prior, the
            fit starts at the plate's mean (weakly determined: a shift of it is nearly a turn
            of the camera, which the plane and the screws absorb).
        principal_sigma_px: the prior's standard deviation, px.
        min_step, max_cond, p_max: the shared guards (``agents.estimators``); an update whose
            J is not finite or is worse conditioned than ``max_cond`` keeps the last J.
    """

    def __init__(
        self,
        max_frames: int = 200,
        max_iterations: int = 10,
        tolerance: float = 1.3,
        focal_guesses: Sequence[float] = FOCAL_GUESSES,
        principal_point: ArrayLike | None = None,
        principal_sigma_px: float = 10.0,
        min_step: float = 1e-6,
        max_cond: float = MAX_COND,
        p_max: float | None = None,
    ) -> None:
        super().__init__(min_step, max_cond, p_max)
        if (
            isinstance(max_frames, bool)
            or not isinstance(max_frames, int)
            or max_frames <= KEEP_FIRST
        ):
            raise ValueError(f"max_frames must be an int > {KEEP_FIRST}, got {max_frames!r}")
        if (
            isinstance(max_iterations, bool)
            or not isinstance(max_iterations, int)
            or max_iterations < 1
        ):
            raise ValueError(f"max_iterations must be an int >= 1, got {max_iterations!r}")
        self.max_frames = max_frames
        self.max_iterations = max_iterations
        self.tolerance = _positive("tolerance", tolerance)
        guesses = tuple(_positive("focal_guesses", g) for g in focal_guesses)
        if not guesses:
            raise ValueError("focal_guesses must hold at least one focal length")
        self.focal_guesses = guesses
        self._log_f = (np.log(min(guesses) / FOCAL_RANGE), np.log(max(guesses) * FOCAL_RANGE))
        self.principal_point = (
            None if principal_point is None else _finite("principal_point", principal_point, (2,))
        )
        self.principal_sigma_px = _positive("principal_sigma_px", principal_sigma_px)
        self.noise_px = 0.2  # until match_noise: the pixel noise the residual is held to
        self._rivals: list[_Fit] = []  # every start, followed for the first frames
        self._rivals_until = 0
        self._refit_at = 0  # the frame count at the last first fit
        self._q_now: FloatArray | None = None  # the encoders J is taken at (move_to)
        self._q: list[FloatArray] = []
        self._s: list[FloatArray] = []
        self._model: PlateModel | None = None
        self._p: FloatArray | None = None
        self._damping = 1e-3

    @property
    def params(self) -> FloatArray | None:
        """The fitted parameters (``PlateModel`` layout), None before the first fit."""
        return None if self._p is None else self._p.copy()

    @property
    def model(self) -> PlateModel | None:
        """The parameters' layout for this env's joints and points (None before a frame)."""
        return self._model

    def match_noise(self, sigma_px: float) -> None:
        """The residual is held to this noise; a measured 0 (rendered features repeat exactly
        while still) keeps the default 0.2 px, as the vision's error is never 0."""
        if np.isfinite(sigma_px) and sigma_px > 0:
            self.noise_px = float(sigma_px)

    def observe(self, q: ArrayLike, s: ArrayLike) -> None:
        qq, ss = _finite("q", q), _finite("s", s)
        if qq.ndim != 1 or ss.ndim != 1:
            raise ValueError(f"q and s must be vectors, got shapes {qq.shape}, {ss.shape}")
        if self._q and (qq.shape != self._q[0].shape or ss.shape != self._s[0].shape):
            raise ValueError(
                f"q and s must keep their sizes {self._q[0].shape}, {self._s[0].shape}; "
                f"got {qq.shape}, {ss.shape}"
            )
        if self._model is None:
            self._model = PlateModel(qq.size, ss.size)
        self._q.append(qq)
        self._s.append(ss)

    def move_to(self, q: ArrayLike) -> None:
        """J at the encoders ``q`` (the law acts there, a latency after the features seen)."""
        qq = _finite("q", q)
        if self._p is not None and self._q and qq.shape == self._q[0].shape:
            self._q_now = qq
            self._set_J()

    def joint_goal(self, q: ArrayLike, s_goal: ArrayLike) -> FloatArray | None:
        """Encoders to move to before servoing on, where the model puts the best match of
        ``s_goal`` in another basin than the one the law at ``q`` descends into (the mirrored
        tilt): the law's minimum is the model's from ``q`` (``PlateModel.solve``); the other
        is found from each plate pose that shows ``s_goal`` (``plate_poses``), reached by the
        screws (``reach``) and refined in the image. None while the fit is young (its starts
        still followed) or where the law's own minimum is predicted within ``GOAL_PX``."""
        if self._p is None or self._model is None or self._rivals or not self._q:
            return None
        qq, goal = _finite("q", q, self._q[0].shape), _finite("s_goal", s_goal, self._s[0].shape)
        model, p, q_r = self._model, self._p, self._q[0]
        own, own_px = model.solve(p, qq - q_r, goal)
        if own_px <= GOAL_PX:
            return None
        best, best_px = own, own_px
        for points in model.plate_poses(p, goal):
            x, px = model.solve(p, model.reach(p, qq - q_r, points), goal)
            if px < best_px:
                best, best_px = x, px
        apart = float(np.max(np.abs(best - own)))
        if best_px < GOAL_RATIO * own_px and apart > GOAL_APART_RAD:
            return np.asarray(q_r + best)
        return None

    def start(self, J0: ArrayLike, probe_cov: ArrayLike | None) -> None:
        self.reset(J0, None)
        if len(self._q) >= MIN_FRAMES:
            self._first_fit()

    def restart(self) -> None:
        """A discontinuity of the sensor: the frames before it are dropped and the fit goes
        on from the current parameters on the frames that follow (the last one kept)."""
        super().restart()
        self._q, self._s = self._q[-1:], self._s[-1:]
        self._rivals = []

    def transport(self, T: ArrayLike) -> None:
        raise ValueError(
            "ScrewEstimator follows the points with its own model; do not combine it with "
            "planar_points"
        )

    def update(
        self,
        dq: ArrayLike,
        de: ArrayLike,
        de_dt: ArrayLike | None = None,
        dt: float | None = None,
    ) -> FloatArray:
        self._secant(dq, de, de_dt, dt)  # checked as every estimator's; the levels hold them
        if self._p is None:
            if len(self._q) < MIN_FRAMES:
                return self.J
            self._first_fit()
        else:
            mse = self._follow_rivals() if self._rivals else self._fit(self.max_iterations)
            stuck = REFIT_RATIO > 0 and mse > (REFIT_RATIO * self.noise_px) ** 2
            if stuck and len(self._q) - self._refit_at >= REFIT_FRAMES:
                self._first_fit()  # far above the noise: a wrong basin; every start afresh
        self._set_J()
        return self.J

    def _fit(self, iterations: int) -> float:
        """Iterate until the residual is at the noise or no longer falls; its mean square."""
        last = mse = np.inf
        for _ in range(iterations):
            mse = self._iterate()
            if mse <= (self.tolerance * self.noise_px) ** 2 or mse > (1 - CONVERGED) * last:
                break  # at the noise, or no longer improving
            last = mse
        return mse

    def _follow_rivals(self) -> float:
        """Every start is fitted on for the first ``RIVAL_FRAMES`` (the probe cannot tell
        them apart: the tilts and f show only once the plate moves); J is the best one's, a
        start ``RIVAL_RATIO`` times worse than the best is dropped."""
        scores = []
        for rival in self._rivals:
            self._p, self._damping = rival.p, rival.damping
            scores.append(self._fit(RIVAL_ITERATIONS))
            rival.p, rival.damping = self._p, self._damping
        best = self._rivals[int(np.argmin(scores))]
        self._p, self._damping = best.p, best.damping
        limit = RIVAL_RATIO * float(min(scores))
        kept = [r for r, m in zip(self._rivals, scores, strict=True) if m <= limit]
        self._rivals = [] if len(self._q) >= self._rivals_until else kept
        return float(min(scores))

    def _step(
        self, J: FloatArray, P: FloatArray | None, h: FloatArray, y: FloatArray
    ) -> tuple[FloatArray, FloatArray | None]:
        raise NotImplementedError("ScrewEstimator fits the levels in update(), not secants")

    def _data(self) -> tuple[FloatArray, FloatArray]:
        q, s = np.asarray(self._q), np.asarray(self._s)
        if len(q) > self.max_frames:
            rest = np.linspace(KEEP_FIRST, len(q) - 1, self.max_frames - KEEP_FIRST)
            idx = np.r_[np.arange(KEEP_FIRST), rest.astype(int)]
            q, s = q[idx], s[idx]
        return q - self._q[0], s

    def _first_fit(self) -> None:
        assert self._model is not None
        dq, s = self._data()
        s_r = s[0]
        c = (  # the principal point starts at its prior, or without one at the plate
            s.reshape(len(s), -1, 2).mean(axis=(0, 1))
            if self.principal_point is None
            else self.principal_point
        )
        starts, scores = [], []
        for f in self.focal_guesses:
            self._p = self._model.linear_start(f, c, dq, s, s_r)
            self._damping = 1e-3
            mse = np.inf
            for _ in range(3 * self.max_iterations):
                mse = self._iterate()
            starts.append(_Fit(self._p, self._damping))
            scores.append(mse)
        best = starts[int(np.argmin(scores))]
        self._p, self._damping = best.p, best.damping
        self._rivals = starts
        self._rivals_until = len(self._q) + RIVAL_FRAMES
        self._refit_at = len(self._q)
        self._set_J()

    def _iterate(self) -> float:
        """One Levenberg-Marquardt iteration on the data; the mean square residual after it."""
        assert self._model is not None and self._p is not None
        dq, s = self._data()
        target = s.ravel()
        pred, A = self._model.predict_with_jacobian(self._p, dq)
        r = pred - target
        size = r.size
        if self.principal_point is not None:  # the prior's two rows, in px of noise
            w = self.noise_px / self.principal_sigma_px
            prior = np.zeros((2, self._p.size))
            prior[0, 1] = prior[1, 2] = w
            r = np.r_[r, w * (self._p[1:3] - self.principal_point)]
            A = np.vstack([A, prior])
        cost = float(r @ r)
        H, g = A.T @ A, A.T @ r
        for _ in range(LM_TRIALS):
            step = np.linalg.solve(H + self._damping * np.diag(np.diag(H) + 1e-12), -g)
            p = self._p + step
            p[0] = np.clip(p[0], *self._log_f)  # not through the affine limit (f -> inf)
            with np.errstate(all="ignore"):
                c_new = self._cost(p, dq, target)
            if np.isfinite(c_new) and c_new < cost:
                self._p, cost = p, c_new
                self._damping = max(self._damping / 3, 1e-9)
                break
            self._damping = min(self._damping * 4, MAX_DAMPING)
        return cost / size

    def _cost(self, p: FloatArray, dq: FloatArray, target: FloatArray) -> float:
        """The sum of squares of the data's residual and the principal point's prior."""
        assert self._model is not None
        r = self._model.predict(p, dq).ravel() - target
        cost = float(r @ r)
        if self.principal_point is not None:
            d = (p[1:3] - self.principal_point) * (self.noise_px / self.principal_sigma_px)
            cost += float(d @ d)
        return cost

    def _set_J(self) -> None:
        assert self._model is not None and self._p is not None
        q = self._q[-1] if self._q_now is None else self._q_now
        J = self._model.jacobian(self._p, q - self._q[0])
        if np.all(np.isfinite(J)) and condition_number(J) <= self.max_cond:
            self._J = J
            self.n_updates += 1
        else:
            self.n_rejected += 1


GOAL_EVERY = 15  # frames between asking the model for a joint goal
GOAL_TOL_RAD = 0.02  # a joint goal is reached within this in every joint
GOAL_MAX_FRAMES = 150  # ... or given up after this many frames of moving to it
MAX_GOALS = 2  # joint goals taken per episode at most


@runtime_checkable
class LevelModel(Protocol):
    """An estimator that fits the feature levels (``ScrewEstimator``), not only differences."""

    def observe(self, q: ArrayLike, s: ArrayLike) -> None: ...

    def move_to(self, q: ArrayLike) -> None: ...


@runtime_checkable
class GoalModel(Protocol):
    """An estimator with a global model of s(q) that can name a joint goal (``ScrewEstimator``)."""

    def joint_goal(self, q: ArrayLike, s_goal: ArrayLike) -> FloatArray | None: ...


def _model(stage: str, ep: ServoState, kind: type) -> Any:
    if not isinstance(ep.estimator, kind):
        raise ValueError(
            f"{stage} needs an estimator with {kind.__name__}'s methods (a ScrewEstimator), "
            f"got {type(ep.estimator).__name__}"
        )
    return ep.estimator


class PlateFit(Stage):
    """Feeds a :class:`LevelModel` (the ``ScrewEstimator``) what it fits: the feature levels of
    every valid frame with the encoders they show, the probe's included, and, before the law
    reads J, the encoders now (the law acts there, a latency after the features seen)."""

    name = "plate fit"

    def new_state(self, obs: Mapping[str, FloatArray], ep: ServoState) -> LevelModel:
        return _model(self.name, ep, LevelModel)

    def before_update(self, f: Frame, ep: ServoState, mine: LevelModel) -> None:
        if f.valid:
            mine.observe(ep.q_seen(), f.s)
        return None

    def after_update(self, f: Frame, ep: ServoState, mine: LevelModel) -> None:
        mine.move_to(f.q)
        return None


@dataclass
class GoalMemory:
    """The joint goal being moved to, and how many were taken."""

    model: GoalModel  # the episode's estimator
    goal_q: FloatArray | None = None
    frames: int = 0  # frames moved towards it so far
    n_goals: int = 0  # joint goals taken this episode


class JointGoal(Stage):
    """For a static target, every ``GOAL_EVERY`` frames asks the plate model for a joint goal
    (a :class:`GoalModel`, ``ScrewEstimator.joint_goal``: where it sees the law heading for
    the mirrored tilt's local minimum), then moves there at the law's rate
    ``Kp (theta_goal - theta)`` until every joint is within ``GOAL_TOL_RAD`` (or
    ``GOAL_MAX_FRAMES`` have passed), at most ``MAX_GOALS`` times an episode, and servos on
    from there."""

    name = "joint goal"

    def new_state(self, obs: Mapping[str, FloatArray], ep: ServoState) -> GoalMemory:
        return GoalMemory(_model(self.name, ep, GoalModel))

    def after_update(self, f: Frame, ep: ServoState, mine: GoalMemory) -> FloatArray | None:
        if f.de_dt is not None or f.jump:  # the target moves this frame
            return None
        if mine.goal_q is None and mine.n_goals < MAX_GOALS and ep.frame % GOAL_EVERY == 0:
            mine.goal_q = mine.model.joint_goal(f.q, f.sd)
            mine.frames = 0
            mine.n_goals += mine.goal_q is not None
        if mine.goal_q is None:
            return None
        mine.frames += 1
        if np.max(np.abs(mine.goal_q - f.q)) < GOAL_TOL_RAD or mine.frames > GOAL_MAX_FRAMES:
            mine.goal_q = None
            f.goal_ended = True
            return None
        return np.asarray(ep.rate @ (mine.goal_q - f.q))
