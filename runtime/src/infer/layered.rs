//! The denoiser on two threads: the exported layer pieces, base branch here, ControlNet branch
//! on a worker thread.
//!
//! Base layer i and ControlNet layer i both read only layer i-1's outputs
//! (`training/dip_train/model.py`: `h_{i+1} = base_i(h_i) + z_i`, `(c_{i+1}, z_i) =
//! ctrl_i(c_i)`), so the two branches of a layer can run at the same time. The export
//! (`export.export_layered`) cuts the graph at the layer boundaries into pieces (`pre`:
//! inputs -> h, c; `base<i>`: h -> y; `ctrl<i>`: c -> c_next, z; `post`: h -> x0), each in
//! three modes: `fwd`, `fwdres` (outputs and jax.vjp's residuals) and `bwd` (residuals and
//! one cotangent per output -> the gradient of the piece's first input).
//!
//! Forward: this thread runs `pre`, hands `c` to the worker, which runs the ControlNet layers
//! back to back and sends each `z_i` as it is made, while this thread runs the base layers and
//! adds `z_i` to each `y_i`; then `post`. Backward: this thread runs `post`'s and the base
//! layers' backward and sends each `g_h` (the cotangent of `h_{i+1}`) to the worker, which
//! runs the ControlNet layers' backward (`g_z = g_h`, `g_c_next` from the layer above); then
//! `pre`'s backward takes both `g_h_0` and `g_c_0`. Every residual stays on the thread that
//! made it; only `[B, tokens, d]` activations cross (tract tensors, shared by `Arc`).
//!
//! The result equals the whole-graph forward and VJP to float rounding (tested). Errors on
//! either thread surface as a [`DenoiserError`] of the call; after one, the owner
//! ([`super::TractDenoiser`]) drops this engine and uses the whole graphs.

use std::path::Path;
use std::sync::Arc;
use std::sync::mpsc::{Receiver, Sender, channel};
use std::thread::JoinHandle;

use dip::diffusion::denoiser::{DenoiserError, DenoiserInput, DenoiserShape};
use tract_onnx::prelude::*;

use super::{InferError, KeptInput, Plan, backend, copy_out, fill};

/// The three modes of one piece.
struct Piece {
    fwd: TypedSimpleState,
    fwdres: TypedSimpleState,
    bwd: TypedSimpleState,
    /// Outputs of the `fwd` graph (the `fwdres` graph has these first, then residuals).
    n_out: usize,
}

fn load_plain(path: &Path) -> Result<TypedSimpleState, InferError> {
    let load = |msg: String| InferError::Load {
        path: path.to_path_buf(),
        msg,
    };
    let model = tract_onnx::onnx()
        .model_for_path(path)
        .map_err(|e| load(format!("{e:#}")))?;
    let plan: Plan = model
        .into_optimized()
        .map_err(|e| load(format!("optimize: {e:#}")))?
        .into_runnable()
        .map_err(|e| load(format!("plan: {e:#}")))?;
    TypedSimpleState::new(&plan).map_err(|e| load(format!("state: {e:#}")))
}

fn n_inputs(s: &TypedSimpleState) -> usize {
    s.model().inputs.len()
}

fn n_outputs(s: &TypedSimpleState) -> usize {
    s.model().outputs.len()
}

impl Piece {
    /// Loads `files(mode)` for the three modes and checks that they fit together: `fwdres`
    /// has `fwd`'s outputs plus R residuals, `bwd` takes the R residuals plus one cotangent
    /// per output and returns one gradient; `n_in` is the piece's input count.
    fn load(files: &dyn Fn(&str) -> std::path::PathBuf, n_in: usize) -> Result<Self, InferError> {
        let (pf, pr, pb) = (files("fwd"), files("fwdres"), files("bwd"));
        let fwd = load_plain(&pf)?;
        let fwdres = load_plain(&pr)?;
        let bwd = load_plain(&pb)?;
        let bad = |p: &Path, msg: String| InferError::Interface {
            path: p.to_path_buf(),
            msg,
        };
        let n_out = n_outputs(&fwd);
        if n_inputs(&fwd) != n_in || n_inputs(&fwdres) != n_in {
            return Err(bad(
                &pf,
                format!(
                    "piece graphs have {} / {} inputs, expected {n_in}",
                    n_inputs(&fwd),
                    n_inputs(&fwdres)
                ),
            ));
        }
        let n_res = n_outputs(&fwdres).checked_sub(n_out).ok_or_else(|| {
            bad(
                &pr,
                format!("fewer outputs than the {n_out} of {}", pf.display()),
            )
        })?;
        if n_inputs(&bwd) != n_res + n_out || n_outputs(&bwd) != 1 {
            return Err(bad(
                &pb,
                format!(
                    "bwd has {} inputs and {} outputs, expected {n_res} residuals + {n_out} \
                     cotangents and 1 gradient",
                    n_inputs(&bwd),
                    n_outputs(&bwd)
                ),
            ));
        }
        Ok(Self {
            fwd,
            fwdres,
            bwd,
            n_out,
        })
    }

