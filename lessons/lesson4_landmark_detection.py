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
# # Lesson 4: Landmark detection (from raw lidar scans to landmarks, and SLAM from raw data)
#
# **Time:** about 90 minutes for the graded part (four functions, about 50 lines of code in all); the
# "Going further" part at the end is optional.
#
# Until now the landmarks arrived as clean range-bearing measurements from an idealised sensor. A real
# robot sees a **lidar scan**: 360 ranges, one per degree, of whatever the beams hit: walls, boxes,
# posts, with noise. This lesson closes the loop. You write a **detector** that turns every scan into
# landmark observations with a noise estimate, and then run FastSLAM with unknown data association
# (lesson 3) on your own detections.
#
# The detector is a chain of small functions. You write the four that carry its ideas (**Tasks 1 to
# 4**); the rest is provided in locked cells, with a note on what to read in it:
# 1. **segmentation**: where does the scan break? (`find_breaks`, Task 1); the segments themselves
#    (`segment_scan`, provided);
# 2. **circle fitting**: an algebraic fit (`fit_circle_kasa`, Task 2), refined geometrically by
#    Gauss-Newton (`refine_circle`, provided);
# 3. **post or not**: walls, box corners, poor fits and implausible circles are no posts
#    (`classify_segment`, Task 3); pieces too small, too large or hidden are screened out before any
#    fit (`screen_segments`, provided);
# 4. **the measurement**: the centre as range and bearing, with its covariance (`circle_measurement`, Task 4);
# 5. **the detector** over a whole scan (`detect`, provided): it chains your functions.
#
# These are the functions of the kit's own detector: it calls the same ones on many segments of many
# scans at once (a padded batch, with a `mask` of the real points), and in this notebook you call them
# on one segment at a time (`mask=None`). A plain loop (over beams, arcs or centres) is a correct
# answer wherever the reference uses array operations.
#
# Then you measure it (precision and recall against the ground truth, as a function of range) and
# drive SLAM with it.
#
# ### Notation (as in lessons 1 and 3, plus)
# | symbol | meaning | array |
# |---|---|---|
# | $r_i$, $\phi_i$ | range and angle of beam $i$ | `ranges (B,)`, `angles (B,)` |
# | $p_i = r_i (\cos\phi_i, \sin\phi_i)$ | the beam's end point, robot frame | `points (B, 2)` |
# | $\sigma$ | range noise of the lidar (2 cm) | `sigma` |
# | $[s, e)$ | a segment: beams $s, \dots, e-1$ (modulo $B$) | `segments (K, 2)` |
# | $c$, $R$ | a circle's centre and radius | `centre (2,)`, `radius` |
# | $z = (r, b)$, $Q$ | a detection's range, bearing and covariance | `z (K, 2)`, `Q (K, 2, 2)` |

# %%
import numpy as np
import matplotlib.pyplot as plt
from dataclasses import asdict, dataclass
from typing import Callable

from numpy.typing import ArrayLike, NDArray
from scipy.optimize import linear_sum_assignment

from sim.course import checks
from sim.course.checks import lesson4 as checks4
from sim.geometry import apply_motion, point_from_range_bearing, range_bearing, wrap_angle
from sim.linalg import inv2
from sim.log import UNKNOWN_ID, Log, load_log, make_log
from sim.metrics import ate, format_detection_table, log_detection_metrics, map_error, particle_mean_cov
from sim.course.notebook import demo, grading
from sim.plotting import new_figure, plot_estimate
from sim.course.detection_plots import (plot_circle_fits, plot_detection_quality, plot_detections, plot_scan_views,
                                        plot_segments)

NEW = -1  # the association of an observation that starts a new landmark

log = load_log("data/lidar.npz")
scans = log.scans
print(f"{log.source}: {log.n_steps} steps, {scans.ranges.shape[0]} scans of {scans.angles.size} beams, "
      f"range noise {100 * scans.sigma:g} cm, {len(log.landmark_id)} posts")

# %% [markdown]
# ## What a scan looks like
#
# The lidar world is a walled yard with inner walls, boxes, and posts of radius 0.1, 0.2 and 0.3 m.
# The recording knows what every beam hit (`scans.hit_id`: a post's id, `-2` for a wall or box, `-3`
# for nothing); the detector does **not** get this, we use it to draw and to score. Left: one scan
# placed with the true pose, coloured by what each beam hit. Right: the same scan in the robot frame
# as the detector sees it, range against beam angle; posts are the short dips.

