//! The committed golden traces (see `fixtures/README.md`) and cross-process determinism.

use std::io::Cursor;
use std::path::PathBuf;

use autotelic::app::demo::{run_demo, DemoOptions};
use autotelic::sim::demo::Strategy;
use autotelic::sim::goals::SemanticClass;
use autotelic::sim::world::WorldConfig;
use autotelic::trace::{read_trace, Trace, TraceWriter};
use prost::Message as _;

use crate::helpers::{autotelic, report, TempDir};

/// blake3 of each fixture's records, as [`records_hash`] computes it. Re-mint with
/// `bash fixtures/regenerate.sh`, then the hash the failing test prints. Last re-minted when
/// step records gained `world_xxh3` (the world hash in XXH3 in place of blake3): the states
/// are the same, the hash field is not; the earlier fixtures are kept in `fixtures/legacy/`.
const GOLDEN: &[(&str, &str)] = &[
    (
        "s2-bottom-up",
        "e67daec2ac14309ad863223b345d0022f6d1fffe2a1317a4e97b7081e9a0c3d1",
    ),
    (
        "s5-bottom-up",
        "463c9e341a32588a443d44890e9ca0dd52191cb5d9e8bfdac67352c751d7a534",
    ),
    (
        "s4-top-first",
        "673f79c9274fe218e9b25a9b0a6d80cd4658eea5eac53b5dfb2df6496d433123",
    ),
];

/// A fixture: its name and the `autotelic` arguments that make it (as in
/// `fixtures/regenerate.sh`, run from the repository root).
struct Fixture {
    name: &'static str,
    class: &'static str,
    strategy: Strategy,
    seed: u64,
    args: &'static [&'static str],
}

const S2_BOTTOM_UP: Fixture = Fixture {
    name: "s2-bottom-up",
    class: "S2",
    strategy: Strategy::BottomUp,
    seed: 7,
    args: &[
        "demo",
        "--class",
        "S2",
        "--episodes",
        "2",
        "--seed",
        "7",
        "--out",
        "fixtures/s2-bottom-up.mcap",
    ],
};

const S5_BOTTOM_UP: Fixture = Fixture {
    name: "s5-bottom-up",
    class: "S5",
    strategy: Strategy::BottomUp,
    seed: 7,
    args: &[
        "demo",
        "--class",
        "S5",
        "--episodes",
        "2",
        "--seed",
        "7",
        "--out",
        "fixtures/s5-bottom-up.mcap",
    ],
};

const S4_TOP_FIRST: Fixture = Fixture {
    name: "s4-top-first",
    class: "S4",
    strategy: Strategy::TopFirst,
    seed: 1,
    args: &[
        "demo",
        "--class",
        "S4",
        "--episodes",
        "2",
        "--seed",
        "1",
        "--strategy",
        "top-first",
        "--out",
        "fixtures/s4-top-first.mcap",
    ],
};

fn repo_path(rel: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(rel)
}

impl Fixture {
    fn rel_path(&self) -> String {
        format!("fixtures/{}.mcap", self.name)
    }

    /// The committed file. A missing fixture fails the test: it is the golden trace.
    fn committed(&self) -> Option<Vec<u8>> {
        let path = repo_path(&self.rel_path());
        match std::fs::read(&path) {
            Ok(bytes) => Some(bytes),
            Err(e) => panic!(
                "cannot read {}: {e}; run `bash fixtures/regenerate.sh` to make it",
                self.rel_path()
            ),
        }
    }

    /// The trace `autotelic <args>` writes, made in memory.
    fn regenerate(&self) -> Vec<u8> {
        let opts = DemoOptions {
            classes: vec![SemanticClass::from_name(self.class).expect("a known class")],
            goal: None,
            episodes: 2,
            seed: self.seed,
            policy: autotelic::app::demo::DemoPolicy::Scripted,
            strategy: self.strategy,
            carry_max_action: autotelic::sim::demo::CARRY_MAX_ACTION,
            carry_ramp_per_step: autotelic::sim::demo::CARRY_RAMP_PER_STEP,
            world: WorldConfig::default(),
            // As src/bin/autotelic.rs records it: "autotelic" and the arguments.
            command: format!("autotelic {}", self.args.join(" ")),
        };
        let mut writer = TraceWriter::new(Cursor::new(Vec::new())).expect("a writer");
        run_demo(&opts, &mut writer, |_, _| {}).expect("the demo runs");
        writer.finish().expect("the trace finishes").into_inner()
    }

