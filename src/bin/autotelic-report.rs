//! `autotelic-report`: verifies traces by re-simulating every episode bit for bit, and
//! `autotelic-report diagnose` finds the seeds that part from the others, and
//! `autotelic-report compare` compares runs already verified, from their run files. Each is a small
//! function over a library call in `autotelic::app`; `main` alone turns the result into the
//! exit code (0 all verified, 1 error, 2 usage, 3 divergence or data loss) through
//! `app::exit_code`.

use std::path::PathBuf;
use std::process::ExitCode;

use autotelic::app::console::{self, Console};
use autotelic::app::diagnose::DiagnoseOptions;
use autotelic::app::report::{CompareOptions, ReportOptions};
use autotelic::app::{self, Completion, Error};
use autotelic::output::viz::rrd::RerunTarget;
use clap::{Args, Parser, Subcommand};

/// The names every error line starts with.
const REPORT: &str = "autotelic-report";
const DIAGNOSE: &str = "autotelic-report diagnose";
const COMPARE: &str = "autotelic-report compare";

#[derive(Parser)]
#[command(
    name = "autotelic-report",
    version,
    args_conflicts_with_subcommands = true,
    subcommand_negates_reqs = true,
    about = "Verify an autotelic trace by re-simulating every episode bit for bit.",
    long_about = "Verify an autotelic trace by re-simulating every episode bit for bit.\n\n\
    Reads TRACE (an MCAP file written by `autotelic`), checks every chunk, data-section and summary CRC,\n\
    rebuilds each episode's world from its start record, replays the recorded actions, and compares at\n\
    every step the world-state hash, the observation bits, the recomputed achieved goal and the reward.\n\
    Success per class is recomputed from the replayed states and set against the recorded one, and\n\
    every verified failed episode is given a kind (top-first-carry, knocked-off-table, swept-off-table,\n\
    never-grasped, reached-then-undone, one-predicate-short, goal-blocks-untouched, held-at-end,\n\
    stack-not-built, unwanted-stack, arrangement-off, blocks-not-placed, other) by rules on the\n\
    replayed states, which the summary prints. A training trace is also checked for health (non-finite\n\
    values, Q above the largest return, a growing critic loss, collapsed entropy, success at a random\n\
    policy's level, blocks swept off the table, stacks never seen in the training episodes;\n\
    each rule names the epoch where it first fires), the random policy simulated here on the trace's\n\
    world, and its training signals are plotted. Per class, the summary gives the shares of verified episodes\n\
    that lifted a block and that had a block on another at some step: the experience hindsight\n\
    relabelling can turn into stack goals.\n\n\
    Writes to OUT (default reports/<trace stem>): index.html (self-contained) and report.md, summary.json,\n\
    run.json (what a comparison needs, for `autotelic-report compare`), episodes.csv, the per-epoch table epochs.csv and epochs.parquet, and plots/ (success per epoch and\n\
    class, the curriculum, failure counts; SVG and PNG), and failures.rrd: up to --rerun-cases failed\n\
    episodes per kind for the rerun viewer (`rerun OUT/failures.rrd`), one tab each with the 3-D world,\n\
    the goal's target configuration, the goal predicates and reward over the steps and the classification\n\
    in a text log; --rerun connect or --rerun spawn streams them to a live viewer instead. Given several traces, also compares the runs\n\
    (reports/comparison/ by default): comparison.json, the classes, global, final, window and transfer\n\
    tables (CSV and Parquet) and plots/ with mean +- std bands over seeds and a star where an agent differs from\n\
    --reference (p < 0.05).\n\n\
    `autotelic-report diagnose TRACE...` finds the seeds that part from the others, and\n\
    `autotelic-report compare REPORT...` compares runs already verified, from their run.json files,\n\
    without re-simulating them (see their --help).\n\n\
    Exit codes:\n  0  every episode verified bit-exact, nothing lost\n  1  error: the file is missing, unreadable, not an autotelic trace (or run file), or of an unknown format version\n  2  usage error\n  3  divergence or data loss: a replay parted from the recording, the file was cut short\n     (the episodes before the cut are still verified and reported), a CRC failed, or a chunk\n     does not decompress (damaged bytes)\n  A trace that ends in exit 1 or 3 says why in one line on standard error, --quiet or not."
)]
struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
    /// The traces to verify. With several, each is verified in turn and the runs are then
    /// compared: per agent (architecture, goal kind, scenario), epoch and class, mean +- std of
    /// the replayed success over seeds, and Welch's t-test of each agent against --reference.
    #[arg(required = true)]
    traces: Vec<PathBuf>,
    /// Directory for summary.json and episodes.csv (one trace only; with several, each trace's
    /// report goes to reports/<trace stem> and the comparison to this directory).
    #[arg(long)]
    out: Option<PathBuf>,
    #[command(flatten)]
    comparison: ComparisonArgs,
    #[command(flatten)]
    shared: Shared,
    /// Failure cases sent to rerun per failure kind: evaluation episodes first, then the
    /// latest epochs, then the smallest episode ids.
    #[arg(long, default_value_t = 4)]
    rerun_cases: usize,
}

