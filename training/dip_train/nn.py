"""Neural-network primitives written from plain jnp ops.

jax2onnx maps these to standard ONNX ops that tract accepts (ReduceMean at opset >= 18, Exp,
Div, Erf-free tanh GELU). The softmax subtracts a stop-gradient max: the gradient of the max
is zero anyway (softmax is shift invariant), and stopping it keeps the VJP graph free of the
ArgMax-style ops a max's gradient would need. See ../shared/design/PROBES.md.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp


def layer_norm(x, gamma, beta, eps: float = 1e-5):
    """LayerNorm over the last axis, from mean/variance reductions."""
    mu = jnp.mean(x, axis=-1, keepdims=True)
    xc = x - mu
    var = jnp.mean(xc * xc, axis=-1, keepdims=True)
    return xc / jnp.sqrt(var + eps) * gamma + beta


def softmax(x, axis: int = -1):
    """Numerically stable softmax with a stop-gradient on the max."""
    m = jax.lax.stop_gradient(jnp.max(x, axis=axis, keepdims=True))
    e = jnp.exp(x - m)
    return e / jnp.sum(e, axis=axis, keepdims=True)


def gelu(x):
    """GELU, tanh approximation (Hendrycks & Gimpel 2016), from Tanh/Mul/Add only."""
    c = math.sqrt(2.0 / math.pi)
    return 0.5 * x * (1.0 + jnp.tanh(c * (x + 0.044715 * x * x * x)))


def linear(p, x):
    """Affine map x @ w + b for a parameter dict {'w': [i, o], 'b': [o]}."""
    return x @ p["w"] + p["b"]


def init_linear(key, n_in: int, n_out: int, scale: float | None = None, zero: bool = False):
    """Linear layer parameters: truncated-normal-free uniform fan-in init, or all zeros."""
    if zero:
        return {"w": jnp.zeros((n_in, n_out), jnp.float32), "b": jnp.zeros((n_out,), jnp.float32)}
    s = (1.0 / math.sqrt(n_in)) if scale is None else scale
    w = jax.random.uniform(key, (n_in, n_out), jnp.float32, -s, s)
    return {"w": w, "b": jnp.zeros((n_out,), jnp.float32)}
