"""Model scale: dense MACs per navigation step and effective synaptic operations.

Counting convention (the SNN literature's): every convolution and matrix product is
listed with its dense multiply-accumulates for one navigation step of one agent. A
layer whose input is real-valued (the stem on the image, the goal features, the SPN's
W_r on the fused r and W_h on the real state u, every ANN layer) costs MACs; a layer
whose input is binary spikes costs accumulates only, one per nonzero input per
connection: ACs = (measured fraction of nonzero inputs) x dense MACs. T counts as
work: the spiking backbone's layers run T times (their dense MACs include T), while its
stem runs once (direct encoding). FLOPs = 2 x MACs. Energy at 45 nm (Horowitz 2014):
E = 4.6 pJ x MACs + 0.9 pJ x ACs.
"""
from __future__ import annotations

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np

from spikenav_jax import agents
from spikenav_jax.config import AgentConfig

E_MAC_PJ, E_AC_PJ = 4.6, 0.9


def inventory(cfg: AgentConfig, variables, rgb, goal) -> list[dict]:
    """Runs one navigation step on a batch (B, H, W, 3) and lists every Conv/Dense
    layer (and the SPN's two products) with per-agent dense MACs and input statistics."""
    agent = agents.make_agent(cfg)
    batch = rgb.shape[0]
    rows: list[dict] = []

    def record(next_fun, args, kwargs, context):
        out = next_fun(*args, **kwargs)
        mod = context.module
        if context.method_name == "__call__" and isinstance(mod, (nn.Conv, nn.Dense)):
            x = np.asarray(args[0])
            kernel = mod.variables["params"]["kernel"].shape
            fan_in = int(np.prod(kernel[:-1]))
            rows.append({"layer": "/".join(mod.path), "kind": type(mod).__name__.lower(),
                         "in_shape": list(x.shape), "out_shape": list(np.shape(out)),
                         "dense_macs": np.prod(np.shape(out)[:-1]) * fan_in * kernel[-1] / batch,
                         "nonzero": float(np.mean(x != 0)),
                         # spikes: a 0/1 input inside the encoder (a zero recurrent
                         # state is 0/1 too, but is no spike train)
                         "binary": bool(mod.path[0] == "encoder" and np.isin(x, (0.0, 1.0)).all())})
        return out

    carry = agents.initial_carry(cfg, batch)
    with nn.intercept_methods(record):
        agent.apply(variables, rgb, goal, carry, jnp.zeros((batch,), bool))
    if cfg.core == "spn":  # spn_cell's products are plain matmuls, not modules
        for name, fan_in in (("core/w_r", cfg.d_in), ("core/w_h", cfg.hidden)):
            rows.append({"layer": name, "kind": "matmul", "in_shape": [batch, fan_in],
                         "out_shape": [batch, cfg.hidden], "dense_macs": float(fan_in * cfg.hidden),
                         "nonzero": 1.0, "binary": False})
    return rows


def summary(rows: list[dict]) -> dict:
    """Dense MACs/FLOPs, effective MACs and ACs, and the 45 nm energy of one step."""
    dense = sum(r["dense_macs"] for r in rows)
    acs = sum(r["dense_macs"] * r["nonzero"] for r in rows if r["binary"])
    macs = sum(r["dense_macs"] for r in rows if not r["binary"])
    spiking_in = [r for r in rows if r["binary"]]
    rate = (sum(r["dense_macs"] * r["nonzero"] for r in spiking_in) /
            max(sum(r["dense_macs"] for r in spiking_in), 1.0))
    return {"dense_macs": dense, "dense_flops": 2 * dense, "effective_macs": macs, "effective_acs": acs,
            "effective_ops": macs + acs, "mean_input_spike_rate": rate if spiking_in else None,
            "energy_uj": (E_MAC_PJ * macs + E_AC_PJ * acs) * 1e-6}


def xla_flops(cfg: AgentConfig, variables, rgb, goal) -> float:
    """XLA's own count of a step's floating point operations, per agent (a cross-check:
    it adds the elementwise work, and counts a scan's body once)."""
    agent = agents.make_agent(cfg)
    batch = rgb.shape[0]
    f = jax.jit(lambda v, x, g: agent.apply(v, x, g, agents.initial_carry(cfg, batch),
                                            jnp.zeros((batch,), bool)))
    cost = f.lower(variables, rgb, goal).compile().cost_analysis()
    cost = cost[0] if isinstance(cost, (list, tuple)) else cost
    return float(cost.get("flops", float("nan"))) / batch
