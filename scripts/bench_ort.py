#!/usr/bin/env python3
"""onnxruntime side of the chunk bench, and this machine's matrix-product peak.

Measures, in one process run (so the machine's load is the same for all of it):
  1. f32 sgemm GFLOP/s (numpy / its BLAS; n x n, best of several) with 1 thread and with all
     threads (each in a subprocess, the thread count fixed by environment before numpy loads);
  2. matrix-product FLOPs of the forward and forward+VJP graphs (dip_train.flops.graph_flops);
  3. onnxruntime median time per forward and per forward+VJP call, batch 1, 1 thread;
then, unless --no-tract, runs the Rust bench (`cargo bench -p dip-runtime --bench sampler`)
with DIP_BENCH_ORT_JSON pointing at these results, so its table has the tract / onnxruntime
ratio and the FLOP floor of the chunk measured in the same run.

Model folder (--model): a package (manifest.json, training/dip_train/package.py) or a raw
export (<name>_{fwd,vjp}_b1.onnx and <name>_schedule.json). Default: ./models when it has a
manifest, else the tiny golden package.

    .venv/bin/python scripts/bench_ort.py --model /tmp/shipped_pkg [--out docs/perf]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), ".."))
sys.path.insert(0, os.path.join(ROOT, "training"))

SGEMM = r"""
import json, sys, time
import numpy as np
n = int(sys.argv[1]); reps = int(sys.argv[2])
rng = np.random.default_rng(0)
a = rng.standard_normal((n, n), dtype=np.float32)
b = rng.standard_normal((n, n), dtype=np.float32)
c = a @ b
best = float("inf")
for _ in range(reps):
    t0 = time.perf_counter(); c = a @ b; best = min(best, time.perf_counter() - t0)
