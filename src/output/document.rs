//! The human-readable report of one trace: `index.html` (self-contained: the plots are inline
//! SVG, the font embedded once) and `report.md` (the plots as PNG links): what was run (command,
//! seeds, configuration, versions), the verification, the per-class tables with recorded and
//! recomputed success side by side, the plots, and the failure cases with their episode ids.

use std::fmt::Write as _;

use crate::output::plots::Figure;
use crate::output::report::{baseline_cells, class_label, EpochClassRow, Summary};

/// At most this many failed episodes are listed one by one (all are in episodes.csv).
pub const MAX_LISTED_FAILURES: usize = 200;

fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

fn pct(x: f64) -> String {
    format!("{x:.3}")
}

/// Rows of the class table: class, phase, episodes, replayed last-step and ever success,
/// recorded last-step success, disagreements (flagged), and the shares of verified episodes
/// that lifted a block and that had a block on another at some step.
fn class_rows(s: &Summary) -> Vec<[String; 9]> {
    s.classes
        .iter()
        .map(|c| {
            let (lifted, stacked) = match c.handling_shares() {
                Some((l, k)) => (pct(l), pct(k)),
                None => ("-".into(), "-".into()),
            };
            [
                class_label(&c.class).to_string(),
                c.phase.clone(),
                c.episodes.to_string(),
                pct(c.success_last_step),
                pct(c.success_ever),
                pct(c.recorded_success_last_step),
                if c.disagreements > 0 {
                    format!("{} (DISAGREE)", c.disagreements)
                } else {
                    "0".into()
                },
                lifted,
                stacked,
            ]
        })
        .collect()
}

const CLASS_HEAD: [&str; 9] = [
    "class",
    "phase",
    "episodes",
    "success (last step, replayed)",
    "success (ever, replayed)",
    "success (last step, recorded)",
    "recorded vs replayed disagreements",
    "a block lifted (share)",
    "a block on another (share)",
];

fn verification_lines(s: &Summary) -> Vec<String> {
    let mut v = vec![
        format!(
            "{} of {} episodes and {} of {} steps replayed bit-exactly",
            s.verified_episodes, s.episodes, s.verified_steps, s.steps
        ),
        format!(
            "{} chunks, {} chunk CRCs checked; data-section CRC {}; summary CRC {}",
            s.chunks,
            s.chunk_crcs_checked,
            if s.data_section_crc_checked {
                "checked"
            } else {
                "absent"
            },
            if s.summary_crc_checked {
                "checked"
            } else {
                "absent"
            }
        ),
    ];
    if s.being_written {
        v.push(format!(
            "being written: {}",
            crate::output::report::BEING_WRITTEN
        ));
    }
    if let Some(loss) = &s.data_loss {
        v.push(format!("data loss: {loss}"));
    }
    for d in &s.divergences {
        v.push(format!("divergence: {d:?}"));
    }
    v.push(if s.all_verified {
        "result: verified".into()
    } else {
        "result: NOT verified".into()
    });
    v
}

