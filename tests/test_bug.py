"""The wall-following PointNav expert: it heads for the goal, follows a wall it meets until
the way to the goal is open and nearer, decides from its view alone, is mirror-symmetric,
and wins."""

import jax
import numpy as np
import pytest

from envs import bug, experts, tasks
from tests.conftest import map_env, play_expert
from tests.test_optimistic import DOORS

# A free-standing wall between the start (facing east) and the goal, a little north of
# the start's heading (so that the goal's side is defined: the mirror test needs it).
POST = """\
yaw: 0
##############
#............#
#............#
#............#
#.....#......#
#.....#....G.#
#.S...#......#
#.....#......#
#.....#......#
#............#
#............#
#............#
##############
"""


def _mirror(text: str) -> str:
    """The map mirrored top to bottom (a yaw of 0 stays 0: east is unchanged)."""
    head, *rows = text.splitlines()
    return "\n".join([head, *reversed(rows)]) + "\n"


def play(env):
    """The expert through the env's first episode: (actions, final state)."""
    actions, _, state, _ = play_expert(env)
    return actions, state


def _bug_run(text, tmp_path, name):
    (tmp_path / name).mkdir()
    env = map_env("pointnav", text, tmp_path / name, expert="bug")
    return play(env)


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    root = tmp_path_factory.mktemp("bug")
    return {
        "post": _bug_run(POST, root, "post"),
        "post_mirrored": _bug_run(_mirror(POST), root, "post_mirrored"),
        **{door: _bug_run(text, root, door) for door, text in DOORS.items()},
    }


def test_it_goes_round_a_wall_in_the_way_and_wins(runs):
    actions, state = runs["post"]
    assert actions[:3] == [tasks.MOVE_AHEAD] * 3  # facing the goal, the way open
    assert {tasks.ROTATE_LEFT, tasks.ROTATE_RIGHT} & set(actions)  # the wall turned it
    assert actions[-1] == tasks.END and float(state.metrics["success"]) == 1.0
    assert float(state.metrics["spl"]) > 0.5


def test_a_mirrored_world_gets_mirrored_labels(runs):
    """No side is preferred but the goal's: in the map mirrored about the start's heading
    every turn is the other way, step for step."""
    swap = {tasks.ROTATE_LEFT: tasks.ROTATE_RIGHT, tasks.ROTATE_RIGHT: tasks.ROTATE_LEFT}
    actions, mirrored = runs["post"][0], runs["post_mirrored"][0]
    assert [swap.get(a, a) for a in actions] == mirrored


def test_it_finds_the_doorway_either_way_from_its_view_alone(runs):
    """The two rooms differ only in where the doorway is: the runs act alike until the
    doorway can matter to the view (the wall between the rooms is met and followed the
    same way), and each finds its doorway."""
    (north, end_north), (south, end_south) = runs["north"], runs["south"]
    same = next(t for t, (a, b) in enumerate(zip(north, south)) if a != b)
    assert same >= 12  # turned round, crossed the room, met the wall, followed it a while
    assert float(end_north.metrics["success"]) == 1.0 and float(end_south.metrics["success"]) == 1.0


def test_a_lost_wall_ends_the_following(tmp_path):
    """Following with no wall in the way for LOST_STEPS steps (a wall rounded, a post)
    goes back to heading for the goal, not round in circles; with the wall in the way, the
    count restarts."""
    env = map_env("pointnav", POST, tmp_path, expert="bug")
    reset_to, _ = tasks.compiled(env.cfg)
    nav = reset_to(jax.tree.map(lambda x: x[0], env.pool), jax.random.PRNGKey(0)).pipeline_state
    update = jax.jit(lambda nav, m: experts.update(env, nav, m))
    # in the open, the wall met nearer the goal than here (so only a lost wall ends it)
    memory = bug.empty(nav).replace(following=np.array(True), hit_rho=np.float32(0.0))
    nav = nav.replace(yaw=np.float32(np.pi / 2))  # facing north, away from the post
    for step in range(bug.LOST_STEPS):
        memory = update(nav, memory)
        assert bool(memory.following) and int(memory.since) == step + 1
    assert not bool(update(nav, memory).following)


def test_the_labels_read_the_goal_at_the_goal(tmp_path):
    """End within the success distance, whatever the memory says."""
    env = map_env("pointnav", POST, tmp_path, expert="bug")
    reset_to, _ = tasks.compiled(env.cfg)
    nav = reset_to(jax.tree.map(lambda x: x[0], env.pool), jax.random.PRNGKey(0)).pipeline_state
    nav = nav.replace(pos=nav.episode.goal_pos, geo=np.float32(0.0))
    for following in (False, True):
        memory = bug.empty(nav).replace(following=np.array(following))
        assert int(experts.action(env, nav, memory)) == tasks.END


def test_it_wins_every_smoke_val_episode():
    """Longer ways than the follower's (it meets walls before it goes round them), all won."""
    import envs

    env = envs.make("pointnav", "smoke", split="val", expert="bug")
    played = experts.solve(env)
    assert played["success"].mean() == 1.0 and played["spl"].mean() > 0.7
