//! Faults a long run meets on a shared machine: a write that finds no space (a file-size limit
//! stands in for a full disk here: `reports/faults/` mounts a small tmpfs for the real
//! ENOSPC), an output directory that cannot be written, a trace read while another process
//! writes it, a checkpoint damaged on disk, and kills at any moment.

use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use crate::helpers::{
    assert_one_line_error_of, autotelic, fixture, report, tiny_train, Run, TempDir,
};

/// Runs `autotelic args` in `cwd` with every file it writes limited to `limit_bytes` (rounded
/// down to whole KiB): the write that would pass it fails with EFBIG ("File too large"), as
/// a full disk fails with ENOSPC. SIGXFSZ is ignored so that the write returns the error.
fn autotelic_limited(cwd: &Path, limit_bytes: u64, args: &[&str]) -> Run {
    let out = Command::new("bash")
        .arg("-c")
        .arg(format!(
            "trap '' XFSZ; ulimit -f {}; exec \"$0\" \"$@\"",
            limit_bytes / 1024
        ))
        .arg(env!("CARGO_BIN_EXE_autotelic"))
        .args(args)
        .current_dir(cwd)
        .output()
        .expect("bash runs");
    let run = Run {
        code: out.status.code().expect("exited"),
        stdout: String::from_utf8_lossy(&out.stdout).into_owned(),
        stderr: String::from_utf8_lossy(&out.stderr).into_owned(),
    };
    assert!(!run.stderr.contains("panicked"), "{}", run.stderr);
    run
}

fn size(p: &Path) -> u64 {
    std::fs::metadata(p)
        .unwrap_or_else(|e| panic!("{}: {e}", p.display()))
        .len()
}

/// The decoded episodes and metrics of two traces are the same, and so are the two runs'
/// final checkpoints and metrics tables, byte for byte.
fn assert_same_run(dir: &Path, a: &str, b: &str) {
    let ta = autotelic::trace::read_trace_file(dir.join(a).join("trace.mcap")).unwrap();
    let tb = autotelic::trace::read_trace_file(dir.join(b).join("trace.mcap")).unwrap();
    assert!(ta.loss.is_none() && tb.loss.is_none());
    assert_eq!(ta.episodes.len(), tb.episodes.len(), "episode counts");
    assert!(ta.episodes == tb.episodes, "episodes differ");
    assert!(ta.metrics == tb.metrics, "metrics records differ");
    for f in ["checkpoint.safetensors", "metrics.csv", "config.toml"] {
        let (x, y) = (
            std::fs::read(dir.join(a).join(f)).unwrap(),
            std::fs::read(dir.join(b).join(f)).unwrap(),
        );
        assert!(x == y, "{f} differs between {a} and {b}");
    }
}

#[test]
fn a_checkpoint_that_finds_no_space_exits_4_and_the_one_before_resumes() {
    let dir = TempDir::new("fault_checkpoint_space");
    let whole = autotelic(dir.path(), &tiny_train("flat", "3", "1", "whole"));
    assert_eq!(whole.code, 0, "{}", whole.stderr);
    let one = autotelic(dir.path(), &tiny_train("flat", "1", "1", "one"));
    assert_eq!(one.code, 0, "{}", one.stderr);
    let two = autotelic(dir.path(), &tiny_train("flat", "2", "1", "two"));
    assert_eq!(two.code, 0, "{}", two.stderr);
    // The second checkpoint is larger (its buffer holds more episodes): a limit between the
    // two lets the first be written and makes the second fail.
    let (c1, c2) = (
        size(&dir.join("one/checkpoint.safetensors")),
        size(&dir.join("two/checkpoint.safetensors")),
    );
    assert!(c2 > c1 + 4096, "checkpoints of {c1} and {c2} bytes");
    let limit = (c1 + c2) / 2;
    let cut = autotelic_limited(dir.path(), limit, &tiny_train("flat", "3", "1", "cut"));
    assert_one_line_error_of(
        "autotelic",
        &cut,
        4,
        "cut/checkpoint.safetensors.tmp",
        "out of space",
    );
    assert!(
        !dir.join("cut/checkpoint.safetensors.tmp").exists(),
        "a failed checkpoint write removes its partial file"
    );
    // The checkpoint before the fault is kept whole: its checksums hold, after epoch 1.
    let (_, _, done) =
        autotelic::learn::train::checkpoint::peek(&dir.join("cut/checkpoint.safetensors"))
            .expect("the kept checkpoint reads");
    assert_eq!(done, 1, "the kept checkpoint is the first epoch's");
    // The trace holds the second epoch, after the kept checkpoint: it verifies, and the resume
    // drops that epoch and redoes it.
    let verified = report(dir.path(), &["cut/trace.mcap", "--quiet", "--rerun", "off"]);
    assert!(
        verified.code == 0 || verified.code == 3,
        "{}",
        verified.stdout
    );
    assert!(!verified.stdout.contains("DIVERGED"), "{}", verified.stdout);
    let resumed = autotelic(dir.path(), &["train", "--resume", "cut", "--quiet"]);
    assert_eq!(resumed.code, 0, "{}", resumed.stderr);
    assert_same_run(dir.path(), "whole", "cut");
}

