"""The world's presets: what `smoke`, `cpu` and `paper` change from the world's config defaults.

`smoke` is for tests (seconds), `cpu` for this project's 2-core machine, `paper` the
paper's scale on an accelerator. Each table maps a preset to the fields it departs from
the config's defaults; a config nested in another (the env's scene, camera, task and
pool) is a dict of its own departures. Data only: `envs.config.resolve` and
`envs.recognition` build their frozen dataclasses from them, and the agents' presets
(`spikenav_jax.presets`) name the same presets.

    world            envs.config.EnvConfig              ENV
    world variants   the scene, within any preset       WORLDS
    recognition set  envs.recognition.RecognitionConfig  RECOGNITION
"""

NAMES = ("smoke", "cpu", "paper")

# Worlds within a preset: what each changes of the preset's scene, the apartment's size and
# room count only (objects, camera, rules, pool and budget stay the preset's). "standard" is
# every preset's own; "small" and "room" are easier apartments for a budget at which agents
# do not learn ObjectNav in the standard one: two rooms in 5 m, or the same 5 m as one room
# (docs/design.md, "world"; docs/results.md for their runs).
WORLDS = {
    "standard": {},
    "small": dict(size_m=5.0, min_rooms=2, max_rooms=2),
    "room": dict(size_m=5.0, min_rooms=1, max_rooms=1),
}

ENV = {
    "smoke": dict(
        scene=dict(
            size_m=4.0,
            min_rooms=2,
            max_rooms=3,
            min_room_m=1.5,
            max_objects=12,
            furniture_per_room=(0, 1),
            categories_per_scene=(3, 5),
            distractors=(1, 2),
        ),
        camera=dict(width=28, height=28),  # the smoke backbone's input
        task=dict(success_view_px=28),
        pool=dict(scenes=2, episodes_per_scene=4, min_geodesic_m=0.75, eval_scenes=2, eval_episodes_per_scene=4),
    ),
    "cpu": dict(
        scene=dict(size_m=6.0, min_rooms=3, max_rooms=4, max_objects=20, categories_per_scene=(5, 8)),
        camera=dict(width=56, height=56),
        task=dict(success_view_px=56, expert_commit_turns=2),
        pool=dict(scenes=16, episodes_per_scene=8),
    ),
    "paper": dict(
        scene=dict(),
        camera=dict(width=224, height=224),
        task=dict(success_view_px=224),
        pool=dict(scenes=64, episodes_per_scene=16),
    ),
}

RECOGNITION = {
    "smoke": dict(scenes={"train": 2, "val": 1, "test": 1}, views_per_scene=16),
    "cpu": dict(scenes={"train": 48, "val": 8, "test": 15}, views_per_scene=64),
    "paper": dict(scenes={"train": 400, "val": 15, "test": 15}, views_per_scene=64),
}
