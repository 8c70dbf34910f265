//! Inference: the motion prior's ONNX graphs run by tract.
//!
//! [`TractDenoiser`] loads a forward graph and a forward+VJP graph once (exported by
//! `training/dip_train/export.py`), fixes their input facts to one batch size, optimizes them,
//! and keeps a runnable plan and a per-instance state for each. Use one instance per thread.
//!
//! Input tensors are allocated once at load and reused: each call copies the caller's slices
//! into them and hands tract shared references (tract's `reset_turn` drops its references after
//! the run, so the next call writes in place; if one is still shared a new tensor is made).
//! Outputs are copied into the caller's buffers. tract itself still allocates its
//! intermediate and output tensors per run (measured by `benches/sampler.rs`, see docs/perf.md).
//!
//! [`TractDenoiser::load_package`] loads the shipped form ([`package`]): graphs that share one
//! external-data weights file, checked against the manifest's sha256 first.
//!
//! When the package also has the VJP split at its residuals (`fwdres`: inputs -> x0 and the
//! R tensors jax.vjp keeps; `bwd`: those R tensors and v -> `J^T v`, see
//! `training/dip_train/export.py`), [`Denoiser::x0_keep`] runs `fwdres` and keeps the
//! residuals (tract's own output tensors, no copy) with a copy of the input, and
//! [`Denoiser::vjp_last`] at that same input runs only `bwd`. Guidance evaluates x0 and then
//! `J^T v` at the same point, so this removes the forward pass the forward+VJP graph would
//! recompute. Any other input falls back to the forward+VJP graph.

mod layered;
pub mod package;

use std::path::{Path, PathBuf};
use std::sync::Arc;

use dip::diffusion::denoiser::{
    Denoiser, DenoiserError, DenoiserInput, DenoiserShape, check_motion_buffer,
};
use tract_onnx::prelude::*;

/// Why a graph could not be loaded.
#[derive(Debug, thiserror::Error)]
pub enum InferError {
    /// The ONNX file could not be read or parsed, or tract rejected it.
    #[error("{path}: cannot load ONNX graph: {msg}")]
    Load {
        /// The graph file.
        path: PathBuf,
        /// tract's message.
        msg: String,
    },
    /// A model package's manifest or files are missing, malformed or fail their checksum.
    #[error("{path}: model package: {msg}")]
    Package {
        /// The manifest or the file at fault.
        path: PathBuf,
        /// What is wrong.
        msg: String,
    },
    /// The graph's inputs or outputs do not match the expected shape.
    #[error("{path}: {msg}")]
    Interface {
        /// The graph file.
        path: PathBuf,
        /// What differs.
        msg: String,
    },
}

type Plan = Arc<TypedRunnableModel>;

/// One optimized graph, its run state and its reusable input tensors.
struct Graph {
    state: TypedSimpleState,
    n_inputs: usize,
    inputs: Vec<Arc<Tensor>>,
}

impl std::fmt::Debug for Graph {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Graph")
            .field("n_inputs", &self.n_inputs)
            .finish()
    }
}

fn load_graph(path: &Path, s: &DenoiserShape, with_v: bool) -> Result<Graph, InferError> {
    load_graph_outputs(path, s, with_v, if with_v { Some(2) } else { Some(1) })
}

