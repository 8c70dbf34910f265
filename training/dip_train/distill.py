"""Few-step student by PROGRESSIVE DISTILLATION of the x0-predicting teacher.

Method: Salimans & Ho, "Progressive Distillation for Fast Sampling of Diffusion Models",
ICLR 2022 (Algorithm 2), in its x0 parameterisation, on the discrete cosine schedule of
``diffusion.py``. One stage halves the number of steps: a student initialised from the teacher
learns to do in one DDIM step (Song et al. 2021, eta = 0) from tau^N_k to tau^N_{k-1} what the
teacher does in two DDIM steps tau^{2N}_{2k} -> tau^{2N}_{2k-1} -> tau^{2N}_{2k-2} (the
respaced schedules nest, see diffusion.respaced_timesteps). With alpha = sqrt(ab),
sigma = sqrt(1 - ab), the student's x0 target is
    x~ = (x_s'' - (sigma_s''/sigma_t) x_t) / (alpha_s'' - (sigma_s''/sigma_t) alpha_t)
and the loss is the x0 error weighted by max(SNR(t), 1) ("truncated SNR" weighting of the
paper). Stages run 2N = ``--from-steps`` (default 64: the base teacher is used with a 64-step
DDIM sampler) down to ``--to-steps`` (default 8): 64 -> 32 -> 16 -> 8.

Sampling the student: the runtime uses its x0 prediction inside the DDPM ancestral posterior
of the K-step respaced schedule (``diffusion.few_step_schedule``, written to JSON by
``--schedule-out``), i.e. DDIM with eta = 1, so DIP keeps its stochastic steps and posterior
variances. Distillation targets are the deterministic (eta = 0) trajectory; the quality report
must compare the student at eta = 1 with the teacher, and with the NATIVE few-step baseline
(the base model used directly with the same K-step ancestral schedule, no distillation).
Both base and ControlNet parameters of the student are trained; hints are sampled as in
ControlNet training so the student keeps following them.
"""

from __future__ import annotations

import argparse
import json
import os
import time

import jax
import jax.numpy as jnp
import numpy as np
import optax

from . import diffusion
from .data import Batcher, load_dataset
from .model import ModelConfig, apply
from .train import (
    CheckpointError,
    latest_checkpoint,
    load_checkpoint,
    load_params,
    make_optimizer,
    save_checkpoint,
)


def _coefs(cfg: ModelConfig, n_steps: int):
    """alpha, sigma at tau^n_k for k = 0..n (k = 0 is the clean end: alpha 1, sigma 0)."""
    ab = diffusion.cosine_alpha_bar(cfg.T)
    taus = diffusion.respaced_timesteps(n_steps, cfg.T)
    a = np.concatenate([[1.0], np.sqrt(ab[taus])])
    s = np.concatenate([[0.0], np.sqrt(1.0 - ab[taus])])
    t = np.concatenate([[0], taus])
    return (jnp.asarray(a, jnp.float32), jnp.asarray(s, jnp.float32), jnp.asarray(t, jnp.int32))


def ddim_step(x0_hat, x_t, a_t, s_t, a_s, s_s):
    """Deterministic DDIM update from (a_t, s_t) to (a_s, s_s), per-batch [B,1,1] coefficients."""
    eps = (x_t - a_t * x0_hat) / s_t
    return a_s * x0_hat + s_s * eps


def pd_target(x_t, x_end, a_t, s_t, a_s, s_s):
    """The x0 whose single DDIM step from (x_t, t) lands on x_end at s (Salimans & Ho eq. 8)."""
    ratio = s_s / s_t
    return (x_end - ratio * x_t) / (a_s - ratio * a_t)


def pd_loss(student, teacher, cfg: ModelConfig, batch, key, n_student: int):
    """Progressive-distillation loss for a student with n_student steps."""
    a2, s2, t2 = _coefs(cfg, 2 * n_student)
    x0 = batch["x0"]
    b = x0.shape[0]
    kk, kn = jax.random.split(key)
    k = jax.random.randint(kk, (b,), 1, n_student + 1)  # student step index
    i = 2 * k  # teacher index of the same timestep
    r = lambda v: v[:, None, None]  # noqa: E731
    eps = jax.random.normal(kn, x0.shape, jnp.float32)
    x_t = r(a2[i]) * x0 + r(s2[i]) * eps
    args = (batch["action"], batch["hint"], batch["mask"])
    tp = jax.lax.stop_gradient(teacher)
    x0_1 = apply(tp, cfg, x_t, t2[i], *args)
    x_mid = ddim_step(x0_1, x_t, r(a2[i]), r(s2[i]), r(a2[i - 1]), r(s2[i - 1]))
    x0_2 = apply(tp, cfg, x_mid, t2[i - 1], *args)
    # Last teacher sub-step lands on index i-2; at index 0 it is x0_2 itself.
    x_end = jnp.where(r(i - 2) == 0, x0_2,
                      ddim_step(x0_2, x_mid, r(a2[i - 1]), r(s2[i - 1]),
                                r(a2[i - 2]), r(s2[i - 2])))
    target = jax.lax.stop_gradient(
        pd_target(x_t, x_end, r(a2[i]), r(s2[i]), r(a2[i - 2]), r(s2[i - 2])))
    pred = apply(student, cfg, x_t, t2[i], *args)
    snr = (a2[i] / s2[i]) ** 2
    w = jnp.maximum(snr, 1.0)
    return jnp.mean(w[:, None, None] * (pred - target) ** 2) / jnp.mean(w)


