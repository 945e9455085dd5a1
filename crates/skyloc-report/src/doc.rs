//! A report document and its two renderings: Markdown (GitHub flavour)
//! and one HTML page with inline CSS. Pictures are referenced by path
//! relative to the report, so `report.md` and `report.html` sit beside a
//! `figures/` folder and both render offline.
//!
//! Text is plain: it is escaped for HTML, and Markdown table cells have
//! their pipes escaped. Output is deterministic (no dates, no ids).

use std::fmt::Write as _;

use crate::{Error, Result};

/// A table: an optional grouped header row (each group spans columns, as
/// in MMGEO table 2's "Cross-Area" / "Same-Area"), a header and rows.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Table {
    /// Caption (above the table).
    pub caption: String,
    /// `(label, span)` groups over the columns; empty for none. Spans must
    /// add up to the number of columns; a blank label leaves its columns
    /// ungrouped.
    pub groups: Vec<(String, usize)>,
    /// Column names.
    pub header: Vec<String>,
    /// Rows, each as wide as the header.
    pub rows: Vec<Vec<String>>,
}

impl Table {
    /// Checks the shape: every row as wide as the header, the groups
    /// covering it exactly.
    pub fn validate(&self) -> Result<()> {
        let n = self.header.len();
        if n == 0 {
            return Err(Error::invalid(
                "table",
                format!("'{}' has no columns", self.caption),
            ));
        }
        if let Some((i, r)) = self.rows.iter().enumerate().find(|(_, r)| r.len() != n) {
            return Err(Error::invalid(
                "table",
                format!(
                    "'{}': row {i} has {} cells for {n} columns",
                    self.caption,
                    r.len()
                ),
            ));
        }
        let spans: usize = self.groups.iter().map(|g| g.1).sum();
        if !self.groups.is_empty() && spans != n {
            return Err(Error::invalid(
                "table",
                format!("'{}': groups span {spans} of {n} columns", self.caption),
            ));
        }
        Ok(())
    }

    /// The Markdown header names: the group label prefixed to each column
    /// of the group (Markdown has no column spans).
    fn markdown_header(&self) -> Vec<String> {
        let mut out = Vec::with_capacity(self.header.len());
        let mut col = 0;
        for (label, span) in &self.groups {
            for h in self.header.iter().skip(col).take(*span) {
                out.push(if label.is_empty() {
                    h.clone()
                } else {
                    format!("{label} {h}")
                });
            }
            col += span;
        }
        out.extend(self.header.iter().skip(col).cloned());
        out
    }
}

/// A picture of the report.
#[derive(Debug, Clone, PartialEq)]
pub struct Figure {
    /// Path relative to the report (e.g. `figures/cdf.svg`), `/`-separated.
    pub path: String,
    /// Caption (below the picture).
    pub caption: String,
}

/// One block of the document.
#[derive(Debug, Clone, PartialEq)]
pub enum Block {
    /// A heading of level 1-4.
    Heading(u8, String),
    /// A paragraph.
    Paragraph(String),
    /// A bulleted list.
    List(Vec<String>),
    /// A table.
    Table(Table),
    /// A row of figures (one or more).
    Figures(Vec<Figure>),
}

/// A report document.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Document {
    /// Title (the level-1 heading and the HTML title).
    pub title: String,
    /// The blocks, in order.
    pub blocks: Vec<Block>,
}

/// The inline stylesheet of the HTML page.
const CSS: &str = "body{font-family:sans-serif;max-width:1200px;margin:2em auto;padding:0 1em;color:#222}\
table{border-collapse:collapse;margin:0.5em 0 1.5em}\
th,td{border:1px solid #bbb;padding:3px 8px;text-align:right}\
th{background:#eee}td:first-child,th:first-child{text-align:left}\
caption{caption-side:top;text-align:left;font-weight:bold;padding:4px 0}\
.figs{display:flex;flex-wrap:wrap;gap:16px;margin-bottom:1.5em}\
figure{margin:0;max-width:100%}figure img{max-width:100%;border:1px solid #ddd}\
figcaption{font-size:90%;color:#555;max-width:640px}";