/// `report.md`.
pub fn markdown(
    s: &Summary,
    epochs: &[EpochClassRow],
    config_json: &str,
    figures: &[Figure],
) -> String {
    let mut m = String::new();
    let _ = writeln!(m, "# Report: {}\n", s.title);
    let _ = writeln!(m, "Trace: `{}`\n", s.trace);
    let _ = writeln!(m, "## What was run\n");
    let _ = writeln!(m, "- command: `{}`", s.created_by_command);
    let _ = writeln!(m, "- program: {} {}", s.program, s.crate_version);
    if let Some(layout) = &s.training_layout {
        let _ = writeln!(m, "- trained on: {layout}");
    }
    let _ = writeln!(
        m,
        "- trace format {}, {} bytes",
        s.format_version, s.file_bytes
    );
    let _ = writeln!(m, "- blocks: {}; run seed: {}", s.n_blocks, s.run_seed);
    let seeds: Vec<String> = s.seeds.iter().map(|(n, v)| format!("{n}={v}")).collect();
    let _ = writeln!(m, "- seeds: {}", seeds.join(", "));
    let versions: Vec<String> = s
        .crate_versions
        .iter()
        .map(|(n, v)| format!("{n} {v}"))
        .collect();
    let _ = writeln!(m, "- built with: {}\n", versions.join(", "));
    let _ = writeln!(
        m,
        "Configuration:\n\n```json\n{}\n```\n",
        pretty(config_json)
    );
    let _ = writeln!(m, "## Verification\n");
    for line in verification_lines(s) {
        let _ = writeln!(m, "- {line}");
    }
    let _ = writeln!(m, "\n## Success per class\n");
    let _ = writeln!(m, "| {} |", CLASS_HEAD.join(" | "));
    let _ = writeln!(m, "|{}", " --- |".repeat(CLASS_HEAD.len()));
    for row in class_rows(s) {
        let _ = writeln!(m, "| {} |", row.join(" | "));
    }
    if let Some((head, body)) = epoch_grid(epochs) {
        let _ = writeln!(m, "\n## Success per evaluation epoch (replayed)\n");
        let _ = writeln!(m, "| {} |", head.join(" | "));
        let _ = writeln!(m, "|{}", " --- |".repeat(head.len()));
        for row in body {
            let _ = writeln!(m, "| {} |", row.join(" | "));
        }
    }
    health_md(&mut m, s);
    let _ = writeln!(m, "\n## Plots\n");
    for f in figures {
        let _ = writeln!(m, "![{}](plots/{}.png)\n", f.title, f.stem);
    }
    failures_md(&mut m, s);
    m
}

fn health_md(m: &mut String, s: &Summary) {
    if s.health.is_empty() {
        return;
    }
    let _ = writeln!(m, "\n## Health\n");
    let _ = writeln!(
        m,
        "| rule | verdict | what it checks |\n| --- | --- | --- |"
    );
    for h in &s.health {
        let verdict = if h.status == "fired" {
            format!("**{}**", h.verdict())
        } else {
            h.verdict()
        };
        let _ = writeln!(m, "| {} | {} | {} |", h.rule, verdict, h.text);
    }
    if let Some(line) = baseline_line(s) {
        let _ = writeln!(m, "\n{line}");
    }
}

fn health_html(h: &mut String, s: &Summary) {
    if s.health.is_empty() {
        return;
    }
    let _ = writeln!(
        h,
        "<h2>Health</h2><table><tr><th>rule</th><th>verdict</th><th>what it checks</th></tr>"
    );
    for x in &s.health {
        let class = if x.status == "fired" {
            " class=\"bad\""
        } else {
            ""
        };
        let _ = writeln!(
            h,
            "<tr><td>{}</td><td{class} style=\"text-align:left\">{}</td><td style=\"text-align:left\">{}</td></tr>",
            esc(&x.rule),
            esc(&x.verdict()),
            esc(&x.text)
        );
    }
    let _ = writeln!(h, "</table>");
    if let Some(line) = baseline_line(s) {
        let _ = writeln!(h, "<p>{}</p>", esc(&line));
    }
}

/// The random-policy baseline in one sentence.
fn baseline_line(s: &Summary) -> Option<String> {
    let (episodes, cells) = baseline_cells(s)?;
    Some(format!(
        "Random policy on this run's world, {episodes} episodes per class (last-step success): \
         {cells}."
    ))
}

