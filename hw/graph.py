"""The layer inventory of a jitted function, read from its jaxpr, with exact activity.

    layers = graph.inventory(fn, *args)      # evaluates fn's jaxpr on args, layer by layer
    static = graph.inventory(fn, *args, values=False)  # shapes only: what dense mode needs

The jaxpr is interpreted equation by equation (recursing into `scan` bodies, which run
`length` times, `jit`/`pjit` calls, `custom_vjp`/`custom_jvp` calls and the taken branch
of `cond`), so each layer's counts are both the static ones (shapes, dense MACs, bytes)
and the measured ones on these inputs (how many of its inputs were nonzero, and whether
every input was a binary spike): exact integer counts, not estimates. With
`values=False` nothing is evaluated: the walk reads the shapes the jaxpr carries (args
may be `jax.ShapeDtypeStruct`s), so the static counts come in a fraction of the time and
the activity fields are unknown (NaN; `binary` False). A `cond` or `while`, whose path
depends on values, is then refused.

Where a layer's input comes from (`Layer.source`, known on shapes alone): "spikes" when
it is a spike nonlinearity's output (a `custom_vjp` call) moved only by value-preserving
ops (reshape, transpose, slice, pad, concatenation of spike trains, max pooling, ...),
"argument" when it is one of fn's arguments moved the same way, "computed" otherwise
(arithmetic, constants: a recurrent state fn zero-initialises itself is "computed" even
though its values are 0/1). A scan's carry keeps the weakest source it had over the
iterations. `Layer.spike_input` combines it with the measured values; it is what the
operation accounting (`hw.accounting`) charges accumulates for.

Layers (`Layer.kind`):
- "conv" (`conv_general_dilated`) and "matmul" (`dot_general`): MACs = output elements x
  the contraction size; the left operand is the activation, the right one the weights.
- "neuron": a spike nonlinearity (a `custom_vjp` call: the surrogate-gradient Heaviside):
  one membrane update per input element; its nonzero outputs are the spikes.
- "pool" (`reduce_window*`): output elements x window size operations.
- "eltwise": additions and products of whole feature maps (residual sums, BatchNorm's
  affine) outside neuron scans (a LIF scan's arithmetic is its neurons' update).
Counts are totals over the call (the whole batch, every repetition); divide by the batch
for per-sample figures.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import jax
import numpy as np
from jax.extend import core as jcore

_ELTWISE = {"add", "sub", "mul", "max", "min"}
_POOL = {"reduce_window_max", "reduce_window_sum", "reduce_window_min", "reduce_window"}
# a value's provenance, weakest first (see the module's docstring)
SOURCES = ("computed", "argument", "spikes")
# ops that only move or select values (a spike train stays one), with the operands that
# carry the data (None: all of them); the rest are indices, shapes or padding values
_MOVES = {
    "reshape": (0,),
    "broadcast_in_dim": (0,),
    "transpose": (0,),
    "squeeze": (0,),
    "expand_dims": (0,),
    "slice": (0,),
    "dynamic_slice": (0,),
    "gather": (0,),
    "rev": (0,),
    "pad": (0,),
    "convert_element_type": (0,),
    "copy": (0,),
    "copy_p": (0,),
    "reduce_max": (0,),
    "reduce_window_max": (0,),
    "concatenate": None,
    "stack": None,
    "split": (0,),
    "unstack": (0,),
    "tile": (0,),
    "dynamic_update_slice": (0, 1),
    "optimization_barrier": None,
    "sharding_constraint": (0,),
    "device_put": None,
}


def _weakest(sources) -> str:
    return min(sources, key=SOURCES.index, default="computed")


@dataclass
class Layer:
    name: str  # module path (from the name stack) or the primitive
    kind: str  # conv | matmul | neuron | pool | eltwise
    in_shape: tuple
    out_shape: tuple
    weight_shape: tuple = ()
    count: int = 0  # executions during the call (scan lengths multiply)
    macs: float = 0.0  # dense multiply-accumulates (or ops), summed over executions
    valid_macs: float = 0.0  # of which on in-bounds inputs (not padding): XLA's count
    inputs: float = 0.0  # input elements seen, summed over executions
    nonzero: float = 0.0  # of which nonzero
    outputs_nonzero: float = 0.0  # nonzero outputs (a neuron layer's spikes)
    outputs: float = 0.0
    binary: bool = True  # every input seen was 0 or 1
    source: str = "spikes"  # where the input comes from (SOURCES), weakest over executions
    weight_bytes: float = 0.0  # per execution
    in_bytes: float = 0.0  # per execution
    out_bytes: float = 0.0

    @property
    def input_rate(self) -> float:
        return self.nonzero / self.inputs if self.inputs else 0.0

    @property
    def spike_input(self) -> bool:
        """Whether the input is a spike train: a spike nonlinearity's output (by structure;
        trusted on shapes alone, checked against the values when they were seen), or one
        of the function's arguments seen to hold only 0 and 1 (a hand-built spike input)."""
        measured = not np.isnan(self.nonzero)
        if self.source == "spikes":
            return self.binary or not measured
        return self.source == "argument" and measured and self.binary

    @property
    def fan_out(self) -> float:
        """Operations per input element (MACs / inputs)."""
        return self.macs / self.inputs if self.inputs else 0.0