/// The report on `trace`, cut by a fault, exits 3 (loss) and verifies at least one episode,
/// every one it has bit-exact.
fn assert_cut_trace_verifies(cwd: &Path, trace: &str) {
    let verified = report(cwd, &[trace, "--rerun", "off"]);
    assert_eq!(verified.code, 3, "a cut trace is loss: {}", verified.stdout);
    assert!(!verified.stdout.contains("DIVERGED"), "{}", verified.stdout);
    let line = verified
        .stdout
        .lines()
        .find(|l| l.starts_with("verified"))
        .unwrap_or_else(|| panic!("a verified line: {}\n{}", verified.stdout, verified.stderr));
    assert!(
        !line.starts_with("verified   0 of"),
        "the episodes before the fault verify: {line}"
    );
}

#[test]
fn a_trace_that_finds_no_space_is_cut_at_an_episode_and_verifies() {
    let dir = TempDir::new("fault_trace_space");
    // The first epoch's trace is about 200 KB and its checkpoint 5 MB: at 96 KiB the trace
    // fails first, inside the first epoch, before any checkpoint.
    let run = autotelic_limited(dir.path(), 96 * 1024, &tiny_train("flat", "2", "1", "run"));
    assert_one_line_error_of("autotelic", &run, 4, "trace.mcap", "out of space");
    assert!(!dir.join("run/checkpoint.safetensors").exists());
    assert_cut_trace_verifies(dir.path(), "run/trace.mcap");
    // Nothing to resume from: said so, with the way on.
    let resumed = autotelic(dir.path(), &["train", "--resume", "run"]);
    assert_one_line_error_of("autotelic", &resumed, 1, "run", "start it again");
}

#[test]
fn a_demo_trace_that_finds_no_space_exits_4_and_what_it_wrote_verifies() {
    let dir = TempDir::new("fault_demo_space");
    let run = autotelic_limited(
        dir.path(),
        40 * 1024,
        &[
            "demo",
            "--class",
            "S2",
            "--episodes",
            "6",
            "--out",
            "d.mcap",
            "--quiet",
        ],
    );
    assert_one_line_error_of("autotelic", &run, 4, "d.mcap", "out of space");
    assert_cut_trace_verifies(dir.path(), "d.mcap");
}

/// A directory on a read-only file system (a tmpfs mounted read-only, as root; else a
/// directory without write permission), unmounted when dropped.
struct ReadOnlyDir {
    path: std::path::PathBuf,
    mounted: bool,
}

impl ReadOnlyDir {
    fn new(at: std::path::PathBuf) -> ReadOnlyDir {
        std::fs::create_dir_all(&at).unwrap();
        let root = Command::new("id")
            .arg("-u")
            .output()
            .map(|o| String::from_utf8_lossy(&o.stdout).trim() == "0")
            .unwrap_or(false);
        if root {
            // Root writes through permission bits: only a read-only mount refuses it.
            let status = Command::new("mount")
                .args(["-t", "tmpfs", "-o", "ro,size=64k", "tmpfs"])
                .arg(&at)
                .status()
                .expect("mount runs");
            assert!(
                status.success(),
                "as root, this test mounts a read-only tmpfs at {}; mount failed",
                at.display()
            );
        } else {
            use std::os::unix::fs::PermissionsExt;
            std::fs::set_permissions(&at, std::fs::Permissions::from_mode(0o555)).unwrap();
        }
        ReadOnlyDir {
            path: at,
            mounted: root,
        }
    }
}

impl Drop for ReadOnlyDir {
    fn drop(&mut self) {
        if self.mounted {
            let _ = Command::new("umount").arg(&self.path).status();
        } else {
            use std::os::unix::fs::PermissionsExt;
            let _ = std::fs::set_permissions(&self.path, std::fs::Permissions::from_mode(0o755));
        }
    }
}

