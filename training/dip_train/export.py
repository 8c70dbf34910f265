"""Export a denoiser to ONNX: a forward graph and a forward+VJP graph per fixed batch size.

Recipe from ../shared/design/PROBES.md: jax2onnx (0.17), opset 18, parameters closed over (they
become initializers), integer inputs as int32, one graph per fixed batch size.

Graphs (all float32 unless noted; B fixed per file):
- ``<name>_fwd_b<B>.onnx``: inputs x_t [B,160,69], t [B] int32, action [B] int32,
  hint [B,160,22,3], mask [B,160,22]; output x0 [B,160,69].
- ``<name>_vjp_b<B>.onnx``: the same inputs plus v [B,160,69]; outputs x0 [B,160,69] and
  grad [B,160,69] = J^T v with J = d x0 / d x_t (jax.vjp).

- ``<name>_fwdres_b<B>.onnx`` and ``<name>_bwd_b<B>.onnx`` (the VJP split in two, see
  ``split_vjp_fns``): the forward inputs -> x0 and the R residuals r0..r{R-1} that jax.vjp
  keeps; then (r0..r{R-1}, v) -> grad. Guidance evaluates x0_hat(mu) for the reward and
  then J^T v at the same mu: the split runs the forward once instead of twice (the
  forward+VJP graph recomputes it), with the same result (jax's own residuals).

- ``<name>_<piece>-<mode>_b<B>.onnx`` (``export_layered``, for the batch sizes in ``--layered``,
  default 1): the graph cut at the layer boundaries into ``pre`` (inputs -> h, c),
  ``base<i>`` (h -> y), ``ctrl<i>`` (c -> c_next, z) and ``post`` (h -> x0), each as ``fwd``,
  ``fwdres`` and ``bwd``. Base layer i and ControlNet layer i are independent given layer
  i-1, so the runtime runs the two branches on two threads (``runtime/src/infer/layered.rs``).

``check_ops`` rejects any node outside the default ONNX domain.
"""

from __future__ import annotations

import argparse
import json
import os

import jax
import jax.numpy as jnp
import numpy as np
import onnx

from .model import ModelConfig, apply

INPUT_NAMES = ["x_t", "t", "action", "hint", "mask"]
OPSET = 18


def forward_fn(params, cfg: ModelConfig):
    """(x_t, t, action, hint, mask) -> x0_hat with params closed over."""

    def f(x_t, t, action, hint, mask):
        return apply(params, cfg, x_t, t, action, hint, mask, use_control=True)

    return f


def vjp_fn(params, cfg: ModelConfig):
    """(x_t, t, action, hint, mask, v) -> (x0_hat, J^T v) through jax.vjp in x_t."""
    f = forward_fn(params, cfg)

    def fv(x_t, t, action, hint, mask, v):
        y, pull = jax.vjp(lambda x: f(x, t, action, hint, mask), x_t)
        (g,) = pull(v)
        return y, g

    return fv


