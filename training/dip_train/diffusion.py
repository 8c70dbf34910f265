"""Diffusion schedules and samplers (numpy for coefficients, jnp for the training math).

Teacher: DDPM (Ho et al. 2020) with the cosine schedule of Nichol & Dhariwal ("Improved
DDPM", ICML 2021), T = 1000 discrete steps t = 0..T-1, betas clipped at 0.999; the network
predicts x0. Few-step schedules are "respaced" subsets of the teacher's timesteps
(Nichol & Dhariwal 2021, section 4): for K steps, tau_k = floor(k*T/K) - 1, k = 1..K, and each
ancestral step uses the DDPM posterior q(x_{tau_{k-1}} | x_{tau_k}, x0) computed from
alpha_bar at the two timesteps (alpha_bar = 1 below tau_1, i.e. the last step returns x0).
The subsets nest: the 2K-step schedule contains every timestep of the K-step one, which
progressive distillation relies on.
"""

from __future__ import annotations

import json
import math

import numpy as np


def cosine_alpha_bar(T: int = 1000, s: float = 0.008, max_beta: float = 0.999) -> np.ndarray:
    """alpha_bar[t] for t = 0..T-1 (float64), cosine schedule with clipped betas."""
    f = lambda u: math.cos((u / T + s) / (1 + s) * math.pi / 2) ** 2  # noqa: E731
    betas = np.array([min(1 - f(i + 1) / f(i), max_beta) for i in range(T)], np.float64)
    return np.cumprod(1.0 - betas)


def respaced_timesteps(K: int, T: int = 1000) -> np.ndarray:
    """tau_1 < ... < tau_K (int64): tau_k = floor(k*T/K) - 1."""
    if not 1 <= K <= T:
        raise ValueError(f"K={K} must be in [1, {T}]")
    return np.array([(k * T) // K - 1 for k in range(1, K + 1)], np.int64)


def few_step_schedule(K: int, T: int = 1000) -> dict:
    """Coefficients of the K-step ancestral sampler, in sampling order (tau_K first).

    For each step from t = tau_k to s = tau_{k-1} (alpha_bar_s = 1 when k = 1):
    beta = 1 - ab_t/ab_s, mean = coef_x0 * x0_hat + coef_xt * x_t,
    coef_x0 = sqrt(ab_s) beta / (1 - ab_t), coef_xt = sqrt(1 - beta) (1 - ab_s) / (1 - ab_t),
    variance = beta (1 - ab_s) / (1 - ab_t) (0 on the last step).
    """
    ab = cosine_alpha_bar(T)
    taus = respaced_timesteps(K, T)
    steps = []
    for k in range(K, 0, -1):
        t = int(taus[k - 1])
        ab_t = float(ab[t])
        ab_s = float(ab[taus[k - 2]]) if k > 1 else 1.0
        beta = 1.0 - ab_t / ab_s
        coef_x0 = math.sqrt(ab_s) * beta / (1.0 - ab_t)
        coef_xt = math.sqrt(1.0 - beta) * (1.0 - ab_s) / (1.0 - ab_t)
        var = beta * (1.0 - ab_s) / (1.0 - ab_t)
        steps.append(
            {
                "t": t,
                "t_prev": int(taus[k - 2]) if k > 1 else -1,
                "alpha_bar": ab_t,
                "alpha_bar_prev": ab_s,
                "beta": beta,
                "coef_x0": coef_x0,
                "coef_xt": coef_xt,
                "variance": var,
            }
        )
    return {
        "schedule": "cosine (Nichol & Dhariwal 2021), respaced DDPM posterior",
        "T": T,
        "steps_count": K,
        "prediction": "x0",
        "steps": steps,
    }


def write_schedule_json(path, K: int, T: int, mean, std, extra: dict | None = None) -> dict:
    """Write the few-step schedule plus the data normalisation to JSON; returns the dict."""
    d = few_step_schedule(K, T)
    d["normalisation"] = {
        "note": "graphs work in normalised space: x_norm = (x - mean) / std per pose dimension",
        "mean": [float(v) for v in np.asarray(mean).reshape(-1)],
        "std": [float(v) for v in np.asarray(std).reshape(-1)],
    }
    if extra:
        d.update(extra)
    with open(path, "w") as f:
        json.dump(d, f, indent=1)
    return d


def ancestral_sample(denoise, x_init, noises, schedule: dict):
    """Unguided K-step ancestral sampling with given noise tensors (numpy, float64 math).

    denoise(x, t_int) -> x0_hat; x_init ~ N(0, I) at tau_K; noises[i] is the noise added after
    step i (len K - 1). Returns (x0, trajectory list of x before each step).
    """
    x = np.asarray(x_init, np.float64)
    traj = []
    steps = schedule["steps"]
    if len(noises) != len(steps) - 1:
        raise ValueError(f"need {len(steps) - 1} noise tensors, got {len(noises)}")
    for i, st in enumerate(steps):
        traj.append(x.astype(np.float32))
        x0 = np.asarray(denoise(x.astype(np.float32), st["t"]), np.float64)
        if i == len(steps) - 1:
            x = x0
        else:
            x = st["coef_x0"] * x0 + st["coef_xt"] * x + math.sqrt(st["variance"]) * noises[i]
    return x.astype(np.float32), traj