/// The options the report and `diagnose` share.
#[derive(Args)]
struct Shared {
    /// Episodes replayed in parallel (default: all cores). The result does not depend on it.
    #[arg(long)]
    jobs: Option<usize>,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
    /// Where the scenes go in rerun: `file [PATH]` (the default: OUT/failures.rrd for the
    /// report's failure cases, OUT/diagnosis.rrd for diagnose's side-by-sides), `connect
    /// [ADDR]` (a running viewer; ADDR is host:port or a rerun+http:// URL, default
    /// 127.0.0.1:9876), `spawn` (starts `rerun` from the PATH), or `off`. Give it after the
    /// traces, or as --rerun=MODE.
    #[arg(long, num_args = 1..=2, value_names = ["MODE", "ADDR"])]
    rerun: Vec<String>,
}

#[derive(Subcommand)]
enum Command {
    /// Find the seeds whose success curves fall outside the others', and where they part.
    #[command(
        long_about = "Find the seeds whose success curves fall outside the others', and where they part.\n\n\
    Verifies every trace (as autotelic-report does, writing each trace's report), groups the runs by\n\
    agent, and for every agent with at least 3 seeds finds each seed that parts from the others: the\n\
    first evaluation epoch from which its last-step success in some class stays outside the other\n\
    seeds' (|x - mean| >= max(0.25, 2 std), two evaluations running), the classes, its first failed\n\
    episodes there with their failure kinds, the other seeds' failure kinds, and a succeeding episode\n\
    of another seed to set beside it (one with the same goal when there is one). For each such seed it\n\
    ranks the signals that part with it, from that epoch on: the training signals (losses, Q, entropy,\n\
    alpha, gradient norms, off-table share, curriculum probabilities) and the share of evaluation\n\
    episodes failing by each failure kind, scored by the gap in units of the other seeds' std.\n\n\
    With one or two seeds, --reference-run TRACE (repeatable; a healthy run, of any agent) takes the\n\
    other seeds' place: every seed is compared against the reference, its departure in success if\n\
    there is one, and its signals either way.\n\n\
    Writes OUT/diagnosis.json, OUT/diagnosis.txt and OUT/diagnosis.rrd (default OUT: reports/diagnosis):\n\
    for rerun, one tab per departing seed with its first failed episode and the other seed's success\n\
    side by side (3-D world, goal predicates and reward, text log with the ranked signals; see --rerun).\n\
    Exit codes as autotelic-report."
    )]
    Diagnose(DiagnoseArgs),
    /// Compare runs already verified, from their reports' run.json files (no re-simulation).
    #[command(
        long_about = "Compare runs already verified, from their reports' run.json files (no re-simulation).\n\n\
    Every report of a trace (`autotelic-report TRACE`) writes OUT/run.json: the run's agent and seed, per\n\
    evaluated epoch and class the verified evaluation episodes and their last-step successes, and the\n\
    trace it came from by name, length and BLAKE3, with whether every episode verified. This compares\n\
    such runs as `autotelic-report TRACE...` compares traces, writing the same files to OUT\n\
    (comparison.json, the classes, global, final, window and transfer tables, plots/): for runs verified\n\
    apart, one cluster job or one machine per run, whose traces need not be kept together. Each REPORT\n\
    is a report directory or a run.json file. Two files of one agent and seed are refused.\n\n\
    Exit codes: 0 every run verified, 1 a run file missing or unreadable (the others are compared),\n\
    2 usage, 3 a run file that says its trace diverged or lost data, such as a trace cut by a time\n\
    budget (its verified episodes are compared)."
    )]
    Compare(CompareArgs),
}

#[derive(Args)]
struct CompareArgs {
    /// Report directories (holding run.json) or run.json files.
    #[arg(required = true, value_name = "REPORT")]
    reports: Vec<PathBuf>,
    /// Directory for the comparison.
    #[arg(long, default_value = "reports/comparison")]
    out: PathBuf,
    #[command(flatten)]
    comparison: ComparisonArgs,
}

