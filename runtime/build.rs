//! Compiles every `../shaders/*.wgsl` compute kernel to SPIR-V with naga at build time.
//!
//! `shaders/common.wgsl` is the shared header (buffer layouts mirrored by `#[repr(C)]` structs
//! in `src/gpu/layout.rs`); WGSL has no `#include`, so the header's text is joined to every
//! kernel before parsing. It is appended after the kernel rather than prepended: WGSL
//! module-scope declarations may come in any order, and appending keeps naga's line numbers
//! equal to the kernel file's own. Errors name the file (kernel or header) and line, then give
//! naga's full diagnostic, and fail the build. Each kernel becomes `$OUT_DIR/<stem>.spv`, and
//! `$OUT_DIR/shaders.rs` lists them as `include_bytes!` constants for `src/gpu/shaders.rs`.
//!
//! The functions here are also compiled into `tests/gpu_shader_build.rs` (via `#[path]`), which
//! checks that a malformed shader is reported with its file name and line.
#![allow(dead_code)]

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// File name of the shared header inside the shader directory.
pub const HEADER_FILE: &str = "common.wgsl";

/// Converts a byte offset into a 1-based line number in `text`.
fn line_of_offset(text: &str, offset: usize) -> usize {
    text.as_bytes()[..offset.min(text.len())]
        .iter()
        .filter(|&&b| b == b'\n')
        .count()
        + 1
}

/// Maps a location in the joined source (kernel, '\n', header) back to (file, line, column).
fn locate(
    kernel_name: &str,
    kernel_src: &str,
    joined: &str,
    loc: Option<naga::SourceLocation>,
) -> String {
    let Some(loc) = loc else {
        return format!("{kernel_name}: (no source location)");
    };
    let line = line_of_offset(joined, loc.offset as usize);
    let kernel_lines = kernel_src.lines().count();
    if line <= kernel_lines {
        format!("{kernel_name}:{line}:{}", loc.line_position)
    } else {
        // One newline separates the kernel from the header.
        let header_line = line - kernel_lines;
        format!(
            "{HEADER_FILE}:{header_line}:{} (included by {kernel_name})",
            loc.line_position
        )
    }
}

/// Compiles one kernel (with the header appended) to SPIR-V words.
///
/// # Errors
/// A message naming the file and line of the first problem, followed by naga's diagnostic.
pub fn compile_kernel(
    kernel_name: &str,
    kernel_src: &str,
    header_src: &str,
) -> Result<Vec<u32>, String> {
    let mut joined = String::with_capacity(kernel_src.len() + header_src.len() + 1);
    joined.push_str(kernel_src);
    if !kernel_src.ends_with('\n') {
        joined.push('\n');
    }
    // Recount against the exact text used so the line mapping stays right.
    let kernel_part = joined.clone();
    joined.push_str(header_src);
    let shown_path = format!("{kernel_name} + {HEADER_FILE}");

    let module = naga::front::wgsl::parse_str(&joined).map_err(|e| {
        format!(
            "{}: WGSL parse error: {}\n{}",
            locate(kernel_name, &kernel_part, &joined, e.location(&joined)),
            e.message(),
            e.emit_to_string_with_path(&joined, &shown_path)
        )
    })?;
    let mut validator = naga::valid::Validator::new(
        naga::valid::ValidationFlags::all(),
        naga::valid::Capabilities::IMMEDIATES,
    );
    let info = validator.validate(&module).map_err(|e| {
        format!(
            "{}: WGSL validation error: {}\n{}",
            locate(kernel_name, &kernel_part, &joined, e.location(&joined)),
            e.as_inner(),
            e.emit_to_string_with_path(&joined, &shown_path)
        )
    })?;
    let mut options = naga::back::spv::Options {
        lang_version: (1, 3),
        ..Default::default()
    };
    // Out-of-range indices read a clamped element instead of undefined memory.
    options.bounds_check_policies = naga::proc::BoundsCheckPolicies {
        index: naga::proc::BoundsCheckPolicy::Restrict,
        buffer: naga::proc::BoundsCheckPolicy::Restrict,
        image_load: naga::proc::BoundsCheckPolicy::Restrict,
        binding_array: naga::proc::BoundsCheckPolicy::Restrict,
    };
    // Without a binding map, WGSL @group/@binding become the SPIR-V set/binding as written.
    options.fake_missing_bindings = true;
    naga::back::spv::write_vec(&module, &info, &options, None)
        .map_err(|e| format!("{kernel_name}: SPIR-V generation error: {e}"))
}