# %%
k = 120
pose_k = log.truth[scans.step[k]]
fig, axes = new_figure(1, 2, figsize=(13, 5))
plot_scan_views(axes, log, scans, k)
plt.show()

# %% [markdown]
# ### The detector's settings, and two helpers (provided)
#
# `DetectorConfig` holds every threshold of the detector; read its docstring, the defaults suit this
# world. `scan_points` turns ranges into points, `is_full_turn` tells whether the scan is a ring.

# %% kind="provided" grade_id="provided_config" source="solutions.detection.config.check_prior solutions.detection.config.DetectorConfig solutions.detection.segments.scan_points solutions.detection.segments.is_full_turn"
# The detector's configuration and helpers (provided).

# %%
config = DetectorConfig()
sigma = float(scans.sigma)
print(config)

# %% [markdown]
# ## Step 1: Segmentation at range jumps
#
# Neighbouring beams that hit the same object have similar ranges; between a post and the wall behind
# it the range **jumps**. So we cut the scan between beams $i$ and $i+1$ when
#
# $$ |r_{i+1} - r_i| > j_{abs} + j_{rel} \min(r_i, r_{i+1}) , $$
#
# and wherever a beam has no return ($r = \infty$). The threshold grows with range because the gap
# between neighbouring beams does: one degree is 1.7 cm at 1 m and 17 cm at 10 m, so a curved or
# slanted surface makes larger steps far away.
#
# **A full turn is a ring.** This lidar covers 360 degrees: beam $B-1$ neighbours beam 0. A post right
# behind the robot is hit by the last and the first beams: its segment runs **across the seam**,
# written $[s, e)$ with $e > B$ (beams $s, \dots, e-1$ modulo $B$).
#
# **Task 1.** Implement `find_breaks`: a bool array whose element $i$ says whether beams $i$ and
# $i+1$ (modulo $B$) are in different segments. For a scan that is not a ring the last element is
# always `True`. It should work for one scan `(B,)` and a stack `(S, B)` (work along `axis=-1`, or loop
# over the beams with `[..., i]`).

# %% kind="solution" grade_id="find_breaks" source="solutions.detection.segments.find_breaks"
# filled in at build time

# %% kind="selfcheck"
checks.run(checks4.check_find_breaks, find_breaks, config=config)

# %% [markdown]
# **The segments (provided).** `segment_scan` turns your breaks into segments `[start, stop)`, sorted by
# start, `0 <= start < B`, no segment for a beam without a return. Read how it handles the ring: it walks
# the beams starting right after the last break, so every segment ends at a break and the one across the
# seam gets `stop > B`.

# %% kind="provided" grade_id="provided_segments" source="solutions.detection.segments.segment_scan"
# Cutting a scan into segments at your breaks (provided).

# %% [markdown]
# **Your segments.** The scan from above in the robot frame, every segment in its own colour; grey
# crosses are beams in segments of fewer than 3 points.

# %%
with demo("find_breaks", segment_scan, find_breaks):
    pts = scan_points(scans.angles, scans.ranges[k])
    segs = segment_scan(scans.ranges[k], config, circular=True)
    fig, ax = new_figure(figsize=(7, 6))
    plot_segments(ax, pts, segs)
    plt.show()

# %% kind="tests" grade_id="segments_breaks" points=1
# Graded: breaks at range jumps, with the threshold growing with range, on random scans and stacks of them (1 point).

# %% kind="tests" grade_id="segments_ring" points=1
# Graded: missing returns, and the seam of a full turn or the end of a scan that is not a ring (1 point).

