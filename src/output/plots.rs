//! The report's plots, built from what the report computed: success curves per epoch (one
//! line per agent, mean +- std over seeds as a band, a star where the agent differs
//! significantly from the reference), the curriculum's class probabilities and learning
//! progress over epochs, and failure counts per class.

use std::path::{Path, PathBuf};

use crate::analysis::compare::Comparison;
use crate::output::report::{class_label, Summary};
use crate::output::viz::{BarChart, Chart, GridChart, LineChart, Series, VizError};
use crate::trace::EpochMetrics;

/// A file-name stem from a label ("S2&S3" -> "s2-s3", "no stack" -> "no-stack").
pub fn stem(label: &str) -> String {
    let mut s = String::new();
    for c in label.chars() {
        if c.is_ascii_alphanumeric() {
            s.push(c.to_ascii_lowercase());
        } else if !s.ends_with('-') {
            s.push('-');
        }
    }
    s.trim_matches('-').to_string()
}

/// Global and per-class success curves: the global curve, the classes as one small-multiples
/// figure in the paper's class order (`classes`), and each class alone. With a single
/// evaluation epoch (a demo) one bar chart of the classes instead: a curve of one point says
/// nothing.
pub fn success_charts(c: &Comparison) -> Vec<(String, Chart)> {
    let agents: Vec<String> = {
        let mut a: Vec<String> = c.global.iter().map(|g| g.agent.clone()).collect();
        a.dedup();
        a
    };
    let mut epochs: Vec<u32> = c.classes.iter().map(|x| x.epoch).collect();
    epochs.sort_unstable();
    epochs.dedup();
    if epochs.len() == 1 {
        return one_epoch_bars(c, &agents, epochs[0]).into_iter().collect();
    }
    let mut out = Vec::new();
    let series: Vec<Series> = agents
        .iter()
        .map(|agent| {
            let rows: Vec<_> = c.global.iter().filter(|g| &g.agent == agent).collect();
            let mut s = Series::new(
                agent.clone(),
                rows.iter().map(|g| (f64::from(g.epoch), g.mean)).collect(),
            );
            if rows.iter().any(|g| g.seeds > 1) {
                s.band = rows
                    .iter()
                    .map(|g| (f64::from(g.epoch), g.mean - g.std, g.mean + g.std))
                    .collect();
            }
            s.marks = rows
                .iter()
                .filter(|g| g.star)
                .map(|g| f64::from(g.epoch))
                .collect();
            s
        })
        .collect();
    let reference = if c.reference.is_empty() || agents.len() < 2 {
        String::new()
    } else {
        format!(" (* p < 0.05 against {})", c.reference)
    };
    out.push((
        "global-success".to_string(),
        Chart::Lines(LineChart {
            title: format!("Global success rate, last step{reference}"),
            x_label: "epoch".into(),
            y_label: "mean of the class success rates".into(),
            y_range: Some((0.0, 1.0)),
            series,
        }),
    ));
    let mut classes: Vec<String> = Vec::new();
    for cell in &c.classes {
        if !classes.contains(&cell.class) {
            classes.push(cell.class.clone());
        }
    }
    classes.sort_by_key(|c| (crate::sim::goals::class_order(c), c.clone()));
    for class in classes {
        let series = agents
            .iter()
            .map(|agent| {
                let rows: Vec<_> = c
                    .classes
                    .iter()
                    .filter(|x| &x.agent == agent && x.class == class)
                    .collect();
                let mut s = Series::new(
                    agent.clone(),
                    rows.iter().map(|x| (f64::from(x.epoch), x.mean)).collect(),
                );
                if rows.iter().any(|x| x.seeds > 1) {
                    s.band = rows
                        .iter()
                        .map(|x| (f64::from(x.epoch), x.mean - x.std, x.mean + x.std))
                        .collect();
                }
                s
            })
            .collect();
        out.push((
            format!("class-{}", stem(&class)),
            Chart::Lines(LineChart {
                title: format!("{class}: success rate, last step"),
                x_label: "epoch".into(),
                y_label: "success rate".into(),
                y_range: Some((0.0, 1.0)),
                series,
            }),
        ));
    }
    let panels: Vec<LineChart> = out
        .iter()
        .skip(1)
        .filter_map(|(_, chart)| match chart {
            Chart::Lines(l) => Some(LineChart {
                title: l.title.replace(": success rate, last step", ""),
                y_label: String::new(),
                x_label: String::new(),
                ..l.clone()
            }),
            _ => None,
        })
        .collect();
    if panels.len() > 1 {
        let columns = if panels.len() > 6 { 4 } else { 3 };
        out.insert(
            1,
            (
                "classes".into(),
                Chart::Grid(GridChart {
                    title: "Success rate per class, last step (x: epoch)".into(),
                    columns,
                    panels,
                }),
            ),
        );
    }
    out
}