fn failures_md(m: &mut String, s: &Summary) {
    let _ = writeln!(m, "## Failure cases\n");
    let _ = writeln!(
        m,
        "Rules, checked in this order (the first that holds names the case):\n"
    );
    for r in &s.failure_rules {
        let _ = writeln!(m, "- **{}**: {}", r.kind, r.rule);
    }
    if s.failed_episodes.is_empty() {
        let _ = writeln!(m, "\nNo verified episode failed.");
        if let Some(line) = rerun_line(s) {
            let _ = writeln!(m, "\n{line}");
        }
        return;
    }
    let _ = writeln!(
        m,
        "\n{} failed episodes{}:\n",
        s.failed_episodes.len(),
        if s.failed_episodes.len() > MAX_LISTED_FAILURES {
            format!(" (the first {MAX_LISTED_FAILURES}; all in episodes.csv)")
        } else {
            String::new()
        }
    );
    let _ = writeln!(
        m,
        "| episode | phase | class | kind |\n| --- | --- | --- | --- |"
    );
    for f in s.failed_episodes.iter().take(MAX_LISTED_FAILURES) {
        let _ = writeln!(
            m,
            "| {} | {} | {} | {} |",
            f.episode_id,
            f.phase,
            class_label(&f.class),
            f.kind
        );
    }
    if let Some(line) = rerun_line(s) {
        let _ = writeln!(m, "\n{line}");
    }
}

/// Where the failure cases went in rerun, in one sentence.
fn rerun_line(s: &Summary) -> Option<String> {
    let r = s.rerun.as_ref()?;
    let ids: Vec<String> = r.episodes.iter().map(|id| id.to_string()).collect();
    let open = if r.destination.ends_with(".rrd") {
        format!(" (open it with `rerun {}`)", r.destination)
    } else {
        String::new()
    };
    Some(format!(
        "{} failure cases (at most {} per kind) went to rerun, {}{open}: one tab per episode, \
         the 3-D world with the goal's target configuration, the goal predicates and reward \
         over the steps, and the log with the classification. Episodes: {}.",
        r.episodes.len(),
        r.per_kind,
        r.destination,
        ids.join(", ")
    ))
}

/// The per-epoch table: one row per evaluation epoch, global last-step and ever, then each
/// class's last-step success; empty with fewer than two epochs.
fn epoch_grid(rows: &[EpochClassRow]) -> Option<(Vec<String>, Vec<Vec<String>>)> {
    let mut classes: Vec<&str> = Vec::new();
    let mut epochs: Vec<u32> = Vec::new();
    for r in rows {
        if r.class != "global" && !classes.contains(&r.class.as_str()) {
            classes.push(&r.class);
        }
        if !epochs.contains(&r.epoch) {
            epochs.push(r.epoch);
        }
    }
    if epochs.len() < 2 {
        return None;
    }
    let mut head = vec![
        "epoch".to_string(),
        "global (last step)".into(),
        "global (ever)".into(),
        "final reward".into(),
    ];
    head.extend(classes.iter().map(|c| c.to_string()));
    let body = epochs
        .iter()
        .map(|&e| {
            let find = |c: &str| rows.iter().find(|r| r.epoch == e && r.class == c);
            let mut row = vec![e.to_string()];
            let g = find("global");
            row.push(g.map_or("-".into(), |g| pct(g.success_last_step)));
            row.push(g.map_or("-".into(), |g| pct(g.success_ever)));
            row.push(g.map_or("-".into(), |g| format!("{:.2}", g.final_reward)));
            for c in &classes {
                row.push(find(c).map_or("-".into(), |r| pct(r.success_last_step)));
            }
            row
        })
        .collect();
    Some((head, body))
}

fn pretty(json: &str) -> String {
    serde_json::from_str::<serde_json::Value>(json)
        .and_then(|v| serde_json::to_string_pretty(&v))
        .unwrap_or_else(|_| json.to_string())
}

/// The stems of the figures that go on the signals page.
fn on_signals_page(stem: &str) -> bool {
    stem == "signals" || stem.starts_with("curriculum")
}