def split_vjp(f, specs, n_diff: int, probe_inputs):
    """Any function's VJP split at jax.vjp's residuals: (fwdres, bwd, residual specs).

    ``f(*args)`` returns one array or a tuple and is differentiated in its first ``n_diff``
    arguments (``specs``: a ShapeDtypeStruct per argument). ``fwdres(*args) -> (*outputs,
    r_0, .., r_{R-1})`` and ``bwd(r_0, .., r_{R-1}, *cotangents) -> gradients`` (one array
    when ``n_diff`` is 1, else a list), one cotangent per output. The residuals are the leaves
    of the pullback that jax.vjp returns (a ``jax.tree_util.Partial``). Leaves that do not
    depend on the inputs (weights and values computed from weights only) are found by
    evaluating the pullback at every input tuple of ``probe_inputs`` (at least two) and keeping
    the leaves that are bit-identical in all; they are baked into ``bwd`` as constants instead
    of being passed. Both functions replay one fixed jaxpr (``jax.core.eval_jaxpr``), so the
    leaf order is the same when jax2onnx traces them again.
    """

    def leaves(*args):
        rest = args[n_diff:]
        y, pull = jax.vjp(lambda *d: f(*d, *rest), *args[:n_diff])
        return y, jax.tree_util.tree_flatten(pull)

    runs = [leaves(*inp)[1] for inp in probe_inputs]
    if len(runs) < 2:
        raise ValueError("split_vjp needs at least two probe input tuples")
    L0, tdef = runs[0]
    const = [all(np.array_equal(np.asarray(L0[i]), np.asarray(r[0][i])) for r in runs[1:])
             for i in range(len(L0))]
    var_idx = [i for i, c in enumerate(const) if not c]
    y0 = jax.eval_shape(f, *specs)
    y_leaves, y_tree = jax.tree_util.tree_flatten(y0)
    n_out = len(y_leaves)

    def fr_all(*args):
        y, (ls, _) = leaves(*args)
        return (*jax.tree_util.tree_leaves(y), *ls)

    cj = jax.make_jaxpr(fr_all)(*specs)

    def fwdres(*args):
        outs = jax.core.eval_jaxpr(cj.jaxpr, cj.consts, *args)
        return (*outs[:n_out], *[outs[n_out + i] for i in var_idx])

    def bwd_all(*args):
        ls, cts = args[:len(L0)], args[len(L0):]
        g = jax.tree_util.tree_unflatten(tdef, list(ls))(jax.tree_util.tree_unflatten(y_tree, list(cts)))
        return tuple(g)

    leaf_specs = [jax.ShapeDtypeStruct(np.shape(x), np.asarray(x).dtype) for x in L0]
    ct_specs = [jax.ShapeDtypeStruct(y.shape, y.dtype) for y in y_leaves]
    bj = jax.make_jaxpr(bwd_all)(*leaf_specs, *ct_specs)
    cvals = {i: np.asarray(L0[i]) for i in range(len(L0)) if const[i]}

    def bwd(*args):
        it = iter(args[:len(var_idx)])
        ls = [jnp.asarray(cvals[i]) if const[i] else next(it) for i in range(len(L0))]
        g = jax.core.eval_jaxpr(bj.jaxpr, bj.consts, *ls, *args[len(var_idx):])
        return g[0] if n_diff == 1 else list(g)

    return fwdres, bwd, [leaf_specs[i] for i in var_idx]


def _probe_inputs(cfg: ModelConfig, batch: int, probes: int):
    """Random forward inputs (different x_t, t, hint, mask and every action) for split_vjp."""
    F, J, P = cfg.frames, cfg.joints, cfg.pose_dim
    out = []
    for k in range(max(2, probes)):
        r = np.random.default_rng(1000 + k)
        out.append((jnp.asarray(r.standard_normal((batch, F, P)), jnp.float32),
                    jnp.asarray(r.integers(0, cfg.T, batch), jnp.int32),
                    jnp.full((batch,), k % cfg.n_actions, jnp.int32),
                    jnp.asarray(r.standard_normal((batch, F, J, 3)), jnp.float32),
                    jnp.asarray(r.random((batch, F, J)) < 0.3, jnp.float32)))
    return out


def split_vjp_fns(params, cfg: ModelConfig, batch: int, probes: int = 3):
    """The whole denoiser's VJP split (``split_vjp`` of ``forward_fn`` in x_t):
    ``fwdres(x_t, t, action, hint, mask) -> (x0, r_0, .., r_{R-1})`` and
    ``bwd(r_0, .., r_{R-1}, v) -> J^T v``, and the residual specs."""
    return split_vjp(forward_fn(params, cfg), input_specs(cfg, batch, False), 1,
                     _probe_inputs(cfg, batch, probes))


# The layer pieces (two-thread executor of the runtime): name -> (inputs, outputs). Base layer
# i and ControlNet layer i both read only layer i-1's outputs (model.apply), so the runtime runs
# ``base<i>`` and ``ctrl<i>`` at the same time and adds ``y + z``; the backward pass likewise
# (``base<i>``'s and ``ctrl<i>``'s bwd both need only g_h of layer i+1).
PIECE_MODES = ("fwd", "fwdres", "bwd")


def layer_pieces(params, cfg: ModelConfig, batch: int):
    """[(piece, f, input specs, input names, output names)] in execution order: ``pre``
    (forward inputs -> h, c), ``base<i>`` (h -> y), ``ctrl<i>`` (c -> c_next, z), ``post``
    (h -> x0). Composed as ``h = y_i + z_i`` they equal ``forward_fn`` (tested)."""
    from . import model as M

    if cfg.skip:
        raise ValueError("layer pieces: the skip-path model is not supported (head needs x_t)")
    n, d = cfg.tokens + 1, cfg.d
    hs = jax.ShapeDtypeStruct((batch, n, d), jnp.float32)
    out = [("pre", lambda x, t, a, hi, m: M.embed(params, cfg, x, t, a, hi, m),
            input_specs(cfg, batch, False), INPUT_NAMES, ["h", "c"])]
    for i in range(cfg.layers):
        out.append((f"base{i}", lambda h, i=i: M.base_layer(params, cfg, i, h), [hs], ["h"],
                    ["y"]))
        out.append((f"ctrl{i}", lambda c, i=i: M.control_layer(params, cfg, i, c), [hs], ["c"],
                    ["c_next", "z"]))
    out.append(("post", lambda h: M.head(params, cfg, h), [hs], ["h"], ["x0"]))
    return out


