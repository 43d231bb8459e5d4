//! `autotelic train` end to end: a tiny run writes a trace that verifies, its files, and
//! clear errors for bad configuration files.

use crate::helpers::{
    assert_killed_runs_trace_verifies, assert_one_line_error_of, autotelic, report, summary_json,
    tiny_train, TempDir,
};

#[test]
fn tiny_training_run_writes_a_trace_that_verifies() {
    let dir = TempDir::new("train_tiny");
    let run = autotelic(dir.path(), &tiny_train("flat", "1", "1", "run"));
    assert_eq!(run.code, 0, "{}", run.stderr);
    for f in [
        "run/trace.mcap",
        "run/config.toml",
        "run/metrics.csv",
        "run/timing.csv",
    ] {
        assert!(dir.path().join(f).is_file(), "{f} missing");
    }
    let verified = report(dir.path(), &["run/trace.mcap", "--quiet"]);
    assert_eq!(verified.code, 0, "{}", verified.stdout);
    // Named after the run directory, not "trace", and titled by it, its agent and seed.
    assert!(dir.path().join("reports/run/summary.json").is_file());
    let md = std::fs::read_to_string(dir.path().join("reports/run/report.md")).unwrap();
    assert!(
        md.starts_with("# Report: run: S-Flat, seed 0\n\nTrace: `trace.mcap`"),
        "{md}"
    );
    let html = std::fs::read_to_string(dir.path().join("reports/run/index.html")).unwrap();
    assert!(html.contains("<title>run: S-Flat, seed 0</title>"));
    assert!(md.contains("- trained on: 1 process x 1 worker\n"), "{md}");
    let csv = std::fs::read_to_string(dir.path().join("run/metrics.csv")).unwrap();
    assert!(
        csv.starts_with("epoch,global_success_rate,C1,C2,C3,S2,S3,P3,"),
        "{csv}"
    );
    for signal in [
        "entropy",
        "q_max",
        "grad_norm/critic",
        "off_table_share",
        "env_steps",
    ] {
        assert!(
            csv.lines().next().unwrap().contains(signal),
            "{signal}: {csv}"
        );
    }
    let timing = std::fs::read_to_string(dir.path().join("run/timing.csv")).unwrap();
    assert_eq!(
        timing.lines().count(),
        2,
        "a header and one epoch: {timing}"
    );
    // The health checks, every rule printed (one epoch: too short to be called stuck), and
    // the signals as small multiples on their own page.
    assert!(md.contains("## Health"), "{md}");
    assert!(
        md.contains("| stuck-at-random | not checked: fewer than 10 epochs evaluated |"),
        "{md}"
    );
    assert!(md.contains("Random policy on this run's world, 20 episodes per class"));
    assert!(verified.stdout.contains("health     0 of 7 rules fired"));
    let page = std::fs::read_to_string(dir.path().join("reports/run/signals.html")).unwrap();
    assert!(
        page.contains("<figure id=\"signals\"><svg"),
        "the signals are inline"
    );
    assert!(page.contains("critic gradient norm") && page.contains("env steps per second"));
    assert!(html.contains("href=\"signals.html\""));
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

/// The arguments of a tiny run of `epochs` epochs into `out` (RN, 3 blocks, 2 workers).
fn tiny_run<'a>(epochs: &'a str, out: &'a str) -> Vec<&'a str> {
    tiny_run_of("rn", epochs, out)
}

/// [`tiny_run`] of the architecture `arch`.
fn tiny_run_of<'a>(arch: &'a str, epochs: &'a str, out: &'a str) -> Vec<&'a str> {
    tiny_train(arch, epochs, "2", out)
}

#[test]
fn a_resumed_run_writes_the_bytes_of_a_run_never_stopped() {
    let dir = TempDir::new("train_resume");
    let whole = autotelic(dir.path(), &tiny_run("2", "whole"));
    assert_eq!(whole.code, 0, "{}", whole.stderr);
    let first = autotelic(dir.path(), &tiny_run("1", "split"));
    assert_eq!(first.code, 0, "{}", first.stderr);
    assert!(dir.join("split/checkpoint.safetensors").is_file());
    let rest = autotelic(
        dir.path(),
        &["train", "--resume", "split", "--epochs", "2", "--quiet"],
    );
    assert_eq!(rest.code, 0, "{}", rest.stderr);
    // The headers differ only in the command line and the epochs asked for; every episode,
    // step and metrics record is the same.
    let a = autotelic::trace::read_trace_file(dir.join("whole/trace.mcap")).unwrap();
    let b = autotelic::trace::read_trace_file(dir.join("split/trace.mcap")).unwrap();
    assert!(a.loss.is_none() && b.loss.is_none());
    assert_eq!(a.episodes.len(), b.episodes.len());
    assert!(a.episodes == b.episodes, "resumed episodes differ");
    assert!(a.metrics == b.metrics, "resumed metrics differ");
    assert_eq!(a.header.seeds, b.header.seeds);
    let (ca, cb) = (
        std::fs::read(dir.join("whole/checkpoint.safetensors")).unwrap(),
        std::fs::read(dir.join("split/checkpoint.safetensors")).unwrap(),
    );
    assert!(ca == cb, "final checkpoints differ");
    assert_eq!(
        std::fs::read_to_string(dir.join("whole/metrics.csv")).unwrap(),
        std::fs::read_to_string(dir.join("split/metrics.csv")).unwrap()
    );
}

