//! HTML pieces of the report: escaping, Markdown, inline figures and the page's style.

use std::fmt::Write as _;
use std::path::Path;

/// HTML-escapes text.
pub fn esc(s: &str) -> String {
    let mut o = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => o.push_str("&amp;"),
            '<' => o.push_str("&lt;"),
            '>' => o.push_str("&gt;"),
            '"' => o.push_str("&quot;"),
            '\'' => o.push_str("&#39;"),
            c => o.push(c),
        }
    }
    o
}

/// Markdown (CommonMark with pipe tables, as the data dictionary is written) as HTML, by
/// pulldown-cmark. Raw HTML in the text is escaped, not passed through.
pub fn markdown_to_html(md: &str) -> String {
    use pulldown_cmark::{Event, Options, Parser, html};
    let parser = Parser::new_ext(md, Options::ENABLE_TABLES).map(|e| match e {
        Event::Html(t) | Event::InlineHtml(t) => Event::Text(t),
        e => e,
    });
    let mut out = String::new();
    html::push_html(&mut out, parser);
    out
}

/// An SVG file's document, ready to inline (the XML declaration dropped).
pub(super) fn inline_svg(path: &Path) -> Option<String> {
    let text = std::fs::read_to_string(path).ok()?;
    let start = text.find("<svg")?;
    Some(text[start..].trim_end().to_string())
}

pub(super) fn figure(out: &mut String, svg: &str, caption: &str, command: &str) {
    figure_in(out, "", svg, caption, command)
}

pub(super) fn figure_in(out: &mut String, class: &str, svg: &str, caption: &str, command: &str) {
    let class = if class.is_empty() {
        String::new()
    } else {
        format!(" class=\"{class}\"")
    };
    let _ = write!(
        out,
        "<figure{class}>\n{svg}\n<figcaption>{}<br><code>{}</code></figcaption>\n</figure>\n",
        esc(caption),
        esc(command)
    );
}

pub(super) const STYLE: &str = "body{font-family:sans-serif;max-width:1560px;margin:1em auto;padding:0 1em;color:#222}\
h1{font-size:1.6em}h2{border-bottom:1px solid #ccc;margin-top:1.6em}\
table{border-collapse:collapse;margin:.5em 0;font-size:.9em}\
td,th{border:1px solid #ccc;padding:2px 6px;text-align:left;vertical-align:top}\
th{background:#f2f2f2}figure{margin:1em 0}figure svg{max-width:100%;height:auto}\
figcaption{font-size:.9em;color:#444}.missing{color:#a33}code{font-size:.95em}\
.ok{color:#262}.bad{color:#a33}figure.half{display:inline-block;width:49%;vertical-align:top;margin:.5em 0}";
