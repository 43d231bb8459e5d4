//! The rule of stages (ARCHITECTURE.md): the library's folders are the stages of the data flow,
//! and the code of a stage uses only the stages before it. Tests may reach further (a
//! training trace is checked by replaying it), so test code is left out: files declared under
//! `#[cfg(test)]`, and every item under `#[cfg(test)]`.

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

/// The code of `text` without its test items: an item under `#[cfg(test)]` (a `mod x;`
/// line, or a block to its closing brace) is left out, and comments are dropped.
fn non_test_code(text: &str) -> String {
    let mut out = String::new();
    let mut lines = text.lines();
    while let Some(line) = lines.next() {
        if line.trim() == "#[cfg(test)]" {
            // Skip the item: to its `;`, or to the brace that closes its block.
            let mut depth = 0i64;
            for item in lines.by_ref() {
                let code = item.split("//").next().unwrap_or_default();
                depth += code.matches('{').count() as i64 - code.matches('}').count() as i64;
                if depth <= 0 && (code.contains(';') || code.contains('}')) {
                    break;
                }
            }
            continue;
        }
        out.push_str(line.split("//").next().unwrap_or_default());
        out.push('\n');
    }
    out
}

/// The stages a piece of code names: `crate::STAGE::...` paths, and every top-level name of a
/// `crate::{...}` group (over several lines too).
fn stages_named(code: &str, stages: &[&str]) -> BTreeSet<String> {
    let flat: String = code.chars().filter(|c| !c.is_whitespace()).collect();
    let mut named = BTreeSet::new();
    for (at, _) in flat.match_indices("crate::") {
        let rest = &flat[at + "crate::".len()..];
        let heads: Vec<&str> = match rest.strip_prefix('{') {
            None => vec![rest],
            Some(group) => {
                // The names at depth 1 of the group: after its `{` and after each `,`.
                let (mut depth, mut start, mut heads) = (1, 0, Vec::new());
                for (i, c) in group.char_indices() {
                    match c {
                        '{' => depth += 1,
                        '}' if depth == 1 => {
                            heads.push(&group[start..i]);
                            break;
                        }
                        '}' => depth -= 1,
                        ',' if depth == 1 => {
                            heads.push(&group[start..i]);
                            start = i + 1;
                        }
                        _ => {}
                    }
                }
                heads
            }
        };
        for head in heads {
            let name: String = head
                .chars()
                .take_while(|c| c.is_alphanumeric() || *c == '_')
                .collect();
            if stages.contains(&name.as_str()) {
                named.insert(name);
            }
        }
    }
    named
}

#[test]
fn the_stage_checker_sees_groups_and_skips_test_items() {
    let stages = ["sim", "app"];
    let code =
        "use crate::{\n    sim::world,\n    app::x,\n};\n#[cfg(test)]\nmod tests;\nfn f() {}\n";
    let named = stages_named(&non_test_code(code), &stages);
    assert_eq!(named.into_iter().collect::<Vec<_>>(), ["app", "sim"]);
    let tested =
        "fn f() {}\n#[cfg(test)]\nmod tests {\n    use crate::app::x;\n}\nuse crate::sim::y;\n";
    let named = stages_named(&non_test_code(tested), &stages);
    assert_eq!(
        named.into_iter().collect::<Vec<_>>(),
        ["sim"],
        "code after a test module counts"
    );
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
            assert!(
                !text.contains("super::super::super::"),
                "{}: name other stages with crate:: paths",
                f.display()
            );
            for other in stages_named(&non_test_code(&text), &names) {
                if other != stage && !allowed.contains(&other.as_str()) {
                    let at = f.strip_prefix(&src).unwrap_or(f).display().to_string();
                    broken.push(format!("src/{at}: {stage} uses {other}"));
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
        .map(|e| {
            e.expect("an entry")
                .file_name()
                .to_string_lossy()
                .into_owned()
        })
        .collect();
    top.sort();
    let mut expected: Vec<String> = STAGES.iter().map(|(s, _)| s.to_string()).collect();
    expected.extend(["bin".to_string(), "lib.rs".to_string()]);
    expected.sort();
    assert_eq!(
        top, expected,
        "src/ holds the stage folders, bin/ and lib.rs only"
    );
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
