"""Training step, checkpoint resume, CSV log."""

import os

import jax
import jax.numpy as jnp
import numpy as np

from dip_train import train as tr
from dip_train.data import Batcher, make_synthetic, save_dataset
from dip_train.model import TINY, init_params


def test_one_training_step_decreases_the_loss_on_a_tiny_batch():
    cfg = TINY
    ds = make_synthetic(8, seed=3)
    b = {k: jnp.asarray(v) for k, v in Batcher(ds, 0, 4, 0).next(False).items()}
    params = init_params(jax.random.key(0), cfg)
    opt = tr.make_optimizer(1e-3, 10, warmup=0)
    step, _ = tr.make_step(cfg, opt, "base")
    trn, frz = tr.split_params(params, "base")
    st = opt.init(trn)
    key = jax.random.key(5)
    trn2, st, loss0 = step(trn, frz, st, b, key)
    _, _, loss1 = step(trn2, frz, st, b, key)  # same batch, same noise
    assert float(loss1) < float(loss0), (float(loss0), float(loss1))


def test_control_stage_keeps_the_base_frozen():
    cfg = TINY
    ds = make_synthetic(8, seed=3)
    b = {k: jnp.asarray(v) for k, v in Batcher(ds, 0, 4, 0).next(True).items()}
    params = init_params(jax.random.key(0), cfg)
    opt = tr.make_optimizer(1e-3, 10, warmup=0)
    step, join = tr.make_step(cfg, opt, "control")
    trn, frz = tr.split_params(params, "control")
    trn2, _, _ = step(trn, frz, opt.init(trn), b, jax.random.key(1))
    new = join(trn2, frz)
    for a, c in zip(jax.tree_util.tree_leaves(new["base"]), jax.tree_util.tree_leaves(params["base"])):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(c))
    moved = max(float(jnp.abs(a - c).max()) for a, c in zip(
        jax.tree_util.tree_leaves(new["control"]), jax.tree_util.tree_leaves(params["control"])))
    assert moved > 0


def test_resumed_training_equals_uninterrupted_training(tmp_path):
    data = str(tmp_path / "syn.npz")
    save_dataset(data, make_synthetic(12, seed=1))
    kw = dict(cfg=TINY, data_path=data, stage="base", batch=2, lr=1e-3, log=lambda *_: None,
              log_every=1, ckpt_every=2)
    ra = tr.train(run_dir=str(tmp_path / "a"), steps=4, **kw)
    tr.train(run_dir=str(tmp_path / "b"), steps=4, stop_at=2, **kw)  # interrupted
    rb = tr.train(run_dir=str(tmp_path / "b"), steps=4, **kw)  # resumes at step 2
    assert ra["step"] == rb["step"] == 4
    pa = tr.load_params(ra["ckpt"], TINY)
    pb = tr.load_params(rb["ckpt"], TINY)
    for a, b in zip(jax.tree_util.tree_leaves(pa), jax.tree_util.tree_leaves(pb)):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-6, atol=1e-7)
    rows = open(os.path.join(tmp_path, "b", "loss.csv")).read().strip().splitlines()
    assert rows[0] == "step,loss,seconds" and [r.split(",")[0] for r in rows[1:]] == ["1", "2", "3", "4"]