/// One compiled kernel: file stem and SPIR-V words.
#[derive(Debug)]
pub struct Compiled {
    /// File stem, e.g. `sdf_sample`.
    pub stem: String,
    /// SPIR-V words.
    pub words: Vec<u32>,
}

/// Compiles every `*.wgsl` in `dir` except the header, in file-name order.
///
/// # Errors
/// The first kernel that fails, with its message; or an I/O problem naming the path.
pub fn compile_dir(dir: &Path) -> Result<Vec<Compiled>, String> {
    let header_path = dir.join(HEADER_FILE);
    let header_src = std::fs::read_to_string(&header_path)
        .map_err(|e| format!("{}: cannot read shader header: {e}", header_path.display()))?;
    let mut kernels: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(|e| format!("{}: cannot list shader directory: {e}", dir.display()))?
        .filter_map(|entry| entry.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "wgsl"))
        .filter(|p| p.file_name().is_some_and(|n| n != HEADER_FILE))
        .collect();
    kernels.sort();
    let mut out = Vec::with_capacity(kernels.len());
    for path in kernels {
        let name = path
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        let stem = path
            .file_stem()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        if !stem.chars().all(|c| c.is_ascii_alphanumeric() || c == '_') {
            return Err(format!(
                "{name}: shader file names must be [A-Za-z0-9_].wgsl"
            ));
        }
        let src = std::fs::read_to_string(&path)
            .map_err(|e| format!("{}: cannot read shader: {e}", path.display()))?;
        let words = compile_kernel(&name, &src, &header_src)?;
        out.push(Compiled { stem, words });
    }
    Ok(out)
}

/// Writes the `.spv` files and the generated `shaders.rs` index into `out_dir`.
fn write_outputs(out_dir: &Path, compiled: &[Compiled]) -> Result<(), String> {
    let mut index = String::from("// @generated by runtime/build.rs from shaders/*.wgsl\n");
    let mut all = String::from(
        "/// Every embedded kernel module: (file stem, SPIR-V bytes).\npub const ALL: &[(&str, &[u8])] = &[\n",
    );
    for c in compiled {
        let spv_path = out_dir.join(format!("{}.spv", c.stem));
        let bytes: Vec<u8> = c.words.iter().flat_map(|w| w.to_le_bytes()).collect();
        std::fs::write(&spv_path, bytes)
            .map_err(|e| format!("{}: cannot write SPIR-V: {e}", spv_path.display()))?;
        let konst = c.stem.to_ascii_uppercase();
        let _ = writeln!(
            index,
            "/// SPIR-V of `shaders/{}.wgsl` (with `shaders/{HEADER_FILE}`).\npub const {konst}: &[u8] = include_bytes!(concat!(env!(\"OUT_DIR\"), \"/{}.spv\"));",
            c.stem, c.stem
        );
        let _ = writeln!(all, "    (\"{}\", {konst}),", c.stem);
    }
    all.push_str("];\n");
    index.push_str(&all);
    let index_path = out_dir.join("shaders.rs");
    std::fs::write(&index_path, index)
        .map_err(|e| format!("{}: cannot write shader index: {e}", index_path.display()))
}

fn main() {
    let manifest =
        PathBuf::from(std::env::var("CARGO_MANIFEST_DIR").unwrap_or_else(|_| ".".into()));
    let shader_dir = manifest.join("..").join("shaders");
    let out_dir = PathBuf::from(std::env::var("OUT_DIR").unwrap_or_else(|_| ".".into()));
    println!("cargo::rerun-if-changed={}", shader_dir.display());
    if let Ok(entries) = std::fs::read_dir(&shader_dir) {
        for entry in entries.flatten() {
            println!("cargo::rerun-if-changed={}", entry.path().display());
        }
    }
    let result = compile_dir(&shader_dir).and_then(|compiled| write_outputs(&out_dir, &compiled));
    if let Err(message) = result {
        eprintln!("error: shader compilation failed\n{message}");
        std::process::exit(1);
    }
}
