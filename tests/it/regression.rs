//! Tests named after a bug they pin, each with a line saying what broke. (Bugs of a private
//! piece keep their test beside it: `analysis::eval::failure`'s
//! `a_push_goal_failed_without_a_grasp_is_not_never_grasped` is one.)

use autotelic::sim::world::{HandCommand, World, WorldConfig, BLOCK_REST_Z_M, CONTROL_DT_SECS};
use autotelic::trace::TraceError;

use crate::helpers::{
    assert_one_line_error, autotelic_os, demo_trace, flip_in_last_chunk, report, report_os, TempDir,
};

/// Regression: a flipped byte that makes the zstd data undecodable was reported as a generic
/// error (exit 1) instead of damage (exit 3, like a CRC mismatch).
#[test]
fn flipped_byte_breaking_zstd_decompression_exits_3() {
    let dir = TempDir::new("flipped_zstd");
    let Some(damaged) = flip_in_last_chunk(
        demo_trace(),
        |e| matches!(e, TraceError::Mcap { what, .. } if what.starts_with("chunk at offset")),
    ) else {
        eprintln!("skipped: no single flip in the last chunk breaks its decompression");
        return;
    };
    dir.write("zstd.mcap", &damaged);
    let run = report(dir.path(), &["zstd.mcap", "--out", "r"]);
    assert_one_line_error(&run, 3, "zstd.mcap", "chunk at offset");
}

/// Regression: `autotelic demo` built the recorded command line with `std::env::args`, which
/// panics on an argument that is not UTF-8, so an odd `--out` path crashed the demo after
/// clap had accepted it.
#[cfg(unix)]
#[test]
fn demo_with_non_utf8_out_path_does_not_panic() {
    use std::ffi::OsStr;
    use std::os::unix::ffi::OsStrExt;

    let dir = TempDir::new("non_utf8");
    let name = OsStr::from_bytes(b"odd-\xff-name.mcap");
    let args: Vec<&OsStr> = [
        "demo",
        "--class",
        "S2",
        "--episodes",
        "1",
        "--quiet",
        "--out",
    ]
    .iter()
    .map(OsStr::new)
    .chain([name])
    .collect();
    let run = autotelic_os(dir.path(), &args);
    assert_eq!(run.code, 0, "{}", run.stderr);
    assert!(dir.join(name).is_file());
    let out = OsStr::new("r");
    let run = report_os(
        dir.path(),
        &[name, OsStr::new("--out"), out, OsStr::new("--quiet")],
    );
    assert_eq!(run.code, 0, "{}{}", run.stdout, run.stderr);
}

/// A closed gripper lowered well behind block 0 pushes it along +x at `speed` (action
/// units) over 0.20 m of hand travel, then stops: block 0's displacement, the largest block
/// speed seen and the hand's largest speed (m/s), and block 0's final height. The hand's own
/// speed is measured: under the relative command it covers less than `speed` x 0.05 m a step.
fn push(config: &WorldConfig, speed: f32) -> (f32, f32, f32, f32) {
    let z = BLOCK_REST_Z_M;
    let mut w = World::with_blocks(config, &[[1.30, 0.75, z], [1.30, 1.00, z]]);
    for _ in 0..20 {
        let g = w.grip_position();
        let a = [(1.15 - g[0]) / 0.05, 0.0, (0.43 - g[2]) / 0.05].map(|v| v.clamp(-0.3, 0.3));
        w.step([a[0], a[1], a[2], -1.0]);
    }
    let before = w.block_positions()[0];
    let hand_start = w.grip_position()[0];
    let (mut top, mut hand_top) = (0.0f32, 0.0f32);
    let (mut prev, mut prev_hand) = (before, hand_start);
    let mut stopped_at = None;
    for k in 0..400 {
        let pushing = w.grip_position()[0] < hand_start + 0.20 && stopped_at.is_none();
        if !pushing && stopped_at.is_none() {
            stopped_at = Some(k);
        }
        if stopped_at.is_some_and(|s| k >= s + 40) {
            break;
        }
        w.step([if pushing { speed } else { 0.0 }, 0.0, 0.0, -1.0]);
        let p = w.block_positions()[0];
        let h = w.grip_position()[0];
        top = top.max((p[0] - prev[0]) / CONTROL_DT_SECS);
        // The hand's speed over the step, and at its end (the observation's grip velocity x
        // dt): under the relative command it slows at each step's start and peaks at its end.
        let end_speed = w.observation()[5] / CONTROL_DT_SECS;
        hand_top = hand_top
            .max((h - prev_hand) / CONTROL_DT_SECS)
            .max(end_speed);
        (prev, prev_hand) = (p, h);
    }
    let after = w.block_positions()[0];
    (after[0] - before[0], top, hand_top, after[2])
}

