"""The shortest-path follower solves drawn maps and the shipped val sets: every episode
is winnable by an agent that goes to the goal region and looks."""

import jax
import numpy as np
import pytest

import envs
from envs import experts, oracle, tasks
from envs.tasks import END, LOOK_DOWN
from tests.conftest import map_env

CORRIDOR = """\
yaw: 0
target: Mug
############
#..........#
#.S...G..Tm#
#..........#
############
"""
# A basketball on the floor; with a 0.5 m success distance the agent stands over it
# and must look down (at the start horizon of 30 degrees it is below the view).
BALL = """\
yaw: 0
target: BasketBall
##########
#........#
#.S.....k#
#........#
##########
"""


def follow(env):
    """The follower's actions and final state in env's first episode."""
    reset_to, step = tasks.compiled(env.cfg)
    act = jax.jit(lambda nav: oracle.action(env, nav))
    state = reset_to(jax.tree.map(lambda x: x[0], env.pool), jax.random.PRNGKey(0))
    actions = []
    for _ in range(env.cfg.task.max_steps):
        actions.append(int(act(state.pipeline_state)))
        state = step(state, np.int32(actions[-1]))
        if state.done:
            break
    return actions, state


@pytest.mark.parametrize("task", ["pointnav", "objectnav"])
def test_follower_solves_the_corridor_by_the_shortest_path(task, tmp_path):
    env = map_env(task, CORRIDOR, tmp_path)
    actions, state = follow(env)
    assert actions[-1] == END and float(state.metrics["success"]) == 1.0
    assert float(state.metrics["spl"]) > 0.95
    metrics = experts.solve(env)  # the batched solver agrees with the step-by-step run
    assert metrics["success"][0] == 1.0 and metrics["spl"][0] == pytest.approx(float(state.metrics["spl"]))


def test_follower_looks_down_at_a_target_on_the_floor(tmp_path):
    env = map_env("objectnav", BALL, tmp_path, objectnav_success_m=0.5)
    actions, state = follow(env)
    assert LOOK_DOWN in actions and actions[-1] == END
    assert float(state.metrics["success"]) == 1.0


def test_a_sighted_end_is_called_at_the_sighting_view(tmp_path):
    """With `expert_end` "sighted" the follower calls End only in the goal region,
    within a turn of the instance's bearing and at the horizon that centres it, and
    still wins the drawn maps (the ball below the view included) and every smoke val
    episode; any other value is refused by name."""
    from envs import sighting

    def end_view(text, success_m, expert_end):
        """Whether the follower won, and whether it ended at the sighting view."""
        env = map_env("objectnav", text, tmp_path, objectnav_success_m=success_m, expert_end=expert_end)
        actions, state = follow(env)
        nav, t = state.pipeline_state, env.cfg.task
        ep = nav.episode
        _, yaw, horizon, _ = sighting.sight(ep.scene, nav.pos, ep.goal_cat, success_m, t, env.cfg.success_camera)
        dyaw = np.arctan2(np.sin(yaw - nav.yaw), np.cos(yaw - nav.yaw))
        at_sight = abs(dyaw) <= np.deg2rad(t.turn_deg) + 1e-4 and float(nav.horizon) == float(horizon)
        return actions[-1] == END and float(state.metrics["success"]) == 1.0, at_sight

    assert end_view(CORRIDOR, 1.0, "sighted") == (True, True)
    assert end_view(BALL, 0.5, "sighted") == (True, True)
    # the default ends at the mug's first pixels, still at the start horizon (30 degrees below the centring one)
    assert end_view(CORRIDOR, 1.0, "visible") == (True, False)
    metrics = experts.solve(envs.make("objectnav", "smoke", split="val", expert_end="sighted"))
    assert metrics["success"].mean() == 1.0
    with pytest.raises(envs.config.ConfigError, match="expert_end must be one of"):
        envs.resolve("objectnav", "smoke", expert_end="centred")


@pytest.mark.parametrize("task", ["pointnav", "objectnav"])
def test_follower_wins_every_smoke_val_episode(task):
    metrics = experts.solve(envs.make(task, "smoke", split="val"))
    assert metrics["success"].mean() == 1.0 and metrics["spl"].min() > 0.8


