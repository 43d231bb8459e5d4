//! The `mpi` feature under a real launcher (`mpirun -n 2 --oversubscribe`, root allowed as CI
//! runs): ranks give the bytes of threads, a resume under MPI continues bit for bit and
//! refuses another process count, and a rank that dies or fails stops the whole job with the
//! trace written so far verifying and resuming.

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use crate::helpers::{
    assert_killed_runs_trace_verifies, autotelic, report, tiny_train as tiny, Run, TempDir,
};

/// Longest any of these jobs may take before the test calls it a hang.
const JOB_LIMIT: Duration = Duration::from_secs(240);

fn mpirun_command(cwd: &Path, ranks: usize, args: &[&str]) -> Command {
    let mut c = Command::new("mpirun");
    c.args([
        "-n",
        &ranks.to_string(),
        "--oversubscribe",
        "--bind-to",
        "none",
    ])
    .arg(env!("CARGO_BIN_EXE_autotelic"))
    .args(args)
    .current_dir(cwd)
    .env("OMPI_ALLOW_RUN_AS_ROOT", "1")
    .env("OMPI_ALLOW_RUN_AS_ROOT_CONFIRM", "1")
    // A marker to find this job's ranks by (the dead-rank test).
    .env("AUTOTELIC_TEST_JOB", cwd);
    c
}

