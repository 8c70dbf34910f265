"""Export of a tiny model: standard ops only, opset 18, runs in onnxruntime and matches JAX."""

import dataclasses
import os

import jax
import numpy as np
import onnx
import onnxruntime as ort
import pytest

from dip_train import export
from dip_train.golden import random_inputs, tiny_params
from dip_train.model import apply, init_params


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    cfg, p = tiny_params(seed=7)
    out = tmp_path_factory.mktemp("onnx")
    res = export.export_model(p, cfg, str(out), "t", batches=(2,))
    return cfg, p, {r["path"].rsplit("_", 2)[-2]: r for r in res}


def _rel(a, b):
    return float(np.abs(a - b).max() / np.abs(b).max())


def test_exported_graphs_use_only_standard_ops_at_opset_18(exported):
    _, _, res = exported
    assert set(res) == {"fwd", "vjp", "fwdres", "bwd"}
    for kind, r in res.items():
        m = onnx.load(r["path"])
        assert all(n.domain in ("", "ai.onnx") for n in m.graph.node)
        assert max(o.version for o in m.opset_import if o.domain in ("", "ai.onnx")) >= 18
        if kind == "bwd":  # residuals r0..r{R-1} and v
            assert [i.name for i in m.graph.input][-1] == "v"
            continue
        kinds = {i.name: i.type.tensor_type.elem_type for i in m.graph.input}
        assert kinds["t"] == onnx.TensorProto.INT32 and kinds["action"] == onnx.TensorProto.INT32
        assert len(m.graph.initializer) > 0  # weights are initializers, not inputs
        assert [i.name for i in m.graph.input][:5] == export.INPUT_NAMES


def test_onnxruntime_matches_jax_for_forward_and_vjp(exported):
    cfg, p, res = exported
    inp = random_inputs(np.random.default_rng(3), cfg, 2)
    fwd = ort.InferenceSession(res["fwd"]["path"])
    vjp = ort.InferenceSession(res["vjp"]["path"])
    names = export.INPUT_NAMES
    (y,) = fwd.run(None, {k: inp[k] for k in names})
    y_ref = np.asarray(jax.jit(export.forward_fn(p, cfg))(*[inp[k] for k in names]))
    assert _rel(y, y_ref) < 1e-4
    y2, g = vjp.run(None, {k: inp[k] for k in names + ["v"]})
    y2_ref, g_ref = jax.jit(export.vjp_fn(p, cfg))(*[inp[k] for k in names + ["v"]])
    assert _rel(y2, np.asarray(y2_ref)) < 1e-4
    assert _rel(g, np.asarray(g_ref)) < 1e-4


def test_vjp_split_at_the_residuals_matches_jax_vjp_in_jax_and_onnxruntime(exported):
    cfg, p, res = exported
    names = export.INPUT_NAMES
    fr_j, bw_j, rspecs = export.split_vjp_fns(p, cfg, 2)
    for seed in (4, 5):  # two different inputs: the baked constants hold for both
        inp = random_inputs(np.random.default_rng(seed), cfg, 2)
        y_ref, g_ref = jax.jit(export.vjp_fn(p, cfg))(*[inp[k] for k in names + ["v"]])
        outs = fr_j(*[inp[k] for k in names])
        assert len(outs) == 1 + len(rspecs)
        assert _rel(np.asarray(outs[0]), np.asarray(y_ref)) < 1e-5
        assert _rel(np.asarray(bw_j(*outs[1:], inp["v"])), np.asarray(g_ref)) < 1e-5
        fr = ort.InferenceSession(res["fwdres"]["path"])
        bw = ort.InferenceSession(res["bwd"]["path"])
        o = fr.run(None, {k: inp[k] for k in names})
        bnames = [i.name for i in bw.get_inputs()]
        (g,) = bw.run(None, dict(zip(bnames, o[1:] + [inp["v"]])))
        assert _rel(o[0], np.asarray(y_ref)) < 1e-4
        assert _rel(g, np.asarray(g_ref)) < 1e-4
    # The weights are baked into bwd, not passed as residuals.
    for w in jax.tree_util.tree_leaves(p):
        w = np.asarray(w)
        assert not any(r.shape == w.shape and np.array_equal(r, w) for r in o[1:])


