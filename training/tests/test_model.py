"""Model shapes and the ControlNet's zero initialisation."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from dip_train.model import TINY, ModelConfig, apply, init_params


def _inputs(cfg, b, seed=0):
    r = np.random.default_rng(seed)
    return (
        jnp.asarray(r.standard_normal((b, cfg.frames, cfg.pose_dim)), jnp.float32),
        jnp.asarray(r.integers(0, cfg.T, b), jnp.int32),
        jnp.asarray(r.integers(0, cfg.n_actions, b), jnp.int32),
        jnp.asarray(r.standard_normal((b, cfg.frames, cfg.joints, 3)), jnp.float32),
        jnp.asarray(r.random((b, cfg.frames, cfg.joints)) < 0.05, jnp.float32),
    )


def test_forward_maps_batch_of_motions_to_same_shape():
    p = init_params(jax.random.key(0), TINY)
    y = jax.jit(lambda *a: apply(p, TINY, *a))(*_inputs(TINY, 3))
    assert y.shape == (3, 160, 69) and y.dtype == jnp.float32
    assert np.all(np.isfinite(np.asarray(y)))


def test_zero_initialised_controlnet_leaves_base_output_unchanged():
    p = init_params(jax.random.key(1), TINY)
    a = _inputs(TINY, 2)
    run = jax.jit(lambda p, *a: apply(p, TINY, *a, use_control=True))
    with_c = run(p, *a)
    without = jax.jit(lambda p, *a: apply(p, TINY, *a, use_control=False))(p, *a)
    np.testing.assert_allclose(np.asarray(with_c), np.asarray(without), atol=1e-6)
    # Once the links are non-zero, hints change the prediction.
    # (random, not constant: a constant-across-width shift is removed by the final LayerNorm)
    p["control"]["zero"][0]["w"] = 0.05 * jax.random.normal(jax.random.key(9), (TINY.d, TINY.d))
    assert np.abs(np.asarray(run(p, *a)) - np.asarray(without)).max() > 1e-4


def test_prediction_depends_on_timestep_and_action():
    p = init_params(jax.random.key(2), TINY)
    x, t, a, h, m = _inputs(TINY, 1)
    f = jax.jit(lambda *args: apply(p, TINY, *args))
    y0 = f(x, t, a, h, m)
    y1 = f(x, t + 7, a, h, m)
    y2 = f(x, t, (a + 1) % 3, h, m)
    assert np.abs(np.asarray(y0 - y1)).max() > 1e-5
    assert np.abs(np.asarray(y0 - y2)).max() > 1e-5


def test_invalid_grouping_is_rejected():
    with pytest.raises(ValueError, match="multiple of group"):
        ModelConfig(group=7).validate()
