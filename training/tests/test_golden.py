"""The committed golden files agree with the current code (catches stale goldens)."""

import json
import os

import jax
import numpy as np
import onnxruntime as ort

from dip_train import diffusion, export
from dip_train.golden import K_STEPS, tiny_params

GOLDEN = os.path.join(os.path.dirname(__file__), "..", "golden")


def _man():
    with open(os.path.join(GOLDEN, "manifest.json")) as f:
        return json.load(f)


def _load(m, name):
    t = m["tensors"][name]
    dt = {"f32": "<f4", "i32": "<i4"}[t["dtype"]]
    return np.fromfile(os.path.join(GOLDEN, t["file"]), dtype=dt).reshape(t["shape"])


def test_committed_golden_outputs_match_current_jax_model():
    m = _man()
    cfg, p = tiny_params(m["seed"])
    names = export.INPUT_NAMES
    inp = {k: _load(m, f"b1_{k}") for k in names + ["v"]}
    y = np.asarray(jax.jit(export.forward_fn(p, cfg))(*[inp[k] for k in names]))
    ref = _load(m, "b1_x0")
    assert np.abs(y - ref).max() / np.abs(ref).max() < 1e-5


def test_committed_onnx_graph_matches_committed_golden_in_onnxruntime():
    m = _man()
    s = ort.InferenceSession(os.path.join(GOLDEN, "tiny_vjp_b8.onnx"))
    inp = {k: _load(m, f"b8_{k}") for k in export.INPUT_NAMES + ["v"]}
    y, g = s.run(None, inp)
    for out, name in ((y, "b8_vjp_x0"), (g, "b8_grad")):
        ref = _load(m, name)
        assert np.abs(out - ref).max() / np.abs(ref).max() < 1e-4


def test_committed_schedule_is_the_current_few_step_schedule():
    with open(os.path.join(GOLDEN, "tiny_schedule.json")) as f:
        s = json.load(f)
    fresh = diffusion.few_step_schedule(K_STEPS, 1000)
    assert [st["t"] for st in s["steps"]] == [st["t"] for st in fresh["steps"]]
    np.testing.assert_allclose([st["variance"] for st in s["steps"]],
                               [st["variance"] for st in fresh["steps"]], rtol=1e-12)
