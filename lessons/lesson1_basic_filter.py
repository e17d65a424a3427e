# ---
# jupyter:
#   jupytext:
#     text_representation:
#       extension: .py
#       format_name: percent
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %% [markdown]
# # Lesson 1: The basic filter (FastSLAM 1.0)
#
# A robot drives through a world of point landmarks. It knows only how far its wheels say it moved
# (odometry) and the **range and bearing** of the landmarks it sees. From this it must estimate its
# path *and* the map at the same time: Simultaneous Localisation And Mapping.
#
# **FastSLAM** (Montemerlo et al., 2002) splits the problem in two. If we knew the robot's path, the
# landmarks would be independent of each other and each could be estimated by its own small
# Kalman filter. So FastSLAM *samples* paths with a particle filter and gives every particle its
# own map of small landmark EKFs:
#
# $$ p(x_{1:t}, m \mid z_{1:t}, u_{1:t}) \;=\; \underbrace{p(x_{1:t} \mid z_{1:t}, u_{1:t})}_{\text{particles}}
#    \;\prod_{n=1}^{N} \underbrace{p(m_n \mid x_{1:t}, z_{1:t})}_{\text{one 2D EKF per landmark and particle}} $$
#
# In this lesson the **data association is known**: every measurement says which landmark it belongs to.
#
# **Time: about 90 minutes for the graded part** (five functions, about 55 lines of code in all), plus
# 15 minutes for the three questions at the end. The "Going further" part is optional.
#
# ### How this notebook works
# You implement the heart of the algorithm, one function at a time: sampling the motion, the
# landmark EKF update with its likelihood, resampling, and the filter step that puts them together.
# Each step has
# 1. the **idea** and the key equations,
# 2. a **task**: a function with its signature and docstring; replace `raise NotImplementedError()` by your code,
#    or a **provided** cell (locked) with code you read and use: its text says what to look at,
# 3. a **self-check** cell that catches common mistakes (it prints `[ok]` when it is happy),
# 4. a **picture** of what the code does, and
# 5. a graded cell (the grader runs more checks there, with other inputs, after you submit).
#
# Run the cells from top to bottom. Do not rename the functions and do not delete or copy the
# graded cells. The kit gives you data loading, plotting and metrics (`sim.*`); the algorithm is yours.
# The notation below is written for arrays over all particles at once, but a plain Python loop over
# the particles (or landmarks) is just as correct and scores the same.
#
# ### Notation (Probabilistic Robotics)
# | symbol | meaning | array |
# |---|---|---|
# | $x = (x, y, \theta)$ | robot pose [m, m, rad] | `pose (M, 3)`, one row per particle |
# | $u = (\delta_{rot1}, \delta_{trans}, \delta_{rot2})$ | odometry increments | `u (3,)` |
# | $\alpha_1 \dots \alpha_4$ | motion noise parameters | `alpha (4,)` |
# | $z = (r, \phi)$ | range-bearing measurement [m, rad] | `z (K, 2)` |
# | $Q$ | measurement noise covariance | `Q (2, 2)` |
# | $\mu_n, \Sigma_n$ | landmark $n$'s mean and covariance, per particle | `mu (M, N, 2)`, `Sigma (M, N, 2, 2)` |
# | | whether a particle has mapped landmark $n$ | `exists (M, N)` bool |
# | $w$ | importance weights, kept as logarithms | `log_w (M,)` |
# | $H$, $K$ | measurement Jacobian, Kalman gain | |
# | $M$, $N$ | number of particles, of landmarks | |
#
# Particles are a group of arrays, not a list of objects: one NumPy operation updates all of them.

# %%
from typing import Callable

import numpy as np
import matplotlib.pyplot as plt
from IPython.display import HTML, display
from numpy.typing import ArrayLike, NDArray

from sim.course import checks
from sim.course.checks import lesson1 as checks1
from sim.animation import animate_run, make_frame
from sim.geometry import apply_motion, point_from_range_bearing, range_bearing, wrap_angle
from sim.linalg import inv2
from sim.log import Log, load_log
from sim.metrics import ate, map_error, particle_mean_cov
from sim.course.notebook import demo, grading
from sim.log import landmark_slots
from sim.course.lesson1_plots import plot_ekf_history, plot_initial_ellipses, plot_measurement_weights, plot_motion_cloud
from sim.plotting import legend_outside, new_figure, plot_estimate, plot_n_eff, plot_trajectory, plot_world