/// Regression: with 0.2 kg pads a full-speed push (hand 1.25 m/s) launched the 2 kg block at
/// 2.3 m/s and 0.9 m, off the table, so a policy's first contacts scattered the blocks
/// (slower pushes were physical). 1 kg pads push it at the hand's speed, under either hand
/// command.
#[test]
fn a_full_speed_push_moves_the_block_with_the_hand_not_off_the_table() {
    for hand_command in [HandCommand::RelativeToHand, HandCommand::Accumulated] {
        let config = WorldConfig {
            n_blocks: 2,
            hand_command,
            ..WorldConfig::default()
        };
        for action in [0.2f32, 0.5, 1.0] {
            let (moved, top, hand, z) = push(&config, action);
            assert!(
                top <= 1.15 * hand,
                "{hand_command}, action {action}: block at {top:.2} m/s behind a hand at {hand:.2} m/s"
            );
            // 0.095 m of contact travel, a little more as the hand coasts on after the push
            // ends (it stops pushing once it has covered 0.20 m, with its target ahead of it
            // under the accumulated command), then a short slide (mu = 1).
            assert!(
                (0.07..0.25).contains(&moved),
                "{hand_command}, action {action}: moved {moved:.3} m"
            );
            assert!(
                (z - BLOCK_REST_Z_M).abs() < 0.01,
                "{hand_command}, action {action}: ends at z {z:.3}"
            );
        }
    }
}

/// Regression (found by the `replay_mutated` fuzz target): a trace header whose world
/// configuration put `workspace_max_m` below `workspace_min_m` on an axis (0.4 > 1.3e-38)
/// passed validation, and the first replayed step panicked in `f32::clamp` (min > max). The
/// configuration is refused now, by name, before any world is built.
#[test]
fn regression_a_world_configuration_with_an_empty_workspace_is_refused() {
    let mut config = WorldConfig::default();
    config.workspace_max_m[2] = 1.293_043_8e-38;
    assert!(config.workspace_min_m[2] > config.workspace_max_m[2]);
    match config.validate() {
        Err(e) => assert!(
            e.to_string().contains("workspace is empty on axis 2"),
            "{e}"
        ),
        Ok(()) => panic!("an empty workspace validated"),
    }
    // Through a trace: its header's configuration is refused (exit 1, the header), no panic.
    let mut trace = autotelic::trace::read_trace(demo_trace()).unwrap();
    let mut json: serde_json::Value =
        serde_json::from_str(&trace.header.world_config_json).unwrap();
    json["workspace_max_m"][2] = serde_json::json!(1.293_043_8e-38);
    trace.header.world_config_json = json.to_string();
    assert!(autotelic::analysis::replay::world_config(&trace.header).is_err());
}

/// Regression (`replay_mutated` fuzz target): one byte of an episode's initial snapshot,
/// set to 158, gave a world that restored and then took 0.2 s a step (24 s for 8 steps under
/// the address sanitizer): the byte lies in a block body's `additional_solver_iterations`,
/// a rapier setting this world never uses, and made it 40,448. `World::restore` now refuses
/// a snapshot whose bodies have solver settings this world never gives (extra iterations,
/// CCD), other counts of bodies, colliders or joints, or engine parameters (and gravity) that
/// are not its configuration's, saying which.
#[test]
fn regression_a_snapshot_with_a_body_of_40448_extra_solver_iterations_is_refused() {
    let trace = autotelic::trace::read_trace(
        &std::fs::read(crate::helpers::fixture("s2-bottom-up")).unwrap(),
    )
    .unwrap();
    // The fuzzer's edit: episode 44 (of the fixture's, cycled), byte 154,401,143 (cycled).
    let episode = &trace.episodes[44 % trace.episodes.len()];
    let mut snapshot = episode.start.initial_snapshot.clone();
    assert!(
        World::restore(&snapshot).is_ok(),
        "the fixture's snapshot restores"
    );
    let at = 154_401_143 % snapshot.len();
    snapshot[at] = 158;
    let started = std::time::Instant::now();
    match World::restore(&snapshot) {
        Err(e) => assert!(
            e.to_string().contains("40448 additional solver iterations"),
            "refused for another reason: {e}"
        ),
        Ok(mut world) => {
            // Had it restored, it must still step at the world's speed.
            for _ in 0..8 {
                world.step([0.0; 4]);
            }
            panic!(
                "the edited snapshot restored (8 steps in {:?})",
                started.elapsed()
            );
        }
    }
}