/// `n_out`: the exact output count, every output f32 [b, f, p]; `None`: at least one output,
/// only the first is checked (the fwdres graph, whose residual outputs have their own shapes).
fn load_graph_outputs(
    path: &Path,
    s: &DenoiserShape,
    with_v: bool,
    n_out: Option<usize>,
) -> Result<Graph, InferError> {
    let load = |msg: String| InferError::Load {
        path: path.to_path_buf(),
        msg,
    };
    let (b, f, p, j) = (s.batch, s.frames, s.pose_dim, s.joints);
    let mut facts: Vec<InferenceFact> = vec![
        f32::fact([b, f, p]).into(),
        i32::fact([b]).into(),
        i32::fact([b]).into(),
        f32::fact([b, f, j, 3]).into(),
        f32::fact([b, f, j]).into(),
    ];
    if with_v {
        facts.push(f32::fact([b, f, p]).into());
    }
    let mut shapes: Vec<Vec<usize>> = vec![
        vec![b, f, p],
        vec![b],
        vec![b],
        vec![b, f, j, 3],
        vec![b, f, j],
    ];
    if with_v {
        shapes.push(vec![b, f, p]);
    }
    let mut model = tract_onnx::onnx()
        .model_for_path(path)
        .map_err(|e| load(format!("{e:#}")))?;
    let n_in = model.inputs.len();
    if n_in != facts.len() {
        return Err(InferError::Interface {
            path: path.to_path_buf(),
            msg: format!("graph has {n_in} inputs, expected {}", facts.len()),
        });
    }
    for (i, fact) in facts.into_iter().enumerate() {
        model = model
            .with_input_fact(i, fact)
            .map_err(|e| load(format!("input {i}: {e:#}")))?;
    }
    let typed = model
        .into_optimized()
        .map_err(|e| load(format!("optimize: {e:#}")))?;
    let n_outputs = typed.outputs.len();
    if n_out.is_some_and(|n| n != n_outputs) || n_outputs == 0 {
        return Err(InferError::Interface {
            path: path.to_path_buf(),
            msg: format!(
                "graph has {n_outputs} outputs, expected {}",
                n_out.map_or("at least 1".to_string(), |n| n.to_string())
            ),
        });
    }
    let checked = n_out.unwrap_or(1);
    for (i, o) in typed.outputs.iter().take(checked).enumerate() {
        let fact = typed.outlet_fact(*o).map_err(|e| load(format!("{e:#}")))?;
        let shape: Option<Vec<usize>> = fact.shape.as_concrete().map(|c| c.to_vec());
        if shape.as_deref() != Some(&[b, f, p][..]) || fact.datum_type != f32::datum_type() {
            return Err(InferError::Interface {
                path: path.to_path_buf(),
                msg: format!("output {i} is {fact:?}, expected f32 [{b}, {f}, {p}]"),
            });
        }
    }
    let plan: Plan = typed
        .into_runnable()
        .map_err(|e| load(format!("plan: {e:#}")))?;
    let state = TypedSimpleState::new(&plan).map_err(|e| load(format!("state: {e:#}")))?;
    let mut inputs = Vec::with_capacity(n_in);
    for (i, shape) in shapes.iter().enumerate() {
        let t = if i == 1 || i == 2 {
            Tensor::zero::<i32>(shape)
        } else {
            Tensor::zero::<f32>(shape)
        };
        inputs.push(Arc::new(
            t.map_err(|e| load(format!("input buffer {i}: {e:#}")))?,
        ));
    }
    Ok(Graph {
        state,
        n_inputs: n_in,
        inputs,
    })
}

/// Whether running the layer pieces on two threads can pay: at least two hardware threads.
/// With one, the two threads would take turns (and each polls before it sleeps), so the
/// whole graphs are used.
pub fn layered_pays() -> bool {
    std::thread::available_parallelism().map_or(1, std::num::NonZero::get) >= 2
}

/// Clears the upper halves of the vector registers (`vzeroupper`) after tract has run.
///
/// tract's AVX-512 / AVX2 kernels return with that state dirty, and the code compiled for the
/// baseline x86-64 target (SSE, not VEX-encoded) that runs next on the same thread, ours
/// included (FK, rewards, noise), then pays for every vector instruction: measured here,
/// 11,040 normal draws take 0.2 ms before any tract call and 2.0 ms after one, 0.2 ms again
/// after `vzeroupper` (`runtime/examples/avx_state.rs`). Every [`TractDenoiser`] call ends
/// with it; a no-op on CPUs without AVX and on other architectures.
pub fn clear_upper_vector_state() {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx") {
        // SAFETY: the CPU has AVX (checked just above).
        unsafe { zeroupper() }
    }
}

