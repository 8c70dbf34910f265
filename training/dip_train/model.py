"""The motion prior: an MDM-style transformer denoiser with frame grouping and a ControlNet.

Architecture (after MDM, Tevet et al., "Human Motion Diffusion Model", ICLR 2023, and the
ControlNet branch of OmniControl / DIP):

- Input x_t [B, F, 69] (normalised 69-D poses, F = 160 frames). Frames are GROUPED: G
  consecutive frames form one token (F/G tokens of G*69 values), projected to width d.
  G = 8 gives 20 motion tokens instead of MDM's 160, so the prior runs in real time on a
  2-core CPU (see ``flops.py``).
- One conditioning token, prepended: MLP(sinusoidal(t)) + embedding(action), as in MDM.
- Learned positional embeddings, L pre-LayerNorm transformer encoder layers (multi-head
  self-attention, GELU MLP), a final LayerNorm, and a linear head back to G*69 per token.
  The network predicts x0 (MDM's choice), not the noise.
- Skip path (``skip=True``, an experiment, NOT the shipped model): x0_hat = c_skip(t) x_t + c_out(t) F(x_t, ...)
  with c_skip = sqrt(alpha_bar_t), c_out = sqrt(1 - alpha_bar_t), the optimal linear
  denoiser of unit-variance data (EDM's preconditioning, Karras et al. 2022, in VP form). The
  graph still outputs x0. Without it a grouped token (G*69 = 552 values for G = 8) has to pass
  through width d = 256, so x0_hat cannot reproduce x_t even at t = 0: the first trained model
  had a normalised MSE floor of 0.088 at every t <= 100 and 25x the real jerk.
- ControlNet (Zhang et al., ICCV 2023; OmniControl, Xie et al., ICLR 2024): a trainable copy
  of the L encoder layers. Its input is the base's input tokens plus a projection of the
  grouped hint (joint positions [F, 22, 3] and mask [F, 22]); the output of its layer i goes
  through a zero-initialised linear and is added to the output of base layer i. At
  initialisation the branch therefore changes nothing; it is trained after the base with the
  base frozen (``train.py --stage control``).

Parameters are a plain pytree of float32 arrays (dicts and lists), no framework.
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np

from . import nn

N_JOINTS = 22
POSE_DIM = 69
N_FRAMES = 160
N_ACTIONS = 3  # 0 locomotion, 1 sit, 2 lie


@dataclasses.dataclass(frozen=True)
class ModelConfig:
    """Sizes of the denoiser; ``frames`` must be a multiple of ``group``."""

    d: int = 256
    layers: int = 4
    heads: int = 4
    ff: int = 512
    group: int = 8
    frames: int = N_FRAMES
    pose_dim: int = POSE_DIM
    joints: int = N_JOINTS
    n_actions: int = N_ACTIONS
    T: int = 1000
    skip: bool = False

    @property
    def tokens(self) -> int:
        """Motion tokens (without the conditioning token)."""
        return self.frames // self.group

    def validate(self) -> None:
        """Raise ValueError on inconsistent sizes."""
        if self.frames % self.group != 0:
            raise ValueError(f"frames {self.frames} not a multiple of group {self.group}")
        if self.d % self.heads != 0:
            raise ValueError(f"d {self.d} not a multiple of heads {self.heads}")
        if self.d % 2 != 0:
            raise ValueError("d must be even (sinusoidal time embedding)")

    def to_dict(self) -> dict:
        """JSON-friendly dict."""
        return dataclasses.asdict(self)

    @staticmethod
    def from_dict(d: dict) -> "ModelConfig":
        """Inverse of ``to_dict``."""
        return ModelConfig(**d)


TINY = ModelConfig(d=64, layers=1, heads=4, ff=128, group=4)
SHIPPED = ModelConfig(d=256, layers=4, heads=4, ff=512, group=8)
# The skip-path variant (trained once, 3000 + 800 + 3 x 400 steps: far noisier samples than the
# shipped model at this training length; docs/quality.md). Select with `train --model shipped_skip`.
SHIPPED_SKIP = ModelConfig(d=256, layers=4, heads=4, ff=512, group=8, skip=True)


def _skip_tables(T: int):
    """(c_skip, c_out) per timestep for the cosine schedule, float32 numpy [T]."""
    from .diffusion import cosine_alpha_bar

    ab = cosine_alpha_bar(T).astype(np.float64)
    return np.sqrt(ab).astype(np.float32), np.sqrt(1.0 - ab).astype(np.float32)


def _init_layer(key, cfg: ModelConfig):
    k = jax.random.split(key, 4)
    d, ff = cfg.d, cfg.ff
    return {
        "ln1": {"g": jnp.ones((d,), jnp.float32), "b": jnp.zeros((d,), jnp.float32)},
        "qkv": nn.init_linear(k[0], d, 3 * d),
        "o": nn.init_linear(k[1], d, d),
        "ln2": {"g": jnp.ones((d,), jnp.float32), "b": jnp.zeros((d,), jnp.float32)},
        "ff1": nn.init_linear(k[2], d, ff),
        "ff2": nn.init_linear(k[3], ff, d),
    }


def init_base(key, cfg: ModelConfig):
    """Base denoiser parameters."""
    cfg.validate()
    ks = jax.random.split(key, 6 + cfg.layers)
    gin = cfg.group * cfg.pose_dim
    return {
        "in": nn.init_linear(ks[0], gin, cfg.d),
        "pos": 0.02 * jax.random.normal(ks[1], (cfg.tokens + 1, cfg.d), jnp.float32),
        "time1": nn.init_linear(ks[2], cfg.d, cfg.d),
        "time2": nn.init_linear(ks[3], cfg.d, cfg.d),
        "action": 0.02 * jax.random.normal(ks[4], (cfg.n_actions, cfg.d), jnp.float32),
        "layers": [_init_layer(ks[6 + i], cfg) for i in range(cfg.layers)],
        "ln_f": {"g": jnp.ones((cfg.d,), jnp.float32), "b": jnp.zeros((cfg.d,), jnp.float32)},
        "out": nn.init_linear(ks[5], cfg.d, gin),
    }


def init_control(key, cfg: ModelConfig, base):
    """ControlNet branch: copies of the base layers, a hint projection, zero-initialised links."""
    gh = cfg.group * cfg.joints * 4  # xyz + mask per joint per frame
    return {
        "hint_in": nn.init_linear(key, gh, cfg.d),
        "layers": jax.tree_util.tree_map(lambda a: jnp.array(a), base["layers"]),
        "zero": [nn.init_linear(None, cfg.d, cfg.d, zero=True) for _ in range(cfg.layers)],
    }


def init_params(key, cfg: ModelConfig):
    """Full parameter pytree {'base': ..., 'control': ...}."""
    kb, kc = jax.random.split(key)
    base = init_base(kb, cfg)
    return {"base": base, "control": init_control(kc, cfg, base)}


def timestep_embedding(t, d: int, max_period: float = 10000.0):
    """Sinusoidal embedding of integer timesteps t [B] -> [B, d] (float32)."""
    half = d // 2
    freqs = jnp.exp(-math.log(max_period) * jnp.arange(half, dtype=jnp.float32) / half)
    args = t.astype(jnp.float32)[:, None] * freqs[None, :]
    return jnp.concatenate([jnp.cos(args), jnp.sin(args)], axis=-1)


def _attention(p, x, heads: int):
    b, n, d = x.shape
    dh = d // heads
    qkv = nn.linear(p["qkv"], x)  # [B, N, 3d]
    q, k, v = qkv[..., :d], qkv[..., d : 2 * d], qkv[..., 2 * d :]
    q = q.reshape(b, n, heads, dh).transpose(0, 2, 1, 3)
    k = k.reshape(b, n, heads, dh).transpose(0, 2, 1, 3)
    v = v.reshape(b, n, heads, dh).transpose(0, 2, 1, 3)
    att = nn.softmax((q @ k.transpose(0, 1, 3, 2)) * (1.0 / math.sqrt(dh)), axis=-1)
    y = (att @ v).transpose(0, 2, 1, 3).reshape(b, n, d)
    return nn.linear(p["o"], y)


def _layer(p, x, heads: int):
    x = x + _attention(p, nn.layer_norm(x, p["ln1"]["g"], p["ln1"]["b"]), heads)
    h = nn.layer_norm(x, p["ln2"]["g"], p["ln2"]["b"])
    return x + nn.linear(p["ff2"], nn.gelu(nn.linear(p["ff1"], h)))


def _group(x, cfg: ModelConfig):
    """[B, F, C] -> [B, F/G, G*C]."""
    b, f, c = x.shape
    return x.reshape(b, f // cfg.group, cfg.group * c)


def embed(params, cfg: ModelConfig, x_t, t, action, hint, mask, use_control: bool = True):
    """The input tokens: (h, c) [B, 1 + F/G, d] for the base and the ControlNet branch
    (c is None without the branch). The first part of ``apply``."""
    base = params["base"]
    b = x_t.shape[0]
    te = timestep_embedding(t, cfg.d)
    cond = nn.linear(base["time2"], nn.gelu(nn.linear(base["time1"], te)))
    cond = cond + jnp.take(base["action"], action, axis=0)
    tokens = nn.linear(base["in"], _group(x_t, cfg))
    h = jnp.concatenate([cond[:, None, :], tokens], axis=1) + base["pos"][None]
    if not use_control:
        return h, None
    ctrl = params["control"]
    hm = jnp.concatenate([hint * mask[..., None], mask[..., None]], axis=-1)
    hm = hm.reshape(b, cfg.frames, cfg.joints * 4)
    htok = nn.linear(ctrl["hint_in"], _group(hm, cfg))
    htok = jnp.concatenate([jnp.zeros((b, 1, cfg.d), jnp.float32), htok], axis=1)
    return h, h + htok


def base_layer(params, cfg: ModelConfig, i: int, h):
    """Base encoder layer ``i`` (before the ControlNet link is added)."""
    return _layer(params["base"]["layers"][i], h, cfg.heads)


def control_layer(params, cfg: ModelConfig, i: int, c):
    """ControlNet layer ``i``: (c_next, zero_i(c_next)); the second is added to base layer i's
    output."""
    ctrl = params["control"]
    c = _layer(ctrl["layers"][i], c, cfg.heads)
    return c, nn.linear(ctrl["zero"][i], c)


def head(params, cfg: ModelConfig, h, x_t=None, t=None):
    """Final LayerNorm and projection of the motion tokens back to x0 [B, F, 69] (``x_t`` and
    ``t`` are needed only by the skip path). The last part of ``apply``."""
    base = params["base"]
    b = h.shape[0]
    h = nn.layer_norm(h[:, 1:], base["ln_f"]["g"], base["ln_f"]["b"])
    y = nn.linear(base["out"], h)  # [B, F/G, G*69]
    y = y.reshape(b, cfg.frames, cfg.pose_dim)
    if cfg.skip:
        cs, co = _skip_tables(cfg.T)
        a = jnp.take(jnp.asarray(cs), t, axis=0)[:, None, None]
        o = jnp.take(jnp.asarray(co), t, axis=0)[:, None, None]
        y = a * x_t + o * y
    return y


def apply(params, cfg: ModelConfig, x_t, t, action, hint, mask, use_control: bool = True):
    """Predict x0 from x_t.

    x_t [B, F, 69] f32 (normalised), t [B] int32 in [0, T), action [B] int32,
    hint [B, F, 22, 3] f32 (metres, canonical frame, zero where not given),
    mask [B, F, 22] f32 (1 where a joint position is given). Returns x0_hat [B, F, 69].

    Base layer i and ControlNet layer i read only layer i-1's outputs, so the two branches
    are independent within a layer (the runtime runs them on two threads: ``export.py``'s
    layer pieces).
    """
    h, c = embed(params, cfg, x_t, t, action, hint, mask, use_control)
    for i in range(cfg.layers):
        if use_control:
            y = base_layer(params, cfg, i, h)
            c, z = control_layer(params, cfg, i, c)
            h = y + z
        else:
            h = base_layer(params, cfg, i, h)
    return head(params, cfg, h, x_t, t)


def n_params(tree) -> int:
    """Number of scalars in a pytree."""
    return int(sum(x.size for x in jax.tree_util.tree_leaves(tree)))