/// The classes' success at the one evaluation epoch, one bar per agent (std over seeds as
/// error bars), in the paper's class order, with the global rate first.
fn one_epoch_bars(c: &Comparison, agents: &[String], epoch: u32) -> Option<(String, Chart)> {
    let mut classes: Vec<String> = Vec::new();
    for cell in &c.classes {
        if !classes.contains(&cell.class) {
            classes.push(cell.class.clone());
        }
    }
    classes.sort_by_key(|c| (crate::sim::goals::class_order(c), c.clone()));
    if classes.is_empty() {
        return None;
    }
    let series = agents
        .iter()
        .map(|agent| {
            let global = c.global.iter().find(|g| &g.agent == agent);
            let mut values = vec![global.map_or(0.0, |g| g.mean)];
            let mut errors = vec![global.map_or(0.0, |g| g.std)];
            for class in &classes {
                let cell = c
                    .classes
                    .iter()
                    .find(|x| &x.agent == agent && &x.class == class);
                values.push(cell.map_or(0.0, |x| x.mean));
                errors.push(cell.map_or(0.0, |x| if x.seeds > 1 { x.std } else { 0.0 }));
            }
            (agent.clone(), values, errors)
        })
        .collect();
    let mut categories = vec!["global".to_string()];
    categories.extend(classes);
    Some((
        "global-success".into(),
        Chart::Bars(BarChart {
            title: format!("Success rate per class, last step (epoch {epoch})"),
            y_label: "success rate".into(),
            categories,
            series,
            y_range: Some((0.0, 1.0)),
        }),
    ))
}

/// The training signals, one panel each (the metric, its panel title): what
/// `autotelic-report` plots of every training run, in this order.
pub const SIGNALS: [(&str, &str); 18] = [
    ("global_success_rate", "global success (evaluation)"),
    ("critic_loss", "critic loss"),
    ("policy_loss", "policy loss"),
    ("alpha", "entropy weight alpha"),
    ("entropy", "policy entropy (nats)"),
    ("q_mean", "Q mean (batches)"),
    ("q_max", "Q max (batches)"),
    ("q_above_bound_share", "share of Q above n/(1-gamma)"),
    ("target_min", "critic target min"),
    ("target_max", "critic target max"),
    ("grad_norm/actor", "actor gradient norm"),
    ("grad_norm/critic", "critic gradient norm"),
    ("relabelled_share", "share of goals relabelled"),
    ("buffer_episodes", "episodes in the buffers"),
    ("discovered_goals", "discovered goals"),
    ("off_table_share", "training episodes ending off table"),
    ("lifted_share", "training episodes lifting a block"),
    ("stacked_share", "training episodes holding a stack"),
];

/// The value of signal `name` in an epoch's metrics (`global_success_rate` is the record's
/// own field).
fn signal(m: &EpochMetrics, name: &str) -> Option<f64> {
    if name == "global_success_rate" {
        return m.global_success_rate.map(f64::from);
    }
    m.metrics
        .iter()
        .find(|x| x.name == name)
        .and_then(|x| x.value)
}

