//! Shared pieces: scratch directories, running the binaries, making and editing traces.

use std::ffi::OsStr;
use std::io::Cursor;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::OnceLock;

use autotelic::trace::{read_trace, Trace, TraceWriter};

/// A fresh directory under the system's temporary directory, named after the test and the
/// process, removed when dropped (kept when the test panics, to look at).
pub struct TempDir {
    path: PathBuf,
}

impl TempDir {
    pub fn new(test_name: &str) -> TempDir {
        static COUNTER: AtomicUsize = AtomicUsize::new(0);
        let n = COUNTER.fetch_add(1, Ordering::Relaxed);
        let path = std::env::temp_dir().join(format!(
            "autotelic-it-{test_name}-{}-{n}",
            std::process::id()
        ));
        let _ = std::fs::remove_dir_all(&path);
        std::fs::create_dir_all(&path).expect("create a scratch directory");
        TempDir { path }
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    pub fn join(&self, p: impl AsRef<Path>) -> PathBuf {
        self.path.join(p)
    }

    /// Writes `bytes` to `name` in the directory and returns the path.
    pub fn write(&self, name: &str, bytes: &[u8]) -> PathBuf {
        let p = self.join(name);
        std::fs::write(&p, bytes).expect("write a scratch file");
        p
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        if std::thread::panicking() {
            eprintln!("keeping {} for inspection", self.path.display());
        } else {
            let _ = std::fs::remove_dir_all(&self.path);
        }
    }
}

/// What a binary did.
#[derive(Debug)]
pub struct Run {
    pub code: i32,
    pub stdout: String,
    pub stderr: String,
}

fn run<S: AsRef<OsStr> + std::fmt::Debug>(bin: &str, cwd: &Path, args: &[S]) -> Run {
    let out = Command::new(bin)
        .args(args)
        .current_dir(cwd)
        .output()
        .unwrap_or_else(|e| panic!("cannot run {bin}: {e}"));
    let run = Run {
        code: out
            .status
            .code()
            .expect("the binary exited (not killed by a signal)"),
        stdout: String::from_utf8_lossy(&out.stdout).into_owned(),
        stderr: String::from_utf8_lossy(&out.stderr).into_owned(),
    };
    assert!(
        !run.stderr.contains("panicked") && !run.stdout.contains("panicked"),
        "{bin} {args:?} panicked:\n{}",
        run.stderr
    );
    run
}

/// Runs `autotelic` in `cwd`.
pub fn autotelic(cwd: &Path, args: &[&str]) -> Run {
    run(env!("CARGO_BIN_EXE_autotelic"), cwd, args)
}

/// Runs `autotelic` in `cwd` with arguments that need not be UTF-8.
pub fn autotelic_os(cwd: &Path, args: &[&OsStr]) -> Run {
    run(env!("CARGO_BIN_EXE_autotelic"), cwd, args)
}

/// Runs `autotelic-report` in `cwd` with arguments that need not be UTF-8.
pub fn report_os(cwd: &Path, args: &[&OsStr]) -> Run {
    run(env!("CARGO_BIN_EXE_autotelic-report"), cwd, args)
}

/// Runs `autotelic-report` in `cwd`.
pub fn report(cwd: &Path, args: &[&str]) -> Run {
    run(env!("CARGO_BIN_EXE_autotelic-report"), cwd, args)
}

/// `autotelic train` arguments of a tiny 3-block run of `arch`: `epochs` epochs of 2 cycles of
/// 2 updates, `workers` workers (per process), into `out`, quiet.
pub fn tiny_train<'a>(
    arch: &'a str,
    epochs: &'a str,
    workers: &'a str,
    out: &'a str,
) -> Vec<&'a str> {
    vec![
        "train",
        "--arch",
        arch,
        "--n-blocks",
        "3",
        "--epochs",
        epochs,
        "--cycles",
        "2",
        "--updates",
        "2",
        "--eval-goals",
        "1",
        "--workers",
        workers,
        "--out",
        out,
        "--quiet",
    ]
}

/// Asserts that the trace at `trace` (relative to `cwd`), left by a killed run, verifies:
/// whole (exit 0) or cut (exit 3), every episode in it bit-exact.
pub fn assert_killed_runs_trace_verifies(cwd: &Path, trace: &str) {
    let verified = report(cwd, &[trace, "--quiet"]);
    assert!(
        verified.code == 0 || verified.code == 3,
        "code {}: {}",
        verified.code,
        verified.stdout
    );
    assert!(!verified.stdout.contains("DIVERGED"), "{}", verified.stdout);
    if verified.code == 3 {
        // A cut trace says so on standard error, in one line naming it.
        assert_one_line_error(&verified, 3, trace, "data loss");
    }
}

/// Asserts exit code `code` and a one-line stderr that names `file` and says `problem`.
pub fn assert_one_line_error(run: &Run, code: i32, file: &str, problem: &str) {
    assert_one_line_error_of("autotelic-report", run, code, file, problem)
}