#[test]
fn a_resumed_in_run_with_the_shared_wiring_continues_bit_for_bit() {
    // The default configuration's IN is the shared wiring: the checkpoint holds the actor
    // without an edge stage and the target critic whose edge stage is the online one.
    let dir = TempDir::new("train_resume_in");
    let whole = autotelic(dir.path(), &tiny_run_of("in", "2", "whole"));
    assert_eq!(whole.code, 0, "{}", whole.stderr);
    let config = std::fs::read_to_string(dir.join("whole/config.toml")).unwrap();
    assert!(config.contains("in_wiring = \"shared\""), "{config}");
    let first = autotelic(dir.path(), &tiny_run_of("in", "1", "split"));
    assert_eq!(first.code, 0, "{}", first.stderr);
    let rest = autotelic(
        dir.path(),
        &["train", "--resume", "split", "--epochs", "2", "--quiet"],
    );
    assert_eq!(rest.code, 0, "{}", rest.stderr);
    let (ca, cb) = (
        std::fs::read(dir.join("whole/checkpoint.safetensors")).unwrap(),
        std::fs::read(dir.join("split/checkpoint.safetensors")).unwrap(),
    );
    assert!(ca == cb, "final checkpoints differ");
}

#[test]
fn a_killed_run_leaves_a_trace_that_verifies_and_a_checkpoint_that_resumes() {
    let dir = TempDir::new("train_killed");
    // Two quick epochs, then a slow third one in which the run is killed.
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_autotelic"))
        .current_dir(dir.path())
        .args(tiny_run("40", "run"))
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    // Wait for the second epoch's line, then kill without warning.
    use std::io::BufRead;
    let stdout = child.stdout.take().unwrap();
    let mut lines = std::io::BufReader::new(stdout).lines();
    let mut epochs = 0;
    while epochs < 2 {
        let line = lines.next().expect("the run prints every epoch").unwrap();
        epochs += line.starts_with("epoch ") as usize;
    }
    child.kill().unwrap();
    child.wait().unwrap();
    assert_killed_runs_trace_verifies(dir.path(), "run/trace.mcap");
    let resumed = autotelic(
        dir.path(),
        &["train", "--resume", "run", "--epochs", "3", "--quiet"],
    );
    assert_eq!(resumed.code, 0, "{}", resumed.stderr);
    let after = report(dir.path(), &["run/trace.mcap", "--quiet"]);
    assert_eq!(after.code, 0, "{}", after.stdout);
}

#[test]
fn resume_without_a_checkpoint_exits_1_naming_it() {
    let dir = TempDir::new("train_resume_missing");
    std::fs::create_dir_all(dir.join("run")).unwrap();
    let run = autotelic(dir.path(), &["train", "--resume", "run"]);
    assert_one_line_error_of("autotelic", &run, 1, "checkpoint.safetensors", "");
}

/// The floor of a continuous learning curve: `bench random-policy --goal-kind continuous`
/// runs the continuous classes (one block included), the same output for the same seed.
#[test]
fn random_policy_bench_measures_continuous_classes_deterministically() {
    let dir = TempDir::new("random_policy_continuous");
    let args = [
        "bench",
        "random-policy",
        "--goal-kind",
        "continuous",
        "--n-blocks",
        "2",
        "--goals",
        "2",
        "--seed",
        "3",
    ];
    let first = autotelic(dir.path(), &args);
    assert_eq!(first.code, 0, "{}", first.stderr);
    assert!(first.stdout.contains("blocks placed"), "{}", first.stdout);
    // Each class line: the class name (it may hold a space), its success rate, its reward.
    let classes: Vec<String> = first
        .stdout
        .lines()
        .filter(|l| !l.starts_with('#') && !l.starts_with("random_policy"))
        .map(|l| {
            let words: Vec<&str> = l.split_whitespace().collect();
            words[..words.len().saturating_sub(2)].join(" ")
        })
        .collect();
    assert_eq!(classes, ["no stack", "S~2"], "{}", first.stdout);
    let last = first.stdout.lines().last().unwrap_or_default();
    assert!(last.starts_with("random_policy_global_sr "), "{last}");
    assert_eq!(autotelic(dir.path(), &args).stdout, first.stdout);
    let one = autotelic(
        dir.path(),
        &[
            "bench",
            "random-policy",
            "--goal-kind",
            "continuous",
            "--n-blocks",
            "1",
            "--goals",
            "1",
        ],
    );
    assert_eq!(one.code, 0, "{}", one.stderr);
    assert!(one.stdout.contains("no stack"), "{}", one.stdout);
}