    fn golden(&self) -> (usize, &'static str) {
        GOLDEN
            .iter()
            .enumerate()
            .find(|(_, (name, _))| *name == self.name)
            .map(|(i, (_, hash))| (i, *hash))
            .unwrap_or_else(|| panic!("GOLDEN has no entry for {}", self.name))
    }
}

/// blake3 over a trace's records: each message's protobuf encoding, prefixed by its length as
/// a little-endian u64, in the order header, then per episode its start, steps and end.
fn records_hash(trace: &Trace) -> String {
    let mut h = blake3::Hasher::new();
    let mut add = |bytes: Vec<u8>| {
        h.update(&(bytes.len() as u64).to_le_bytes());
        h.update(&bytes);
    };
    add(trace.header.encode_to_vec());
    for ep in &trace.episodes {
        add(ep.start.encode_to_vec());
        for s in &ep.steps {
            add(s.encode_to_vec());
        }
        if let Some(end) = &ep.end {
            add(end.encode_to_vec());
        }
    }
    h.finalize().to_hex().to_string()
}

/// Where two decoded traces first differ, in words.
fn first_difference(committed: &Trace, fresh: &Trace) -> Option<String> {
    if committed.header != fresh.header {
        return Some("the run header".into());
    }
    if committed.episodes.len() != fresh.episodes.len() {
        return Some(format!(
            "the episode count ({} committed, {} now)",
            committed.episodes.len(),
            fresh.episodes.len()
        ));
    }
    for (i, (a, b)) in committed.episodes.iter().zip(&fresh.episodes).enumerate() {
        if a.start != b.start {
            return Some(format!("episode {i}'s start record"));
        }
        if let Some(t) = a.steps.iter().zip(&b.steps).position(|(x, y)| x != y) {
            return Some(format!("episode {i} step {t}"));
        }
        if a.steps.len() != b.steps.len() {
            return Some(format!("episode {i}'s step count"));
        }
        if a.end != b.end {
            return Some(format!("episode {i}'s end record"));
        }
    }
    None
}

fn replays_bit_exactly(fixture: &Fixture) {
    let Some(bytes) = fixture.committed() else {
        return;
    };
    let dir = TempDir::new(&format!("golden-replay-{}", fixture.name));
    let trace = dir.write("fixture.mcap", &bytes);
    let run = report(
        dir.path(),
        &[trace.to_str().unwrap(), "--out", "r", "--quiet"],
    );
    assert_eq!(
        run.code,
        0,
        "{} does not replay bit-exactly with this build:\n{}{}",
        fixture.rel_path(),
        run.stdout,
        run.stderr
    );
}

fn regenerates_identically(fixture: &Fixture) {
    let fresh_bytes = fixture.regenerate();
    let fresh = read_trace(&fresh_bytes).expect("the regenerated trace reads");
    assert!(fresh.loss.is_none() && fresh.integrity.complete);
    let hash = records_hash(&fresh);
    let (index, golden) = fixture.golden();
    let remint = format!(
        "run `bash fixtures/regenerate.sh` and set GOLDEN[{index}] ({}) to {hash}",
        fixture.name
    );
    if let Some(committed_bytes) = fixture.committed() {
        let committed = read_trace(&committed_bytes).expect("the committed fixture reads");
        if let Some(what) = first_difference(&committed, &fresh) {
            panic!(
                "{} no longer matches what the builder records (first difference: {what}): {remint}",
                fixture.rel_path()
            );
        }
        assert!(
            committed_bytes == fresh_bytes,
            "{}: same records, different bytes: the trace writer's output is not a pure \
             function of the records",
            fixture.rel_path()
        );
    }
    assert!(
        hash == golden,
        "{}'s records changed: {remint}",
        fixture.name
    );
}

#[test]
fn s2_bottom_up_fixture_replays_bit_exactly() {
    replays_bit_exactly(&S2_BOTTOM_UP);
}