/// Runs `autotelic ARGS` on `ranks` MPI ranks in `cwd`, failing the test after
/// [`JOB_LIMIT`].
fn mpirun(cwd: &Path, ranks: usize, args: &[&str]) -> Run {
    let child = mpirun_command(cwd, ranks, args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("mpirun runs (install openmpi-bin)");
    wait_with_limit(child)
}

fn wait_with_limit(mut child: std::process::Child) -> Run {
    let started = Instant::now();
    loop {
        if child.try_wait().expect("wait for mpirun").is_some() {
            break;
        }
        if started.elapsed() > JOB_LIMIT {
            let _ = child.kill();
            panic!("mpirun did not finish in {JOB_LIMIT:?}: a rank hangs");
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    let out = child.wait_with_output().expect("mpirun's output");
    let run = Run {
        code: out.status.code().unwrap_or(-1),
        stdout: String::from_utf8_lossy(&out.stdout).into_owned(),
        stderr: String::from_utf8_lossy(&out.stderr).into_owned(),
    };
    assert!(
        !run.stderr.contains("panicked") && !run.stdout.contains("panicked"),
        "a rank panicked:\n{}",
        run.stderr
    );
    run
}

/// The checkpoint's tensors and its state document without the two entries that say how
/// the run was split (the config's `workers` and `processes`), and without the `checksum`
/// tensor, the hash of that document (the document's hash of the tensors stays in).
fn checkpoint_state(path: &Path) -> (Vec<(String, Vec<u8>)>, serde_json::Value) {
    let bytes = std::fs::read(path).unwrap();
    let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    let mut tensors: Vec<(String, Vec<u8>)> = st
        .tensors()
        .into_iter()
        .filter(|(name, _)| name != "checksum")
        .map(|(name, t)| (name, t.data().to_vec()))
        .collect();
    tensors.sort();
    let (_, meta) = safetensors::SafeTensors::read_metadata(&bytes).unwrap();
    let json = &meta.metadata().as_ref().unwrap()["autotelic"];
    let mut doc: serde_json::Value = serde_json::from_str(json).unwrap();
    let obj = doc.as_object_mut().unwrap();
    let config: String = obj["config_toml"].as_str().unwrap().to_string();
    let config: String = config
        .lines()
        .filter(|l| !l.starts_with("workers ="))
        .collect::<Vec<_>>()
        .join("\n");
    obj.insert("config_toml".into(), config.into());
    obj.remove("processes");
    (tensors, doc)
}

fn assert_same_run(dir: &TempDir, a: &str, b: &str) {
    let ta = autotelic::trace::read_trace_file(dir.join(a).join("trace.mcap")).unwrap();
    let tb = autotelic::trace::read_trace_file(dir.join(b).join("trace.mcap")).unwrap();
    assert!(ta.loss.is_none() && tb.loss.is_none());
    assert!(!ta.episodes.is_empty());
    assert!(ta.episodes == tb.episodes, "{a} and {b}: episodes differ");
    assert!(ta.metrics == tb.metrics, "{a} and {b}: metrics differ");
    assert_eq!(ta.header.seeds, tb.header.seeds, "{a} and {b}: seeds");
    assert_eq!(
        std::fs::read(dir.join(a).join("metrics.csv")).unwrap(),
        std::fs::read(dir.join(b).join("metrics.csv")).unwrap(),
        "{a} and {b}: metrics.csv"
    );
    let (ca, cb) = (
        checkpoint_state(&dir.join(a).join("checkpoint.safetensors")),
        checkpoint_state(&dir.join(b).join("checkpoint.safetensors")),
    );
    assert!(ca.0 == cb.0, "{a} and {b}: checkpoint tensors differ");
    assert_eq!(ca.1, cb.1, "{a} and {b}: checkpoint state");
}

#[test]
fn two_ranks_give_the_bytes_of_two_worker_threads() {
    let dir = TempDir::new("mpi_equal");
    for (arch, ranks_out, one_out) in [("rn", "rn-ranks", "rn-one"), ("gn", "gn-ranks", "gn-one")] {
        let ranks = mpirun(dir.path(), 2, &tiny(arch, "2", "1", ranks_out));
        assert_eq!(ranks.code, 0, "{}\n{}", ranks.stdout, ranks.stderr);
        let one = autotelic(dir.path(), &tiny(arch, "2", "2", one_out));
        assert_eq!(one.code, 0, "{}", one.stderr);
        assert_same_run(&dir, ranks_out, one_out);
        let header = autotelic::trace::read_trace_file(dir.join(ranks_out).join("trace.mcap"))
            .unwrap()
            .header;
        assert_eq!(header.processes, Some(2));
        assert_eq!(header.workers_per_process, Some(1));
        assert!(header.mpi_library.contains("MPI"), "{}", header.mpi_library);
        let rep = format!("{ranks_out}-report");
        let verified = report(
            dir.path(),
            &[&format!("{ranks_out}/trace.mcap"), "--quiet", "--out", &rep],
        );
        assert_eq!(verified.code, 0, "{}", verified.stdout);
        let md = std::fs::read_to_string(dir.join(&rep).join("report.md")).unwrap();
        assert!(
            md.contains("- trained on: 2 processes x 1 worker (MPI: "),
            "the report says how the run was split:\n{md}"
        );
    }
}

#[test]
fn a_run_resumed_under_mpi_continues_bit_for_bit_and_needs_its_process_count() {
    let dir = TempDir::new("mpi_resume");
    let whole = mpirun(dir.path(), 2, &tiny("rn", "2", "1", "whole"));
    assert_eq!(whole.code, 0, "{}", whole.stderr);
    let first = mpirun(dir.path(), 2, &tiny("rn", "1", "1", "split"));
    assert_eq!(first.code, 0, "{}", first.stderr);
    // One process cannot continue a run of two: refused before any work.
    let alone = autotelic(
        dir.path(),
        &["train", "--resume", "split", "--epochs", "2", "--quiet"],
    );
    assert_eq!(alone.code, 1, "{}", alone.stderr);
    assert!(
        alone.stderr.contains("split/checkpoint.safetensors")
            && alone.stderr.contains("2 processes")
            && alone
                .stderr
                .contains("mpirun -n 2 autotelic train --resume split"),
        "{}",
        alone.stderr
    );
    let rest = mpirun(
        dir.path(),
        2,
        &["train", "--resume", "split", "--epochs", "2", "--quiet"],
    );
    assert_eq!(rest.code, 0, "{}", rest.stderr);
    let (a, b) = (
        std::fs::read(dir.join("whole/checkpoint.safetensors")).unwrap(),
        std::fs::read(dir.join("split/checkpoint.safetensors")).unwrap(),
    );
    assert!(a == b, "the resumed run's final checkpoint differs");
    let ta = autotelic::trace::read_trace_file(dir.join("whole/trace.mcap")).unwrap();
    let tb = autotelic::trace::read_trace_file(dir.join("split/trace.mcap")).unwrap();
    assert!(ta.episodes == tb.episodes && ta.metrics == tb.metrics);
}

/// The pids of the processes started with `AUTOTELIC_TEST_JOB=job` as MPI rank `rank`.
fn ranks_of(job: &Path, rank: usize) -> Vec<u32> {
    let mark = format!("AUTOTELIC_TEST_JOB={}", job.display());
    let want = format!("OMPI_COMM_WORLD_RANK={rank}");
    let mut pids = Vec::new();
    for entry in std::fs::read_dir("/proc").unwrap().flatten() {
        let Some(pid) = entry
            .file_name()
            .to_str()
            .and_then(|s| s.parse::<u32>().ok())
        else {
            continue;
        };
        let Ok(env) = std::fs::read(entry.path().join("environ")) else {
            continue;
        };
        let vars: Vec<&[u8]> = env.split(|&b| b == 0).collect();
        if vars.contains(&mark.as_bytes()) && vars.contains(&want.as_bytes()) {
            pids.push(pid);
        }
    }
    pids
}

#[test]
fn a_rank_that_dies_stops_the_job_naming_it_and_the_trace_verifies_and_resumes() {
    let dir = TempDir::new("mpi_dead_rank");
    let child = mpirun_command(dir.path(), 2, &tiny("rn", "60", "1", "run"))
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("mpirun runs");
    // After two epochs (two checkpoints), rank 1 is killed without warning.
    let started = Instant::now();
    let csv = dir.join("run/metrics.csv");
    while std::fs::read_to_string(&csv).map_or(0, |s| s.lines().count()) < 3 {
        assert!(
            started.elapsed() < JOB_LIMIT,
            "the run never finished two epochs"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    let victims = ranks_of(dir.path(), 1);
    assert_eq!(victims.len(), 1, "one process is rank 1: {victims:?}");
    let killed = Command::new("kill")
        .args(["-9", &victims[0].to_string()])
        .status()
        .unwrap();
    assert!(killed.success());
    let run = wait_with_limit(child);
    assert_ne!(run.code, 0, "the job goes on without rank 1");
    assert!(
        run.stderr.contains("rank 1"),
        "the launcher names the dead rank: {}",
        run.stderr
    );
    assert!(ranks_of(dir.path(), 0).is_empty(), "rank 0 was stopped too");
    assert_killed_runs_trace_verifies(dir.path(), "run/trace.mcap");
    let resumed = mpirun(
        dir.path(),
        2,
        &["train", "--resume", "run", "--epochs", "4", "--quiet"],
    );
    assert_eq!(resumed.code, 0, "{}", resumed.stderr);
    let after = report(dir.path(), &["run/trace.mcap", "--quiet"]);
    assert_eq!(after.code, 0, "{}", after.stdout);
}

#[test]
fn a_rank_that_fails_stops_the_job_with_its_error_and_exit_code() {
    let dir = TempDir::new("mpi_failing_rank");
    // Rank 0 cannot create the run directory (a file is in the way); rank 1 is already
    // waiting for it in the first collective call.
    std::fs::write(dir.join("blocked"), b"a file").unwrap();
    let run = mpirun(dir.path(), 2, &tiny("rn", "1", "1", "blocked/run"));
    assert_eq!(run.code, 1, "{}\n{}", run.stdout, run.stderr);
    assert!(
        run.stderr.contains("autotelic (rank 0 of 2): ") && run.stderr.contains("blocked"),
        "{}",
        run.stderr
    );
}