/// `signals.html` of a training run: its health checks and its training signals (the small
/// multiples, then the curriculum's charts) on one self-contained page; `None` for a trace
/// without them (a demo).
pub fn signals_html(s: &Summary, figures: &[Figure]) -> Option<String> {
    let shown: Vec<&Figure> = figures
        .iter()
        .filter(|f| on_signals_page(&f.stem))
        .collect();
    if shown.is_empty() && s.health.is_empty() {
        return None;
    }
    let mut h = String::new();
    let _ = write!(
        h,
        "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">\
         <title>Signals: {}</title><style>{}\n{}</style></head><body>\n",
        esc(&s.title),
        crate::output::viz::font_face_css(),
        page_css(1400)
    );
    let _ = writeln!(h, "<h1>Training signals: {}</h1>", esc(&s.title));
    let _ = writeln!(
        h,
        "<p>Per epoch, from the trace's metrics records (throughput from timing.csv). \
         <a href=\"index.html\">The full report</a>.</p>"
    );
    health_html(&mut h, s);
    for f in shown {
        let svg = f.svg.trim_start_matches(|c| c != '<');
        let _ = writeln!(h, "<figure id=\"{}\">{}</figure>", esc(&f.stem), svg);
    }
    let _ = writeln!(h, "</body></html>");
    Some(h)
}

/// The pages' style, for a body at most `width` pixels wide.
fn page_css(width: u32) -> String {
    format!(
        "body {{ font-family: '{}', sans-serif; max-width: {width}px; \
         margin: 2em auto; color: #222; }} table {{ border-collapse: collapse; margin: 1em 0; }} \
         td, th {{ border: 1px solid #ccc; padding: 3px 8px; text-align: right; }} \
         th {{ background: #f2f2f2; }} td:first-child {{ text-align: left; white-space: nowrap; }} \
         .bad {{ color: #b00; font-weight: bold; }} pre {{ background: #f7f7f7; padding: 1em; \
         overflow-x: auto; }} figure {{ margin: 1em 0; }} figure svg {{ max-width: 100%; height: auto; }}",
        crate::output::viz::FONT_FAMILY
    )
}

