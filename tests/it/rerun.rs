//! Failure cases in rerun: the .rrd files `autotelic-report` and `autotelic-report diagnose`
//! write, decoded and checked for their entities, timelines, text log and blueprint.

use std::path::{Path, PathBuf};

use autotelic::analysis::eval::evaluate_episode;
use autotelic::analysis::replay::{replay_episode_with, world_config};
use autotelic::output::viz::rrd::{read_rrd, RrdContents};
use autotelic::output::viz::scene;
use autotelic::trace::{pb, read_trace_file};

use crate::helpers::{autotelic, fixture, report, summary_json, write_trace, TempDir};

/// A port nothing listens on (just released by the OS).
fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// `autotelic-report` on the top-first fixture into `dir/r`, quiet, with `extra` arguments.
fn report_top_first(dir: &TempDir, extra: &[&str]) -> crate::helpers::Run {
    let trace = fixture("s4-top-first");
    let mut args = vec![trace.to_str().unwrap(), "--out", "r", "--quiet"];
    args.extend_from_slice(extra);
    report(dir.path(), &args)
}

fn rrd(path: &Path) -> RrdContents {
    read_rrd(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

#[test]
fn top_first_failures_go_to_failures_rrd_with_world_goal_series_and_log() {
    let dir = TempDir::new("rerun-top-first");
    let run = report_top_first(&dir, &[]);
    assert_eq!(run.code, 0, "{}{}", run.stdout, run.stderr);
    let summary = summary_json(&dir.join("r"));
    let shown: Vec<u64> = summary["rerun"]["episodes"]
        .as_array()
        .expect("summary.rerun.episodes")
        .iter()
        .map(|v| v.as_u64().unwrap())
        .collect();
    assert_eq!(shown, vec![0, 1], "both failed episodes are shown");
    assert_eq!(summary["rerun"]["destination"], "failures.rrd");
    let c = rrd(&dir.join("r/failures.rrd"));
    for ep in [0, 1] {
        let root = format!("failures/{ep:02}_top-first-carry_ep{ep}");
        for entity in [
            "world/table",
            "world/blocks",
            "world/goal",
            "world/relations",
            "world/gripper/pads",
            "world/gripper/grip_point",
            "reward",
            "unmet_entries",
            "log",
        ] {
            let path = format!("{root}/{entity}");
            assert!(
                c.entities.contains(&path),
                "{path} missing: {:?}",
                c.entities
            );
        }
        // An S4 goal: three above predicates that the goal wants true, plotted as such.
        let goal_predicates = c
            .entities
            .iter()
            .filter(|e| e.starts_with(&format!("{root}/predicates/goal/above_")))
            .count();
        assert_eq!(goal_predicates, 3, "{:?}", c.entities);
        assert!(c
            .entities
            .iter()
            .any(|e| e.starts_with(&format!("{root}/predicates/other/"))));
    }
    for timeline in ["step", "sim_time"] {
        assert!(c.timelines.contains(timeline), "{:?}", c.timelines);
    }
    for archetype in ["Boxes3D", "Points3D", "LineStrips3D", "Scalars", "TextLog"] {
        let name = format!("rerun.archetypes.{archetype}");
        assert!(c.archetypes.contains(&name), "{name}: {:?}", c.archetypes);
    }
    let classified = c
        .texts
        .iter()
        .filter(|t| t.starts_with("top-first-carry: "))
        .count();
    assert_eq!(classified, 2, "{:#?}", c.texts);
    assert!(
        c.texts.iter().any(|t| t.contains("carrying")),
        "{:#?}",
        c.texts
    );
    assert!(
        c.texts
            .iter()
            .any(|t| t.starts_with("goal: close(") && t.contains(" above(")),
        "{:#?}",
        c.texts
    );
    assert!(c.blueprint_activated, "the blueprint is activated");
    assert!(!c.blueprint_entities.is_empty(), "a blueprint store");
    let md = std::fs::read_to_string(dir.join("r/report.md")).unwrap();
    assert!(md.contains("rerun failures.rrd"), "{md}");
}

#[test]
fn bottom_up_successes_write_no_rrd_and_off_writes_none() {
    let dir = TempDir::new("rerun-bottom-up");
    std::fs::create_dir_all(dir.join("r")).unwrap();
    // A stale file from an earlier report of the same directory is removed.
    std::fs::write(dir.join("r/failures.rrd"), b"stale").unwrap();
    let trace = fixture("s2-bottom-up");
    let run = report(dir.path(), &[trace.to_str().unwrap(), "--out", "r"]);
    assert_eq!(run.code, 0, "{}{}", run.stdout, run.stderr);
    assert!(
        run.stdout.contains("no failure cases for rerun"),
        "{}",
        run.stdout
    );
    assert!(!dir.join("r/failures.rrd").exists());
    assert!(summary_json(&dir.join("r"))["rerun"].is_null());

    let top = fixture("s4-top-first");
    let run = report(
        dir.path(),
        &[
            top.to_str().unwrap(),
            "--out",
            "off",
            "--quiet",
            "--rerun",
            "off",
        ],
    );
    assert_eq!(run.code, 0, "{}", run.stderr);
    assert!(!dir.join("off/failures.rrd").exists());
    // `file PATH` puts it elsewhere; a trace given after it is still a trace.
    let run = report(
        dir.path(),
        &[
            "--out",
            "f",
            "--quiet",
            "--rerun",
            "file",
            "cases.rrd",
            top.to_str().unwrap(),
        ],
    );
    assert_eq!(run.code, 0, "{}", run.stderr);
    let c = rrd(&dir.join("cases.rrd"));
    let classified = c
        .texts
        .iter()
        .filter(|t| t.starts_with("top-first-carry: "));
    assert_eq!(classified.count(), 2, "{:#?}", c.texts);
    assert!(!dir.join("f/failures.rrd").exists());
}

#[test]
fn a_bad_rerun_mode_is_a_usage_error_before_any_replay() {
    let dir = TempDir::new("rerun-usage");
    let trace = fixture("s4-top-first");
    for args in [
        vec!["--rerun", "sideways"],
        vec!["--rerun", "connect", "nohost"],
    ] {
        let mut all = vec![trace.to_str().unwrap(), "--out", "r", "--quiet"];
        all.extend(args.iter().copied());
        let run = report(dir.path(), &all);
        assert_eq!(run.code, 2, "{args:?}: {}", run.stderr);
        assert!(run.stderr.contains("--rerun"), "{}", run.stderr);
        assert!(!dir.join("r/summary.json").exists(), "nothing replayed");
    }
}

#[test]
fn spawn_without_a_viewer_on_the_path_fails_clearly_after_the_report() {
    let dir = TempDir::new("rerun-spawn");
    let trace = fixture("s4-top-first");
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_autotelic-report"))
        .current_dir(dir.path())
        .env("PATH", dir.path())
        .args([
            trace.to_str().unwrap(),
            "--out",
            "r",
            "--quiet",
            "--rerun",
            "spawn",
        ])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(stderr.contains("rerun"), "{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert!(
        dir.join("r/index.html").exists(),
        "the report is still written"
    );
}

#[test]
fn connect_to_an_address_where_no_viewer_listens_fails_at_once() {
    let dir = TempDir::new("rerun-connect");
    let addr = format!("127.0.0.1:{}", free_port());
    let t0 = std::time::Instant::now();
    let run = report_top_first(&dir, &["--rerun", "connect", &addr]);
    assert_eq!(run.code, 1, "{}", run.stderr);
    assert!(
        run.stderr.contains("no viewer listens at"),
        "{}",
        run.stderr
    );
    assert!(t0.elapsed().as_secs() < 30, "took {:?}", t0.elapsed());
    assert!(dir.join("r/index.html").exists());
}

/// A rerun viewer binary to stream to: `AUTOTELIC_RERUN_BIN` (`.ci/run` installs rerun-sdk
/// 0.36.3 and sets it). Without it the live test says so and checks nothing else.
fn rerun_viewer() -> Option<PathBuf> {
    std::env::var_os("AUTOTELIC_RERUN_BIN").map(PathBuf::from)
}

#[test]
fn connect_streams_the_cases_live_to_a_running_rerun_server() {
    let Some(viewer) = rerun_viewer() else {
        eprintln!("AUTOTELIC_RERUN_BIN is not set: the live-streaming test is skipped");
        return;
    };
    let dir = TempDir::new("rerun-live");
    let port = free_port();
    let saved = dir.join("received.rrd");
    // A headless server that saves what it receives.
    let mut server = std::process::Command::new(&viewer)
        .args(["--port", &port.to_string(), "--save"])
        .arg(&saved)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap_or_else(|e| panic!("{}: {e}", viewer.display()));
    let addr = format!("127.0.0.1:{port}");
    let t0 = std::time::Instant::now();
    while std::net::TcpStream::connect(&addr).is_err() {
        assert!(
            t0.elapsed().as_secs() < 60,
            "the rerun server never listened"
        );
        std::thread::sleep(std::time::Duration::from_millis(100));
    }
    let run = report_top_first(&dir, &["--rerun", "connect", &addr]);
    // The server writes what it receives as it comes: wait (bounded) until the file holds both
    // scenes' logs, then stop it. SIGTERM, not Ctrl-C: a test runner started as a background
    // job of a non-interactive shell passes SIGINT on ignored, and the server never stopped.
    let holds_both = |path: &Path| {
        read_rrd(path).is_ok_and(|c| {
            c.texts
                .iter()
                .filter(|t| t.starts_with("top-first-carry: "))
                .count()
                == 2
        })
    };
    let t0 = std::time::Instant::now();
    while run.code == 0 && !holds_both(&saved) && t0.elapsed().as_secs() < 30 {
        std::thread::sleep(std::time::Duration::from_millis(200));
    }
    let _ = std::process::Command::new("kill")
        .args(["-TERM", &server.id().to_string()])
        .status();
    let t0 = std::time::Instant::now();
    while server.try_wait().ok().flatten().is_none() {
        if t0.elapsed().as_secs() >= 30 {
            let _ = server.kill();
            panic!("the rerun server did not stop within 30 s of SIGTERM");
        }
        std::thread::sleep(std::time::Duration::from_millis(100));
    }
    assert_eq!(run.code, 0, "{}{}", run.stdout, run.stderr);
    assert!(
        run.stdout.contains("sent 2 scenes to rerun"),
        "{}",
        run.stdout
    );
    let c = rrd(&saved);
    assert!(c
        .entities
        .contains("failures/00_top-first-carry_ep0/world/blocks"));
    assert!(c.timelines.contains("step"));
    assert_eq!(
        c.texts
            .iter()
            .filter(|t| t.starts_with("top-first-carry: "))
            .count(),
        2
    );
}

#[test]
fn a_scene_has_one_state_per_step_plus_the_start_and_the_goal_targets() {
    let trace = read_trace_file(fixture("s4-top-first")).unwrap();
    let config = world_config(&trace.header).unwrap();
    let ep = &trace.episodes[0];
    let outcome = evaluate_episode(&config, ep, None);
    let (_, t) = replay_episode_with(&config, ep, true, None);
    let t = t.unwrap();
    let s = scene::build("x", "s4-top-first.mcap", ep, &t, outcome.failure).unwrap();
    assert_eq!(s.states.len(), ep.steps.len() + 1);
    for series in &s.series {
        assert_eq!(series.values.len(), s.states.len(), "{}", series.path);
    }
    // The semantic targets satisfy the goal.
    let targets = s.targets.as_ref().expect("a target configuration");
    let layout = autotelic::sim::goals::GoalLayout::new(targets.len()).unwrap();
    let achieved = autotelic::sim::goals::semantic_achieved(layout, targets);
    assert!(autotelic::sim::goals::success(
        autotelic::sim::goals::GoalKind::Semantic,
        layout,
        &achieved,
        &ep.start.desired_goal
    ));
    // The reward series is the recorded reward, step for step.
    let reward = &s.series[0];
    assert_eq!(reward.path, "reward");
    for (k, step) in ep.steps.iter().enumerate() {
        assert_eq!(
            reward.values[k + 1].to_bits(),
            step.reward.unwrap().to_bits()
        );
    }
    assert_eq!(
        s.notes
            .last()
            .map(|n| n.text.split(':').next().unwrap().to_string()),
        Some("top-first-carry".to_string())
    );
}

/// Rewrites a demo trace as evaluation episodes of the agent "scripted:bottom-up" with run
/// seed `seed`: what `diagnose` groups as seeds of one agent.
fn as_bottom_up_seed(src: &Path, seed: u64, dst: &Path) {
    let mut t = read_trace_file(src).unwrap();
    let mut config: serde_json::Value = serde_json::from_str(&t.header.config_json).unwrap();
    config["strategy"] = "bottom-up".into();
    t.header.config_json = config.to_string();
    t.header.run_seed = seed;
    for ep in &mut t.episodes {
        ep.start.phase = pb::Phase::Eval as i32;
    }
    std::fs::write(dst, write_trace(&t)).unwrap();
}

#[test]
fn diagnose_streams_the_departing_seed_beside_a_success() {
    let dir = TempDir::new("rerun-diagnose");
    let mut traces = Vec::new();
    for seed in 0..3u64 {
        let demo = format!("demo{seed}.mcap");
        let run = autotelic(
            dir.path(),
            &[
                "demo",
                "--class",
                "S4",
                "--episodes",
                "2",
                "--seed",
                &seed.to_string(),
                "--out",
                &demo,
                "--quiet",
            ],
        );
        assert_eq!(run.code, 0, "{}", run.stderr);
        let out = dir.join(format!("seed{seed}.mcap"));
        as_bottom_up_seed(&dir.join(&demo), seed, &out);
        traces.push(out);
    }
    let bad = dir.join("seed3.mcap");
    as_bottom_up_seed(&fixture("s4-top-first"), 3, &bad);
    traces.push(bad);
    let mut args = vec!["diagnose".to_string()];
    args.extend(traces.iter().map(|p| p.display().to_string()));
    args.extend(["--out", "d", "--quiet"].map(String::from));
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let run = report(dir.path(), &args);
    assert_eq!(run.code, 0, "{}{}", run.stdout, run.stderr);
    let text = std::fs::read_to_string(dir.join("d/diagnosis.txt")).unwrap();
    assert!(text.contains("seed 3"), "{text}");
    assert!(text.contains("top-first-carry"), "{text}");
    let c = rrd(&dir.join("d/diagnosis.rrd"));
    for side in ["failing", "succeeding"] {
        for entity in ["world/blocks", "world/goal", "reward", "log"] {
            let path = format!("diagnose/00/{side}/{entity}");
            assert!(c.entities.contains(&path), "{path}: {:?}", c.entities);
        }
    }
    assert!(c.texts.iter().any(|t| t.starts_with("top-first-carry: ")));
    assert!(c.texts.iter().any(|t| t == "success at the last step"));
    assert!(c.blueprint_activated);
    // The ranked signals (demo traces have no training metrics: the failure kinds' shares),
    // in the text and in the failing side's log.
    assert!(text.contains("signals that part with it"), "{text}");
    assert!(text.contains("failures/top-first-carry"), "{text}");
    assert!(c
        .texts
        .iter()
        .any(|t| t.starts_with("signals that part with seed 3")));
    assert!(c
        .texts
        .iter()
        .any(|t| t.starts_with("failures/top-first-carry")));
}