#[test]
fn an_output_directory_that_cannot_be_written_is_refused_before_any_work() {
    let dir = TempDir::new("fault_output_dir");
    let ro = ReadOnlyDir::new(dir.join("ro"));
    let trace = fixture("s2-bottom-up");
    let trace = trace.to_str().unwrap();
    // /proc refuses new directories to root as well: an output that cannot be created.
    let missing = "/proc/autotelic-no-such-dir/out";
    for (out, what) in [("ro/run", "read-only"), (missing, "cannot be created")] {
        let started = Instant::now();
        let run = autotelic(dir.path(), &tiny_train("flat", "1", "1", out));
        assert_one_line_error_of("autotelic", &run, 1, out, "");
        assert!(
            started.elapsed() < Duration::from_secs(20),
            "{what}: refused before training"
        );
        let rep = report(dir.path(), &[trace, "--out", out, "--rerun", "off"]);
        assert_eq!(rep.code, 1, "{what}: {}", rep.stderr);
        assert!(rep.stderr.contains(out), "{what}: {}", rep.stderr);
        assert!(
            !rep.stdout.contains("verified"),
            "{what}: refused before the replay: {}",
            rep.stdout
        );
        let demo = autotelic(
            dir.path(),
            &["demo", "--out", &format!("{out}/d.mcap"), "--quiet"],
        );
        assert_eq!(demo.code, 1, "{what}: {}", demo.stderr);
        assert!(demo.stderr.contains(out), "{what}: {}", demo.stderr);
    }
    assert!(std::fs::read_dir(&ro.path).unwrap().next().is_none());
    let resumed = autotelic(dir.path(), &["train", "--resume", "no-such-run"]);
    assert_one_line_error_of("autotelic", &resumed, 1, "no-such-run", "no such run");
}

/// Starts `autotelic args` in `cwd`, its output discarded.
fn spawn(cwd: &Path, args: &[&str]) -> Child {
    Command::new(env!("CARGO_BIN_EXE_autotelic"))
        .current_dir(cwd)
        .args(args)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap()
}

/// Waits until `cond` holds, polling every millisecond, for at most a minute.
fn wait_for(what: &str, mut cond: impl FnMut() -> bool) {
    let started = Instant::now();
    while !cond() {
        assert!(
            started.elapsed() < Duration::from_secs(60),
            "waited for {what}"
        );
        std::thread::sleep(Duration::from_millis(1));
    }
}

/// The rows of a run's `metrics.csv` (epochs done), 0 before it exists.
fn epochs_done(run: &Path) -> usize {
    std::fs::read_to_string(run.join("metrics.csv"))
        .map(|t| t.lines().count().saturating_sub(1))
        .unwrap_or(0)
}

#[test]
fn a_report_on_a_trace_still_being_written_verifies_what_is_there_and_exits_3() {
    let dir = TempDir::new("fault_being_written");
    let mut child = spawn(dir.path(), &tiny_train("rn", "400", "1", "run"));
    wait_for("two epochs", || epochs_done(&dir.join("run")) >= 2);
    let rep = report(dir.path(), &["run/trace.mcap", "--rerun", "off"]);
    // A second run into the same directory is refused while the first writes it, and so is
    // a resume of it.
    let second = autotelic(dir.path(), &tiny_train("rn", "1", "1", "run"));
    let resume = autotelic(dir.path(), &["train", "--resume", "run"]);
    let still_running = child.try_wait().unwrap().is_none();
    child.kill().unwrap();
    child.wait().unwrap();
    assert!(
        still_running,
        "the run ended before the report; make it longer"
    );
    assert_eq!(rep.code, 3, "{}\n{}", rep.stdout, rep.stderr);
    assert!(
        rep.stdout
            .contains("being written  another process is still writing this file"),
        "{}",
        rep.stdout
    );
    assert!(!rep.stdout.contains("DIVERGED"), "{}", rep.stdout);
    assert!(!rep.stdout.contains("verified   0 of"), "{}", rep.stdout);
    assert!(
        rep.stderr
            .contains("another process is still writing the file"),
        "{}",
        rep.stderr
    );
    assert_one_line_error_of("autotelic", &second, 1, "run/trace.mcap", "another process");
    assert_one_line_error_of("autotelic", &resume, 1, "run/trace.mcap", "another process");
    // Once the writer is gone (killed), the same file is a cut trace, not one being written.
    let after = report(dir.path(), &["run/trace.mcap", "--rerun", "off"]);
    assert!(!after.stdout.contains("being written"), "{}", after.stdout);
}