# %% [markdown]
# ## Step 2: Fitting a circle
#
# A post's segment is an arc: a few points of a circle with unknown centre $c = (a, b)$ and radius
# $R$. The **geometric** fit minimises the distances of the points from the circle,
# $\sum_i (\lVert p_i - c\rVert - R)^2$: nonlinear, so it needs iterations and a start.
#
# **The algebraic fit (Kasa).** Expand the circle equation $(x-a)^2 + (y-b)^2 = R^2$:
#
# $$ x^2 + y^2 = 2a\,x + 2b\,y + k, \qquad k = R^2 - a^2 - b^2 . $$
#
# This is **linear** in the unknowns $(2a, 2b, k)$: one row $[x_i, y_i, 1]$ per point, right-hand
# side $x_i^2 + y_i^2$, solved by linear least squares. Then $c = (a, b)$ and $R = \sqrt{k + a^2 + b^2}$.
# For points exactly on a circle it is exact. Subtract the points' centroid first (and add it back to
# the centre): the numbers stay small and the system well conditioned.
#
# **Where it fails.** Least squares on the circle equation does not minimise the geometric distance:
# the algebraic residual $x^2 + y^2 - 2ax - 2by - k$ of a point at distance $d$ from the circle is
# about $2Rd$, so the fit prefers **small** circles, and on a short arc with noise (a far post, hit by
# a few beams) it underestimates the radius and pulls the centre towards the points. It is a very good
# **start** for the geometric fit.
#
# **Task 2.** Implement `fit_circle_kasa` for one arc `(n, 2)` or a stack of arcs `(..., n, 2)`.
# `np.linalg.pinv(A) @ rhs[..., None]` solves stacked least squares problems (or loop over the arcs of a
# stack and solve each with `np.linalg.lstsq`). The kit's detector calls
# it on a padded stack of arcs with a `mask` of the real points: give each point the weight
# $w_i$ (1 for a real point, 0 for padding; all 1 without a mask) in the centroid and in the rows of
# the system, and the padding drops out. Here you only call it without a mask.

# %% kind="solution" grade_id="fit_circle_kasa" source="solutions.detection.fits.fit_circle_kasa"
# filled in at build time

# %% kind="selfcheck"
checks.run(checks4.check_fit_circle_kasa, fit_circle_kasa)

# %% kind="tests" grade_id="kasa_exact" points=1
# Graded: exact circles from noise-free arcs of random circles, alone and stacked (1 point).

# %% kind="tests" grade_id="kasa_noisy" points=1
# Graded: noisy arcs: the centre within a bound of the truth (1 point).

# %% [markdown]
# **The geometric refinement (provided).** `refine_circle` (in the next provided cell) is Gauss-Newton
# on $\theta = (c_x, c_y, R)$. The residuals $d_i = \lVert p_i - c\rVert - R$ have the Jacobian rows
# $J_i = [-(p_i - c)^T/\lVert p_i - c\rVert,\ -1]$; each step solves $A\,\delta = -g$ with
#
# $$ A = \frac{J^T J}{\sigma^2} + P, \qquad g = \frac{J^T d}{\sigma^2} + P\,(\theta - \theta_0) , $$
#
# where the **prior** $P$ on the radius has the single entry $1/s_R^2$ for $R$ (mean $R_0$): a post
# hit by three beams barely shows its curvature, and without the prior its radius, and with it the
# centre, can be anything. It returns $A$ at the solution (the information of $\theta$: $A^{-1}$ is its
# covariance) and the sum of the squared residuals (without the prior). As in Task 2, `mask` weights
# the points of a padded batch (multiply the residuals and the Jacobian rows by $w_i$), and `...`
# indexing makes one function serve one arc and a stack. A prior with $s_R = 0$ means the radius is
# known: then only the centre is fitted ($\theta = c$, $A$ is $2 \times 2$). Read in it how the
# Jacobian rows and the prior make up $A$ and $g$.
#
# **The fits chained (provided).** `fit_circle` fits the circle of a segment: an algebraic fit,
# refined by `refine_circle` with the radius prior; if the algebraic circle is implausible (an arc
# too short to show its curvature) the refinement starts from the prior's radius behind the points
# instead. It returns a `CircleFit` (centre, radius, the centre's covariance `cov` from $A$, rss).
# The algebraic start is Taubin's fit (`fit_circle_taubin`, provided; it is not biased towards small
# circles) unless you ask for yours with `algebraic="kasa"`. `fit_segment` is `fit_circle` with the
# detector's settings. The cell also holds two helpers of step 3: `fit_line` (the total least squares
# line and its residual sum of squares) and `fit_corner` (two lines meeting at a corner).

