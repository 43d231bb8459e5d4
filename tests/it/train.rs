//! `autotelic train` end to end: a tiny run writes a trace that verifies, its files, and
//! clear errors for bad configuration files.

use crate::helpers::{assert_one_line_error_of, autotelic, report, TempDir};

#[test]
fn tiny_training_run_writes_a_trace_that_verifies() {
    let dir = TempDir::new("train_tiny");
    let run = autotelic(
        dir.path(),
        &[
            "train",
            "--arch",
            "flat",
            "--n-blocks",
            "3",
            "--epochs",
            "1",
            "--cycles",
            "2",
            "--updates",
            "2",
            "--eval-goals",
            "1",
            "--out",
            "run",
            "--quiet",
        ],
    );
    assert_eq!(run.code, 0, "{}", run.stderr);
    for f in ["run/trace.mcap", "run/config.toml", "run/metrics.csv"] {
        assert!(dir.path().join(f).is_file(), "{f} missing");
    }
    let verified = report(dir.path(), &["run/trace.mcap", "--quiet"]);
    assert_eq!(verified.code, 0, "{}", verified.stdout);
    // Named after the run directory, not "trace".
    assert!(dir.path().join("reports/run/summary.json").is_file());
    let csv = std::fs::read_to_string(dir.path().join("run/metrics.csv")).unwrap();
    assert!(
        csv.starts_with("epoch,global_success_rate,C1,C2,C3,S2,S3,P3,"),
        "{csv}"
    );
}

#[test]
fn missing_config_file_exits_1_naming_it() {
    let dir = TempDir::new("train_missing_config");
    let run = autotelic(
        dir.path(),
        &["train", "--config", "nope.toml", "--out", "run"],
    );
    assert_one_line_error_of("autotelic", &run, 1, "nope.toml", "");
}

#[test]
fn misspelt_config_field_exits_1_naming_file_and_field() {
    let dir = TempDir::new("train_bad_field");
    dir.write("bad.toml", b"arch = \"rn\"\nbatch_sise = 3\n");
    let run = autotelic(
        dir.path(),
        &["train", "--config", "bad.toml", "--out", "run"],
    );
    assert_one_line_error_of("autotelic", &run, 1, "bad.toml", "batch_sise");
}

#[test]
fn unknown_architecture_on_the_command_line_is_a_usage_error() {
    let dir = TempDir::new("train_bad_arch");
    let run = autotelic(dir.path(), &["train", "--arch", "resnet", "--out", "run"]);
    assert_eq!(run.code, 2, "{}", run.stderr);
    assert!(run.stderr.contains("arch"), "{}", run.stderr);
}