log = load_log("data/loop.npz")
print(f"{log.source}: {log.n_steps} steps, {log.n_observations} observations of {len(log.landmark_id)} landmarks")
print("alpha =", log.alpha, " Q = diag", np.diag(log.Q))

# %% [markdown]
# The recorded run: the true path (black), what the odometry alone says (dead reckoning, orange),
# and the landmarks. Dead reckoning drifts away: small errors in every step's rotation add up.

# %%
fig, ax = new_figure()
plot_world(ax, log)
plot_trajectory(ax, log.truth, label="truth", color="k")
plot_trajectory(ax, log.dead_reckoning(), label="dead reckoning", color="#E69F00", linestyle="--")
legend_outside(ax)
plt.show()

# %% [markdown]
# ## Step 1: Sampling the motion model
#
# Between two steps the odometry reports a rotation $\delta_{rot1}$ towards the new position, a
# translation $\delta_{trans}$ and a final rotation $\delta_{rot2}$. The real motion differs by noise
# that grows with the motion (Probabilistic Robotics, table 5.6):
#
# $$ \sigma_{rot1} = \sqrt{\alpha_1 \delta_{rot1}^2 + \alpha_2 \delta_{trans}^2}, \qquad
#    \sigma_{trans} = \sqrt{\alpha_3 \delta_{trans}^2 + \alpha_4 (\delta_{rot1}^2 + \delta_{rot2}^2)}, \qquad
#    \sigma_{rot2} = \sqrt{\alpha_1 \delta_{rot2}^2 + \alpha_2 \delta_{trans}^2} $$
#
# Sampling a particle's new pose: draw $\hat\delta = \delta + \varepsilon$ with
# $\varepsilon \sim \mathcal N(0, \sigma^2)$ for each of the three increments, **independently for every
# particle**, then move the particle by $\hat\delta$:
#
# $$ x' = x + \hat\delta_{trans} \cos(\theta + \hat\delta_{rot1}), \quad
#    y' = y + \hat\delta_{trans} \sin(\theta + \hat\delta_{rot1}), \quad
#    \theta' = \theta + \hat\delta_{rot1} + \hat\delta_{rot2} $$
#
# `sim.geometry.apply_motion(pose, u)` does this last part for you (it broadcasts: `u` may be `(M, 3)`).
# Draw random numbers only from the generator `rng` you are given (`rng.standard_normal(shape)`),
# never from `np.random.*`: that keeps runs reproducible.
#
# **Task 1a.** Implement `motion_std`. **Task 1b.** Implement `sample_motion`.

# %% kind="solution" grade_id="motion_std" source="solutions.models.motion_std"
# filled in at build time

# %% kind="selfcheck"
checks.run(checks1.check_motion_std, motion_std)

# %% kind="tests" grade_id="motion_std_values" points=1
# Graded: motion_std on random increments and noise parameters (1 point).

# %% kind="solution" grade_id="sample_motion" source="solutions.models.sample_motion"
# filled in at build time

# %% kind="selfcheck"
checks.run(checks1.check_sample_motion, sample_motion)

# %% [markdown]
# **Your particle cloud.** 300 particles start at the same pose and follow the first 150 odometry
# readings (15 s of driving) without any measurement. Watch the cloud spread with every step: while
# the robot drives straight, the rotation noise swings the particles sideways, much more than along
# the path.

# %%
with demo("sample_motion", sample_motion):
    rng = np.random.default_rng(0)
    cloud = np.tile(log.initial_pose, (300, 1))
    clouds = []
    for k in range(1, 151):
        cloud = sample_motion(cloud, log.u[k], log.alpha, rng)
        if k % 30 == 0:
            clouds.append((log.t[k] - log.t[0], cloud))
    fig, ax = new_figure(figsize=(8, 4))
    plot_motion_cloud(ax, log.truth[:151], clouds)
    ax.set_title("Motion model only: the uncertainty grows")
    plt.show()

# %% kind="tests" grade_id="sample_motion_distribution" points=1
# Graded: the samples follow the motion model: each particle moves by its own noisy u in its own frame,
# with the model's mean and spread (1 point).

# %% kind="tests" grade_id="sample_motion_independent" points=1
# Graded: all randomness from `rng` (reproducible, nothing from `np.random`), inputs unchanged (1 point).