# %% kind="provided" grade_id="provided_shapes" source="solutions.detection.fits._weights solutions.detection.fits._gram solutions.detection.fits._centred solutions.detection.fits._scatter solutions.detection.fits._line_rss solutions.detection.fits.fit_line solutions.detection.fits.fit_corner solutions.detection.fits._corner_pieces solutions.detection.fits.fit_circle_taubin solutions.detection.fits.refine_circle solutions.detection.fits.CircleFit solutions.detection.fits.fit_circle solutions.detection.fits._range_noise_information solutions.detection.detector.fit_segment"
# Line, corner and circle fits, the geometric refinement, and the circle of a segment as the detector fits it (provided).

# %% [markdown]
# **Kasa against the geometric fit.** 300 noisy scans of a post of radius 0.2 m at 4 m, hit by 5 beams
# (2 cm range noise): the algebraic fit's radius is biased low, and its centre scatters more along the
# beam and is pulled towards the sensor (towards the points); the geometric fit with the prior is
# centred on the truth.

# %%
with demo("fit_circle_kasa", fit_circle_kasa):
    rng = np.random.default_rng(3)
    true_c, true_R = np.array([4.0, 0.0]), 0.2
    r_exact, _ = checks4.cast_scan([(*true_c, true_R)])
    on = np.flatnonzero(np.isfinite(r_exact))
    fits = []
    for _ in range(300):
        rr = r_exact[on] + sigma * rng.standard_normal(on.size)
        p = scan_points(scans.angles[on], rr)
        c0, R0 = fit_circle_kasa(p)
        fit = fit_circle(p, sigma=sigma, radius_prior=config.radius_prior, algebraic="kasa")
        fits.append((*c0, R0, *fit.centre, fit.radius))
    fits = np.array(fits)
    fig, axes = new_figure(1, 2, figsize=(11, 4))
    plot_circle_fits(axes, fits, true_c, true_R, on.size)
    plt.show()
    print(f"median radius: Kasa {np.median(fits[:, 2]):.3f} m, geometric {np.median(fits[:, 5]):.3f} m (true {true_R} m)")

# %% [markdown]
# ## Step 3: Rejecting walls and box corners
#
# Most segments are no posts. Three rules need no circle, so the detector does not fit one to the
# segments they reject (`screen_segments`, provided below). A segment is rejected when
# * it has **too few points** (fewer than `min_points`: a circle has three parameters);
# * it is **too large**: its end points are farther apart than `max_diameter` (a wall, a box face);
# * it is **hidden**: nearer beams stand right next to both of its ends (`reject_hidden`), as for a
#   piece of wall seen between two posts; a post stands in front of its background.
#
# The others need the segment's circle. A segment is rejected when
# * it is **straight**: a line fits it about as well as the circle. With the residual sums of squares
#   $S_{line}$ (total least squares line, `fit_line`) and $S_{circle}$, the circle must win by
#   `straight_chi2` noise variances: reject if $S_{line} - S_{circle} < $ `straight_chi2` $\sigma^2$
#   (and if there is no circle: `nan`);
# * it is a **corner**: two lines meeting at the point farthest from the chord fit much better
#   (`fit_corner`; only where both pieces have at least 2 points): reject if
#   $S_{circle} - S_{corner} > $ `corner_chi2` $\sigma^2$;
# * the circle fits poorly ($S_{circle} > $ `max_fit_rms`$^2 \sigma^2 n$), its radius is outside
#   [`min_radius`, `max_radius`], its centre is **in front** of the points (not farther from the
#   sensor than their mean range: we see a post's near side), or it is beyond `max_range`.
#
# The line and corner fits (`fit_line`, `fit_corner`) are provided above.

# %% kind="provided" grade_id="provided_screen" source="solutions.detection.segments.with_scan_index solutions.detection.rules.screen_segments"
# The rules that need no circle (provided).

# %% [markdown]
# **Task 3.** Implement `classify_segment`: `""` for a post, otherwise the name of the first rule
# (in the order above) that rejects the segment: `"straight"`, `"corner"`, `"poor_fit"`, `"radius"`,
# `"in_front"`, `"too_far"`. For one segment return a `str`. (`np.select` picks, element by element,
# the first condition that holds: with a `mask` the same code classifies a padded batch, as the kit's
# detector does. For one segment a chain of `if` statements, one per rule, is just as right.)

# %% kind="solution" grade_id="classify_segment" source="solutions.detection.rules.classify_segment"
# filled in at build time

# %% kind="selfcheck"
checks.run(checks4.check_classify_segment, classify_segment, config=config,
           fit=lambda p: fit_segment(p, config, checks4.SIGMA))

