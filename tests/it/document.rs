//! The human-readable report: `index.html` is self-contained, `report.md` links the plots, and
//! every plot exists as SVG and PNG.

use crate::helpers::{report, TempDir};

#[test]
fn the_report_is_self_contained_html_markdown_and_plots() {
    let dir = TempDir::new("document_s4");
    let fixture =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/s4-top-first.mcap");
    let run = report(
        dir.path(),
        &[fixture.to_str().unwrap(), "--out", "out", "--quiet"],
    );
    assert_eq!(run.code, 0, "{}", run.stdout);
    let html = std::fs::read_to_string(dir.join("out/index.html")).unwrap();
    assert!(html.contains("<svg"), "plots are inline");
    assert!(html.contains("@font-face"), "the font is embedded");
    for external in ["src=\"http", "href=\"http", "url(http", "<img"] {
        assert!(!html.contains(external), "external resource {external}");
    }
    assert!(
        html.contains("top-first-carry"),
        "the failure cases are listed"
    );
    let md = std::fs::read_to_string(dir.join("out/report.md")).unwrap();
    assert!(
        md.contains("## Failure cases") && md.contains("| S4 | demo | 2 |"),
        "{md}"
    );
    for stem in ["global-success", "failures"] {
        for ext in ["svg", "png"] {
            let p = dir.join(format!("out/plots/{stem}.{ext}"));
            assert!(p.is_file(), "{} missing", p.display());
        }
        assert!(md.contains(&format!("plots/{stem}.png")));
    }
    // One evaluation epoch (a demo): bars per class, not curves of one point.
    assert!(
        md.contains("![Success rate per class, last step (epoch 0)](plots/global-success.png)"),
        "{md}"
    );
    assert!(!dir.join("out/plots/class-s4.svg").exists());
    assert!(!dir.join("out/plots/classes.svg").exists());
    // A demo has no training signals and no health checks.
    assert!(!md.contains("## Health") && !dir.join("out/plots/signals.svg").exists());
}

#[test]
fn a_report_without_failures_has_no_empty_failure_table() {
    let dir = TempDir::new("document_s2");
    let fixture =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/s2-bottom-up.mcap");
    let run = report(
        dir.path(),
        &[fixture.to_str().unwrap(), "--out", "out", "--quiet"],
    );
    assert_eq!(run.code, 0, "{}", run.stdout);
    let html = std::fs::read_to_string(dir.join("out/index.html")).unwrap();
    let md = std::fs::read_to_string(dir.join("out/report.md")).unwrap();
    for text in [&html, &md] {
        assert!(text.contains("No verified episode failed."));
    }
    assert!(!html.contains("<th>episode</th>"), "no empty failure table");
    assert!(!md.contains("| episode | phase | class | kind |"));
    // Every table left has a row below its header.
    for table in html.split("<table>").skip(1) {
        let body = table.split("</table>").next().unwrap();
        assert!(body.contains("<td"), "an empty table: {body}");
    }
}