def export_layered(params, cfg: ModelConfig, out_dir: str, name: str, batch: int,
                   probes: int = 3) -> list:
    """Write ``<name>_<piece>-<mode>_b<B>.onnx`` for every layer piece and mode (``fwd``;
    ``fwdres``: outputs and residuals r_i; ``bwd``: residuals and one cotangent ``g_<out>`` per
    output -> ``g_<in>``, the gradient of the first input only)."""
    res = []
    hsh = (batch, cfg.tokens + 1, cfg.d)
    for piece, f, specs, ins, outs in layer_pieces(params, cfg, batch):
        if piece == "pre":
            probe = _probe_inputs(cfg, batch, probes)
        else:
            probe = [(jnp.asarray(np.random.default_rng(2000 + k).standard_normal(hsh),
                                  jnp.float32),) for k in range(max(2, probes))]
        fr, bw, rspecs = split_vjp(f, specs, 1, probe)
        rn = [f"r{i}" for i in range(len(rspecs))]
        cts = [jax.ShapeDtypeStruct(s.shape, s.dtype)
               for s in jax.tree_util.tree_leaves(jax.eval_shape(f, *specs))]
        path = lambda mode: os.path.join(out_dir, f"{name}_{piece}-{mode}_b{batch}.onnx")
        res.append(export_graph(f, specs, ins, outs, path("fwd")))
        res.append(export_graph(fr, specs, ins, outs + rn, path("fwdres")))
        res.append(export_graph(bw, rspecs + cts, rn + [f"g_{o}" for o in outs],
                                [f"g_{ins[0]}"], path("bwd")))
    return res


def input_specs(cfg: ModelConfig, batch: int, with_v: bool):
    """jax.ShapeDtypeStruct list for the graph inputs."""
    F, J, P = cfg.frames, cfg.joints, cfg.pose_dim
    s = [
        jax.ShapeDtypeStruct((batch, F, P), jnp.float32),
        jax.ShapeDtypeStruct((batch,), jnp.int32),
        jax.ShapeDtypeStruct((batch,), jnp.int32),
        jax.ShapeDtypeStruct((batch, F, J, 3), jnp.float32),
        jax.ShapeDtypeStruct((batch, F, J), jnp.float32),
    ]
    if with_v:
        s.append(jax.ShapeDtypeStruct((batch, F, P), jnp.float32))
    return s


def check_ops(model: onnx.ModelProto, path: str = "<model>") -> list[str]:
    """Sorted op types; raises ValueError on a non-standard domain."""
    ops = set()
    for n in model.graph.node:
        if n.domain not in ("", "ai.onnx"):
            raise ValueError(f"{path}: node {n.name} op {n.op_type} in domain '{n.domain}'")
        ops.add(n.op_type)
    for o in model.opset_import:
        if o.domain in ("", "ai.onnx") and o.version < OPSET:
            raise ValueError(f"{path}: opset {o.version} < {OPSET}")
    return sorted(ops)


def _strip_value_info(m: onnx.ModelProto) -> None:
    # Intermediate value_info only helps shape inference, which tract does itself.
    del m.graph.value_info[:]


def shrink_broadcast_initializers(m: onnx.ModelProto, min_elems: int = 256) -> int:
    """Replace initializers that are broadcasts (constant along some axes) by Expand nodes.

    jax2onnx constant-folds the broadcasts of weights that the VJP keeps as residuals (e.g.
    LayerNorm gains broadcast to [B, tokens, d]); at batch 8 they triple the file. Each such
    initializer is stored with those axes reduced to size 1 and re-expanded by a standard
    ``Expand`` node, which is exact. Returns the number of initializers rewritten.
    """
    from onnx import helper, numpy_helper

    new_inits, new_nodes, count = [], [], 0
    for init in list(m.graph.initializer):
        a = numpy_helper.to_array(init)
        if a.size < min_elems or a.ndim < 2:
            new_inits.append(init)
            continue
        small = a
        for ax in range(a.ndim):
            if small.shape[ax] > 1:
                first = np.take(small, [0], axis=ax)
                if np.array_equal(small, np.broadcast_to(first, small.shape)):
                    small = first
        if small.size == a.size:
            new_inits.append(init)
            continue
        count += 1
        sname, shp = init.name + "__small", init.name + "__shape"
        new_inits.append(numpy_helper.from_array(np.ascontiguousarray(small), sname))
        new_inits.append(numpy_helper.from_array(np.array(a.shape, np.int64), shp))
        new_nodes.append(helper.make_node("Expand", [sname, shp], [init.name],
                                          name=init.name + "__expand"))
    if count:
        del m.graph.initializer[:]
        m.graph.initializer.extend(new_inits)
        nodes = new_nodes + list(m.graph.node)
        del m.graph.node[:]
        m.graph.node.extend(nodes)
    return count