# %% kind="tests" grade_id="reject_walls" points=1
# Graded: walls seen at many distances and angles are rejected (1 point).

# %% kind="tests" grade_id="reject_corners" points=1
# Graded: box corners and small boxes are rejected (1 point).

# %% kind="tests" grade_id="accept_posts" points=1
# Graded: posts of every radius, near and far, also partly occluded, are accepted (1 point).

# %% [markdown]
# ## Step 4: The measurement and its noise
#
# FastSLAM wants range and bearing: $z = h(c) = (\lVert c\rVert,\ \operatorname{atan2}(c_y, c_x))$.
# The centre's covariance $P$ (from `refine_circle`) becomes $Q = G P G^T$ with the Jacobian
#
# $$ G = \frac{\partial (r, b)}{\partial (x, y)} = \begin{pmatrix} x/r & y/r \\ -y/r^2 & x/r^2 \end{pmatrix} . $$
#
# **Task 4.** Implement `circle_measurement` for stacks of centres `(..., 2)` and covariances
# `(..., 2, 2)`; wrap the bearing with `wrap_angle` (array operations, or a loop over the centres).

# %% kind="solution" grade_id="circle_measurement" source="solutions.detection.fits.circle_measurement"
# filled in at build time

# %% kind="selfcheck"
checks.run(checks4.check_circle_measurement, circle_measurement)

# %% kind="tests" grade_id="measurement_values" points=1
# Graded: range and bearing of random centres around the robot (1 point).

# %% kind="tests" grade_id="measurement_cov" points=1
# Graded: the covariance propagated with the Jacobian (1 point).

# %% [markdown]
# ## Step 5: The detector (provided)
#
# `detect` chains your functions over one scan: it segments the scan (`segment_scan` with your
# `find_breaks`, `is_full_turn` for `circular`), screens the segments (`screen_segments`: no need to fit
# a wall), takes every other segment's points (`scan_points`; a segment across the seam takes beams
# modulo $B$), fits its circle with `fit_segment`, asks your `classify_segment`, and turns every post into
# a measurement with your `circle_measurement`. It returns `z (K, 2)`, `Q (K, 2, 2)`, `radius (K,)`,
# `segments (K, 2)`. Read it: it is the whole detector in 18 lines. The self-check below runs it, and
# so all your functions together, on a noise-free scan.

# %% kind="provided" grade_id="provided_detect" source="solutions.detection.detector.detect"
# The detector over one scan, with your functions (provided).

# %% kind="selfcheck"
checks.run(checks4.check_detect, detect, config=config)

# %% [markdown]
# **Your detections** in the scan from above (world frame, true pose): crosses at the detected centres,
# circles of the fitted radius, with the true posts for comparison.

# %%
with demo("detect", detect):
    z_k, Q_k, rad_k, seg_k = detect(scans.angles, scans.ranges[k], config, sigma=sigma)
    fig, ax = new_figure(figsize=(8, 6))
    plot_detections(ax, log, pose_k, scans.angles, scans.ranges[k], scans.hit_id[k], z_k, rad_k)
    plt.show()

# %% [markdown]
# ## How good is your detector?
#
# The provided `detect_log(log, config, detector=detect)` runs a detector over every scan of the log
# and returns a log whose observations are the detections (ids unknown); without `detector` it runs
# the kit's vectorised `detect_scans`, which is not part of this notebook.
# `sim.metrics.log_detection_metrics` scores them against the ground truth: a detection is correct if
# most beams of its segment hit one post and its centre is within 0.5 m of that post's true position;
# **precision** is the share of correct detections, **recall** the share of the posts hit by at least
# 3 beams within 8 m that were found.
# The **NEES** $\nu^T Q^{-1} \nu$ of the correct detections (against the true positions) tells whether
# the covariances are honest: about 2 (two degrees of freedom) if they are.

# %% kind="provided" grade_id="provided_log" source="solutions.detection.logs.detect_log"
# Your detector over a whole log (provided).

# %% kind="tests" grade_id="detect_heldout" points=2
# Graded (task 3): `detect_log` with the detector above and your classify_segment on a held-out recording of the lidar world: precision and recall (2 points).