@dataclass
class _Recorder:
    values: bool  # False: invals and outs are avals (shapes only)
    layers: dict = field(default_factory=dict)  # key -> Layer, in first-seen order

    def record(self, key, make, invals, out, macs, valid_macs=None, source="computed"):
        layer = self.layers.get(key)
        if layer is None:
            layer = self.layers[key] = make()
        layer.count += 1
        layer.source = _weakest((layer.source, source))
        layer.macs += float(macs)
        layer.valid_macs += float(macs if valid_macs is None else valid_macs)
        layer.inputs += float(np.prod(np.shape(invals[0])))
        layer.outputs += float(np.prod(np.shape(out)))
        if not self.values:
            layer.nonzero = layer.outputs_nonzero = float("nan")
            layer.binary = False
            return
        x, o = np.asarray(invals[0]), np.asarray(out)
        layer.nonzero += float(np.count_nonzero(x))
        layer.outputs_nonzero += float(np.count_nonzero(o))
        layer.binary &= bool(np.all((x == 0) | (x == 1)))


def _scope(scope: str, eqn) -> str:
    """The module path of an equation: name stacks inside a sub-jaxpr are relative to
    the equation that holds it."""
    own = str(eqn.source_info.name_stack)
    return "/".join(s for s in (scope, own) if s)


def _name(scope: str, eqn, fallback: str) -> str:
    return _scope(scope, eqn) or fallback


def _nbytes(aval) -> float:
    return float(np.prod(aval.shape)) * np.dtype(aval.dtype).itemsize


def _conv_macs(eqn) -> float:
    rhs = eqn.invars[1].aval
    out = eqn.outvars[0].aval
    out_feature_dim = eqn.params["dimension_numbers"].rhs_spec[0]
    return float(np.prod(out.shape)) * float(np.prod(rhs.shape)) / rhs.shape[out_feature_dim]


def _conv_valid_macs(eqn) -> float:
    """MACs whose input tap falls inside the image (padding taps excluded), exactly."""
    p = eqn.params
    dn = p["dimension_numbers"]
    lhs, rhs, out = eqn.invars[0].aval, eqn.invars[1].aval, eqn.outvars[0].aval
    if any(d != 1 for d in p["lhs_dilation"]):
        return _conv_macs(eqn)
    pairs = 1.0
    for i, (n_in, k, o) in enumerate(
        zip(
            [lhs.shape[d] for d in dn.lhs_spec[2:]],
            [rhs.shape[d] for d in dn.rhs_spec[2:]],
            [out.shape[d] for d in dn.out_spec[2:]],
        )
    ):
        lo = p["padding"][i][0]
        s, r = p["window_strides"][i], p["rhs_dilation"][i]
        pos = np.arange(o)[:, None] * s - lo + np.arange(k)[None, :] * r
        pairs *= float(((pos >= 0) & (pos < n_in)).sum())
    batch = lhs.shape[dn.lhs_spec[0]]
    return batch * pairs * rhs.shape[dn.rhs_spec[1]] * rhs.shape[dn.rhs_spec[0]]


