//! `run.json`: what a comparison needs of one verified trace, written beside its report, so
//! that runs verified apart (one cluster job or one machine per run) are compared later
//! by `autotelic-report compare` without re-simulating them. It names the trace by its bytes
//! (length and BLAKE3) and says whether every episode verified, so a comparison made from
//! these files says exactly which traces it stands on and that they replayed bit for bit.
//!
//! A pure core (`encode`, `decode`) over bytes, inside the thin IO shell of `write` and `read`.

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::analysis::compare::RunRates;

/// The `format` field of every run file.
pub const FORMAT: &str = "autotelic-run-outcomes";
/// The layout version this build writes and reads.
pub const VERSION: u32 = 1;
/// The largest run file read (a run of 10^4 epochs and 20 classes is about 20 MB).
pub const MAX_BYTES: u64 = 64 << 20;

/// One verified trace, as a comparison reads it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunFile {
    pub format: String,
    pub version: u32,
    /// The program and version that verified the trace, e.g. "autotelic-report 0.1.0".
    pub written_by: String,
    /// The trace's file name, length and BLAKE3 (hex), as the file was when its report was
    /// written.
    pub trace_name: String,
    pub trace_bytes: u64,
    pub trace_blake3: String,
    pub episodes: usize,
    pub verified_episodes: usize,
    /// Episodes whose replay parted from the recording.
    pub divergences: usize,
    /// What was lost when the file is damaged or cut short (a run stopped by a time budget
    /// ends without its summary section): the complete episodes before it still verify.
    pub data_loss: Option<String>,
    /// Every episode replayed bit-exactly and nothing was lost.
    pub all_verified: bool,
    pub run: RunRates,
}

/// A run file that cannot be read as one.
#[derive(Debug, thiserror::Error)]
pub enum RunFileError {
    #[error("cannot read it: {0}")]
    Io(#[from] std::io::Error),
    #[error("it is {bytes} bytes, more than a run file's limit of {limit}")]
    TooLarge { bytes: u64, limit: u64 },
    #[error("not a run file ({0})")]
    Json(#[from] serde_json::Error),
    #[error("its format is {found:?}, not {FORMAT:?}")]
    Format { found: String },
    #[error(
        "its layout version is {found}; this build reads version {supported} \
         (verify the trace again with this autotelic-report)"
    )]
    Version { found: u32, supported: u32 },
    #[error("epoch {epoch}, class {class}: {successes} successes of {episodes} episodes")]
    Inconsistent {
        epoch: u32,
        class: String,
        episodes: u32,
        successes: u32,
    },
}

/// The file's bytes: pretty JSON, one trailing newline.
pub fn encode(file: &RunFile) -> String {
    serde_json::to_string_pretty(file).expect("a run file serialises") + "\n"
}

/// Parses and checks a run file's bytes: its format, version, and tallies that make sense.
pub fn decode(bytes: &[u8]) -> Result<RunFile, RunFileError> {
    // The format and version are checked before the rest, so a file of another version says
    // so instead of naming the first field it lacks.
    #[derive(Deserialize)]
    struct Head {
        format: Option<String>,
        version: Option<u32>,
    }
    let head: Head = serde_json::from_slice(bytes)?;
    let format = head.format.unwrap_or_default();
    if format != FORMAT {
        return Err(RunFileError::Format { found: format });
    }
    let version = head.version.unwrap_or(0);
    if version != VERSION {
        return Err(RunFileError::Version {
            found: version,
            supported: VERSION,
        });
    }
    let mut file: RunFile = serde_json::from_slice(bytes)?;
    // Files written before the paper's spelling call the flat agent "S-FLAT": one agent
    // whichever build wrote its seeds.
    file.run.agent = crate::analysis::compare::canonical_agent(&file.run.agent);
    if let Some(t) = file
        .run
        .evaluations
        .iter()
        .find(|t| t.successes > t.episodes)
    {
        return Err(RunFileError::Inconsistent {
            epoch: t.epoch,
            class: t.goal_class.clone(),
            episodes: t.episodes,
            successes: t.successes,
        });
    }
    Ok(file)
}

/// Writes `file` as `dir/run.json`.
pub fn write(dir: &Path, file: &RunFile) -> std::io::Result<()> {
    std::fs::write(dir.join("run.json"), encode(file))
}

/// Reads a run file, refusing one larger than [`MAX_BYTES`] before reading it.
pub fn read(path: &Path) -> Result<RunFile, RunFileError> {
    let bytes = std::fs::metadata(path)?.len();
    if bytes > MAX_BYTES {
        return Err(RunFileError::TooLarge {
            bytes,
            limit: MAX_BYTES,
        });
    }
    decode(&std::fs::read(path)?)
}

/// The BLAKE3 of a file's bytes (hex), read in one pass.
pub fn file_blake3(path: &Path) -> std::io::Result<String> {
    let mut hasher = blake3::Hasher::new();
    hasher.update_reader(std::fs::File::open(path)?)?;
    Ok(hasher.finalize().to_hex().to_string())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::analysis::compare::EvalTally;

    fn sample() -> RunFile {
        RunFile {
            format: FORMAT.into(),
            version: VERSION,
            written_by: "autotelic-report 0.0.0".into(),
            trace_name: "trace.mcap".into(),
            trace_bytes: 10,
            trace_blake3: "ab".into(),
            episodes: 8,
            verified_episodes: 8,
            divergences: 0,
            data_loss: None,
            all_verified: true,
            run: RunRates {
                trace: "runs/x/trace.mcap".into(),
                agent: "S-RN paper".into(),
                seed: 2,
                evaluations: vec![EvalTally {
                    epoch: 0,
                    goal_class: "C1".into(),
                    episodes: 4,
                    successes: 1,
                }],
            },
        }
    }

    #[test]
    fn a_run_file_reads_back_as_written() {
        let f = sample();
        assert_eq!(decode(encode(&f).as_bytes()).unwrap(), f);
    }

    #[test]
    fn a_run_file_naming_the_flat_agent_in_capitals_reads_as_s_flat() {
        let mut f = sample();
        f.run.agent = "S-FLAT".into();
        assert_eq!(decode(encode(&f).as_bytes()).unwrap().run.agent, "S-Flat");
    }

    #[test]
    fn another_format_version_or_impossible_tallies_are_refused_by_name() {
        let mut f = sample();
        f.version = 2;
        let e = decode(encode(&f).as_bytes()).unwrap_err();
        assert!(
            matches!(
                e,
                RunFileError::Version {
                    found: 2,
                    supported: 1
                }
            ),
            "{e}"
        );
        let mut f = sample();
        f.format = "summary".into();
        assert!(matches!(
            decode(encode(&f).as_bytes()).unwrap_err(),
            RunFileError::Format { .. }
        ));
        // A report's summary.json is not a run file.
        assert!(matches!(
            decode(br#"{"trace": "x", "all_verified": true}"#).unwrap_err(),
            RunFileError::Format { .. }
        ));
        let mut f = sample();
        f.run.evaluations[0].successes = 5;
        let e = decode(encode(&f).as_bytes()).unwrap_err();
        assert!(e.to_string().contains("epoch 0, class C1"), "{e}");
        assert!(matches!(
            decode(b"{\"format\": ").unwrap_err(),
            RunFileError::Json(_)
        ));
    }
}
