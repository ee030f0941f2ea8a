//! Writing a study's report: `DIR/<kind>.md` (tables and statement), `DIR/<kind>.json`, its
//! figures (SVG), its files, and `DIR/<kind>.html`, the report's section as an HTML page with
//! the figures inline. Every byte comes from the rows and the study file, none from the machine
//! or the clock, so a merge of shards writes the same files as the unsharded run.

use crate::{StudyError, StudyFile, StudyReport};
use flexloop_viz::plot::esc;
use std::path::{Path, PathBuf};

/// The files a report was written to.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ReportFiles {
    /// Every file written, in the order written.
    pub files: Vec<PathBuf>,
}

/// Writes `report` of the study `file` into `dir`.
pub fn write_report(
    dir: &Path,
    file: &StudyFile,
    report: &StudyReport,
) -> Result<ReportFiles, StudyError> {
    let kind = file.kind.name();
    let study_name = file.path.file_name().map_or_else(
        || file.path.display().to_string(),
        |n| n.to_string_lossy().into_owned(),
    );
    let article = if kind.starts_with(['a', 'e', 'i', 'o', 'u']) {
        "an"
    } else {
        "a"
    };
    let intro = format!(
        "Study `{}` ({study_name}, {article} {kind} study of scene `{}`), {} runs; written by `flexloop study {study_name}` and, the same bytes, by `flexloop study merge` of its shards.\n\n",
        file.name, file.scene.name, run_count(report)
    );
    let md = format!("# {}\n\n{intro}{}", report.title, report.markdown);
    let json = serde_json::to_string_pretty(&report.json).expect("a report serialises") + "\n";
    let html = html_page(&report.title, &intro, report);
    let mut out: Vec<(String, String)> = vec![
        (format!("{kind}.md"), md),
        (format!("{kind}.json"), json),
        (format!("{kind}.html"), html),
    ];
    out.extend(
        report
            .figures
            .iter()
            .map(|f| (f.file.clone(), f.svg.clone())),
    );
    out.extend(report.files.iter().cloned());
    std::fs::create_dir_all(dir).map_err(|source| StudyError::Write {
        path: dir.to_path_buf(),
        source,
    })?;
    let mut files = Vec::new();
    for (name, text) in out {
        let path = dir.join(&name);
        let tmp = dir.join(format!(".{name}.tmp"));
        std::fs::write(&tmp, text)
            .and_then(|()| std::fs::rename(&tmp, &path))
            .map_err(|source| StudyError::Write {
                path: path.clone(),
                source,
            })?;
        files.push(path);
    }
    Ok(ReportFiles { files })
}

fn run_count(report: &StudyReport) -> usize {
    report
        .json
        .get("rows")
        .and_then(|r| r.as_array())
        .map_or(0, Vec::len)
}

/// The report's section: its Markdown tables as HTML tables, its paragraphs as paragraphs, its
/// figures inline.
fn html_page(title: &str, intro: &str, report: &StudyReport) -> String {
    let mut body = format!(
        "<section>\n<h2>{}</h2>\n<p>{}</p>\n",
        esc(title),
        esc(intro.trim())
    );
    let mut table = Vec::new();
    let flush = |table: &mut Vec<&str>, body: &mut String| {
        if table.is_empty() {
            return;
        }
        body.push_str("<table>\n");
        for (i, row) in table.iter().enumerate() {
            if i == 1 && row.contains("---") {
                continue;
            }
            let tag = if i == 0 { "th" } else { "td" };
            body.push_str("<tr>");
            for cell in row.trim().trim_matches('|').split('|') {
                body.push_str(&format!("<{tag}>{}</{tag}>", esc(cell.trim())));
            }
            body.push_str("</tr>\n");
        }
        body.push_str("</table>\n");
        table.clear();
    };
    for line in report.markdown.lines() {
        if line.trim_start().starts_with('|') {
            table.push(line);
            continue;
        }
        flush(&mut table, &mut body);
        let t = line.trim();
        if let Some(h) = t.strip_prefix("## ") {
            body.push_str(&format!("<h3>{}</h3>\n", esc(h)));
        } else if !t.is_empty() {
            body.push_str(&format!("<p>{}</p>\n", esc(t)));
        }
    }
    flush(&mut table, &mut body);
    for f in &report.figures {
        body.push_str(&format!(
            "<figure>{}<figcaption>{}</figcaption></figure>\n",
            f.svg,
            esc(&f.caption)
        ));
    }
    body.push_str("</section>\n");
    format!(
        "<!DOCTYPE html>\n<html><head><meta charset=\"utf-8\"><title>{}</title>\n<style>body{{font-family:sans-serif;max-width:60em;margin:2em auto}}table{{border-collapse:collapse}}td,th{{border:1px solid #ccc;padding:2px 6px;text-align:right}}</style></head><body>\n{body}</body></html>\n",
        esc(title)
    )
}
