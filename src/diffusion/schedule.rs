//! Diffusion schedules: the teacher's cosine DDPM schedule and few-step (student) schedules.
//!
//! Exactly as `training/dip_train/diffusion.py` computes them (float64): the cosine schedule of
//! Nichol & Dhariwal 2021 with `s = 0.008`, betas clipped at 0.999, `alpha_bar = cumprod(1 -
//! beta)` over `t = 0..T`. A sampling [`Schedule`] is a list of ancestral [`Step`]s from a
//! timestep `t` to the next one `t_prev` (`-1` after the last step); each step carries the DDPM
//! posterior `q(x_prev | x_t, x0) = N(coef_x0 x0 + coef_xt x_t, variance)` computed from
//! `alpha_bar` at the two timesteps. The teacher is the full `T`-step chain ([`Schedule::teacher`]);
//! few-step schedules are respaced subsets ([`Schedule::respaced`]) or read from the JSON that
//! `training/` writes next to the exported graphs ([`load_schedule_json`]), with the data
//! [`Normalizer`] it carries.

use std::path::Path;

use serde_json::Value;

/// Cosine-schedule offset `s` (Nichol & Dhariwal 2021).
pub const COSINE_S: f64 = 0.008;
/// Largest beta of the cosine schedule (betas are clipped here).
pub const MAX_BETA: f64 = 0.999;
/// Number of teacher timesteps of the shipped prior.
pub const TEACHER_T: i32 = 1000;

/// Clipped cosine-schedule betas for `t = 0..T` (float64), as `cosine_alpha_bar` in training.
pub fn cosine_betas(timesteps: usize) -> Vec<f64> {
    let tt = timesteps as f64;
    let f = |u: f64| {
        (((u / tt + COSINE_S) / (1.0 + COSINE_S)) * std::f64::consts::PI / 2.0)
            .cos()
            .powi(2)
    };
    (0..timesteps)
        .map(|i| (1.0 - f(i as f64 + 1.0) / f(i as f64)).min(MAX_BETA))
        .collect()
}

/// `alpha_bar[t] = prod_{i <= t} (1 - beta_i)` for `t = 0..T` (float64).
pub fn cosine_alpha_bar(timesteps: usize) -> Vec<f64> {
    let mut acc = 1.0f64;
    cosine_betas(timesteps)
        .into_iter()
        .map(|b| {
            acc *= 1.0 - b;
            acc
        })
        .collect()
}

/// One ancestral step from timestep `t` to `t_prev` (`-1`: the step returns x0).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Step {
    /// Teacher timestep the denoiser is called at.
    pub t: i32,
    /// Timestep after this step (`-1` after the last step).
    pub t_prev: i32,
    /// `alpha_bar` at `t`.
    pub alpha_bar: f64,
    /// `alpha_bar` at `t_prev` (1 after the last step).
    pub alpha_bar_prev: f64,
    /// `1 - alpha_bar / alpha_bar_prev`: the step's effective beta.
    pub beta: f64,
    /// Posterior mean coefficient of x0_hat.
    pub coef_x0: f64,
    /// Posterior mean coefficient of x_t.
    pub coef_xt: f64,
    /// Posterior variance (`sigma_post^2`; 0 on the last step).
    pub variance: f64,
}

impl Step {
    /// The DDPM posterior between two `alpha_bar` values (`ab_prev = 1` for the last step).
    pub fn posterior(t: i32, t_prev: i32, ab_t: f64, ab_prev: f64) -> Self {
        let beta = 1.0 - ab_t / ab_prev;
        Self {
            t,
            t_prev,
            alpha_bar: ab_t,
            alpha_bar_prev: ab_prev,
            beta,
            coef_x0: ab_prev.sqrt() * beta / (1.0 - ab_t),
            coef_xt: (1.0 - beta).sqrt() * (1.0 - ab_prev) / (1.0 - ab_t),
            variance: beta * (1.0 - ab_prev) / (1.0 - ab_t),
        }
    }

    /// Whether this is the last step (it returns x0_hat).
    pub fn is_last(&self) -> bool {
        self.t_prev < 0
    }
}

/// An ancestral sampling schedule: steps in sampling order (largest `t` first).
#[derive(Debug, Clone, PartialEq)]
pub struct Schedule {
    timesteps: i32,
    steps: Vec<Step>,
}

