//! Per-op time of one ONNX denoiser graph in tract (what to optimise in the exported graphs).
//!
//! `cargo run --release -p dip-runtime --example tract_profile -- models/student_fwd_b1.onnx [runs]`
//! prints, per op name, the total time per run, the node count and the share, after the same
//! input facts and `into_optimized` as `TractDenoiser` (batch from the file name, 160 frames).

use std::collections::HashMap;
use std::time::Instant;

use tract_onnx::prelude::*;
use tract_onnx::tract_core::plan::eval;

fn main() -> TractResult<()> {
    let args: Vec<String> = std::env::args().collect();
    let path = args.get(1).expect("usage: tract_profile GRAPH.onnx [runs]");
    let runs: usize = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(30);
    let b = if path.contains("_b8") { 8 } else { 1 };
    let with_v = path.contains("vjp");
    let (f, p, j) = (160usize, 69usize, 22usize);
    let mut model = tract_onnx::onnx().model_for_path(path)?;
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
    let bwd = path.contains("bwd");
    if !bwd {
        for (i, fact) in facts.into_iter().enumerate() {
            model = model.with_input_fact(i, fact)?;
        }
    }
    let plan = model.into_optimized()?.into_runnable()?;
    let mut state = TypedSimpleState::new(&plan)?;
    let mut inputs: TVec<TValue> = tvec![
        Tensor::from_shape(&[b, f, p], &vec![0.3f32; b * f * p])?.into(),
        Tensor::from_shape(&[b], &vec![500i32; b])?.into(),
        Tensor::from_shape(&[b], &vec![0i32; b])?.into(),
        Tensor::zero::<f32>(&[b, f, j, 3])?.into(),
        Tensor::zero::<f32>(&[b, f, j])?.into(),
    ];
    if with_v {
        inputs.push(Tensor::from_shape(&[b, f, p], &vec![0.01f32; b * f * p])?.into());
    }
    if bwd {
        // Residual inputs + v, shapes as declared in the graph.
        inputs.clear();
        for o in &plan.model().inputs {
            let f = plan.model().outlet_fact(*o)?;
            let shape: Vec<usize> = f.shape.as_concrete().expect("concrete").to_vec();
            let n: usize = shape.iter().product();
            inputs.push(Tensor::from_shape(&shape, &vec![0.1f32; n])?.into());
        }
    }
    let mut per_op: HashMap<String, (f64, usize)> = HashMap::new();
    let mut per_node: HashMap<usize, f64> = HashMap::new();
    let t0 = Instant::now();
    for r in 0..runs + 3 {
        state.run_plan_with_eval(inputs.clone(), |ctx, st, node, input| {
            let t = Instant::now();
            let out = eval(ctx, st, node, input);
            if r >= 3 {
                let e = per_op.entry(node.op().name().to_string()).or_default();
                e.0 += t.elapsed().as_secs_f64();
                e.1 += 1;
                *per_node.entry(node.id).or_default() += t.elapsed().as_secs_f64();
            }
            out
        })?;
    }
    let wall = t0.elapsed().as_secs_f64() / (runs + 3) as f64;
    let total: f64 = per_op.values().map(|v| v.0).sum::<f64>() / runs as f64;
    let mut v: Vec<_> = per_op.into_iter().collect();
    v.sort_by(|a, b| b.1.0.total_cmp(&a.1.0));
    println!(
        "{path}: {} nodes, {:.3} ms per run in ops, {:.3} ms wall",
        plan.model().nodes.len(),
        total * 1e3,
        wall * 1e3
    );
    for (name, (t, n)) in v.iter().take(20) {
        println!(
            "{name:28} {:8.3} ms {:5} nodes {:5.1}%",
            t / runs as f64 * 1e3,
            n / runs,
            100.0 * t / runs as f64 / total
        );
    }
    if std::env::var("DIP_PROFILE_NODES").is_ok() {
        let mut n: Vec<_> = per_node.into_iter().collect();
        n.sort_by(|a, b| b.1.total_cmp(&a.1));
        for (id, t) in n.iter().take(25) {
            let node = &plan.model().nodes[*id];
            let ins: Vec<String> = node
                .inputs
                .iter()
                .map(|o| {
                    format!(
                        "{:?}",
                        plan.model()
                            .outlet_fact(*o)
                            .map(|f| f.shape.to_tvec())
                            .unwrap_or_default()
                    )
                })
                .collect();
            println!(
                "{:8.3} ms  {}  {}  in {}",
                t / runs as f64 * 1e3,
                node.op().name(),
                node.name,
                ins.join(" ")
            );
        }
    }
    Ok(())
}