/// Escapes text for HTML and SVG (text and attribute values).
pub(crate) fn escape_html(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

fn escape_cell(s: &str) -> String {
    s.replace('|', "\\|").replace('\n', " ")
}

impl Document {
    /// A document with a title and no blocks.
    pub fn new(title: impl Into<String>) -> Self {
        Self {
            title: title.into(),
            blocks: Vec::new(),
        }
    }

    /// Appends a heading.
    pub fn heading(&mut self, level: u8, text: impl Into<String>) {
        self.blocks
            .push(Block::Heading(level.clamp(1, 4), text.into()));
    }

    /// Appends a paragraph.
    pub fn paragraph(&mut self, text: impl Into<String>) {
        self.blocks.push(Block::Paragraph(text.into()));
    }

    /// Appends a table (checked when rendered).
    pub fn table(&mut self, table: Table) {
        self.blocks.push(Block::Table(table));
    }

    /// Appends a row of figures.
    pub fn figures(&mut self, figures: Vec<Figure>) {
        if !figures.is_empty() {
            self.blocks.push(Block::Figures(figures));
        }
    }

    /// Checks every table.
    pub fn validate(&self) -> Result<()> {
        for b in &self.blocks {
            if let Block::Table(t) = b {
                t.validate()?;
            }
        }
        Ok(())
    }

    /// The Markdown rendering.
    pub fn to_markdown(&self) -> Result<String> {
        self.validate()?;
        let mut s = format!("# {}\n", self.title);
        for b in &self.blocks {
            s.push('\n');
            match b {
                Block::Heading(l, t) => {
                    let _ = writeln!(s, "{} {t}", "#".repeat(usize::from(*l) + 1));
                }
                Block::Paragraph(t) => {
                    let _ = writeln!(s, "{t}");
                }
                Block::List(items) => {
                    for i in items {
                        let _ = writeln!(s, "- {i}");
                    }
                }
                Block::Table(t) => {
                    if !t.caption.is_empty() {
                        let _ = writeln!(s, "**{}**\n", t.caption);
                    }
                    let header = t.markdown_header();
                    let cells: Vec<String> = header.iter().map(|h| escape_cell(h)).collect();
                    let _ = writeln!(s, "| {} |", cells.join(" | "));
                    let _ = writeln!(s, "|{}", "---|".repeat(header.len()));
                    for r in &t.rows {
                        let cells: Vec<String> = r.iter().map(|c| escape_cell(c)).collect();
                        let _ = writeln!(s, "| {} |", cells.join(" | "));
                    }
                }
                Block::Figures(figs) => {
                    for f in figs {
                        let _ = writeln!(s, "![{}]({})\n", f.caption, f.path);
                        let _ = writeln!(s, "*{}*\n", f.caption);
                    }
                }
            }
        }
        Ok(s)
    }

    /// The HTML page (UTF-8, inline CSS, no scripts).
    pub fn to_html(&self) -> Result<String> {
        self.validate()?;
        let mut s = String::new();
        let _ = writeln!(
            s,
            "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n<title>{}</title>\n<style>{CSS}</style>\n</head>\n<body>\n<h1>{}</h1>",
            escape_html(&self.title),
            escape_html(&self.title)
        );
        for b in &self.blocks {
            match b {
                Block::Heading(l, t) => {
                    let l = l + 1;
                    let _ = writeln!(s, "<h{l}>{}</h{l}>", escape_html(t));
                }
                Block::Paragraph(t) => {
                    let _ = writeln!(s, "<p>{}</p>", escape_html(t));
                }
                Block::List(items) => {
                    s.push_str("<ul>\n");
                    for i in items {
                        let _ = writeln!(s, "<li>{}</li>", escape_html(i));
                    }
                    s.push_str("</ul>\n");
                }
                Block::Table(t) => {
                    s.push_str("<table>\n");
                    if !t.caption.is_empty() {
                        let _ = writeln!(s, "<caption>{}</caption>", escape_html(&t.caption));
                    }
                    if !t.groups.is_empty() {
                        s.push_str("<tr>");
                        for (label, span) in &t.groups {
                            let _ = write!(s, "<th colspan=\"{span}\">{}</th>", escape_html(label));
                        }
                        s.push_str("</tr>\n");
                    }
                    s.push_str("<tr>");
                    for h in &t.header {
                        let _ = write!(s, "<th>{}</th>", escape_html(h));
                    }
                    s.push_str("</tr>\n");
                    for r in &t.rows {
                        s.push_str("<tr>");
                        for c in r {
                            let _ = write!(s, "<td>{}</td>", escape_html(c));
                        }
                        s.push_str("</tr>\n");
                    }
                    s.push_str("</table>\n");
                }
                Block::Figures(figs) => {
                    s.push_str("<div class=\"figs\">\n");
                    for f in figs {
                        let _ = writeln!(
                            s,
                            "<figure><img src=\"{}\" alt=\"{}\"><figcaption>{}</figcaption></figure>",
                            escape_html(&f.path),
                            escape_html(&f.caption),
                            escape_html(&f.caption)
                        );
                    }
                    s.push_str("</div>\n");
                }
            }
        }
        s.push_str("</body>\n</html>\n");
        Ok(s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn doc() -> Document {
        let mut d = Document::new("Demo <report>");
        d.heading(1, "Retrieval");
        d.paragraph("R@1 & friends");
        d.table(Table {
            caption: "Table 2".into(),
            groups: vec![
                ("".into(), 1),
                ("Cross-Area".into(), 2),
                ("Same-Area".into(), 2),
            ],
            header: ["Method", "R@1", "AP", "R@1", "AP"]
                .map(String::from)
                .to_vec(),
            rows: vec![
                ["EffiVGG | fused", "10.0%", "12.0%", "50.0%", "55.0%"]
                    .map(String::from)
                    .to_vec(),
            ],
        });
        d.figures(vec![Figure {
            path: "figures/r.svg".into(),
            caption: "Recall@K".into(),
        }]);
        d
    }

    #[test]
    fn markdown_prefixes_groups_and_escapes_pipes() {
        let md = doc().to_markdown().unwrap();
        assert!(md.starts_with("# Demo <report>\n"));
        assert!(md.contains("## Retrieval\n"));
        assert!(md.contains("| Method | Cross-Area R@1 | Cross-Area AP | Same-Area R@1 | Same-Area AP |\n|---|---|---|---|---|\n"));
        assert!(md.contains("| EffiVGG \\| fused | 10.0% |"));
        assert!(md.contains("![Recall@K](figures/r.svg)"));
    }

    #[test]
    fn html_spans_groups_and_escapes_text() {
        let html = doc().to_html().unwrap();
        assert!(html.contains("<title>Demo &lt;report&gt;</title>"));
        assert!(html.contains("<th colspan=\"2\">Cross-Area</th><th colspan=\"2\">Same-Area</th>"));
        assert!(html.contains("<p>R@1 &amp; friends</p>"));
        assert!(html.contains("<img src=\"figures/r.svg\""));
        assert_eq!(html.matches("<tr>").count(), 3);
        assert!(html.ends_with("</html>\n"));
    }

    #[test]
    fn malformed_tables_are_errors() {
        let mut d = doc();
        if let Some(Block::Table(t)) = d.blocks.get_mut(2) {
            t.rows[0].pop();
        }
        let e = d.to_markdown().unwrap_err().to_string();
        assert!(e.contains("row 0 has 4 cells for 5 columns"), "{e}");
        let mut d = doc();
        if let Some(Block::Table(t)) = d.blocks.get_mut(2) {
            t.groups.pop();
        }
        let e = d.to_html().unwrap_err().to_string();
        assert!(e.contains("groups span 3 of 5"), "{e}");
    }
}
