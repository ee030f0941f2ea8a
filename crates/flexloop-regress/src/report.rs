//! The regression report: one HTML page with the results table, each scene's picture at the hold
//! and SVG plots (pull force against time, stiffness targets against achieved).

use crate::summary::{Distribution, ObjectKind, Ordering, StudyRow, Summary};
use flexloop_viz::plot::{esc, line_plot_svg, stiffness_plot_svg, Series};
use std::fmt::Write;

/// The report page of a summary whose runs' logs and pictures sit beside it.
pub fn report_html(summary: &Summary) -> String {
    report_html_with_studies(summary, None, None)
}

/// One table row per ordering: object, disturbance, each distribution's margin, the better,
/// the paper's and whether they agree.
fn ordering_rows(s: &mut String, orderings: &[Ordering]) {
    for o in orderings {
        let margins: Vec<String> = o
            .margins
            .iter()
            .map(|(d, m)| format!("({d}) {m:.3}"))
            .collect();
        let (class, word) = if o.agrees() {
            ("pass", "yes")
        } else {
            ("fail", "no")
        };
        let _ = write!(
            s,
            "<tr><td>{}</td><td>{}</td><td>{}</td><td>({})</td><td>({})</td><td class=\"{class}\">{word}</td></tr>",
            o.object,
            esc(&o.disturbance),
            margins.join(", "),
            o.better.map_or("tie", Distribution::name),
            o.paper
        );
    }
}

/// The disturbance study as the report's first section: the paper's finding (object ×
/// distribution × disturbance, the margins, the ordering and whether it agrees), then every
/// run's metrics.
fn study_html(rows: &[StudyRow], orderings: &[Ordering]) -> String {
    let mut s = String::from(
        "<section><h2>The paper's finding under disturbances</h2>\
         <p>Which stiffness distribution holds each object better: the grasp margin (the largest \
         pull borne before the object slid 5 mm over the pads; 0 if the grasp did not hold) of \
         each distribution under each disturbance. The paper finds (i) better for the sponge and \
         (ii) for the octagon.</p><table><tr><th>object</th><th>disturbance</th><th>margins [N]</th>\
         <th>better</th><th>paper</th><th>agrees</th></tr>",
    );
    ordering_rows(&mut s, orderings);
    s.push_str(
        "</table><p>Every run: margin over the hold's squeeze (above 2μ the hold is more than \
         friction), the pull where sliding set in over Coulomb's bound there, the control points \
         in contact at the end of the hold, and the control ticks with a servo at its torque \
         limit.</p><table><tr><th>scene</th><th>disturbance</th><th>held</th><th>margin [N]</th>\
         <th>margin / squeeze</th><th>onset / Coulomb</th><th>points in contact</th>\
         <th>saturated ticks</th></tr>",
    );
    for r in rows {
        match (&r.metrics, &r.error) {
            (Some(m), _) => {
                let ratio = m
                    .coulomb_ratio()
                    .map_or("did not slide".into(), |r| format!("{r:.3}"));
                let per_squeeze = m
                    .margin_over_squeeze()
                    .map_or("no squeeze".into(), |r| format!("{r:.3}"));
                let _ = write!(
                    s,
                    "<tr><td>{}</td><td>{}</td><td>{}</td><td>{:.3}{}</td><td>{per_squeeze}</td><td>{ratio}</td><td>{}</td><td>{}</td></tr>",
                    esc(&r.scene),
                    esc(&r.disturbance),
                    if m.held { "yes" } else { "no" },
                    m.grasp_margin_n,
                    if m.margin_capped { " (capped)" } else { "" },
                    m.contact_points,
                    m.saturated_ticks
                );
            }
            (None, e) => {
                let _ = write!(
                    s,
                    "<tr><td>{}</td><td>{}</td><td colspan=\"6\" class=\"fail\">{}</td></tr>",
                    esc(&r.scene),
                    esc(&r.disturbance),
                    esc(e.as_deref().unwrap_or("no metrics"))
                );
            }
        }
    }
    s.push_str("</table></section>");
    s
}

