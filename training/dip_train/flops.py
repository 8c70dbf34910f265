"""FLOPs of the denoiser: analytic count, count from an exported ONNX graph, onnxruntime timing.

Counts are matrix-product FLOPs (2 per multiply-add); elementwise ops (LayerNorm, GELU,
softmax, residuals) are left out (a few % at these sizes). The forward+VJP graph computes
J^T v for x_t only: each weight product on the x_t path gets one more product of the same
size (dX = dY W^T, no weight gradients); each attention product (QK^T, AV) gets two; the
hint projection and the time MLP do not depend on x_t and get none.

CLI (from training/):
    ../.venv/bin/python -m dip_train.flops --model shipped --export /tmp/shipped --bench
exports a randomly initialised model of that size (timings do not depend on the weights),
prints the analytic count, the count read from the graphs, and the onnxruntime median time
(one thread) with the GFLOP/s it implies.
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np

from .model import ModelConfig


def analytic_flops(cfg: ModelConfig, batch: int = 1) -> dict:
    """{'forward': FLOPs, 'vjp': FLOPs of forward+VJP} for the model with its ControlNet."""
    n = cfg.tokens + 1
    d, ff, L = cfg.d, cfg.ff, cfg.layers
    gp = cfg.group * cfg.pose_dim
    gh = cfg.group * cfg.joints * 4
    weight_layer = n * (4 * d * d + 2 * d * ff)  # qkv, o, ff1, ff2 MACs per layer
    attn_layer = 2 * n * n * d  # QK^T and AV MACs per layer
    on_path_weights = (cfg.tokens * gp * d  # input projection
                       + 2 * L * weight_layer  # base + control layers
                       + L * n * d * d  # zero links
                       + cfg.tokens * d * gp)  # output head
    off_path = cfg.tokens * gh * d + 2 * d * d  # hint projection, time MLP
    attn = 2 * L * attn_layer
    fwd = 2 * batch * (on_path_weights + off_path + attn)
    bwd = 2 * batch * (on_path_weights + 2 * attn)
    return {"forward": int(fwd), "vjp": int(fwd + bwd)}


def graph_flops(path: str) -> int:
    """Matrix-product FLOPs of an ONNX graph (MatMul, Gemm, Einsum), from inferred shapes."""
    import onnx
    from onnx import shape_inference

    m = shape_inference.infer_shapes(onnx.load(path), data_prop=True)
    shapes = {}
    for vi in list(m.graph.value_info) + list(m.graph.input) + list(m.graph.output):
        dims = [dd.dim_value if dd.HasField("dim_value") else None
                for dd in vi.type.tensor_type.shape.dim]
        if None not in dims:
            shapes[vi.name] = dims
    for init in m.graph.initializer:
        shapes[init.name] = list(init.dims)
    total = 0
    for node in m.graph.node:
        if node.op_type in ("MatMul", "Gemm"):
            a, b = shapes.get(node.input[0]), shapes.get(node.input[1])
            if a is None or b is None or not a or not b:
                raise ValueError(f"{path}: no shape for inputs of {node.name}")
            if node.op_type == "Gemm":
                ta = any(at.name == "transA" and at.i for at in node.attribute)
                tb = any(at.name == "transB" and at.i for at in node.attribute)
                m_, k = (a[1], a[0]) if ta else (a[0], a[1])
                n_ = b[0] if tb else b[1]
                total += 2 * m_ * k * n_
            else:
                out = shapes.get(node.output[0])
                k = a[-1]
                total += 2 * int(np.prod(out)) * k
        elif node.op_type == "Einsum":
            if any(name not in shapes for name in node.input):
                raise ValueError(f"{path}: no shape for inputs of {node.name}")
            eq = next(at.s.decode() for at in node.attribute if at.name == "equation")
            lhs = eq.split("->")[0].split(",")
            sizes = {}
            for term, name in zip(lhs, node.input):
                for ch, dim in zip(term.strip(), shapes[name]):
                    sizes[ch] = dim
            total += 2 * int(np.prod(list(sizes.values())))
    return int(total)


def ort_median_ms(path: str, feeds: dict, runs: int = 20, threads: int = 1) -> float:
    """Median wall time of one onnxruntime run, in ms, after 3 warm-up runs."""
    import onnxruntime as ort

    so = ort.SessionOptions()
    so.intra_op_num_threads = threads
    so.inter_op_num_threads = 1
    s = ort.InferenceSession(path, so)
    for _ in range(3):
        s.run(None, feeds)
    ts = []
    for _ in range(runs):
        t0 = time.perf_counter()
        s.run(None, feeds)
        ts.append((time.perf_counter() - t0) * 1e3)
    return float(np.median(ts))


def main(argv=None) -> None:
    """CLI entry point."""
    import jax

    from . import export
    from .golden import random_inputs
    from .model import init_params
    from .train import add_model_args, model_config_from_args

    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    add_model_args(ap)
    ap.add_argument("--batch", type=int, default=1)
    ap.add_argument("--export", help="export a random model of this size into this folder")
    ap.add_argument("--bench", action="store_true", help="time the graphs with onnxruntime")
    ap.add_argument("--runs", type=int, default=20)
    a = ap.parse_args(argv)
    cfg = model_config_from_args(a)
    res = {"model": cfg.to_dict(), "batch": a.batch, "analytic": analytic_flops(cfg, a.batch)}
    if a.export:
        p = init_params(jax.random.key(0), cfg)
        files = export.export_model(p, cfg, a.export, "m", batches=(a.batch,))
        fwd = os.path.join(a.export, f"m_fwd_b{a.batch}.onnx")
        vjp = os.path.join(a.export, f"m_vjp_b{a.batch}.onnx")
        res["graph"] = {"forward": graph_flops(fwd), "vjp": graph_flops(vjp)}
        res["files"] = {os.path.basename(f["path"]): f["bytes"] for f in files}
        if a.bench:
            inp = random_inputs(np.random.default_rng(0), cfg, a.batch)
            names = export.INPUT_NAMES
            tf = ort_median_ms(fwd, {k: inp[k] for k in names}, a.runs)
            tv = ort_median_ms(vjp, {k: inp[k] for k in names + ["v"]}, a.runs)
            res["ort_ms_1thread"] = {"forward": tf, "vjp": tv}
            res["gflops_per_s"] = {"forward": res["analytic"]["forward"] / tf / 1e6,
                                   "vjp": res["analytic"]["vjp"] / tv / 1e6}
    print(json.dumps(res, indent=1))


if __name__ == "__main__":
    main()