# %%
detected = None
if not grading():  # skipped while grading: your detector is scored on other recordings there
    with demo("detect", detect, seconds=60):
        detected = detect_log(log, config, detector=detect)
        m = log_detection_metrics(detected)
        print(format_detection_table(m, title=f"your detector: {detected.n_observations} detections in {scans.ranges.shape[0]} scans"))
        fig, axes = new_figure(1, 2, figsize=(11, 4))
        plot_detection_quality(axes, m.bins, m.bin_precision, m.bin_recall, m.errors, m.median_error)
        plt.show()

# %% [markdown]
# **Estimating the noise.** Is $Q$ right? One post at 4 m, scanned 500 times with fresh range noise:
# the spread of your detections against the $Q$ your detector reported. $A^{-1}$ from
# `refine_circle` assumes every point is off the circle by the full range noise; near the post's edges
# the beams graze it, and there a range error moves the point mostly *along* the circle. `fit_circle`
# accounts for that (its `range_noise`): with an honest $Q$ the mean NEES is about 2.

# %%
if detected is not None:
    rng = np.random.default_rng(11)
    r_exact, _ = checks4.cast_scan([(4.0, 1.0, 0.2)])
    zs, Qs = [], []
    for _ in range(500):
        rr = np.where(np.isfinite(r_exact), r_exact + sigma * rng.standard_normal(r_exact.shape), np.inf)
        z_, Q_, _, _ = detect(scans.angles, rr, config, sigma=sigma)
        if len(z_) == 1:
            zs.append(z_[0])
            Qs.append(Q_[0])
    zs, Qs = np.array(zs), np.array(Qs)
    emp = np.cov(zs.T)
    print(f"{len(zs)} of 500 scans with one detection")
    print(f"range std: measured {100 * np.sqrt(emp[0, 0]):.2f} cm, reported {100 * np.sqrt(np.mean(Qs[:, 0, 0])):.2f} cm")
    print(f"bearing std: measured {np.degrees(np.sqrt(emp[1, 1])):.3f} deg, reported {np.degrees(np.sqrt(np.mean(Qs[:, 1, 1]))):.3f} deg")
    nu = zs - range_bearing(np.zeros(3), np.array([4.0, 1.0]))
    print(f"mean NEES against the true centre: {np.mean(np.einsum('ni,nij,nj->n', nu, np.linalg.inv(Qs), nu)):.2f} (2 if Q is exact)")

# %% [markdown]
# ## SLAM from raw sensor data
#
# Now the whole chain: your detections, without ids, into FastSLAM with unknown data association.
# Lesson 3's filter is provided below (lesson 1's pieces, the association and the loop), so that
# everything works even if lesson 3 had a bug. We compare two runs on the same drive:
# * the **idealised landmark sensor** of lessons 1 to 3 (range and bearing of every post in view, 10 cm
#   and 1 degree of noise), its ids ignored;
# * **your detector** on the lidar scans, with the median of its covariances as $Q$.

# %% kind="provided" grade_id="provided_lesson1" source="solutions.models.motion_std solutions.models.sample_motion solutions.models.measurement_jacobians solutions.models.measurement_model solutions.models.innovation solutions.models.mahalanobis2 solutions.models.landmark_init solutions.models.ekf_update solutions.models.update_landmarks solutions.models.normalize_log_weights solutions.models.effective_sample_size solutions.models.low_variance_resample"
# Lesson 1's reference functions (provided).

# %% kind="provided" grade_id="provided_lesson3" source="solutions.association.chi2_gate solutions.association.AssociationConfig solutions.association.ExistenceConfig solutions.lesson3.make_room solutions.association.association_log_likelihoods solutions.association.associate solutions.association.update_existence solutions.lesson3.fastslam_step_unknown solutions.lesson3.run_filter"
# Lesson 3's filter with unknown data association (provided).

