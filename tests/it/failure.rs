//! Failure kinds: the replayed trajectory, the committed fixtures' classification, and the
//! greedy top-first failure of a fresh demo run.

use std::collections::BTreeMap;
use std::path::Path;

use autotelic::analysis::eval::{evaluate_episode, FailureKind};
use autotelic::analysis::replay::{replay_episode, replay_episode_with, world_config};
use autotelic::trace::read_trace_file;

use crate::helpers::{autotelic, fixture, report, summary_json, TempDir};

/// Runs `autotelic-report` on `trace` into `dir/r` and returns the summary and the rows of
/// episodes.csv as (episode id, failure column).
fn report_failures(dir: &TempDir, trace: &Path) -> (serde_json::Value, Vec<(u64, String)>) {
    let run = report(
        dir.path(),
        &[trace.to_str().unwrap(), "--out", "r", "--quiet"],
    );
    assert_eq!(run.code, 0, "{}{}", run.stdout, run.stderr);
    let csv = std::fs::read_to_string(dir.join("r/episodes.csv")).unwrap();
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = header
        .iter()
        .position(|h| *h == "failure")
        .expect("a failure column");
    assert_eq!(header.last(), Some(&"divergence"));
    let rows = lines
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            (f[0].parse().unwrap(), f[col].to_string())
        })
        .collect();
    (summary_json(&dir.join("r")), rows)
}

/// The failure kind by name of every failed episode in the summary, and the counts per kind
/// summed over the classes.
fn kinds(summary: &serde_json::Value) -> (BTreeMap<u64, String>, BTreeMap<String, u64>) {
    let failed = summary["failed_episodes"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| {
            (
                f["episode_id"].as_u64().unwrap(),
                f["kind"].as_str().unwrap().to_string(),
            )
        })
        .collect();
    let mut counts = BTreeMap::new();
    for class in summary["classes"].as_array().unwrap() {
        for f in class["failures"].as_array().unwrap() {
            *counts
                .entry(f["kind"].as_str().unwrap().to_string())
                .or_insert(0) += f["episodes"].as_u64().unwrap();
        }
    }
    (failed, counts)
}

/// Episode ids that did not succeed at their last step, from episodes.csv's own column.
fn failed_ids(dir: &TempDir) -> Vec<u64> {
    let csv = std::fs::read_to_string(dir.join("r/episodes.csv")).unwrap();
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = header
        .iter()
        .position(|h| *h == "success_last_step")
        .unwrap();
    lines
        .filter(|l| l.split(',').nth(col) == Some("false"))
        .map(|l| l.split(',').next().unwrap().parse().unwrap())
        .collect()
}

#[test]
fn kept_trajectory_matches_the_plain_replay() {
    let trace = read_trace_file(fixture("s4-top-first")).expect("the fixture reads");
    let config = world_config(&trace.header).unwrap();
    for ep in &trace.episodes {
        let plain = replay_episode(&config, ep);
        let (without, none) = replay_episode_with(&config, ep, false, None);
        let (with, traj) = replay_episode_with(&config, ep, true, None);
        assert_eq!(plain, without);
        assert_eq!(plain, with);
        assert!(none.is_none());
        let traj = traj.expect("a trajectory when asked for");
        assert_eq!(traj.steps.len() as u32, plain.steps_verified);
        let last = traj.steps.last().unwrap();
        assert_eq!(last.blocks, plain.final_positions);
        assert_eq!(last.achieved, ep.steps.last().unwrap().achieved_goal);
        // The observation starts with the grip point and the two finger openings.
        for (s, rec) in traj.steps.iter().zip(&ep.steps) {
            assert_eq!(&rec.observation[..3], &s.grip[..]);
            assert_eq!(&rec.observation[3..5], &s.fingers[..]);
        }
    }
}