def distill_stage(cfg: ModelConfig, teacher, data_path: str, run_dir: str, n_student: int,
                  steps: int, batch: int, lr: float, seed: int = 0, log=print,
                  max_seconds: float | None = None, ckpt_every: int = 200) -> dict:
    """One halving stage (2N -> N steps); resumable like train.train."""
    os.makedirs(run_dir, exist_ok=True)
    with open(os.path.join(run_dir, "config.json"), "w") as f:
        json.dump({"model": cfg.to_dict(), "stage": f"distill_{n_student}",
                   "data": os.path.abspath(data_path), "steps": steps, "batch": batch,
                   "lr": lr, "method": "progressive distillation (Salimans & Ho 2022)"}, f)
    ds = load_dataset(data_path)
    opt = make_optimizer(lr, steps, warmup=50)
    student = jax.tree_util.tree_map(jnp.array, teacher)
    opt_state = opt.init(student)
    key = jax.random.key(seed)
    batcher = Batcher(ds, 0, batch, seed)
    start = 0
    ck = latest_checkpoint(run_dir)
    if ck is not None:
        student, opt_state, start, key, st = load_checkpoint(ck, student, opt_state)
        batcher.set_state(st)
        log(f"resumed from {ck} at step {start}")

    @jax.jit
    def step(st, opt_state, b, k):
        loss, g = jax.value_and_grad(pd_loss)(st, teacher, cfg, b, k, n_student)
        upd, opt_state = opt.update(g, opt_state, st)
        return optax.apply_updates(st, upd), opt_state, loss

    t0 = time.time()
    loss = float("nan")
    csv = os.path.join(run_dir, "loss.csv")
    new = not os.path.exists(csv)
    s = start
    with open(csv, "a") as fc:
        if new:
            fc.write("step,loss,seconds\n")
        while s < steps:
            key, sk = jax.random.split(key)
            b = {k: jnp.asarray(v) for k, v in batcher.next(True).items()}
            student, opt_state, l = step(student, opt_state, b, sk)
            s += 1
            loss = float(l)
            fc.write(f"{s},{loss:.6g},{time.time() - t0:.2f}\n")
            stop = max_seconds is not None and time.time() - t0 > max_seconds
            if s % ckpt_every == 0 or s == steps or stop:
                ck = save_checkpoint(run_dir, s, student, opt_state, key, batcher.state())
                log(f"distill N={n_student} step {s} loss {loss:.5f}")
            if stop:
                break
    return {"step": s, "loss": loss, "ckpt": ck, "params": student}


def main(argv=None) -> None:
    """CLI: run all halving stages from --from-steps to --to-steps; write the schedule JSON."""
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", required=True)
    ap.add_argument("--teacher", required=True, help="checkpoint of the trained teacher")
    ap.add_argument("--run", required=True, help="directory; stage N goes to <run>/n<N>")
    ap.add_argument("--from-steps", type=int, default=64)
    ap.add_argument("--to-steps", type=int, default=8)
    ap.add_argument("--steps", type=int, default=2000, help="training steps per stage")
    ap.add_argument("--batch", type=int, default=32)
    ap.add_argument("--lr", type=float, default=5e-5)
    ap.add_argument("--schedule-out", help="write the --to-steps ancestral schedule JSON here")
    a = ap.parse_args(argv)
    cpath = os.path.join(os.path.dirname(a.teacher), "config.json")
    with open(cpath) as f:
        cfg = ModelConfig.from_dict(json.load(f)["model"])
    n = a.from_steps // 2
    if a.from_steps % a.to_steps or (a.from_steps // a.to_steps) & (a.from_steps // a.to_steps - 1):
        raise CheckpointError("--from-steps / --to-steps must be a power of two")
    teacher = load_params(a.teacher, cfg)
    while n >= a.to_steps:
        r = distill_stage(cfg, teacher, a.data, os.path.join(a.run, f"n{n}"), n, a.steps,
                          a.batch, a.lr)
        teacher = r["params"]
        n //= 2
    if a.schedule_out:
        ds = load_dataset(a.data)
        diffusion.write_schedule_json(a.schedule_out, a.to_steps, cfg.T, ds.mean, ds.std,
                                      {"method": "progressive distillation, eta=1 sampling"})
    print(json.dumps({"final": os.path.join(a.run, f"n{a.to_steps}")}))


if __name__ == "__main__":
    main()
