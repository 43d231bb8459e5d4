//! The rule of stages (ARCHITECTURE.md): the library's folders are the stages of the data flow,
//! and the code of a stage uses only the stages before it. Tests may reach further (a
//! training trace is checked by replaying it), so test code is left out: files declared under
//! `#[cfg(test)]`, and everything from a file's first `#[cfg(test)]` line on.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

/// The stages in data-flow order, and the stages each may use.
const STAGES: [(&str, &[&str]); 6] = [
    ("sim", &[]),
    ("trace", &["sim"]),
    ("learn", &["sim", "trace"]),
    ("analysis", &["sim", "trace"]),
    ("output", &["sim", "trace", "analysis"]),
    ("app", &["sim", "trace", "learn", "analysis", "output"]),
];

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    let mut entries: Vec<PathBuf> = std::fs::read_dir(dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .map(|e| e.expect("a directory entry").path())
        .collect();
    entries.sort();
    for p in entries {
        if p.is_dir() {
            rust_files(&p, out);
        } else if p.extension().is_some_and(|e| e == "rs") {
            out.push(p);
        }
    }
}

/// The files that `#[cfg(test)] mod NAME;` declares anywhere below `dir`.
fn test_only_files(files: &[PathBuf]) -> BTreeSet<PathBuf> {
    let mut out = BTreeSet::new();
    for f in files {
        let text = std::fs::read_to_string(f).expect("a source file");
        let dir = f.parent().expect("a folder");
        let lines: Vec<&str> = text.lines().map(str::trim).collect();
        for w in lines.windows(2) {
            let name = w[1].strip_prefix("mod ").and_then(|r| r.strip_suffix(';'));
            if let (true, Some(name)) = (w[0] == "#[cfg(test)]", name) {
                out.insert(dir.join(format!("{name}.rs")));
                out.insert(dir.join(name).join("mod.rs"));
            }
        }
    }
    out
}

#[test]
fn every_stage_uses_only_the_stages_before_it() {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let names: Vec<&str> = STAGES.iter().map(|(s, _)| *s).collect();
    let mut broken = Vec::new();
    for (stage, allowed) in STAGES {
        let mut files = Vec::new();
        rust_files(&src.join(stage), &mut files);
        assert!(!files.is_empty(), "src/{stage} has no source files");
        let tests = test_only_files(&files);
        for f in files.iter().filter(|f| !tests.contains(*f)) {
            let text = std::fs::read_to_string(f).expect("a source file");
            let code = text.split("#[cfg(test)]").next().unwrap_or_default();
            for (n, line) in code.lines().enumerate() {
                let line = line.split("//").next().unwrap_or_default();
                for other in &names {
                    let used = line.contains(&format!("crate::{other}::"))
                        || line.contains(&format!("crate::{other}}}"))
                        || line.contains(&format!("crate::{{{other}"));
                    if used && *other != stage && !allowed.contains(other) {
                        let at = f.strip_prefix(&src).unwrap_or(f).display().to_string();
                        broken.push(format!("src/{at}:{}: {stage} uses {other}", n + 1));
                    }
                }
            }
        }
    }
    assert!(
        broken.is_empty(),
        "a stage uses a later one (see ARCHITECTURE.md):\n{}",
        broken.join("\n")
    );
}

#[test]
fn the_source_tree_is_the_stages_and_one_module_style() {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let mut top: Vec<String> = std::fs::read_dir(&src)
        .expect("src")
        .map(|e| e.expect("an entry").file_name().to_string_lossy().into_owned())
        .collect();
    top.sort();
    let mut expected: Vec<String> = STAGES.iter().map(|(s, _)| s.to_string()).collect();
    expected.extend(["bin".to_string(), "lib.rs".to_string()]);
    expected.sort();
    assert_eq!(top, expected, "src/ holds the stage folders, bin/ and lib.rs only");
    // One module style: a folder module is FOLDER/mod.rs, never FOLDER.rs beside FOLDER/.
    let mut files = Vec::new();
    rust_files(&src, &mut files);
    for f in &files {
        let beside = f.with_extension("");
        assert!(
            !beside.is_dir(),
            "{} sits beside the folder {}: use {}/mod.rs",
            f.display(),
            beside.display(),
            beside.display()
        );
    }
}