/// Why a schedule could not be built or read.
#[derive(Debug, thiserror::Error)]
pub enum ScheduleError {
    /// Bad step count or timestep count.
    #[error("schedule: {0}")]
    Invalid(String),
    /// The schedule file could not be read.
    #[error("{path}: cannot read schedule: {source}")]
    Io {
        /// The file.
        path: String,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The file is not JSON (serde_json's message has the line and column).
    #[error("{path}: not valid JSON: {source}")]
    Json {
        /// The file.
        path: String,
        /// The parse error.
        source: serde_json::Error,
    },
    /// The JSON does not describe a valid schedule.
    #[error("{path}: {msg}")]
    Content {
        /// The file.
        path: String,
        /// What is wrong, with the JSON location.
        msg: String,
    },
}

impl Schedule {
    /// The teacher's full `T`-step DDPM chain (`t = T-1 .. 0`).
    ///
    /// # Errors
    /// [`ScheduleError::Invalid`] if `timesteps` is 0.
    pub fn teacher(timesteps: i32) -> Result<Self, ScheduleError> {
        Self::respaced(timesteps, timesteps)
    }

    /// The `K`-step respaced schedule of training: `tau_k = floor(k T / K) - 1`, `k = 1..K`.
    ///
    /// # Errors
    /// [`ScheduleError::Invalid`] unless `1 <= K <= T`.
    pub fn respaced(k_steps: i32, timesteps: i32) -> Result<Self, ScheduleError> {
        if !(1..=timesteps).contains(&k_steps) {
            return Err(ScheduleError::Invalid(format!(
                "K={k_steps} must be in [1, {timesteps}]"
            )));
        }
        let ab = cosine_alpha_bar(timesteps as usize);
        let (kk, tt) = (i64::from(k_steps), i64::from(timesteps));
        let tau: Vec<i32> = (1..=kk).map(|k| ((k * tt) / kk - 1) as i32).collect();
        let steps = (1..=k_steps as usize)
            .rev()
            .map(|k| {
                let t = tau[k - 1];
                let (t_prev, ab_prev) = if k > 1 {
                    (tau[k - 2], ab[tau[k - 2] as usize])
                } else {
                    (-1, 1.0)
                };
                Step::posterior(t, t_prev, ab[t as usize], ab_prev)
            })
            .collect();
        Ok(Self { timesteps, steps })
    }

    /// Teacher timesteps `T` (valid denoiser timesteps are `0..T`).
    pub fn timesteps(&self) -> i32 {
        self.timesteps
    }

    /// The steps in sampling order.
    pub fn steps(&self) -> &[Step] {
        &self.steps
    }

    /// Checks a list of steps and builds a schedule (what [`load_schedule_json`] uses).
    ///
    /// Rules: at least one step; `t` strictly decreasing in `0..T`; each `t_prev` is the next
    /// step's `t` and the last is `-1`; `alpha_bar` in `(0, 1]` increasing along sampling;
    /// `beta`, the coefficients and the variance consistent with the `alpha_bar` pair (to 1e-6
    /// relative); the last step has variance 0.
    ///
    /// # Errors
    /// [`ScheduleError::Invalid`] naming the first offending step.
    pub fn from_steps(timesteps: i32, steps: Vec<Step>) -> Result<Self, ScheduleError> {
        let bad = |i: usize, m: String| ScheduleError::Invalid(format!("step {i}: {m}"));
        if timesteps < 1 {
            return Err(ScheduleError::Invalid(format!(
                "T={timesteps} must be >= 1"
            )));
        }
        if steps.is_empty() {
            return Err(ScheduleError::Invalid("no steps".into()));
        }
        for (i, s) in steps.iter().enumerate() {
            if !(0..timesteps).contains(&s.t) {
                return Err(bad(i, format!("t={} outside 0..{timesteps}", s.t)));
            }
            let want_prev = steps.get(i + 1).map_or(-1, |n| n.t);
            if s.t_prev != want_prev {
                return Err(bad(
                    i,
                    format!("t_prev={} but the next timestep is {want_prev}", s.t_prev),
                ));
            }
            if s.t_prev >= s.t {
                return Err(bad(
                    i,
                    format!("timesteps must decrease ({} -> {})", s.t, s.t_prev),
                ));
            }
            let ok_ab = |a: f64| a.is_finite() && a > 0.0 && a <= 1.0;
            if !ok_ab(s.alpha_bar) || !ok_ab(s.alpha_bar_prev) || s.alpha_bar_prev < s.alpha_bar {
                return Err(bad(
                    i,
                    format!(
                        "alpha_bar {} -> {} not in (0, 1] and increasing",
                        s.alpha_bar, s.alpha_bar_prev
                    ),
                ));
            }
            if s.alpha_bar >= 1.0 {
                return Err(bad(i, "alpha_bar must be < 1 (no noise at t)".into()));
            }
            if s.t_prev < 0 && s.alpha_bar_prev != 1.0 {
                return Err(bad(
                    i,
                    format!(
                        "last step needs alpha_bar_prev = 1, got {}",
                        s.alpha_bar_prev
                    ),
                ));
            }
            if let Some(n) = steps.get(i + 1)
                && (n.alpha_bar - s.alpha_bar_prev).abs() > 1e-12 * n.alpha_bar.max(1e-30)
            {
                return Err(bad(
                    i,
                    "alpha_bar_prev differs from the next step's alpha_bar".into(),
                ));
            }
            let want = Step::posterior(s.t, s.t_prev, s.alpha_bar, s.alpha_bar_prev);
            for (name, got, exp) in [
                ("beta", s.beta, want.beta),
                ("coef_x0", s.coef_x0, want.coef_x0),
                ("coef_xt", s.coef_xt, want.coef_xt),
                ("variance", s.variance, want.variance),
            ] {
                if !got.is_finite() || (got - exp).abs() > 1e-6 * exp.abs().max(1e-6) {
                    return Err(bad(
                        i,
                        format!("{name}={got} inconsistent with alpha_bar (expected {exp})"),
                    ));
                }
            }
        }
        Ok(Self { timesteps, steps })
    }
}

/// Per-dimension data normalisation: the graphs work on `(x - mean) / std`.
#[derive(Debug, Clone, PartialEq)]
pub struct Normalizer {
    mean: Vec<f32>,
    std: Vec<f32>,
}

impl Normalizer {
    /// A normaliser from per-dimension mean and std.
    ///
    /// # Errors
    /// [`ScheduleError::Invalid`] on different lengths, an empty vector, a non-finite value or
    /// a std that is not > 0.
    pub fn new(mean: Vec<f32>, std: Vec<f32>) -> Result<Self, ScheduleError> {
        if mean.is_empty() || mean.len() != std.len() {
            return Err(ScheduleError::Invalid(format!(
                "mean ({}) and std ({}) must have the same non-zero length",
                mean.len(),
                std.len()
            )));
        }
        if let Some(i) = mean.iter().position(|m| !m.is_finite()) {
            return Err(ScheduleError::Invalid(format!("mean[{i}] is not finite")));
        }
        if let Some(i) = std.iter().position(|s| !(s.is_finite() && *s > 0.0)) {
            return Err(ScheduleError::Invalid(format!(
                "std[{i}] = {} must be finite and > 0",
                std[i]
            )));
        }
        Ok(Self { mean, std })
    }

    /// The identity normalisation (mean 0, std 1) for `dim` values per frame.
    pub fn identity(dim: usize) -> Self {
        Self {
            mean: vec![0.0; dim],
            std: vec![1.0; dim],
        }
    }

    /// Values per frame.
    pub fn dim(&self) -> usize {
        self.mean.len()
    }

    /// Per-dimension mean.
    pub fn mean(&self) -> &[f32] {
        &self.mean
    }

    /// Per-dimension standard deviation.
    pub fn std(&self) -> &[f32] {
        &self.std
    }

    /// `dst = (src - mean) / std`, frame by frame.
    ///
    /// # Panics
    /// If the lengths differ or are not a multiple of [`Self::dim`].
    pub fn normalize(&self, src: &[f32], dst: &mut [f32]) {
        assert_eq!(src.len(), dst.len(), "normalize lengths");
        assert_eq!(src.len() % self.dim(), 0, "normalize: not whole frames");
        for (sf, df) in src
            .chunks_exact(self.dim())
            .zip(dst.chunks_exact_mut(self.dim()))
        {
            for (((d, s), m), sd) in df.iter_mut().zip(sf).zip(&self.mean).zip(&self.std) {
                *d = (s - m) / sd;
            }
        }
    }

    /// `dst = src * std + mean`, frame by frame.
    ///
    /// # Panics
    /// If the lengths differ or are not a multiple of [`Self::dim`].
    pub fn denormalize(&self, src: &[f32], dst: &mut [f32]) {
        assert_eq!(src.len(), dst.len(), "denormalize lengths");
        assert_eq!(src.len() % self.dim(), 0, "denormalize: not whole frames");
        for (sf, df) in src
            .chunks_exact(self.dim())
            .zip(dst.chunks_exact_mut(self.dim()))
        {
            for (((d, s), m), sd) in df.iter_mut().zip(sf).zip(&self.mean).zip(&self.std) {
                *d = s * sd + m;
            }
        }
    }

    /// Chain rule into normalised space, in place: `g <- g * std` (d R / d x_norm).
    ///
    /// # Panics
    /// If the length is not a multiple of [`Self::dim`].
    pub fn grad_to_normalized(&self, g: &mut [f32]) {
        assert_eq!(g.len() % self.dim(), 0, "gradient: not whole frames");
        for gf in g.chunks_exact_mut(self.dim()) {
            for (x, sd) in gf.iter_mut().zip(&self.std) {
                *x *= sd;
            }
        }
    }
}

fn content(path: &str, msg: String) -> ScheduleError {
    ScheduleError::Content {
        path: path.to_string(),
        msg,
    }
}

fn num(v: &Value, at: &str, path: &str) -> Result<f64, ScheduleError> {
    v.as_f64()
        .ok_or_else(|| content(path, format!("{at}: expected a number, got {v}")))
}

fn int(v: &Value, at: &str, path: &str) -> Result<i32, ScheduleError> {
    v.as_i64()
        .and_then(|x| i32::try_from(x).ok())
        .ok_or_else(|| content(path, format!("{at}: expected a 32-bit integer, got {v}")))
}

fn f32_array(v: &Value, at: &str, path: &str) -> Result<Vec<f32>, ScheduleError> {
    let arr = v
        .as_array()
        .ok_or_else(|| content(path, format!("{at}: expected an array")))?;
    arr.iter()
        .enumerate()
        .map(|(i, x)| num(x, &format!("{at}[{i}]"), path).map(|f| f as f32))
        .collect()
}

/// Parses the schedule JSON written by `training/dip_train/diffusion.py::write_schedule_json`.
///
/// `path` names the source in errors. Reads `T`, `prediction` (must be `"x0"`), `steps` (each
/// `t`, `t_prev`, `alpha_bar`, `alpha_bar_prev`, `beta`, `coef_x0`, `coef_xt`, `variance`),
/// `steps_count` (must match) and `normalisation.{mean,std}`; validates with
/// [`Schedule::from_steps`] and [`Normalizer::new`].
///
/// # Errors
/// [`ScheduleError::Json`] (with line and column) or [`ScheduleError::Content`] naming the
/// field, both with `path`.
pub fn parse_schedule_json(
    text: &str,
    path: &str,
) -> Result<(Schedule, Normalizer), ScheduleError> {
    let v: Value = serde_json::from_str(text).map_err(|source| ScheduleError::Json {
        path: path.to_string(),
        source,
    })?;
    let field = |obj: &Value, k: &str, at: &str| -> Result<Value, ScheduleError> {
        obj.get(k)
            .cloned()
            .ok_or_else(|| content(path, format!("{at}: missing field `{k}`")))
    };
    if !v.is_object() {
        return Err(content(path, "top level: expected an object".into()));
    }
    let tt = int(&field(&v, "T", "top level")?, "T", path)?;
    if let Some(p) = v.get("prediction")
        && p.as_str() != Some("x0")
    {
        return Err(content(
            path,
            format!("prediction: expected \"x0\", got {p}"),
        ));
    }
    let steps_v = field(&v, "steps", "top level")?;
    let arr = steps_v
        .as_array()
        .ok_or_else(|| content(path, "steps: expected an array".into()))?;
    let mut steps = Vec::with_capacity(arr.len());
    for (i, s) in arr.iter().enumerate() {
        let at = format!("steps[{i}]");
        let g = |k: &str| field(s, k, &at);
        let n = |k: &str| -> Result<f64, ScheduleError> { num(&g(k)?, &format!("{at}.{k}"), path) };
        steps.push(Step {
            t: int(&g("t")?, &format!("{at}.t"), path)?,
            t_prev: int(&g("t_prev")?, &format!("{at}.t_prev"), path)?,
            alpha_bar: n("alpha_bar")?,
            alpha_bar_prev: n("alpha_bar_prev")?,
            beta: n("beta")?,
            coef_x0: n("coef_x0")?,
            coef_xt: n("coef_xt")?,
            variance: n("variance")?,
        });
    }
    if let Some(c) = v.get("steps_count") {
        let c = int(c, "steps_count", path)?;
        if c as usize != steps.len() {
            return Err(content(
                path,
                format!("steps_count {c} but {} steps listed", steps.len()),
            ));
        }
    }
    let sched = Schedule::from_steps(tt, steps).map_err(|e| content(path, e.to_string()))?;
    let norm_v = field(&v, "normalisation", "top level")?;
    let mean = f32_array(
        &field(&norm_v, "mean", "normalisation")?,
        "normalisation.mean",
        path,
    )?;
    let std = f32_array(
        &field(&norm_v, "std", "normalisation")?,
        "normalisation.std",
        path,
    )?;
    let norm =
        Normalizer::new(mean, std).map_err(|e| content(path, format!("normalisation: {e}")))?;
    Ok((sched, norm))
}

/// Reads and parses a schedule JSON file (see [`parse_schedule_json`]).
///
/// # Errors
/// [`ScheduleError::Io`] or the parse errors, naming the file.
pub fn load_schedule_json(path: &Path) -> Result<(Schedule, Normalizer), ScheduleError> {
    let name = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|source| ScheduleError::Io {
        path: name.clone(),
        source,
    })?;
    parse_schedule_json(&text, &name)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn golden_json() -> String {
        let p = concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/training/golden/tiny_schedule.json"
        );
        std::fs::read_to_string(p).expect("golden schedule json")
    }

