"""The paper's Table 6 measure: the fraction of wrong nearest neighbours that share the query's pose."""

from __future__ import annotations

import numpy as np
import pytest

from canonforms.retrieval import pose_confusion

# Three subjects (a, b, c) x two poses (0, 1); models in (subject, pose) order:
#   0 a0  1 a1  2 b0  3 b1  4 c0  5 c1
# Nearest neighbours, worked out by hand (ties to the lower index):
#   q0 a0 -> 2 b0 (wrong, same pose)     q1 a1 -> 0 a0 (right)
#   q2 b0 -> 4 c0 (wrong, same pose)     q3 b1 -> 0 a0 (wrong, other pose)
#   q4 c0 -> 1 a1 and 5 c1 tie at 2 -> 1 a1 (wrong, other pose)
#   q5 c1 -> 3 b1 (wrong, same pose)
D_HAND = np.array(
    [
        [0, 3, 1, 4, 5, 6],
        [1, 0, 4, 5, 6, 7],
        [3, 4, 0, 5, 1, 6],
        [1, 4, 5, 0, 6, 7],
        [3, 2, 4, 5, 0, 2],
        [7, 6, 5, 1, 4, 0],
    ],
    dtype=float,
)
LABELS = ["a", "a", "b", "b", "c", "c"]
POSES = [0, 1, 0, 1, 0, 1]


def test_hand_made_case():
    pc = pose_confusion(D_HAND, LABELS, POSES)
    assert pc.n_queries == 6 and pc.n_wrong == 5 and pc.n_same_pose == 3
    assert pc.fraction == pytest.approx(3 / 5)
    np.testing.assert_array_equal(pc.per_query, [1.0, np.nan, 1.0, 0.0, 0.0, 1.0])
    # a random wrong neighbour: of the 4 models of other subjects, 2 are in the query's pose
    assert pc.chance == pytest.approx(0.5)
    d = pc.as_dict()
    assert d["fraction"] == pytest.approx(0.6) and d["per_query"][1] is None


def test_pose_dominated_and_shape_dominated_extremes():
    # 4 subjects x 3 poses on a line: distance = pose difference (big) + subject difference (small)
    subj = np.repeat(np.arange(4), 3)
    pose = np.tile(np.arange(3), 4)
    x = 10.0 * pose + 0.1 * subj
    D = np.abs(x[:, None] - x[None, :])
    pc = pose_confusion(D, subj, pose)
    assert pc.n_wrong == 12 and pc.fraction == 1.0  # every neighbour is another subject in the same pose
    x = 10.0 * subj + 0.1 * pose  # shape dominates: every neighbour is the same subject
    D = np.abs(x[:, None] - x[None, :])
    pc = pose_confusion(D, subj, pose)
    assert pc.n_wrong == 0 and np.isnan(pc.fraction)
    assert pc.chance == pytest.approx(1 / 3)


def test_ties_follow_evaluate_and_inf_rows():
    D = np.full((4, 4), np.inf)
    np.fill_diagonal(D, 0.0)
    # every row all +inf off the diagonal: the neighbour is the lowest other index, as in evaluate's ranking
    pc = pose_confusion(D, ["a", "b", "a", "b"], [0, 0, 1, 1])
    # q0 -> 1 (b, pose 0), q1 -> 0 (a, pose 0), q2 -> 0 (a: right), q3 -> 0 (a, pose 0)
    np.testing.assert_array_equal(pc.per_query, [1.0, 1.0, np.nan, 0.0])


def test_bad_input():
    with pytest.raises(ValueError, match="poses has 5 entries"):
        pose_confusion(D_HAND, LABELS, POSES[:5])
    with pytest.raises(ValueError, match="labels has"):
        pose_confusion(D_HAND, LABELS[:4], POSES)
    with pytest.raises(ValueError, match="NaN"):
        bad = D_HAND.copy()
        bad[0, 1] = np.nan
        pose_confusion(bad, LABELS, POSES)
    with pytest.raises(ValueError, match="square"):
        pose_confusion(D_HAND[:5], LABELS, POSES)