/// `r`, after [`clear_upper_vector_state`].
fn cleared<R>(r: R) -> R {
    clear_upper_vector_state();
    r
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx")]
unsafe fn zeroupper() {
    std::arch::x86_64::_mm256_zeroupper();
}

fn backend(e: impl std::fmt::Display) -> DenoiserError {
    DenoiserError::Backend(e.to_string())
}

/// Copy `data` into a reusable input tensor (in place when tract holds no reference to it).
fn fill<T: Datum + Copy>(slot: &mut Arc<Tensor>, data: &[T]) -> Result<(), DenoiserError> {
    if let Some(t) = Arc::get_mut(slot) {
        let mut view = t.try_as_plain_ram_mut().map_err(backend)?;
        let dst = view.as_slice_mut::<T>().map_err(backend)?;
        if dst.len() != data.len() {
            return Err(DenoiserError::Length {
                what: "graph input",
                expected: dst.len(),
                got: data.len(),
            });
        }
        dst.copy_from_slice(data);
        return Ok(());
    }
    let shape: Vec<usize> = slot.shape().to_vec();
    *slot = Arc::new(Tensor::from_shape(&shape, data).map_err(backend)?);
    Ok(())
}

impl Graph {
    /// Fill the inputs and run; the outputs are tract's tensors.
    fn run(
        &mut self,
        inp: &DenoiserInput<'_>,
        v: Option<&[f32]>,
    ) -> Result<TVec<TValue>, DenoiserError> {
        fill(&mut self.inputs[0], inp.x_t)?;
        fill(&mut self.inputs[1], inp.t)?;
        fill(&mut self.inputs[2], inp.action)?;
        fill(&mut self.inputs[3], inp.hint)?;
        fill(&mut self.inputs[4], inp.mask)?;
        if let Some(v) = v {
            fill(&mut self.inputs[5], v)?;
        }
        let ins: TVec<TValue> = self
            .inputs
            .iter()
            .map(|a| TValue::from_const(a.clone()))
            .collect();
        debug_assert_eq!(ins.len(), self.n_inputs);
        self.state.run(ins).map_err(|e| backend(format!("{e:#}")))
    }
}

fn copy_out(v: &TValue, out: &mut [f32]) -> Result<(), DenoiserError> {
    let plain = v.try_as_plain_ram().map_err(backend)?;
    let src = plain.as_slice::<f32>().map_err(backend)?;
    if src.len() != out.len() {
        return Err(DenoiserError::Length {
            what: "graph output",
            expected: out.len(),
            got: src.len(),
        });
    }
    out.copy_from_slice(src);
    Ok(())
}

/// The backward half of the VJP split: (r_0..r_{R-1}, v) -> `J^T v`.
struct Backward {
    state: TypedSimpleState,
    /// Reusable `v` input.
    v: Arc<Tensor>,
}

/// A copy of the input that kept residuals belong to (x_t, t, action, hint, mask).
#[derive(Debug)]
pub(crate) struct KeptInput {
    valid: bool,
    x: Vec<f32>,
    t: Vec<i32>,
    action: Vec<i32>,
    hint: Vec<f32>,
    mask: Vec<f32>,
}

impl KeptInput {
    fn new(s: &DenoiserShape) -> Self {
        Self {
            valid: false,
            x: vec![0.0; s.motion_len()],
            t: vec![0; s.batch],
            action: vec![0; s.batch],
            hint: vec![0.0; s.hint_len()],
            mask: vec![0.0; s.mask_len()],
        }
    }

    fn set(&mut self, inp: &DenoiserInput<'_>) {
        self.x.copy_from_slice(inp.x_t);
        self.t.copy_from_slice(inp.t);
        self.action.copy_from_slice(inp.action);
        self.hint.copy_from_slice(inp.hint);
        self.mask.copy_from_slice(inp.mask);
        self.valid = true;
    }

    fn clear(&mut self) {
        self.valid = false;
    }

    fn matches(&self, inp: &DenoiserInput<'_>) -> bool {
        self.valid
            && inp.x_t == &self.x[..]
            && inp.t == &self.t[..]
            && inp.action == &self.action[..]
            && inp.hint == &self.hint[..]
            && inp.mask == &self.mask[..]
    }
}

/// The VJP split at its residuals, and what the last `x0_keep` kept.
struct Split {
    fwdres: Graph,
    bwd: Backward,
    /// Residuals of the last `fwdres` run (empty: nothing kept).
    kept: TVec<TValue>,
    /// The input those residuals belong to.
    kept_input: KeptInput,
}

impl std::fmt::Debug for Split {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Split")
            .field(
                "residuals",
                &self.fwdres.state.model().outputs.len().saturating_sub(1),
            )
            .field("kept", &!self.kept.is_empty())
            .finish()
    }
}

