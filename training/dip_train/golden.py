"""Golden vectors for Rust parity tests, from a TINY randomly initialised model (not trained).

One command (from training/):  ../.venv/bin/python -m dip_train.golden --out golden

Writes into --out:
- ``tiny_fwd_b{1,8}.onnx``, ``tiny_vjp_b{1,8}.onnx``: the tiny model's graphs (export.py).
- ``tiny_schedule.json``: the 8-step ancestral schedule (diffusion.few_step_schedule) plus the
  normalisation (mean/std of a SYNTHETIC dataset; the sampling run below is in normalised space).
- ``*.bin``: raw little-endian tensors (float32 or int32), listed with shape and dtype in
  ``manifest.json``, which also holds each file's sha256:
  - ``b{B}_{x_t,t,action,hint,mask,v}.bin``: fixed random inputs; ``b{B}_x0.bin``,
    ``b{B}_grad.bin``: JAX outputs of the forward and VJP functions on them.
  - ``sample_x_init.bin`` [1,160,69], ``sample_noise.bin`` [K-1,1,160,69] (the noise added
    after each of the first K-1 steps), ``sample_x0.bin``: the result of one unguided K-step
    ancestral run, action ``sample_action``, hint and mask zero. The posterior update is done
    in float32: x <- coef_x0 * x0_hat + coef_xt * x + sqrt(variance) * noise.
The ControlNet zero links are filled with small random values so the hint path is exercised.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os

import jax
import jax.numpy as jnp
import numpy as np

from . import diffusion, export
from .data import make_synthetic
from .model import TINY, apply, init_params

K_STEPS = 8
SEED = 1234


def tiny_params(seed: int = SEED):
    """TINY model parameters, random, with non-zero ControlNet links."""
    cfg = TINY
    p = init_params(jax.random.key(seed), cfg)
    ks = jax.random.split(jax.random.key(seed + 1), cfg.layers)
    p["control"]["zero"] = [
        {"w": 0.05 * jax.random.normal(k, (cfg.d, cfg.d), jnp.float32),
         "b": 0.01 * jnp.ones((cfg.d,), jnp.float32)} for k in ks]
    return cfg, p


def random_inputs(rng: np.random.Generator, cfg, b: int) -> dict:
    """Fixed random graph inputs for batch b."""
    F, J, P = cfg.frames, cfg.joints, cfg.pose_dim
    mask = (rng.random((b, F, J)) < 0.03).astype(np.float32)
    return {
        "x_t": rng.standard_normal((b, F, P)).astype(np.float32),
        "t": rng.integers(0, cfg.T, b).astype(np.int32),
        "action": rng.integers(0, cfg.n_actions, b).astype(np.int32),
        "hint": (rng.uniform(-1, 1, (b, F, J, 3)) * mask[..., None]).astype(np.float32),
        "mask": mask,
        "v": rng.standard_normal((b, F, P)).astype(np.float32),
    }


def _write(out_dir: str, name: str, a: np.ndarray, manifest: dict) -> None:
    a = np.ascontiguousarray(a)
    dt = {np.dtype(np.float32): "f32", np.dtype(np.int32): "i32"}[a.dtype]
    path = os.path.join(out_dir, name + ".bin")
    a.astype(a.dtype.newbyteorder("<")).tofile(path)
    manifest["tensors"][name] = {"file": name + ".bin", "dtype": dt, "shape": list(a.shape)}


def generate(out_dir: str) -> dict:
    """Write everything listed in the module docstring; returns the manifest."""
    os.makedirs(out_dir, exist_ok=True)
    cfg, params = tiny_params()
    graphs = export.export_model(params, cfg, out_dir, "tiny", batches=(1, 8))
    manifest = {"model": cfg.to_dict(), "seed": SEED, "weights": "random init (NOT trained)",
                "tensors": {}, "graphs": {}}
    fwd = jax.jit(export.forward_fn(params, cfg))
    fv = jax.jit(export.vjp_fn(params, cfg))
    rng = np.random.default_rng(SEED)
    for b in (1, 8):
        inp = random_inputs(rng, cfg, b)
        x0 = np.asarray(fwd(*[inp[k] for k in export.INPUT_NAMES]))
        y, g = fv(*[inp[k] for k in export.INPUT_NAMES + ["v"]])
        for k, v in inp.items():
            _write(out_dir, f"b{b}_{k}", v, manifest)
        _write(out_dir, f"b{b}_x0", x0, manifest)
        _write(out_dir, f"b{b}_vjp_x0", np.asarray(y), manifest)
        _write(out_dir, f"b{b}_grad", np.asarray(g), manifest)

    syn = make_synthetic(16, seed=0)
    sched = diffusion.write_schedule_json(
        os.path.join(out_dir, "tiny_schedule.json"), K_STEPS, cfg.T, syn.mean, syn.std,
        {"normalisation_source": "SYNTHETIC dataset (make_synthetic(16, 0)); golden only"})
    action = 1
    F, J, P = cfg.frames, cfg.joints, cfg.pose_dim
    x_init = rng.standard_normal((1, F, P)).astype(np.float32)
    noise = rng.standard_normal((K_STEPS - 1, 1, F, P)).astype(np.float32)
    zh = np.zeros((1, F, J, 3), np.float32)
    zm = np.zeros((1, F, J), np.float32)
    act = np.array([action], np.int32)

    def den(x, t):
        return np.asarray(fwd(x, np.array([t], np.int32), act, zh, zm))

    x0, traj = ancestral_sample_f32(den, x_init, noise, sched)
    _write(out_dir, "sample_x_init", x_init, manifest)
    _write(out_dir, "sample_noise", noise, manifest)
    _write(out_dir, "sample_x0", x0, manifest)
    _write(out_dir, "sample_traj", np.stack(traj), manifest)
    manifest["sample_action"] = action
    manifest["sample_schedule"] = "tiny_schedule.json"
    for gdesc in graphs:
        fn = os.path.basename(gdesc["path"])
        manifest["graphs"][fn] = {"bytes": gdesc["bytes"], "nodes": gdesc["nodes"]}
    for fn in sorted(os.listdir(out_dir)):
        if fn.endswith((".bin", ".onnx", ".json")) and fn != "manifest.json":
            with open(os.path.join(out_dir, fn), "rb") as f:
                manifest.setdefault("sha256", {})[fn] = hashlib.sha256(f.read()).hexdigest()
    with open(os.path.join(out_dir, "manifest.json"), "w") as f:
        json.dump(manifest, f, indent=1)
    return manifest


def ancestral_sample_f32(denoise, x_init, noises, schedule: dict):
    """K-step ancestral sampling with float32 updates (what the Rust sampler does)."""
    x = np.asarray(x_init, np.float32)
    steps = schedule["steps"]
    traj = []
    for i, st in enumerate(steps):
        traj.append(x.copy())
        x0 = np.asarray(denoise(x, st["t"]), np.float32)
        if i == len(steps) - 1:
            x = x0
        else:
            c0 = np.float32(st["coef_x0"])
            ct = np.float32(st["coef_xt"])
            sd = np.float32(np.sqrt(st["variance"]))
            x = c0 * x0 + ct * x + sd * noises[i]
    return x, traj


def main(argv=None) -> None:
    """CLI entry point."""
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default="golden")
    a = ap.parse_args(argv)
    m = generate(a.out)
    print(f"wrote {len(m['tensors'])} tensors and {len(m['graphs'])} graphs to {a.out}")


if __name__ == "__main__":
    main()


__all__ = ["generate", "tiny_params", "random_inputs", "apply"]