# %% [markdown]
# ## Step 2: The measurement model and its Jacobians
#
# A landmark at $\mu = (\mu_x, \mu_y)$ seen from pose $x$ gives the predicted measurement
#
# $$ \hat z = h(x, \mu) = \begin{pmatrix} \sqrt{q} \\ \operatorname{atan2}(\delta_y, \delta_x) - \theta \end{pmatrix},
#    \qquad \delta = \mu - (x, y)^T,\quad q = \delta^T \delta , $$
#
# with the bearing wrapped to $[-\pi, \pi)$ (`sim.geometry.range_bearing` computes $h$). The EKF
# linearises $h$ around the current estimate, so it needs the Jacobians with respect to the landmark,
# $H_m = \partial h / \partial \mu$ (2x2), and with respect to the pose, $H_x = \partial h / \partial x$ (2x3):
#
# $$ H_m = \frac{1}{q}\begin{pmatrix} \sqrt{q}\,\delta_x & \sqrt{q}\,\delta_y \\ -\delta_y & \delta_x \end{pmatrix}, \qquad
#    H_x = \begin{pmatrix} -\sqrt{q}\,\delta_x / q & -\sqrt{q}\,\delta_y / q & 0 \\ \delta_y / q & -\delta_x / q & -1 \end{pmatrix} $$
#
# Row $i$ holds the derivatives of measurement component $i$ (range, then bearing).
#
# **Provided.** `measurement_jacobians` below is these two formulas, written so that it broadcasts
# (`pose[..., 0]`, not `pose[0]`): one call gives the Jacobians of all particles and landmarks.
# Read how $H_x$ reuses $H_m$: the pose enters $h$ through $\mu - (x, y)$, with the opposite sign.

# %% kind="provided" grade_id="provided_jacobians" source="solutions.models.measurement_jacobians"
# The measurement Jacobians H_m and H_x (provided).

# %% [markdown]
# **How good is the linearisation?** Move a landmark 4 m in front of the robot sideways and compare
# the true bearing with the first-order prediction $h(\mu) + H_m (m - \mu)$: close by, the tangent is
# good; far from the linearisation point it is not. This is why an EKF needs a good initial estimate.

# %%
with demo("measurement_jacobians", measurement_jacobians):
    pose0, mu0 = np.zeros(3), np.array([4.0, 0.0])
    side = np.linspace(-4, 4, 81)
    pts = mu0 + np.column_stack([np.zeros_like(side), side])
    H_m, _ = measurement_jacobians(pose0, mu0)
    linear = range_bearing(pose0, mu0) + (pts - mu0) @ H_m.T
    fig, ax = new_figure(figsize=(6, 3.5))
    ax.plot(side, range_bearing(pose0, pts)[:, 1], label="true bearing h(x, m)")
    ax.plot(side, linear[:, 1], "--", label="linearised at mu")
    ax.set_xlabel("sideways offset of the landmark [m]")
    ax.set_ylabel("bearing [rad]")
    legend_outside(ax, "below", ncol=2)
    plt.show()

# %% [markdown]
# ## Step 3: Initialising a landmark EKF
#
# The first time a particle sees a landmark it creates the landmark's EKF from the measurement,
# with the inverse measurement model $g$ (`sim.geometry.point_from_range_bearing`):
#
# $$ \mu = g(x, z) = \begin{pmatrix} x + r\cos(\theta + \phi) \\ y + r\sin(\theta + \phi) \end{pmatrix}, \qquad
#    \Sigma = H_m^{-1}\, Q\, H_m^{-T} \quad (H_m \text{ evaluated at the new } \mu) . $$
#
# The covariance maps the measurement noise from (range, bearing) into the map: a bearing error
# moves a far landmark more than a near one.
#
# **Provided.** `landmark_init` below is these two formulas. Read the covariance: `sim.linalg.inv2(A)`
# returns the inverses (and determinants) of a stack of 2x2 matrices, `np.swapaxes(A, -1, -2)`
# transposes a stack, and the result is symmetrised against round-off. You will use the same tools
# in the EKF update.

# %% kind="provided" grade_id="provided_landmark_init" source="solutions.models.landmark_init"
# Initialising a landmark EKF from its first measurement (provided).