def _dot_macs(eqn) -> float:
    (lc, _), _ = eqn.params["dimension_numbers"]
    lhs = eqn.invars[0].aval
    return float(np.prod(eqn.outvars[0].aval.shape)) * float(np.prod([lhs.shape[d] for d in lc]))


def _contains_neuron(jaxpr) -> bool:
    for eqn in jaxpr.eqns:
        if eqn.primitive.name.startswith("custom_vjp_call") or eqn.primitive.name.startswith("custom_jvp_call"):
            return True
        for sub in _subjaxprs(eqn):
            if _contains_neuron(sub):
                return True
    return False


def _subjaxprs(eqn):
    for value in eqn.params.values():
        if isinstance(value, jcore.ClosedJaxpr):
            yield value.jaxpr
        elif isinstance(value, jcore.Jaxpr):
            yield value
        elif isinstance(value, (tuple, list)):
            for v in value:
                if isinstance(v, jcore.ClosedJaxpr):
                    yield v.jaxpr


def _closed(value):
    return (value.jaxpr, value.consts) if isinstance(value, jcore.ClosedJaxpr) else (value, ())


def _eval(jaxpr, consts, args, sources, rec: _Recorder, prefix: tuple, in_neuron_scan: bool, scope: str = ""):
    """Evaluates (or walks) jaxpr; sources: each invar's provenance (SOURCES). Returns
    (outputs, their sources)."""
    env = {}
    src = dict(zip(jaxpr.invars, sources))  # constvars and literals: "computed"

    def source(v):
        return "computed" if isinstance(v, jcore.Literal) else src.get(v, "computed")

    def read(v):
        if not rec.values:
            return v.aval
        return v.val if isinstance(v, jcore.Literal) else env[v]

    for var, val in zip(jaxpr.constvars, consts):
        env[var] = val
    for var, val in zip(jaxpr.invars, args):
        env[var] = val
    # free each value after its last use: a paper-size batch's activations would not
    # all fit in memory at once
    last_use = {}
    for i, eqn in enumerate(jaxpr.eqns):
        for v in eqn.invars:
            if not isinstance(v, jcore.Literal):
                last_use[v] = i
    keep = {v for v in jaxpr.outvars if not isinstance(v, jcore.Literal)}
    for i, eqn in enumerate(jaxpr.eqns):
        invals = [read(v) for v in eqn.invars]
        for v in eqn.invars:
            if not isinstance(v, jcore.Literal) and last_use.get(v) == i and v not in keep:
                env.pop(v, None)
        prim = eqn.primitive.name
        key = prefix + (i,)
        in_src = [source(v) for v in eqn.invars]
        if prim == "scan":
            outs, out_src = _scan(eqn, invals, in_src, rec, key, in_neuron_scan, _scope(scope, eqn))
        elif prim in ("pjit", "jit", "closed_call", "core_call", "remat", "checkpoint"):
            sub, sub_consts = _closed(eqn.params.get("jaxpr", eqn.params.get("call_jaxpr")))
            outs, out_src = _eval(sub, sub_consts, invals, in_src, rec, key, in_neuron_scan, _scope(scope, eqn))
        elif prim.startswith("custom_vjp_call") or prim.startswith("custom_jvp_call"):
            sub, sub_consts = _closed(eqn.params.get("call_jaxpr", eqn.params.get("fun_jaxpr")))
            outs, out_src = _eval(sub, sub_consts, invals, in_src, rec, key, True, _scope(scope, eqn))
            if prim.startswith("custom_vjp_call"):  # the surrogate-gradient spike; a custom_jvp
                out_src = ["spikes"] + list(out_src[1:])  # call (jax.nn.relu) is no spike source
            x = eqn.invars[0].aval
            rec.record(
                key,
                lambda: Layer(
                    _name(scope, eqn, "neuron"),
                    "neuron",
                    x.shape,
                    eqn.outvars[0].aval.shape,
                    in_bytes=_nbytes(x),
                    out_bytes=_nbytes(eqn.outvars[0].aval),
                ),
                invals,
                outs[0],
                np.prod(x.shape),
            )
        elif prim in ("cond", "while") and not rec.values:
            raise ValueError(
                f"inventory(values=False): a {prim} at {_name(scope, eqn, prim)} takes "
                "its path from values; use values=True"
            )
        elif prim == "cond":
            branch = eqn.params["branches"][int(np.asarray(invals[0]))]
            outs, out_src = _eval(
                branch.jaxpr, branch.consts, invals[1:], in_src[1:], rec, key, in_neuron_scan, _scope(scope, eqn)
            )
        elif prim == "while":
            outs, out_src = _while(eqn, invals, in_src, rec, key, in_neuron_scan, _scope(scope, eqn))
        else:
            if not rec.values:
                outs = [v.aval for v in eqn.outvars]
            else:
                outs = eqn.primitive.bind(*invals, **eqn.params)
                outs = outs if eqn.primitive.multiple_results else [outs]
            _record_leaf(eqn, invals, outs[0], rec, key, in_neuron_scan, scope, in_src[0] if in_src else "computed")
            data = _MOVES.get(prim, ())
            moved = _weakest(in_src if data is None else [in_src[j] for j in data if j < len(in_src)])
            out_src = [moved if prim in _MOVES else "computed"] * len(outs)
        for var, val, s in zip(eqn.outvars, outs, out_src):
            env[var] = val
            src[var] = s
    return [read(v) for v in jaxpr.outvars], [source(v) for v in jaxpr.outvars]