    #[test]
    fn cosine_alpha_bar_matches_closed_form_and_is_decreasing() {
        let ab = cosine_alpha_bar(1000);
        assert_eq!(ab.len(), 1000);
        // Unclipped cosine alpha_bar(t) = f(t+1)/f(0); clipping only bites near t = T-1.
        let f = |u: f64| {
            (((u / 1000.0 + COSINE_S) / (1.0 + COSINE_S)) * std::f64::consts::PI / 2.0)
                .cos()
                .powi(2)
        };
        for t in [0usize, 1, 10, 100, 500, 900, 990] {
            let want = f(t as f64 + 1.0) / f(0.0);
            assert!((ab[t] - want).abs() < 1e-12, "t={t}: {} vs {want}", ab[t]);
        }
        assert!(ab.windows(2).all(|w| w[1] < w[0]));
        assert!(cosine_betas(1000).iter().all(|&b| b > 0.0 && b <= MAX_BETA));
        assert_eq!(*cosine_betas(1000).last().expect("T > 0"), MAX_BETA);
    }

    #[test]
    fn posterior_matches_gaussian_conditioning() {
        // Independent derivation: x_s = sqrt(ab_s) x0 + sqrt(1-ab_s) e1,
        // x_t = sqrt(ab_t/ab_s) x_s + sqrt(1 - ab_t/ab_s) e2. Condition (x_s, x_t) jointly Gaussian.
        let sched = Schedule::respaced(8, 1000).expect("valid");
        for s in sched.steps() {
            let (ab_t, ab_s) = (s.alpha_bar, s.alpha_bar_prev);
            let a = (ab_t / ab_s).sqrt();
            let var_s = 1.0 - ab_s;
            let cov = a * var_s;
            let var_t = 1.0 - ab_t;
            let k = cov / var_t;
            // mean = sqrt(ab_s) x0 + k (x_t - sqrt(ab_t) x0)
            let coef_xt = k;
            let coef_x0 = ab_s.sqrt() - k * ab_t.sqrt();
            let var = var_s - cov * cov / var_t;
            assert!((s.coef_xt - coef_xt).abs() < 1e-12, "{s:?}");
            assert!((s.coef_x0 - coef_x0).abs() < 1e-12, "{s:?}");
            assert!((s.variance - var).abs() < 1e-12, "{s:?}");
        }
    }

