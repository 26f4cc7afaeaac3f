"""The agents' and the training's presets: what `smoke`, `cpu` and `paper` change from their configs' defaults.

`smoke` is for tests (seconds), `cpu` for this project's 2-core machine (a job within an
hour), `paper` the paper's scale on an accelerator. Each table maps a preset to the
fields it departs from the config's defaults; a config nested in another (the agent's
backbone) is a dict of its own departures.
Data only; the world's presets (the env, the recognition set) and the preset names are
the world's own, in `envs.presets`. Each part's `resolve` builds its frozen dataclass
from its table:

    agents           spikenav_jax.config.AgentConfig    AGENT
    training         spikenav_jax.training.ppo.PPOConfig         PPO, PPO_RECIPES, PPO_TOTAL_STEPS
    evaluation       spikenav_jax.evaluation.evaluate.EvalConfig   EVAL
    pretraining      spikenav_jax.training.pretrain.PretrainConfig  PRETRAIN
    probe            experiments.probe.ProbeConfig      PROBE
    studies          steps of the robustness streams, the sweep's budget a point
"""

from envs.presets import NAMES  # noqa: F401  (the presets are the world's: every part has each)

AGENT = {
    "smoke": dict(
        backbone=dict(stem="small", stem_width=8, widths=(8, 16), blocks=(1, 1), strides=(1, 2), input_size=28),
        time_steps=2,
        hidden=32,
        compress=(16, 8),
        goal_dim=8,
        fusion=(16, 8),
    ),
    "cpu": dict(
        backbone=dict(
            stem="small", stem_width=16, widths=(16, 32, 64), blocks=(1, 1, 1), strides=(1, 2, 2), input_size=56
        ),
        hidden=256,
        compress=(64, 32),
        fusion=(64, 32),
        # RGB-D: at this budget the RGB agents barely navigate (PointNav val SR 0.310,
        # ObjectNav 0.014) and depth lifts both (0.552, +0.243 paired; 0.067, +0.052); the
        # blind agent keeps no camera (config.resolve). docs/results.md, "Kept variants"
        depth=True,
    ),
    "paper": dict(),
}

# The cpu preset departs from AllenAct where a 2-core machine forces it: 32 agents x 64-step
# rollouts (not 60 x 128) and 4 minibatches, so that 0.5M steps still give ~1,000 gradient
# steps, and the imitation recipe, since PPO from scratch needs 10^7-10^8 steps: teacher
# forcing over the first quarter, imitation at 12 epochs an update (at 4, agreement with
# the expert stalled near 0.55 on cpu PointNav; at 12, 0.75-0.85 after 48 updates), a
# learning rate of 1e-3 (3e-4 moved it no further in 48 updates), and imitation to the
# end: on cpu PointNav a PPO phase over the second half (imitation weight decaying)
# raised the policy's entropy from 0.45 to 0.84 and took the training SR from 0.72 to
# 0.46-0.69 (docs/results.md). The `paper` preset is AllenAct's PPO exactly. smoke mirrors cpu's
# recipe but keeps a PPO phase, so that the tests run every part.
DAGGER_CPU = dict(recipe="dagger", lr=1e-3, forcing_frac=0.25, imitation_frac=1.0, imitation_epochs=12)
PPO = {
    "smoke": dict(
        num_envs=4,
        rollout=8,
        epochs=2,
        minibatches=2,
        total_steps=4 * 8 * 4,
        chunk=2,
        checkpoint_every=1,
        **{**DAGGER_CPU, "imitation_frac": 0.5, "imitation_epochs": 2},
    ),
    "cpu": dict(num_envs=32, rollout=64, minibatches=4, total_steps=500_000, chunk=8, checkpoint_every=4, **DAGGER_CPU),
    "paper": dict(),
}
# what a recipe other than the preset's own departs from the preset's PPO table by
# (`ppo.resolve`). bc_ppo clones the expert over the first half and hands over to PPO for
# the second (ADVISOR's and PIRLNav's imitation-then-RL; PIRLNav's constants in
# ppo.PPOConfig). Scaled to a budget ~400x smaller in gradient steps than PIRLNav's
# fine-tuning (200k): at PIRLNav's 1.5% of the imitation learning rate, annealed, the
# actor would not move from the clone, so RL runs at AllenAct's PPO rate (3e-4 = 0.3 of
# cpu's 1e-3) without annealing; the critic starts at the full rate, as PIRLNav's (2.5e-4)
# is its PPO rate
BC_PPO = dict(imitation_frac=0.5, anneal_lr=False, rl_lr_scale=0.3)
# advisor mixes imitation and PPO per step from the first update, without teacher
# forcing (ADVISOR's own recipe): PPO's epochs throughout
ADVISOR = dict(imitation_frac=0.0, forcing_frac=0.0)
PPO_RECIPES = {name: {"bc_ppo": BC_PPO, "advisor": ADVISOR} for name in NAMES}
PPO_TOTAL_STEPS = {("paper", "objectnav"): 300_000_000, ("paper", "pointnav"): 75_000_000}  # AllenAct's

EVAL = {
    "smoke": dict(episodes_per_scene=2, bootstrap=200),
    "cpu": dict(episodes_per_scene=14),  # 210: CIs about +-0.07 at SR 0.5, +-0.025 at 0.03
    "paper": dict(),
}

PRETRAIN = {
    "smoke": dict(steps=8, batch=16),
    "cpu": dict(depth_coef=1.0),
    "paper": dict(steps=20000, batch=128),
}

PROBE = {
    "smoke": dict(rounds=2, rollouts=1, held_out_rollouts=1, iters=20, batch=16, evals=1),
    "cpu": dict(),
    "paper": dict(rounds=64, iters=10_000, batch=256),
}

ROBUSTNESS_STEPS = {"smoke": 12, "cpu": 100, "paper": 300}  # steps followed per episode
# env steps a sweep point trains (None: the PPO preset's). `cpu`: 160 updates, the first
# milestone where the default SpikingNav reaches 0.8 of its full-budget val SR on PointNav
# (recipes study: 0.448 at 327,680 steps against 0.552 at 499,712), so the points are
# learned agents; ObjectNav learns at no budget that fits this machine
SWEEP_STEPS = {"smoke": None, "cpu": 327_680, "paper": None}
