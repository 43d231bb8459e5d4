//! Verifying good traces: exit 0, the report files, and their independence from `--jobs`.

use crate::helpers::{altered_trace, demo_trace, report, summary_json, TempDir, DEMO_ARGS};

#[test]
fn fresh_demo_trace_verifies_with_exit_0() {
    let dir = TempDir::new("fresh_demo");
    dir.write("t.mcap", demo_trace());
    let run = report(dir.path(), &["t.mcap", "--out", "r"]);
    assert_eq!(
        run.code, 0,
        "stdout:\n{}\nstderr:\n{}",
        run.stdout, run.stderr
    );
    assert!(
        run.stdout.contains("result     all verified"),
        "{}",
        run.stdout
    );
    assert!(
        run.stdout
            .contains("verified   3 of 3 episodes bit-exact, 600 of 600 steps"),
        "{}",
        run.stdout
    );
    assert!(run.stdout.contains("mismatches 0"), "{}", run.stdout);
    assert!(run.stderr.is_empty(), "nothing on stderr: {}", run.stderr);
}

#[test]
fn summary_json_fields_are_right() {
    let dir = TempDir::new("summary_fields");
    dir.write("t.mcap", demo_trace());
    let run = report(dir.path(), &["t.mcap", "--out", "r", "--quiet"]);
    assert_eq!(run.code, 0, "{}", run.stderr);
    let s = summary_json(&dir.join("r"));
    assert_eq!(s["trace"], "t.mcap");
    assert_eq!(s["format_version"], 1);
    assert_eq!(s["program"], "autotelic");
    assert_eq!(s["run_seed"], 1);
    assert_eq!(s["n_blocks"], 5);
    assert_eq!(
        s["created_by_command"],
        format!("autotelic {}", DEMO_ARGS.join(" "))
    );
    assert_eq!(s["file_bytes"], demo_trace().len() as u64);
    assert_eq!(s["episodes"], 3);
    assert_eq!(s["complete_episodes"], 3);
    assert_eq!(s["verified_episodes"], 3);
    assert_eq!(s["steps"], 600);
    assert_eq!(s["verified_steps"], 600);
    assert_eq!(s["all_verified"], true);
    assert_eq!(s["chunks"], 3);
    assert_eq!(s["chunk_crcs_checked"], 3);
    assert_eq!(s["data_section_crc_checked"], true);
    assert_eq!(s["summary_crc_checked"], true);
    assert!(s["data_loss"].is_null());
    assert_eq!(s["divergences"].as_array().unwrap().len(), 0);
    assert_eq!(s["incomplete_episodes"].as_array().unwrap().len(), 0);
    let classes = s["classes"].as_array().unwrap();
    assert_eq!(classes.len(), 1, "{classes:?}");
    assert_eq!(classes[0]["class"], "S2");
    assert_eq!(classes[0]["phase"], "demo");
    assert_eq!(classes[0]["episodes"], 3);
    assert_eq!(classes[0]["disagreements"], 0);

    let csv = std::fs::read_to_string(dir.join("r/episodes.csv")).unwrap();
    let mut lines = csv.lines();
    assert!(lines.next().unwrap().starts_with("episode_id,phase,"));
    let rows: Vec<&str> = lines.collect();
    assert_eq!(rows.len(), 3);
    for (id, row) in rows.iter().enumerate() {
        assert!(
            row.starts_with(&format!(
                "{id},demo,semantic,S2,scripted:bottom-up,0,200,200,true,true,"
            )),
            "{row}"
        );
        assert!(row.ends_with(",\"\""), "no divergence: {row}");
    }
}

/// Runs the report with `--jobs 1` and `--jobs 2` on `bytes` and asserts identical files.
fn assert_jobs_independent(name: &str, bytes: &[u8], code: i32) {
    let dir = TempDir::new(name);
    dir.write("t.mcap", bytes);
    let one = report(
        dir.path(),
        &["t.mcap", "--jobs", "1", "--out", "j1", "--quiet"],
    );
    let two = report(
        dir.path(),
        &["t.mcap", "--jobs", "2", "--out", "j2", "--quiet"],
    );
    assert_eq!(
        (one.code, two.code),
        (code, code),
        "{}{}",
        one.stderr,
        two.stderr
    );
    for file in ["summary.json", "episodes.csv"] {
        let a = std::fs::read(dir.join("j1").join(file)).unwrap();
        let b = std::fs::read(dir.join("j2").join(file)).unwrap();
        assert!(a == b, "{file} differs between --jobs 1 and --jobs 2");
    }
    // The printed summary too, but for the line that names the output directory.
    let strip = |s: &str| -> String {
        s.lines()
            .filter(|l| !l.starts_with("wrote "))
            .collect::<Vec<_>>()
            .join("\n")
    };
    assert_eq!(strip(&one.stdout), strip(&two.stdout));
}

#[test]
fn jobs_1_and_jobs_2_give_byte_identical_reports() {
    assert_jobs_independent("jobs_good", demo_trace(), 0);
}