#[test]
fn s5_bottom_up_fixture_replays_bit_exactly() {
    replays_bit_exactly(&S5_BOTTOM_UP);
}

#[test]
fn s4_top_first_fixture_replays_bit_exactly() {
    replays_bit_exactly(&S4_TOP_FIRST);
}

#[test]
fn s2_bottom_up_fixture_regenerates_identically() {
    regenerates_identically(&S2_BOTTOM_UP);
}

#[test]
fn s5_bottom_up_fixture_regenerates_identically() {
    regenerates_identically(&S5_BOTTOM_UP);
}

#[test]
fn s4_top_first_fixture_regenerates_identically() {
    regenerates_identically(&S4_TOP_FIRST);
}

#[test]
fn regenerate_script_runs_the_commands_the_tests_rebuild() {
    let script = std::fs::read_to_string(repo_path("fixtures/regenerate.sh"))
        .expect("fixtures/regenerate.sh exists");
    for f in [&S2_BOTTOM_UP, &S5_BOTTOM_UP, &S4_TOP_FIRST] {
        let line = format!("\"$bin\" {}", f.args.join(" "));
        assert!(
            script.lines().any(|l| l.trim() == line),
            "fixtures/regenerate.sh should run exactly: {line}"
        );
    }
    assert_eq!(GOLDEN.len(), 3);
}

/// Two processes, same arguments, same working-directory layout: the same bytes.
#[test]
fn demo_is_byte_identical_across_processes() {
    let dir = TempDir::new("cross_process");
    let args = [
        "demo",
        "--class",
        "S2",
        "--episodes",
        "1",
        "--seed",
        "3",
        "--out",
        "A.mcap",
    ];
    let mut files = Vec::new();
    for sub in ["first", "second"] {
        let cwd = dir.join(sub);
        std::fs::create_dir(&cwd).unwrap();
        let run = autotelic(&cwd, &args);
        assert_eq!(run.code, 0, "{}", run.stderr);
        files.push(std::fs::read(cwd.join("A.mcap")).unwrap());
    }
    assert!(!files[0].is_empty());
    assert!(
        files[0] == files[1],
        "two runs of `autotelic {}` wrote different bytes ({} and {} bytes)",
        args.join(" "),
        files[0].len(),
        files[1].len()
    );
}

/// Traces written by earlier builds (snapshot layout 1: the hand command accumulated, before
/// the setting existed; world hashes in blake3, before `world_xxh3`) are never regenerated:
/// they must verify with every later build. See `fixtures/legacy/README.md`.
fn legacy_trace_verifies(name: &str) {
    let path = repo_path(&format!("fixtures/legacy/{name}.mcap"));
    let dir = TempDir::new(&format!("legacy-{name}"));
    let run = report(
        dir.path(),
        &[path.to_str().unwrap(), "--out", "r", "--quiet"],
    );
    assert_eq!(
        run.code, 0,
        "fixtures/legacy/{name}.mcap, written by an earlier build, no longer verifies: a change \
         broke reading old traces (never re-mint these files):\n{}{}",
        run.stdout, run.stderr
    );
}

#[test]
fn legacy_world_v1_demo_trace_verifies() {
    legacy_trace_verifies("world-v1-demo-s3");
}

#[test]
fn legacy_world_v1_training_trace_verifies() {
    legacy_trace_verifies("world-v1-train-s-rn");
}

#[test]
fn legacy_blake3_demo_trace_verifies() {
    legacy_trace_verifies("blake3-demo-s2");
}

#[test]
fn legacy_blake3_training_trace_verifies() {
    // Its continued episodes are checked against the blake3 of their start snapshots.
    let bytes = std::fs::read(repo_path("fixtures/legacy/blake3-train-s-rn.mcap")).unwrap();
    let trace = read_trace(&bytes).unwrap();
    assert!(trace
        .episodes
        .iter()
        .any(|e| e.start.continues_episode.is_some()));
    assert!(trace
        .episodes
        .iter()
        .flat_map(|e| &e.steps)
        .all(|s| s.world_hash.len() == 32 && s.world_xxh3.is_empty()));
    legacy_trace_verifies("blake3-train-s-rn");
}