#[test]
fn resume_refuses_a_checkpoint_damaged_on_disk() {
    let dir = TempDir::new("fault_damaged_checkpoint");
    let run = autotelic(dir.path(), &tiny_train("flat", "1", "1", "run"));
    assert_eq!(run.code, 0, "{}", run.stderr);
    let path = dir.join("run/checkpoint.safetensors");
    let good = std::fs::read(&path).unwrap();
    let header_len = u64::from_le_bytes(good[..8].try_into().unwrap()) as usize;
    let trace_before = std::fs::read(dir.join("run/trace.mcap")).unwrap();
    let flip = |at: usize| {
        let mut b = good.clone();
        b[at] ^= 0x01;
        b
    };
    // A character of the state document: inside its recorded configuration.
    let in_document = good[8..8 + header_len]
        .windows(11)
        .position(|w| w == b"config_toml")
        .expect("the state document records the config")
        + 8
        + 40;
    let cases: Vec<(&str, Vec<u8>, &str)> = vec![
        ("a byte of the state document", flip(in_document), "damaged"),
        // A digit of the tensor table (an offset, a shape).
        ("a byte of the tensor table", flip(8 + header_len - 40), ""),
        (
            "a byte of the networks",
            flip(8 + header_len + 1000),
            "damaged",
        ),
        ("the last byte", flip(good.len() - 1), "damaged"),
        ("cut in half", good[..good.len() / 2].to_vec(), "cut short"),
        ("cut to 4 bytes", good[..4].to_vec(), "cut short"),
    ];
    for (what, bytes, says) in cases {
        std::fs::write(&path, &bytes).unwrap();
        let resumed = autotelic(dir.path(), &["train", "--resume", "run", "--epochs", "2"]);
        assert_one_line_error_of("autotelic", &resumed, 1, "checkpoint.safetensors", says);
        assert!(
            std::fs::read(dir.join("run/trace.mcap")).unwrap() == trace_before,
            "{what}: the refused resume left the trace as it was"
        );
        assert!(
            std::fs::read(&path).unwrap() == bytes,
            "{what}: the refused resume left the checkpoint as it was"
        );
    }
    std::fs::write(&path, &good).unwrap();
    let resumed = autotelic(
        dir.path(),
        &["train", "--resume", "run", "--epochs", "2", "--quiet"],
    );
    assert_eq!(
        resumed.code, 0,
        "the undamaged checkpoint resumes: {}",
        resumed.stderr
    );
}

#[test]
fn three_kills_and_resumes_give_the_bytes_of_a_run_never_killed() {
    let dir = TempDir::new("fault_kill_storm");
    let epochs = "6";
    let whole = autotelic(dir.path(), &tiny_train("rn", epochs, "1", "whole"));
    assert_eq!(whole.code, 0, "{}", whole.stderr);
    let run = dir.join("run");
    let start = tiny_train("rn", epochs, "1", "run");
    let resume = ["train", "--resume", "run", "--quiet"];
    // Kill 1: during the first epoch, before any checkpoint (the run starts again).
    let mut child = spawn(dir.path(), &start);
    wait_for("the trace", || {
        std::fs::metadata(run.join("trace.mcap")).is_ok_and(|m| m.len() > 0)
    });
    let kills = [
        // Kill 2: in the epoch after the first checkpoint (the run resumes from it).
        |run: &Path| run.join("checkpoint.safetensors").exists() && epochs_done(run) >= 1,
        // Kill 3: a few epochs on, after a resume.
        |run: &Path| epochs_done(run) >= 3,
    ];
    assert!(
        child.try_wait().unwrap().is_none(),
        "kill 1 found the run running"
    );
    child.kill().unwrap();
    child.wait().unwrap();
    assert!(!run.join("checkpoint.safetensors").exists());
    for (k, at) in kills.iter().enumerate() {
        let args: &[&str] = if run.join("checkpoint.safetensors").exists() {
            &resume
        } else {
            &start
        };
        let mut child = spawn(dir.path(), args);
        wait_for("the moment of the kill", || at(&run));
        assert!(
            child.try_wait().unwrap().is_none(),
            "kill {} found the run running",
            k + 2
        );
        child.kill().unwrap();
        child.wait().unwrap();
    }
    let last = autotelic(dir.path(), &resume);
    assert_eq!(last.code, 0, "{}", last.stderr);
    assert_same_run(dir.path(), "whole", "run");
}
