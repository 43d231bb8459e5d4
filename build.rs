//! Build script: compiles the trace format in `schemas/*.proto` with protox (a protobuf compiler
//! written in Rust, so no `protoc` binary is needed), generates the Rust types with prost-build,
//! and writes the binary FileDescriptorSet that trace files embed as their MCAP schema data
//! (`$OUT_DIR/autotelic_trace_descriptor.bin`, included by `src/trace/schema.rs`).

use std::{env, error::Error, fs, path::PathBuf};

use protox::prost::Message as _;

/// Directory of the `.proto` files, relative to the package root (the build script's working
/// directory). Relative on purpose: file names inside the descriptor stay machine-independent.
const SCHEMA_DIR: &str = "schemas";

fn main() -> Result<(), Box<dyn Error>> {
    println!("cargo:rerun-if-changed={SCHEMA_DIR}");

    let mut protos: Vec<PathBuf> = fs::read_dir(SCHEMA_DIR)?
        .map(|entry| entry.map(|e| e.path()))
        .collect::<Result<_, _>>()?;
    protos.retain(|p| p.extension().is_some_and(|ext| ext == "proto"));
    // A fixed order keeps the descriptor bytes, and so every trace file, deterministic.
    protos.sort();
    if protos.is_empty() {
        return Err(format!("no .proto files in {SCHEMA_DIR}/").into());
    }

    let mut compiler = protox::Compiler::new([SCHEMA_DIR])?;
    compiler.include_imports(true).include_source_info(true);
    compiler.open_files(&protos)?;
    // With source info: prost-build turns the .proto comments into rustdoc.
    let documented = compiler.file_descriptor_set();

    // Without source info (comments and source spans): all a reader needs to decode, and it is
    // stored in every trace file, so keep it compact.
    let mut compact = documented.clone();
    for file in &mut compact.file {
        file.source_code_info = None;
    }
    let out_dir = PathBuf::from(env::var_os("OUT_DIR").ok_or("OUT_DIR is not set")?);
    fs::write(
        out_dir.join("autotelic_trace_descriptor.bin"),
        compact.encode_to_vec(),
    )?;

    prost_build::Config::new().compile_fds(documented)?;
    export_locked_versions();
    Ok(())
}

/// Exports `AUTOTELIC_LOCKED_VERSIONS` ("name=version,...") for the crates whose versions decide
/// a trace's bits, read from Cargo.lock, so every run header can record them.
fn export_locked_versions() {
    const CRATES: [&str; 6] = ["rapier3d", "parry3d", "glamx", "mcap", "prost", "blake3"];
    println!("cargo:rerun-if-changed=Cargo.lock");
    let lock = fs::read_to_string("Cargo.lock").unwrap_or_default();
    // Every locked version of each crate, and this package's own dependency entries (where a
    // crate is locked in several versions, Cargo.lock writes "name version" there).
    let mut versions: Vec<(String, String)> = Vec::new();
    let mut own_deps: Vec<String> = Vec::new();
    let mut name: Option<&str> = None;
    let mut in_own = false;
    for line in lock.lines() {
        if line.starts_with("[[package]]") {
            in_own = false;
        } else if let Some(n) = line.strip_prefix("name = ") {
            let n = n.trim_matches('"');
            in_own = n == env!("CARGO_PKG_NAME");
            name = Some(n);
        } else if let (Some(v), Some(n)) = (line.strip_prefix("version = "), name) {
            if CRATES.contains(&n) {
                versions.push((n.to_string(), v.trim_matches('"').to_string()));
            }
            name = None;
        } else if in_own && line.starts_with(" \"") {
            own_deps.push(
                line.trim()
                    .trim_matches(|c| c == '"' || c == ',')
                    .to_string(),
            );
        }
    }
    let mut found: Vec<String> = Vec::new();
    for krate in CRATES {
        let all: Vec<&String> = versions
            .iter()
            .filter(|(n, _)| n == krate)
            .map(|(_, v)| v)
            .collect();
        // Several versions in the tree (another dependency's copy): the one this crate uses.
        let chosen = match all.as_slice() {
            [] => continue,
            [one] => (*one).clone(),
            many => many
                .iter()
                .find(|v| own_deps.contains(&format!("{krate} {v}")))
                .map(|v| (*v).clone())
                .unwrap_or_else(|| {
                    many.iter()
                        .map(|v| v.as_str())
                        .collect::<Vec<_>>()
                        .join("|")
                }),
        };
        found.push(format!("{krate}={chosen}"));
    }
    found.sort();
    println!(
        "cargo:rustc-env=AUTOTELIC_LOCKED_VERSIONS={}",
        found.join(",")
    );
}
