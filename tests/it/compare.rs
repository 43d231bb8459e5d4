//! Comparing runs: from their traces, and from the run files their reports wrote.

use crate::helpers::{
    altered_trace, assert_one_line_error_of, autotelic, demo_trace, report, TempDir, DEMO_ARGS,
};

const COMPARE: &str = "autotelic-report compare";

/// A scratch directory holding `a.mcap` (the shared demo, seed 1) and `b.mcap` (seed 2).
fn two_seeds(name: &str) -> TempDir {
    let dir = TempDir::new(name);
    dir.write("a.mcap", demo_trace());
    let mut args = DEMO_ARGS;
    args[6] = "2";
    args[8] = "b.mcap";
    let run = autotelic(dir.path(), &args);
    assert_eq!(run.code, 0, "demo failed:\n{}", run.stderr);
    dir
}

fn read(path: &std::path::Path) -> String {
    std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

#[test]
fn runs_compared_from_their_run_files_give_the_comparison_of_their_traces() {
    let dir = two_seeds("compare_run_files");
    let both = report(
        dir.path(),
        &[
            "a.mcap", "b.mcap", "--out", "both", "--rerun", "off", "--quiet",
        ],
    );
    assert_eq!(both.code, 0, "{}", both.stderr);
    for (trace, out) in [("a.mcap", "ra"), ("b.mcap", "rb")] {
        let run = report(
            dir.path(),
            &[trace, "--out", out, "--rerun", "off", "--quiet"],
        );
        assert_eq!(run.code, 0, "{}", run.stderr);
    }
    // A report directory or its run.json, in any mix.
    let later = report(
        dir.path(),
        &["compare", "ra", "rb/run.json", "--out", "later"],
    );
    assert_eq!(later.code, 0, "{}", later.stderr);
    for file in [
        "comparison.json",
        "window.csv",
        "global.csv",
        "classes.csv",
        "final.csv",
    ] {
        assert_eq!(
            read(&dir.join("both").join(file)),
            read(&dir.join("later").join(file)),
            "{file} differs"
        );
    }
    // The run file names its trace by its bytes.
    let run: serde_json::Value = serde_json::from_str(&read(&dir.join("ra/run.json"))).unwrap();
    let bytes = std::fs::read(dir.join("a.mcap")).unwrap();
    assert_eq!(
        run["trace_blake3"],
        blake3::hash(&bytes).to_hex().to_string()
    );
    assert_eq!(run["trace_bytes"], bytes.len() as u64);
    assert_eq!(run["all_verified"], true);
    assert_eq!(run["run"]["agent"], "scripted:bottom-up");
    assert_eq!(run["run"]["seed"], 1);
    assert!(
        later.stdout.contains("3 of 3 episodes verified"),
        "{}",
        later.stdout
    );
}

#[test]
fn a_run_file_of_a_trace_that_did_not_verify_counts_as_loss() {
    let dir = two_seeds("compare_loss");
    dir.write("bad.mcap", &altered_trace());
    let bad = report(
        dir.path(),
        &["bad.mcap", "--out", "rbad", "--rerun", "off", "--quiet"],
    );
    crate::helpers::assert_one_line_error(&bad, 3, "bad.mcap", "diverged");
    let good = report(
        dir.path(),
        &["b.mcap", "--out", "rb", "--rerun", "off", "--quiet"],
    );
    assert_eq!(good.code, 0, "{}", good.stderr);
    let run = report(dir.path(), &["compare", "rbad", "rb", "--out", "cmp"]);
    assert_eq!(
        run.code, 3,
        "stdout:\n{}\nstderr:\n{}",
        run.stdout, run.stderr
    );
    assert!(
        run.stderr
            .contains("not every episode of bad.mcap verified"),
        "{}",
        run.stderr
    );
    assert!(
        dir.join("cmp/comparison.json").is_file(),
        "the rest is still compared"
    );
}

#[test]
fn compare_refuses_a_missing_or_foreign_run_file_and_a_seed_given_twice() {
    let dir = two_seeds("compare_refusals");
    let run = report(
        dir.path(),
        &["a.mcap", "--out", "ra", "--rerun", "off", "--quiet"],
    );
    assert_eq!(run.code, 0, "{}", run.stderr);
    // A directory without run.json (a report of an older build, or not a report).
    std::fs::create_dir(dir.join("empty")).unwrap();
    let run = report(dir.path(), &["compare", "empty", "--out", "cmp"]);
    assert_one_line_error_of(COMPARE, &run, 1, "empty/run.json", "no such file");
    // Its summary.json is not a run file.
    let run = report(dir.path(), &["compare", "ra/summary.json", "--out", "cmp"]);
    assert_one_line_error_of(
        COMPARE,
        &run,
        1,
        "ra/summary.json",
        "not \"autotelic-run-outcomes\"",
    );
    // The same agent and seed twice (a copied report).
    std::fs::create_dir(dir.join("copy")).unwrap();
    std::fs::copy(dir.join("ra/run.json"), dir.join("copy/run.json")).unwrap();
    let run = report(dir.path(), &["compare", "ra", "copy", "--out", "cmp"]);
    assert_one_line_error_of(COMPARE, &run, 2, "copy/run.json", "seed 1");
    assert!(!dir.join("cmp").exists(), "nothing written");
}

#[test]
fn two_traces_of_one_agent_and_seed_are_verified_but_not_compared() {
    let dir = TempDir::new("compare_same_seed_traces");
    dir.write("a.mcap", demo_trace());
    dir.write("copy.mcap", demo_trace());
    let run = report(
        dir.path(),
        &[
            "a.mcap",
            "copy.mcap",
            "--out",
            "cmp",
            "--rerun",
            "off",
            "--quiet",
        ],
    );
    assert_eq!(
        run.code, 2,
        "stdout:\n{}\nstderr:\n{}",
        run.stdout, run.stderr
    );
    assert!(
        run.stderr.contains("copy.mcap") && run.stderr.contains("seed 1"),
        "{}",
        run.stderr
    );
    assert!(
        dir.join("reports/copy/run.json").is_file(),
        "each trace's report stands"
    );
    assert!(!dir.join("cmp").exists(), "no comparison");
}