def export_graph(fn, specs, names_in, names_out, path: str) -> dict:
    """Convert one function and write it; returns {'path', 'bytes', 'ops', 'nodes'}."""
    from jax2onnx import to_onnx

    m = to_onnx(fn, specs, opset=OPSET, input_names=names_in, output_names=names_out,
                model_name=os.path.splitext(os.path.basename(path))[0])
    _strip_value_info(m)
    shrink_broadcast_initializers(m)
    ops = check_ops(m, path)
    onnx.checker.check_model(m)
    onnx.save(m, path)
    return {"path": path, "bytes": os.path.getsize(path), "ops": ops, "nodes": len(m.graph.node)}


def export_model(params, cfg: ModelConfig, out_dir: str, name: str, batches=(1, 8),
                 split: bool = True, layered=(1,)) -> list:
    """Write forward and VJP graphs (and, with ``split``, the fwdres/bwd pair) for each
    batch size, and the layer pieces (``export_layered``) for the batch sizes in
    ``layered`` that are exported; returns their descriptions."""
    os.makedirs(out_dir, exist_ok=True)
    res = []
    for b in batches:
        res.append(export_graph(forward_fn(params, cfg), input_specs(cfg, b, False),
                                INPUT_NAMES, ["x0"],
                                os.path.join(out_dir, f"{name}_fwd_b{b}.onnx")))
        res.append(export_graph(vjp_fn(params, cfg), input_specs(cfg, b, True),
                                INPUT_NAMES + ["v"], ["x0", "grad"],
                                os.path.join(out_dir, f"{name}_vjp_b{b}.onnx")))
        if split:
            fr, bw, rspecs = split_vjp_fns(params, cfg, b)
            rn = [f"r{i}" for i in range(len(rspecs))]
            res.append(export_graph(fr, input_specs(cfg, b, False), INPUT_NAMES, ["x0"] + rn,
                                    os.path.join(out_dir, f"{name}_fwdres_b{b}.onnx")))
            res.append(export_graph(bw, rspecs + [input_specs(cfg, b, True)[-1]], rn + ["v"],
                                    ["grad"], os.path.join(out_dir, f"{name}_bwd_b{b}.onnx")))
        if b in layered and cfg.layers > 0 and not cfg.skip:
            res += export_layered(params, cfg, out_dir, name, b)
    return res


def main(argv=None) -> None:
    """CLI: export a trained checkpoint (its run dir's config.json gives the model)."""
    from .train import load_params

    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--ckpt", required=True)
    ap.add_argument("--config", help="config.json of the run (default: next to --ckpt)")
    ap.add_argument("--out", required=True)
    ap.add_argument("--name", default="student")
    ap.add_argument("--batches", default="1,8")
    ap.add_argument("--no-split", action="store_true", help="skip the fwdres/bwd graphs")
    ap.add_argument("--layered", default="1",
                    help="batch sizes that also get the layer pieces ('' for none)")
    a = ap.parse_args(argv)
    cpath = a.config or os.path.join(os.path.dirname(a.ckpt), "config.json")
    with open(cpath) as f:
        cfg = ModelConfig.from_dict(json.load(f)["model"])
    params = load_params(a.ckpt, cfg)
    res = export_model(params, cfg, a.out, a.name, [int(x) for x in a.batches.split(",")],
                       split=not a.no_split,
                       layered=[int(x) for x in a.layered.split(",") if x])
    print(json.dumps(res, indent=1))


if __name__ == "__main__":
    main()


__all__ = ["export_model", "export_layered", "layer_pieces", "split_vjp", "forward_fn", "vjp_fn", "split_vjp_fns", "check_ops", "input_specs", "np"]