def test_follower_never_turns_back_and_forth_at_a_wall_contact():
    """cpu PointNav test episode 669: the follower, moving ahead within its slack, comes to
    rest against a wall where a heading one turn away, judged from here with unwrapped
    angles, differed (by float rounding at the contact) from the same heading judged once
    there, and it turned left and right until the time limit. Rebuilt alone from the
    shipped file (its scene only), it must now be won."""
    import json

    from envs import episodes

    cfg = envs.resolve("pointnav", "cpu", width=8, height=8, depth=False)
    row = json.loads(episodes.episode_file(cfg, "test").read_text())["episodes"][669]
    sc = envs.scene.generate(row["scene"], cfg.scene, cfg.task)
    built = episodes.scene_episodes(sc, cfg, np.random.default_rng(0), 1, 0, fixed=[row])
    env = envs.make("pointnav", "cpu", split="test", pool=envs.stack(built), width=8, height=8, depth=False)
    played = experts.solve(env, batch=1)
    assert played["success"][0] == 1.0 and played["spl"][0] > 0.9


OPEN = """\
yaw: 0
##########
#........#
#........#
#...S..G.#
#........#
#........#
##########
"""


def test_a_turn_under_way_goes_on_within_the_commitment(tmp_path):
    """The goal straight ahead of a heading turned round by 180 or 150 degrees: the
    follower turns the shorter way, or the way it was turning while that costs at most
    `expert_commit_turns` turns more; with the labels followed, the episode is won."""
    from envs.tasks import MOVE_AHEAD, ROTATE_LEFT, ROTATE_RIGHT

    def labels(commit, turned_deg):
        env = map_env("pointnav", OPEN, tmp_path, expert_commit_turns=commit)
        reset_to, _ = tasks.compiled(env.cfg)
        nav = reset_to(jax.tree.map(lambda x: x[0], env.pool), jax.random.PRNGKey(0)).pipeline_state
        assert int(oracle.action(env, nav)) == MOVE_AHEAD  # the goal straight ahead
        nav = nav.replace(yaw=nav.yaw + np.deg2rad(turned_deg))
        return [int(oracle.action(env, nav, turning)) for turning in (1, 0, -1)]

    # straight behind: a tie, the shorter way is left; a turn under way goes on
    assert labels(0, 180) == [ROTATE_LEFT] * 3
    assert labels(1, 180) == [ROTATE_LEFT, ROTATE_LEFT, ROTATE_RIGHT]
    # 150 degrees to the left of it: 5 right turns, or 7 left ones (2 more)
    assert labels(1, 150) == [ROTATE_RIGHT] * 3
    assert labels(2, 150) == [ROTATE_LEFT, ROTATE_RIGHT, ROTATE_RIGHT]


def test_labels_with_a_commitment_win_from_any_start(tmp_path):
    """Following its own labels, turns included, the committed expert still wins."""
    env = map_env("pointnav", OPEN, tmp_path, expert_commit_turns=2)
    reset_to, step = tasks.compiled(env.cfg)
    act = jax.jit(lambda nav, turning: oracle.action(env, nav, turning))
    for turned in (150.0, 180.0, 210.0):
        state = reset_to(jax.tree.map(lambda x: x[0], env.pool), jax.random.PRNGKey(0))
        nav = state.pipeline_state
        state = state.replace(pipeline_state=nav.replace(yaw=nav.yaw + np.deg2rad(turned)))
        turning, reversals, last = -1, 0, None  # as if a right turn had brought it there
        while not state.done:
            a = int(act(state.pipeline_state, turning))
            reversals += last is not None and {a, last} == {tasks.ROTATE_LEFT, tasks.ROTATE_RIGHT}
            turning = 1 if a == tasks.ROTATE_LEFT else -1 if a == tasks.ROTATE_RIGHT else 0
            last = a
            state = step(state, np.int32(a))
        assert float(state.metrics["success"]) == 1.0 and reversals == 0
