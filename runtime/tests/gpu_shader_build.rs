//! The build script's shader compiler: real kernels compile; malformed WGSL fails with the
//! file name and line (kernel or shared header) and naga's message.
#![allow(clippy::unwrap_used)] // tests: an unexpected Ok should panic

#[path = "../build.rs"]
mod build;

use build::{HEADER_FILE, compile_dir, compile_kernel};

const HEADER: &str = "struct P { a: vec4<f32>, }\nfn twice(x: f32) -> f32 { return 2.0 * x; }\n";

#[test]
fn every_shipped_kernel_compiles_to_spirv() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../shaders");
    let compiled = compile_dir(&dir).expect("shipped shaders compile");
    let stems: Vec<&str> = compiled.iter().map(|c| c.stem.as_str()).collect();
    assert_eq!(stems, ["rewards", "sdf_bake", "sdf_sample"]);
    for c in &compiled {
        assert_eq!(c.words[0], 0x0723_0203, "{} lacks the SPIR-V magic", c.stem);
    }
}

#[test]
fn a_syntax_error_names_the_kernel_file_and_line() {
    let src = "@compute @workgroup_size(1)\nfn main() {\n    let x = ;\n}\n";
    let err = compile_kernel("bad.wgsl", src, HEADER).unwrap_err();
    assert!(err.starts_with("bad.wgsl:3:"), "{err}");
    assert!(err.contains("parse error"), "{err}");
}

#[test]
fn a_type_error_names_the_kernel_file_and_line() {
    let src = "@compute @workgroup_size(1)\nfn main() {\n    let x: f32 = twice(1u);\n}\n";
    let err = compile_kernel("typed.wgsl", src, HEADER).unwrap_err();
    assert!(err.starts_with("typed.wgsl:3:"), "{err}");
}

#[test]
fn an_error_in_the_header_names_the_header_and_its_line() {
    let src = "@compute @workgroup_size(1)\nfn main() {\n}\n";
    let header = "struct P { a: vec4<f32>, }\nfn broken( -> f32 { return 1.0; }\n";
    let err = compile_kernel("ok.wgsl", src, header).unwrap_err();
    assert!(err.starts_with(&format!("{HEADER_FILE}:2:")), "{err}");
    assert!(err.contains("included by ok.wgsl"), "{err}");
}