#[test]
fn s4_top_first_fixture_failures_are_top_first_carry() {
    let dir = TempDir::new("failure-s4-top-first");
    let (summary, rows) = report_failures(&dir, &fixture("s4-top-first"));
    let failed = failed_ids(&dir);
    assert_eq!(failed, [0, 1], "both fixture episodes fail");
    let (kinds, counts) = kinds(&summary);
    assert_eq!(kinds.keys().copied().collect::<Vec<_>>(), failed);
    assert!(kinds.values().all(|k| k == "top-first-carry"), "{kinds:?}");
    assert_eq!(counts["top-first-carry"], 2);
    assert_eq!(counts.values().sum::<u64>(), 2);
    for (id, failure) in rows {
        assert_eq!(failure, "top-first-carry", "episode {id}");
    }
    // The library gives the same answer.
    let trace = read_trace_file(fixture("s4-top-first")).unwrap();
    let config = world_config(&trace.header).unwrap();
    for ep in &trace.episodes {
        let o = evaluate_episode(&config, ep, None);
        assert_eq!(o.failure, Some(FailureKind::TopFirstCarryCollapse));
    }
}

#[test]
fn bottom_up_fixtures_flag_no_failure() {
    for name in ["s2-bottom-up", "s5-bottom-up"] {
        let dir = TempDir::new(&format!("failure-{name}"));
        let (summary, rows) = report_failures(&dir, &fixture(name));
        assert!(
            failed_ids(&dir).is_empty(),
            "{name}: every episode succeeds"
        );
        let (kinds, counts) = kinds(&summary);
        assert!(kinds.is_empty(), "{name}: {kinds:?}");
        assert_eq!(counts.values().sum::<u64>(), 0, "{name}: {counts:?}");
        assert_eq!(counts.len(), FailureKind::ALL.len(), "every kind is listed");
        assert!(rows.iter().all(|(_, f)| f.is_empty()), "{name}: {rows:?}");
        assert_eq!(
            summary["failure_rules"].as_array().unwrap().len(),
            FailureKind::ALL.len()
        );
    }
}

#[test]
fn text_summary_prints_the_failure_table_and_the_rules() {
    let dir = TempDir::new("failure-text");
    let trace = fixture("s4-top-first");
    let run = report(
        dir.path(),
        &[trace.to_str().unwrap(), "--out", "r", "--quiet"],
    );
    assert_eq!(run.code, 0, "{}", run.stderr);
    assert!(
        run.stdout.contains("failures   2 of 2 verified episodes"),
        "{}",
        run.stdout
    );
    let row = run
        .stdout
        .lines()
        .find(|l| l.trim_start().starts_with("top-first-carry "))
        .unwrap_or_else(|| panic!("a top-first-carry row:\n{}", run.stdout));
    let words: Vec<&str> = row.split_whitespace().collect();
    assert_eq!(
        words,
        ["top-first-carry", "2", "S4", "2", "0", "1"],
        "{row}"
    );
    let w = FailureKind::ALL
        .iter()
        .map(|k| k.name().len())
        .max()
        .unwrap();
    for (i, k) in FailureKind::ALL.iter().enumerate() {
        let line = format!("  {:>2} {:w$} {}", i + 1, k.name(), k.rule());
        assert!(run.stdout.contains(&line), "rule line {line:?}");
    }
    let s2 = report(
        dir.path(),
        &[
            fixture("s2-bottom-up").to_str().unwrap(),
            "--out",
            "r2",
            "--quiet",
        ],
    );
    assert!(s2.stdout.contains("failures   none"), "{}", s2.stdout);
}

/// The README's greedy failure: top-first S4 mostly fails, and the failures are carried stacks
/// of three that collapse.
#[test]
fn top_first_s4_seed_11_fails_by_the_carry() {
    let dir = TempDir::new("failure-seed-11");
    let run = autotelic(
        dir.path(),
        &[
            "demo",
            "--class",
            "S4",
            "--episodes",
            "8",
            "--seed",
            "11",
            "--strategy",
            "top-first",
            "--out",
            "X.mcap",
            "--quiet",
        ],
    );
    assert_eq!(run.code, 0, "{}", run.stderr);
    let (summary, _) = report_failures(&dir, &dir.join("X.mcap"));
    let failed = failed_ids(&dir);
    let (kinds, counts) = kinds(&summary);
    println!(
        "seed 11 top-first S4: {} of 8 failed; by kind {counts:?}",
        failed.len()
    );
    assert_eq!(kinds.keys().copied().collect::<Vec<_>>(), failed);
    assert!(!failed.is_empty());
    let carry = counts["top-first-carry"] as usize;
    assert!(
        2 * carry > failed.len(),
        "most failures should be top-first-carry: {counts:?}"
    );
}