/// How runs are compared: the report of several traces and `compare` share these.
#[derive(Args)]
struct ComparisonArgs {
    /// Reference agent of the comparison's t-tests: a whole agent name ("S-RN paper", a
    /// labelled run), or an architecture ("gn": the first agent of it).
    #[arg(long, default_value = "gn")]
    reference: String,
    /// The comparison's window: each seed's success averaged over its own last N evaluated
    /// epochs, per class and global, mean +- std over seeds, tested against --reference
    /// (window.csv; steadier than one final evaluation).
    #[arg(long, value_name = "N", default_value_t = 10, value_parser = clap::value_parser!(u32).range(1..))]
    window_evals: u32,
    /// End the window at this epoch: each seed's last --window-evals evaluations at or before
    /// it, so runs that reached different epochs in their time budget compare at equal
    /// epochs (default: each seed's own last evaluations, equal time).
    #[arg(long, value_name = "EPOCH")]
    window_end_epoch: Option<u32>,
}

#[derive(Args)]
struct DiagnoseArgs {
    #[arg(required = true)]
    traces: Vec<PathBuf>,
    /// Directory for diagnosis.json, diagnosis.txt and diagnosis.rrd.
    #[arg(long, default_value = "reports/diagnosis")]
    out: PathBuf,
    /// A healthy run's trace to compare every seed against, instead of the other seeds
    /// (repeatable). Verified like the others.
    #[arg(long = "reference-run", value_name = "TRACE")]
    reference_runs: Vec<PathBuf>,
    #[command(flatten)]
    shared: Shared,
}

impl Shared {
    /// The rerun target, with `--rerun spawn run.mcap` mended: a second word that names a
    /// trace (ends in .mcap) goes back to the traces.
    fn rerun_target(&mut self, traces: &mut Vec<PathBuf>) -> Result<RerunTarget, Error> {
        if self.rerun.len() == 2 && self.rerun[1].ends_with(".mcap") {
            let trace = self.rerun.pop().expect("two words");
            traces.insert(0, PathBuf::from(trace));
        }
        RerunTarget::parse(&self.rerun).map_err(|e| Error::Usage(e.to_string()))
    }
}

fn report(mut cli: Cli) -> Result<Completion, Error> {
    // Checked before any replay, so a typo costs nothing.
    let rerun = cli.shared.rerun_target(&mut cli.traces)?;
    let opts = ReportOptions {
        out: cli.out,
        reference: cli.comparison.reference,
        window_evals: cli.comparison.window_evals as usize,
        window_end_epoch: cli.comparison.window_end_epoch,
        jobs: cli.shared.jobs,
        rerun,
        rerun_cases: cli.rerun_cases,
    };
    app::report::report(&cli.traces, &opts, &Console::new(REPORT, cli.shared.quiet))
}

fn diagnose(mut args: DiagnoseArgs) -> Result<Completion, Error> {
    let rerun = args.shared.rerun_target(&mut args.traces)?;
    let opts = DiagnoseOptions {
        out: args.out,
        jobs: args.shared.jobs,
        rerun,
        reference_runs: args.reference_runs,
    };
    app::diagnose::diagnose(
        &args.traces,
        &opts,
        &Console::new(DIAGNOSE, args.shared.quiet),
    )
}

fn compare(args: CompareArgs) -> Result<Completion, Error> {
    let opts = CompareOptions {
        out: args.out,
        reference: args.comparison.reference,
        window_evals: args.comparison.window_evals as usize,
        window_end_epoch: args.comparison.window_end_epoch,
    };
    app::report::compare_reports(
        &args.reports,
        &opts,
        // Nothing is replayed: no progress bar.
        &Console::new(COMPARE, true),
    )
}

fn main() -> ExitCode {
    let mut cli = match Cli::try_parse() {
        Ok(c) => c,
        Err(e) => {
            let _ = e.print();
            return ExitCode::from(if e.use_stderr() { 2 } else { 0 });
        }
    };
    let (program, result) = match cli.command.take() {
        Some(Command::Diagnose(args)) => (DIAGNOSE, diagnose(args)),
        Some(Command::Compare(args)) => (COMPARE, compare(args)),
        None => (REPORT, report(cli)),
    };
    console::print_error(program, &result);
    ExitCode::from(app::exit_code(&result))
}