# %%
runs = {}
if detected is not None and not grading():
    da, existence = AssociationConfig(), ExistenceConfig()
    for name, L in (("idealised landmark sensor", log), ("your detector", detected)):
        est, n_eff, (pose_T, log_w_T, mu_T, Sigma_T, exists_T, odds_T), assoc = run_filter(
            L, 15, np.random.default_rng(0), da, existence)
        best = int(np.argmax(log_w_T))
        confident = exists_T[best] & (odds_T[best] >= existence.confirm)
        me = map_error(mu_T[best][confident], log.landmark_xy, max_distance=1.0)
        runs[name] = (est, mu_T[best][confident], Sigma_T[best][confident])
        print(f"{name:<26} trajectory error {ate(est, log.truth).rmse_xy:.3f} m, map: {confident.sum()} landmarks, "
              f"{me.n_matched} matched within 1 m, error {me.rmse:.3f} m")
    print(f"{'dead reckoning':<26} trajectory error {ate(log.dead_reckoning(), log.truth).rmse_xy:.3f} m")
    fig, axes = new_figure(1, 2, figsize=(13, 5))
    for ax, (name, (est, mu_b, Sig_b)) in zip(axes, runs.items()):
        plot_estimate(ax, log, est, mu_b, Sig_b, dead_reckoning=log.dead_reckoning(), title=name)
    plt.show()

# %% [markdown]
# ## Questions (graded by hand)
#
# Answer briefly (two to four sentences each) in the cells below.
#
# **Q1.** Why does the algebraic (Kasa) fit work at all, and where does it fail? Why do we still use it?

# %% [markdown] kind="answer" grade_id="q1_algebraic_fit" points=1
# The circle equation is linear in $(2a, 2b, R^2 - a^2 - b^2)$, so the fit is one linear least squares
# problem: no start and no iterations, and exact for points on a circle. But it minimises the algebraic
# residual, about $2R$ times the geometric distance, which favours small circles: on short, noisy arcs
# (far posts hit by few beams) the radius is biased low and the centre pulled towards the points. On a
# straight segment the system is singular (no circle fits a line), and with noise the radius is whatever
# the noise suggests (on a 0.6 m piece of wall with 2 cm of noise anything from 0.2 to 0.8 m), so the
# fit alone cannot tell a wall from a post: the line test does. It is a cheap, good start for the
# geometric Gauss-Newton fit, which then needs only a few iterations (after 4 it is within a millimetre
# of the converged centre in 95% of the demo's fits).

# %% [markdown]
# **Q2.** Why does the segmentation threshold grow with range, and what goes wrong with a fixed
# threshold that is too small or too large?

# %% [markdown] kind="answer" grade_id="q2_threshold" points=1
# Neighbouring beams are one degree apart, so their end points are farther apart far away: the range
# step between neighbouring beams on a slanted wall or across a post grows with range. A fixed small
# threshold (0.1 m) cuts far walls and posts into many more pieces: pieces of wall pass for small posts
# and far posts are cut up or lost, so precision and recall both fall, most beyond 4 m. A fixed large one
# (1.5 m) merges a post with the wall or post behind it; the merged segment is no arc of a post and is
# rejected, so posts are missed (recall falls) while precision stays high.

# %% [markdown]
# **Q3.** Compare SLAM on your detections with SLAM on the idealised sensor: trajectory, map, and the
# number of landmarks. What does the detector do better, and what worse?

# %% [markdown] kind="answer" grade_id="q3_raw_data" points=1
# The detections are far more precise (a median centre error of 2 to 3 cm, against 10 cm and 1 degree
# of noise for the idealised sensor), so the trajectory and the map are better: here about half the
# error. But the detector sees fewer posts: only when a post is hit by enough beams and not hidden, and
# less often far away, so it makes fewer observations and its map has fewer landmarks; and a few of its
# detections (about 2%) are pieces of walls or boxes that the association and the existence estimate
# must absorb. Its noise is not the same for every detection (the range standard deviation varies by a
# factor of 5 between the 10% most and least precise), while the filter uses one Q, the median.

# %% [markdown]
# ## Going further (optional, not graded)
#
# * **Vectorise.** The kit's `detect_scans` runs your four functions on a padded batch of all segments of
#   many scans at once: every function takes a `mask` of the real points. Make your `classify_segment`
#   and `fit_circle_kasa` work on a batch `(K, L, 2)` with a mask (weights 0 for padding), compare them
#   with your one-segment versions, and time `detect_log(log, config)` against
#   `detect_log(log, config, detector=detect)`.
# * **Thresholds.** Run `detect_log` with a fixed jump threshold (`dataclasses.replace(config,
#   jump_abs=0.1, jump_rel=0.0)`, then `jump_abs=1.5`) and compare precision and recall per range bin with the
#   defaults (your answer to Q2).
# * **The refinement.** Write `refine_circle` yourself from the equations of Step 2 and compare it with
#   the provided one on the demo's arcs.
