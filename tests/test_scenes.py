"""Procedural scenes, seed splits, pools and the fixed evaluation sets."""

import dataclasses

import numpy as np
import pytest

import envs
from envs import catalog, config, episodes, scene


@pytest.fixture(scope="module")
def cfg():
    return envs.resolve("objectnav", "cpu")


def test_same_seed_same_scene_and_seeds_differ(cfg):
    a, b = scene.generate(7, cfg.scene, cfg.task), scene.generate(7, cfg.scene, cfg.task)
    for x, y in zip(np.asarray(a.kind), np.asarray(b.kind)):
        assert np.array_equal(x, y)
    assert np.array_equal(a.obj_pos, b.obj_pos)
    c = scene.generate(8, cfg.scene, cfg.task)
    assert not np.array_equal(a.kind, c.kind)


def test_apartments_look_like_apartments(cfg):
    cats_seen = set()
    for seed in range(6):
        sc = scene.generate(seed, cfg.scene, cfg.task)
        kind, room = np.asarray(sc.kind), np.asarray(sc.room)
        n_rooms = len(np.unique(room[room >= 0]))
        assert cfg.scene.min_rooms <= n_rooms <= cfg.scene.max_rooms
        assert (kind[0] == scene.WALL).all() and (kind[:, -1] == scene.WALL).all()  # closed
        targets = {int(k) for k in sc.obj_kind if 0 <= k < catalog.NUM_CATEGORIES}
        assert 2 <= len(targets) < catalog.NUM_CATEGORIES  # several, never all 12
        assert (np.asarray(sc.obj_kind) >= catalog.NUM_CATEGORIES).any()  # distractors
        assert scene.components_ok(kind, room, cfg.task, cfg.scene.cell_m)
        cats_seen |= targets
    assert len(cats_seen) >= 8


@pytest.mark.parametrize("world, rooms", [("small", 2), ("room", 1)])
def test_a_world_changes_the_apartments_size_and_room_count_alone(world, rooms):
    standard, other = envs.resolve("objectnav", "cpu"), envs.resolve("objectnav", "cpu", world)
    changed = {"size_m": 5.0, "min_rooms": rooms, "max_rooms": rooms}
    assert other.scene == dataclasses.replace(standard.scene, **changed)
    assert (other.task, other.camera, other.pool) == (standard.task, standard.camera, standard.pool)
    assert other.episodes_hash() != standard.episodes_hash()  # its own fixed episode sets
    for seed in range(4):
        sc = scene.generate(seed, other.scene, other.task)
        kind, room = np.asarray(sc.kind), np.asarray(sc.room)
        assert kind.shape == (20, 20) and len(np.unique(room[room >= 0])) == rooms
        assert scene.components_ok(kind, room, other.task, other.scene.cell_m)
    with pytest.raises(envs.ConfigError, match="world must be one of"):
        envs.resolve("objectnav", "cpu", "tiny")


def test_splits_have_disjoint_seeds():
    seeds = {s: {config.split_seed(s, i) for i in range(0, 1_000_000, 997)} for s in config.SPLITS}
    assert not (seeds["train"] & seeds["val"]) and not (seeds["val"] & seeds["test"])
    assert not (seeds["train"] & seeds["test"])


def test_pool_episodes_are_solvable(objectnav):
    pool = objectnav.pool
    short = np.asarray(pool.shortest)
    assert np.isfinite(short).all() and (short >= objectnav.cfg.pool.min_geodesic_m - 0.2).all()
    assert np.all(np.asarray(pool.goal_cat) >= 0)


def test_eval_set_round_trip(tmp_path):
    cfg = envs.resolve("pointnav", "smoke")
    built = episodes.build_eval_set(cfg, "val")
    path = episodes.episode_file(cfg, "val", tmp_path)
    episodes.save_eval_set(built, cfg, "val", path)
    loaded = episodes.load_eval_set(cfg, path)
    assert len(loaded) == len(built) == cfg.pool.eval_scenes * cfg.pool.eval_episodes_per_scene
    for a, b in zip(built, loaded):
        assert int(a["scene"].scene_id) == int(b["scene"].scene_id)
        assert float(a["shortest"]) == pytest.approx(float(b["shortest"]), abs=1e-4)
        assert np.allclose(a["goal_pos"], b["goal_pos"])
    # val and test scenes come from their own seed ranges
    test = episodes.build_eval_set(cfg, "test")
    assert {int(e["scene"].scene_id) for e in test}.isdisjoint({int(e["scene"].scene_id) for e in built})
    other = envs.resolve("pointnav", "smoke", size_m=5.0)
    with pytest.raises(envs.ConfigError, match="another world config"):
        episodes.load_eval_set(other, path)


def test_shipped_eval_sets_load_and_match():
    worlds = [(task, "standard") for task in envs.TASKS] + [("objectnav", w) for w in envs.WORLDS if w != "standard"]
    for task, world in worlds:
        cfg = envs.resolve(task, "cpu", world)
        for split in ("val", "test"):
            path = episodes.episode_file(cfg, split)
            assert path.exists(), path  # shipped with the package
    env = envs.make("pointnav", preset="cpu", split="val")
    assert env.cfg.task.max_steps == 300
    assert len(env.pool.episode_id) == 15 * 70


def test_bad_options_are_refused():
    with pytest.raises(envs.ConfigError, match="unknown env option 'widht'"):
        envs.resolve("pointnav", "smoke", widht=3)
    with pytest.raises(envs.ConfigError, match="preset must be one of"):
        envs.resolve("pointnav", "laptop")
    with pytest.raises(envs.ConfigError, match="hfov_deg must be"):
        envs.resolve("pointnav", "smoke", hfov_deg=0)
    # 4.5 m leaves no wall line 2 m from both outer walls: one room, not the two asked for
    with pytest.raises(envs.ConfigError, match="size_m/min_room_m must be"):
        envs.resolve("objectnav", "cpu", size_m=4.5)
    assert envs.resolve("objectnav", "cpu", size_m=4.5, min_rooms=1, max_rooms=1).scene.grid == 18  # one is asked for
    with pytest.raises(envs.ConfigError, match="min_rooms/max_rooms must be"):
        envs.resolve("objectnav", "cpu", min_rooms=0)