/// `index.html`: one file, no external resources.
pub fn html(
    s: &Summary,
    epochs: &[EpochClassRow],
    config_json: &str,
    figures: &[Figure],
) -> String {
    let mut h = String::new();
    let _ = write!(
        h,
        "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">\
         <title>{}</title><style>{}\n{}</style></head><body>\n",
        esc(&s.title),
        crate::output::viz::font_face_css(),
        page_css(1000)
    );
    let _ = writeln!(h, "<h1>Report: {}</h1>", esc(&s.title));
    let _ = writeln!(h, "<p>Trace: <code>{}</code></p>", esc(&s.trace));
    let _ = writeln!(h, "<h2>What was run</h2><ul>");
    let _ = writeln!(
        h,
        "<li>command: <code>{}</code></li>",
        esc(&s.created_by_command)
    );
    let _ = writeln!(
        h,
        "<li>program: {} {}</li>",
        esc(&s.program),
        esc(&s.crate_version)
    );
    if let Some(layout) = &s.training_layout {
        let _ = writeln!(h, "<li>trained on: {}</li>", esc(layout));
    }
    let _ = writeln!(
        h,
        "<li>trace format {}, {} bytes; {} blocks; run seed {}</li>",
        s.format_version, s.file_bytes, s.n_blocks, s.run_seed
    );
    let seeds: Vec<String> = s.seeds.iter().map(|(n, v)| format!("{n}={v}")).collect();
    let _ = writeln!(h, "<li>seeds: {}</li>", esc(&seeds.join(", ")));
    let versions: Vec<String> = s
        .crate_versions
        .iter()
        .map(|(n, v)| format!("{n} {v}"))
        .collect();
    let _ = writeln!(h, "<li>built with: {}</li></ul>", esc(&versions.join(", ")));
    let _ = writeln!(
        h,
        "<details><summary>configuration</summary><pre>{}</pre></details>",
        esc(&pretty(config_json))
    );
    let _ = writeln!(h, "<h2>Verification</h2><ul>");
    for line in verification_lines(s) {
        let class = if line.contains("NOT")
            || line.starts_with("data loss")
            || line.starts_with("being written")
        {
            " class=\"bad\""
        } else {
            ""
        };
        let _ = writeln!(h, "<li{class}>{}</li>", esc(&line));
    }
    let _ = writeln!(h, "</ul><h2>Success per class</h2><table><tr>");
    for c in CLASS_HEAD {
        let _ = write!(h, "<th>{}</th>", esc(c));
    }
    let _ = writeln!(h, "</tr>");
    for row in class_rows(s) {
        let _ = write!(h, "<tr>");
        for (i, cell) in row.iter().enumerate() {
            let bad = i == 6 && cell.contains("DISAGREE");
            let _ = write!(
                h,
                "<td{}>{}</td>",
                if bad { " class=\"bad\"" } else { "" },
                esc(cell)
            );
        }
        let _ = writeln!(h, "</tr>");
    }
    let _ = writeln!(h, "</table>");
    if let Some((head, body)) = epoch_grid(epochs) {
        let _ = writeln!(
            h,
            "<h2>Success per evaluation epoch (replayed)</h2><table><tr>"
        );
        for c in &head {
            let _ = write!(h, "<th>{}</th>", esc(c));
        }
        let _ = writeln!(h, "</tr>");
        for row in body {
            let _ = write!(h, "<tr>");
            for cell in row {
                let _ = write!(h, "<td>{}</td>", esc(&cell));
            }
            let _ = writeln!(h, "</tr>");
        }
        let _ = writeln!(h, "</table>");
    }
    health_html(&mut h, s);
    if figures.iter().any(|f| on_signals_page(&f.stem)) {
        let _ = writeln!(
            h,
            "<p>The training signals on one page: <a href=\"signals.html\">signals.html</a>.</p>"
        );
    }
    let _ = writeln!(h, "<h2>Plots</h2>");
    for f in figures {
        // Inline SVG: drop the XML prolog if any.
        let svg = f.svg.trim_start_matches(|c| c != '<');
        let _ = writeln!(h, "<figure id=\"{}\">{}</figure>", esc(&f.stem), svg);
    }
    let mut md = String::new();
    failures_md(&mut md, s);
    let _ = writeln!(
        h,
        "<h2>Failure cases</h2><p>Rules, checked in this order:</p><ul>"
    );
    for r in &s.failure_rules {
        let _ = writeln!(h, "<li><b>{}</b>: {}</li>", esc(&r.kind), esc(&r.rule));
    }
    if s.failed_episodes.is_empty() {
        // No empty table: a sentence says it.
        let _ = writeln!(h, "</ul><p>No verified episode failed.</p>");
    } else {
        let _ = writeln!(
            h,
            "</ul><p>{} failed episodes{}.</p><table><tr><th>episode</th><th>phase</th>\
             <th>class</th><th>kind</th></tr>",
            s.failed_episodes.len(),
            if s.failed_episodes.len() > MAX_LISTED_FAILURES {
                format!(" (the first {MAX_LISTED_FAILURES} listed; all in episodes.csv)")
            } else {
                String::new()
            }
        );
        for f in s.failed_episodes.iter().take(MAX_LISTED_FAILURES) {
            let _ = writeln!(
                h,
                "<tr><td>{}</td><td>{}</td><td>{}</td><td>{}</td></tr>",
                f.episode_id,
                esc(&f.phase),
                esc(class_label(&f.class)),
                esc(&f.kind)
            );
        }
        let _ = writeln!(h, "</table>");
    }
    if let Some(line) = rerun_line(s) {
        let _ = writeln!(h, "<p>{}</p>", esc(&line));
    }
    let _ = writeln!(h, "</body></html>");
    h
}