    #[test]
    fn teacher_chain_has_the_teacher_betas() {
        let sched = Schedule::teacher(1000).expect("valid");
        let betas = cosine_betas(1000);
        assert_eq!(sched.steps().len(), 1000);
        for (i, s) in sched.steps().iter().enumerate() {
            assert_eq!(s.t, 999 - i as i32);
            assert!((s.beta - betas[s.t as usize]).abs() < 1e-9, "t={}", s.t);
        }
        let last = sched.steps().last().expect("steps");
        assert_eq!(
            (last.t, last.t_prev, last.variance, last.coef_x0),
            (0, -1, 0.0, 1.0)
        );
    }

    #[test]
    fn golden_json_matches_rust_respacing() {
        let (sched, norm) =
            parse_schedule_json(&golden_json(), "tiny_schedule.json").expect("parses");
        let ours = Schedule::respaced(8, 1000).expect("valid");
        assert_eq!(sched.steps().len(), 8);
        assert_eq!(norm.dim(), 69);
        for (a, b) in sched.steps().iter().zip(ours.steps()) {
            assert_eq!((a.t, a.t_prev), (b.t, b.t_prev));
            for (x, y) in [
                (a.alpha_bar, b.alpha_bar),
                (a.coef_x0, b.coef_x0),
                (a.coef_xt, b.coef_xt),
                (a.variance, b.variance),
            ] {
                assert!(
                    (x - y).abs() <= 1e-12 * y.abs().max(1e-9),
                    "t={}: {x} vs {y}",
                    a.t
                );
            }
        }
    }