# %% [markdown]
# **The initial ellipses** (2 sigma) for landmarks seen at 2, 4, 6 and 8 m: they grow with range. At 2 m
# the ellipse is round (0.05 rad of bearing noise is 0.1 m there, as much as the range noise); farther
# away it stretches across the line of sight, because the bearing noise dominates.

# %%
with demo("landmark_init", landmark_init):
    z = np.column_stack([[2.0, 4.0, 6.0, 8.0], [0.6, 0.2, -0.2, -0.6]])
    mu_new, Sigma_new = landmark_init(np.zeros(3), z, np.diag([0.1**2, 0.05**2]))
    fig, ax = new_figure(figsize=(7, 4.5))
    plot_initial_ellipses(ax, np.zeros(3), mu_new, Sigma_new)
    plt.show()

# %% [markdown]
# ## Step 4: Updating a landmark EKF
#
# When a particle sees a landmark again, its EKF fuses the measurement (the particle's pose is
# treated as known):
#
# $$ \hat z = h(x, \mu), \quad H = H_m(x, \mu), \quad S = H \Sigma H^T + Q, \quad K = \Sigma H^T S^{-1} $$
# $$ \mu' = \mu + K\,(z - \hat z), \qquad \Sigma' = (I - K H)\,\Sigma $$
#
# Two details matter in practice:
# * the bearing part of the **innovation** $z - \hat z$ must be wrapped to $[-\pi, \pi)$ (`wrap_angle`):
#   $+3.13$ and $-3.13$ rad are only 0.02 rad apart;
# * $\Sigma'$ must stay **symmetric** and positive definite. $(I - KH)\Sigma$ equals
#   $\Sigma - K S K^T$, which is symmetric by construction; round-off still creeps in, so symmetrise
#   with $\frac12(\Sigma' + \Sigma'^T)$.
#
# The same quantities give the particle's **importance weight factor**, the likelihood of the measurement:
#
# $$ w = \mathcal N(z;\ \hat z,\ S) = \frac{1}{2\pi\sqrt{\det S}} \exp\!\left(-\tfrac12 (z-\hat z)^T S^{-1} (z - \hat z)\right)
#    \quad\Rightarrow\quad \log w = -\tfrac12 d^2 - \tfrac12 \log\det S - \log 2\pi . $$
#
# We keep weights as logarithms: products of many small numbers underflow, sums of logs do not.
#
# The filter calls `ekf_update` for all particles and landmarks at once, with stacks `mu (M, K, 2)`,
# `Sigma (M, K, 2, 2)`, `pose (M, 1, 3)`, `z (1, K, 2)`. The matrix product `@` works on stacks
# (`A @ B` multiplies the last two axes), `np.swapaxes(A, -1, -2)` transposes, `K @ nu[..., None]`
# multiplies by a stack of vectors, and `sim.linalg.inv2` inverts; `measurement_jacobians` and
# `range_bearing` broadcast too. Code for one landmark written this way works for stacks unchanged.
# (A loop that updates one landmark at a time is fine too: broadcast `pose` and `z` to the stack's
# shape with `np.broadcast_to`, then loop over `np.ndindex(mu.shape[:-1])`.)
#
# **Task 2.** Implement `ekf_update`.

# %% kind="solution" grade_id="ekf_update" source="solutions.models.ekf_update"
# filled in at build time

# %% kind="selfcheck"
checks.run(checks1.check_ekf_update, ekf_update)

# %% [markdown]
# **Your EKF at work.** A robot with a perfectly known pose drives past a landmark and measures it
# every step (with noise). The ellipse (2 sigma) shrinks with every measurement.

# %%
with demo("ekf_update and landmark_init", ekf_update, landmark_init):
    rng = np.random.default_rng(3)
    Q_demo = np.diag([0.15**2, 0.04**2])
    m_true = np.array([4.0, 3.0])
    poses = np.column_stack([np.linspace(0, 8, 12), np.zeros(12), np.zeros(12)])
    z0 = range_bearing(poses[0], m_true) + rng.normal(0, [0.15, 0.04])
    mu_k, Sigma_k = landmark_init(poses[0], z0, Q_demo)
    history = [(mu_k, Sigma_k)]
    for p in poses[1:]:
        zk = range_bearing(p, m_true) + rng.normal(0, [0.15, 0.04])
        mu_k, Sigma_k, _ = ekf_update(mu_k, Sigma_k, p, zk, Q_demo)
        history.append((mu_k, Sigma_k))
    fig, axes = new_figure(1, 2, figsize=(11, 4))
    plot_ekf_history(axes, poses, m_true, history, (0, 1, 3, 11))
    plt.show()
    print("trace(Sigma) after 1, 2, 4, 12 measurements:", [round(float(np.trace(history[i][1])), 4) for i in (0, 1, 3, 11)])

