"""The PointNav expert that plans on the map as seen: its actions do not depend on walls
it has not seen, it goes round the walls it has, and it wins."""

import jax
import numpy as np
import pytest

import envs
from envs import experts, optimistic, oracle, tasks
from tests.conftest import map_env, play_expert

# Two rooms; the goal in the east one, straight behind the start (which faces west), the
# doorway in the wall between them at its north end (N) or its south end (X).
ROOMS = """\
yaw: 180
################
#......N.......#
#......N.......#
#......N.......#
#......#.......#
#......#.......#
#......#.......#
#.S....#.....G.#
#......#.......#
#......#.......#
#......#.......#
#......X.......#
#......X.......#
#......X.......#
################
"""
DOORS = {
    "north": ROOMS.replace("N", "D").replace("X", "#"),
    "south": ROOMS.replace("N", "#").replace("X", "D"),
}


def seen_walls(state, memory):
    """The walls the expert has seen (G, G) bool (None for the follower, which sees all)."""
    return None if memory is None else np.asarray(state.pipeline_state.episode.scene.blocking) & np.asarray(memory.seen)


def play(env):
    """The env's expert through its first episode: (actions, the seen walls before each
    action, final state)."""
    actions, walls, state, _ = play_expert(env, seen_walls)
    return actions, walls, state


@pytest.fixture(scope="module")
def played(tmp_path_factory):
    out = {}
    for door, text in DOORS.items():
        for name in ("optimistic", "shortest"):
            env = map_env("pointnav", text, tmp_path_factory.mktemp(f"{door}_{name}"), expert=name)
            out[door, name] = play(env)
    return out


def test_unseen_walls_do_not_change_the_actions(played):
    """Until either run has seen a wall the other map lacks, the two runs act alike step
    for step; the shortest-path follower, which reads the whole map, turns toward the
    doorway from the first step."""
    (a_north, w_north, _), (a_south, w_south, _) = played["north", "optimistic"], played["south", "optimistic"]
    same_view = next(t for t, (n, s) in enumerate(zip(w_north, w_south)) if not np.array_equal(n, s))
    assert same_view >= 2
    assert a_north[:same_view] == a_south[:same_view]
    assert played["north", "shortest"][0][0] != played["south", "shortest"][0][0]
    assert {played["north", "shortest"][0][0], played["south", "shortest"][0][0]} == {
        tasks.ROTATE_LEFT,
        tasks.ROTATE_RIGHT,
    }


def test_it_goes_round_the_seen_wall_and_wins(played):
    for door in DOORS:
        actions, _, state = played[door, "optimistic"]
        assert actions[-1] == tasks.END and float(state.metrics["success"]) == 1.0
        # it explores: never shorter than the follower's path, not far longer here
        shortest = played[door, "shortest"][2]
        assert float(state.metrics["path_length"]) >= float(shortest.metrics["path_length"]) - 1e-6
        assert float(state.metrics["spl"]) > 0.5


def test_plan_is_the_distance_on_the_seen_map(tmp_path):
    """With nothing seen, the plan is the straight-line distance (to within the any-angle
    grid's 0.75% and a cell); with every cell seen, it is the true geodesic (to within the
    coarse grid's cell)."""
    env = map_env("pointnav", DOORS["north"], tmp_path, expert="optimistic")
    reset_to, _ = tasks.compiled(env.cfg)
    nav = reset_to(jax.tree.map(lambda x: x[0], env.pool), jax.random.PRNGKey(0)).pipeline_state
    cell = env.cfg.scene.cell_m
    g = nav.episode.scene.blocking.shape[0]
    goal = np.floor(np.asarray(nav.episode.goal_pos) / cell).astype(int)
    blind = np.asarray(optimistic.plan(env, nav, np.zeros((g, g), bool)))
    rows, cols = np.mgrid[:g, :g]
    euclid = np.hypot(rows - goal[1], cols - goal[0]) * cell
    assert np.all(np.isfinite(blind))
    np.testing.assert_allclose(blind, euclid, rtol=0.0076, atol=1e-5)
    known = np.asarray(optimistic.plan(env, nav, np.ones((g, g), bool)))
    start = tuple(np.floor(np.asarray(nav.pos) / cell).astype(int)[::-1])
    assert known[start] == pytest.approx(float(nav.geo), abs=2 * cell)
    assert known[start] > blind[start] + 0.5  # the wall makes it go round by the doorway


def test_it_wins_every_smoke_val_episode():
    env = envs.make("pointnav", "smoke", split="val", expert="optimistic")
    played = experts.solve(env)
    assert played["success"].mean() == 1.0 and played["spl"].mean() > 0.8


def test_the_expert_is_named_per_task():
    with pytest.raises(envs.ConfigError, match="expert"):
        envs.resolve("objectnav", "smoke", expert="optimistic")
    with pytest.raises(envs.ConfigError, match="expert"):
        envs.resolve("pointnav", "smoke", expert="search")


def test_once_stuck_it_is_the_follower(tmp_path):
    """A plan that has met a squeeze hands over to the shortest-path follower for the rest
    of the episode: with `stuck` set, every label is the follower's, turns included."""
    env = map_env("pointnav", DOORS["south"], tmp_path, expert="optimistic")
    reset_to, step = tasks.compiled(env.cfg)
    state = reset_to(jax.tree.map(lambda x: x[0], env.pool), jax.random.PRNGKey(0))
    memory = experts.start(env, state.pipeline_state)
    assert not bool(memory.stuck)  # an open map: the plan leads down from the start
    act = jax.jit(lambda nav, m: experts.action(env, nav, m))
    follow = jax.jit(lambda nav: oracle.action(env, nav))
    labels = []
    for yaw in np.deg2rad([0.0, 90.0, 180.0, 270.0]):
        nav = state.pipeline_state.replace(yaw=np.float32(yaw))
        labels.append((int(act(nav, memory)), int(act(nav, memory.replace(stuck=np.array(True)))), int(follow(nav))))
    assert all(stuck == follower for _, stuck, follower in labels)
    assert any(free != follower for free, _, follower in labels)  # the plan is not the follower