    fn edit(f: impl FnOnce(&mut Value)) -> String {
        let mut v: Value = serde_json::from_str(&golden_json()).expect("json");
        f(&mut v);
        v.to_string()
    }

    fn err_of(text: &str) -> String {
        parse_schedule_json(text, "sched.json")
            .expect_err("must be rejected")
            .to_string()
    }

    #[test]
    fn malformed_schedule_json_is_rejected_with_file_and_field() {
        let e = err_of("{\n \"T\": 1000,\n \"steps\": [");
        assert!(
            e.starts_with("sched.json: not valid JSON") && e.contains("line"),
            "{e}"
        );
        let e = err_of(&edit(|v| v["steps"][2]["coef_x0"] = Value::from(0.5)));
        assert!(
            e.contains("sched.json") && e.contains("step 2") && e.contains("coef_x0"),
            "{e}"
        );
        let e = err_of(&edit(|v| v["steps"][3]["t"] = Value::from("x")));
        assert!(e.contains("steps[3].t"), "{e}");
        let e = err_of(&edit(|v| {
            v.as_object_mut().expect("obj").remove("normalisation");
        }));
        assert!(e.contains("normalisation"), "{e}");
        let e = err_of(&edit(|v| v["normalisation"]["std"][5] = Value::from(0.0)));
        assert!(e.contains("std[5]"), "{e}");
        let e = err_of(&edit(|v| v["steps"][0]["t_prev"] = Value::from(800)));
        assert!(e.contains("t_prev"), "{e}");
        let e = err_of(&edit(|v| v["steps"][7]["variance"] = Value::from(0.01)));
        assert!(e.contains("variance"), "{e}");
        let e = err_of(&edit(|v| v["steps_count"] = Value::from(7)));
        assert!(e.contains("steps_count"), "{e}");
        let e = err_of(&edit(|v| v["prediction"] = Value::from("eps")));
        assert!(e.contains("prediction"), "{e}");
        let e = err_of(&edit(|v| {
            v["steps"] = Value::Array(vec![]);
            v["steps_count"] = Value::from(0);
        }));
        assert!(e.contains("no steps"), "{e}");
        let e = err_of("[1, 2]");
        assert!(e.contains("expected an object"), "{e}");
    }