#[test]
fn jobs_1_and_jobs_2_give_byte_identical_reports_with_a_divergence() {
    assert_jobs_independent("jobs_diverged", &altered_trace(), 3);
}

#[test]
fn jobs_1_and_jobs_2_give_byte_identical_reports_with_failures() {
    let fixture =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/s4-top-first.mcap");
    let bytes = std::fs::read(fixture).expect("the top-first fixture");
    assert_jobs_independent("jobs_failures", &bytes, 0);
}

#[test]
fn out_dir_is_honoured() {
    let dir = TempDir::new("out_dir");
    dir.write("t.mcap", demo_trace());
    let run = report(
        dir.path(),
        &["t.mcap", "--out", "deep/er/report dir", "--quiet"],
    );
    assert_eq!(run.code, 0, "{}", run.stderr);
    let out = dir.join("deep/er/report dir");
    assert!(out.join("summary.json").is_file());
    assert!(out.join("episodes.csv").is_file());
    assert!(
        run.stdout.contains("wrote deep/er/report dir/summary.json"),
        "{}",
        run.stdout
    );
    assert!(
        !dir.join("reports").exists(),
        "the default directory is not used"
    );
}

#[test]
fn default_out_dir_is_reports_slash_trace_stem() {
    let dir = TempDir::new("default_out");
    dir.write("my-run.mcap", demo_trace());
    let run = report(dir.path(), &["my-run.mcap", "--quiet"]);
    assert_eq!(run.code, 0, "{}", run.stderr);
    assert!(dir.join("reports/my-run/summary.json").is_file());
    assert!(dir.join("reports/my-run/episodes.csv").is_file());
}

/// `bench replay` times verified replay against stepping the same actions, on a trace or on
/// random-action episodes; a trace that does not replay is no benchmark (exit 1).
#[test]
fn replay_bench_gives_both_speeds_and_refuses_a_trace_that_diverges() {
    let dir = TempDir::new("replay_bench");
    dir.write("t.mcap", demo_trace());
    dir.write("altered.mcap", &altered_trace());
    for args in [
        &["bench", "replay", "t.mcap", "--repeat", "1"][..],
        &["bench", "replay", "--random-episodes", "2", "--repeat", "1"][..],
    ] {
        let run = crate::helpers::autotelic(dir.path(), args);
        assert_eq!(run.code, 0, "{args:?}: {}", run.stderr);
        for name in [
            "stepping_steps_per_sec ",
            "replay_over_stepping ",
            "replay_steps_per_sec ",
        ] {
            assert!(run.stdout.contains(name), "{name} missing: {}", run.stdout);
        }
    }
    let diverged = crate::helpers::autotelic(dir.path(), &["bench", "replay", "altered.mcap"]);
    assert_eq!(diverged.code, 1, "{}", diverged.stderr);
    assert!(
        diverged.stderr.contains("does not replay"),
        "{}",
        diverged.stderr
    );
}

/// A training trace whose cycles continue their first episode: the stream replays each
/// continued episode after the one it continues (from that one's verified end), on any number
/// of threads and with any read-ahead, and gives what one-by-one replay in order gives.
#[test]
fn continued_episodes_replay_after_the_episode_they_continue_in_the_stream() {
    use autotelic::analysis::eval::evaluate_episode;
    use autotelic::analysis::replay::{world_config, VerifiedEnds};
    use autotelic::analysis::stream::replay_stream;
    use autotelic::trace::rollout::CONTINUED;

    let dir = TempDir::new("continued_stream");
    dir.write("every.toml", b"trace_train_every = 1\n");
    let mut args = crate::helpers::tiny_train("flat", "2", "1", "run");
    args.extend(["--config", "every.toml"]);
    let trained = crate::helpers::autotelic(dir.path(), &args);
    assert_eq!(trained.code, 0, "{}", trained.stderr);
    let trace = autotelic::trace::read_trace_file(dir.join("run/trace.mcap")).unwrap();
    let config = world_config(&trace.header).unwrap();
    let continued = trace
        .episodes
        .iter()
        .filter(|e| e.start.reset_kind == CONTINUED)
        .count();
    assert!(continued > 0, "some cycle continued");
    let mut ends = VerifiedEnds::default();
    let in_order: Vec<_> = trace
        .episodes
        .iter()
        .map(|ep| {
            let outcome = evaluate_episode(&config, ep, ends.of_predecessor(ep));
            ends.record(&outcome.verdict);
            outcome
        })
        .collect();
    assert!(in_order.iter().all(|o| o.verdict.verified()));
    for (threads, held) in [(1, 1), (2, 1), (2, 2), (2, 64)] {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        let mut stream = trace.episodes.iter().cloned().map(Ok::<_, ()>);
        let outcomes =
            replay_stream(&config, &mut stream, &pool, held, &|| {}, &mut |_, _| {}).unwrap();
        assert_eq!(outcomes, in_order, "{threads} threads, {held} held");
    }
}