impl Split {
    fn load(fwdres: &Path, bwd: &Path, s: &DenoiserShape) -> Result<Self, InferError> {
        let fr = load_graph_outputs(fwdres, s, false, None)?;
        let n_res = fr.state.model().outputs.len() - 1;
        let interface = |msg: String| InferError::Interface {
            path: bwd.to_path_buf(),
            msg,
        };
        let load = |msg: String| InferError::Load {
            path: bwd.to_path_buf(),
            msg,
        };
        // The bwd graph's inputs are fwdres's residual outputs (declared concrete shapes)
        // plus v [b, f, p].
        let mut model = tract_onnx::onnx()
            .model_for_path(bwd)
            .map_err(|e| load(format!("{e:#}")))?;
        if model.inputs.len() != n_res + 1 {
            return Err(interface(format!(
                "graph has {} inputs, expected {} residuals (from {}) + v",
                model.inputs.len(),
                n_res,
                fwdres.display()
            )));
        }
        let fr_model = fr.state.model();
        for i in 0..n_res {
            let f = fr_model
                .outlet_fact(fr_model.outputs[1 + i])
                .map_err(|e| load(format!("{e:#}")))?;
            let shape: Vec<usize> = f
                .shape
                .as_concrete()
                .map(|c| c.to_vec())
                .ok_or_else(|| interface(format!("residual {i} has no concrete shape")))?;
            model = model
                .with_input_fact(i, InferenceFact::dt_shape(f.datum_type, shape))
                .map_err(|e| load(format!("input {i}: {e:#}")))?;
        }
        let vshape = [s.batch, s.frames, s.pose_dim];
        model = model
            .with_input_fact(n_res, f32::fact(vshape).into())
            .map_err(|e| load(format!("input v: {e:#}")))?;
        let typed = model
            .into_optimized()
            .map_err(|e| load(format!("optimize: {e:#}")))?;
        if typed.outputs.len() != 1 {
            return Err(interface(format!(
                "graph has {} outputs, expected 1",
                typed.outputs.len()
            )));
        }
        let of = typed
            .outlet_fact(typed.outputs[0])
            .map_err(|e| load(format!("{e:#}")))?;
        if of.shape.as_concrete() != Some(&vshape[..]) || of.datum_type != f32::datum_type() {
            return Err(interface(format!(
                "output is {of:?}, expected f32 {vshape:?}"
            )));
        }
        let plan: Plan = typed
            .into_runnable()
            .map_err(|e| load(format!("plan: {e:#}")))?;
        let state = TypedSimpleState::new(&plan).map_err(|e| load(format!("state: {e:#}")))?;
        let v = Arc::new(Tensor::zero::<f32>(&vshape).map_err(|e| load(format!("v: {e:#}")))?);
        Ok(Self {
            fwdres: fr,
            bwd: Backward { state, v },
            kept: TVec::new(),
            kept_input: KeptInput::new(s),
        })
    }

    fn keeps(&self, inp: &DenoiserInput<'_>) -> bool {
        !self.kept.is_empty() && self.kept_input.matches(inp)
    }
}

/// The motion prior through tract: forward and forward+VJP graphs at one fixed batch size
/// (and, when loaded, the VJP split at its residuals).
#[derive(Debug)]
pub struct TractDenoiser {
    shape: DenoiserShape,
    fwd: Graph,
    vjp: Graph,
    split: Option<Split>,
    /// The VJP split's files, not loaded yet (the layer pieces do its work; loaded when the
    /// pieces are switched off or fail).
    split_deferred: Option<(PathBuf, PathBuf)>,
    use_split: bool,
    layered: Option<layered::Layered>,
    use_layered: bool,
}

impl TractDenoiser {
    /// Load, fix input facts to `shape`, optimize and plan both graphs.
    ///
    /// # Errors
    /// [`InferError`] naming the file when a graph cannot be read, optimized, or does not have
    /// the expected inputs (x_t, t, action, hint, mask[, v]) and outputs (x0[, grad]).
    pub fn load(fwd: &Path, vjp: &Path, shape: DenoiserShape) -> Result<Self, InferError> {
        Ok(Self {
            shape,
            fwd: load_graph(fwd, &shape, false)?,
            vjp: load_graph(vjp, &shape, true)?,
            split: None,
            split_deferred: None,
            use_split: true,
            layered: None,
            use_layered: true,
        })
    }

    /// Also load the layer pieces of a model with `layers` encoder layers (`file(piece,
    /// mode)` names each graph) and start their ControlNet worker thread: every call then runs
    /// the base and ControlNet branches on two threads ([`layered`]).
    ///
    /// # Errors
    /// [`InferError`] naming the file when a piece cannot be loaded or the pieces do not fit
    /// together.
    pub fn with_layered(
        mut self,
        file: &dyn Fn(&str, &str) -> PathBuf,
        layers: usize,
    ) -> Result<Self, InferError> {
        self.layered = Some(layered::Layered::load(file, layers, &self.shape)?);
        Ok(self)
    }

    /// Whether the layer pieces (two-thread executor) are loaded.
    pub fn has_layered(&self) -> bool {
        self.layered.is_some()
    }