def _record_leaf(eqn, invals, out, rec, key, in_neuron_scan, scope, source):
    prim = eqn.primitive.name
    x, o = eqn.invars[0].aval, eqn.outvars[0].aval
    if prim in ("conv_general_dilated", "dot_general"):
        w = eqn.invars[1].aval
        kind = "conv" if prim == "conv_general_dilated" else "matmul"
        macs = _conv_macs(eqn) if kind == "conv" else _dot_macs(eqn)
        valid = _conv_valid_macs(eqn) if kind == "conv" else macs
        rec.record(
            key,
            lambda: Layer(
                _name(scope, eqn, kind),
                kind,
                x.shape,
                o.shape,
                w.shape,
                weight_bytes=_nbytes(w),
                in_bytes=_nbytes(x),
                out_bytes=_nbytes(o),
            ),
            invals,
            out,
            macs,
            valid,
            source,
        )
    elif prim in _POOL:
        window = float(np.prod(eqn.params["window_dimensions"]))
        rec.record(
            key,
            lambda: Layer(
                _name(scope, eqn, "pool"), "pool", x.shape, o.shape, in_bytes=_nbytes(x), out_bytes=_nbytes(o)
            ),
            invals,
            out,
            np.prod(o.shape) * window,
        )
    elif (
        prim in _ELTWISE
        and not in_neuron_scan
        and len(o.shape) >= 3
        and np.prod(o.shape[:-1]) > 1
        and all(getattr(v.aval, "shape", ()) == o.shape for v in eqn.invars)
    ):
        rec.record(
            key,
            lambda: Layer(
                _name(scope, eqn, prim), "eltwise", x.shape, o.shape, in_bytes=2 * _nbytes(x), out_bytes=_nbytes(o)
            ),
            invals,
            out,
            np.prod(o.shape),
        )