    #[test]
    fn missing_schedule_file_error_names_the_file() {
        let e = load_schedule_json(Path::new("/nonexistent/s.json")).expect_err("missing");
        assert!(e.to_string().contains("/nonexistent/s.json"), "{e}");
    }

    #[test]
    fn respaced_rejects_bad_step_counts() {
        assert!(Schedule::respaced(0, 1000).is_err());
        assert!(Schedule::respaced(1001, 1000).is_err());
        let one = Schedule::respaced(1, 1000).expect("K=1");
        assert_eq!(one.steps()[0].t, 999);
    }

    #[test]
    fn normalizer_round_trips_and_scales_gradients() {
        let n = Normalizer::new(vec![1.0, -2.0], vec![0.5, 4.0]).expect("valid");
        let x = [2.0f32, 6.0, 1.0, -2.0];
        let mut y = [0.0f32; 4];
        n.normalize(&x, &mut y);
        assert_eq!(y, [2.0, 2.0, 0.0, 0.0]);
        let mut z = [0.0f32; 4];
        n.denormalize(&y, &mut z);
        assert_eq!(z, x);
        let mut g = [1.0f32; 4];
        n.grad_to_normalized(&mut g);
        assert_eq!(g, [0.5, 4.0, 0.5, 4.0]);
        assert!(Normalizer::new(vec![0.0], vec![-1.0]).is_err());
        assert!(Normalizer::new(vec![f32::NAN], vec![1.0]).is_err());
        assert!(Normalizer::new(vec![0.0, 1.0], vec![1.0]).is_err());
    }
}