    /// Use the layer pieces when loaded (default) or the whole graphs (for comparisons; the
    /// results agree to float rounding).
    pub fn set_use_layered(&mut self, on: bool) {
        self.use_layered = on;
        if !on {
            self.load_deferred_split();
        }
        if let Some(l) = &mut self.layered {
            l.kept.clear();
        }
    }

    /// The layered executor when in use.
    fn layered_on(&mut self) -> Option<&mut layered::Layered> {
        self.layered.as_mut().filter(|_| self.use_layered)
    }

    /// [`Denoiser::x0`] without clearing the upper vector state afterwards (for
    /// `examples/avx_state.rs`, which measures what that clearing is for).
    ///
    /// # Errors
    /// As [`Denoiser::x0`].
    pub fn x0_uncleared(
        &mut self,
        input: &DenoiserInput<'_>,
        out: &mut [f32],
    ) -> Result<(), DenoiserError> {
        self.x0_run(input, out)
    }

    /// After a failure of the layered executor: log it, drop it (the whole graphs take over).
    fn layered_failed(&mut self, e: &DenoiserError) {
        log::warn!("layered denoiser failed ({e}); using the whole graphs from now on");
        self.layered = None;
        self.load_deferred_split();
    }

    /// Also load the VJP split (`fwdres`, `bwd`), used by `x0_keep` / `vjp_last`.
    ///
    /// # Errors
    /// [`InferError`] naming the file when a graph cannot be loaded or the two do not fit
    /// together (bwd's inputs must be fwdres's residual outputs plus v).
    pub fn with_split(mut self, fwdres: &Path, bwd: &Path) -> Result<Self, InferError> {
        self.split = Some(Split::load(fwdres, bwd, &self.shape)?);
        Ok(self)
    }

    /// Whether the VJP split is loaded.
    pub fn has_split(&self) -> bool {
        self.split.is_some() || self.split_deferred.is_some()
    }

    /// Register the VJP split's files without loading them: with the layer pieces loaded
    /// they are needed only when the pieces are switched off ([`Self::set_use_layered`]) or
    /// fail, and they would hold another copy of the weights (~40 MB) meanwhile.
    pub fn with_split_deferred(mut self, fwdres: &Path, bwd: &Path) -> Self {
        self.split_deferred = Some((fwdres.to_path_buf(), bwd.to_path_buf()));
        self
    }

    /// Loads a deferred VJP split now (on failure: logged, the forward+VJP graph serves).
    fn load_deferred_split(&mut self) {
        if let Some((fr, bw)) = self.split_deferred.take() {
            match Split::load(&fr, &bw, &self.shape) {
                Ok(sp) => self.split = Some(sp),
                Err(e) => log::warn!("VJP split not loaded ({e}); using the forward+VJP graph"),
            }
        }
    }

    /// Use the VJP split when loaded (default) or always the forward+VJP graph (for
    /// comparisons; the results agree to float rounding).
    pub fn set_use_split(&mut self, on: bool) {
        self.use_split = on;
        if let Some(sp) = &mut self.split {
            sp.kept.clear();
        }
    }

    /// Load the forward and forward+VJP graphs of a verified [`package::ModelPackage`] at
    /// `batch` (shape from the package's model config), the VJP split and the layer pieces
    /// when the package has them (the pieces only when [`layered_pays`]).
    ///
    /// # Errors
    /// [`InferError::Package`] when the package lacks a graph at `batch`; otherwise as
    /// [`Self::load`].
    pub fn load_package(pkg: &package::ModelPackage, batch: usize) -> Result<Self, InferError> {
        let d = Self::load(
            pkg.graph(package::GraphKind::Forward, batch)?,
            pkg.graph(package::GraphKind::Vjp, batch)?,
            pkg.shape(batch),
        )?;
        let split = match (
            pkg.graph(package::GraphKind::FwdRes, batch),
            pkg.graph(package::GraphKind::Bwd, batch),
        ) {
            (Ok(fr), Ok(bw)) => Some((fr, bw)),
            _ => None,
        };
        if pkg.has_pieces(batch) && layered_pays() {
            let file = |piece: &str, mode: &str| {
                pkg.piece(piece, mode, batch)
                    .map(Path::to_path_buf)
                    .unwrap_or_default()
            };
            let d = d.with_layered(&file, pkg.layers)?;
            return Ok(match split {
                Some((fr, bw)) => d.with_split_deferred(fr, bw),
                None => d,
            });
        }
        match split {
            Some((fr, bw)) => d.with_split(fr, bw),
            None => Ok(d),
        }
    }
}

