//! The page frame: one self-contained HTML file (inline CSS and SVG, nothing fetched).

/// Escapes text for HTML element content and attribute values.
pub fn escape(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    for c in text.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&#39;"),
            _ => out.push(c),
        }
    }
    out
}

/// Wide tables (the replay's runs) scroll inside the text column instead of widening the page
/// (`display:block` with `overflow-x:auto`).
const STYLE: &str = "body{font-family:system-ui,sans-serif;max-width:1000px;margin:2em auto;padding:0 1em;color:#222}\
table{border-collapse:collapse;margin:1em 0;font-size:0.9em;display:block;max-width:100%;overflow-x:auto}td,th{border:1px solid #ccc;padding:3px 8px;text-align:right}\
th{background:#f3f3f3}td:first-child,td:nth-child(2){text-align:left}tr.selected{background:#eef6ff}\
tr.at-bound td:last-child{color:#b35900}tr.poorly-identified td:last-child{color:#b00}tr.fixed{color:#888}\
figure{margin:1.5em 0}figcaption{font-size:0.85em;color:#555}small{color:#777;font-weight:normal}\
.verdict{padding:0.6em 1em;border-radius:4px;font-size:1.05em}.verdict.usable{background:#e8f5e9;border:1px solid #7cb342}\
.verdict.poor{background:#fdecea;border:2px solid #c62828;color:#7f0000}";

/// A complete HTML page: the shared style sheet, `title`, and `body` (already HTML).
pub fn page(title: &str, body: &str) -> String {
    format!(
        "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>{}</title><style>{STYLE}</style></head><body>{body}<footer><p><small>emgpipe {} — generated from the stages' Parquet outputs.</small></p></footer></body></html>\n",
        escape(title),
        env!("CARGO_PKG_VERSION")
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn escapes_markup() {
        assert_eq!(escape("a<b & \"c\""), "a&lt;b &amp; &quot;c&quot;");
        assert!(page("x<y", "<p>body</p>").contains("<title>x&lt;y</title>"));
    }
}