# %% kind="tests" grade_id="ekf_update_mean" points=1
# Graded: the updated mean for random landmarks, poses and covariances; inputs unchanged (1 point).

# %% kind="tests" grade_id="ekf_update_cov" points=1
# Graded: the updated covariance is right, symmetric and positive definite (1 point).

# %% kind="tests" grade_id="ekf_update_likelihood" points=1
# Graded: the log-likelihood of the measurement (1 point).

# %% kind="tests" grade_id="ekf_update_wrap" points=1
# Graded: landmarks behind the robot, where bearings cross +-pi, are updated as the same landmarks
# in front would be (1 point).

# %% [markdown]
# ## Step 5: The measurement update of all particles
#
# In one step the robot observes $K$ landmarks. For every particle and every observed landmark:
# * if the particle has **not mapped** the landmark yet (`exists` is False), initialise it with
#   `landmark_init`. A first sighting says nothing about the pose: its weight factor is 1 (log 0);
# * otherwise **update** it with `ekf_update` and multiply the particle's weight by the likelihood.
#
# $$ \log w^{[m]} \mathrel{+}= \sum_{k \text{ mapped}} \log \mathcal N\big(z_k;\ \hat z_k^{[m]},\ S_k^{[m]}\big) $$
#
# **Provided.** `update_landmarks` below does this for all particles and observed landmarks at once,
# with *your* `ekf_update`. Read three things in it: `pose[:, None, :]` has shape `(M, 1, 3)` and
# broadcasts against `mu (M, K, 2)` and `z[None] (1, K, 2)`; the landmarks a particle has not mapped
# yet (`~exists`) are initialised with `landmark_init` from *that particle's* pose; and the weight
# factor sums the log-likelihoods of the mapped landmarks only (`np.where(exists, ll, 0.0)`). It
# returns new arrays and leaves its inputs as they were.

# %% kind="provided" grade_id="provided_update_landmarks" source="solutions.models.update_landmarks"
# The measurement update of all particles (provided).

# %% [markdown]
# **Which particles explain the measurement?** 1000 particles spread around the robot have all mapped
# one landmark at the same place; the robot now sees it again. Each particle's weight (colour and
# size) says how well its pose explains the measurement. Their headings differ (0.1 rad), more than
# the bearing noise, so the bearing says little about where a particle is; the range says a lot:
# the good particles lie along an arc at the measured range from the landmark, a banana.

# %%
with demo("update_landmarks", update_landmarks):
    rng = np.random.default_rng(4)
    M_demo = 1000
    P = np.column_stack([rng.normal(0, 0.5, (M_demo, 2)), rng.normal(0, 0.1, M_demo)])
    lm = np.array([[4.0, 1.0]])
    mu_d = np.tile(lm, (M_demo, 1, 1))
    Sigma_d = np.tile(np.eye(2) * 0.05**2, (M_demo, 1, 1, 1))
    z_d = range_bearing(np.zeros(3), lm)
    _, _, ll = update_landmarks(P, mu_d, Sigma_d, np.ones((M_demo, 1), bool), z_d, np.diag([0.05**2, 0.03**2]))
    fig, ax = new_figure(figsize=(7, 5))
    plot_measurement_weights(ax, P, np.exp(ll - ll.max()), lm[0], np.zeros(3), float(z_d[0, 0]))
    plt.show()

# %% [markdown]
# ## Step 6: Importance weights and the effective sample size
#
# Log-weights must be normalised so that $\sum_m w^{[m]} = 1$. Exponentiating directly underflows
# (`np.exp(-1000) == 0`), so use the **log-sum-exp** trick: with $c = \max_m \log w^{[m]}$,
#
# $$ \log \sum_m e^{\log w^{[m]}} = c + \log \sum_m e^{\log w^{[m]} - c} . $$
#
# The **effective sample size** measures how many particles really carry weight:
#
# $$ N_{\text{eff}} = \frac{1}{\sum_m (w^{[m]})^2} \qquad (M \text{ for equal weights, } 1 \text{ if one particle has all}). $$
#
# **Provided.** `normalize_log_weights` and `effective_sample_size` below are these two formulas.
# Read how the normaliser subtracts the largest log-weight before exponentiating, and what it
# returns when every weight is zero (all `-inf`): uniform weights, never NaN.
# `effective_sample_size` takes unnormalised log-weights.

