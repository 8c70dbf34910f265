"""Schedules, posterior coefficients and the progressive-distillation target."""

import numpy as np

from dip_train import diffusion
from dip_train.distill import ddim_step, pd_target


def test_cosine_alpha_bar_is_decreasing_in_unit_interval():
    ab = diffusion.cosine_alpha_bar(1000)
    assert ab.shape == (1000,) and np.all(np.diff(ab) < 0)
    assert 0.99 < ab[0] <= 1 and 0 < ab[-1] < 1e-3


def test_respaced_schedules_nest_so_halving_keeps_timesteps():
    for k in (4, 8, 16, 32):
        small, big = diffusion.respaced_timesteps(k), diffusion.respaced_timesteps(2 * k)
        np.testing.assert_array_equal(small, big[1::2])
        assert small[-1] == 999


def test_posterior_mean_of_a_noise_free_x_t_is_the_scaled_x0():
    s = diffusion.few_step_schedule(8)
    x0 = np.linspace(-1, 1, 7)
    for st in s["steps"]:
        x_t = np.sqrt(st["alpha_bar"]) * x0
        mean = st["coef_x0"] * x0 + st["coef_xt"] * x_t
        np.testing.assert_allclose(mean, np.sqrt(st["alpha_bar_prev"]) * x0, rtol=1e-12)
    last = s["steps"][-1]
    assert last["variance"] == 0 and abs(last["coef_x0"] - 1) < 1e-12
    assert all(st["variance"] > 0 for st in s["steps"][:-1])


def test_ancestral_sampler_uses_given_noise_and_ends_on_x0():
    s = diffusion.few_step_schedule(4)
    x_init = np.ones((1, 3))
    noises = [np.full((1, 3), 0.5)] * 3
    out, traj = diffusion.ancestral_sample(lambda x, t: 0.25 * x, x_init, noises, s)
    np.testing.assert_allclose(out, 0.25 * traj[-1], rtol=1e-6)
    out2, _ = diffusion.ancestral_sample(lambda x, t: 0.25 * x, x_init, [n * 0 for n in noises], s)
    assert not np.allclose(out, out2)


def test_pd_target_is_the_x0_whose_ddim_step_lands_on_the_teacher_result():
    r = np.random.default_rng(0)
    ab = diffusion.cosine_alpha_bar()
    for t, s in ((999, 874), (500, 250), (124, 0)):
        a_t, s_t = np.sqrt(ab[t]), np.sqrt(1 - ab[t])
        a_s, s_s = np.sqrt(ab[s]), np.sqrt(1 - ab[s])
        x_t, x_end = r.standard_normal(5), r.standard_normal(5)
        x0 = pd_target(x_t, x_end, a_t, s_t, a_s, s_s)
        np.testing.assert_allclose(ddim_step(x0, x_t, a_t, s_t, a_s, s_s), x_end, rtol=1e-9, atol=1e-9)
