//! A closed-form test double for [`Denoiser`]: `x0 = a x_t + c tanh(x_t) + b[d]` with its exact
//! VJP `(a + c (1 - tanh^2 x_t)) v`, where `d` is the pose dimension. With `c = 0` the sampler's
//! posterior math has closed forms; with `c != 0` guidance chains through a non-linear Jacobian.
//! It records every timestep it is called with (this allocates; it is for tests and benches).

use crate::diffusion::denoiser::{
    Denoiser, DenoiserError, DenoiserInput, DenoiserShape, check_motion_buffer,
};

/// `x0 = a x + c tanh(x) + b[d]`, elementwise.
#[derive(Debug, Clone)]
pub struct MockDenoiser {
    shape: DenoiserShape,
    /// Linear coefficient.
    pub a: f32,
    /// Coefficient of `tanh`.
    pub c: f32,
    /// Offset per pose dimension (`pose_dim` values).
    pub b: Vec<f32>,
    /// Timesteps of every forward call, in call order (one entry per call).
    pub forward_ts: Vec<i32>,
    /// Timesteps of every forward+VJP call.
    pub vjp_ts: Vec<i32>,
}

impl MockDenoiser {
    /// A mock of `shape` with coefficients `a`, `c` and offset `b` for every dimension.
    pub fn new(shape: DenoiserShape, a: f32, c: f32, b: f32) -> Self {
        Self {
            shape,
            a,
            c,
            b: vec![b; shape.pose_dim],
            forward_ts: Vec::new(),
            vjp_ts: Vec::new(),
        }
    }

    fn eval(&self, x: &[f32], out: &mut [f32]) {
        let p = self.shape.pose_dim;
        for (i, (o, &xi)) in out.iter_mut().zip(x).enumerate() {
            *o = self.a * xi + self.c * xi.tanh() + self.b[i % p];
        }
    }
}

impl Denoiser for MockDenoiser {
    fn shape(&self) -> DenoiserShape {
        self.shape
    }

    fn x0(&mut self, input: &DenoiserInput<'_>, out: &mut [f32]) -> Result<(), DenoiserError> {
        input.check(&self.shape)?;
        check_motion_buffer("out", out, &self.shape)?;
        self.forward_ts.push(input.t[0]);
        self.eval(input.x_t, out);
        Ok(())
    }

    fn x0_vjp(
        &mut self,
        input: &DenoiserInput<'_>,
        v: &[f32],
        out_x0: &mut [f32],
        out_grad: &mut [f32],
    ) -> Result<(), DenoiserError> {
        input.check(&self.shape)?;
        check_motion_buffer("v", v, &self.shape)?;
        check_motion_buffer("out_x0", out_x0, &self.shape)?;
        check_motion_buffer("out_grad", out_grad, &self.shape)?;
        self.vjp_ts.push(input.t[0]);
        self.eval(input.x_t, out_x0);
        for ((g, &x), &vi) in out_grad.iter_mut().zip(input.x_t).zip(v) {
            let th = x.tanh();
            *g = (self.a + self.c * (1.0 - th * th)) * vi;
        }
        Ok(())
    }
}
