//! The HTML shell of a report: sections with a heading, text, tables and charts, one inline
//! style sheet, a table of contents.

use crate::svg::escape;
use crate::Rendered;
use std::fmt::Write as _;

/// A page being assembled, section by section.
#[derive(Debug, Default)]
pub struct Page {
    title: String,
    body: String,
    toc: Vec<(String, String)>,
    charts: Vec<String>,
    notes: Vec<String>,
}

const STYLE: &str = "body{font-family:sans-serif;max-width:800px;margin:1em auto;color:#222}\
h1{font-size:1.4em}h2{font-size:1.15em;border-bottom:1px solid #ccc;margin-top:1.6em}\
table{border-collapse:collapse;font-size:0.9em;margin:0.5em 0}\
td,th{border:1px solid #ddd;padding:2px 8px;text-align:left}th{background:#f4f4f4}\
td.n{text-align:right;font-variant-numeric:tabular-nums}\
.note{color:#8a5a00;background:#fff6e0;padding:4px 8px}.cap{color:#555;font-size:0.85em}\
svg.chart{display:block;margin:0.4em 0}";

impl Page {
    /// An empty page with a title.
    pub fn new(title: &str) -> Self {
        Self {
            title: title.to_string(),
            ..Default::default()
        }
    }

    /// Starts a section (an `<h2>` with an anchor in the table of contents).
    pub fn section(&mut self, id: &str, heading: &str) {
        let _ = write!(
            self.body,
            r#"<h2 id="{}">{}</h2>"#,
            escape(id),
            escape(heading)
        );
        self.toc.push((id.to_string(), heading.to_string()));
    }

    /// A paragraph of plain text (escaped).
    pub fn text(&mut self, s: &str) {
        let _ = write!(self.body, r#"<p class="cap">{}</p>"#, escape(s));
    }

    /// A visible note that something could not be drawn, also returned in
    /// [`Rendered::notes`].
    pub fn note(&mut self, s: &str) {
        let _ = write!(self.body, r#"<p class="note">{}</p>"#, escape(s));
        self.notes.push(s.to_string());
    }

    /// A table; cells that parse as numbers are right-aligned.
    pub fn table(&mut self, header: &[&str], rows: &[Vec<String>]) {
        self.body.push_str("<table><tr>");
        for h in header {
            let _ = write!(self.body, "<th>{}</th>", escape(h));
        }
        self.body.push_str("</tr>");
        for r in rows {
            self.body.push_str("<tr>");
            for c in r {
                let numeric = c.trim_end_matches(['%', ' ']).parse::<f64>().is_ok();
                let class = if numeric { r#" class="n""# } else { "" };
                let _ = write!(self.body, "<td{class}>{}</td>", escape(c));
            }
            self.body.push_str("</tr>");
        }
        self.body.push_str("</table>");
    }

    /// A chart (an `<svg>` from [`crate::svg`]) and its `id`.
    pub fn chart(&mut self, id: &str, svg: String) {
        self.body.push_str(&svg);
        self.charts.push(id.to_string());
    }

    /// The finished document.
    pub fn finish(self) -> Rendered {
        let mut html = String::with_capacity(self.body.len() + 4096);
        let _ = write!(
            html,
            "<!DOCTYPE html><html lang=\"en\"><head><meta charset=\"utf-8\"><title>{}</title><style>{STYLE}</style></head><body><h1>{}</h1><ul>",
            escape(&self.title),
            escape(&self.title)
        );
        for (id, h) in &self.toc {
            let _ = write!(
                html,
                r##"<li><a href="#{}">{}</a></li>"##,
                escape(id),
                escape(h)
            );
        }
        html.push_str("</ul>");
        html.push_str(&self.body);
        html.push_str("</body></html>\n");
        Rendered {
            html,
            charts: self.charts,
            notes: self.notes,
        }
    }
}
