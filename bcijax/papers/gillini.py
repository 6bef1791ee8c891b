"""Seed 000's data (G. Gillini et al., "An Assistive Shared Control Architecture for a Robotic Arm Using
EEG-Based BCI with Motor Imagery") and the defaults of the ``gillini-*`` pick-and-place studies.

Every value quoted from the seed names its place there; the values the seed does not give (positions,
sizes, study sizes) are marked as estimates or study choices. Positions are metres in the Kinova base
frame (the frame of bcijax's Jaco2 model); quaternions as printed are ROS ``(x, y, z, w)``.
"""

from __future__ import annotations

import numpy as np

#: The three predefined orientations of section III.C, as printed (ROS order (x, y, z, w), base frame):
#: user 2-D control, the grasping task in user 1-D control, the releasing task on a ROA.
QUAT_XYZW: dict[str, tuple[float, float, float, float]] = {
    "user_2d": (-0.5, 0.5, 0.5, -0.5),
    "grasp": (-0.7071, 0.0, 0.7071, 0.0),
    "release": (-0.5, 0.5, 0.5, 0.5),
}

#: Table I: execution times (s) of the 10 runs with and without the filters; None = failed (over 120 s).
TABLE1_TIMES_S: dict[str, tuple[int | None, ...]] = {
    "cascade": (80, 85, 87, 82, 79, 77, 80, 77, 75, 78),
    "argmax": (110, 115, None, 108, None, 112, 113, None, 117, None),
}
#: Section III.C: a run fails when the execution time exceeds 120 s.
TIME_LIMIT_S = 120.0

#: The experiment's task sequence (section III.C): grasp the bottle, place it on the first ROA, regrasp it
#: there, place it on the second ROA. Pairs of (task kind, where).
TASK_SEQUENCE: tuple[tuple[str, str], ...] = (
    ("grasp", "bottle"),
    ("release", "roa1"),
    ("grasp", "roa1"),
    ("release", "roa2"),
)

# --- the scene (estimates: the seed gives no coordinates; these are the jaco2_table scene's) ---------------
#: Grasp point of the bottle (half its 0.20 m height) where it starts.
BOTTLE_M = (-0.50, -0.25, 0.10)
#: Centres of the two release object areas, at the bottle's grasp-point height.
ROA1_M = (-0.45, 0.30, 0.10)
ROA2_M = (-0.25, 0.50, 0.10)
#: Bottle radius (the scene's 0.07 m diameter cylinder).
BOTTLE_RADIUS_M = 0.035
#: Start of the grasp site, in the user 2-D orientation (the seed: "a predefined configuration").
START_M = (-0.55, 0.10, 0.30)
#: A grasp starts this far back along the approach axis ("a pregrasp configuration aligned with the
#: object"); a release starts this far above its place; a grasp lifts this much.
PREGRASP_M = 0.12
RELEASE_HEIGHT_M = 0.10
LIFT_M = 0.10

# --- study defaults (choices of the gillini-* studies) ------------------------------------------------------
#: The default synthetic user's 4-class accuracy (docs/mi-filters.md).
USER_ACCURACY = 0.68
#: gillini-table1: runs per condition at the default (quick) size, and at the full size (--trials 1000).
TABLE1_TRIALS = 100
TABLE1_FULL_TRIALS = 1000
#: gillini-table1's accuracy sweep, with trials // SWEEP_DIVISOR runs per accuracy.
SWEEP_ACCURACIES = (0.68, 0.80, 0.90, 0.95, 1.0)
SWEEP_DIVISOR = 5
#: gillini-fig7: the user's accuracy, and how many trials are tried for the first completed one.
FIG7_ACCURACY = 0.95
FIG7_CANDIDATES = 8


def quaternion(name: str) -> np.ndarray:
    """One of :data:`QUAT_XYZW` as a unit quaternion in bcijax's ``(w, x, y, z)`` order.

    Args:
        name: ``"user_2d"``, ``"grasp"`` or ``"release"``.
    Returns:
        (4,) float64, ``(w, x, y, z) / |q|`` (the printed values are rounded to 4 digits).
    """
    x, y, z, w = np.asarray(QUAT_XYZW[name], np.float64)
    q = np.array([w, x, y, z])
    return q / np.linalg.norm(q)


def table1_row(filter: str) -> dict[str, float]:
    """Table I's summary for ``filter`` ("cascade" or "argmax"): runs, mean, std (ddof 1) and median (s)
    of the completed runs, and the failed fraction."""
    runs = TABLE1_TIMES_S[filter]
    done = np.array([r for r in runs if r is not None], float)
    return {
        "runs": len(runs),
        "time_mean_s": float(done.mean()),
        "time_std_s": float(done.std(ddof=1)),
        "time_median_s": float(np.median(done)),
        "failure_rate": 1 - len(done) / len(runs),
    }
