//! The report's tables as polars DataFrames, each written as CSV and as Parquet next to the
//! report: per-epoch success of one trace (`epochs`), and for many runs the per-class cells
//! (`classes`), the global rows with their Welch tests (`global`) and the transfer tables
//! (`transfer`).

use std::path::{Path, PathBuf};

use polars::prelude::*;

use crate::analysis::compare::{Comparison, TransferRow};
use crate::output::report::EpochClassRow;

#[derive(Debug, thiserror::Error)]
pub enum TableError {
    #[error("table {table}: {source}")]
    Polars { table: String, source: PolarsError },
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
}

fn col<T>(name: &str, values: Vec<T>) -> Column
where
    Series: NamedFrom<Vec<T>, [T]>,
{
    Column::new(name.into(), values)
}

fn frame(table: &str, columns: Vec<Column>) -> Result<DataFrame, TableError> {
    DataFrame::new_infer_height(columns).map_err(|source| TableError::Polars {
        table: table.into(),
        source,
    })
}

/// Per-epoch, per-class (and global) success of one trace.
pub fn epochs_frame(rows: &[EpochClassRow]) -> Result<DataFrame, TableError> {
    frame(
        "epochs",
        vec![
            col("epoch", rows.iter().map(|r| r.epoch).collect()),
            col("class", rows.iter().map(|r| r.class.clone()).collect()),
            col("episodes", rows.iter().map(|r| r.episodes as u64).collect()),
            col(
                "success_last_step",
                rows.iter().map(|r| r.success_last_step).collect(),
            ),
            col(
                "success_ever",
                rows.iter().map(|r| r.success_ever).collect(),
            ),
            col(
                "recorded_success_last_step",
                rows.iter().map(|r| r.recorded_success_last_step).collect(),
            ),
            col(
                "disagreements",
                rows.iter().map(|r| r.disagreements as u64).collect(),
            ),
            col(
                "final_reward",
                rows.iter().map(|r| r.final_reward).collect(),
            ),
        ],
    )
}

/// The comparison of many runs: (per-class cells, global rows with the Welch tests).
pub fn comparison_frames(c: &Comparison) -> Result<(DataFrame, DataFrame), TableError> {
    let classes = frame(
        "classes",
        vec![
            col("agent", c.classes.iter().map(|x| x.agent.clone()).collect()),
            col("epoch", c.classes.iter().map(|x| x.epoch).collect()),
            col("class", c.classes.iter().map(|x| x.class.clone()).collect()),
            col("mean", c.classes.iter().map(|x| x.mean).collect()),
            col("std", c.classes.iter().map(|x| x.std).collect()),
            col("seeds", c.classes.iter().map(|x| x.seeds as u64).collect()),
        ],
    )?;
    let w = |f: fn(&crate::analysis::stats::Welch) -> f64| -> Vec<Option<f64>> {
        c.global
            .iter()
            .map(|g| g.welch_vs_reference.as_ref().map(f))
            .collect()
    };
    let global = frame(
        "global",
        vec![
            col("agent", c.global.iter().map(|g| g.agent.clone()).collect()),
            col("epoch", c.global.iter().map(|g| g.epoch).collect()),
            col("mean", c.global.iter().map(|g| g.mean).collect()),
            col("std", c.global.iter().map(|g| g.std).collect()),
            col("seeds", c.global.iter().map(|g| g.seeds as u64).collect()),
            col("reference", vec![c.reference.clone(); c.global.len()]),
            col("welch_t", w(|x| x.t)),
            col("welch_dof", w(|x| x.dof)),
            col("welch_p", w(|x| x.p)),
            col("significant", c.global.iter().map(|g| g.star).collect()),
        ],
    )?;
    Ok((classes, global))
}

/// Every seed's global success at its own last evaluated epoch, with its agent's test
/// against the reference.
pub fn final_frame(c: &Comparison) -> Result<DataFrame, TableError> {
    let mut cols: (
        Vec<String>,
        Vec<u64>,
        Vec<u32>,
        Vec<f64>,
        Vec<Option<f64>>,
        Vec<bool>,
    ) = Default::default();
    for row in &c.last {
        for &(seed, epoch, g) in &row.per_seed {
            cols.0.push(row.agent.clone());
            cols.1.push(seed);
            cols.2.push(epoch);
            cols.3.push(g);
            cols.4.push(row.welch_vs_reference.map(|w| w.p));
            cols.5.push(row.star);
        }
    }
    frame(
        "final",
        vec![
            col("agent", cols.0),
            col("seed", cols.1),
            col("last_epoch", cols.2),
            col("global_success", cols.3),
            col("agent_welch_p", cols.4),
            col("agent_significant", cols.5),
        ],
    )
}

