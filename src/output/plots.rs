//! The report's plots, built from what the report computed: success curves per epoch (one
//! line per agent, mean +- std over seeds as a band, a star where the agent differs
//! significantly from the reference), the curriculum's class probabilities and learning
//! progress over epochs, and failure counts per class.

use std::path::{Path, PathBuf};

use crate::analysis::compare::Comparison;
use crate::output::report::Summary;
use crate::output::viz::{BarChart, Chart, LineChart, Series, VizError};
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

/// Global and per-class success curves.
pub fn success_charts(c: &Comparison) -> Vec<(String, Chart)> {
    let agents: Vec<String> = {
        let mut a: Vec<String> = c.global.iter().map(|g| g.agent.clone()).collect();
        a.dedup();
        a
    };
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
    out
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
    let kinds: Vec<String> = classes[0].failures.iter().map(|f| f.kind.clone()).collect();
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
                .map(|c| format!("{} {}", c.phase, c.class))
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