/// `bench train` times the same configuration with each worker count and prints the ratio.
#[test]
fn train_bench_times_each_worker_count_of_one_config() {
    let dir = TempDir::new("train_bench");
    dir.write(
        "tiny.toml",
        b"arch = \"flat\"\nn_blocks = 2\nupdates_per_cycle = 2\nbatch_size = 16\n",
    );
    let run = autotelic(
        dir.path(),
        &[
            "bench",
            "train",
            "--config",
            "tiny.toml",
            "--workers",
            "1,2",
            "--cycles",
            "3",
        ],
    );
    assert_eq!(run.code, 0, "{}", run.stderr);
    for name in [
        "train_episodes_per_sec_w1 ",
        "train_batches_per_sec_w1 ",
        "train_episodes_per_sec_w2 ",
        "train_batches_per_sec_w2 ",
        "# 2 workers against 1: episodes/s x",
    ] {
        assert!(run.stdout.contains(name), "{name} missing: {}", run.stdout);
    }
    let too_few = autotelic(
        dir.path(),
        &["bench", "train", "--config", "tiny.toml", "--cycles", "1"],
    );
    assert_eq!(too_few.code, 2, "{}", too_few.stderr);
    assert!(too_few.stderr.contains("--cycles 1"), "{}", too_few.stderr);
}

/// `autotelic demo --policy random` writes the random policy's episodes as a trace: the same
/// goals, resets and actions as `bench random-policy` (so the same success per class), which
/// the report replays bit for bit and names "random".
#[test]
fn a_random_policy_demo_is_the_random_policy_bench_as_a_trace() {
    let dir = TempDir::new("random_demo");
    let demo = autotelic(
        dir.path(),
        &[
            "demo",
            "--policy",
            "random",
            "--n-blocks",
            "3",
            "--episodes",
            "3",
            "--seed",
            "1",
            "--out",
            "random.mcap",
            "--quiet",
        ],
    );
    assert_eq!(demo.code, 0, "{}", demo.stderr);
    let bench = autotelic(
        dir.path(),
        &[
            "bench",
            "random-policy",
            "--n-blocks",
            "3",
            "--goals",
            "3",
            "--seed",
            "1",
        ],
    );
    assert_eq!(bench.code, 0, "{}", bench.stderr);
    let rates = |text: &str, skip: &dyn Fn(&str) -> bool, column: usize| -> Vec<(String, f64)> {
        text.lines()
            .filter(|l| !skip(l))
            .filter_map(|l| {
                let w: Vec<&str> = l.split_whitespace().collect();
                Some((w.first()?.to_string(), w.get(column)?.parse().ok()?))
            })
            .collect()
    };
    let from_demo = rates(
        &demo.stdout,
        &|l| l.starts_with("class") || l.starts_with("wrote"),
        2,
    );
    let from_bench = rates(
        &bench.stdout,
        &|l| l.starts_with('#') || l.starts_with("random_policy"),
        1,
    );
    assert_eq!(from_demo.len(), 6, "{}", demo.stdout);
    assert_eq!(from_demo, from_bench, "{}\n{}", demo.stdout, bench.stdout);
    let r = report(dir.path(), &["random.mcap", "--out", "r", "--rerun", "off"]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    assert!(r.stdout.contains("all verified"), "{}", r.stdout);
    let summary = summary_json(&dir.join("r"));
    assert_eq!(summary["title"], "random: random, seed 1", "{summary}");
    // The header names the stream that drew the actions, not the builder's unused one.
    let seed_names: Vec<&str> = summary["seeds"]
        .as_array()
        .expect("seeds")
        .iter()
        .filter_map(|s| s[0].as_str())
        .collect();
    assert!(seed_names.contains(&"actions"), "{summary}");
    assert!(!seed_names.contains(&"plan"), "{summary}");
}

/// Regression: the examples of `autotelic train --help` were one run-on paragraph, joined by
/// the doc comment's line wrapping; each is now a line of its own that can be copied.
#[test]
fn train_help_gives_each_example_on_its_own_line() {
    let dir = TempDir::new("train_help");
    let help = autotelic(dir.path(), &["train", "--help"]);
    assert_eq!(help.code, 0, "{}", help.stderr);
    for example in [
        "autotelic train --config configs/s-rn.toml --seed 0 --out runs/s-rn-0",
        "autotelic train --resume runs/s-rn-0 --epochs 200",
    ] {
        assert!(
            help.stdout.lines().any(|l| l.trim() == example),
            "{example:?} is not a line of:\n{}",
            help.stdout
        );
    }
}