# %% kind="provided" grade_id="provided_weights" source="solutions.models.normalize_log_weights solutions.models.effective_sample_size"
# Normalising log-weights and the effective sample size (provided).

# %% [markdown]
# **N_eff against weight spread.** The more the log-weights of 100 particles differ, the fewer
# particles matter.

# %%
with demo("effective_sample_size", effective_sample_size):
    rng = np.random.default_rng(5)
    spreads = np.linspace(0, 5, 26)
    ness = [effective_sample_size(rng.normal(0, s, 100)) for s in spreads]
    fig, ax = new_figure(figsize=(6, 3.5))
    ax.plot(spreads, ness, "o-")
    ax.set_xlabel("standard deviation of the log-weights")
    ax.set_ylabel("N_eff of 100 particles")
    plt.show()

# %% [markdown]
# ## Step 7: Low-variance resampling
#
# Resampling replaces the particle set by $M$ draws, with replacement, in proportion to the weights:
# unlikely particles die, likely ones are copied. **Low-variance (systematic) resampling** uses a single
# random number $r \sim U[0, 1/M)$ and $M$ equally spaced pointers $r + (i-1)/M$, $i = 1..M$, on the
# cumulative weights; particle $m$ is picked once for every pointer that falls into its interval.
# It is fast ($O(M)$), and each particle is picked $\lfloor M w^{[m]} \rfloor$ or $\lceil M w^{[m]} \rceil$ times:
# less randomness than $M$ independent draws.
#
# The function returns **indices**; the caller gathers (`pose[idx]`, `mu[idx]`, ...). Walking the
# pointers with a loop (Probabilistic Robotics, table 4.4) is fine; `np.cumsum` and `np.searchsorted`
# do the same walk without a Python loop.
#
# Resampling too often loses diversity (particle depletion); we resample only when
# $N_{\text{eff}} < M / 2$.
#
# **Task 3.** Implement `low_variance_resample`.

# %% kind="solution" grade_id="low_variance_resample" source="solutions.models.low_variance_resample"
# filled in at build time

# %% kind="selfcheck"
checks.run(checks1.check_low_variance_resample, low_variance_resample)

# %% [markdown]
# **Does your resampler follow the weights?** How often each of 10 particles is picked (bars) against
# $M w$ (dots).

# %%
with demo("low_variance_resample", low_variance_resample):
    rng = np.random.default_rng(6)
    w = rng.dirichlet(np.ones(10))
    idx = low_variance_resample(np.log(w), rng)
    fig, ax = new_figure(figsize=(6, 3.5))
    ax.bar(np.arange(10), np.bincount(idx, minlength=10), color="#56B4E9", label="times picked")
    ax.plot(np.arange(10), 10 * w, "ko", label="M w")
    ax.set_xlabel("particle")
    ax.set_ylabel("times picked")
    legend_outside(ax)
    plt.show()

# %% kind="tests" grade_id="resample_basic" points=1
# Graded: indices, equal weights, one particle, unnormalised log-weights (1 point).

# %% kind="tests" grade_id="resample_follows_weights" points=1
# Graded: over many draws, particles are picked in proportion to their weights (1 point).

# %% kind="tests" grade_id="resample_low_variance" points=1
# Graded: the low-variance property floor(M w) <= picks <= ceil(M w), increasing indices (1 point).

# %% [markdown]
# ## Step 8: The complete filter
#
# One FastSLAM 1.0 step, for the observations `z (K, 2)` of map slots `slots (K,)`:
# 1. sample every particle's new pose: `sample_motion`;
# 2. gather the observed landmarks (`mu[:, slots]`, ...), `update_landmarks`, and write them back;
#    they now exist in every particle's map;
# 3. multiply the weights by the likelihoods (**add** the log-likelihoods to `log_w`) and normalise;
# 4. compute $N_{\text{eff}}$; if $N_{\text{eff}} <$ `resample_threshold` $\cdot M$, resample:
#    gather pose **and** map with the same indices, and reset the weights to $1/M$.
#
# Return new arrays (copy `mu`, `Sigma`, `exists` before writing into them). The provided
# `update_landmarks`, `normalize_log_weights` and `effective_sample_size` do the work of steps 2 and 3.
#
# **Task 4.** Implement `fastslam_step`.

