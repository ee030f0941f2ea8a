//! The suite's and the studies' tables: as text for the terminal (what `flexloop regress`
//! prints) and as Markdown for `docs/results/` (what `flexloop regress --results DIR` writes),
//! both from the typed results, so that no figure in a results document is copied by hand.

use crate::summary::{Ordering, StudyRow, Summary};
use std::fmt::Write as _;
use std::time::Duration;

/// One terminal row: scene, metric, expected, got, pass.
fn text_row(scene: &str, metric: &str, expected: &str, got: &str, pass: &str) -> String {
    format!("{scene:<22} {metric:<16} {expected:>16} {got:>12} {pass:>5}\n")
}

/// The suite as `flexloop regress` prints it: one row per check (an error row and its message
/// for a scene that did not run), then how many scenes pass.
pub fn suite_text(summary: &Summary) -> String {
    let mut s = text_row("scene", "metric", "expected", "got", "pass");
    for o in &summary.scenes {
        if let Some(e) = &o.error {
            s.push_str(&text_row(&o.scene, "error", "-", "-", "no"));
            let _ = writeln!(s, "  {e}");
            continue;
        }
        if let Some(e) = &o.stream_error {
            let _ = writeln!(s, "  {}: streaming to --rerun failed: {e}", o.scene);
        }
        for c in &o.checks {
            let pass = if c.pass { "yes" } else { "no" };
            s.push_str(&text_row(
                &o.scene,
                c.metric.name(),
                &c.expected,
                &c.got,
                pass,
            ));
        }
    }
    let passed = summary.scenes.iter().filter(|o| o.pass).count();
    let _ = writeln!(s, "{passed} of {} scenes pass", summary.scenes.len());
    s
}

/// `(1) 1.158 (2) 1.002`: an ordering's margins.
fn margins(o: &Ordering) -> String {
    o.margins
        .iter()
        .map(|(d, m)| format!("({d}) {m:.3}"))
        .collect::<Vec<_>>()
        .join(" ")
}

/// `(ii)`, or `(tie)` within the ordering's tie band.
fn better(o: &Ordering) -> String {
    format!("({})", o.better.map_or("tie", |d| d.name()))
}

/// A study as `flexloop regress --study` prints it: one row per ordering, then the rows that
/// failed with their errors.
pub fn study_text(rows: &[StudyRow], orderings: &[Ordering]) -> String {
    let mut s = format!(
        "{:<9} {:<44} {:<28} {:>7} {:>6} {:>7}\n",
        "object", "disturbance", "margins (N)", "better", "paper", "agrees"
    );
    for o in orderings {
        let _ = writeln!(
            s,
            "{:<9} {:<44} {:<28} {:>7} {:>6} {:>7}",
            o.object,
            o.disturbance,
            margins(o),
            better(o),
            format!("({})", o.paper),
            if o.agrees() { "yes" } else { "no" }
        );
    }
    for r in rows {
        if let Some(e) = &r.error {
            let _ = writeln!(s, "  {} / {}: {e}", r.scene, r.disturbance);
        }
    }
    s
}

/// A figure to three decimals with its unit, or `-` where the run did not measure it.
fn newtons(v: Option<f64>) -> String {
    v.filter(|v| v.is_finite())
        .map_or("-".into(), |v| format!("{v:.3} N"))
}

/// The suite as a results document's body: every check, then the grasp figures of every scene
/// that ran (margin, squeeze, points in contact, slide onset against Coulomb's bound), then how
/// long the suite took on `jobs` threads.
/// `load` is the machine's load average as the suite ended, where known.
pub fn suite_markdown(
    summary: &Summary,
    elapsed: Duration,
    jobs: usize,
    load: Option<f64>,
) -> String {
    let passed = summary.scenes.iter().filter(|o| o.pass).count();
    let mut s = format!(
        "{passed} of {} scenes pass. What the metrics mean: [../regress.md](../regress.md).\n\n\
         ## The checks\n\n| scene | metric | expected | got | pass |\n|---|---|---|---|---|\n",
        summary.scenes.len()
    );
    for o in &summary.scenes {
        if let Some(e) = &o.error {
            let _ = writeln!(
                s,
                "| {} | error: {} | - | - | no |",
                o.scene,
                e.replace('|', "/")
            );
        }
        for c in &o.checks {
            let pass = if c.pass { "yes" } else { "no" };
            let _ = writeln!(
                s,
                "| {} | `{}` | {} | {} | {pass} |",
                o.scene,
                c.metric.name(),
                c.expected,
                c.got
            );
        }
    }
    s.push_str(
        "\n## The grasps\n\n| scene | grasp margin | squeeze | control points in contact | \
         slide onset | Coulomb bound there | onset / bound |\n|---|---|---|---|---|---|---|\n",
    );
    for o in &summary.scenes {
        let Some(m) = &o.metrics else { continue };
        let ratio = match (m.slide_onset_n, m.coulomb_bound_n) {
            (Some(a), Some(b)) if b > 0.0 => format!("{:.3}", a / b),
            _ => "-".into(),
        };
        let _ = writeln!(
            s,
            "| {} | {}{} | {} | {} | {} | {} | {ratio} |",
            o.scene,
            newtons(Some(m.grasp_margin_n)),
            if m.margin_capped { " (capped)" } else { "" },
            newtons(Some(m.squeeze_force_n)),
            m.contact_points,
            newtons(m.slide_onset_n),
            newtons(m.coulomb_bound_n),
        );
    }
    s.push('\n');
    s.push_str(&run_time_markdown(elapsed, jobs, load));
    s
}

/// A results document's run-time section: the wall time on `jobs` threads and the machine's
/// load average as the run ended, where known.
pub fn run_time_markdown(elapsed: Duration, jobs: usize, load: Option<f64>) -> String {
    let load = load.map_or(String::new(), |l| {
        format!(", load average {l:.1} as it ended")
    });
    format!(
        "## Run time\n\n{:.1} s of wall time on {jobs} thread{}{load} (this command's own build; \
         the first build's time is in [build.md](build.md)).\n",
        elapsed.as_secs_f64(),
        if jobs == 1 { "" } else { "s" }
    )
}

/// A study as a results document's section: its orderings (margins per distribution, the
/// better one within the tie band, the paper's finding, whether they agree) and its failed rows.
pub fn study_markdown(title: &str, rows: &[StudyRow], orderings: &[Ordering]) -> String {
    let mut s = format!(
        "## {title}\n\n| object | disturbance | margins (N) | better | paper | agrees |\n\
         |---|---|---|---|---|---|\n"
    );
    for o in orderings {
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | ({}) | {} |",
            o.object,
            o.disturbance,
            margins(o),
            better(o),
            o.paper,
            if o.agrees() { "yes" } else { "no" }
        );
    }
    let agree = orderings.iter().filter(|o| o.agrees()).count();
    let _ = writeln!(
        s,
        "\n{agree} of {} orderings agree with the paper.",
        orderings.len()
    );
    for r in rows {
        if let Some(e) = &r.error {
            let _ = writeln!(s, "- {} / {}: {e}", r.scene, r.disturbance);
        }
    }
    s.push('\n');
    s
}
