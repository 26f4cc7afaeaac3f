"""Hand-drawn maps: parsed as drawn, malformed ones refused with line and column."""

import numpy as np
import pytest

import envs
from envs import catalog, mapfile, scene

CFG = envs.resolve("objectnav", "smoke")


def test_map_is_parsed_as_drawn():
    m = mapfile.parse("yaw: 90\n#####\n#S.m#\n#..D#\n#####\n", CFG)
    kind = np.asarray(m.scene.kind)
    # first line is north: the start row "#S.m#" is row 2 (y = 0.5..0.75 m)
    assert kind[2, 1] == scene.FLOOR and kind[2, 3] == scene.LOW  # the mug stands on a table
    # the start cell touches the west and north walls: the disc rests at the nearest free spot
    assert np.allclose(m.start_pos, [0.25 + 2.5 / 12, 0.75 - 2.5 / 12])
    assert m.start_yaw == pytest.approx(np.pi / 2)
    assert int(m.scene.obj_kind[0]) == catalog.CATEGORIES.index("Mug")
    assert float(m.scene.obj_base[0]) == pytest.approx(mapfile.TABLE_HEIGHT)


@pytest.mark.parametrize(
    "text, words",
    [
        ("#####\n#S.Q#\n#####\n", "line 2, column 4: unknown symbol 'Q'"),
        ("#####\n#S..#\n#...\n#####\n", "line 3, column 4: open boundary"),
        ("#####\n#S.. \n#####\n", "line 2, column 4: open boundary"),
        ("#####\n#...#\n#####\n", "no start"),
        ("#########\n#...#...#\n#.S.#.G.#\n#...#...#\n#########\n", "line 3, column 7: unreachable goal"),
        ("#########\n#...#...#\n#.S.#.m.#\n#...#...#\n#########\n", "line 3, column 7: unreachable goal object Mug"),
        ("#####\n#S#.#\n#####\n", "line 2, column 2: the start is too close"),
        ("yaw: north\n####\n#S.#\n####\n", "line 1: yaw must be a number"),
    ],
)
def test_malformed_maps_are_refused(text, words):
    with pytest.raises(mapfile.MapError, match=words):
        mapfile.parse(text, CFG)


def test_map_larger_than_the_grid_is_refused():
    row = "#" * 40
    with pytest.raises(mapfile.MapError, match="at most 16 x 16"):
        mapfile.parse(f"{row}\n#S{'.' * 37}#\n{row}\n", CFG)


def test_unreadable_map_file(tmp_path):
    with pytest.raises(mapfile.MapError, match="unreadable"):
        mapfile.load(tmp_path / "missing.txt", CFG)


def test_shipped_example_map_loads():
    env = envs.make("objectnav", preset="smoke", map_file=str(mapfile_path()))
    assert int(env.pool.goal_cat[0]) == catalog.CATEGORIES.index("Mug")


def mapfile_path():
    from pathlib import Path

    return Path(envs.__file__).parent / "data" / "maps" / "corridor.txt"