# %% kind="solution" grade_id="fastslam_step" source="solutions.models.fastslam_step"
# filled in at build time

# %% kind="selfcheck"
checks.run(checks1.check_fastslam_step, fastslam_step)

# %% [markdown]
# **Provided.** The loop `run_filter` below starts all particles at `log.initial_pose` with empty maps
# and runs *your* `fastslam_step` over the log. Read how it finds each step's observations
# (`landmark_slots(log)` gives the map slot of every observation, `-1`: skip it; the observations of
# step `k` are rows `log.obs_index[k]:log.obs_index[k + 1]` of `log.obs_z`), records the weighted
# mean pose after every step (`particle_mean_cov`) and calls `callback(k, pose, log_w, mu, Sigma, exists)`.
# The self-check after it runs your filter on the recorded run.

# %% kind="provided" grade_id="provided_run_filter" source="solutions.lesson1.run_filter"
# The filter's loop over a log (provided).

# %% kind="selfcheck"
checks.run(checks1.check_run_filter, run_filter, log=log)

# %% [markdown]
# **Your filter on the recorded run**, with 50 particles, against dead reckoning: the trajectory error
# (ATE, root mean square of the position error) and the map error of the best particle. (Skipped while
# grading: the grader runs your filter on other recordings.)

# %%
result = None
if not grading():
    with demo("run_filter (and everything it uses)", run_filter, fastslam_step):
        frames = []

        def record_frame(k, pose, log_w, mu, Sigma, exists):
            if k % 5 == 0 or k == log.n_steps - 1:
                frames.append(make_frame(k, pose, log_w, mu, Sigma, exists))

        result = run_filter(log, 50, np.random.default_rng(0), callback=record_frame)
        estimate, n_eff, (pose_T, log_w_T, mu_T, Sigma_T, exists_T) = result
        best = int(np.argmax(log_w_T))
        ids = log.landmark_id
        err = ate(estimate, log.truth)
        err_dr = ate(log.dead_reckoning(), log.truth)
        merr = map_error(mu_T[best][exists_T[best]], log.landmark_xy, ids[exists_T[best]], ids)
        print(f"trajectory error (ATE RMSE): your filter {err.rmse_xy:.3f} m, dead reckoning {err_dr.rmse_xy:.3f} m")
        print(f"map error of the best particle: {merr.rmse:.3f} m over {merr.n_matched} landmarks")
        fig, axes = new_figure(1, 2, figsize=(11, 5))
        plot_estimate(axes[0], log, estimate, mu_T[best][exists_T[best]], Sigma_T[best][exists_T[best]],
                      dead_reckoning=log.dead_reckoning(), title="FastSLAM 1.0 (your code)")
        plot_n_eff(axes[1], log.t - log.t[0], n_eff, 50, threshold=0.5)
        plt.show()

# %% [markdown]
# **The animation** of your run: the map with the best particle's landmarks, a close-up around the
# robot (its ellipses), the particle cloud with the true pose, and N_eff over the last seconds with
# the resampling steps. (Skipped while grading.)

# %%
if result is not None and not grading():
    display(HTML(animate_run(log, frames, every=2, title="your FastSLAM 1.0", n_eff=n_eff, resampled=n_eff < 0.5 * 50)))

# %% kind="tests" grade_id="step_weights" points=1
# Graded: fastslam_step's motion and weight update (1 point).

# %% kind="tests" grade_id="step_map" points=1
# Graded: fastslam_step's map update: the observed landmarks initialised or updated in every particle's
# map, the inputs unchanged (1 point).

# %% kind="tests" grade_id="step_resampling" points=1
# Graded: fastslam_step resamples when (and only when) N_eff is low, keeping each pose with its map (1 point).

# %% kind="tests" grade_id="filter_accuracy" points=2
# Graded: your fastslam_step (run by run_filter) on held-out recordings of the same world, with an accuracy bound (2 points).