/// A plot series with its label owned: (label, colour, points).
type OwnedSeries = (String, &'static str, Vec<(f64, f64)>);

/// The size study: per object, each distribution's margin against the object's size in
/// spring-link lengths, as a table (with the ordering and the paper's) and a plot.
fn size_html(rows: &[StudyRow], orderings: &[Ordering]) -> String {
    let mut s = String::from(
        "<section><h2>Object size against the spring link</h2><p>The tangential pull with \
         the object scaled (same density; the octagon's face, the sponge's side, in lengths of \
         the 50 mm spring link), the robots' ground lines moved so that the faces stay where the \
         plan holds the centre points.</p><table><tr><th>object</th><th>size</th>\
         <th>margins [N]</th><th>better</th><th>paper</th><th>agrees</th></tr>",
    );
    ordering_rows(&mut s, orderings);
    s.push_str("</table>");
    let mut objects: Vec<ObjectKind> = rows.iter().filter_map(|r| r.object).collect();
    objects.dedup();
    const COLOURS: [&str; 4] = ["#1f5fbf", "#bf3f1f", "#2f8f2f", "#8f2f8f"];
    for object in objects {
        let mut series: Vec<OwnedSeries> = Vec::new();
        for r in rows.iter().filter(|r| r.object == Some(object)) {
            let (Some(m), Some(distribution)) = (&r.metrics, r.distribution) else {
                continue;
            };
            let label = format!("({distribution}) margin [N]");
            let y = if m.held { m.grasp_margin_n } else { 0.0 };
            match series.iter_mut().find(|x| x.0 == label) {
                Some(x) => x.2.push((r.size_in_links, y)),
                None => {
                    let colour = COLOURS[series.len() % COLOURS.len()];
                    series.push((label, colour, vec![(r.size_in_links, y)]));
                }
            }
        }
        let borrowed: Vec<Series<'_>> = series
            .iter()
            .map(|(l, c, p)| (l.as_str(), *c, p.clone()))
            .collect();
        s.push_str(&line_plot_svg(
            &format!("{object}: grasp margin against size"),
            "size [spring-link lengths]",
            "margin [N]",
            &borrowed,
        ));
    }
    s.push_str("</section>");
    s
}

/// The report, with the disturbance study's and the size study's tables first when given.
pub fn report_html_with_studies(
    summary: &Summary,
    study: Option<(&[StudyRow], &[Ordering])>,
    sizes: Option<(&[StudyRow], &[Ordering])>,
) -> String {
    let mut s = String::from(
        "<!DOCTYPE html><html><head><meta charset=\"utf-8\"><title>flexloop regression</title>\
         <style>body{font-family:sans-serif;margin:24px}table{border-collapse:collapse}td,th{border:1px solid #ccc;padding:3px 8px}\
         .fail{color:#b00}.pass{color:#070}section{margin-top:28px}</style></head><body><h1>flexloop grasp regression</h1>",
    );
    if let Some((rows, orderings)) = study {
        s.push_str(&study_html(rows, orderings));
    }
    if let Some((rows, orderings)) = sizes {
        s.push_str(&size_html(rows, orderings));
    }
    let passed = summary.scenes.iter().filter(|x| x.pass).count();
    let _ = write!(s, "<p>{passed} of {} scenes pass.</p><table><tr><th>scene</th><th>metric</th><th>expected</th><th>got</th><th>pass</th></tr>", summary.scenes.len());
    for sc in &summary.scenes {
        for c in &sc.checks {
            let class = if c.pass { "pass" } else { "fail" };
            let _ = write!(s, "<tr><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td class=\"{class}\">{}</td></tr>", esc(&sc.scene), c.metric, esc(&c.expected), esc(&c.got), if c.pass { "yes" } else { "no" });
        }
        if let Some(e) = &sc.error {
            let _ = write!(
                s,
                "<tr><td>{}</td><td colspan=\"3\">{}</td><td class=\"fail\">no</td></tr>",
                esc(&sc.scene),
                esc(e)
            );
        }
    }
    s.push_str("</table>");
    for sc in &summary.scenes {
        let _ = write!(s, "<section><h2>{}</h2>", esc(&sc.scene));
        if sc.metrics.is_some() && sc.picture_error.is_none() {
            let _ = write!(
                s,
                "<img src=\"{}.png\" width=\"400\" alt=\"{} at the end of the hold\"><br>",
                esc(&sc.scene),
                esc(&sc.scene)
            );
        }
        if !sc.pull.is_empty() {
            let force: Vec<(f64, f64)> = sc.pull.iter().map(|p| (p.0, p.1)).collect();
            let slip: Vec<(f64, f64)> = sc.pull.iter().map(|p| (p.0, 1e3 * p.2)).collect();
            s.push_str(&line_plot_svg(
                "pull force during the disturbance",
                "time [s]",
                "force [N]",
                &[("pull [N]", "#1f5fbf", force)],
            ));
            s.push_str(&line_plot_svg(
                "slip relative to the pads",
                "time [s]",
                "slip [mm]",
                &[("slip [mm]", "#bf3f1f", slip)],
            ));
        }
        if !sc.planned_stiffness.is_empty() {
            let rows: Vec<(usize, f64, Option<f64>)> = sc
                .planned_stiffness
                .iter()
                .map(|p| (p.point.number(), p.target_n_per_m, p.achieved_n_per_m))
                .collect();
            s.push_str(&stiffness_plot_svg("stiffness: target and planned", &rows));
        }
        s.push_str("</section>");
    }
    s.push_str("</body></html>\n");
    s
}
