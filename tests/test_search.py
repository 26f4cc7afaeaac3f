"""The searching expert: it knows only what it has seen (its actions do not depend on
where an unseen target is), sweeps rooms in turn, and wins; its view map stops at walls."""

import jax
import numpy as np
import pytest

from envs import experts, search, tasks
from envs.scene import OPAQUE
from tests.conftest import map_env, play_expert

# Three rooms in a row; the ball in the far one (C), in one of two places out of sight
# of the start (facing west, into room A's wall).
ROOMS = """\
yaw: 180
target: BasketBall
################
#....D....#....#
#....D....#....#
#....D....#..X.#
#....#....#....#
#.S..#....D....#
#....#....D....#
#....#....D..Y.#
################
"""
PLACES = {"north": ROOMS.replace("X", "k").replace("Y", "."), "south": ROOMS.replace("X", ".").replace("Y", "k")}


def play(env):
    """The searching expert through env's first episode: (actions, found per step, final
    state, final memory)."""
    return play_expert(env, lambda state, memory: bool(memory.found))


@pytest.fixture(scope="module")
def played(tmp_path_factory):
    out = {}
    for name, text in PLACES.items():
        env = map_env("objectnav", text, tmp_path_factory.mktemp(name), expert="search")
        out[name] = (env, *play(env))
    return out


def test_the_search_does_not_know_where_the_target_is(played):
    """Until either run has seen its ball, the two runs act alike, step for step: the
    target's place is not an input. Each then finds its own ball and wins."""
    runs = {k: v[1:] for k, v in played.items()}
    first_found = min(found.index(True) for _, found, _, _ in runs.values())
    assert first_found > 5  # the balls are out of the first views
    a, b = (actions for actions, _, _, _ in runs.values())
    assert a[:first_found] == b[:first_found]
    for actions, _found, state, _ in runs.values():
        assert actions[-1] == tasks.END and float(state.metrics["success"]) == 1.0
    assert runs["north"][0] != runs["south"][0]  # and then they part


def test_the_search_sweeps_rooms_and_its_path_is_longer_than_the_shortest(played, tmp_path):
    env, actions, found, state, memory = played["north"]
    swept, has_floor = search.coverage(state.pipeline_state.episode.scene, memory.seen, 3)
    assert np.asarray(has_floor).all()
    assert (np.asarray(swept)[:2] >= env.cfg.task.search_coverage).all()  # A and B swept on the way
    shortest = experts.solve(map_env("objectnav", PLACES["north"], tmp_path))
    assert shortest["success"][0] == 1.0
    assert float(state.metrics["path_length"]) >= float(shortest["path_length"][0])
    assert float(state.metrics["spl"]) <= float(shortest["spl"][0]) + 1e-6


def test_room_fields_are_zero_at_each_rooms_centre(played):
    env = played["north"][0]
    rooms = np.asarray(env.pool.rooms[0])  # (R, n, n)
    assert rooms.shape[0] == env.cfg.scene.max_rooms
    room = np.repeat(np.repeat(np.asarray(env.pool.scene.room[0]), 3, 0), 3, 1)
    for r in range(rooms.shape[0]):
        centre = rooms[r] == 0
        if (room == r).any():
            assert centre.any() and (room[centre] == r).all()
            # reachable wherever the goal is: the flat's free space is one piece
            np.testing.assert_array_equal(np.isfinite(rooms[r]), np.isfinite(np.asarray(env.pool.geo[0])))
        else:
            assert np.isinf(rooms[r]).all()


def test_the_view_map_stops_at_walls(played):
    """From the start (facing west, 0.5 m from room A's west wall) the view sweeps the
    cells up to and including the wall, and none of the rooms beyond the walls."""
    env = played["north"][0]
    reset_to, _ = tasks.compiled(env.cfg)
    nav = reset_to(jax.tree.map(lambda x: x[0], env.pool), jax.random.PRNGKey(0)).pipeline_state
    seen = np.asarray(jax.jit(lambda n: search.view_cells(env, n))(nav))
    sc = jax.tree.map(np.asarray, nav.episode.scene)
    row, col = (int(v / env.cfg.scene.cell_m) for v in np.asarray(nav.pos)[::-1])
    assert seen[row, col - 1] and seen[row, 0]  # ahead, and the west wall itself
    assert not seen[:, 5:].any()  # nothing east of A's east wall (behind the agent, beyond walls)
    assert np.isin(sc.kind[seen], OPAQUE).sum() >= 1