/// The training signals of runs as small multiples: per panel one line per agent, its mean
/// over the agent's seeds at each epoch with a mean +- std band where there are several.
/// `runs` are (agent, that seed's metrics records). `extra` panels (throughput, from
/// `timing.csv`) go last. `None` when no run has a signal.
pub fn signals_chart(
    runs: &[(String, &[EpochMetrics])],
    extra: Vec<LineChart>,
) -> Option<(String, Chart)> {
    let mut agents: Vec<String> = Vec::new();
    for (a, _) in runs {
        if !agents.contains(a) {
            agents.push(a.clone());
        }
    }
    let mut panels = Vec::new();
    for (name, title) in SIGNALS {
        let series: Vec<Series> = agents
            .iter()
            .map(|agent| {
                let mut by_epoch: std::collections::BTreeMap<u32, Vec<f64>> = Default::default();
                for (_, metrics) in runs.iter().filter(|(a, _)| a == agent) {
                    for m in metrics.iter() {
                        if let Some(v) = signal(m, name) {
                            by_epoch.entry(m.epoch).or_default().push(v);
                        }
                    }
                }
                let mut s = Series::new(agent.clone(), Vec::new());
                for (epoch, values) in &by_epoch {
                    let (mean, sd) = crate::analysis::stats::mean_std(values);
                    s.points.push((f64::from(*epoch), mean));
                    if values.len() > 1 {
                        s.band.push((f64::from(*epoch), mean - sd, mean + sd));
                    }
                }
                s
            })
            .collect();
        if series.iter().all(|s| s.points.is_empty()) {
            continue;
        }
        panels.push(LineChart {
            title: title.into(),
            x_label: String::new(),
            y_label: String::new(),
            y_range: None,
            series,
        });
    }
    if panels.is_empty() {
        return None;
    }
    panels.extend(extra);
    let seeds = if runs.len() > agents.len() {
        ", mean +- std over seeds"
    } else {
        ""
    };
    Some((
        "signals".into(),
        Chart::Grid(GridChart {
            title: format!("Training signals per epoch (x: epoch{seeds})"),
            columns: 4,
            panels,
        }),
    ))
}

/// The curriculum's training probabilities and learning progress per class over epochs, from
/// the `curriculum/p/<class>` and `curriculum/lp/<class>` metrics; none without them.
pub fn curriculum_charts(metrics: &[EpochMetrics]) -> Vec<(String, Chart)> {
    let mut out = Vec::new();
    for (key, title, y) in [
        (
            "curriculum/p/",
            "Curriculum: probability of training each class",
            "probability",
        ),
        (
            "curriculum/lp/",
            "Curriculum: learning progress per class",
            "learning progress",
        ),
        (
            "curriculum/competence/",
            "Curriculum: competence per class",
            "competence",
        ),
    ] {
        let mut classes: Vec<String> = Vec::new();
        for m in metrics {
            for x in &m.metrics {
                if let Some(c) = x.name.strip_prefix(key) {
                    if !classes.iter().any(|k| k == c) {
                        classes.push(c.to_string());
                    }
                }
            }
        }
        if classes.is_empty() {
            continue;
        }
        let series = classes
            .iter()
            .map(|c| {
                let name = format!("{key}{c}");
                Series::new(
                    c.clone(),
                    metrics
                        .iter()
                        .filter_map(|m| {
                            m.metrics
                                .iter()
                                .find(|x| x.name == name)
                                .and_then(|x| x.value)
                                .map(|v| (f64::from(m.epoch), v))
                        })
                        .collect(),
                )
            })
            .collect();
        out.push((
            stem(key.trim_end_matches('/')),
            Chart::Lines(LineChart {
                title: title.into(),
                x_label: "epoch".into(),
                y_label: y.into(),
                y_range: (key != "curriculum/lp/").then_some((0.0, 1.0)),
                series,
            }),
        ));
    }
    out
}

