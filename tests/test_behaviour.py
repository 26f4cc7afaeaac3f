"""experiments.behaviour's summary, on hand-worked step records: failures, action mixes,
agreement, reach and End's calibration, each counted here by hand."""

import numpy as np

from envs.tasks import END, MOVE_AHEAD, ROTATE_LEFT, ROTATE_RIGHT
from experiments import behaviour


def test_auc_counts_pairs_and_ties():
    # pairs (pos > neg): 3 > 1, 3 > 2, 2 > 1, 2 = 2 (half): 3.5 of 4
    assert behaviour.auc(np.array([3.0, 2.0]), np.array([1.0, 2.0])) == 3.5 / 4
    assert behaviour.auc(np.array([1.0]), np.array([1.0, 1.0])) == 0.5
    assert behaviour.auc(np.array([]), np.array([1.0])) is None


def test_summary_of_three_hand_played_episodes():
    """Episode 0 walks ahead and wins with End at step 3 (standing in a success state from
    step 2); episode 1 turns and calls End at step 2, far from the goal (a wrong End);
    episode 2 turns for all 4 steps (out of steps). T = 4 steps, 6 actions."""
    M, L, R, E = MOVE_AHEAD, ROTATE_LEFT, ROTATE_RIGHT, END
    action = np.array([[M, L, L], [M, E, R], [E, L, R], [M, R, R]])  # (T, E); rows after an end unread
    label = np.array([[M, M, M], [M, M, L], [E, M, L], [E, M, L]])
    live = np.array([[1, 1, 1], [1, 1, 1], [1, 0, 1], [0, 0, 1]], bool)
    reached = np.array([[0, 0, 0], [1, 0, 0], [1, 0, 0], [1, 0, 0]], bool)
    probs = np.full((4, 3, 6), 0.1)
    probs[..., END] = 0.05
    probs[2, 0, END] = 0.8  # the winning End
    probs[1, 0, END] = 0.3  # a success state too
    probs[1, 1, END] = 0.3  # the wrong End's step
    t, e = np.arange(4)[:, None], np.arange(3)[None]
    probs[t, e, action] = np.maximum(probs[t, e, action], 0.2)  # the executed action at least 0.2
    result = {
        "success": np.array([1.0, 0.0, 0.0]),
        "episode_length": np.array([3, 2, 4]),
        "distance_to_goal": np.array([0.5, 2.5, 3.0]),
    }
    s = behaviour.summarise(
        {"action": action, "label": label, "live": live, "reached": reached, "probs": probs}, result, 6
    )
    assert s["episodes"] == 3 and s["sr"] == 1 / 3
    assert s["failures"] == {"wrong_end": 1, "out_of_steps": 1}
    assert s["wrong_end_step_median"] == 2 and s["wrong_end_distance_median_m"] == 2.5
    # 9 live steps (3 + 2 + 4). Executed: M M E | L E | L R R R; labels: M M E | M M | M L L L
    assert s["actions"]["MoveAhead"] == 2 / 9 and s["actions"]["RotateLeft"] == 2 / 9
    assert s["actions"]["RotateRight"] == 3 / 9 and s["actions"]["End"] == 2 / 9
    assert s["actions"]["LookUp"] == 0 and np.isclose(sum(s["actions"].values()), 1)
    assert s["follower_actions"]["MoveAhead"] == 5 / 9 and s["follower_actions"]["RotateLeft"] == 3 / 9
    assert s["follower_actions"]["End"] == 1 / 9
    # executed = label at episode 0's three steps only; the argmax differs from the executed
    # action at (step 1, episode 0), where P(End) 0.3 tops MoveAhead's 0.2
    assert s["agreement_executed"] == 3 / 9 and s["agreement_argmax"] == 2 / 9
    # success states while live: (1,0) and (2,0); episode 0 only, and it is won
    assert s["reach"] == {"episodes": 1 / 3, "won_of_reached": 1.0, "steps": 2 / 9}
    assert np.isclose(s["end"]["p_in_success_states"], (0.3 + 0.8) / 2)
    assert np.isclose(s["end"]["p_elsewhere"], (0.05 * 6 + 0.3) / 7)
    # 0.8 above all 7 others; 0.3 above 6, tied with the wrong End's 0.3
    assert s["end"]["auc"] == 13.5 / 14