def _scan(eqn, invals, sources, rec, key, in_neuron_scan, scope):
    p = eqn.params
    body, body_consts = _closed(p["jaxpr"])
    nc, ncarry = p["num_consts"], p["num_carry"]
    consts, carry, xs = invals[:nc], invals[nc : nc + ncarry], invals[nc + ncarry :]
    c_src, carry_src, xs_src = sources[:nc], sources[nc : nc + ncarry], sources[nc + ncarry :]
    ys_src = ["computed"] * (len(eqn.outvars) - ncarry) if p["length"] == 0 else None
    neuron = in_neuron_scan or _contains_neuron(body)

    def step(args):
        nonlocal carry_src, ys_src
        out, out_src = _eval(
            body, body_consts, args, list(c_src) + list(carry_src) + list(xs_src), rec, key, neuron, scope
        )
        carry_src = [_weakest(pair) for pair in zip(carry_src, out_src[:ncarry])]
        ys_src = out_src[ncarry:] if ys_src is None else [_weakest(pair) for pair in zip(ys_src, out_src[ncarry:])]
        return out

    if not rec.values:  # the body's avals are every iteration's
        for _ in range(p["length"]):
            step([])
        return [v.aval for v in eqn.outvars], carry_src + ys_src
    ys = []
    order = range(p["length"])[::-1] if p["reverse"] else range(p["length"])
    for t in order:
        out = step(list(consts) + list(carry) + [x[t] for x in xs])
        carry, y = out[:ncarry], out[ncarry:]
        ys.append(y)
    if p["reverse"]:
        ys = ys[::-1]
    stacked = [jax.numpy.stack([y[j] for y in ys]) for j in range(len(eqn.outvars) - ncarry)]
    return list(carry) + stacked, carry_src + ys_src


def _while(eqn, invals, sources, rec, key, in_neuron_scan, scope):
    p = eqn.params
    cj, cc = _closed(p["cond_jaxpr"])
    bj, bc = _closed(p["body_jaxpr"])
    cn, bn = p["cond_nconsts"], p["body_nconsts"]
    c_consts, b_consts, carry = invals[:cn], invals[cn : cn + bn], invals[cn + bn :]
    c_src, b_src, carry_src = sources[:cn], sources[cn : cn + bn], list(sources[cn + bn :])
    while bool(
        np.asarray(
            _eval(
                cj,
                cc,
                list(c_consts) + list(carry),
                list(c_src) + carry_src,
                rec,
                key + ("cond",),
                in_neuron_scan,
                scope,
            )[0][0]
        )
    ):
        carry, out_src = _eval(
            bj, bc, list(b_consts) + list(carry), list(b_src) + carry_src, rec, key, in_neuron_scan, scope
        )
        carry_src = [_weakest(pair) for pair in zip(carry_src, out_src)]
    return carry, carry_src


def scale_batch(layers: list[Layer], factor: int) -> list[Layer]:
    """The inventory of a batch `factor` times larger (activations scale, weights do not):
    dense-mode costs need shapes only, so a batch-1 inventory stands for any batch."""
    import dataclasses

    grow = ("macs", "valid_macs", "inputs", "nonzero", "outputs", "outputs_nonzero", "in_bytes", "out_bytes")
    return [dataclasses.replace(l, **{f: getattr(l, f) * factor for f in grow}) for l in layers]


def inventory(fn, *args, values: bool = True) -> list[Layer]:
    """Traces fn(*args), then evaluates its jaxpr on args, recording every layer; with
    values=False, walks it on shapes only (see the module's docstring)."""
    closed = jax.make_jaxpr(fn)(*args)
    rec = _Recorder(values)
    leaves = jax.tree.leaves(args)
    _eval(closed.jaxpr, closed.consts, leaves, ["argument"] * len(leaves), rec, (), False)
    return list(rec.layers.values())


def xla_flops(fn, *args) -> float | None:
    """XLA's own FLOP count of fn compiled (a scan body counted once: compare on
    functions whose loops are unrolled)."""
    cost = jax.jit(fn).lower(*args).compile().cost_analysis()
    if isinstance(cost, (list, tuple)):
        cost = cost[0] if cost else None
    return float(cost["flops"]) if cost and "flops" in cost else None
