"""The exported VJP function against central finite differences, in float64 (jax x64)."""

import json
import os
import subprocess
import sys

import numpy as np

_CHECK = r"""
import json, sys
import jax
jax.config.update("jax_enable_x64", True)
import jax.numpy as jnp
import numpy as np
from dip_train import export
from dip_train.golden import tiny_params

cfg, p = tiny_params()
p = jax.tree_util.tree_map(lambda a: jnp.asarray(a, jnp.float64), p)
r = np.random.default_rng(0)
x = jnp.asarray(r.standard_normal((1, 160, 69)))
t = jnp.asarray([417], jnp.int32)
a = jnp.asarray([2], jnp.int32)
mask = jnp.asarray(r.random((1, 160, 22)) < 0.05, jnp.float64)
hint = jnp.asarray(r.standard_normal((1, 160, 22, 3))) * mask[..., None]
v = jnp.asarray(r.standard_normal((1, 160, 69)))
f = jax.jit(export.forward_fn(p, cfg))
fv = jax.jit(export.vjp_fn(p, cfg))
y, g = fv(x, t, a, hint, mask, v)
assert g.dtype == jnp.float64
h = 1e-6
errs = []
# Random directions: <g, u> vs (<v, f(x + h u)> - <v, f(x - h u)>) / 2h.
for i in range(6):
    u = jnp.asarray(r.standard_normal(x.shape))
    fd = (jnp.vdot(v, f(x + h * u, t, a, hint, mask)) - jnp.vdot(v, f(x - h * u, t, a, hint, mask))) / (2 * h)
    errs.append(float(abs(jnp.vdot(g, u) - fd) / max(abs(fd), 1e-12)))
# Single coordinates, including the first and last frame and the translation dims.
coords = [(0, 0), (0, 68), (159, 0), (159, 66), (77, 33), (3, 5)]
for fr, dim in coords:
    e = jnp.zeros(x.shape).at[0, fr, dim].set(1.0)
    fd = (jnp.vdot(v, f(x + h * e, t, a, hint, mask)) - jnp.vdot(v, f(x - h * e, t, a, hint, mask))) / (2 * h)
    errs.append(float(abs(g[0, fr, dim] - fd) / max(abs(fd), 1e-3)))
print(json.dumps({"max_rel_err": max(errs), "y_matches_forward": float(jnp.abs(y - f(x, t, a, hint, mask)).max())}))
"""


def test_vjp_matches_central_finite_differences_in_float64():
    env = dict(os.environ, JAX_ENABLE_X64="1")
    here = os.path.abspath(os.path.join(os.path.dirname(__file__), ".."))
    out = subprocess.run([sys.executable, "-c", _CHECK], cwd=here, env=env, capture_output=True,
                         text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-3000:]
    res = json.loads(out.stdout.strip().splitlines()[-1])
    assert res["max_rel_err"] < 1e-6, res
    assert res["y_matches_forward"] < 1e-12, res
    assert np.isfinite(res["max_rel_err"])
