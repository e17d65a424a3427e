"""A kinematic world without physics: small, exact-noise logs for tests and self-checks.

The PyBullet world (:mod:`sim.record`) is the kit's real data source. This
module makes logs whose noise follows the filter's models exactly (odometry
noise drawn from the Probabilistic-Robotics model with the log's ``alpha``,
Gaussian range-bearing noise with the log's ``Q``), which is what a test of a
filter's consistency or a quick notebook self-check needs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sim.geometry import range_bearing, relative_motion, wrap_angle
from sim.log import Log, make_log

__all__ = ["SyntheticWorld", "simulate"]


@dataclass(frozen=True)
class SyntheticWorld:
    """A robot driving circles among landmarks on a ring.

    Attributes
    ----------
    n_landmarks : int
    radius : float, [m]
        Radius of the robot's circular path; landmarks lie on rings inside and outside it.
    n_steps : int
    speed : float, [m/step]
    alpha : (4,) odometry noise of the PR model
    sigma_range : float, [m]
    sigma_bearing : float, [rad]
    max_range : float, [m]
    fov : float, [rad]
    """

    n_landmarks: int = 20
    radius: float = 10.0
    n_steps: int = 300
    speed: float = 0.4
    alpha: tuple[float, float, float, float] = (0.002, 0.0005, 0.004, 0.0005)
    sigma_range: float = 0.1
    sigma_bearing: float = 0.02
    max_range: float = 8.0
    fov: float = np.pi


def simulate(world: SyntheticWorld = SyntheticWorld(), rng: np.random.Generator | int = 0) -> Log:
    """Drive the robot of ``world`` once and return its log (``source = "synthetic"``)."""
    rng = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
    n = world.n_landmarks
    ring = np.where(np.arange(n) % 2 == 0, world.radius - 3.0, world.radius + 3.0)
    phi = np.linspace(0, 2 * np.pi, n, endpoint=False) + rng.uniform(-0.1, 0.1, n)
    landmarks = np.stack([ring * np.cos(phi), ring * np.sin(phi)], axis=-1)
    dphi = world.speed / world.radius
    k = np.arange(world.n_steps)
    truth = np.stack(
        [world.radius * np.cos(k * dphi), world.radius * np.sin(k * dphi), wrap_angle(k * dphi + np.pi / 2)], axis=-1
    )
    u_true = relative_motion(np.vstack([truth[:1], truth[:-1]]), truth)
    # Odometry reports the true motion plus noise of the log's model (Log.alpha).
    a1, a2, a3, a4 = world.alpha
    r1, t, r2 = u_true[:, 0], u_true[:, 1], u_true[:, 2]
    std = np.stack([np.sqrt(a1 * r1**2 + a2 * t**2), np.sqrt(a3 * t**2 + a4 * (r1**2 + r2**2)), np.sqrt(a1 * r2**2 + a2 * t**2)], -1)
    u = u_true + std * rng.standard_normal(u_true.shape)
    u[:, 1] = np.abs(u[:, 1])
    u[0] = 0.0
    Q = np.diag([world.sigma_range**2, world.sigma_bearing**2])
    z_true = range_bearing(truth[:, None, :], landmarks[None, :, :])  # (T, N, 2)
    visible = (z_true[..., 0] <= world.max_range) & (np.abs(z_true[..., 1]) <= world.fov / 2)
    step, lm = np.nonzero(visible)
    z = z_true[step, lm] + rng.standard_normal((len(step), 2)) * [world.sigma_range, world.sigma_bearing]
    z[:, 1] = wrap_angle(z[:, 1])
    z[:, 0] = np.abs(z[:, 0])
    return make_log(
        source="synthetic",
        t=k * 0.1,
        u=u,
        initial_pose=truth[0],
        truth=truth,
        obs_step=step,
        obs_z=z,
        obs_id=lm,
        landmark_id=np.arange(n),
        landmark_xy=landmarks,
        alpha=world.alpha,
        Q=Q,
        max_range=world.max_range,
        fov=world.fov,
        meta={"world": "synthetic", "n_landmarks": n},
    )