print(json.dumps({"n": n, "best_s": best, "gflops": 2.0 * n ** 3 / best / 1e9}))
"""


def sgemm_gflops(threads: int, n: int = 2048, reps: int = 8) -> dict:
    """Best-of-`reps` n x n float32 matmul GFLOP/s with `threads` BLAS threads."""
    env = dict(os.environ)
    for k in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        env[k] = str(threads)
    out = subprocess.run([sys.executable, "-c", SGEMM, str(n), str(reps)], env=env,
                         check=True, capture_output=True, text=True).stdout
    r = json.loads(out.strip().splitlines()[-1])
    r["threads"] = threads
    return r


def model_graphs(model: str, name: str) -> tuple[str, str, str]:
    """(fwd_b1, vjp_b1, label) of a package or raw export folder."""
    mpath = os.path.join(model, "manifest.json")
    if os.path.isfile(mpath):
        with open(mpath) as f:
            m = json.load(f)
        if m.get("format") == "dip-model-package/1":
            g = m["graphs"]
            return (os.path.join(model, g["fwd_b1"]["file"]),
                    os.path.join(model, g["vjp_b1"]["file"]), f"package {m.get('name')}")
    return (os.path.join(model, f"{name}_fwd_b1.onnx"),
            os.path.join(model, f"{name}_vjp_b1.onnx"), f"export {name}")


def split_graphs(model: str):
    """(fwdres_b1, bwd_b1) of a package that has the VJP split, else None."""
    mpath = os.path.join(model, "manifest.json")
    if not os.path.isfile(mpath):
        return None
    with open(mpath) as f:
        g = json.load(f).get("graphs", {})
    if "fwdres_b1" in g and "bwd_b1" in g:
        return (os.path.join(model, g["fwdres_b1"]["file"]),
                os.path.join(model, g["bwd_b1"]["file"]))
    return None


def ort_times(path: str, feeds: dict, runs: int) -> dict:
    """Median / min ms of one onnxruntime call (1 intra-op thread) after 3 warm-ups."""
    import numpy as np
    import onnxruntime as ort

    so = ort.SessionOptions()
    so.intra_op_num_threads = 1
    so.inter_op_num_threads = 1
    s = ort.InferenceSession(path, so)
    for _ in range(3):
        s.run(None, feeds)
    ts = []
    for _ in range(runs):
        t0 = time.perf_counter()
        s.run(None, feeds)
        ts.append((time.perf_counter() - t0) * 1e3)
    return {"median_ms": float(np.median(ts)), "min_ms": float(np.min(ts)), "runs": runs}


def default_model() -> str:
    """./models when it holds a package, else the tiny golden package."""
    m = os.path.join(ROOT, "models")
    if os.path.isfile(os.path.join(m, "manifest.json")):
        return m
    return os.path.join(ROOT, "training", "golden", "packaged")


def main(argv=None) -> int:
    """CLI entry point."""
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--model", default=None, help="package or export folder")
    ap.add_argument("--name", default="student", help="file prefix of a raw export")
    ap.add_argument("--runs", type=int, default=30)
    ap.add_argument("--sgemm-n", type=int, default=2048)
    ap.add_argument("--threads", type=int, default=os.cpu_count() or 1,
                    help="thread count of the all-threads sgemm")
    ap.add_argument("--out", help="folder for ort.json (and the Rust bench's table and plot)")
    ap.add_argument("--no-tract", action="store_true", help="do not run the Rust bench")
    a = ap.parse_args(argv)

    import numpy as np

    from dip_train import export
    from dip_train.flops import graph_flops
    from dip_train.golden import random_inputs
    from dip_train.model import ModelConfig

    model = os.path.abspath(a.model or default_model())
    fwd, vjp, label = model_graphs(model, a.name)
    for p in (fwd, vjp):
        if not os.path.isfile(p):
            print(f"{p}: graph not found", file=sys.stderr)
            return 2
    cfg = ModelConfig()  # graph inputs only depend on frames / joints / pose_dim / T / actions
    inp = random_inputs(np.random.default_rng(0), cfg, 1)
    names = export.INPUT_NAMES
    res = {"model": model, "label": label, "host_load_1min": os.getloadavg()[0],
           "sgemm": [sgemm_gflops(1, a.sgemm_n), sgemm_gflops(a.threads, a.sgemm_n)],
           "flops": {"forward": graph_flops(fwd), "vjp": graph_flops(vjp)},
           "ort": {"forward": ort_times(fwd, {k: inp[k] for k in names}, a.runs),
                   "vjp": ort_times(vjp, {k: inp[k] for k in names + ["v"]}, a.runs)},
           "ort_version": __import__("onnxruntime").__version__}
    split = split_graphs(model)
    if split:
        # The VJP split: fwdres at the same inputs, then bwd on its residual outputs + v.
        import onnxruntime as ort

        fr, bw = split
        so = ort.SessionOptions()
        so.intra_op_num_threads = 1
        so.inter_op_num_threads = 1
        outs = ort.InferenceSession(fr, so).run(None, {k: inp[k] for k in names})
        bnames = [i.name for i in ort.InferenceSession(bw, so).get_inputs()]
        bfeeds = dict(zip(bnames, list(outs[1:]) + [inp["v"]]))
        res["ort"]["fwdres"] = ort_times(fr, {k: inp[k] for k in names}, a.runs)
        res["ort"]["bwd"] = ort_times(bw, bfeeds, a.runs)
        res["flops"]["fwdres"] = graph_flops(fr)
        res["flops"]["bwd"] = graph_flops(bw)
    out = os.path.abspath(a.out or "/tmp")  # cargo runs the bench in runtime/
    os.makedirs(out, exist_ok=True)
    jpath = os.path.join(out, "ort.json")
    with open(jpath, "w") as f:
        json.dump(res, f, indent=1)
    print(json.dumps(res, indent=1))
    if a.no_tract:
        return 0
    env = dict(os.environ, DIP_BENCH_MODEL=model, DIP_BENCH_NAME=a.name,
               DIP_BENCH_ORT_JSON=jpath, DIP_BENCH_OUT=out)
    cmd = ["cargo", "bench", "-p", "dip-runtime", "--bench", "sampler"]
    print("running:", " ".join(cmd), flush=True)
    return subprocess.run(cmd, cwd=ROOT, env=env).returncode


if __name__ == "__main__":
    sys.exit(main())