# %% [markdown]
# ## Closing experiment: particles, noise and accuracy
#
# How many particles does the filter need, and what happens when its noise model is wrong? The
# cell below runs your filter with different numbers of particles, and with the measurement noise
# $Q$ the filter *assumes* scaled by a factor (the data stay the same). (Skipped while grading.)

# %%
if result is not None and not grading():
    from dataclasses import replace

    Ms, seeds = [1, 3, 10, 30, 60], [0, 1]
    ate_M = [[ate(run_filter(log, M, np.random.default_rng(s))[0], log.truth).rmse_xy for s in seeds] for M in Ms]
    scales = [0.1, 1.0, 10.0]
    ate_Q = [[ate(run_filter(replace(log, Q=log.Q * c), 30, np.random.default_rng(s))[0], log.truth).rmse_xy for s in seeds]
             for c in scales]
    fig, axes = new_figure(1, 2, figsize=(11, 4))
    axes[0].plot(Ms, np.mean(ate_M, axis=1), "o-")
    axes[0].set_xscale("log")
    axes[0].set_xlabel("particles M")
    axes[0].set_ylabel("ATE RMSE [m]")
    axes[1].bar([str(c) for c in scales], np.mean(ate_Q, axis=1), color="#56B4E9")
    axes[1].set_xlabel("assumed Q / true Q (30 particles)")
    axes[1].set_ylabel("ATE RMSE [m]")
    plt.show()

# %% [markdown]
# ## Questions (graded by hand)
#
# Answer briefly (two to four sentences each) in the cells below.
#
# **Q1.** Why can FastSLAM keep a separate small EKF for every landmark in every particle, instead of
# one big joint covariance over all landmarks as in EKF-SLAM? What does this buy?

# %% [markdown] kind="answer" grade_id="q1_factorisation" points=1
# Given the robot's whole path, the landmark estimates are conditionally independent (the only thing
# that couples them is the uncertain path). Each particle is one hypothesis of the path, so its
# landmarks can be estimated independently with 2x2 EKFs. This replaces the $O(N^2)$ joint covariance
# by $N$ small filters per particle, and also represents non-Gaussian, multi-modal path beliefs.

# %% [markdown]
# **Q2.** Why do we resample only when $N_{\text{eff}}$ falls below a threshold rather than in every
# step, and why low-variance resampling rather than $M$ independent draws?

# %% [markdown] kind="answer" grade_id="q2_resampling" points=1
# Every resampling step removes particles and duplicates others, losing diversity (particle depletion)
# and adding sampling noise even when the weights are nearly equal. Resampling only when N_eff is low
# keeps diversity while still discarding particles that no longer explain the data. Low-variance
# resampling picks each particle floor(M w) or ceil(M w) times with one random number, so it adds less
# randomness than M independent draws, keeps all particles when the weights are equal, and costs O(M).

# %% [markdown]
# **Q3.** Look at your closing experiment. What happens with very few particles, and what happens when
# the filter assumes a much too small or much too large $Q$? Explain why.

# %% [markdown] kind="answer" grade_id="q3_experiment" points=1
# With one particle there is nothing to select: the filter is the odometry plus its own sampled motion
# noise, a random walk that no measurement corrects, and here it ends up even worse than plain dead
# reckoning. Already three particles let the measurements choose the path, and the error falls to a
# small fraction of the drift; more particles keep improving it. A too small Q makes the weights
# extremely peaked: N_eff collapses and the filter resamples in almost every step, so a few particles
# take over (depletion) and the map is overconfident; it is no more accurate. A too large Q does not
# make the filter drift: the measurements still decide which particles survive, only with flatter
# weights (it rarely resamples), so the path stays as accurate (here even a little better, as more
# particles stay diverse), but its landmark covariances are far too large: the filter is underconfident.

# %% [markdown]
# ## Going further (optional, not graded)
#
# * If you wrote a loop over particles anywhere, write the function again with array operations
#   over all particles at once and time both on 1000 particles (`%timeit`). Where does the loop cost
#   the most?
# * Read the provided `update_landmarks`: why does it initialise the new landmarks *before* calling
#   `ekf_update` on all of them, and then overwrite the new ones again?
# * Lesson 2 makes resampling cheap for large maps: copying `mu[idx]` costs $O(MN)$. How much of a
#   step's time is that copy here (`%timeit` on `fastslam_step` with 100 and 1000 landmarks)?