    /// Runs `fwd` or (`keep`) `fwdres`; with `keep` the residuals are moved into `kept`.
    fn forward(
        &mut self,
        ins: TVec<TValue>,
        keep: Option<&mut TVec<TValue>>,
    ) -> Result<TVec<TValue>, DenoiserError> {
        let run = |s: &mut TypedSimpleState, ins| s.run(ins).map_err(|e| backend(format!("{e:#}")));
        match keep {
            None => run(&mut self.fwd, ins),
            Some(kept) => {
                let mut outs = run(&mut self.fwdres, ins)?;
                kept.clear();
                kept.extend(outs.drain(self.n_out..));
                Ok(outs)
            }
        }
    }

    /// `bwd` on the kept residuals and the cotangents; returns the input gradient.
    fn backward(&mut self, kept: &TVec<TValue>, cts: &[TValue]) -> Result<TValue, DenoiserError> {
        let ins: TVec<TValue> = kept.iter().chain(cts).cloned().collect();
        let mut outs = self.bwd.run(ins).map_err(|e| backend(format!("{e:#}")))?;
        Ok(outs.remove(0))
    }
}

/// `y + z` (both `[B, tokens, d]`), in `y`'s buffer when nothing else holds it.
fn add(y: TValue, z: &TValue) -> Result<TValue, DenoiserError> {
    let mut t = y.into_tensor();
    {
        let zp = z.try_as_plain_ram().map_err(backend)?;
        let zs = zp.as_slice::<f32>().map_err(backend)?;
        let mut tp = t.try_as_plain_ram_mut().map_err(backend)?;
        let ts = tp.as_slice_mut::<f32>().map_err(backend)?;
        if ts.len() != zs.len() {
            return Err(DenoiserError::Backend(format!(
                "layer link: {} values, ControlNet gave {}",
                ts.len(),
                zs.len()
            )));
        }
        for (a, b) in ts.iter_mut().zip(zs) {
            *a += b;
        }
    }
    Ok(t.into_tvalue())
}

enum ToWorker {
    /// Nothing to do: sent before `pre` runs, so that the worker is awake (polling) when
    /// [`ToWorker::Forward`] follows.
    Wake,
    /// Run every ControlNet layer from `c_0`, sending each `z_i`; `keep`: with residuals.
    Forward { c: TValue, keep: bool },
    /// Run the ControlNet backward; the `g_h` of each layer follows as [`ToWorker::Grad`].
    Backward,
    /// The cotangent of `h_{i+1}` for ControlNet layer `i`'s backward.
    Grad(TValue),
}

type FromWorker = Result<TValue, String>;

struct WorkerState {
    ctrl: Vec<Piece>,
    kept: Vec<TVec<TValue>>,
    zero: TValue,
}

impl WorkerState {
    fn run(mut self, rx: Receiver<ToWorker>, tx: Sender<FromWorker>) {
        while let Ok(msg) = recv_spin(&rx) {
            let ok = match msg {
                ToWorker::Wake => true,
                ToWorker::Forward { c, keep } => self.forward(c, keep, &tx),
                ToWorker::Backward => self.backward(&rx, &tx),
                ToWorker::Grad(_) => true, // left over from a failed call: ignore
            };
            if !ok {
                return;
            }
        }
    }

    /// False when the owner is gone.
    fn forward(&mut self, mut c: TValue, keep: bool, tx: &Sender<FromWorker>) -> bool {
        for (piece, kept) in self.ctrl.iter_mut().zip(&mut self.kept) {
            match piece.forward(tvec![c.clone()], keep.then_some(kept)) {
                Ok(mut outs) if outs.len() == 2 => {
                    let z = outs.pop().expect("two outputs");
                    c = outs.pop().expect("two outputs");
                    if tx.send(Ok(z)).is_err() {
                        return false;
                    }
                }
                Ok(outs) => {
                    let msg = format!("ControlNet piece gave {} outputs, expected 2", outs.len());
                    return tx.send(Err(msg)).is_ok();
                }
                Err(e) => return tx.send(Err(e.to_string())).is_ok(),
            }
        }
        true
    }

