//! Markdown tables in the published layouts.

use std::fmt::Write as _;

use crate::retrieval::metrics::{AtK, RetrievalMetrics};
use crate::retrieval::task::{Conventions, RetrievalReport};

fn at(v: &[AtK], k: usize) -> Option<f64> {
    v.iter().find(|a| a.k == k).map(|a| a.value)
}

fn cell(v: Option<f64>, decimals: usize) -> String {
    v.map_or_else(|| "-".to_string(), |x| format!("{x:.decimals$}"))
}

/// Header columns of the GTA-UAV / MMGEO Table 2 layout.
pub const GTA_TABLE_COLUMNS: [&str; 9] = [
    "R@1", "R@5", "R@10", "R@top1%", "AP", "SDM@1", "SDM@3", "SDM@5", "Dis@1",
];

/// One Table-2 row (recalls and AP x100 with 2 decimals, SDM 4 decimals,
/// Dis@1 in location units with 1 decimal). R@top1% is the reference
/// (`cmc[round(0.01 N)]`) value, as published.
pub fn gta_table_row(label: &str, m: &RetrievalMetrics) -> String {
    let sp = m.spatial.as_ref();
    let cells = [
        cell(at(&m.recall, 1), 2),
        cell(at(&m.recall, 5), 2),
        cell(at(&m.recall, 10), 2),
        cell(m.recall_top_percent.reference.map(|a| a.value), 2),
        format!("{:.2}", m.ap_sklearn),
        cell(sp.and_then(|s| at(&s.sdm, 1)), 4),
        cell(sp.and_then(|s| at(&s.sdm, 3)), 4),
        cell(sp.and_then(|s| at(&s.sdm, 5)), 4),
        cell(sp.and_then(|s| at(&s.dis, 1)), 1),
    ];
    format!("| {label} | {} |", cells.join(" | "))
}

fn conventions_header(c: &Conventions) -> String {
    let mut s = String::new();
    for (k, v) in [
        ("Scores", &c.scores),
        ("Ties", &c.tie_rule),
        ("AP", &c.ap),
        ("R@top1%", &c.recall_top_percent),
        ("Distances", &c.distance),
    ] {
        let _ = writeln!(s, "- {k}: {v}");
    }
    s
}

/// The labelled breakdown rows of a report: altitude bands ("height
/// 100-200"), then zoom levels of the best positive ("zoom 4").
pub fn breakdown_rows(r: &RetrievalReport) -> Vec<(String, &RetrievalMetrics)> {
    let mut rows: Vec<(String, &RetrievalMetrics)> = r
        .by_altitude
        .iter()
        .map(|(label, m)| (format!("height {label}"), m))
        .collect();
    rows.extend(r.by_zoom.iter().map(|(z, m)| (format!("zoom {z}"), m)));
    rows
}

/// The whole retrieval report as Markdown: conventions, the Table-2 row,
/// the extra columns (correct R@top1%, AP in the University-1652 form,
/// Dis@3/5), and the altitude and zoom breakdowns.
pub fn retrieval_markdown(title: &str, r: &RetrievalReport) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "## {title}\n");
    s.push_str(&conventions_header(&r.conventions));
    let _ = writeln!(
        s,
        "- {} queries, gallery {} ({} records without positive skipped)\n",
        r.all.queries, r.all.gallery, r.skipped_without_positive
    );
    let _ = writeln!(s, "| | {} |", GTA_TABLE_COLUMNS.join(" | "));
    let _ = writeln!(s, "|---|{}", "---|".repeat(GTA_TABLE_COLUMNS.len()));
    let _ = writeln!(s, "{}", gta_table_row("all", &r.all));
    for (label, m) in breakdown_rows(r) {
        let _ = writeln!(s, "{}", gta_table_row(&label, m));
    }
    let _ = writeln!(
        s,
        "\n| | R@top1% (K) | R@top1%(ref) (K) | AP(U1652) | Dis@3 | Dis@5 |"
    );
    let _ = writeln!(s, "|---|---|---|---|---|---|");
    let extra = |label: &str, m: &RetrievalMetrics| {
        let sp = m.spatial.as_ref();
        format!(
            "| {label} | {:.2} ({}) | {} | {:.2} | {} | {} |",
            m.recall_top_percent.correct.value,
            m.recall_top_percent.correct.k,
            m.recall_top_percent
                .reference
                .map_or_else(|| "-".into(), |a| format!("{:.2} ({})", a.value, a.k)),
            m.ap_university1652,
            cell(sp.and_then(|x| at(&x.dis, 3)), 1),
            cell(sp.and_then(|x| at(&x.dis, 5)), 1),
        )
    };
    let _ = writeln!(s, "{}", extra("all", &r.all));
    for (label, m) in breakdown_rows(r) {
        let _ = writeln!(s, "{}", extra(&label, m));
    }
    s
}