/// Regression: a continued episode's snapshot was restored on the trace's word alone. In the
/// `s2-bottom-up` fixture's first snapshot, byte 300 with its top bit flipped (an index of
/// rapier's island manager) restores, and the first step asks for 51,539,607,576 bytes: an
/// episode made to continue another from that snapshot aborted `autotelic-report`. Flipping the
/// top bit of each of that snapshot's 8,318 bytes in turn, 7 flips abort the first steps and
/// 265 panic in the physics. The replay now restores a continued episode's snapshot only when
/// it hashes to the verified end of the episode it continues: here it diverges at its start,
/// as it does when the trace forges that episode's last world hash to match, and when the
/// episode it continues is not in the trace.
#[test]
fn regression_a_continued_snapshot_with_a_hostile_island_index_is_not_restored() {
    let fixture = std::fs::read(crate::helpers::fixture("s2-bottom-up")).unwrap();
    let trace = autotelic::trace::read_trace(&fixture).unwrap();
    let mut hostile = trace.episodes[0].start.initial_snapshot.clone();
    assert_eq!(hostile.len(), 8_318, "the fixture's first snapshot");
    hostile[300] ^= 0x80;
    let continuing = |trace: &mut autotelic::trace::Trace, continues: u64| {
        let first = trace.episodes[0].start.clone();
        let start = &mut trace.episodes[1].start;
        start.reset_kind = autotelic::trace::rollout::CONTINUED.into();
        start.continues_episode = Some(continues);
        start.reset_seed = first.reset_seed;
        start.desired_goal = first.desired_goal;
        // The first episode's start, as the snapshot says (the flip changes no observation).
        start.initial_observation = first.initial_observation;
        start.initial_achieved_goal = first.initial_achieved_goal;
        start.initial_snapshot = hostile.clone();
    };
    let flipped = {
        let mut t = trace.clone();
        continuing(&mut t, 0);
        t
    };
    let forged = {
        let mut t = flipped.clone();
        let last = t.episodes[0].steps.last_mut().unwrap();
        last.world_xxh3 = xxhash_rust::xxh3::xxh3_128(&hostile).to_be_bytes().to_vec();
        t
    };
    let orphan = {
        let mut t = trace.clone();
        continuing(&mut t, 99);
        t
    };
    let dir = TempDir::new("hostile_continued_snapshot");
    let not_its_end = "initial snapshot against the replayed end of the continued episode (hash)";
    let no_end = "continued episode's start";
    for (name, t, episode_0_verifies, quantity) in [
        ("flipped", &flipped, true, not_its_end),
        ("forged", &forged, false, no_end),
        ("orphan", &orphan, true, no_end),
    ] {
        let file = format!("{name}.mcap");
        dir.write(&file, &crate::helpers::write_trace(t));
        let out = format!("r-{name}");
        let run = report(dir.path(), &[&file, "--out", &out, "--rerun", "off"]);
        assert_eq!(run.code, 3, "{name}: {}", run.stderr);
        let summary = crate::helpers::summary_json(&dir.join(&out));
        let divergences = summary["divergences"].as_array().unwrap();
        let of = |id: u64| divergences.iter().find(|d| d["episode_id"] == id);
        assert_eq!(
            of(0).is_none(),
            episode_0_verifies,
            "{name}: {divergences:?}"
        );
        let d = of(1).unwrap_or_else(|| panic!("{name}: episode 1 diverges: {divergences:?}"));
        assert!(d["step"].is_null(), "{name}: at its start: {d}");
        assert_eq!(d["quantity"], quantity, "{name}: {d}");
    }
}

/// Regression: a configuration setting an unsigned count above `i64::MAX` (the fuzzer's input,
/// `workers = 12222229999999999999`) read into the configuration, whose counts are unsigned,
/// and then panicked where the loader reread the text as a TOML table ("parsed above"): a
/// TOML value holds no integer that large. It is now a parse error naming the file and line.
#[test]
fn regression_a_config_count_above_i64_max_is_an_error_not_a_panic() {
    let dir = TempDir::new("config_count_above_i64");
    dir.write(
        "huge.toml",
        b"# S-s S-slat\"\n\nworkers = 12222229999999999999",
    );
    let run = crate::helpers::autotelic(
        dir.path(),
        &["train", "--config", "huge.toml", "--out", "run"],
    );
    crate::helpers::assert_one_line_error_of("autotelic", &run, 1, "huge.toml", "line 3");
    assert!(!dir.join("run").exists(), "refused before any work");
}

/// Regression: `--eval-goals 18446744073709551615` validated, trained, and wrote a
/// `config.toml` (and checkpoints) holding a count above `i64::MAX`, which the loader refuses,
/// so the run could never be resumed, and its first evaluation would have drawn 2^64 goals per
/// class. The override is now a usage error naming the setting, before any work.
#[test]
fn regression_an_eval_goals_override_no_config_toml_could_hold_is_a_usage_error() {
    let dir = TempDir::new("eval_goals_above_i64");
    dir.write("noeval.toml", b"eval_every_epochs = 0\n");
    let mut args = crate::helpers::tiny_train("rn", "1", "1", "run");
    let at = args.iter().position(|a| *a == "--eval-goals").unwrap();
    args[at + 1] = "18446744073709551615";
    args.extend(["--config", "noeval.toml"]);
    let run = crate::helpers::autotelic(dir.path(), &args);
    crate::helpers::assert_one_line_error_of(
        "autotelic",
        &run,
        2,
        "command line",
        "eval_goals_per_class = 18446744073709551615: 0..=100000",
    );
    assert!(!dir.join("run").exists(), "refused before any work");
}