/// The window rows: one row per (agent, class, seed) with the seed's mean success over its
/// last evaluations, and the agent's mean, std and test against the reference in that class.
pub fn window_frame(c: &Comparison) -> Result<DataFrame, TableError> {
    let mut agent = Vec::new();
    let mut class = Vec::new();
    let mut seed = Vec::new();
    let mut first = Vec::new();
    let mut last = Vec::new();
    let mut success = Vec::new();
    let mut mean = Vec::new();
    let mut std = Vec::new();
    let mut welch_p: Vec<Option<f64>> = Vec::new();
    let mut star = Vec::new();
    for row in &c.window {
        for &(s, f, l, m) in &row.per_seed {
            agent.push(row.agent.clone());
            class.push(row.class.clone());
            seed.push(s);
            first.push(f);
            last.push(l);
            success.push(m);
            mean.push(row.mean);
            std.push(row.std);
            welch_p.push(row.welch_vs_reference.map(|w| w.p));
            star.push(row.star);
        }
    }
    let n = agent.len();
    frame(
        "window",
        vec![
            col("agent", agent),
            col("class", class),
            col("seed", seed),
            col("first_epoch", first),
            col("last_epoch", last),
            col("window_evals", vec![c.window_evals as u64; n]),
            col("window_end_epoch", vec![c.window_end_epoch; n]),
            col("success", success),
            col("agent_mean", mean),
            col("agent_std", std),
            col("reference", vec![c.reference.clone(); n]),
            col("agent_welch_p", welch_p),
            col("agent_significant", star),
        ],
    )
}

/// The transfer tables, one row per (agent, scenario, class) plus a "global" class per
/// (agent, scenario).
pub fn transfer_frame(rows: &[TransferRow]) -> Result<DataFrame, TableError> {
    let (mut agent, mut scenario, mut epoch, mut class, mut mean, mut std, mut seeds) = (
        Vec::new(),
        Vec::new(),
        Vec::new(),
        Vec::new(),
        Vec::new(),
        Vec::new(),
        Vec::new(),
    );
    for r in rows {
        let extra = std::iter::once(("global".to_string(), r.global_mean, r.global_std));
        for (c, m, s) in extra.chain(r.classes.iter().cloned()) {
            agent.push(r.agent.clone());
            scenario.push(u32::from(r.scenario));
            epoch.push(r.epoch);
            class.push(c);
            mean.push(m);
            std.push(s);
            seeds.push(r.seeds as u64);
        }
    }
    frame(
        "transfer",
        vec![
            col("agent", agent),
            col("scenario", scenario),
            col("epoch", epoch),
            col("class", class),
            col("mean", mean),
            col("std", std),
            col("seeds", seeds),
        ],
    )
}

/// Writes `df` as `dir/<stem>.csv` and `dir/<stem>.parquet`.
pub fn write_frame(df: &mut DataFrame, dir: &Path, stem: &str) -> Result<(), TableError> {
    std::fs::create_dir_all(dir).map_err(|source| TableError::Io {
        path: dir.to_path_buf(),
        source,
    })?;
    let polars_err = |source| TableError::Polars {
        table: stem.into(),
        source,
    };
    let csv_path = dir.join(format!("{stem}.csv"));
    let mut file = std::fs::File::create(&csv_path).map_err(|source| TableError::Io {
        path: csv_path.clone(),
        source,
    })?;
    CsvWriter::new(&mut file).finish(df).map_err(polars_err)?;
    let pq_path = dir.join(format!("{stem}.parquet"));
    let mut file = std::fs::File::create(&pq_path).map_err(|source| TableError::Io {
        path: pq_path.clone(),
        source,
    })?;
    ParquetWriter::new(&mut file)
        .finish(df)
        .map_err(polars_err)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tables_round_trip_through_parquet() {
        let rows = vec![EpochClassRow {
            epoch: 3,
            class: "S2&S3".into(),
            episodes: 24,
            success_last_step: 0.5,
            success_ever: 0.75,
            recorded_success_last_step: 0.5,
            disagreements: 0,
            final_reward: 2.5,
        }];
        let mut df = epochs_frame(&rows).unwrap();
        let dir = std::env::temp_dir().join(format!("autotelic-tables-{}", std::process::id()));
        write_frame(&mut df, &dir, "epochs").unwrap();
        let csv = std::fs::read_to_string(dir.join("epochs.csv")).unwrap();
        assert!(
            csv.starts_with("epoch,class,episodes,success_last_step"),
            "{csv}"
        );
        assert!(csv.contains("3,S2&S3,24,0.5,0.75,0.5,0,2.5"), "{csv}");
        let file = std::fs::File::open(dir.join("epochs.parquet")).unwrap();
        let back = ParquetReader::new(file).finish().unwrap();
        assert!(back.equals(&df), "{back}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