    fn backward(&mut self, rx: &Receiver<ToWorker>, tx: &Sender<FromWorker>) -> bool {
        let mut gc = self.zero.clone();
        for (piece, kept) in self.ctrl.iter_mut().zip(&self.kept).rev() {
            let gh = match recv_spin(rx) {
                Ok(ToWorker::Grad(g)) => g,
                Ok(_) => return tx.send(Err("backward: expected a gradient".into())).is_ok(),
                Err(_) => return false,
            };
            match piece.backward(kept, &[gc, gh]) {
                Ok(g) => gc = g,
                Err(e) => return tx.send(Err(e.to_string())).is_ok(),
            }
        }
        tx.send(Ok(gc)).is_ok()
    }
}

fn send(tx: &Option<Sender<ToWorker>>, m: ToWorker) -> Result<(), DenoiserError> {
    tx.as_ref()
        .and_then(|t| t.send(m).ok())
        .ok_or_else(|| DenoiserError::Backend("ControlNet worker thread is gone".into()))
}

/// How long a thread polls for the other's next message before it sleeps: a message is
/// usually due within a layer's time (~0.3 ms), and waking a sleeping thread costs tens of
/// microseconds each time, several times per call.
const SPIN: std::time::Duration = std::time::Duration::from_micros(200);

/// `rx.recv()`, polling for up to [`SPIN`] first.
fn recv_spin<T>(rx: &Receiver<T>) -> Result<T, std::sync::mpsc::RecvError> {
    let t0 = std::time::Instant::now();
    loop {
        for _ in 0..64 {
            match rx.try_recv() {
                Ok(m) => return Ok(m),
                Err(std::sync::mpsc::TryRecvError::Disconnected) => {
                    return Err(std::sync::mpsc::RecvError);
                }
                Err(std::sync::mpsc::TryRecvError::Empty) => std::hint::spin_loop(),
            }
        }
        if t0.elapsed() > SPIN {
            return rx.recv();
        }
    }
}

fn recv(rx: &Receiver<FromWorker>) -> Result<TValue, DenoiserError> {
    match recv_spin(rx) {
        Ok(Ok(v)) => Ok(v),
        Ok(Err(e)) => Err(DenoiserError::Backend(format!("ControlNet worker: {e}"))),
        Err(_) => Err(DenoiserError::Backend(
            "ControlNet worker thread is gone".into(),
        )),
    }
}

/// The two-thread executor of the layer pieces at one batch size.
pub(crate) struct Layered {
    pre: Piece,
    base: Vec<Piece>,
    post: Piece,
    /// Reusable input tensors of `pre`: x_t, t, action, hint, mask.
    pre_in: Vec<Arc<Tensor>>,
    /// Reusable `v` input of `post`'s backward.
    v: Arc<Tensor>,
    kept_pre: TVec<TValue>,
    kept_base: Vec<TVec<TValue>>,
    kept_post: TVec<TValue>,
    /// The input the kept residuals (here and on the worker) belong to.
    pub(crate) kept: KeptInput,
    tx: Option<Sender<ToWorker>>,
    rx: Receiver<FromWorker>,
    handle: Option<JoinHandle<()>>,
}

impl std::fmt::Debug for Layered {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Layered")
            .field("layers", &self.base.len())
            .finish()
    }
}

impl Drop for Layered {
    fn drop(&mut self) {
        drop(self.tx.take());
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
    }
}

