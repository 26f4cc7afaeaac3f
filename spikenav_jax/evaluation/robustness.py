"""The paper's Proposition 1 (spike-pattern preservation) measured along paired streams.

With M = leak I + W_h (acting on the state; here states are row vectors, u @ W_h, so
its induced infinity norm is the largest column sum of |M|), d_t = W_r (r^_t - r_t):

    budget   B_t = ||M|| B_{t-1} + ||d_t||,   B_{-1} = ||u^_{-1} - u_{-1}||    (tau = 0)
             (its recurrent term ||M|| B_{t-1}, its input term ||d_t||)
    margin   m_t = min_i |v_{t,i} - threshold|                                (clean run)
    if B_j < m_j for every j <= t, the spikes agree at every j <= t, and the actor's
    logits differ by at most ||W_pi|| B_t  (||W_pi||: largest column sum of |W_pi|).

`paired_run` steps a clean and a perturbed copy of the SPN on the two sensory streams
(the perturbed copy's state evolves on its own) and returns, per step, the budget and
its two terms, the margin, whether the bound certifies preservation up to that step,
whether the spikes were in fact preserved, the logit change beside its bound, and the
SSE's output change ||r^_t - r_t|| that the input term scales: ||d_t|| <= ||W_r||
||r^_t - r_t||, so an output change below m_t / ||W_r|| keeps the input term under the
margin. Every norm is the infinity norm of row vectors (x @ W: `operator_norm`).
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp

from spikenav_jax.spn import spn_cell


def state_norm(w_h: jax.Array, leak) -> jax.Array:
    """||leak I + W_h||_inf for row-vector states (u @ W_h): the largest column sum."""
    m = leak * jnp.eye(w_h.shape[0]) + w_h
    return jnp.abs(m).sum(0).max()


def operator_norm(w: jax.Array) -> jax.Array:
    """||W||_inf for row vectors (y = x @ W, so ||y||_inf <= this ||x||_inf): the largest
    column sum of |W|. W_pi's for the logit bound, W_r's for the input term."""
    return jnp.abs(w).sum(0).max()


def paired_run(
    w_r, w_h, w_pi, r_clean, r_pert, leak, threshold, u0=None, u0_pert=None, floor: float | None = None
) -> dict:
    """r_clean, r_pert (L, D_in) -> per-step (L,) arrays: budget, its input_term and
    recurrent_term, margin, certified, preserved, logit_change, logit_bound (all in the
    SPN's units) and input_change (||r^_t - r_t||, the SSE's units). `floor`: the SPN's
    membrane floor (`AgentConfig.membrane_floor`); being 1-Lipschitz it leaves the
    budget's recursion as it is."""
    n = w_h.shape[0]
    u0 = jnp.zeros((n,)) if u0 is None else u0
    u0_pert = u0 if u0_pert is None else u0_pert
    norm_m, norm_pi = state_norm(w_h, leak), operator_norm(w_pi)

    def step(carry, rs):
        u, u_hat, budget, certified = carry
        r, r_hat = rs
        v, s, u = spn_cell(w_r, w_h, r, u, leak, threshold, floor=floor)
        v_hat, s_hat, u_hat = spn_cell(w_r, w_h, r_hat, u_hat, leak, threshold, floor=floor)
        recurrent, input_term = norm_m * budget, jnp.abs((r_hat - r) @ w_r).max()
        budget = recurrent + input_term
        margin = jnp.abs(v - threshold).min()
        certified = certified & (budget < margin)
        out = {
            "budget": budget,
            "input_term": input_term,
            "recurrent_term": recurrent,
            "input_change": jnp.abs(r_hat - r).max(),
            "margin": margin,
            "certified": certified,
            "preserved": jnp.all(s == s_hat),
            "logit_change": jnp.abs((u_hat - u) @ w_pi).max(),
            "logit_bound": norm_pi * budget,
        }
        return (u, u_hat, budget, certified), out

    start = (u0, u0_pert, jnp.abs(u0_pert - u0).max(), jnp.array(True))
    return jax.lax.scan(step, start, (r_clean, r_pert))[1]


def sensory_streams(
    agent_cfg, params: dict, frozen: dict, env_cfg, pool, condition: str, steps: int, key, severity: int = 5
) -> dict:
    """Paired sensory streams over the same physical states: the agent (clean SPN) acts on
    the clean view; the corrupted view of the same state is encoded too. Returns
    {"r": (S, E, D_in), "r_hat": (S, E, D_in), "alive": (S, E) bool} for the E episodes
    of `pool` over at most `steps` steps (alive: the episode had not ended before).
    The six image corruptions share one compiled program (Lower FOV is a second)."""
    from spikenav_jax.evaluation import evaluate

    run = _stream_runner(agent_cfg, env_cfg, condition == "lower_fov", steps, severity)
    return run(params, frozen, pool, key, jnp.int32(evaluate.condition_index(condition)))


@functools.lru_cache(maxsize=8)
def _stream_runner(agent_cfg, env_cfg, lower_fov: bool, steps: int, severity: int):
    from envs.tasks import NavEnv
    from spikenav_jax import agents
    from spikenav_jax.evaluation import episode_loop, evaluate

    agent = agents.make_agent(agent_cfg)
    env = NavEnv(evaluate.condition_env(env_cfg, "clean"), pool=None)
    other = NavEnv(evaluate.condition_env(env_cfg, "lower_fov"), pool=None)  # Lower FOV renders apart
    image = evaluate.image_corrupter(severity)
    constants = agents.spn_constants(agent_cfg)  # the trained run's leak and threshold

    @jax.jit
    def run(params, frozen, pool, key, index):
        encode = lambda obs: agent.apply(
            {"params": params},
            agent.apply(frozen, *agents.sensed(obs), method=agent.features),
            obs["goal"],
            method=lambda m, f, g: m.encoder.fuse(f, g),
        )

        def step(state, carry, first, k_img, k_act):
            obs = state.obs
            if lower_fov:  # the narrower camera's whole view (its depth too)
                seen = jax.vmap(lambda nav: other.observe(nav)[0])(state.pipeline_state)
            else:  # corruptions change the RGB only
                seen = {**obs, "rgb": image(k_img, obs["rgb"], state.pipeline_state.episode.scene.scene_id, index)}
            r, r_hat = encode(obs), encode(seen)
            # the carry starts at rest and no episode restarts: no reset within the stream
            carry_after, (logits, _) = agent.apply(
                {"params": params}, carry, r, jnp.zeros_like(first), *constants, method=agent._core_step
            )
            action = jax.random.categorical(k_act, logits)
            # the core's whole input (the last action's embedding, the same in both streams)
            full = lambda x: agent.apply({"params": params}, carry, x, method=agent.core_input)
            after = agents.noted(agent_cfg, carry_after, action)
            return jax.vmap(env.step)(state, action), after, (full(r), full(r_hat))

        record = lambda before, after, out: {"r": out[0], "r_hat": out[1], "alive": ~before.ended}
        start = episode_loop.start(env, pool, key, lambda n: agents.initial_carry(agent_cfg, n))
        return episode_loop.recorded(step, start, steps, record)[1]

    return run