/// The transfer table as a chart: scenario global success per agent, std as error bars.
pub fn transfer_chart(rows: &[crate::analysis::compare::TransferRow]) -> Option<(String, Chart)> {
    if rows.is_empty() {
        return None;
    }
    let mut agents: Vec<&str> = rows.iter().map(|r| r.agent.as_str()).collect();
    agents.sort();
    agents.dedup();
    let series = agents
        .iter()
        .map(|a| {
            let (mut v, mut e) = (Vec::new(), Vec::new());
            for number in 1..=3u8 {
                let r = rows.iter().find(|r| &r.agent == a && r.scenario == number);
                v.push(r.map_or(0.0, |r| r.global_mean));
                e.push(r.map_or(0.0, |r| r.global_std));
            }
            (a.to_string(), v, e)
        })
        .collect();
    Some((
        "transfer".into(),
        Chart::Bars(BarChart {
            title: "Transfer: success on the held-out test classes".into(),
            y_label: "global success rate".into(),
            categories: vec![
                "1: combinations".into(),
                "2: pyramids".into(),
                "3: stacks of 3".into(),
            ],
            series,
            y_range: Some((0.0, 1.0)),
        }),
    ))
}

/// Failed episodes per class and kind.
pub fn failure_chart(s: &Summary) -> Option<(String, Chart)> {
    let classes: Vec<_> = s
        .classes
        .iter()
        .filter(|c| c.failures.iter().any(|f| f.episodes > 0))
        .collect();
    if classes.is_empty() {
        return None;
    }
    // The kinds that some class has, in rule order (an empty kind is only a legend entry).
    let kinds: Vec<String> = classes[0]
        .failures
        .iter()
        .map(|f| f.kind.clone())
        .filter(|k| {
            classes
                .iter()
                .any(|c| c.failures.iter().any(|f| &f.kind == k && f.episodes > 0))
        })
        .collect();
    let series = kinds
        .iter()
        .map(|k| {
            let values = classes
                .iter()
                .map(|c| {
                    c.failures
                        .iter()
                        .find(|f| &f.kind == k)
                        .map_or(0.0, |f| f.episodes as f64)
                })
                .collect::<Vec<_>>();
            let n = values.len();
            (k.clone(), values, vec![0.0; n])
        })
        .collect();
    Some((
        "failures".into(),
        Chart::Bars(BarChart {
            title: "Failed episodes per class, by kind".into(),
            y_label: "episodes".into(),
            categories: classes
                .iter()
                .map(|c| format!("{} {}", c.phase, class_label(&c.class)))
                .collect(),
            series,
            y_range: None,
        }),
    ))
}

/// One written plot: its file stem under `plots/`, its title and its SVG text.
pub struct Figure {
    pub stem: String,
    pub title: String,
    pub svg: String,
}

/// Writes every chart as `dir/<stem>.svg` and `dir/<stem>.png`.
pub fn write_charts(dir: &Path, charts: &[(String, Chart)]) -> Result<Vec<Figure>, PlotError> {
    std::fs::create_dir_all(dir).map_err(|source| PlotError::Io {
        path: dir.to_path_buf(),
        source,
    })?;
    let mut written = Vec::new();
    for (name, chart) in charts {
        let svg_path = dir.join(format!("{name}.svg"));
        let png_path = dir.join(format!("{name}.png"));
        let svg = chart.svg()?;
        let png = chart.png()?;
        for (path, bytes) in [(&svg_path, svg.as_bytes()), (&png_path, png.as_slice())] {
            std::fs::write(path, bytes).map_err(|source| PlotError::Io {
                path: path.clone(),
                source,
            })?;
        }
        written.push(Figure {
            stem: name.clone(),
            title: chart.title().to_string(),
            svg,
        });
    }
    Ok(written)
}

#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    #[error("{0}")]
    Viz(#[from] VizError),
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stems_are_file_names() {
        assert_eq!(stem("S2&S3"), "s2-s3");
        assert_eq!(stem("no stack"), "no-stack");
        assert_eq!(stem("S~4"), "s-4");
        assert_eq!(stem("curriculum/p"), "curriculum-p");
    }
}