impl Layered {
    /// Loads the pieces of a model with `layers` layers (`file(piece, mode)` gives each
    /// file) and starts the worker thread.
    pub(crate) fn load(
        file: &dyn Fn(&str, &str) -> std::path::PathBuf,
        layers: usize,
        s: &DenoiserShape,
    ) -> Result<Self, InferError> {
        let piece = |name: &str, n_in: usize| Piece::load(&|mode| file(name, mode), n_in);
        let pre = piece("pre", 5)?;
        let mut base = Vec::with_capacity(layers);
        let mut ctrl = Vec::with_capacity(layers);
        for i in 0..layers {
            base.push(piece(&format!("base{i}"), 1)?);
            ctrl.push(piece(&format!("ctrl{i}"), 1)?);
        }
        let post = piece("post", 1)?;
        let shape_err = |p: std::path::PathBuf, msg: String| InferError::Interface { path: p, msg };
        if pre.n_out != 2 || post.n_out != 1 {
            return Err(shape_err(
                file("pre", "fwd"),
                format!(
                    "pre / post have {} / {} outputs, expected 2 / 1",
                    pre.n_out, post.n_out
                ),
            ));
        }
        if let Some(i) = (0..layers).find(|&i| base[i].n_out != 1 || ctrl[i].n_out != 2) {
            return Err(shape_err(
                file(&format!("ctrl{i}"), "fwd"),
                "a base piece needs 1 output and a ControlNet piece 2".into(),
            ));
        }
        // The token activation shape, from post's input.
        let hfact = post
            .fwd
            .model()
            .outlet_fact(post.fwd.model().inputs[0])
            .map_err(|e| shape_err(file("post", "fwd"), format!("{e:#}")))?;
        let hshape: Vec<usize> = hfact
            .shape
            .as_concrete()
            .map(|c| c.to_vec())
            .ok_or_else(|| shape_err(file("post", "fwd"), "input shape not concrete".into()))?;
        let tensor = |shape: &[usize], int: bool| -> Result<Arc<Tensor>, InferError> {
            let t = if int {
                Tensor::zero::<i32>(shape)
            } else {
                Tensor::zero::<f32>(shape)
            };
            t.map(Arc::new)
                .map_err(|e| shape_err(file("pre", "fwd"), format!("{e:#}")))
        };
        let (b, f, p, j) = (s.batch, s.frames, s.pose_dim, s.joints);
        let pre_in = vec![
            tensor(&[b, f, p], false)?,
            tensor(&[b], true)?,
            tensor(&[b], true)?,
            tensor(&[b, f, j, 3], false)?,
            tensor(&[b, f, j], false)?,
        ];
        let v = tensor(&[b, f, p], false)?;
        let zero = TValue::from_const(tensor(&hshape, false)?);
        let (tx, wrx) = channel();
        let (wtx, rx) = channel();
        let worker = WorkerState {
            kept: (0..layers).map(|_| TVec::new()).collect(),
            ctrl,
            zero,
        };
        let handle = std::thread::Builder::new()
            .name("dip-controlnet".into())
            .spawn(move || worker.run(wrx, wtx))
            .map_err(|e| shape_err(file("pre", "fwd"), format!("worker thread: {e}")))?;
        Ok(Self {
            pre,
            kept_base: (0..layers).map(|_| TVec::new()).collect(),
            base,
            post,
            pre_in,
            v,
            kept_pre: TVec::new(),
            kept_post: TVec::new(),
            kept: KeptInput::new(s),
            tx: Some(tx),
            rx,
            handle: Some(handle),
        })
    }

    /// `x0_hat` into `out`; with `keep` the residuals of every piece are kept (and the input
    /// recorded) for [`Self::backward`].
    pub(crate) fn forward(
        &mut self,
        inp: &DenoiserInput<'_>,
        out: &mut [f32],
        keep: bool,
    ) -> Result<(), DenoiserError> {
        if keep {
            // Overwritten below; a plain forward leaves the kept residuals (and input) valid.
            self.kept.clear();
        }
        send(&self.tx, ToWorker::Wake)?;
        fill(&mut self.pre_in[0], inp.x_t)?;
        fill(&mut self.pre_in[1], inp.t)?;
        fill(&mut self.pre_in[2], inp.action)?;
        fill(&mut self.pre_in[3], inp.hint)?;
        fill(&mut self.pre_in[4], inp.mask)?;
        let ins: TVec<TValue> = self
            .pre_in
            .iter()
            .map(|a| TValue::from_const(a.clone()))
            .collect();
        let mut hc = self.pre.forward(ins, keep.then_some(&mut self.kept_pre))?;
        let c = hc.pop().expect("pre has 2 outputs");
        let mut h = hc.pop().expect("pre has 2 outputs");
        send(&self.tx, ToWorker::Forward { c, keep })?;
        for (piece, kept) in self.base.iter_mut().zip(&mut self.kept_base) {
            let mut y = piece.forward(tvec![h], keep.then_some(kept))?;
            let z = recv(&self.rx)?;
            h = add(y.remove(0), &z)?;
        }
        let x0 = self
            .post
            .forward(tvec![h], keep.then_some(&mut self.kept_post))?;
        copy_out(&x0[0], out)?;
        if keep {
            self.kept.set(inp);
        }
        Ok(())
    }

    /// `J^T v` at the input of the last keeping [`Self::forward`] into `out_grad`.
    pub(crate) fn backward(
        &mut self,
        v: &[f32],
        out_grad: &mut [f32],
    ) -> Result<(), DenoiserError> {
        send(&self.tx, ToWorker::Backward)?;
        fill(&mut self.v, v)?;
        let mut gh = self
            .post
            .backward(&self.kept_post, &[TValue::from_const(self.v.clone())])?;
        for (piece, kept) in self.base.iter_mut().zip(&self.kept_base).rev() {
            send(&self.tx, ToWorker::Grad(gh.clone()))?;
            gh = piece.backward(kept, &[gh])?;
        }
        let gc = recv(&self.rx)?;
        let g = self.pre.backward(&self.kept_pre, &[gh, gc])?;
        copy_out(&g, out_grad)
    }
}
