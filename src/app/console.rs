//! The terminal side of the commands: a progress bar on standard error (hidden with
//! `--quiet`), the output lines on standard output (a closed pipe ends them quietly).

use indicatif::{ProgressBar, ProgressStyle};

use super::Progress;
use crate::learn::train::run::EpochReport;

/// Prints a line to standard output; a closed pipe (`| head`) is not an error.
pub fn say(line: &str) {
    use std::io::Write as _;
    let _ = writeln!(std::io::stdout().lock(), "{line}");
}

/// Prints the error that stopped a command, one line after the program's name (the errors a
/// finished command met were printed as they happened, by [`Console`]).
pub fn print_error(program: &str, result: &Result<super::Completion, super::Error>) {
    if let Err(e) = result {
        eprintln!("{program}: {e}");
    }
}

/// A progress bar for [`Progress`]: a spinner while the total is unknown, a bar once it is.
pub struct Console {
    bar: std::sync::Mutex<ProgressBar>,
    /// The program's name, before every line on standard error.
    program: &'static str,
    quiet: bool,
}

impl Console {
    pub fn new(program: &'static str, quiet: bool) -> Console {
        Console {
            bar: std::sync::Mutex::new(ProgressBar::hidden()),
            program,
            quiet,
        }
    }

    fn style(template: &str) -> ProgressStyle {
        ProgressStyle::with_template(template).expect("a valid template")
    }

    fn bar(&self) -> std::sync::MutexGuard<'_, ProgressBar> {
        // A panic elsewhere while the lock was held leaves a bar that is still usable.
        self.bar.lock().unwrap_or_else(|e| e.into_inner())
    }
}

impl Progress for Console {
    fn begin(&self, what: &str, total: Option<u64>) {
        let bar = match total {
            _ if self.quiet => ProgressBar::hidden(),
            None => ProgressBar::new_spinner().with_style(Self::style(&format!(
                "{what} {{spinner}} {{pos}} episodes {{elapsed}} ({{per_sec}})"
            ))),
            Some(n) => ProgressBar::new(n)
                .with_style(Self::style("{bar:40} {pos}/{len} episodes {elapsed}")),
        };
        *self.bar() = bar;
    }

    fn advance(&self, n: u64) {
        self.bar().inc(n);
    }

    fn end(&self) {
        self.bar().finish_and_clear();
    }

    fn say(&self, line: &str) {
        self.bar().suspend(|| say(line));
    }

    fn warn(&self, line: &str) {
        self.bar().suspend(|| eprintln!("{}: {line}", self.program));
    }

    fn error(&self, error: &super::Error) {
        self.bar()
            .suspend(|| eprintln!("{}: {error}", self.program));
    }
}

/// The progress bar of `autotelic train`: epoch, last success rates, throughput; with
/// `--quiet`, one line per epoch instead.
pub struct TrainBar {
    bar: ProgressBar,
    quiet: bool,
    epochs: u32,
    last: String,
}

impl TrainBar {
    pub fn new(quiet: bool) -> TrainBar {
        let bar = if quiet {
            ProgressBar::hidden()
        } else {
            ProgressBar::new(0)
        };
        bar.set_style(Console::style("{bar:30} epoch {msg} {elapsed}/{eta}"));
        TrainBar {
            bar,
            quiet,
            epochs: 0,
            last: "-".into(),
        }
    }

    pub fn finish(&self) {
        self.bar.finish_and_clear();
    }
}

impl crate::learn::train::session::Progress for TrainBar {
    fn begin(&mut self, done: u32, epochs: u32, cycles: u32) {
        self.epochs = epochs;
        self.bar
            .set_length(u64::from(epochs.saturating_sub(done)) * u64::from(cycles));
        self.bar
            .set_message(format!("{}/{} SR -", done + 1, epochs));
    }

    fn cycle(&mut self) {
        self.bar.inc(1);
    }

    fn epoch(&mut self, r: &EpochReport) {
        if let Some(g) = r.global_success_rate {
            let best = r
                .class_rates
                .iter()
                .filter(|(_, v)| *v > 0.0)
                .map(|(c, v)| format!("{c} {v:.2}"))
                .collect::<Vec<_>>()
                .join(" ");
            self.last = format!("{g:.3} [{best}]");
        }
        self.bar.set_message(format!(
            "{}/{} SR {} | {:.0} steps/s {:.1} updates/s",
            r.epoch + 1,
            self.epochs,
            self.last,
            r.env_steps_per_sec,
            r.updates_per_sec
        ));
        if self.quiet {
            say(&format!(
                "epoch {} SR {} critic {:.4} policy {:.4} alpha {:.3} | {:.0} rollout steps/s, {:.2} updates/s",
                r.epoch,
                self.last,
                r.critic_loss,
                r.policy_loss,
                r.alpha,
                r.env_steps_per_sec,
                r.updates_per_sec
            ));
        }
    }

    fn end(&mut self, traffic: &crate::learn::train::collective::Traffic, updates: u64) {
        if traffic.bytes_sent > 0 {
            self.bar.suspend(|| {
                say(&format!(
                    "rank 0 sent {:.1} MB to the other processes ({:.0} kB per update over {updates} updates) and spent {:.2} s in collective calls",
                    traffic.bytes_sent as f64 / 1e6,
                    traffic.bytes_sent as f64 / 1e3 / updates.max(1) as f64,
                    traffic.secs
                ))
            });
        }
    }
}