def test_broadcast_initializers_are_stored_small_and_expanded_exactly():
    from onnx import helper, numpy_helper

    big = np.broadcast_to(np.arange(8, dtype=np.float32)[None, None, :], (4, 16, 8)).copy()
    x = helper.make_tensor_value_info("x", onnx.TensorProto.FLOAT, [4, 16, 8])
    y = helper.make_tensor_value_info("y", onnx.TensorProto.FLOAT, [4, 16, 8])
    g = helper.make_graph([helper.make_node("Mul", ["x", "c"], ["y"])], "g", [x], [y],
                          [numpy_helper.from_array(big, "c")])
    m = helper.make_model(g, opset_imports=[helper.make_opsetid("", 18)])
    assert export.shrink_broadcast_initializers(m) == 1
    sizes = {i.name: int(np.prod(i.dims)) for i in m.graph.initializer}
    assert sizes["c__small"] == 8
    xin = np.random.default_rng(0).standard_normal((4, 16, 8)).astype(np.float32)
    (out,) = ort.InferenceSession(m.SerializeToString()).run(None, {"x": xin})
    np.testing.assert_array_equal(out, xin * big)


def _compose(run, cfg, inp, v):
    """Forward and VJP of the whole denoiser from the layer pieces, the way the runtime's
    two-thread executor composes them; ``run(piece, mode, *args)`` runs one piece."""
    L = cfg.layers
    keep = {}
    o = run("pre", "fwdres", *[inp[k] for k in export.INPUT_NAMES])
    h, c, keep["pre"] = o[0], o[1], o[2:]
    for i in range(L):
        ob = run(f"base{i}", "fwdres", h)
        oc = run(f"ctrl{i}", "fwdres", c)
        keep[f"base{i}"], keep[f"ctrl{i}"] = ob[1:], oc[2:]
        h, c = ob[0] + oc[1], oc[0]
    o = run("post", "fwdres", h)
    x0, keep["post"] = o[0], o[1:]
    (gh,) = run("post", "bwd", *keep["post"], v)
    gc = np.zeros_like(gh)
    for i in reversed(range(L)):
        (gc,) = run(f"ctrl{i}", "bwd", *keep[f"ctrl{i}"], gc, gh)
        (gh,) = run(f"base{i}", "bwd", *keep[f"base{i}"], gh)
    (gx,) = run("pre", "bwd", *keep["pre"], gh, gc)
    fwd_only = run("pre", "fwd", *[inp[k] for k in export.INPUT_NAMES])
    h, c = fwd_only
    for i in range(L):
        (y,) = run(f"base{i}", "fwd", h)
        c, z = run(f"ctrl{i}", "fwd", c)
        h = y + z
    (x0_fwd,) = run("post", "fwd", h)
    return np.asarray(x0), np.asarray(gx), np.asarray(x0_fwd)


def test_layer_pieces_compose_to_the_forward_and_vjp_in_onnxruntime(tmp_path):
    cfg, p = tiny_params(seed=11)
    cfg = dataclasses.replace(cfg, layers=2)
    p = init_params(jax.random.PRNGKey(3), cfg)
    # Non-zero ControlNet links, so the branch matters.
    p["control"]["zero"] = [{"w": 0.05 * jax.random.normal(jax.random.PRNGKey(9 + i), z["w"].shape),
                             "b": z["b"] + 0.01} for i, z in enumerate(p["control"]["zero"])]
    res = export.export_model(p, cfg, str(tmp_path), "t", batches=(2,), layered=(2,))
    files = {os.path.basename(r["path"]) for r in res}
    for piece in ["pre", "post"] + [f"{k}{i}" for i in range(2) for k in ("base", "ctrl")]:
        for mode in export.PIECE_MODES:
            assert f"t_{piece}-{mode}_b2.onnx" in files
    sessions = {}

    def run(piece, mode, *args):
        key = (piece, mode)
        if key not in sessions:
            sessions[key] = ort.InferenceSession(str(tmp_path / f"t_{piece}-{mode}_b2.onnx"))
        s = sessions[key]
        names = [i.name for i in s.get_inputs()]
        assert len(names) == len(args), (piece, mode, names)
        return s.run(None, dict(zip(names, [np.asarray(a) for a in args])))

    for seed in (4, 5):
        inp = random_inputs(np.random.default_rng(seed), cfg, 2)
        y_ref, g_ref = jax.jit(export.vjp_fn(p, cfg))(*[inp[k] for k in export.INPUT_NAMES + ["v"]])
        x0, gx, x0_fwd = _compose(run, cfg, inp, inp["v"])
        assert _rel(x0, np.asarray(y_ref)) < 1e-4
        assert _rel(x0_fwd, np.asarray(y_ref)) < 1e-4
        assert _rel(gx, np.asarray(g_ref)) < 1e-4
    # A wrong link (ControlNet left out) is detected: the test can fail.
    assert _rel(np.asarray(jax.jit(lambda *a: apply(p, cfg, *a, use_control=False))(
        *[inp[k] for k in export.INPUT_NAMES])), np.asarray(y_ref)) > 1e-3