/// As [`assert_one_line_error`], for the program `program`.
pub fn assert_one_line_error_of(program: &str, run: &Run, code: i32, file: &str, problem: &str) {
    assert_eq!(run.code, code, "exit code; stderr:\n{}", run.stderr);
    let lines: Vec<&str> = run.stderr.lines().collect();
    assert_eq!(
        lines.len(),
        1,
        "stderr should be one line, got:\n{}",
        run.stderr
    );
    let line = lines[0];
    assert!(
        line.starts_with(&format!("{program}: ")),
        "stderr should start with the program name: {line}"
    );
    assert!(line.contains(file), "stderr should name {file}: {line}");
    assert!(
        line.to_lowercase().contains(&problem.to_lowercase()),
        "stderr should say {problem:?}: {line}"
    );
}

/// The command that makes the shared trace, run in a scratch directory.
pub const DEMO_ARGS: [&str; 10] = [
    "demo",
    "--class",
    "S2",
    "--episodes",
    "3",
    "--seed",
    "1",
    "--out",
    "t.mcap",
    "--quiet",
];

/// The bytes of `autotelic demo --class S2 --episodes 3 --seed 1` (three episodes, one chunk
/// each), made once per test process.
pub fn demo_trace() -> &'static [u8] {
    static BYTES: OnceLock<Vec<u8>> = OnceLock::new();
    BYTES.get_or_init(|| {
        let dir = TempDir::new("shared-demo");
        let run = autotelic(dir.path(), &DEMO_ARGS);
        assert_eq!(run.code, 0, "demo failed:\n{}", run.stderr);
        std::fs::read(dir.join("t.mcap")).expect("the demo wrote its trace")
    })
}

/// (start, end) byte offsets of every chunk record of a complete file, from its chunk indexes.
pub fn chunk_spans(bytes: &[u8]) -> Vec<(usize, usize)> {
    let summary = mcap::Summary::read(bytes)
        .expect("a readable summary")
        .expect("a summary section");
    let mut spans: Vec<(usize, usize)> = summary
        .chunk_indexes
        .iter()
        .map(|c| {
            let start = c.chunk_start_offset as usize;
            (start, start + c.chunk_length as usize)
        })
        .collect();
    spans.sort();
    spans
}

/// Writes a decoded trace back with [`TraceWriter`].
pub fn write_trace(trace: &Trace) -> Vec<u8> {
    let mut w = TraceWriter::new(Cursor::new(Vec::new())).expect("a writer");
    w.write_header(&trace.header).expect("header");
    for ep in &trace.episodes {
        w.start_episode(&ep.start).expect("start");
        for s in &ep.steps {
            w.step(s).expect("step");
        }
        if let Some(end) = &ep.end {
            w.end_episode(end).expect("end");
        }
    }
    for m in &trace.metrics {
        w.write_metrics(m).expect("metrics");
    }
    w.finish().expect("finish").into_inner()
}

/// The episode and step whose recorded action [`altered_trace`] changes.
pub const ALTERED_EPISODE: usize = 1;
pub const ALTERED_STEP: usize = 37;

/// The shared trace with one recorded action value changed: `action[0]` of episode 1, step 37,
/// moved so that the hand target certainly changes (the world clips actions to [-1, 1] and the
/// target to the workspace, so a small nudge could be clipped away).
pub fn altered_trace() -> Vec<u8> {
    let mut trace = read_trace(demo_trace()).expect("the demo trace reads");
    let ep = &mut trace.episodes[ALTERED_EPISODE];
    assert_eq!(ep.start.episode_id, ALTERED_EPISODE as u64);
    // Grip x before the altered step: at step 36's observation, index 0.
    let grip_x = ep.steps[ALTERED_STEP - 1].observation[0];
    let step = &mut ep.steps[ALTERED_STEP];
    let old = step.action[0];
    step.action[0] = if old > 0.0 {
        -1.0
    } else if old < 0.0 {
        1.0
    } else {
        // Zero: push away from the nearer workspace bound.
        let cfg = autotelic::sim::world::WorldConfig::default();
        let mid = 0.5 * (cfg.workspace_min_m[0] + cfg.workspace_max_m[0]);
        if grip_x > mid {
            -1.0
        } else {
            1.0
        }
    };
    write_trace(&trace)
}

/// Parses `dir/summary.json`.
pub fn summary_json(dir: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(dir.join("summary.json")).expect("summary.json exists");
    serde_json::from_str(&text).expect("summary.json is JSON")
}

/// The committed fixture `fixtures/<name>.mcap`.
pub fn fixture(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(format!("fixtures/{name}.mcap"))
}

/// Flips one byte of `bytes` inside the last chunk's record, at the first position past the
/// chunk's fixed header fields where the reader's error satisfies `want`; the position depends
/// on the data, so it is searched for rather than fixed.
pub fn flip_in_last_chunk(
    bytes: &[u8],
    want: impl Fn(&autotelic::trace::TraceError) -> bool,
) -> Option<Vec<u8>> {
    let (start, end) = *chunk_spans(bytes).last().unwrap();
    (start + 40..end).find_map(|pos| {
        let mut damaged = bytes.to_vec();
        damaged[pos] ^= 0x20;
        match read_trace(&damaged) {
            Err(e) if want(&e) => Some(damaged),
            _ => None,
        }
    })
}