impl TractDenoiser {
    fn x0_run(&mut self, input: &DenoiserInput<'_>, out: &mut [f32]) -> Result<(), DenoiserError> {
        input.check(&self.shape)?;
        check_motion_buffer("out", out, &self.shape)?;
        if let Some(l) = self.layered_on() {
            match l.forward(input, out, false) {
                Ok(()) => return Ok(()),
                Err(e) => self.layered_failed(&e),
            }
        }
        let outs = self.fwd.run(input, None)?;
        copy_out(&outs[0], out)
    }

    fn x0_vjp_run(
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
        if let Some(l) = self.layered_on() {
            match l
                .forward(input, out_x0, true)
                .and_then(|()| l.backward(v, out_grad))
            {
                Ok(()) => return Ok(()),
                Err(e) => self.layered_failed(&e),
            }
        }
        let outs = self.vjp.run(input, Some(v))?;
        copy_out(&outs[0], out_x0)?;
        copy_out(&outs[1], out_grad)
    }

    fn x0_keep_run(
        &mut self,
        input: &DenoiserInput<'_>,
        out: &mut [f32],
    ) -> Result<(), DenoiserError> {
        if self.layered_on().is_some() {
            input.check(&self.shape)?;
            check_motion_buffer("out", out, &self.shape)?;
            if let Some(l) = self.layered_on() {
                match l.forward(input, out, true) {
                    Ok(()) => return Ok(()),
                    Err(e) => self.layered_failed(&e),
                }
            }
        }
        let Some(sp) = self.split.as_mut().filter(|_| self.use_split) else {
            return self.x0_run(input, out);
        };
        input.check(&self.shape)?;
        check_motion_buffer("out", out, &self.shape)?;
        sp.kept.clear();
        let mut outs = sp.fwdres.run(input, None)?;
        copy_out(&outs[0], out)?;
        outs.remove(0);
        sp.kept = outs;
        sp.kept_input.set(input);
        Ok(())
    }

    fn vjp_last_run(
        &mut self,
        input: &DenoiserInput<'_>,
        v: &[f32],
        scratch_x0: &mut [f32],
        out_grad: &mut [f32],
    ) -> Result<(), DenoiserError> {
        let shape = self.shape;
        if let Some(l) = self.layered_on().filter(|l| l.kept.matches(input)) {
            check_motion_buffer("v", v, &shape)?;
            check_motion_buffer("out_grad", out_grad, &shape)?;
            match l.backward(v, out_grad) {
                Ok(()) => return Ok(()),
                Err(e) => self.layered_failed(&e),
            }
        }
        let Some(sp) = self
            .split
            .as_mut()
            .filter(|sp| self.use_split && sp.keeps(input))
        else {
            return self.x0_vjp_run(input, v, scratch_x0, out_grad);
        };
        check_motion_buffer("v", v, &self.shape)?;
        check_motion_buffer("out_grad", out_grad, &self.shape)?;
        fill(&mut sp.bwd.v, v)?;
        let mut ins: TVec<TValue> = sp.kept.iter().cloned().collect();
        ins.push(TValue::from_const(sp.bwd.v.clone()));
        let outs = sp
            .bwd
            .state
            .run(ins)
            .map_err(|e| backend(format!("{e:#}")))?;
        copy_out(&outs[0], out_grad)
    }
}

/// Every call ends with [`clear_upper_vector_state`] (see there why).
impl Denoiser for TractDenoiser {
    fn shape(&self) -> DenoiserShape {
        self.shape
    }

    fn x0(&mut self, input: &DenoiserInput<'_>, out: &mut [f32]) -> Result<(), DenoiserError> {
        cleared(self.x0_run(input, out))
    }

    fn x0_vjp(
        &mut self,
        input: &DenoiserInput<'_>,
        v: &[f32],
        out_x0: &mut [f32],
        out_grad: &mut [f32],
    ) -> Result<(), DenoiserError> {
        cleared(self.x0_vjp_run(input, v, out_x0, out_grad))
    }

    fn x0_keep(&mut self, input: &DenoiserInput<'_>, out: &mut [f32]) -> Result<(), DenoiserError> {
        cleared(self.x0_keep_run(input, out))
    }

    fn vjp_last(
        &mut self,
        input: &DenoiserInput<'_>,
        v: &[f32],
        scratch_x0: &mut [f32],
        out_grad: &mut [f32],
    ) -> Result<(), DenoiserError> {
        cleared(self.vjp_last_run(input, v, scratch_x0, out_grad))
    }
}
